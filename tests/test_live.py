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


# --------------------------------------------------------------------------- the live layers


@pytest.fixture(scope="module")
def display() -> None:
    import os

    try:
        from elasticgl.apps.preview.window import display_problem
    except ImportError as exc:  # pragma: no cover - without the preview extra
        problem: str | None = f"cannot import the window: {exc}"
    else:
        problem = display_problem()
    if problem is not None:
        if os.environ.get("ELASTICGL_REQUIRE_WINDOW"):
            pytest.fail(f"ELASTICGL_REQUIRE_WINDOW is set but no window can open: {problem}")
        pytest.skip(problem)


#: The face's shift (pixels, to the left) in each frame of :func:`_face_clip`: still, gone
#: for one frame (the tracker searches again: a new shot), then held 6 px to the left.
SHIFTS = [0, 0, 0, None, *([6] * 6)]
#: The photo's scale in the clip and the clip's corner in the scaled photo.
SCALE, CORNER = 320 / 512, (40, 40)


def _face_clip(path, shifts=SHIFTS):
    """The bundled hopper at 240x240 around the face, shifted by ``shifts`` (None: a
    grey frame), lossless at 10 fps; its frames."""
    from PIL import Image

    from elasticgl.io.clip import write_clip
    from elasticgl.resources import data_dir

    photo = Image.open(data_dir() / "hopper.jpg").convert("RGB")
    src = np.asarray(photo.resize((320, 375), Image.Resampling.LANCZOS))
    x0, y0 = CORNER
    images = [
        np.full((240, 240, 3), 128, np.uint8)
        if k is None
        else np.ascontiguousarray(src[y0 : y0 + 240, x0 + k : x0 + k + 240])
        for k in shifts
    ]
    write_clip(path, images, rate=10, lossless=True)
    return images


class _KnownFace:
    """A detector that knows the face of each frame of :func:`_face_clip`: the bundled
    landmarks moved as the frame was (dlib's points on this small crop move by pixels
    when the search's box does, which would hide what the layers do)."""

    def __init__(self, images, shifts=SHIFTS):
        from elasticgl.face.landmarks import sample_landmarks

        base = sample_landmarks("hopper") * SCALE - np.array(CORNER, float)
        self.points = {
            im.tobytes(): None if k is None else base - (k, 0.0)
            for im, k in zip(images, shifts, strict=True)
        }

    def detect(self, image, *, upsample=None):
        points = self.points[np.ascontiguousarray(image).tobytes()]
        if points is None:
            return []
        x0, y0 = points.min(axis=0)
        x1, y1 = points.max(axis=0)
        return [(points, (int(x0), int(y0), int(x1), int(y1)))]

    def predict(self, image, box):
        return self.points[np.ascontiguousarray(image).tobytes()]


def _live_frames(clip, count, options=None, *, detector=None, then=None, anchor_every=8):
    """The first ``count`` frames ``preview --source`` shows of ``clip`` (as its CLI opens
    it: the reference shown first), one a source frame, with ``options`` (the window's:
    mouth, creases; and ``no_detail``); with ``then``, one more frame after ``then(model)``
    (the last source frame again, as a slider's change shows it); ``anchor_every``: the
    tracker's (0: the detector looks only to start a track); (frames, the feed), the
    feed's ``uploads`` counting the pipeline's detail and crease-map uploads."""
    from elasticgl.apps.preview.live import ClipSource, LiveFace, LiveFeed
    from elasticgl.apps.preview.window import Window
    from elasticgl.face.track import DlibDetector, FaceTracker

    options = dict(options or {})
    no_detail = options.pop("no_detail", False)
    clock = _Clock()
    source = ClipSource(clip, clock=clock, loop=False)
    found = DlibDetector() if detector is None else detector
    tracker = FaceTracker(found, fps=10.0, anchor_every=anchor_every)
    face = LiveFace(tracker, fps=10.0)
    while face.reference is None:
        face.update(source.read())
    window = Window(
        face.reference_frame,
        preset="happy",
        landmarks=face.reference,
        visible=False,
        vsync=False,
        clock=clock,
        **options,
    )
    window.app.model.detail_enabled = not no_detail
    feed = LiveFeed(source, face, first=face.reference_frame, clock=clock)
    window.app.live = feed
    uploads = {"detail": 0, "creases": 0}
    feed.uploads = uploads  # type: ignore[attr-defined]
    for name in uploads:
        inner = getattr(window.pipeline, f"set_{name}")

        def counted(*args, _inner=inner, _name=name, **kwargs):
            uploads[_name] += 1
            return _inner(*args, **kwargs)

        setattr(window.pipeline, f"set_{name}", counted)
    shown = []
    try:
        while len(shown) < count:
            window.frame()
            shown.append(np.array(window.pipeline.read()[..., :3]))
            clock.t += 0.1
        if then is not None:
            then(window.app.model)
            window.frame()
            shown.append(np.array(window.pipeline.read()[..., :3]))
    finally:
        window.close()
        feed.close()
    return shown, feed


def test_the_first_live_frame_is_render_of_it_with_its_layers(display, tmp_path):
    """The first frame shown (the first with a face) equals ``elasticgl render`` of that
    frame with the same options (happy: detail, open mouth, creases; the face's fade), within
    1 level (the same GPU passes on the same arrays: the layers are made by jobs/shot.py's
    code instead of the render's; 0 measured); that render differs from the warp alone in the mouth,
    so the layers are in it; and with the creases slider at 0 the frame is render's with
    ``--creases 0``."""
    pytest.importorskip("dlib", reason="dlib is not installed (the elasticgl[landmarks] extra)")
    from elasticgl.apps.cli.command import main
    from elasticgl.face.landmark_files import save_landmarks
    from elasticgl.io.images import read_image, write_image

    clip = tmp_path / "clip.mkv"
    images = _face_clip(clip)
    (live, flat), feed = _live_frames(clip, 1, then=lambda model: setattr(model, "creases", 0))
    assert feed.layers.made == {"detail": 1, "mouth": 1, "creases": 1}
    write_image(tmp_path / "f0.png", images[0])
    assert feed.face.reference is not None
    save_landmarks(tmp_path / "f0.json", feed.face.reference)
    base = ["render", str(tmp_path / "f0.png"), "--preset", "happy"]
    base += ["--landmarks", str(tmp_path / "f0.json")]
    assert main([*base, "-o", str(tmp_path / "r.png")]) == 0
    rendered = read_image(tmp_path / "r.png")[..., :3]
    diff = np.abs(live.astype(int) - rendered.astype(int))
    assert diff.max() <= 1, diff.max()
    # the creases slider acts live: at 0 the frame is render's with --creases 0
    assert main([*base, "--creases", "0", "-o", str(tmp_path / "c.png")]) == 0
    no_creases = read_image(tmp_path / "c.png")[..., :3]
    assert np.abs(flat.astype(int) - no_creases.astype(int)).max() <= 1
    assert np.abs(rendered.astype(int) - no_creases.astype(int)).max() > 20
    warp = [*base, "--no-detail", "--mouth", "closed", "--creases", "0"]
    assert main([*warp, "-o", str(tmp_path / "w.png")]) == 0
    alone = read_image(tmp_path / "w.png")[..., :3]
    mouth = (slice(150, 190), slice(85, 155))  # the parted lips of the 240 px crop
    assert np.abs(rendered[mouth].astype(int) - alone[mouth].astype(int)).max() > 60


def test_live_layers_move_with_the_head_and_are_made_again_after_a_loss(display, tmp_path):
    """After a frame without a face the tracker searches again: the mouth and crease
    layers are made again on that frame (the detail is made once, on the reference); each
    layer is moved once per still stretch and then held; the detail and the crease map are
    moved on the GPU, so the detail is uploaded once and each track's crease map twice (its
    first frame's, cut to the frame as ``render`` makes it; then the map the GPU moves),
    however many frames move; and the frame shown, its face 6 px to the left, is the first
    one's moved 6 px: the motion is a whole number of pixels, so the moved layers and
    vectors resample nothing (within 2 levels: the face's fade and the GPU's sampling,
    the bilinear taps falling on texel centres)."""
    clip = tmp_path / "clip.mkv"
    images = _face_clip(clip)
    known = _KnownFace(images)
    shown, feed = _live_frames(clip, len(SHIFTS), detector=known)
    assert feed.face.no_face == 1 and feed.face.shot == 2
    assert feed.layers.made == {"detail": 1, "mouth": 2, "creases": 2}
    # moved once per still stretch (the reference's, the shifted one's), then held
    assert feed.layers.moves == {"detail": 2, "mouth": 2, "creases": 2}
    # the second track's first frame has no motion (its map as made), the rest move it
    assert feed.uploads == {"detail": 1, "creases": 2}
    first, last = shown[0].astype(int), shown[-1].astype(int)
    inner = (slice(0, 240), slice(0, 234))
    diff = np.abs(first[:, 6:][inner] - last[:, :-6][inner])
    assert diff.max() <= 2, (diff.mean(), diff.max())
    # and the moved layers are there: the last frame is far from its warp alone
    alone, _ = _live_frames(
        clip, len(SHIFTS), {"mouth": "closed", "creases": 0.0, "no_detail": True}, detector=known
    )
    mouth = (slice(150, 190), slice(80, 150))
    assert np.abs(last[mouth] - alone[-1][mouth].astype(int)).max() > 60


#: A face that moves within one track: still, then 6 px to the left and held there (the
#: causal filter settles on the new place within a pixel's tenth by the last frame).
MOVES = [0, 0, 0, *([6] * 14)]


def test_the_crease_map_and_the_detail_move_on_the_gpu_within_a_track(display, tmp_path):
    """The face moves 6 px within one track: the crease map made on the track's first frame
    is uploaded once more (its centres in its own pixels) and moved on the GPU, as the
    detail is (uploaded once), and the last frame shown is the first one's moved 6 px:
    within 2 levels but on the folds' edges (under 1 % of the pixels, at most 24 levels,
    0.1 on average; measured 0.4 %, 18, 0.053), where main's CPU move of the crease map
    (Pillow's resampling, uploaded per move) measured the same on this clip (0.053, 18):
    the move of the map, not the GPU's sampling of it. The mouth is closed here: its
    interior, moved on the CPU, is checked across a new track above."""
    clip = tmp_path / "clip.mkv"
    images = _face_clip(clip, MOVES)
    known = _KnownFace(images, MOVES)
    shown, feed = _live_frames(
        clip, len(MOVES), {"mouth": "closed"}, detector=known, anchor_every=0
    )
    assert feed.face.shot == 1 and feed.layers.made == {"detail": 1, "mouth": 0, "creases": 1}
    motion = feed.face.motion()  # the filter has settled: 6 px within 0.002
    assert motion is not None and abs(motion.t[0] + 6.0) < 0.002 and abs(motion.t[1]) < 1e-6
    assert feed.uploads == {"detail": 1, "creases": 2}
    first, last = shown[0].astype(int), shown[-1].astype(int)
    inner = (slice(0, 240), slice(0, 234))
    diff = np.abs(first[:, 6:][inner] - last[:, :-6][inner])
    off = diff.max(axis=2) > 2  # the pixels more than 2 levels off: on the folds' edges
    assert diff.mean() < 0.1 and off.mean() < 0.01 and diff.max() <= 24, (
        diff.mean(),
        off.mean(),
        diff.max(),
    )
    # and the moved layers are there: the last frame is far from its warp alone
    alone, _ = _live_frames(
        clip,
        len(MOVES),
        {"mouth": "closed", "creases": 0.0, "no_detail": True},
        detector=known,
        anchor_every=0,
    )
    assert np.abs(last - alone[-1].astype(int)).max() > 40


def test_preview_live_honours_the_layer_options(display, tmp_path, capsys):
    """``preview --source`` with ``--mouth closed --creases 0 --no-detail`` records the warp
    alone: its first recorded frame is ``render``'s with those options (within H.264's
    loss: mean under 4 levels) and far from the defaults' in the mouth."""
    pytest.importorskip("dlib", reason="dlib is not installed (the elasticgl[landmarks] extra)")
    from elasticgl.apps.cli.command import main
    from elasticgl.io.clip import ClipReader
    from elasticgl.io.images import read_image, write_image

    from elasticgl.io.clip import write_clip

    images = _face_clip(tmp_path / "moving.mkv")
    clip = tmp_path / "clip.mkv"  # the face still: whichever frame the window opens on
    write_clip(clip, [images[0]] * 10, rate=10, lossless=True)
    alone = ["--mouth", "closed", "--creases", "0", "--no-detail"]
    record = tmp_path / "rec.mp4"
    args = ["preview", "--source", str(clip), "--seconds", "1", "--record", str(record)]
    assert main([*args, "--size", "640x400", *alone]) == 0
    with ClipReader(record) as reader:
        first = next(iter(reader.frames())).rgb().astype(int)
    write_image(tmp_path / "f0.png", images[0])
    base = ["render", str(tmp_path / "f0.png"), "--preset", "happy"]
    assert main([*base, *alone, "-o", str(tmp_path / "w.png")]) == 0
    assert main([*base, "-o", str(tmp_path / "d.png")]) == 0
    warp = read_image(tmp_path / "w.png")[..., :3].astype(int)
    layers = read_image(tmp_path / "d.png")[..., :3].astype(int)
    assert np.abs(first - warp).mean() < 4.0  # H.264, 4:2:0 chroma: 2.4 measured
    mouth = (slice(150, 190), slice(85, 155))
    assert (
        np.abs(first[mouth] - layers[mouth]).mean() > 3 * np.abs(first[mouth] - warp[mouth]).mean()
    )


def test_preview_mouth_photo_is_checked_before_the_window(tmp_path, capsys):
    from elasticgl.apps.cli.command import main

    missing = tmp_path / "open.png"
    assert main(["preview", "--mouth", str(missing)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("elasticgl: error: preview --mouth takes auto, closed, procedural")
    assert "(a PHOTO with --camera / --source)" in err and err.count("\n") == 1
    clip = tmp_path / "clip.mkv"
    _clip(tmp_path, frames=2)
    assert main(["preview", "--source", str(clip), "--mouth", str(missing)]) == 2
    err = capsys.readouterr().err
    assert str(missing) in err and err.count("\n") == 1 and "Traceback" not in err
