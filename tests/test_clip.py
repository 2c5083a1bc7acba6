"""``elasticgl video`` on a synthetic clip (elasticgl.jobs.clip, elasticgl.io.clip).

The clip: the bundled hopper portrait, 144 x 144 px around the face, lossless, 24 fps, 36
frames with a sine tone as AAC: still for 12 frames, then a smooth shift of (5, -4) px, a
roll of 6 degrees and a zoom of 6 % over 20 frames (about the frame's centre), then still
again; every frame with Gaussian sensor noise (sigma 2 levels). Each frame is the first
frame's picture moved by a known similarity, so the output can be checked against the
first frame's render moved the same way.
"""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from elasticgl.core.reference import bilinear_sample

pytest.importorskip("av", reason="PyAV is not installed (the elasticgl[video] extra)")
pytest.importorskip("dlib", reason="dlib is not installed (the elasticgl[landmarks] extra)")

pytestmark = pytest.mark.gl

SIZE = 144
FRAMES = 36
MOVE = (12, 32)  # the frames of the motion: still before, still after


def _bilinear(img: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """``img`` (H, W, C) sampled at pixel positions (xs, ys), edge-clamped (the reference's)."""
    return bilinear_sample(img, np.stack([xs, ys], axis=-1))


def motion(k: int) -> tuple[float, float, np.ndarray]:
    """(zoom, roll in radians, shift in px) of frame ``k``: p -> c + s R (p - c) + t."""
    u = float(np.clip((k - MOVE[0]) / (MOVE[1] - MOVE[0]), 0, 1))
    u = u * u * (3 - 2 * u)
    return 1 + 0.06 * u, np.radians(6 * u), np.array([5 * u, -4 * u])


def moved(img: np.ndarray, k: int) -> np.ndarray:
    """``img`` (frame coordinates, centre c = the frame's centre) moved by frame k's motion."""
    s, angle, t = motion(k)
    c = SIZE / 2
    jj, ii = np.mgrid[0:SIZE, 0:SIZE]
    px, py = ii + 0.5 - c - t[0], jj + 0.5 - c - t[1]
    ca, sa = np.cos(angle), np.sin(angle)
    return _bilinear(img, c + (ca * px + sa * py) / s, c + (-sa * px + ca * py) / s)


@pytest.fixture(scope="module")
def clip(tmp_path_factory) -> tuple[Path, list[np.ndarray]]:
    from PIL import Image

    from elasticgl.io.clip import write_clip
    from elasticgl.resources import data_dir

    photo = Image.open(data_dir() / "hopper.jpg").convert("RGB")
    src = np.asarray(photo.resize((256, 300), Image.Resampling.LANCZOS)).astype(np.float64)
    centre = np.array([134.0, 128.0])  # the face's centre in src: the frame's centre
    rng = np.random.default_rng(20261224)
    jj, ii = np.mgrid[0:SIZE, 0:SIZE]
    frames = []
    for k in range(FRAMES):
        s, angle, t = motion(k)
        px = ii + 0.5 - SIZE / 2 - t[0]
        py = jj + 0.5 - SIZE / 2 - t[1]
        ca, sa = np.cos(angle), np.sin(angle)
        qx = centre[0] + (ca * px + sa * py) / s
        qy = centre[1] + (-sa * px + ca * py) / s
        f = _bilinear(src, qx, qy) + rng.normal(0, 2.0, (SIZE, SIZE, 3))
        frames.append(np.clip(np.round(f), 0, 255).astype(np.uint8))
    path = tmp_path_factory.mktemp("clip") / "in.mkv"
    write_clip(path, frames, rate=24, tone=440.0, lossless=True)
    return path, frames


def _decoded(path: Path) -> list[np.ndarray]:
    from elasticgl.io.clip import ClipReader

    with ClipReader(path) as reader:
        return [f.rgb() for f in reader.frames()]


@pytest.fixture(scope="module")
def rendered(clip, tmp_path_factory) -> dict[str, Path]:
    from elasticgl.apps.cli.command import main

    out = {}
    variants = (
        ("smooth", []),  # the defaults: the detail, the mouth opening, the creases
        ("raw", ["--no-smooth"]),
        ("bare", ["--no-detail"]),
        ("closed", ["--mouth", "closed", "--creases", "0"]),
    )
    for name, extra in variants:
        path = tmp_path_factory.mktemp("out") / f"{name}.mkv"
        args = ["video", str(clip[0]), "-o", str(path), "--preset", "happy", "--lossless", "-q"]
        assert main([*args, *extra]) == 0
        out[name] = path
    return out


def test_the_input_is_what_the_test_says(clip):
    path, frames = clip
    decoded = _decoded(path)
    assert len(decoded) == FRAMES
    assert all(np.array_equal(a, b) for a, b in zip(decoded, frames, strict=True))


def test_frames_rate_timestamps_and_sound_are_kept(clip, rendered):
    import av

    from elasticgl.io.clip import ClipReader, probe_clip

    src, out = probe_clip(clip[0]), probe_clip(rendered["smooth"])
    assert (out.width, out.height, out.rate, out.audio) == (SIZE, SIZE, Fraction(24), ("aac",))
    with ClipReader(clip[0]) as a, ClipReader(rendered["smooth"]) as b:
        pts_in = [(f.pts, f.time) for f in a.frames()]
        pts_out = [(f.pts, f.time) for f in b.frames()]
    assert len(pts_out) == FRAMES and pts_out == pts_in
    assert src.time_base == out.time_base

    def packets(path):
        with av.open(str(path)) as c:
            return [(bytes(p), p.pts) for p in c.demux(audio=0) if p.dts is not None]

    audio_in, audio_out = packets(clip[0]), packets(rendered["smooth"])
    assert len(audio_in) > 20 and audio_out == audio_in  # the same bytes at the same times


def test_frame_0_equals_render_of_frame_0(clip, rendered, tmp_path):
    from elasticgl.apps.cli.command import main
    from elasticgl.io.images import read_image, write_image

    first = tmp_path / "frame0.png"
    write_image(first, clip[1][0])
    still, bare = tmp_path / "still.png", tmp_path / "bare.png"
    # video's defaults are render's: the mouth opens (docs/mouth.md), creases (docs/method.md
    # E7), the face's fade
    happy = ["render", str(first), "--preset", "happy"]
    assert main([*happy, "-o", str(still)]) == 0
    assert main([*happy, "--no-detail", "-o", str(bare)]) == 0
    out0 = _decoded(rendered["smooth"])[0]
    expected = read_image(still)
    assert np.abs(out0.astype(int) - expected).max() == 0  # the warp and the detail layer
    assert np.abs(out0.astype(int) - read_image(bare)).max() > 10  # the detail is there
    assert np.abs(out0.astype(int) - clip[1][0]).max() > 30  # and the expression is


def _footprint(out0: np.ndarray, in0: np.ndarray) -> np.ndarray:
    """Where the expression moved the first frame by more than 8 levels."""
    return np.abs(out0.astype(float) - in0).max(axis=2) > 8


def _temporal_noise(frames: list[np.ndarray], where: np.ndarray, span: slice) -> float:
    """Mean over ``where`` of each pixel's standard deviation over the frames of ``span``."""
    stack = np.stack(frames[span]).astype(np.float64)
    return float(stack.std(axis=0).mean(axis=2)[where].mean())


def test_the_still_stretches_add_no_temporal_noise(clip, rendered):
    frames = clip[1]
    out = _decoded(rendered["smooth"])
    raw = _decoded(rendered["raw"])
    where = _footprint(out[0], frames[0])
    assert where.sum() > 2000
    for span in (slice(0, MOVE[0]), slice(MOVE[1], FRAMES)):
        noise_in = _temporal_noise(frames, where, span)
        # the expression's pixels are the input's, warped by vectors that do not move:
        # no more noise than the input has (bilinear sampling averages a little away)
        assert _temporal_noise(out, where, span) <= noise_in, span
    # the check sees jitter: vectors placed on each frame's raw landmarks add noise
    assert _temporal_noise(raw, where, slice(0, MOVE[0])) > 1.4 * _temporal_noise(
        frames, where, slice(0, MOVE[0])
    )


def test_the_moving_stretch_is_the_first_render_moved(clip, rendered, renderer):
    """Frame k against frame 0's output moved by frame k's known motion (bilinear), over
    the expression's footprint moved with it (the detail layer moved too): the output's
    error is the input's own
    (the noise of two frames and the sampling, about 1.9 levels) plus what the landmark
    motion misses on this small face (at most about 2 levels here, measured; the
    detector's points lag a zoom and shift of the face inside a kept box by about 1 px).
    With the mouth closed and no creases: the open mouth's teeth edge turns that 1 px into
    3.3 levels mid-motion (1.0 once still), so the layers' own motion is checked with the
    exact motion in tests/test_shot.py."""
    frames = clip[1]
    out = _decoded(rendered["closed"])
    bare = _decoded(rendered["bare"])  # the warp alone, for the check's own check below
    where0 = _footprint(out[0], frames[0]).astype(np.float64)[..., None]
    ref_in, ref_out = frames[0].astype(np.float64), out[0].astype(np.float64)
    # the same vectors as frame 0 on every frame (the head's motion ignored): the check
    # must fail that
    from elasticgl.face.presets import load_preset
    from elasticgl.face.track import DlibDetector

    ((points, _box),) = DlibDetector().detect(frames[0])
    controls = load_preset("happy").place(points, use_detail=False).controls
    worst = 0.0
    for k in range(MOVE[0] + 4, FRAMES, 4):
        where = moved(where0, k)[..., 0] > 0.5
        where[:12], where[-12:], where[:, :12], where[:, -12:] = False, False, False, False
        err_in = np.abs(frames[k] - moved(ref_in, k)).mean(axis=2)[where].mean()
        err_out = np.abs(out[k] - moved(ref_out, k)).mean(axis=2)[where].mean()
        assert err_in < 2.5  # the clip is what it says: frame k is frame 0 moved
        assert err_out < err_in + 2.5, (k, err_in, err_out)
        worst = max(worst, err_out - err_in)
        if k >= MOVE[1]:
            err_bare = np.abs(bare[k] - moved(bare[0].astype(float), k)).mean(axis=2)[where]
            fixed = renderer.warp(frames[k], controls)
            err_fixed = np.abs(fixed - moved(bare[0].astype(float), k)).mean(axis=2)[where]
            assert err_bare.mean() < err_in + 2.5
            assert err_fixed.mean() > err_in + 4.0, (k, err_fixed.mean())
    assert worst > 0.0


def test_frames_without_a_face_pass_unchanged_and_are_counted(clip, tmp_path, capsys):
    from elasticgl.apps.cli.command import main
    from elasticgl.io.clip import write_clip

    frames = list(clip[1][:8])
    blank = [np.full((SIZE, SIZE, 3), 90 + k, np.uint8) for k in range(4)]
    sequence = frames[:4] + blank + frames[4:8]
    path = tmp_path / "cut.mkv"
    write_clip(path, sequence, rate=24, lossless=True)
    out = tmp_path / "out.mkv"
    assert main(["video", str(path), "-o", str(out), "--preset", "happy", "--lossless"]) == 0
    err = capsys.readouterr().err
    assert "12 frames" in err and "8 rendered, 4 with no face (unchanged)" in err
    assert "2 cuts" in err  # into the blank frames and out of them
    decoded = _decoded(out)
    for k in range(4, 8):
        np.testing.assert_array_equal(decoded[k], sequence[k])
    assert all(np.abs(decoded[k].astype(int) - sequence[k]).max() > 30 for k in (0, 8))


def test_a_timeline_sets_the_strength_over_time(clip, tmp_path, capsys):
    from elasticgl.apps.cli.command import main

    timeline = tmp_path / "t.toml"
    timeline.write_text(
        'version = 1\n\n[[key]]\nt = 0.0\npreset = "neutral"\n\n'
        '[[key]]\nt = 1.0\npreset = "happy"\nintensity = 1.0\n'
    )
    out = tmp_path / "out.mkv"
    args = ["video", str(clip[0]), "-o", str(out), "--timeline", str(timeline), "--lossless"]
    assert main(args) == 0
    assert "1 at strength 0 (unchanged)" in capsys.readouterr().err
    decoded = _decoded(out)
    np.testing.assert_array_equal(decoded[0], clip[1][0])  # t = 0: neutral
    change = [np.abs(decoded[k].astype(int) - clip[1][k]).mean() for k in (6, 12, 24)]
    assert 0 < change[0] < change[1] < change[2]


def test_an_interruption_leaves_nothing_behind(clip, tmp_path, monkeypatch, renderer):
    from elasticgl.jobs import clip as jobs_clip

    calls = []

    def interrupted(*args, **kwargs):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    real = jobs_clip._render_one
    monkeypatch.setattr(jobs_clip, "_render_one", interrupted)
    out = tmp_path / "out.mkv"
    out.write_bytes(b"old")
    plan = [renderer_controls(clip[1][0])] * FRAMES
    with pytest.raises(KeyboardInterrupt):
        jobs_clip.render_clip(clip[0], out, plan, renderer=renderer, lossless=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.mkv"]
    assert out.read_bytes() == b"old"


def renderer_controls(frame: np.ndarray):
    from elasticgl.face.presets import load_preset
    from elasticgl.face.track import DlibDetector

    ((points, _box),) = DlibDetector().detect(frame)
    return load_preset("happy").place(points, use_detail=False).controls


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        ([], "nothing to apply"),
        (["--preset", "happy", "--timeline", "t.toml"], "give one of"),
        (["--preset", "happy", "-o", "x.avi"], "unknown video container .avi"),
        (["--preset", "happy", "--quality", "101"], "--quality must be from 0 to 100"),
        (
            ["--preset", "happy", "-o", "o.webm"],
            "o.webm: the .webm container cannot hold the input's aac",
        ),
    ],
)
def test_user_errors_are_one_line(clip, tmp_path, capsys, extra, needle, monkeypatch):
    from elasticgl.apps.cli.command import main

    monkeypatch.chdir(tmp_path)
    args = ["video", str(clip[0])]
    if "-o" not in extra:
        args += ["-o", "out.mp4"]
    assert main([*args, *extra]) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1 and err.startswith("elasticgl: error:")


def test_a_missing_input_is_named(tmp_path, capsys):
    from elasticgl.apps.cli.command import main

    missing = tmp_path / "none.mp4"
    assert main(["video", str(missing), "-o", str(tmp_path / "o.mp4"), "--preset", "happy"]) == 2
    assert f"{missing}: no such file" in capsys.readouterr().err


def test_a_large_frame_is_rendered_only_where_the_vectors_reach():
    from elasticgl.core.controls import ControlVector
    from elasticgl.jobs.clip import CROP_ALIGN, SUPPORT_SIGMAS, render_box

    c = ControlVector(400.0, 300.0, 20.0, 6.0, angle=90.0)
    assert render_box([c], 400, 300) is None  # a small frame: whole
    box = render_box([c], 1280, 720)
    assert box is not None and all(v % CROP_ALIGN == 0 for v in box[:2])
    reach = SUPPORT_SIGMAS * 20.0 + 12.0
    assert box[0] <= 400 - reach and box[2] >= 400 + reach
    assert box[1] <= 300 - reach and box[3] >= 300 + reach
    wide = ControlVector(640.0, 360.0, 400.0, 6.0, angle=90.0)
    assert render_box([wide], 1280, 720) is None  # reaching most of the frame: whole


def test_a_box_of_a_yuv_frame_goes_out_and_back_leaving_the_rest_as_it_was(rng):
    import av

    from elasticgl.io.clip import yuv420_crop_rgb, yuv420_paste_rgb

    rgb = rng.integers(0, 255, (96, 128, 3)).astype(np.uint8)
    rgb = np.repeat(np.repeat(rgb[::4, ::4], 4, 0), 4, 1)  # smooth enough for 4:2:0
    packed = av.VideoFrame.from_ndarray(rgb, format="rgb24").reformat(format="yuv420p")
    packed = packed.to_ndarray()
    before = packed.copy()
    box = (32, 16, 96, 80)
    part = yuv420_crop_rgb(packed, box, 1)
    full = av.VideoFrame.from_ndarray(before, format="yuv420p").to_ndarray(
        format="rgb24", src_colorspace=1
    )
    np.testing.assert_array_equal(part, full[16:80, 32:96])  # the box's pixels, as a whole
    yuv420_paste_rgb(packed, box, np.zeros_like(part), 1)
    y = packed[:96]
    assert (y[16:80, 32:96] == 16).all()  # black in BT.709 limited range
    outside = np.ones((96, 128), bool)
    outside[16:80, 32:96] = False
    np.testing.assert_array_equal(y[outside], before[:96][outside])  # the rest untouched


def test_a_folding_expression_is_refused_unless_allowed(short, tmp_path, capsys):
    from elasticgl.apps.cli.command import main

    out = tmp_path / "out.mkv"
    args = ["video", str(short[0]), "-o", str(out), "--preset", "happy", "--intensity", "3"]
    assert main(args) == 2  # refused, as render refuses a folding still
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("elasticgl: error: frame 0: ")
    assert "the warp folds" in err and "--allow-folds" in err
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == []
    assert main([*args, "--allow-folds"]) == 0
    err = capsys.readouterr().err
    assert err.count("the warp folds") == 1  # once for the clip, not per frame or segment


@pytest.fixture(scope="module")
def short(clip, tmp_path_factory) -> tuple[Path, list[np.ndarray]]:
    """Frames 10-17 of the clip (two still, then moving), for the options' tests."""
    from elasticgl.io.clip import write_clip

    frames = clip[1][10:18]
    path = tmp_path_factory.mktemp("short") / "short.mkv"
    write_clip(path, frames, rate=24, lossless=True)
    return path, frames


def _video(short, tmp_path, *options: str) -> list[np.ndarray]:
    """The decoded frames of ``video`` with ``options`` on the short clip."""
    from elasticgl.apps.cli.command import main

    out = tmp_path / "out.mkv"
    assert main(["video", str(short[0]), "-o", str(out), "--lossless", "-q", *options]) == 0
    return _decoded(out)


def _video_and_render(short, tmp_path, *options: str) -> tuple[list[np.ndarray], np.ndarray]:
    """(the decoded frames of ``video`` with ``options``, ``render`` of frame 0 with them)."""
    from elasticgl.apps.cli.command import main
    from elasticgl.io.images import read_image, write_image

    first, still = tmp_path / "frame0.png", tmp_path / "still.png"
    write_image(first, short[1][0])
    still_args = ["render", str(first), "-o", str(still), "-q"]
    assert main([*still_args, *options]) == 0
    return _video(short, tmp_path, *options), read_image(still)


@pytest.mark.parametrize(
    "options",
    [("--au", "12:C"), ("--preset", "sad", "--au", "12:D", "--au", "R2")],
    ids=["alone", "on-a-preset"],
)
def test_action_units_frame_0_equals_render(short, tmp_path, options):
    frames, still = _video_and_render(short, tmp_path, *options)
    np.testing.assert_array_equal(frames[0], still)  # the builder's units, as render's
    assert np.abs(frames[0].astype(int) - short[1][0]).max() > 20  # and they moved it
    assert len(frames) == len(short[1])


def test_action_units_on_a_preset_change_it(short, tmp_path):
    plain = _video(short, tmp_path, "--preset", "sad", "--no-detail")
    units = _video(short, tmp_path, "--preset", "sad", "--au", "12:D", "--no-detail")
    assert np.abs(plain[3].astype(int) - units[3]).max() > 20  # the units reach every frame


def test_a_wrong_action_unit_is_render_s_one_line_error(short, tmp_path, capsys):
    from elasticgl.apps.cli.command import main

    first = tmp_path / "f.png"
    from elasticgl.io.images import write_image

    write_image(first, short[1][0])
    video = ["video", str(short[0]), "-o", str(tmp_path / "o.mkv"), "--au", "99"]
    assert main(video) == 2
    said = capsys.readouterr().err
    assert main(["render", str(first), "-o", str(tmp_path / "o.png"), "--au", "99"]) == 2
    assert said == capsys.readouterr().err and said.count("\n") == 1 and "99" in said
    assert main([*video[:-2], "--au", "12", "--controls", "s.toml"]) == 2
    assert "not with --controls" in capsys.readouterr().err


def test_protect_keeps_the_masked_pixels_of_every_frame_still(short, tmp_path):
    from elasticgl.io.images import write_image

    mask = np.zeros((SIZE, SIZE, 3), np.uint8)
    mask[80:] = 255  # the mouth and chin, fixed in the frame
    path, white = tmp_path / "mask.png", tmp_path / "white.png"
    write_image(path, mask)
    write_image(white, np.full_like(mask, 255))
    protect = ("--preset", "happy", "--protect", str(path))
    frames, still = _video_and_render(short, tmp_path, *protect)
    np.testing.assert_array_equal(frames[0], still)  # frame 0 is render --protect's
    warped = _video(short, tmp_path, *protect, "--no-detail")
    bare = _video(short, tmp_path, "--preset", "happy", "--no-detail")
    for k in range(len(frames)):  # the mask's smoothing is wide (6 d0): less moves below it
        kept = np.abs(warped[k][96:].astype(int) - short[1][k][96:]).max()
        moved = np.abs(bare[k][96:].astype(int) - short[1][k][96:]).max()
        assert moved > 20 and kept < moved / 3, (k, kept, moved)
    # all white: every frame stays as it is (the warp's part; the detail layer is not warped)
    frames = _video(short, tmp_path, "--preset", "happy", "--no-detail", "--protect", str(white))
    for k in range(len(frames)):
        np.testing.assert_array_equal(frames[k], short[1][k])


def test_no_fade_is_render_s_and_the_fade_matters(short, tmp_path):
    faded = _video(short, tmp_path, "--preset", "surprise", "--no-detail")
    loose, still = _video_and_render(
        short, tmp_path, "--preset", "surprise", "--no-detail", "--no-fade"
    )
    np.testing.assert_array_equal(loose[0], still)
    assert all(np.abs(f.astype(int) - g).max() > 3 for f, g in zip(faded, loose, strict=True))


def test_a_mask_of_another_size_is_refused_in_one_line(short, tmp_path, capsys):
    from elasticgl.apps.cli.command import main
    from elasticgl.io.images import write_image

    path = tmp_path / "mask.png"
    write_image(path, np.zeros((100, 120, 3), np.uint8))
    args = ["video", str(short[0]), "-o", str(tmp_path / "o.mkv"), "--preset", "happy"]
    assert main([*args, "--protect", str(path)]) == 2
    err = capsys.readouterr().err
    assert err == (
        f"elasticgl: error: {path}: the protect mask is 120x100, the clip's frames 144x144: "
        "they must be the same size\n"
    )


def test_a_frame_s_mobility_is_the_first_frame_s_moved_with_the_head():
    from elasticgl.face.frame import Similarity
    from elasticgl.jobs.shot import FrameMobility

    jj, ii = np.mgrid[0:SIZE, 0:SIZE] + 0.5
    face = np.exp(-((ii - 70.0) ** 2 + (jj - 75.0) ** 2) / (2 * 12.0**2)).astype(np.float32)
    fixed = np.ones((SIZE, SIZE), np.float32)
    fixed[:, :20] = 0.25
    motion = Similarity(1.05, np.radians(7.0), (-4.0, 6.0))
    box = (16, 8, 128, 136)
    got = FrameMobility(fixed, ((face, motion),)).field(box)
    # the reference: frame point x samples the first frame at motion^-1(x), bilinearly
    x0, y0, x1, y1 = box
    inv = motion.inverse()
    points = np.stack([ii[y0:y1, x0:x1], jj[y0:y1, x0:x1]], axis=-1).reshape(-1, 2)
    back = inv.apply(points).reshape(y1 - y0, x1 - x0, 2)
    expected = _bilinear(face[..., None], back[..., 0], back[..., 1])[..., 0]
    expected = expected * fixed[y0:y1, x0:x1]
    assert got is not None and got.shape == (y1 - y0, x1 - x0)
    np.testing.assert_allclose(got, expected, atol=1e-4)  # Pillow's float32 bilinear
    assert FrameMobility(None, ()).field(box) is None  # nothing protected: no field


def test_face_all_follows_every_face(tmp_path, capsys):
    from PIL import Image

    from elasticgl.apps.cli.command import main
    from elasticgl.io.clip import write_clip
    from elasticgl.resources import data_dir

    left = Image.open(data_dir() / "hopper.jpg").convert("RGB").resize((128, 150))
    astronaut = Image.open(data_dir() / "astronaut.png").convert("RGB")
    right = astronaut.crop((130, 40, 330, 240)).resize((150, 150))  # her face, IOD 32 px
    both = np.concatenate([np.asarray(left), np.asarray(right)], axis=1)
    frames = [np.roll(both, k, axis=1) for k in range(6)]
    path, out = tmp_path / "two.mkv", tmp_path / "out.mkv"
    write_clip(path, frames, rate=24, lossless=True)
    for face, count in (("0", 1), ("all", 2)):  # face 0: the larger face only
        args = ["video", str(path), "-o", str(out), "--preset", "surprise", "--lossless"]
        assert main([*args, "--face", face]) == 0
        decoded = _decoded(out)
        for k in (0, 5):
            diff = np.abs(decoded[k].astype(int) - frames[k]).max(axis=2)
            halves = (diff[:, k : 128 + k] > 30).sum(), (diff[:, 128 + k :] > 30).sum()
            assert sum(bool(h > 50) for h in halves) == count, (face, k, halves)
    assert "1 face searches" in capsys.readouterr().err


def test_each_segment_is_placed_on_its_own_face():
    """The per-segment expression is found again by the landmarks' values, never by the
    array's id(): plan_clip passes a fresh view (raw[0]) per segment, and a freed view's id
    is reused by the next, so an id key gave a second face the first face's vectors."""
    import argparse
    import json

    from elasticgl.apps.cli.video import _expression
    from elasticgl.resources import data_dir

    text = (data_dir() / "hopper.landmarks.json").read_text(encoding="utf-8")
    points = np.array(json.loads(text)["landmarks"], dtype=np.float64)
    args = argparse.Namespace(
        preset="happy",
        timeline=None,
        intensity=None,
        no_detail=False,
        controls=None,
        au=None,
        no_fade=False,
        allow_folds=False,
        mouth="closed",
        mouth_landmarks=None,
        creases=0.0,
    )
    expression, _files = _expression(args, (600, 512), [], None)
    first = np.stack([points, points])
    second = np.stack([points + 30.0, points + 30.0])
    a = expression.place(first[0])["preset"]
    b = expression.place(second[0])["preset"]  # a new view, likely at the freed one's id
    np.testing.assert_allclose([c.x for c in b], [c.x + 30.0 for c in a], atol=1e-6)
    np.testing.assert_allclose([c.y for c in b], [c.y + 30.0 for c in a], atol=1e-6)


def test_a_bad_scene_is_reported_before_the_clip_is_tracked(clip, tmp_path, capsys, monkeypatch):
    """--controls is parsed with the other files, before pass 1 (minutes on a long clip)."""
    import elasticgl.jobs.clip as jobs_clip
    from elasticgl.apps.cli.command import main

    def tracked(*_args, **_kwargs):
        raise AssertionError("the clip was tracked before the scene file was read")

    monkeypatch.setattr(jobs_clip, "video_clip", tracked)
    scene = tmp_path / "bad.toml"
    scene.write_text("[[vectors]]\nx = 1\n", encoding="utf-8")
    out = tmp_path / "out.mp4"
    assert main(["video", str(clip[0]), "-o", str(out), "--controls", str(scene)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"elasticgl: error: {scene}: unknown key 'vectors'"), err
    assert err.count("\n") == 1 and not out.exists()


def test_an_encoder_error_after_the_last_frame_is_raised_as_itself(tmp_path, monkeypatch):
    """The encoder fails while the render loop, holding the decoder's end, waits to hand it
    on (the queue full): the encoder's error comes out, not the loop's private stop."""
    import threading
    import time

    import elasticgl.jobs.clip as jobs_clip
    from elasticgl.io.clip import write_clip

    frames = [np.full((32, 48, 3), 40 * k, np.uint8) for k in range(2)]
    path = tmp_path / "two.mkv"
    write_clip(path, frames, rate=24, lossless=True)
    monkeypatch.setattr(jobs_clip, "QUEUE_SIZE", 1)

    def finish(writer, item, job):
        # hold frame 0 until the decoder has ended (the loop then has frame 1 queued and
        # waits to queue the end), then fail as a full disk does
        deadline = time.perf_counter() + 10
        while time.perf_counter() < deadline and any(
            t.name == "elasticgl-decode" for t in threading.enumerate()
        ):
            time.sleep(0.01)
        time.sleep(0.2)
        raise OSError("No space left on device")

    monkeypatch.setattr(jobs_clip, "_finish", finish)
    out = tmp_path / "out.mkv"
    with pytest.raises(OSError, match="No space left"):
        jobs_clip.render_clip(path, out, [None, None], renderer=None, progress=False)
    assert not out.exists()


def test_the_layers_are_chosen_and_made_once_per_shot(clip, tmp_path, monkeypatch, capsys):
    """Two shots of the face (a cut to blank frames between): the expression is built, and
    the detail, the mouth's interior (its donor chosen, its colours matched) and the crease
    map made, once per shot, not per frame."""
    from elasticgl import expression as builder
    from elasticgl.apps.cli.command import main
    from elasticgl.face import creases, detail, mouth
    from elasticgl.io.clip import write_clip

    blank = [np.full((SIZE, SIZE, 3), 90, np.uint8)] * 3
    sequence = list(clip[1][:6]) + blank + list(clip[1][14:20])
    path = tmp_path / "shots.mkv"
    write_clip(path, sequence, rate=24, lossless=True)
    calls: dict[str, int] = {}

    def counted(owner, name, key):
        real = getattr(owner, name)

        def count(*args, **kwargs):
            calls[key] = calls.get(key, 0) + 1
            return real(*args, **kwargs)

        monkeypatch.setattr(owner, name, count)

    counted(builder, "build_expression", "build")
    counted(detail.DetailSpec, "prepare", "detail")
    counted(mouth.MouthSpec, "prepare", "mouth")
    counted(mouth, "interior_for", "interior")
    counted(creases.CreaseSpec, "prepare", "creases")
    out = tmp_path / "out.mkv"
    assert main(["video", str(path), "-o", str(out), "--preset", "happy", "--lossless"]) == 0
    assert "12 rendered, 3 with no face" in capsys.readouterr().err
    assert calls == {"build": 2, "detail": 2, "mouth": 2, "interior": 2, "creases": 2}
    decoded = _decoded(out)
    # the mouth opens on every frame of both shots (the teeth's light between the lips)
    for k in (0, 5, 9, 14):
        assert np.abs(decoded[k].astype(int) - sequence[k]).max() > 60, k


def test_scene_vectors_stay_on_the_face_they_were_written_for(tmp_path, capsys):
    """--face all --controls: a scene made on the left face of a two-face clip moves that
    face in every frame (carried with it) and never the other face."""
    from PIL import Image

    from elasticgl.apps.cli.command import main
    from elasticgl.face.presets import load_preset
    from elasticgl.face.track import DlibDetector
    from elasticgl.io.clip import write_clip
    from elasticgl.io.scene import save_scene
    from elasticgl.resources import data_dir

    left = Image.open(data_dir() / "hopper.jpg").convert("RGB").resize((128, 150))
    astronaut = Image.open(data_dir() / "astronaut.png").convert("RGB")
    right = astronaut.crop((130, 40, 330, 240)).resize((150, 150))
    both = np.concatenate([np.asarray(left), np.asarray(right)], axis=1)
    frames = [np.roll(both, 2 * k, axis=1) for k in range(6)]
    path, out, scene = tmp_path / "two.mkv", tmp_path / "out.mkv", tmp_path / "left.toml"
    write_clip(path, frames, rate=24, lossless=True)
    faces = DlibDetector().detect(frames[0])
    points = min((p for p, _b in faces), key=lambda p: p[:, 0].mean())  # the left face
    save_scene(scene, load_preset("surprise").place(points, use_detail=False).controls)
    args = ["video", str(path), "-o", str(out), "--controls", str(scene), "--lossless"]
    assert main([*args, "--face", "all"]) == 0
    decoded = _decoded(out)
    for k in (0, 5):
        diff = np.abs(decoded[k].astype(int) - frames[k]).max(axis=2)
        split = 128 + 2 * k
        assert (diff[:, :split] > 30).sum() > 50, k  # the left face moved
        assert diff[:, split + 4 :].max() <= 2, k  # and nothing on the right


def test_a_large_frame_rendered_in_its_box_is_the_whole_frame_s_render(tmp_path):
    """In a frame of 200,000 pixels or more only the box the vectors and layers reach is
    warped and put back into the YUV planes: with the detail, the open mouth and the
    creases moved into the box's pixels it matches the whole frame's render, within the
    force field grid's offset (a box corner is not the frame's): measured at most 3
    levels, 0.006 on average."""
    from PIL import Image

    from elasticgl.apps.cli.command import build_parser
    from elasticgl.apps.cli.video import _expression
    from elasticgl.face.track import DlibDetector, FaceTracker
    from elasticgl.gpu.renderer import Renderer
    from elasticgl.io.clip import write_clip
    from elasticgl.jobs.clip import CROP_MIN_PIXELS, video_clip
    from elasticgl.resources import data_dir

    photo = np.asarray(Image.open(data_dir() / "hopper.jpg").convert("RGB"))
    frames = []
    for k in range(4):
        canvas = np.empty((600, 720, 3), np.uint8)
        canvas[:] = photo[0, 0]
        canvas[:, 100 + 2 * k : 612 + 2 * k] = photo
        frames.append(canvas)
    assert 600 * 720 >= CROP_MIN_PIXELS
    path = tmp_path / "large.mkv"
    write_clip(path, frames, rate=24, lossless=True)
    out = {}
    with Renderer() as renderer:
        for crop in (True, False):
            target = tmp_path / f"out{crop}.mkv"
            argv = ["video", str(path), "-o", str(target), "--preset", "happy"]
            args = build_parser().parse_args(argv)
            expression, _files = _expression(args, (600, 720), [], None)
            report = video_clip(
                path,
                target,
                expression,
                FaceTracker(DlibDetector()),
                renderer=renderer,
                lossless=True,
                crop=crop,
            )
            assert report.rendered == 4
            out[crop] = _decoded(target)
    for k in (0, 3):
        boxed, whole = out[True][k].astype(int), out[False][k].astype(int)
        moved = np.abs(whole - frames[k]).max(axis=2) > 30
        assert moved.sum() > 3000  # the expression (the mouth's teeth among it)
        diff = np.abs(boxed - whole).max(axis=2)
        assert diff.mean() < 0.05 and diff.max() <= 4, (k, diff.mean(), diff.max())  # 0.006, 3
