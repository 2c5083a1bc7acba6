"""``elasticgl preview --source CLIP``: a clip played as a camera, the expression live."""

from __future__ import annotations

import os

import numpy as np
import pytest

pytest.importorskip("av", reason="PyAV is not installed (the elasticgl[video] extra)")
pytest.importorskip("dlib", reason="dlib is not installed (the elasticgl[landmarks] extra)")

pytestmark = [pytest.mark.window, pytest.mark.gl]


@pytest.fixture(scope="module")
def display() -> None:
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


def _moving_clip(path, frames=16):
    """The bundled hopper at 40 %, 144 px around the face, drifting right 1 px a frame."""
    from PIL import Image

    from elasticgl.io.clip import write_clip
    from elasticgl.resources import data_dir

    photo = Image.open(data_dir() / "hopper.jpg").convert("RGB")
    src = np.asarray(photo.resize((256, 300), Image.Resampling.LANCZOS))
    images = [np.ascontiguousarray(src[56:200, 62 - k : 206 - k]) for k in range(frames)]
    write_clip(path, images, rate=12, lossless=True)
    return images


def test_preview_plays_a_clip_with_the_expression_and_records_it(display, tmp_path, capsys):
    from elasticgl.apps.cli.command import main
    from elasticgl.io.clip import ClipReader

    clip = tmp_path / "clip.mkv"
    images = _moving_clip(clip)
    record = tmp_path / "rec.mp4"
    args = ["preview", "--source", str(clip), "--seconds", "2.5", "--record", str(record)]
    assert main([*args, "--size", "640x400"]) == 0
    err = capsys.readouterr().err
    assert "live:" in err and "fps" in err and "0 without a face" in err
    with ClipReader(record) as reader:
        frames = [f.rgb() for f in reader.frames()]
    assert len(frames) >= 5  # a 12 fps clip for 2.5 s, looping
    # each recorded frame is one of the clip's with the smile: most pixels as in one of
    # them, but many changed (the mouth and cheeks)
    for frame in frames[:5]:
        nearest = min(images, key=lambda im: np.abs(im.astype(int) - frame).mean())
        diff = np.abs(nearest.astype(int) - frame).max(axis=2)
        assert np.median(diff) < 8 and (diff > 25).sum() > 100  # lossy MP4: a few levels


def test_preview_camera_without_a_device_is_one_line(display, capsys):
    from elasticgl.apps.cli.command import main

    assert main(["preview", "--camera", "9"]) == 2
    err = capsys.readouterr().err
    assert err == "elasticgl: error: --camera 9: no camera (/dev/video9 does not exist)\n"


def test_record_needs_a_live_source(capsys):
    from elasticgl.apps.cli.command import main

    assert main(["preview", "--record", "x.mp4"]) == 2
    assert "--record needs --camera or --source" in capsys.readouterr().err


def test_record_never_overwrites_the_source(display, tmp_path, capsys):
    from elasticgl.apps.cli.command import main

    clip = tmp_path / "clip.mp4"
    _moving_clip(clip, frames=3)
    before = clip.read_bytes()
    args = ["preview", "--source", str(clip), "--seconds", "0.5", "--record", str(clip)]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err == (
        f"elasticgl: error: {clip}: refusing to overwrite the input {clip}; "
        "choose another --record\n"
    )
    assert clip.read_bytes() == before


def test_preview_live_frames_keep_the_protect_mask(display, tmp_path, capsys):
    from elasticgl.apps.cli.command import main
    from elasticgl.io.clip import ClipReader
    from elasticgl.io.images import write_image

    clip = tmp_path / "clip.mkv"
    images = _moving_clip(clip, frames=8)
    white, wrong = tmp_path / "white.png", tmp_path / "wrong.png"
    write_image(white, np.full((144, 144, 3), 255, np.uint8))
    write_image(wrong, np.full((100, 144, 3), 255, np.uint8))
    args = ["preview", "--source", str(clip), "--seconds", "3", "--size", "640x400"]
    assert main([*args, "--protect", str(wrong)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "the source's frames 144x144" in err
    record = tmp_path / "rec.mp4"
    assert main([*args, "--protect", str(white), "--record", str(record)]) == 0
    with ClipReader(record) as reader:
        frames = [f.rgb() for f in reader.frames()]
    assert len(frames) >= 3
    for frame in frames[:5]:  # all protected: the live frames are the clip's, unchanged
        nearest = min(images, key=lambda im: np.abs(im.astype(int) - frame).mean())
        diff = np.abs(nearest.astype(int) - frame).max(axis=2)
        # lossy MP4 alone: 190-260 pixels off by more than 25 levels (measured); the smile
        # unmasked: 2660-2860
        assert (diff > 25).sum() < 600
