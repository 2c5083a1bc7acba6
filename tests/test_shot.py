"""A video shot's layers moved with the head (elasticgl.jobs.shot): the mouth (its seam, side
vectors, jaw and interior crops), the crease map and the detail (sampled by the GPU through
a map, ShotDetail.on_frame), made once on the shot's first frame.

The face is moved by a known similarity; the render of the moved face with the layers moved
by :func:`moved_mouth` / :func:`moved_creases` must equal the first render moved the same
way, within the error of resampling the picture twice (bilinear), and the first frame's
layers must render exactly what ``render`` renders."""

from __future__ import annotations

import json

import numpy as np
import pytest

from elasticgl.core.reference import bilinear_sample

pytestmark = pytest.mark.gl

SIZE = 160


def _bilinear(img: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """``img`` (H, W, C) sampled at pixel positions (xs, ys), edge-clamped (the reference's)."""
    return bilinear_sample(img, np.stack([xs, ys], axis=-1))


def _motion():
    """A turn of 4 degrees and a zoom of 4 % about the frame's centre, and a shift (3, -2)."""
    from elasticgl.face.frame import Similarity

    s, angle = 1.04, np.radians(4.0)
    c = np.array([SIZE / 2, SIZE / 2])
    rot = Similarity(s, angle)
    t = c + np.array([3.0, -2.0]) - rot.apply(c)
    return Similarity(s, angle, (float(t[0]), float(t[1])))


def _moved(img: np.ndarray, motion) -> np.ndarray:
    """``img`` moved by ``motion``: output pixel p samples ``img`` at motion^-1(p)."""
    jj, ii = np.mgrid[0:SIZE, 0:SIZE] + 0.5
    back = motion.inverse().apply(np.stack([ii, jj], axis=-1))
    return _bilinear(img.astype(np.float64), back[..., 0], back[..., 1])


@pytest.fixture(scope="module")
def face():
    """Hopper's face, 160 x 160, and its bundled landmarks there."""
    from PIL import Image

    from elasticgl.resources import data_dir

    photo = Image.open(data_dir() / "hopper.jpg").convert("RGB")
    half = photo.resize((photo.width // 2, photo.height // 2), Image.Resampling.LANCZOS)
    image = np.ascontiguousarray(np.asarray(half)[48 : 48 + SIZE, 54 : 54 + SIZE])
    text = (data_dir() / "hopper.landmarks.json").read_text(encoding="utf-8")
    points = np.array(json.loads(text)["landmarks"], np.float64) * 0.5 - [54.0, 48.0]
    return image, points


@pytest.fixture(scope="module")
def expression(face):
    from elasticgl.expression import ExpressionRequest, build_expression

    image, points = face
    request = ExpressionRequest(
        presets=(("happy", 1.0),), faces=(points,), use_detail=False, protect_face=False,
        creases=1.0,
    )  # fmt: skip
    built = build_expression(request, shape=image.shape)
    assert built.mouth is not None and built.mouth.opens and built.creases is not None
    return built


def test_the_first_frame_s_layers_render_what_render_renders(face, expression, renderer):
    from elasticgl.jobs.shot import ShotCreases, ShotMouth, moved_creases, moved_mouth

    image, _points = face
    still = renderer.render(
        image, expression.controls, mouth=expression.mouth, creases=expression.creases
    )
    mouth, creases = ShotMouth(expression.mouth, 0), ShotCreases(expression.creases, 0)
    mouth.prepare(image)
    creases.prepare(image)
    box = (0, 0, SIZE, SIZE)
    assert creases.prepared is not None and creases.prepared.shape < (SIZE, SIZE)  # cut
    frame = renderer.render(
        image,
        expression.controls,
        mouth=moved_mouth(expression.mouth, mouth.interior, None, box),
        creases=moved_creases(creases, None, box, expression.creases.strength),
    )
    np.testing.assert_array_equal(frame, still)
    plain = renderer.render(image, expression.controls)
    assert np.abs(still.astype(int) - plain).max() > 60  # the layers are there


def test_moved_layers_render_the_first_render_moved(face, expression, renderer):
    """The moved face, rendered with the moved vectors and layers, against the first
    render moved (bilinear): over the pixels the mouth and the creases change, the error is
    the resampling's (the input moved against the input's own resampling, ``base``) plus
    at most 2.5 levels (measured 1.2: the GPU's bilinear sampling of the moved crops and
    map against the reference's); layers left unmoved miss by far more."""
    from elasticgl.face.track import moved_controls
    from elasticgl.jobs.shot import ShotCreases, ShotMouth, moved_creases, moved_mouth

    image, _points = face
    motion = _motion()
    mouth, creases = ShotMouth(expression.mouth, 0), ShotCreases(expression.creases, 0)
    mouth.prepare(image)
    creases.prepare(image)
    box = (0, 0, SIZE, SIZE)
    strength = expression.creases.strength
    first = renderer.render(
        image,
        expression.controls,
        mouth=moved_mouth(expression.mouth, mouth.interior, None, box),
        creases=moved_creases(creases, None, box, strength),
    )
    plain = renderer.render(image, expression.controls).astype(np.float64)
    layers = np.abs(first - plain).max(axis=2) > 8  # what the mouth and creases change
    where = _moved(layers[..., None].astype(np.float64), motion)[..., 0] > 0.5
    assert where.sum() > 300
    moved_image = np.clip(np.round(_moved(image, motion)), 0, 255).astype(np.uint8)
    controls = moved_controls(expression.controls, motion)
    got = renderer.render(
        moved_image,
        controls,
        mouth=moved_mouth(expression.mouth, mouth.interior, motion, box),
        creases=moved_creases(creases, motion, box, strength),
    )
    expected = _moved(first, motion)
    base = np.abs(_moved(plain, motion) - renderer.render(moved_image, controls)).mean(axis=2)
    err = np.abs(got - expected).mean(axis=2)
    assert err[where].mean() < base[where].mean() + 2.5, (err[where].mean(), base[where].mean())
    # the check's own check: the layers as made on the first frame, not moved
    still = renderer.render(
        moved_image,
        controls,
        mouth=moved_mouth(expression.mouth.scaled(1.0), mouth.interior, None, box),
        creases=moved_creases(creases, None, box, strength),
    )
    wrong = np.abs(still - expected).mean(axis=2)
    assert wrong[where].mean() > err[where].mean() + 5.0, (wrong[where].mean(), err[where].mean())


def test_moved_creases_carry_the_map_with_the_face(face, expression):
    """A map value moved: weights resampled, centres moved, wavelengths and angles with the
    face; a box's pixels are the frame's offset by its corner."""
    from elasticgl.jobs.shot import ShotCreases, moved_creases

    image, _points = face
    shot = ShotCreases(expression.creases, 0)
    shot.prepare(image)
    assert shot.prepared is not None
    motion = _motion()
    full = moved_creases(shot, None, (0, 0, SIZE, SIZE), 1.0).map
    box = (16, 8, 144, 152)
    got = moved_creases(shot, motion, box, 0.5)
    assert got.shape == (144, 128) and got.strength == 0.5
    assert got.shading.bulge == pytest.approx(shot.prepared.shading.bulge * motion.s)
    # a pixel well inside a region: its values are the first frame's at motion^-1, moved
    ys, xs = np.nonzero(full[..., 0] > 0.5)
    j, i = int(np.median(ys)), int(np.median(xs))
    x, y = motion.apply(np.array([i + 0.5, j + 0.5]))
    k, m = int(y) - box[1], int(x) - box[0]
    value, source = got.map[k, m], full[j, i]
    moved_centre = motion.apply(source[1:3].astype(np.float64)) - [box[0], box[1]]
    np.testing.assert_allclose(value[1:3], moved_centre, atol=1e-3)
    assert value[3] == pytest.approx(source[3] / motion.s, rel=1e-5)
    assert value[4] == pytest.approx((source[4] + motion.angle) % np.pi, abs=1e-5)
    assert value[7] == 1.0


@pytest.fixture(scope="module")
def detailed(face):
    """The happy preset's vectors and detail layer on the face (no mouth, no creases)."""
    from elasticgl.expression import ExpressionRequest, build_expression

    image, points = face
    request = ExpressionRequest(
        presets=(("happy", 1.0),), faces=(points,), protect_face=False, mouth="closed"
    )
    built = build_expression(request, shape=image.shape)
    assert built.detail is not None
    return built


def _render(renderer, image, controls, detail, strength, motion=None):
    frame = renderer.submit(
        image, controls, detail=detail, detail_strength=strength, detail_motion=motion
    )
    return renderer.read(frame).astype(np.float64)


def test_the_detail_moved_on_the_gpu_is_the_first_render_moved(face, detailed, renderer):
    """ShotDetail.on_frame: the shot's one prepared detail (uploaded once) and the map the
    GPU samples it through. The first frame renders exactly what ``render`` renders; the
    moved face with the moved vectors and the mapped detail is the first render moved,
    within the resampling's error (``base``, 1.68 levels, as for the mouth and creases
    above) plus at most 1 level (measured 0.13), and within 1 level on average of the
    CPU's move (:func:`moved_layer`: the source and mask resampled, the pyramids built
    again; measured 0.56); the detail left where it was misses by 3.1 more."""
    from elasticgl.core.detail import PreparedDetail
    from elasticgl.face.track import moved_controls
    from elasticgl.jobs.shot import ShotDetail, moved_layer

    image, _points = face
    spec = detailed.detail
    shot = ShotDetail(spec, 0)
    shot.prepare(image)
    box = (0, 0, SIZE, SIZE)
    layer, same = shot.on_frame(None, box)
    assert same is None and layer.shape == (SIZE, SIZE)
    strength = spec.strength
    first = _render(renderer, image, detailed.controls, layer, strength)
    np.testing.assert_array_equal(first, renderer.render(image, detailed.controls, detail=spec))
    plain = renderer.render(image, detailed.controls).astype(np.float64)
    changed = np.abs(first - plain).max(axis=2) > 3  # what the detail changes
    motion = _motion()
    where = _moved(changed[..., None].astype(np.float64), motion)[..., 0] > 0.5
    assert where.sum() > 300
    moved_image = np.clip(np.round(_moved(image, motion)), 0, 255).astype(np.uint8)
    controls = moved_controls(detailed.controls, motion)
    again, mapping = shot.on_frame(motion, box)
    assert again is layer and mapping is not None  # nothing made again per frame
    got = _render(renderer, moved_image, controls, layer, strength, mapping)
    expected = _moved(first, motion)
    base = np.abs(_moved(plain, motion) - renderer.render(moved_image, controls)).mean(axis=2)
    err = np.abs(got - expected).mean(axis=2)
    assert err[where].mean() < base[where].mean() + 1.0, (err[where].mean(), base[where].mean())
    source, mask = moved_layer(shot.prepared, motion, box)
    cpu = PreparedDetail(source, mask, spec.levels, spec.mode, spec.first_level)
    by_cpu = _render(renderer, moved_image, controls, cpu, strength)
    assert np.abs(got - by_cpu).mean(axis=2)[where].mean() < 1.0
    still = _render(renderer, moved_image, controls, layer, strength)  # not moved
    wrong = np.abs(still - expected).mean(axis=2)
    assert wrong[where].mean() > err[where].mean() + 2.0, (wrong[where].mean(), err[where].mean())


def test_a_detail_mapped_into_a_box_is_the_whole_frame_s_there(face, detailed, renderer):
    """The map takes a box's pixels (a large frame renders only its box) to the shot's
    layer: with no vectors (the output is the frame plus the detail) the box's render
    equals the whole frame's away from the box's edges (where the pyramid of the box's
    picture reflects at its border): measured equal there (the box's corner is a whole
    pixel, so the map's shift is too); a map that missed the corner's offset would not be."""
    from elasticgl.jobs.shot import ShotDetail

    image, _points = face
    spec = detailed.detail
    shot = ShotDetail(spec, 0)
    shot.prepare(image)
    layer, _ = shot.on_frame(None, (0, 0, SIZE, SIZE))
    motion = _motion()
    moved_image = np.clip(np.round(_moved(image, motion)), 0, 255).astype(np.uint8)
    mapping = shot.on_frame(motion, (0, 0, SIZE, SIZE))[1]
    whole = _render(renderer, moved_image, (), layer, spec.strength, mapping)
    box = (16, 8, 144, 152)
    x0, y0, x1, y1 = box
    part = np.ascontiguousarray(moved_image[y0:y1, x0:x1])
    boxed = _render(renderer, part, (), layer, spec.strength, shot.on_frame(motion, box)[1])
    assert np.abs(whole - moved_image).max() > 20  # the detail is there
    inner = (slice(y0 + 24, y1 - 24), slice(x0 + 24, x1 - 24))
    diff = np.abs(boxed[24:-24, 24:-24] - whole[inner])
    assert diff.max() <= 1 and diff.mean() < 0.05, (diff.max(), diff.mean())


def test_the_creases_moved_on_the_gpu_match_the_cpu_s_move(face, expression, renderer, monkeypatch):
    """ShotCreases.on_frame: the shot's one map (uploaded once, its centres in its own
    pixels) and the map the GPU samples it through, moving its centres, wavelengths and
    angles with the head. Against :func:`moved_creases` (the CPU's move: the map
    resampled, the regions' values from the nearest pixel): the same render where the
    motion is none (bit for bit), and with the test's turn, zoom and shift at most 12
    levels where two regions meet (measured 8), 0.05 on average (measured 0.03; the map
    left unmoved: 10 levels over the folds); over the folds the first render moved
    within the resampling's error (1.6 levels) plus 1.5 (measured 0.59; the CPU's move
    0.41). The tiles the pass draws hold every pixel it changes."""
    import elasticgl.gpu.passes.creases as crease_pass
    from elasticgl.face.frame import Similarity
    from elasticgl.face.track import moved_controls
    from elasticgl.jobs.shot import ShotCreases, moved_creases

    image, _points = face
    shot = ShotCreases(expression.creases, 0)
    shot.prepare(image)
    box = (0, 0, SIZE, SIZE)
    strength = expression.creases.strength
    closed = expression.mouth.scaled(0.0)  # the creases alone (and the vectors)
    first_layer, none = shot.on_frame(None, box, strength)
    assert none is None  # the first frame: the map as made there

    def render(img, controls, layer, mapping):
        frame = renderer.submit(img, controls, mouth=closed, creases=layer, creases_motion=mapping)
        return renderer.read(frame).astype(np.float64)

    first = render(image, expression.controls, first_layer, None)
    layer, same = shot.on_frame(Similarity(), box, strength)  # no motion, but mapped
    np.testing.assert_array_equal(render(image, expression.controls, layer, same), first)
    motion = _motion()
    moved_image = np.clip(np.round(_moved(image, motion)), 0, 255).astype(np.uint8)
    controls = moved_controls(expression.controls, motion)
    layer, mapping = shot.on_frame(motion, box, strength)
    assert layer.map is shot.on_frame(motion, (0, 0, 80, 80), 0.5)[0].map  # one map a shot
    got = render(moved_image, controls, layer, mapping)
    by_cpu = render(moved_image, controls, moved_creases(shot, motion, box, strength), None)
    plain = renderer.render(moved_image, controls, mouth=closed).astype(np.float64)
    changed = np.abs(by_cpu - plain).max(axis=2) > 8
    assert changed.sum() > 150  # the folds are there
    diff = np.abs(got - by_cpu).max(axis=2)
    assert diff.max() <= 12 and diff.mean() < 0.05, (diff.max(), diff.mean())
    still = render(moved_image, controls, first_layer, None)  # the map left unmoved
    assert np.abs(still - by_cpu).max(axis=2)[changed].mean() > 10 * diff[changed].mean() + 1
    expected = _moved(first, motion)
    plain0 = renderer.render(image, expression.controls, mouth=closed).astype(np.float64)
    where = changed  # the folds where the moved face has them
    base = np.abs(_moved(plain0, motion) - plain).mean(axis=2)
    err = np.abs(got - expected).mean(axis=2)
    assert err[where].mean() < base[where].mean() + 1.5, (err[where].mean(), base[where].mean())
    everywhere = crease_pass.crease_tiles

    def every_tile(*args, **kwargs):
        return np.ones_like(everywhere(*args, **kwargs))

    monkeypatch.setattr(crease_pass, "crease_tiles", every_tile)
    renderer.pipeline.crease_pass._tiles_key = None  # the tiles of the same frame, again
    np.testing.assert_array_equal(render(moved_image, controls, layer, mapping), got)
