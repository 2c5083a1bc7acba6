"""Animation: frames of a timeline, streamed into videos (elasticgl.animate, ``animate`` CLI).

The face is the bundled sample cropped to its face and box-filtered to 96x112, with its
landmarks mapped the same way, so that every test renders in milliseconds.
"""

from __future__ import annotations

import gc
import os
import signal
import subprocess
import sys
import time
import tracemalloc
import weakref
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from elasticgl import animate
from elasticgl.animate import (
    FrameRenderer,
    expression_at,
    frames,
    place_presets,
    render_animation,
    write_frames,
)
from elasticgl.apps.cli.command import main
from elasticgl.errors import UserError
from elasticgl.face.landmarks import sample_landmarks, save_landmarks
from elasticgl.resources import data_dir
from elasticgl.io.timeline import Key, Timeline
from elasticgl.io.video import open_video, read_frames

pytestmark = pytest.mark.gl

#: The crop of the sample (x0, y0, x1, y1) and the size it is scaled to: 0.4x.
CROP = (150, 110, 390, 390)
SIZE = (96, 112)
FPS = 12

#: Mean absolute error (8-bit levels) allowed between a decoded frame and the frame that
#: was encoded. Measured on this 96x112 face: MP4 (H.264 crf 18, yuv420p) 3.3-3.7 (most of
#: it the 2x2 chroma subsampling of a small, detailed image), GIF (256 colours) ~3.1.
TOLERANCE = {"mp4": 5.0, "gif": 4.5}


@pytest.fixture(scope="module")
def face():
    """(image uint8 (112, 96, 3), landmarks (68, 2)): the sample's face at 0.4x."""
    with Image.open(data_dir() / "hopper.jpg") as img:
        small = img.convert("RGB").resize(SIZE, Image.BOX, box=CROP)
    scale = SIZE[0] / (CROP[2] - CROP[0])
    points = (sample_landmarks("hopper") - np.array(CROP[:2])) * scale
    return np.asarray(small, dtype=np.uint8).copy(), points


@pytest.fixture
def face_files(tmp_path, face):
    """The face and its landmarks as files, for the CLI."""
    image, points = face
    Image.fromarray(image).save(tmp_path / "face.png")
    save_landmarks(tmp_path / "face.landmarks.json", points, image="face.png", source="test")
    return tmp_path / "face.png", tmp_path / "face.landmarks.json"


def mae(a, b) -> float:
    return float(np.abs(a.astype(np.int16) - b.astype(np.int16)).mean())


def leftovers(folder):
    """Temporary files or folders the writers leave (their names start with '.')."""
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def happy_once(duration=1.0, ease="smoothstep"):
    return Timeline.from_presets(["happy"], duration=duration, ease=ease)


def still(gl, image, placed, weights):
    """The still render of the union at ``weights`` (the reference for a frame)."""
    e = expression_at(placed, weights)
    return gl.render(image, e.controls, detail=e.detail)


# --- frames ----------------------------------------------------------------------------------


def test_first_frame_is_neutral_last_is_the_still(gl, face):
    image, points = face
    timeline = happy_once()
    out = list(frames(image, timeline, fps=FPS, landmarks=points, renderer=gl))
    assert len(out) == timeline.frame_count(FPS) == 12  # 1 s at 12 fps
    assert all(f.dtype == np.uint8 and f.shape == image.shape for f in out)
    np.testing.assert_array_equal(out[0], image)
    placed = place_presets(["happy"], points)
    assert placed["happy"].detail is not None  # the bundled happy has a detail photo
    reference = gl.render(image, placed["happy"].controls, detail=placed["happy"].detail)
    np.testing.assert_array_equal(out[-1], reference)


@pytest.mark.parametrize("ease", ["linear", "smoothstep", "ease-in", "ease-out", "ease-in-out"])
def test_frames_move_monotonically(gl, face, ease):
    image, points = face
    out = frames(image, happy_once(ease=ease), fps=FPS, landmarks=points, renderer=gl)
    distance = [mae(f, image) for f in out]
    assert distance[0] == 0.0
    steps = np.diff(distance)
    assert np.all(steps >= 0), distance  # never back towards the neutral face
    assert 0 < distance[len(distance) // 2] < distance[-1], distance


def test_blend_is_the_weighted_union(face):
    """E6: each preset's d0 times its weight, all vectors together; detail at its weight."""
    _, points = face
    placed = place_presets(["happy", "sad"], points)
    e = expression_at(placed, {"neutral": 0.0, "happy": 0.25, "sad": 0.75})
    happy, sad = placed["happy"].controls, placed["sad"].controls
    assert e.controls == tuple(c.scaled(0.25) for c in happy) + tuple(c.scaled(0.75) for c in sad)
    assert e.detail.strength == pytest.approx(placed["happy"].detail.strength * 0.25)
    assert expression_at(placed, {"neutral": 1.0, "happy": 0.0}).controls == ()


def test_negative_weight_reverses_the_vectors(gl, face):
    image, points = face
    placed = place_presets(["happy"], points)
    e = expression_at(placed, {"happy": -0.5})
    assert e.detail is None
    for c, r in zip(placed["happy"].controls, e.controls, strict=True):
        assert r.d0 == pytest.approx(0.5 * c.d0)
        np.testing.assert_allclose(r.direction, -np.array(c.direction), atol=1e-12)
    timeline = Timeline([Key(1.0, "happy", intensity=-0.5, ease="linear")])
    last = list(frames(image, timeline, fps=4, landmarks=points, renderer=gl))[-1]
    np.testing.assert_array_equal(last, gl.warp(image, e.controls))


def test_renderer_stays_consistent(gl, face):
    """After an animation the caller's renderer renders stills as a fresh one does."""
    image, points = face
    placed = place_presets(["happy"], points)["happy"]
    before = gl.render(image, placed.controls, detail=placed.detail)
    list(frames(image, happy_once(0.5), fps=FPS, presets={"happy": placed}, renderer=gl))
    after = gl.render(image, placed.controls, detail=placed.detail)
    np.testing.assert_array_equal(before, after)


def test_other_renders_between_frames(gl, face):
    """The caller may use the renderer between frames (another image, another detail)."""
    image, points = face
    timeline = happy_once(0.5)
    placed = place_presets(["happy"], points)
    other = place_presets(["happy"], points)["happy"]  # another detail spec object
    clean = list(frames(image, timeline, fps=FPS, presets=placed, renderer=gl))
    mixed = []
    for frame in frames(image, timeline, fps=FPS, presets=placed, renderer=gl):
        mixed.append(frame)
        gl.warp(np.zeros((40, 30, 3), np.uint8), ())
        gl.render(image[::-1].copy(), other.controls, detail=other.detail)
    for a, b in zip(clean, mixed, strict=True):
        np.testing.assert_array_equal(a, b)


def test_frame_renderer_renders_again_when_overwritten(gl, face):
    image, points = face
    placed = place_presets(["happy"], points)
    source = FrameRenderer(gl, image, placed)
    source.submit({"happy": 1.0})
    gl.warp(np.zeros((40, 30, 3), np.uint8), ())  # overwrites the pipeline's output
    np.testing.assert_array_equal(source.read(), still(gl, image, placed, {"happy": 1.0}))


def test_presets_need_landmarks(face):
    image, _ = face
    with pytest.raises(UserError, match="needs the face's landmarks"):
        frames(image, happy_once(), fps=FPS)
    with pytest.raises(UserError, match="unknown preset 'nope'"):
        frames(image, Timeline.from_presets(["nope"], duration=1), fps=FPS, landmarks=face[1])
    with pytest.raises(UserError, match="fps"):
        frames(image, happy_once(), fps=0, landmarks=face[1])


# --- memory ----------------------------------------------------------------------------------


def test_generator_keeps_no_frames(gl, face):
    image, points = face
    timeline = happy_once(duration=5.0)  # 60 frames
    refs = []
    for frame in frames(image, timeline, fps=FPS, landmarks=points, renderer=gl):
        refs.append(weakref.ref(frame))
        del frame
    gc.collect()
    assert len(refs) == 60
    assert sum(r() is not None for r in refs) == 0


def test_memory_does_not_grow_with_frames(gl, face, tmp_path):
    """Traced memory (NumPy's buffers included) stays flat while 150 frames stream to a GIF."""
    image, points = face
    frame_bytes = image.nbytes
    marks = {}

    def sampled(stream):
        for i, frame in enumerate(stream):
            yield frame
            del frame
            if i == 10:
                gc.collect()
                marks["start"] = tracemalloc.get_traced_memory()[0]
                tracemalloc.reset_peak()
        gc.collect()
        marks["end"], marks["peak"] = tracemalloc.get_traced_memory()

    stream = frames(image, happy_once(duration=12.5), fps=FPS, landmarks=points, renderer=gl)
    tracemalloc.start()
    try:
        with open_video(tmp_path / "m.gif", fps=FPS) as writer:
            assert write_frames(writer, sampled(stream)) == 150
    finally:
        tracemalloc.stop()
    assert marks["end"] - marks["start"] < 4 * frame_bytes, marks
    assert marks["peak"] - marks["start"] < 32 * frame_bytes, marks  # per-frame temporaries


# --- formats ---------------------------------------------------------------------------------


def test_mp4_round_trip(gl, face, tmp_path):
    image, points = face
    timeline = happy_once()
    out = tmp_path / "happy.mp4"
    n = render_animation(image, timeline, out, fps=FPS, landmarks=points, renderer=gl)
    decoded = read_frames(out)
    assert n == len(decoded) == round(timeline.duration * FPS)
    assert all(f.shape == image.shape for f in decoded)
    placed = place_presets(["happy"], points)["happy"]
    reference = gl.render(image, placed.controls, detail=placed.detail)
    assert mae(decoded[0], image) < TOLERANCE["mp4"]
    assert mae(decoded[-1], reference) < TOLERANCE["mp4"]
    assert mae(decoded[-1], image) > mae(decoded[-1], reference) + 2.0
    exact = list(frames(image, timeline, fps=FPS, landmarks=points, renderer=gl))
    assert max(mae(d, e) for d, e in zip(decoded, exact, strict=True)) < TOLERANCE["mp4"]
    assert leftovers(tmp_path) == []


@pytest.mark.parametrize("ext", [".gif", ".webp", ".apng", ".png"])
def test_pillow_formats(gl, face, tmp_path, ext):
    image, points = face
    timeline = Timeline.from_presets(["happy"], duration=1.0, loop="ping-pong")
    exact = list(frames(image, timeline, fps=FPS, landmarks=points, renderer=gl))
    out = tmp_path / f"a{ext}"
    n = render_animation(image, timeline, out, fps=FPS, landmarks=points, renderer=gl)
    decoded = read_frames(out)
    assert n == len(decoded) == len(exact) == 12
    for d, e in zip(decoded, exact, strict=True):
        assert d.shape == e.shape
        if ext == ".gif":
            assert mae(d, e) < TOLERANCE["gif"]
        else:  # lossless WebP and APNG
            np.testing.assert_array_equal(d, e)
    with Image.open(out) as img:  # ping-pong loops forever
        assert img.info.get("loop") == 0
    assert leftovers(tmp_path) == []


def test_folder_frames_equal_stills(gl, face, tmp_path):
    """Each PNG is exactly the still render of that instant's union (detail included)."""
    image, points = face
    timeline = Timeline(
        [Key(0.5, "happy", ease="ease-out"), Key(1.0, "sad", 0.8, ease="linear")], hold=0.25
    )
    n = render_animation(
        image, timeline, str(tmp_path / "frames") + "/", fps=8, landmarks=points, renderer=gl
    )
    files = sorted((tmp_path / "frames").iterdir())
    assert n == len(files) == timeline.frame_count(8) == 10
    placed = place_presets(timeline.presets, points)
    for t, file in zip(timeline.frame_times(8), files, strict=True):
        with Image.open(file) as img:
            frame = np.asarray(img.convert("RGB"))
        np.testing.assert_array_equal(frame, still(gl, image, placed, timeline.weights(t)))


# --- nothing lost ----------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["out.mp4", "out.gif", "frames/"])
def test_failure_mid_stream_leaves_nothing(gl, face, tmp_path, monkeypatch, name):
    image, points = face
    target = tmp_path / name.rstrip("/")
    if name.endswith("/"):
        target.mkdir()  # an existing empty folder is replaced only by a complete one
    else:
        target.write_bytes(b"the old video")
    real_read = FrameRenderer.read
    calls = []

    def failing_read(self):
        calls.append(1)
        if len(calls) == 5:
            raise RuntimeError("injected failure at frame 5")
        return real_read(self)

    monkeypatch.setattr(FrameRenderer, "read", failing_read)
    with pytest.raises(RuntimeError, match="injected"):
        render_animation(
            image, happy_once(), str(tmp_path / name), fps=FPS, landmarks=points, renderer=gl
        )
    assert len(calls) == 5
    assert leftovers(tmp_path) == []
    if name.endswith("/"):
        assert list(target.iterdir()) == []
    else:
        assert target.read_bytes() == b"the old video"


def _wait_for_frames(folder, proc, size=30_000, timeout=60.0):
    """Wait until the writer's temporary file holds ``size`` bytes (a few frames)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        temps = [folder / name for name in leftovers(folder)]
        if any(p.is_file() and p.stat().st_size > size for p in temps):
            return
        if proc.poll() is not None:
            pytest.fail(f"the command ended before writing: {proc.communicate()}")
        time.sleep(0.02)
    pytest.fail("no frames were written")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupt_leaves_nothing(face_files, sig):
    image, points = face_files
    folder = image.parent
    out = folder / "out.gif"
    out.write_bytes(b"the old video")
    cmd = [sys.executable, "-m", "elasticgl", "animate", str(image), "--landmarks", str(points)]
    cmd += ["--preset", "happy", "--duration", "60", "--fps", "24", "-o", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _wait_for_frames(folder, proc)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1] == "elasticgl: interrupted"
    assert "Traceback" not in err
    assert leftovers(folder) == []
    assert out.read_bytes() == b"the old video"


# --- CLI -------------------------------------------------------------------------------------


def test_cli_writes_mp4(face_files, capsys):
    image, points = face_files
    out = image.parent / "happy.mp4"
    args = ["animate", str(image), "--landmarks", str(points), "--preset", "happy"]
    assert main([*args, "--duration", "0.5", "--fps", "10", "-o", str(out)]) == 0
    decoded = read_frames(out)
    assert len(decoded) == 5 and decoded[0].shape == (112, 96, 3)
    err = capsys.readouterr().err  # no bar when stderr is not a terminal: the wrote line only
    assert err.startswith("wrote ") and err.count("\n") == 1


def test_cli_sample_and_timeline_file(tmp_path):
    """No IMAGE: the bundled sample (its landmarks bundled too); a --timeline file."""
    (tmp_path / "t.toml").write_text(
        'version = 1\nloop = "ping-pong"\nfps = 4\n\n[[key]]\nt = 0.5\npreset = "happy"\n'
    )
    out = tmp_path / "t.webp"
    assert main(["animate", "--timeline", str(tmp_path / "t.toml"), "-o", str(out)]) == 0
    decoded = read_frames(out)
    assert len(decoded) == 4  # ping-pong of 0.5 s: 1 s at the file's 4 fps
    assert decoded[0].shape == (600, 512, 3)


def test_cli_help_says_nothing_is_lost(capsys):
    with pytest.raises(SystemExit):
        main(["animate", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "written to a temporary file beside it and renamed when complete" in text
    assert "an existing OUT is replaced only by a complete new one" in text


@pytest.mark.parametrize(
    ("extra", "output", "message"),
    [
        (["--duration", "0"], "o.mp4", "--duration must be a finite number of seconds > 0"),
        (["--duration", "-1"], "o.gif", "--duration must be"),
        (["--fps", "0"], "o.gif", "--fps must be a finite number > 0"),
        (["--fps", "-5"], "o.gif", "--fps must be"),
        (["--ease", "bouncy"], "o.gif", "unknown ease 'bouncy'"),
        (["--loop", "twice"], "o.gif", "unknown loop 'twice'"),
        ([], "o.avi", "unknown output extension '.avi'"),
        ([], "missing/o.gif", "does not exist"),
        (["--timeline", "t.toml"], "o.gif", "give --preset/--au or --timeline, not both"),
    ],
)
def test_cli_bad_arguments(face_files, capsys, monkeypatch, extra, output, message):
    image, points = face_files
    folder = image.parent
    monkeypatch.chdir(folder)
    monkeypatch.setattr(animate, "FrameRenderer", None)  # rendering must not start
    args = ["animate", str(image), "--landmarks", str(points), "--preset", "happy"]
    assert main([*args, *extra, "-o", output]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("elasticgl: error: "), err
    assert message in err
    assert leftovers(folder) == []


def test_cli_unwritable_folder(face_files, capsys, monkeypatch):
    image, points = face_files

    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied")

    import elasticgl.io.images as images

    monkeypatch.setattr(images, "_create_exclusive", refuse)
    monkeypatch.setattr(animate, "FrameRenderer", None)
    args = ["animate", str(image), "--landmarks", str(points), "--preset", "happy"]
    assert main([*args, "-o", str(image.parent / "o.gif")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot write in folder" in err


@pytest.mark.parametrize("ext", [".mp4", ".webm"])
def test_cli_pyav_missing(face_files, capsys, monkeypatch, ext):
    image, points = face_files
    monkeypatch.setitem(sys.modules, "av", None)  # `import av` raises ImportError
    monkeypatch.setattr(animate, "FrameRenderer", None)
    args = ["animate", str(image), "--landmarks", str(points), "--preset", "happy"]
    assert main([*args, "-o", str(image.parent / f"o{ext}")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pip install 'elasticgl[video]'" in err
    assert leftovers(image.parent) == []


def test_cli_refuses_to_overwrite_the_input(face_files, capsys):
    image, points = face_files
    gif = image.parent / "face.gif"
    Image.open(image).save(gif)
    args = ["animate", str(gif), "--landmarks", str(points), "--preset", "happy", "-o", str(gif)]
    assert main(args) == 2
    assert "refusing to overwrite the input" in capsys.readouterr().err


def test_output_file_is_complete_or_absent(face_files):
    """A finished run leaves exactly OUT in the folder, nothing else."""
    image, points = face_files
    before = set(os.listdir(image.parent))
    args = ["animate", str(image), "--landmarks", str(points), "--preset", "happy"]
    assert (
        main([*args, "--duration", "0.25", "--fps", "8", "-o", str(image.parent / "o.apng")]) == 0
    )
    assert set(os.listdir(image.parent)) - before == {"o.apng"}


class _SlowWriter:
    """A writer stub: records each frame and the thread that wrote it, slowly."""

    def __init__(self, fail_at: int | None = None) -> None:
        import threading

        self.path = Path("stub.mp4")
        self.frames: list[int] = []
        self.threads: set[str] = set()
        self.in_flight = 0
        self.fail_at = fail_at
        self._threading = threading

    def write(self, frame: np.ndarray) -> None:
        import time

        self.in_flight += 1
        time.sleep(0.01)
        self.threads.add(self._threading.current_thread().name)
        if self.fail_at is not None and int(frame[0, 0, 0]) == self.fail_at:
            self.in_flight -= 1
            raise OSError(28, "No space left on device")
        self.frames.append(int(frame[0, 0, 0]))
        self.in_flight -= 1


def _numbered(n: int, log: list[str] | None = None):
    for k in range(n):
        if log is not None:
            log.append(f"render {k}")
        yield np.full((4, 4, 3), k, np.uint8)


def test_write_frames_encodes_on_a_worker_thread_in_order():
    writer = _SlowWriter()
    assert write_frames(writer, _numbered(6), progress=False) == 6
    assert writer.frames == list(range(6))
    assert writer.threads and all(t.startswith("elasticgl-encode") for t in writer.threads)


def test_write_frames_stops_on_a_write_error_and_on_a_render_error():
    writer = _SlowWriter(fail_at=2)
    stream = _numbered(6)
    with pytest.raises(OSError, match="No space"):
        write_frames(writer, stream, progress=False)
    assert writer.frames == [0, 1]
    assert stream.gi_frame is None  # the iterator was closed

    def broken():
        yield np.zeros((4, 4, 3), np.uint8)
        raise RuntimeError("render failed")

    writer = _SlowWriter()
    with pytest.raises(RuntimeError, match="render failed"):
        write_frames(writer, broken(), progress=False)
    assert writer.in_flight == 0 and writer.frames == [0]  # the write in flight finished


# --------------------------------------------------------------------------- fold checks


def test_key_folds_checks_each_preset_once_and_matches_per_key_checks(monkeypatch):
    from elasticgl.animate import expression_at, key_folds, place_presets
    from elasticgl.core.folds import find_folds

    points = sample_landmarks("hopper")
    placed = place_presets(("neutral", "happy", "sad"), points, detail=False)
    rng = np.random.default_rng(3)
    keys = [Key(0.0, "neutral")]
    for i in range(1, 40):
        keys.append(Key(i * 0.1, ("happy", "sad")[i % 2], float(rng.uniform(0.2, 3.5))))
    timeline = Timeline(keys)
    from elasticgl.core import folds

    calls = []
    real = folds.find_folds_scaled
    monkeypatch.setattr(
        folds, "find_folds_scaled", lambda *a, **k: calls.append(1) or real(*a, **k)
    )
    shape = (600, 512)
    found = key_folds(timeline, placed, shape)
    assert len(calls) == 2  # one batched check per preset, not 39
    # the reports are the one fold cache's: asked again (the CLI, a renderer), none is made
    assert key_folds(timeline, placed, shape) == found and len(calls) == 2
    t, _, report, controls = found[0]
    unit = expression_at(placed, {found[0][1]: 1.0}).controls
    assert folds.FOLDS.get(unit, shape, scale=timeline.weights(t)[found[0][1]]) is report
    expected = []
    for key in keys[1:]:
        controls = expression_at(placed, timeline.weights(key.t)).controls
        if find_folds(controls, shape, step=2.0).folds:
            expected.append(key.t)
    assert [t for t, *_ in found] == expected
    assert 0 < len(expected) < 39  # some keys fold, not all
    t, preset, report, controls = found[0]
    assert preset == keys[round(t * 10)].preset and report.culprits
    assert max(report.culprits) < len(controls)


def test_presets_are_placed_by_the_expression_builder(monkeypatch):
    """Each preset of a timeline is built once by build_expression (one face, intensity 1);
    a frame's weights then scale it, as the builder's intensity would."""
    from elasticgl.animate import expression_at, place_presets
    from elasticgl.core.controls import scale_controls
    from elasticgl.expression import ExpressionRequest, build_expression
    from elasticgl.face.presets import load_preset

    points = sample_landmarks("hopper")
    requests = []
    real = animate.build_expression
    monkeypatch.setattr(
        animate, "build_expression", lambda r, **k: requests.append(r) or real(r, **k)
    )
    placed = place_presets(("neutral", "happy", "sad", "happy"), points, detail=False)
    assert [r.presets[0][0].name for r in requests] == ["happy", "sad"]
    assert all(r.intensity == 1.0 and len(r.faces) == 1 for r in requests)
    assert placed["happy"].controls == load_preset("happy").place(points).controls
    # a key at intensity 0.6 renders what the builder gives at 0.6
    at = expression_at(placed, {"happy": 0.6}).controls
    built = build_expression(
        ExpressionRequest(
            presets=(("happy", 1.0),), faces=(points,), intensity=0.6, mouth="closed"
        ),
        shape=(600, 512),
    )
    assert at == scale_controls(placed["happy"].controls, 0.6)
    np.testing.assert_allclose(
        [c.d0 for c in at], [c.d0 for c in built.controls], rtol=1e-12, atol=1e-12
    )


# --- the mouth's opening, keyed (docs/mouth.md) ------------------------------------------------


def test_a_timeline_keys_the_mouth_opening(gl, face):
    """A key's ``opening`` scales the mouth layer on top of the weights: at opening 0 the
    lips stay together (the frame is the render of the vectors that move both sides), at 1
    the frame is the still of the open preset, and between them the opening grows."""
    image, points = face
    timeline = Timeline(
        [
            Key(0.0, "surprise", opening=0.0),
            Key(1.0, "surprise", opening=1.0, ease="linear"),
        ]
    )
    assert timeline.opening(0.0) == 0.0 and timeline.opening(1.0) == 1.0
    assert timeline.opening(0.25) == pytest.approx(0.25)
    out = list(
        frames(image, timeline, fps=3, landmarks=points, renderer=gl, detail=False, mouth="auto")
    )
    times = timeline.frame_times(3)
    assert len(out) == 3 and times[0] == 0.0 and times[-1] == 1.0
    from elasticgl.expression import ExpressionRequest, build_expression

    built = build_expression(
        ExpressionRequest(
            presets=(("surprise", 1.0),), faces=(points,), protect_face=False, use_detail=False
        ),
        shape=image.shape,
    )
    assert built.mouth is not None
    shut = gl.render(image, built.controls)
    opened = gl.render(image, built.controls, mouth=built.mouth)
    np.testing.assert_array_equal(out[0], shut)  # opening 0: the lips together
    np.testing.assert_array_equal(out[-1], opened)  # opening 1: the open still
    middle = built.mouth.scaled(timeline.opening(times[1]))
    np.testing.assert_array_equal(out[1], gl.render(image, built.controls, mouth=middle))
    assert 0 < mae(out[1], shut) < mae(out[2], shut)


def test_an_animation_takes_the_interior_its_preset_names_as_render_does(tmp_path, face):
    """A preset whose [mouth] table names its interior (source = "donor:open"): the clip's
    mouth layer has the source render gives the still (before, animate chose a donor by
    the opening's shape and ignored the table's)."""
    from types import SimpleNamespace

    from elasticgl.expression import ExpressionRequest, build_expression
    from elasticgl.resources import preset_dir

    image, points = face
    text = (preset_dir() / "happy.toml").read_text(encoding="utf-8")
    assert "[mouth]\njaw = 0.1\n" in text
    path = tmp_path / "named.toml"
    path.write_text(
        text.replace("[mouth]\njaw = 0.1\n", '[mouth]\njaw = 0.1\nsource = "donor:open"\n')
    )
    still = build_expression(
        ExpressionRequest(presets=((str(path), 1.0),), faces=(points,), use_detail=False),
        shape=image.shape,
    )
    assert still.mouths[0].source.label == "donor:open"
    placed = animate.place_presets([str(path)], points, detail=False, mouth=True)
    source = animate.FrameRenderer(
        SimpleNamespace(pipeline=None), image, placed, landmarks=points, mouth="auto"
    )
    _, layer = source._mouth_layer({str(path): 1.0})
    assert layer.source.label == "donor:open"
    # an explicit --mouth still wins over the table, as in render
    source = animate.FrameRenderer(
        SimpleNamespace(pipeline=None), image, placed, landmarks=points, mouth="procedural"
    )
    assert source._mouth_layer({str(path): 1.0})[1].source.label == "procedural"
