"""Live sources and face following for the preview (elasticgl.apps.preview.live)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("av", reason="PyAV is not installed (the elasticgl[video] extra)")


class _Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def _clip(tmp_path, frames=10, rate=10):
    from elasticgl.io.clip import write_clip

    images = [np.full((32, 48, 3), 20 * k, np.uint8) for k in range(frames)]
    path = tmp_path / "c.mkv"
    write_clip(path, images, rate=rate, lossless=True)
    return path, images


def test_a_clip_plays_in_real_time_skipping_what_a_slow_viewer_misses(tmp_path):
    from elasticgl.apps.preview.live import ClipSource

    path, images = _clip(tmp_path)
    clock = _Clock()
    source = ClipSource(path, clock=clock, loop=False)
    assert source.size == (48, 32) and source.fps == 10
    np.testing.assert_array_equal(source.read(), images[0])
    assert source.read() is None  # nothing new at the same time
    clock.t = 0.1
    np.testing.assert_array_equal(source.read(), images[1])
    clock.t = 0.55  # a slow viewer: frames 2-4 are gone, 5 is due
    np.testing.assert_array_equal(source.read(), images[5])
    clock.t = 5.0
    np.testing.assert_array_equal(source.read(), images[9])
    assert source.read() is None and source.ended
    source.close()


def test_a_clip_loops(tmp_path):
    from elasticgl.apps.preview.live import ClipSource

    path, _images = _clip(tmp_path, frames=4)
    clock = _Clock()
    source = ClipSource(path, clock=clock)
    seen = []
    for k in range(10):
        clock.t = k * 0.1 + 0.01
        frame = source.read()
        seen.append(int(frame[0, 0, 0]) // 20)
    assert seen == [0, 1, 2, 3, 0, 1, 2, 3, 0, 1]
    source.close()


def test_no_camera_is_one_line(tmp_path):
    from elasticgl.apps.preview.live import CameraSource
    from elasticgl.errors import UserError

    with pytest.raises(UserError, match=r"--camera 7: no camera \(/dev/video7 does not exist\)"):
        CameraSource(7)


def test_the_rate_meter():
    from elasticgl.apps.preview.live import RateMeter

    clock = _Clock()
    meter = RateMeter(window=1.0, clock=clock)
    for k in range(40):
        clock.t = k / 20
        meter.tick()
    assert meter.fps == pytest.approx(20.0)


def test_live_face_carries_the_reference_vectors_with_the_head():
    pytest.importorskip("dlib", reason="dlib is not installed (the elasticgl[landmarks] extra)")
    from elasticgl.apps.preview.live import LiveFace
    from elasticgl.face.frame import interocular_distance
    from elasticgl.face.landmarks import sample_landmarks
    from elasticgl.face.presets import load_preset
    from elasticgl.face.track import DlibDetector, FaceTracker
    from elasticgl.io.images import read_image
    from elasticgl.resources import data_dir

    image = read_image(data_dir() / "hopper.jpg")
    live = LiveFace(FaceTracker(DlibDetector()), fps=30)
    assert live.update(image) and live.reference is not None
    controls = load_preset("happy").place(live.reference, use_detail=False).controls
    np.testing.assert_allclose(
        [(c.x, c.y) for c in live.controls(controls)], [(c.x, c.y) for c in controls]
    )
    for _ in range(30):  # the face 12 px to the right, held: the vectors follow it
        live.update(np.roll(image, 12, axis=1))
    moved = live.controls(controls)
    shift = np.array([(m.x - c.x, m.y - c.y) for m, c in zip(moved, controls, strict=True)])
    iod = interocular_distance(sample_landmarks("hopper"))
    assert np.abs(shift - (12.0, 0.0)).max() < 0.05 * iod
    assert not live.update(np.full_like(image, 128)) and live.controls(controls) is None
    assert live.no_face == 1


class _Source:
    """Frames of one grey level each, at 10 fps (the recording's rate)."""

    fps = 10.0
    size = (48, 32)

    def __init__(self) -> None:
        self.level = 0

    def read(self) -> np.ndarray:
        self.level += 20
        return np.full((32, 48, 3), self.level, np.uint8)

    def close(self) -> None:
        pass


class _Face:
    no_face = 0

    def update(self, frame: np.ndarray) -> bool:
        return True


def test_the_recording_plays_as_long_as_the_frames_were_shown(tmp_path):
    """Frames shown at an uneven, slower and faster than the source's rate: the recording
    lasts what the showing lasted (first capture to last, plus one frame) and each of its
    frames is the one on screen at that time, not one frame per shown frame."""
    from elasticgl.apps.preview.live import LiveFeed
    from elasticgl.io.clip import ClipReader, probe_clip

    clock = _Clock()
    path = tmp_path / "rec.mp4"
    feed = LiveFeed(_Source(), _Face(), record=path, clock=clock)
    captured = [0.0, 0.25, 0.3, 0.32, 0.9, 1.4]  # seconds: slow, and two in one slot
    shown = []
    for t in captured:
        clock.t = t
        assert feed.poll()
        clock.t = t + 0.04  # rendered and shown a little later
        assert feed.frame is not None
        shown.append(int(feed.frame[0, 0, 0]))
        feed.shown_frame(feed.frame)
    assert feed.close() == path
    played = captured[-1] - captured[0] + 1 / _Source.fps
    info = probe_clip(path)
    with ClipReader(path) as reader:
        frames = [f.rgb() for f in reader.frames()]
    assert len(frames) / float(info.rate) == pytest.approx(played, abs=1e-9)  # 1.5 s
    assert len(frames) == feed.recorded == 15
    # frame k of the recording (at k / 10 s) is the frame on screen then: each from its
    # capture's slot round(10 t), a frame within a filled slot (0.32 s) from the next one
    slots = [0, 0, 1, 2, 3, 3, 3, 3, 3, 4, 4, 4, 4, 4, 5]
    for k, frame in enumerate(frames):
        assert abs(int(frame[..., 0].mean()) - shown[slots[k]]) <= 3, k  # lossy H.264
