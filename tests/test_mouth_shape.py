"""How far a face's lips part or close (face/mouth_shape.py), its presets' figures on every
test face, and the interior's parts that follow the opening's shape (face/mouth.py)."""

from __future__ import annotations

import dataclasses
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from elasticgl.core.mouth import CLOSED_GAP, MouthInterior, seam_from_landmarks, sheet
from elasticgl.face import mouth as fm
from elasticgl.face import mouth_shape as msh
from elasticgl.face.frame import interocular_distance
from elasticgl.face.landmarks import detector_available, sample_landmarks
from elasticgl.face.presets import load_preset
from elasticgl.io.images import read_image
from elasticgl.resources import data_dir

FACES = Path(__file__).parent / "data"
#: the real test photographs (tests/data), their landmarks detected
DETECTED = (
    "king_neutral",
    "turned_neutral",
    "obama3_neutral",
    "obama_smiling",
    "biden_turned_smiling",
)
needs_detector = pytest.mark.skipif(
    not detector_available(), reason="the elasticgl[landmarks] extra is absent"
)


@cache
def face(name: str) -> tuple[np.ndarray, np.ndarray]:
    """A test face's image and landmarks: bundled (hopper, astronaut) or detected."""
    if name in ("hopper", "astronaut"):
        suffix = "jpg" if name == "hopper" else "png"
        return read_image(data_dir() / f"{name}.{suffix}")[..., :3], sample_landmarks(name)
    from elasticgl.face.landmarks import detect_landmarks

    image = read_image(FACES / f"{name}.jpg")[..., :3]
    return image, detect_landmarks(image)


def every_face() -> list:
    return ["hopper", "astronaut", *(pytest.param(n, marks=needs_detector) for n in DETECTED)]


def placed_layer(name: str, preset: str, intensity: float = 1.0):  # type: ignore[no-untyped-def]
    _, pts = face(name)
    placed = load_preset(preset).place(pts, use_detail=False, mouth=True, intensity=intensity)
    both, layer = msh.opened_layer(
        pts, placed.controls, placed.sides, placed.jaw, close=placed.close
    )
    return pts, both, layer


def lips_apart(pts, both, layer, t: np.ndarray) -> np.ndarray:  # type: ignore[no-untyped-def]
    """The opened gap (IOD) between the seams at ``t``: lower sheet's minus upper sheet's."""
    seam = layer.seam
    pu = seam.to_image(t, seam.seam("upper", t)[0])
    pl = seam.to_image(t, seam.seam("lower", t)[0])
    with np.errstate(under="ignore"):
        du = sheet(pu, both, layer, "upper")[0]
        dl = sheet(pl, both, layer, "lower")[0]
    gap: np.ndarray = ((pl + dl) - (pu + du)) @ np.array(seam.normal) / seam.iod
    return gap


@pytest.mark.parametrize("name", every_face())
def test_happy_shows_teeth_and_surprise_drops_the_jaw_on_every_face(name):
    """Issue 22: at intensity 1 happy's inner lips are >= 0.15 IOD apart (the jaw drops what
    the lip lift leaves short) and surprise's chin drops >= 0.3 IOD, the turned and
    the smiling faces included."""
    pts, both, layer = placed_layer(name, "happy")
    assert layer is not None
    assert msh.model_gap(pts, both, layer) >= 0.15
    pts, both, layer = placed_layer(name, "surprise")
    chin = pts[8:9]
    with np.errstate(under="ignore"):
        drop = sheet(chin, both, layer, "lower")[0] @ np.array(layer.seam.normal)
    assert drop[0] / layer.seam.iod >= 0.3


CLOSED_STARTS = ("king_neutral", "obama3_neutral")


@pytest.mark.parametrize(
    "name", ["hopper", *(pytest.param(n, marks=needs_detector) for n in CLOSED_STARTS)]
)
def test_disgust_raises_the_upper_lip_over_the_teeth(name):
    """Issue 22: disgust's opening comes from the raised upper lip, not from a dropped lower
    lip (which read as the "o" of surprise): on a closed start the upper seam's middle rises
    >= 0.11 IOD, the lower lip's middle drops at most half as far, and the lift is broad
    (at half way to the corners at least 0.3 of the middle's: a squared arch, not a
    peak). Before, the middle rose 0.09-0.13 with the sides at 0.15 of it and the lower lip
    dropped 0.06-0.1."""
    _, both, layer = placed_layer(name, "disgust")
    assert layer is not None and layer.jaw is None
    seam = layer.seam
    t = np.array([-0.5, 0.0, 0.5])
    upper = seam.to_image(t, seam.seam("upper", t)[0])
    lower = seam.to_image(t, seam.seam("lower", t)[0])
    with np.errstate(under="ignore"):
        rise = -(sheet(upper, both, layer, "upper")[0] @ np.array(seam.normal)) / seam.iod
        drop = (sheet(lower, both, layer, "lower")[0] @ np.array(seam.normal)) / seam.iod
    assert rise[1] >= 0.11
    assert drop[1] <= 0.5 * rise[1]
    assert 0.5 * (rise[0] + rise[2]) >= 0.3 * rise[1]
    assert load_preset("disgust").mouth.source == "donor:smile"


@pytest.mark.parametrize("name", ["astronaut", pytest.param("obama_smiling", marks=needs_detector)])
def test_disgust_closes_a_smile_before_baring_the_upper_teeth(name):
    """From a smile showing its teeth, disgust's lower lip first closes the smile's own
    opening (``close = 1``), so the raised upper lip bares the upper row over a lip gap of
    0.08-0.2 IOD; without it the lips gaped 0.31-0.36 IOD apart and the start's own teeth
    were stretched tall."""
    pts, both, layer = placed_layer(name, "disgust")
    assert layer is not None
    assert 0.08 <= msh.model_gap(pts, both, layer) <= 0.2


def test_jaw_for_gap_reaches_the_gap_and_never_lowers_the_jaw():
    _, pts = face("hopper")
    placed = load_preset("happy").place(pts, use_detail=False, mouth=True)
    jaw = msh.jaw_for_gap(pts, placed.controls, placed.sides, 0.0, 0.3)
    both, layer = msh.opened_layer(pts, placed.controls, placed.sides, jaw)
    assert msh.model_gap(pts, both, layer) == pytest.approx(0.3, abs=2e-3)
    # already apart further than asked: the jaw stays
    assert msh.jaw_for_gap(pts, placed.controls, placed.sides, jaw, 0.1) == jaw


@pytest.mark.parametrize("name", ["astronaut", pytest.param("obama_smiling", marks=needs_detector)])
@pytest.mark.parametrize("preset", ["sad", "anger"])
def test_closed_lip_presets_close_an_open_start(name, preset):
    """From a smile with the teeth showing, sad and anger carry the lower lip up to the
    upper one: the sheets overlap along the whole opening (the interior is covered, not
    squashed), by about PRESS and nowhere by more than 0.05 IOD (the lower lip is not
    swallowed), and neither sheet folds."""
    from elasticgl.core.mouth import find_side_folds

    pts, both, layer = placed_layer(name, preset)
    assert layer is not None and layer.lower and not layer.upper and layer.jaw is None
    t = np.linspace(-0.9, 0.9, 37)
    own = layer.seam.gap(t) / layer.seam.iod
    assert own.max() > 0.1  # the start's lips are apart
    apart = lips_apart(pts, both, layer, t)
    opened = own > 0.03
    assert apart[opened].max() <= 0.0
    assert apart.min() >= -0.05
    image, _ = face(name)
    folds = find_side_folds(both, layer, image.shape[:2])
    assert min(folds.upper, folds.lower) > 0.05


def test_closing_is_continuous_with_intensity():
    """An animation from a smile to sad closes the lips step by step: the gap at the middle
    falls monotonically from the start's own, by about a tenth each tenth of intensity."""
    gaps = []
    for s in np.linspace(0.0, 1.0, 11):
        pts, both, layer = placed_layer("astronaut", "sad", float(s))
        if layer is None:
            seam = seam_from_landmarks(pts, interocular_distance(pts))
            gaps.append(float(seam.gap(np.array([0.0]))[0] / seam.iod))
            continue
        gaps.append(float(lips_apart(pts, both, layer, np.array([0.0]))[0]))
    steps = np.diff(gaps)
    assert (steps < 0).all()
    assert steps.min() > 2.0 * steps.mean()  # no step is more than twice the mean step


def test_fear_opens_from_closed_lips_on_an_open_start():
    """fear closes the start's own opening first, then parts the lips by its least gap."""
    pts, both, layer = placed_layer("astronaut", "fear")
    table = load_preset("fear").mouth
    assert table is not None and table.close == 1.0 and table.gap >= 0.2
    assert msh.model_gap(pts, both, layer) == pytest.approx(table.gap, abs=5e-3)


def test_closure_vectors_are_empty_on_closed_lips():
    _, pts = face("hopper")
    seam = seam_from_landmarks(pts, interocular_distance(pts))
    assert seam.gap(np.linspace(-1, 1, 9)).max() == 0.0
    assert msh.closure_vectors(pts, seam, (), 1.0) == ()
    _, pts = face("astronaut")
    seam = seam_from_landmarks(pts, interocular_distance(pts))
    assert msh.closure_vectors(pts, seam, (), 0.0) == ()
    vectors = msh.closure_vectors(pts, seam, (), 1.0)
    assert vectors and all(c.d0 > 0 for c in vectors)
    up = -np.array(seam.normal)
    assert all(np.allclose(c.direction, up) for c in vectors)  # up the face


@pytest.mark.gl
@pytest.mark.parametrize(("intensity", "covered"), [(1.0, True), (0.5, False)])
def test_a_closed_smile_shows_no_interior(gl, intensity, covered):
    """sad on the smiling astronaut rendered twice, every interior layer and the cavity
    magenta, then green: at intensity 1 no pixel differs by more than 2 levels (the lips
    cover the interior; the lip edge's anti-aliasing may blend a trace); at 0.5 the lips
    are half way and hundreds do (the test sees the interior when there is one)."""
    image, pts = face("astronaut")
    placed = load_preset("sad").place(pts, use_detail=False, mouth=True, intensity=intensity)
    both, layer = fm.mouth_layer(
        image, pts, placed.controls, placed.sides, placed.jaw, close=placed.close
    )
    assert layer is not None and layer.interior is not None
    renders = []
    for colour in ((1.0, 0.0, 1.0), (0.0, 1.0, 0.0)):
        paint = np.zeros_like(layer.interior.upper)
        paint[1:-1, 1:-1] = (*colour, 1.0)
        painted = MouthInterior(layer.interior.origin, paint, paint, colour)
        renders.append(gl.render(image, both, mouth=layer.with_interior(painted)).astype(int))
    seen = (np.abs(renders[0] - renders[1]).max(axis=2) > 2).sum()
    if covered:
        assert seen == 0
    else:
        assert seen > 100


def test_own_split_follows_the_dark_line_between_the_rows():
    """An open mouth whose own upper teeth end at 0.7 of the opening (a dark line there):
    the split is at 0.7 of the gap, so the upper teeth ride the upper face whole."""
    image, pts = face("astronaut")
    seam = seam_from_landmarks(pts, interocular_distance(pts))
    grid = fm.crop_grid(seam, image.shape[:2])
    assert grid.gap.max() >= CLOSED_GAP * seam.iod
    painted = image.copy()
    x0, y0 = int(grid.origin[0]), int(grid.origin[1])
    frac = np.where(grid.gap > 0, grid.v_upper / np.maximum(grid.gap, 1e-9), -1.0)
    level = np.where(np.abs(frac - 0.7) < 0.08, 30, 220).astype(np.uint8)
    h, w = grid.shape
    painted[y0 : y0 + h, x0 : x0 + w] = level[..., None]
    split = fm.own_split(painted, seam, grid)
    middle = (np.abs(grid.t) < 0.5) & (grid.gap > 0.1 * seam.iod)
    np.testing.assert_allclose(split[middle] / grid.gap[middle], 0.7, atol=0.04)


def test_a_wide_skin_spread_never_whitens_the_teeth():
    """A sepia print with a deep shadow has a wide lightness spread: a donor's teeth, 25 L*
    above its skin, land at most 25 above the subject's skin (they were clipped to white
    when the spreads' ratio, 1.4, scaled them), and its dark mouth 40 below, not 56; a
    flatter photo still shrinks them."""
    source = fm.FaceColours(
        np.array([60.0, 15.0, 20.0]), np.array([10.0, 3.0, 4.0]),
        np.array([50.0, 20.0, 12.0]), np.array([75.0, 3.0, 5.0]),
    )  # fmt: skip
    target = dataclasses.replace(
        source, skin=np.array([64.0, 3.0, 10.0]), skin_std=np.array([22.0, 0.5, 1.0])
    )
    lab = np.array([[85.0, 2.0, 8.0], [20.0, 10.0, 5.0]])
    moved = fm.match_colour(lab, source, target)
    assert moved[0, 0] <= 64.0 + 25.0 + 1e-9
    assert moved[1, 0] == pytest.approx(64.0 - 40.0)  # never stretched
    flat = dataclasses.replace(target, skin_std=np.array([8.0, 0.5, 1.0]))
    shrunk = fm.match_colour(lab, source, flat)
    assert shrunk[1, 0] == pytest.approx(64.0 - 40.0 * 0.8)
    assert shrunk[0, 0] < moved[0, 0]


def test_a_dark_donors_clipped_teeth_are_not_clipped_on_a_light_face():
    """The open donor (skin L* 54, its lower teeth clipped at 100) onto a light photo (skin
    75, lit skin 89): its teeth were shifted past 100 and clipped into a flat white blob;
    now everything above the donor's white lands at most at 100, in order, its shading
    kept; below the donor's white the lit skins' rise, capped by the room to white."""
    from elasticgl.face.donors import load_donor

    donor = load_donor("open")
    source = fm.FaceColours(donor.skin, donor.skin_std, donor.lips, donor.sclera)
    target = fm.FaceColours(
        np.array([74.9, 10.6, 9.9]), np.array([14.9, 2.8, 2.6]), np.array([63.6, 21.6, 9.1]),
        np.array([79.6, 5.0, -0.9]), 89.3,
    )  # fmt: skip
    white = max(source.highlight, float(source.sclera[0]))
    levels = np.linspace(white + 1.0, 100.0, 12)
    lab = np.stack([levels, np.full(12, 5.0), np.full(12, 8.0)], axis=1)
    moved = fm.match_colour(lab, source, target)[:, 0]
    assert moved.max() <= 100.0 + 1e-9
    assert (np.diff(moved) > 0.5).all()  # the teeth's shading is kept, not flattened
    lit = (89.3 - 74.9) / (source.highlight - source.skin[0])
    above = min(1.0, lit, (100.0 - 74.9) / (100.0 - source.skin[0]))
    below = np.array([[white - 5.0, 5.0, 8.0], [30.0, 5.0, 8.0]])
    rise = np.where(below[:, 0] > source.skin[0], above, 1.0)
    expected = 74.9 + (below[:, 0] - source.skin[0]) * rise
    np.testing.assert_allclose(fm.match_colour(below, source, target)[:, 0], expected)


def test_a_grey_photo_gets_grey_teeth_whatever_its_sclera_reads():
    """A grey photo whose detected sclera reads a faint blue (b* -3: the turned face) gets
    no blue teeth: its white's tint is no more saturated than its skin (none)."""
    source = fm.FaceColours(
        np.array([60.0, 15.0, 20.0]), np.array([10.0, 3.0, 4.0]),
        np.array([50.0, 20.0, 12.0]), np.array([75.0, 3.0, 5.0]),
    )  # fmt: skip
    grey = fm.FaceColours(
        np.array([54.2, 0.0, 0.0]), np.array([13.3, 0.0, 0.1]),
        np.array([33.6, 0.0, 0.0]), np.array([52.7, 0.2, -3.0]),
    )  # fmt: skip
    moved = fm.match_colour(np.array([[85.0, 2.0, 8.0], [20.0, 10.0, 5.0]]), source, grey)
    assert np.abs(moved[:, 1:]).max() < 0.05


def _donor_interior(name: str, **options):
    from elasticgl.face.donors import load_donor

    image, pts = face("hopper")
    seam = seam_from_landmarks(pts, interocular_distance(pts))
    donor = load_donor(name)
    theirs = fm.FaceColours(donor.skin, donor.skin_std, donor.lips, donor.sclera)
    interior = fm.interior_from_photo(
        image, seam, fm.face_colours(image, pts), donor.image, donor.seam, theirs,
        source=f"donor:{name}", **options,
    )  # fmt: skip
    return interior, fm.crop_grid(seam, image.shape[:2]), seam, donor


def test_a_smiles_upper_teeth_ride_the_upper_face_whole():
    """The smile donor shows its upper teeth only, down to its lower lip's shadow: the
    upper crop takes them whole (its rows part at its dark line, past 0.8 of its gap),
    not cut at the middle of the opening (their lower half rode the jaw, and a dark
    sliver of cavity opened through the teeth)."""
    interior, grid, seam, donor = _donor_interior("smile")
    k = donor.seam.iod / seam.iod
    gap_d = donor.seam.gap(np.array([0.0]))[0]
    mid = np.abs(grid.t) < 0.1
    at = mid & (np.abs(grid.v_upper - 0.75 * gap_d / k) < 0.6)
    assert at.any() and interior.upper[..., 3][at].min() > 0.9
    deep = mid & (np.abs(grid.v_lower - 0.5 * gap_d / k) < 0.6)
    assert interior.lower[..., 3][deep].max() < 0.1  # the lower crop is below its teeth


def test_a_photos_own_lip_inside_its_inner_lips_is_not_interior():
    """The astronaut donor's inner lower lip lies a little inside her landmarks: a pink band
    of wet lip at 0.85-1 of her gap, under her upper teeth. It was drawn as interior, a red
    smear across the teeth on Hopper's and obama3's fear; now it is cleared, the teeth kept."""
    interior, grid, seam, donor = _donor_interior("astronaut")
    k = donor.seam.iod / seam.iod
    gap_d = donor.seam.gap(np.array([0.0]))[0]
    margin = fm.LIP_MARGIN * donor.seam.iod
    mid = np.abs(grid.t) < 0.15

    def upper_alpha(f: float) -> float:
        at = mid & (np.abs(grid.v_upper - (f * gap_d - margin) / k) < 0.5)
        assert at.any()
        return float(interior.upper[..., 3][at].mean())

    assert upper_alpha(0.5) > 0.9  # her upper teeth
    assert upper_alpha(0.87) < 0.5  # her lip, under them


def test_a_crop_is_squeezed_by_as_much_as_its_sheet_stretches_it():
    """A sheet stretching the opening 2x (a lower lip drawn down over a narrow band) gets a
    lower crop half as tall, so the donor's lower teeth show at their own size (they were
    a tall white blob on AU26/27); without a stretch the crop is as before."""
    ones = np.ones(len(fm.PROFILE_T))
    plain, grid, _, _ = _donor_interior("open")
    same, *_ = _donor_interior("open", stretch=(ones, ones))
    np.testing.assert_array_equal(plain.lower, same.lower)
    squeezed, *_ = _donor_interior("open", stretch=(ones, 2.0 * ones))
    mid = (np.abs(grid.t) < 0.2) & (grid.v_lower > 0)
    tall = [(c[..., 3] > 0.5)[mid].sum() for c in (plain.lower, squeezed.lower)]
    assert tall[1] == pytest.approx(tall[0] / 2.0, rel=0.15)
    np.testing.assert_array_equal(plain.upper, squeezed.upper)


def test_each_corner_takes_the_light_of_its_own_side():
    """A face lit from one side (Hopper with the image's right half darkened to a third):
    the lit corner's fill is the lit lips' shadow, not the whole mouth's mean (the king's
    lit corner was a shadow's colour, a dark wedge), and a donor's dark corner pixels give
    way to it."""
    image, pts = face("hopper")
    seam = seam_from_landmarks(pts, interocular_distance(pts))
    shaded = image.copy()
    middle = round((pts[48, 0] + pts[54, 0]) / 2)
    shaded[:, middle:] = (shaded[:, middle:] / 3).astype(np.uint8)
    left, right = fm.corner_lips(shaded, seam)
    lit, _ = fm.corner_lips(image, seam)
    assert left[0] == pytest.approx(lit[0], abs=1.0) and right[0] < left[0] - 15.0
    interior = fm.procedural_interior(shaded, pts, seam)
    grid = fm.crop_grid(seam, image.shape[:2])
    lower = interior.lower
    rgb = lower[..., :3] / np.maximum(lower[..., 3:4], 1e-6)
    light = fm.srgb_to_lab(np.clip(rgb, 0, 1))[..., 0]
    band = (np.abs(np.abs(grid.t) - 0.95) < 0.03) & (grid.v_lower > 0) & (grid.v_lower < 3)
    on_left, on_right = band & (grid.t < 0), band & (grid.t > 0)
    assert light[on_left].mean() == pytest.approx(left[0] * fm.CORNER_LAB[0], abs=3.0)
    assert light[on_right].mean() < light[on_left].mean() - 10.0


def test_a_donor_interior_fills_a_taller_opening_toward_the_corners():
    """With the opened gap's profile, a donor's upper teeth reach the middle of an opening
    taller than its own (no wedge of cavity between two short rows); without it they
    stop at the donor's own half opening."""
    from elasticgl.face.donors import load_donor

    image, pts = face("hopper")
    seam = seam_from_landmarks(pts, interocular_distance(pts))
    colours = fm.face_colours(image, pts)
    donor = load_donor("smile")
    theirs = fm.FaceColours(donor.skin, donor.skin_std, donor.lips, donor.sclera)
    profile = np.full(len(fm.PROFILE_T), 0.3 * seam.iod)
    grid = fm.crop_grid(seam, image.shape[:2])
    at = (np.abs(np.abs(grid.t) - 0.6) < 0.03) & (np.abs(grid.v_upper - 0.1 * seam.iod) < 1.0)
    assert at.any()
    alpha = {}
    for key, prof in (("plain", None), ("profile", profile)):
        interior = fm.interior_from_photo(
            image, seam, colours, donor.image, donor.seam, theirs, source="donor:smile",
            profile=prof,
        )  # fmt: skip
        alpha[key] = interior.upper[..., 3][at].mean()
    assert alpha["profile"] > 0.9 and alpha["plain"] < 0.5


def test_the_mouth_corners_are_filled_not_cavity():
    """Between the seams toward the corners the lower crop is opaque (the corner fill),
    so an opening's corners show the lips' shadow, never black wedges."""
    image, pts = face("astronaut")
    seam = seam_from_landmarks(pts, interocular_distance(pts))
    interior = fm.procedural_interior(image, pts, seam)
    grid = fm.crop_grid(seam, image.shape[:2])
    corner = (np.abs(grid.t) > 0.93) & (np.abs(grid.t) < 0.99) & (grid.v_lower > 0)
    corner &= grid.v_lower < 0.2 * seam.iod
    assert corner.any() and interior.lower[..., 3][corner].min() > 0.95


@pytest.mark.gl
def test_an_animation_closes_a_smile_continuously(gl):
    """animate from the smiling astronaut to sad: the first frame is the input, and each
    step changes the mouth about as much as the one before (the lower lip rises step by
    step: no pop when the layer appears, no flash of interior)."""
    import itertools

    from elasticgl.animate import frames
    from elasticgl.io.timeline import Timeline

    image, pts = face("astronaut")
    timeline = Timeline.from_presets(["sad"], duration=1.0, ease="linear", loop="once")
    clip = list(frames(image, timeline, fps=8, landmarks=pts, renderer=gl, mouth="auto"))
    assert np.array_equal(clip[0][..., :3], image)
    c = pts[48:68].mean(axis=0).astype(int)
    region = (slice(c[1] - 25, c[1] + 25), slice(c[0] - 35, c[0] + 35))
    steps = [
        np.abs(b[region].astype(float) - a[region]).mean() for a, b in itertools.pairwise(clip)
    ]
    assert max(steps) < 3.0 * np.median(steps)
    # and the last frame has its lips closed: the still render of sad, the closing included
    placed = load_preset("sad").place(pts, mouth=True)
    both, layer = fm.mouth_layer(
        image, pts, placed.controls, placed.sides, placed.jaw, close=placed.close
    )
    still = gl.render(image, both, detail=placed.detail, mouth=layer)
    assert np.abs(clip[-1].astype(int) - still).max() <= 1
