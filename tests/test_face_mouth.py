"""The mouth's interior sources (face/mouth.py, face/donors.py) and presets that open it."""

from __future__ import annotations

import dataclasses
import itertools
import re
from pathlib import Path

import numpy as np
import pytest

from elasticgl.core.mouth import CLOSED_GAP, seam_from_landmarks, sheet
from elasticgl.errors import UserError
from elasticgl.face import mouth as fm
from elasticgl.face.donors import choose_donor, donor_names, load_donor
from elasticgl.face.frame import interocular_distance
from elasticgl.face.landmarks import sample_landmarks
from elasticgl.face.mouth_spec import default_side, parse_mouth
from elasticgl.face.presets import bundled_preset_names, load_preset, parse_preset
from elasticgl.io.images import read_image
from elasticgl.resources import data_dir


@pytest.fixture(scope="module")
def hopper() -> tuple[np.ndarray, np.ndarray]:
    return read_image(data_dir() / "hopper.jpg"), sample_landmarks("hopper")


@pytest.mark.parametrize("name", bundled_preset_names())
def test_mouth_closed_is_the_closed_variant_exactly(hopper, name):
    """--mouth closed: the preset without its open_only vectors, no sides, no jaw; a preset
    that does not open places the same vectors whatever the mouth."""
    _, pts = hopper
    preset = load_preset(name)
    closed = preset.place(pts, use_detail=False)
    assert closed == preset.place(pts, use_detail=False, mouth=False)
    assert closed.sides == () and closed.jaw == 0.0 and not closed.opens
    plain = dataclasses.replace(
        preset, vectors=tuple(v for v in preset.vectors if not v.open_only), mouth=None
    )
    assert closed.controls == plain.place(pts, use_detail=False).controls
    opened = preset.place(pts, use_detail=False, mouth=True)
    if preset.mouth is None:
        assert opened.controls == closed.controls and not opened.opens
    elif preset.mouth.close_only:
        # a closed-lip expression (sad, anger): every vector on both sides, and on a face
        # whose lips start closed no layer at all: the one-sided render
        assert opened.controls == closed.controls and opened.sides == ()
        both, layer = fm.mouth_geometry(
            pts, opened.controls, opened.sides, opened.jaw, close=opened.close
        )
        assert layer is None and both == closed.controls
    else:
        assert opened.opens and len(opened.sides) == len(opened.controls)


@pytest.mark.parametrize(("name", "gap", "jaw"), [("happy", 0.15, 0.0), ("surprise", 0.3, 0.3)])
def test_presets_open_as_far_as_the_issue_asks(hopper, name, gap, jaw):
    image, pts = hopper
    placed = load_preset(name).place(pts, use_detail=False, mouth=True)
    both, layer = fm.mouth_layer(image, pts, placed.controls, placed.sides, placed.jaw)
    assert layer is not None
    n = np.array(layer.seam.normal)
    upper, lower = pts[[61, 62, 63]], pts[[67, 66, 65]]
    moved_u = upper + sheet(upper, both, layer, "upper")[0]
    moved_l = lower + sheet(lower, both, layer, "lower")[0]
    iod = interocular_distance(pts)
    assert float(((moved_l - moved_u) @ n).mean()) / iod >= gap
    chin = sheet(pts[8:9], both, layer, "lower")[0] @ n / iod
    assert float(chin[0]) >= jaw


def test_closed_mode_and_non_opening_presets_give_no_layer(hopper):
    image, pts = hopper
    happy = load_preset("happy").place(pts, use_detail=False, mouth=True)
    both, layer = fm.mouth_layer(image, pts, happy.controls, happy.sides, happy.jaw, mode="closed")
    assert layer is None and both == happy.controls  # (the caller places it closed)
    sad = load_preset("sad").place(pts, use_detail=False, mouth=True)
    both, layer = fm.mouth_layer(image, pts, sad.controls, sad.sides, sad.jaw)
    assert layer is None and both == sad.controls


def test_default_sides_follow_the_anchor():
    assert default_side((51,)) == "upper"
    assert default_side((61, 62, 63)) == "upper"
    assert default_side((57,)) == "lower"
    assert default_side((8,)) == "lower"
    assert default_side((48,)) == "both"  # a corner moves both lips
    assert default_side((51, 57)) == "both"
    assert default_side((31, 48)) == "both"


def _preset_text(extra_vector: str = "", mouth: str = "") -> dict:
    import tomllib

    text = f"""
version = 1
name = "t"
description = "t"
[[vector]]
anchor = 51
angle = 90.0
sigma = 0.1
d0 = 0.05
{extra_vector}
{mouth}
"""
    return tomllib.loads(text)


def test_bad_side_and_mouth_tables_are_one_line_user_errors():
    with pytest.raises(UserError, match=r"^x\.toml: vector #1: 'side' must be"):
        parse_preset(_preset_text('side = "top"'), path=Path("x.toml"))
    with pytest.raises(UserError, match=r"x\.toml: \[mouth\].*jaw"):
        parse_preset(_preset_text(mouth="[mouth]\njaw = 2.0"), path=Path("x.toml"))
    with pytest.raises(UserError, match=r"no bundled donor mouth 'nobody'"):
        parse_mouth({"jaw": 0.1, "source": "donor:nobody"}, where="x.toml: [mouth]")
    preset = parse_preset(
        _preset_text('side = "upper"\nopen_only = true', "[mouth]\njaw = 0.2"), path=Path("x.toml")
    )
    again = parse_preset(preset.to_table(), path=Path("x.toml"))
    assert again.vectors == preset.vectors and again.mouth == preset.mouth
    import tomllib

    from elasticgl.face.presets import dumps_preset

    dumped = parse_preset(tomllib.loads(dumps_preset(preset)), path=Path("x.toml"))
    assert dumped.vectors == preset.vectors and dumped.mouth == preset.mouth


def test_donor_library_has_three_open_licensed_mouths():
    names = donor_names()
    assert len(names) >= 3 and "astronaut" in names
    readme = (data_dir() / "mouths" / "README.md").read_text(encoding="utf-8")
    for name in names:
        donor = load_donor(name)
        gap, width = donor.shape
        assert gap >= CLOSED_GAP and 0.7 < width < 1.4  # an open mouth, a mouth's width
        row = next(line for line in readme.splitlines() if f"`{name}.png`" in line)
        assert re.search(r"public domain|CC0", row)
    # a wide smile's narrow opening and a dropped jaw choose different donors
    assert choose_donor((0.15, 1.2)).name != choose_donor((0.4, 0.9)).name


def test_colour_matching_keeps_a_face_and_greys_a_grey_photo(hopper):
    image, pts = hopper
    colours = fm.face_colours(image, pts)
    lab = np.array([[80.0, 2.0, 12.0], [30.0, 25.0, 10.0]])
    np.testing.assert_allclose(fm.match_colour(lab, colours, colours), lab, atol=1e-9)
    grey = np.repeat(fm.srgb_to_lab(image / 255.0)[..., :1], 3, axis=2) * [1, 0, 0]
    grey_rgb = fm.lab_to_srgb(grey)
    grey_colours = fm.face_colours((grey_rgb * 255).round().astype(np.uint8), pts)
    moved = fm.match_colour(lab, colours, grey_colours)
    assert np.abs(moved[:, 1:]).max() < 1.0  # no colour on a grey photo


def test_srgb_lab_round_trip(rng):
    rgb = rng.uniform(0, 1, (500, 3))
    np.testing.assert_allclose(
        fm.lab_to_srgb(fm.srgb_to_lab(rgb)), rgb, atol=1e-5
    )  # 7-digit matrices


def test_procedural_teeth_sit_under_the_upper_lip(hopper):
    image, pts = hopper
    seam = seam_from_landmarks(pts, interocular_distance(pts))
    interior = fm.procedural_interior(image, pts, seam)
    for crop in (interior.upper, interior.lower):
        assert crop[0].max() == crop[-1].max() == crop[:, 0].max() == crop[:, -1].max() == 0
        assert 0 <= crop.min() and crop.max() <= 1
        assert (crop[..., :3] <= crop[..., 3:4] + 1e-6).all()  # premultiplied
    # sample the upper crop just below the upper seam and well above it, mid-mouth
    from elasticgl.core.reference import bilinear_sample

    t = np.array([0.0, 0.0])
    below = seam.to_image(t, seam.seam("upper", t)[0] + np.array([3.0, -4.0]))
    alpha = bilinear_sample(interior.upper, below - np.array(interior.origin))[:, 3]
    assert alpha[0] > 0.95 and alpha[1] == 0.0
    # the teeth are lighter than the skin, the cavity darker than the lips
    colours = fm.face_colours(image, pts)
    tooth = bilinear_sample(interior.upper, below[:1] - np.array(interior.origin))[0, :3]
    assert fm.srgb_to_lab(tooth)[0] > colours.skin[0]
    assert fm.srgb_to_lab(np.array(interior.cavity))[0] < colours.lips[0]


def test_an_open_neutral_shows_its_own_teeth_first():
    image = read_image(data_dir() / "astronaut.png")
    pts = sample_landmarks("astronaut")
    seam = seam_from_landmarks(pts, interocular_distance(pts))
    interior = fm.interior_for(image, pts, seam, "auto", opening=(0.3, 1.0))
    from elasticgl.core.reference import bilinear_sample

    # just below her upper inner lip the upper crop is her own image, unchanged
    t = np.array([0.0])
    p = seam.to_image(t, seam.seam("upper", t)[0] + 2.0)
    got = bilinear_sample(interior.upper, p - np.array(interior.origin))[0]
    own = bilinear_sample(image / 255.0, p)[0]
    assert got[3] == pytest.approx(1.0)
    np.testing.assert_allclose(got[:3], own, atol=0.02)


@pytest.mark.gl
def test_the_pipeline_prepares_a_layers_interior_once_per_image(gl, hopper):
    image, pts = hopper
    placed = load_preset("surprise").place(pts, use_detail=False, mouth=True)
    both, layer = fm.mouth_geometry(pts, placed.controls, placed.sides, placed.jaw)
    assert layer is not None and layer.interior is None and layer.source is not None
    calls = []
    spec = layer.source

    class Counting:
        def prepare(self, img):
            calls.append(img.shape)
            return spec.prepare(img)

    counted = dataclasses.replace(layer, source=Counting())
    frames = [gl.render(image, both, mouth=counted, intensity=s) for s in (0.3, 0.6, 1.0)]
    assert len(calls) == 1  # one image, three intensities: one interior
    eager = layer.with_interior(spec.prepare(image))
    assert np.array_equal(frames[-1], gl.render(image, both, mouth=eager))
    assert not np.array_equal(frames[0], frames[-1])


# ----------------------------------------------------------------------- command line


@pytest.mark.gl
def test_render_mouth_modes_and_closed_is_the_closed_variant(tmp_path, gl):
    from elasticgl.apps.cli.command import main

    hopper = str(data_dir() / "hopper.jpg")
    out = {m: tmp_path / f"{m.replace(':', '_')}.png" for m in ("auto", "closed", "donor:open")}
    for mode, path in out.items():
        # --no-fade, --creases 0: the face's fade (docs/method.md 4.12) and the crease layer
        # (E7) are no part of the render of before
        args = [
            "render",
            hopper,
            "--preset",
            "surprise",
            "--mouth",
            mode,
            "--no-fade",
            "--creases",
            "0",
        ]
        assert main([*args, "-o", str(path), "-q"]) == 0
    image, pts = read_image(data_dir() / "hopper.jpg"), sample_landmarks("hopper")
    closed = load_preset("surprise").place(pts)
    want = gl.render(image, closed.controls, detail=closed.detail)
    assert np.array_equal(read_image(out["closed"]), want)  # the render of before
    opened = read_image(out["auto"])
    assert not np.array_equal(opened, want)
    # below the upper lip, where the closed lips were, the interior shows now: teeth and the
    # dark cavity, far from the lips' colours
    iod = np.linalg.norm(pts[36:42].mean(axis=0) - pts[42:48].mean(axis=0))
    c = (pts[[62, 66]].mean(axis=0) + np.array([0.0, 0.12 * iod])).round().astype(int)
    patch = (slice(c[1] - 3, c[1] + 4), slice(c[0] - 10, c[0] + 11))
    change = np.abs(opened[patch].astype(float) - want[patch]).mean()
    assert change > 15  # measured 22 levels on hopper (teeth over the lower lip's red)


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ("donor:nobody", r"--mouth: no bundled donor mouth 'nobody'"),
        ("missing.jpg", r"--mouth: 'missing.jpg' is not auto, closed"),
    ],
)
def test_render_bad_mouth_is_one_line_exit_2(tmp_path, capsys, value, message):
    from elasticgl.apps.cli.command import main

    hopper = str(data_dir() / "hopper.jpg")
    code = main(
        ["render", hopper, "--preset", "happy", "--mouth", value, "-o", str(tmp_path / "o.png")]
    )
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and re.search(message, err)


@pytest.mark.gl
def test_an_animation_parts_the_lips_continuously(gl):
    from elasticgl.animate import frames
    from elasticgl.io.timeline import Timeline

    image, pts = read_image(data_dir() / "hopper.jpg"), sample_landmarks("hopper")
    timeline = Timeline.from_presets(["surprise"], duration=1.0, ease="linear", loop="once")
    clip = list(frames(image, timeline, fps=8, landmarks=pts, renderer=gl, mouth="auto"))
    assert np.array_equal(clip[0], image)  # weight 0: the input
    # the last frame is the still render of the expression with its mouth open
    placed = load_preset("surprise").place(pts, mouth=True)
    both, layer = fm.mouth_layer(image, pts, placed.controls, placed.sides, placed.jaw)
    still = gl.render(image, both, detail=placed.detail, mouth=layer)
    assert np.abs(clip[-1].astype(int) - still).max() <= 1
    # no pop: each step changes the mouth region about as much as the one before
    c = pts[48:68].mean(axis=0).astype(int)
    region = (slice(c[1] - 40, c[1] + 60), slice(c[0] - 50, c[0] + 50))
    steps = [
        np.abs(b[region].astype(float) - a[region]).mean() for a, b in itertools.pairwise(clip)
    ]
    assert max(steps) < 3.0 * np.median(steps)


def test_fit_opens_the_mouth_of_an_open_example(tmp_path):
    import os

    from elasticgl.apps.cli.command import main

    astronaut = data_dir() / "astronaut.png"
    out = tmp_path / "open.toml"
    hopper = str(data_dir() / "hopper.jpg")
    argv = ["fit", hopper, str(astronaut), "--landmarks-only", "--force", "-q", "-o", str(out)]
    assert main(argv) == 0
    preset = load_preset(out)
    assert preset.mouth is not None and 0.0 <= preset.mouth.jaw <= 0.6
    want = Path(os.path.relpath(astronaut, tmp_path)).as_posix()
    assert preset.mouth.source == want  # the example, relative to the preset
