"""Several mouths in one render (core/mouths.py): each face opens its own mouth."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from elasticgl.core import mouth, mouths
from elasticgl.core.controls import ControlVector
from elasticgl.core.mouths import MAX_MOUTHS, separate, warp_faces
from elasticgl.expression import ExpressionRequest, build_expression
from elasticgl.resources import data_dir

#: each bundled face is cropped around its face and scaled to a square of this side
SIDE = 112


def _face(name: str, ext: str, box: tuple[int, int, int, int]) -> tuple[np.ndarray, np.ndarray]:
    """A bundled face cropped to ``box`` (x0, y0, x1, y1) and scaled to SIDE x SIDE, with its
    landmarks moved the same way."""
    image = Image.open(data_dir() / f"{name}.{ext}").convert("RGB")
    pts = np.array(json.loads((data_dir() / f"{name}.landmarks.json").read_text())["landmarks"])
    x0, y0, x1, y1 = box
    small = image.crop(box).resize((SIDE, SIDE), Image.Resampling.BOX)
    scale = np.array([SIDE / (x1 - x0), SIDE / (y1 - y0)])
    return np.asarray(small), (pts - np.array([x0, y0])) * scale


def two_faces() -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """One photo of two people: the bundled astronaut and Hopper side by side, each face
    about 40 px between the eyes."""
    left, pts_left = _face("astronaut", "png", (130, 40, 370, 280))
    right, pts_right = _face("hopper", "jpg", (120, 110, 400, 390))
    image = np.concatenate([left, right], axis=1)
    return image, (pts_left, pts_right + np.array([SIDE, 0.0]))


def _built(preset: str = "surprise", mouth_mode: str = "auto"):
    image, faces = two_faces()
    request = ExpressionRequest(
        presets=((preset, 1.0),), faces=faces, use_detail=False, mouth=mouth_mode
    )
    return image, faces, build_expression(request, shape=image.shape)


def test_every_face_gets_its_own_mouth_layer():
    _, faces, built = _built()
    assert len(built.mouths) == 2
    for layer, pts in zip(built.mouths, faces, strict=True):
        assert layer.opens and layer.jaw is not None and layer.jaw.drop > 0
        assert np.allclose(layer.seam.centre, (pts[48] + pts[54]) / 2)
    # the faces' fields overlap (each region is nearly its face's width), their mouths not
    assert separate(built.mouths) == ((0, 1), ())
    assert built.mouth_folds is not None and not built.mouth_folds.folds
    assert built.provenance.to_dict()["mouth"].count("+") == 1  # one source per face
    closed = _built(mouth_mode="closed")[2]
    assert closed.mouths == () and closed.mouth is None


def test_owner_is_the_face_whose_slab_and_region_hold_the_point():
    _, faces, built = _built()
    pts = np.stack([(f[48] + f[54]) / 2 for f in faces] + [np.array([2.0, 2.0])])
    assert mouths.owners(pts, built.mouths).tolist() == [0, 1, -1]


def test_faces_too_close_or_too_many_keep_their_mouths_closed():
    _, _, built = _built()
    first, second = built.mouths
    kept, closed = separate([first, first, None, second])
    assert kept == (0, 3)
    assert closed == ((1, "its mouth is too close to face 0's to open beside it"),)
    far = []
    for k in range(MAX_MOUTHS + 1):  # mouths 200 px apart: the ninth is one too many
        shift = np.array([200.0 * k, 0.0])
        seam = first.seam
        moved = mouth.MouthSeam(
            tuple(np.array(seam.centre) + shift),
            seam.axis,
            seam.half,
            seam.upper,
            seam.lower,
            seam.iod,
        )
        upper = (ControlVector(moved.centre[0], moved.centre[1] - 3.0, 4.0, 2.0, angle=90.0),)
        far.append(mouth.MouthLayer(moved, upper, (), None))
    kept, closed = separate(far)
    assert kept == tuple(range(MAX_MOUTHS))
    assert closed == ((MAX_MOUTHS, f"at most {MAX_MOUTHS} mouths open in one render"),)


def test_one_face_is_the_one_face_warp(rng):
    """With one layer, warp_faces is core.mouth.warp (the owner rule changes nothing)."""
    image, _, built = _built()
    layer = built.mouths[1]
    layer = layer.with_interior(layer.source.prepare(image))
    crop = (slice(40, 112), slice(SIDE, 2 * SIDE))
    with np.errstate(under="ignore"):  # its shading's exp far inside the mouth
        ref = mouth.warp(image, built.controls, layer)[crop]
    assert np.abs(warp_faces(image, built.controls, [layer])[crop] - ref).max() < 1e-6


# ------------------------------------------------------------------------------------- GPU
#
# The tolerance is the one face's (tests/test_mouth.py): on the exact path the positions
# are within 0.01 px of the float64 solve; on these photos (8-bit, sharp lips and teeth:
# up to about 60 levels/px) 0.01 px is under 1 level, the coverage's float32 edge and the
# 8-bit rounding make the rest of the 2 levels allowed; almost every pixel is within 1.
# Measured on llvmpipe: at most 1.15 levels, 0.04 % of pixels above 1.


@pytest.mark.gl
def test_gpu_opens_both_mouths_as_the_reference_does(gl):
    image, _, built = _built()
    layers = [m.with_interior(m.source.prepare(image)) for m in built.mouths]
    out = gl.render(
        image, built.controls, mouth=layers, mobility=built.mobility, field_step="exact"
    )
    ref = warp_faces(image, built.controls, layers, mobility=built.mobility)
    diff = np.abs(out.astype(np.float64) - 255.0 * ref).max(axis=2)
    assert diff.max() <= 2.0, diff.max()
    assert (diff > 1.0).mean() < 0.002
    # each face's mouth opened: against the render where only the other face opens, its
    # own mouth region shows the interior (many pixels change by more than 30 levels)
    for k in range(2):
        other = gl.render(
            image,
            built.controls,
            mouth=[layers[1 - k]],
            mobility=built.mobility,
            field_step="exact",
        )
        x0, y0, x1, y1 = (int(v) for v in mouths.mouth_region(layers[k]))
        changed = np.abs(out.astype(int) - other)[max(y0, 0) : y1, max(x0, 0) : x1].max(axis=2)
        assert (changed > 30).sum() > 40, (k, (changed > 30).sum())


@pytest.mark.gl
def test_the_api_renders_every_faces_mouth(gl):
    """``elasticgl.render(image, expression)`` opens the expression's mouths, as the
    command line does (before, it dropped them and rendered the vectors of both sides
    alone)."""
    import elasticgl

    image, _, built = _built()
    out = elasticgl.render(image, built, renderer=gl)
    want = gl.render(image, built.controls, mouth=built.mouths, mobility=built.mobility)
    assert np.array_equal(out, want)
    assert not np.array_equal(out, gl.render(image, built.controls, mobility=built.mobility))
