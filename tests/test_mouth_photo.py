"""A photo's interior (`elasticgl.face.mouth.interior_from_photo`): where its rows split."""

from __future__ import annotations

import numpy as np

from elasticgl.core.mouth import seam_from_landmarks
from elasticgl.face import mouth as fm
from elasticgl.face.frame import interocular_distance
from elasticgl.face.landmarks import sample_landmarks
from elasticgl.io.images import read_image
from elasticgl.resources import data_dir


def _painted_example() -> tuple[np.ndarray, np.ndarray]:
    """The astronaut (lips apart) with its opening painted: white upper teeth down to 0.8
    of the way to the lower inner lip, a dark line to 0.9, a pink lip below."""
    image = read_image(data_dir() / "astronaut.png")[..., :3].copy()
    pts = sample_landmarks("astronaut")
    seam = seam_from_landmarks(pts, interocular_distance(pts))
    grid = fm.crop_grid(seam, image.shape[:2])
    frac = np.where(grid.gap > 0, grid.v_upper / np.maximum(grid.gap, 1e-9), -1.0)
    paint = np.where(frac[..., None] < 0.8, [240, 240, 235], [40, 20, 20])
    paint = np.where(frac[..., None] >= 0.9, [190, 110, 110], paint).astype(np.uint8)
    inside = (frac >= 0) & (frac <= 1.0) & (np.abs(grid.t) < 1.0)
    x0, y0 = int(grid.origin[0]), int(grid.origin[1])
    h, w = grid.shape
    crop = image[y0 : y0 + h, x0 : x0 + w]
    crop[inside] = paint[inside]
    return image, pts


def test_split_fractions_find_where_the_photos_upper_teeth_end():
    image, pts = _painted_example()
    seam = seam_from_landmarks(pts, interocular_distance(pts))
    ts, f = fm.split_fractions(image, seam)
    middle = np.abs(ts) < 0.5
    # the darkest point of the 0.8-0.9 line (its smoothing reaches 0.025 either side)
    assert np.all((f[middle] > 0.78) & (f[middle] < 0.92))


def test_a_photos_upper_teeth_ride_the_upper_layer_whole():
    """The upper layer carries the example's upper teeth down to their edge; the lower
    layer (which rides the dropped jaw) carries none of them. Cut halfway, as before, the
    lower half of the upper teeth rode the jaw and a dark line opened across them."""
    photo, their_pts = _painted_example()
    their_seam = seam_from_landmarks(their_pts, interocular_distance(their_pts))
    image = read_image(data_dir() / "hopper.jpg")[..., :3]
    pts = sample_landmarks("hopper")
    seam = seam_from_landmarks(pts, interocular_distance(pts))
    interior = fm.interior_from_photo(
        image,
        seam,
        fm.face_colours(image, pts),
        photo,
        their_seam,
        fm.face_colours(photo, their_pts),
        source="photo",
    )
    grid = fm.crop_grid(seam, image.shape[:2])
    middle = np.abs(grid.t) < 0.5
    lum = np.array([0.2126, 0.7152, 0.0722])

    def opaque_lum(layer: np.ndarray) -> np.ndarray:
        alpha = layer[..., 3]
        keep = middle & (alpha > 0.9)
        return (layer[..., :3][keep] / alpha[keep][:, None]) @ lum

    upper, lower = opaque_lum(interior.upper), opaque_lum(interior.lower)
    assert upper.size > 100 and lower.size > 20
    # teeth are the brightest thing in the example; the colour match keeps them above
    # the lip and the dark line
    teeth = np.percentile(upper, 90)
    assert np.mean(upper > 0.8 * teeth) > 0.5
    assert np.mean(lower > 0.8 * teeth) < 0.02


def test_a_lighter_face_keeps_the_teeths_shading_below_white():
    """The example's skin at L* 59, the subject's at 75 (obama_smiling onto the portrait):
    shifted by the skins' difference, teeth at 95 and the lines between them at 80 both
    clipped to white (a flat smear); compressed into the room to white they stay apart."""
    source = fm.FaceColours(
        np.array([59.4, 18.2, 24.4]), np.array([11.7, 3.4, 3.8]),
        np.array([45.0, 25.0, 15.0]), np.array([80.0, 1.0, 5.0]), 71.7,
    )  # fmt: skip
    target = fm.FaceColours(
        np.array([74.9, 10.6, 9.9]), np.array([14.9, 2.8, 2.6]),
        np.array([60.0, 25.0, 12.0]), np.array([88.0, 0.0, 3.0]), 89.3,
    )  # fmt: skip
    lab = np.array([[95.0, 0.0, 5.0], [80.0, 2.0, 8.0], [100.0, 0.0, 0.0]])
    moved = fm.match_colour(lab, source, target)
    assert moved[:, 0].max() <= 100.0 + 1e-9
    assert moved[0, 0] - moved[1, 0] >= 0.5 * (95.0 - 80.0)
    np.testing.assert_allclose(moved[2, 0], 100.0)


def test_the_upper_layer_is_opaque_down_to_where_the_lower_one_starts():
    """The two layers meet at the split; the upper one (drawn over the lower) is opaque
    there, so where the sheets coincide no cavity shows through between them (two
    half-covered edges drew a dark line along the teeth's edge in fear)."""
    photo, their_pts = _painted_example()
    their_seam = seam_from_landmarks(their_pts, interocular_distance(their_pts))
    image = read_image(data_dir() / "hopper.jpg")[..., :3]
    pts = sample_landmarks("hopper")
    seam = seam_from_landmarks(pts, interocular_distance(pts))
    interior = fm.interior_from_photo(
        image,
        seam,
        fm.face_colours(image, pts),
        photo,
        their_seam,
        fm.face_colours(photo, their_pts),
        source="photo",
    )
    grid = fm.crop_grid(seam, image.shape[:2])
    k = their_seam.iod / seam.iod
    ts, f = fm.split_fractions(photo, their_seam)
    gap_d = their_seam.gap(grid.t.ravel()).reshape(grid.shape)
    split_d = np.interp(grid.t, ts, f) * gap_d
    # crop pixels whose sample lies within half a pixel above the split
    near = (
        (np.abs(grid.t) < 0.5)
        & (grid.v_upper * k <= split_d)
        & (grid.v_upper * k > split_d - 0.5 * k)
    )
    assert near.sum() > 10
    assert interior.upper[..., 3][near].min() > 0.99


def test_a_same_persons_photo_keeps_its_lip_pixels_a_donor_does_not():
    """A donor's own lip inside its inner lips is cleared (the astronaut's wet lower lip was
    a red smear on another face); a photo of the same person (``interior_for`` with
    ``photo``) keeps its lip-coloured pixels: cleared, its gums and inner lip opened
    notches of cavity along its teeth (the fit's obama_smiling render)."""
    image = read_image(data_dir() / "hopper.jpg")[..., :3]
    pts = sample_landmarks("hopper")
    seam = seam_from_landmarks(pts, interocular_distance(pts))
    photo = read_image(data_dir() / "astronaut.png")[..., :3]
    their_pts = sample_landmarks("astronaut")
    their_seam = seam_from_landmarks(their_pts, interocular_distance(their_pts), open_margin=0.0)
    args = (image, seam, fm.face_colours(image, pts), photo, their_seam)
    theirs = fm.face_colours(photo, their_pts)
    cleared = fm.interior_from_photo(*args, theirs, source="photo")
    kept = fm.interior_from_photo(*args, theirs, source="photo", clear_lip=False)
    lost = kept.upper[..., 3] - cleared.upper[..., 3]
    assert lost.max() > 0.5 and lost.min() >= 0.0  # the switch clears lip pixels only
    as_photo = fm.interior_for(
        image, pts, seam, "photo", opening=(0.2, 0.6), photo=(photo, their_pts, "photo")
    )
    np.testing.assert_array_equal(as_photo.upper, kept.upper)
    np.testing.assert_array_equal(as_photo.lower, kept.lower)
