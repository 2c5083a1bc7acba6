"""Where a mouth's interior comes from (docs/mouth.md): the neutral's own, a photo, a donor
or a procedural one, each made into the two premultiplied crops of
:class:`elasticgl.core.mouth.MouthInterior` in the neutral image's frame.

The upper crop is what rides the upper face (upper teeth, just below the upper inner lip),
the lower crop what rides the jaw (lower teeth and tongue, above the lower inner lip). Both
are built per crop pixel from its seam coordinates: ``v_U`` pixels below the upper seam and
``v_L`` pixels above the lower seam (elasticgl.core.mouth).

Sources (``--mouth``):

* the neutral's own opening: where its inner lips are apart, the pixels between them (its
  own teeth) ride the sides they belong to, split at the middle of the opening; beyond
  them the cavity shows. Always used when the neutral's mouth is open;
* a photo of the same person (or a donor from the bundled library): its interior, mapped
  column by column so that its upper inner lip lies on the neutral's upper seam (the upper
  crop) and its lower inner lip on the lower seam (the lower crop), colour-matched to the
  subject by the Lab statistics of skin (:func:`match_colour`);
* procedural: tooth arches (incisors to premolars, receding and shaded toward the corners),
  a tongue behind the lower teeth, coloured from the subject's sclera, lips and skin.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, ParamSpec, TypeVar

import numpy as np

from elasticgl.core.controls import ControlVector
from elasticgl.core.dtypes import to_float
from elasticgl.core.mouth import CLOSED_GAP, MouthInterior, MouthLayer, MouthSeam
from elasticgl.face.mouth_colour import (
    FaceColours,
    face_colours,
    lab_to_srgb,
    match_colour,
    srgb_to_lab,
)

#: where along the chord (t) a mouth spec records its opened gap (``MouthSpec.profile``)
PROFILE_T = np.linspace(-1.0, 1.0, 21)
#: the crop reaches this far (IOD) above the upper seam and below the lower one; an
#: opening's sheets land within it (its lips apart by less than 0.6 IOD).
CROP_REACH = 0.6
#: procedural teeth (IOD): the upper incisors' visible height, the lower ones', the edges
#: between teeth along the arch from the middle (half widths, projected), the tongue's depth
UPPER_TOOTH = 0.12
LOWER_TOOTH = 0.07
UPPER_EDGES = (0.0, 0.105, 0.19, 0.255, 0.305, 0.35, 0.39)
LOWER_EDGES = (0.0, 0.06, 0.12, 0.175, 0.225, 0.27)
TONGUE = 0.1
#: the cavity's colour: the lips' Lab times this (dark, a little red)
CAVITY_LAB = np.array([0.5, 0.9, 0.6])
#: the tongue's: the lips' Lab times this
TONGUE_LAB = np.array([0.8, 0.95, 0.8])
#: the mouth's corners inside the lips (the cheeks' inner side, in the lips' shadow): the
#: lips' Lab times this, faded in from CORNER_FROM to 1 of the way to each corner (|t|)
CORNER_LAB = np.array([0.8, 0.95, 0.9])
CORNER_FROM = 0.45
#: toward the corners a photo's pixels this much (L*) darker than the fill are cleared
CORNER_CLEAR = 10.0
#: a photo's interior fades out between these fractions of the way to the corners (|t|),
#: where the corner fill (CORNER_LAB) takes over from its dark corners
PHOTO_FADE = (0.7, 0.98)
#: a photo's interior is sampled from this far (IOD) inside its inner lips, so that a
#: landmark a little off the lip edge brings no band of lip into the opening
LIP_MARGIN = 0.012
#: within this far (IOD) of a photo's inner lips, pixels within LIP_LIKE (Lab distance,
#: fully at 8 less) of its lips' colour are its own lip, not its interior: they are cleared
LIP_BAND = 0.05
LIP_LIKE = 18.0
#: where an opened mouth is taller than a photo's, a column's scale shrinks (its rows
#: grow) to at most 1 / STRETCH_MIN times the IODs' ratio: beyond, the cavity shows
#: between the rows, as in a mouth that opens wide (a donor's teeth stretched further were
#: a white blob on a dropped jaw)
STRETCH_MIN = 0.7
#: the band (IOD) inside each seam over which a sheet's stretch across the opening is
#: measured (``MouthSpec.stretch``): about a row of teeth
STRETCH_BAND = 0.08


_P = ParamSpec("_P")
_R = TypeVar("_R")


def _no_underflow(fn: Callable[_P, _R]) -> Callable[_P, _R]:
    """Run ``fn`` with float underflow ignored: fading terms that round to 0 are 0."""

    @functools.wraps(fn)
    def run(*args: _P.args, **kwargs: _P.kwargs) -> _R:
        with np.errstate(under="ignore"):
            return fn(*args, **kwargs)

    return run


# ------------------------------------------------------------------------------- crops


@dataclass(frozen=True)
class CropGrid:
    """The crop's pixel centres in seam coordinates."""

    origin: tuple[float, float]
    shape: tuple[int, int]
    t: np.ndarray  # (h, w) position along the chord, -1..1 between the corners
    v_upper: np.ndarray  # pixels below the upper seam
    v_lower: np.ndarray  # pixels above the lower seam
    gap: np.ndarray  # the neutral's own opening at t (pixels)


def crop_grid(seam: MouthSeam, image_shape: tuple[int, int]) -> CropGrid:
    """A crop around the mouth: the chord's length and a margin across, CROP_REACH IOD above
    and below its seams, with one transparent pixel of border."""
    reach = CROP_REACH * seam.iod
    corners = np.array(
        [seam.to_image(np.array([t]), np.array([o]))[0]
         for t in (-1.25, 1.25) for o in (-reach + seam.split_offset, reach + seam.split_offset)]
    )  # fmt: skip
    x0 = math.floor(corners[:, 0].min()) - 1
    y0 = math.floor(corners[:, 1].min()) - 1
    x1 = math.ceil(corners[:, 0].max()) + 1
    y1 = math.ceil(corners[:, 1].max()) + 1
    height, width = y1 - y0, x1 - x0
    ys, xs = np.mgrid[0:height, 0:width]
    pts = np.stack([xs.ravel() + x0 + 0.5, ys.ravel() + y0 + 0.5], axis=1)
    t, o = seam.frame(pts)
    su = seam.seam("upper", t)[0]
    sl = seam.seam("lower", t)[0]
    shape = (height, width)
    return CropGrid(
        (float(x0), float(y0)),
        shape,
        t.reshape(shape),
        (o - su).reshape(shape),
        (sl - o).reshape(shape),
        (sl - su).reshape(shape),
    )


def _premultiply(rgb: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    out = np.zeros((*alpha.shape, 4), np.float32)
    out[..., :3] = rgb * alpha[..., None]
    out[..., 3] = alpha
    out[0, :] = out[-1, :] = out[:, 0] = out[:, -1] = 0.0  # the transparent border
    return out


def _ramp(x: np.ndarray, edge: np.ndarray | float, width: np.ndarray | float = 1.0) -> np.ndarray:
    """1 below ``edge``, 0 above, a linear ramp ``width`` px wide (anti-aliased)."""
    return np.clip((edge - x) / width + 0.5, 0.0, 1.0)


def _tooth_pattern(x: np.ndarray, edges: tuple[float, ...], iod: float) -> np.ndarray:
    """Darkening (0-1) on the gaps between teeth at half-widths ``edges`` (IOD) from the
    middle, a line about 1.5 % of an IOD wide; ``x`` is IOD from the middle."""
    dark = np.zeros_like(x)
    sigma = max(0.005, 0.5 / iod)
    with np.errstate(under="ignore"):  # far from a gap the darkening is 0
        for e in edges:
            dark = np.maximum(dark, np.exp(-0.5 * ((np.abs(x) - e) / sigma) ** 2))
    return dark


@_no_underflow
def procedural_interior(
    image: np.ndarray, points: np.ndarray, seam: MouthSeam, *, colours: FaceColours | None = None
) -> MouthInterior:
    """A drawn interior: upper teeth below the upper lip, lower teeth and a tongue above
    the lower lip, the cavity's colour from the lips; the neutral's own opening first."""
    colours = face_colours(image, points) if colours is None else colours
    grid = crop_grid(seam, image.shape[:2])
    iod = seam.iod
    x = grid.t * seam.half / iod  # IOD from the middle along the chord
    # teeth: a little yellower and darker than the sclera in the same light, never darker
    # than the skin beside them
    chroma = float(np.hypot(*(colours.skin[1:] - colours.sclera[1:])))
    saturation = float(np.clip(chroma / 15.0, 0.0, 1.2))  # a grey photo: 0
    teeth_lab = colours.sclera * np.array([0.95, 1.0, 1.0]) + np.array([0.0, 0.5, 7.0]) * saturation
    teeth_lab[0] = float(np.clip(max(teeth_lab[0], colours.skin[0] + 8.0), 45.0, 90.0))
    cavity = lab_to_srgb(colours.lips * CAVITY_LAB)
    tongue_lab = colours.lips * TONGUE_LAB
    # upper teeth: height falling toward the corners, receding into shade
    reach_u = UPPER_EDGES[-1]
    height_u = UPPER_TOOTH * iod * np.sqrt(np.clip(1.0 - (x / reach_u) ** 2, 0.0, None))
    shade_u = 1.0 - 0.45 * np.clip(np.abs(x) / reach_u, 0, 1) ** 3
    gaps_u = _tooth_pattern(x, UPPER_EDGES[1:], iod)
    lab_u = np.broadcast_to(teeth_lab, (*grid.shape, 3)).copy()
    lab_u[..., 0] *= shade_u * (1.0 - 0.18 * gaps_u)
    # the incisal edge is a little translucent (greyer)
    tip = np.clip(1.0 - (height_u - grid.v_upper) / (0.02 * iod), 0.0, 1.0)
    lab_u[..., 0] -= 8.0 * tip
    alpha_u = _ramp(grid.v_upper, height_u) * (grid.v_upper > -1.0) * (np.abs(x) < reach_u)
    # lower teeth, shorter and in the upper lip's shadow less; the tongue behind them
    reach_l = LOWER_EDGES[-1]
    height_l = LOWER_TOOTH * iod * np.sqrt(np.clip(1.0 - (x / reach_l) ** 2, 0.0, None))
    shade_l = 0.85 - 0.5 * np.clip(np.abs(x) / reach_l, 0, 1) ** 2
    gaps_l = _tooth_pattern(x, LOWER_EDGES[1:], iod)
    lab_l = np.broadcast_to(teeth_lab, (*grid.shape, 3)).copy()
    lab_l[..., 0] *= shade_l * (1.0 - 0.18 * gaps_l)
    teeth_l = _ramp(grid.v_lower, height_l)
    tongue_rgb, tongue = _tongue(grid, tongue_lab, iod, height_l)
    rgb_l = teeth_l[..., None] * lab_to_srgb(lab_l) + (1.0 - teeth_l[..., None]) * tongue_rgb
    alpha_l = np.maximum(teeth_l, tongue) * (grid.v_lower > -1.0)
    layers = ((lab_to_srgb(lab_u), alpha_u), (rgb_l, alpha_l))
    return _finish_interior(image, seam, grid, layers, colours, cavity, "procedural")


def _tongue(
    grid: CropGrid, lab: np.ndarray, iod: float, start: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The tongue behind the lower teeth: its colour (h, w, 3) and alpha, fading over
    TONGUE IOD beyond ``start`` px above the lower lip and toward the corners."""
    alpha = np.clip(1.0 - (grid.v_lower - start) / (TONGUE * iod), 0.0, 1.0)
    alpha = 0.9 * alpha * np.clip(1.0 - np.abs(grid.t) / 0.7, 0.0, 1.0) * (grid.v_lower >= start)
    rgb = lab_to_srgb(np.broadcast_to(lab, (*grid.shape, 3)))
    return rgb, alpha


def _own_open(grid: CropGrid, iod: float) -> bool:
    """Whether the neutral's own lips are apart (its interior is then its own)."""
    return bool(grid.gap.max() >= CLOSED_GAP * iod)


def own_split(image: np.ndarray, seam: MouthSeam, grid: CropGrid) -> np.ndarray:
    """Where the neutral's own upper teeth end: (h, w) pixels below the upper seam
    (:func:`split_fractions` of its own opening, times its gap)."""
    ts, f = split_fractions(image, seam)
    split: np.ndarray = np.interp(grid.t, ts, f) * grid.gap
    return split


def split_fractions(image: np.ndarray, seam: MouthSeam) -> tuple[np.ndarray, np.ndarray]:
    """Where an open mouth's upper teeth end, as a fraction of its gap along the chord:
    ``(t, f)``, 81 values each.

    Along each of 81 chords across the opening the split is the darkest point (the
    luminance smoothed over a tenth of the gap) between 0.35 and 0.95 of the way to the
    lower lip: the dark line between the rows of teeth, or the lower lip's shadow when
    only the upper teeth show (they then ride the upper face whole, not cut in half);
    smoothed along the chord, 0.5 of the gap where the lips are under 2 px apart.
    """
    from elasticgl.core.reference import bilinear_sample

    lum = to_float(image)[..., :3] @ np.array([0.2126, 0.7152, 0.0722])
    ts = np.linspace(-1.0, 1.0, 81)
    fractions = np.linspace(0.35, 0.95, 25)
    su = seam.seam("upper", ts)[0]
    gap = np.maximum(seam.gap(ts), 0.0)
    o = su[:, None] + fractions[None, :] * gap[:, None]
    pts = seam.to_image(np.repeat(ts, len(fractions)), o.ravel())
    values = bilinear_sample(lum[..., None], pts)[:, 0].reshape(len(ts), len(fractions))
    kernel = np.ones(3) / 3.0
    smooth = np.stack([np.convolve(np.pad(r, 1, mode="edge"), kernel, "valid") for r in values])
    f = fractions[np.argmin(smooth, axis=1)]
    f = np.where(gap >= 2.0, f, 0.5)
    f = np.convolve(np.pad(f, 4, mode="edge"), np.ones(9) / 9.0, "valid")
    return ts, f


def corner_lips(image: np.ndarray, seam: MouthSeam) -> tuple[np.ndarray, np.ndarray]:
    """The Lab of the lips beside each corner (t < 0, t > 0): the mean over the bands
    0.015-0.06 IOD outside both seams, from 0.5 to 0.9 of the way to that corner. A face
    lit from one side has a lit corner and a shaded one; the lips' mean over the whole
    mouth made the lit corner's fill a shadow's (the king's dark corner)."""
    from elasticgl.core.reference import bilinear_sample

    lab = srgb_to_lab(to_float(image)[..., :3])
    ts = np.linspace(0.5, 0.9, 9)
    depth = np.linspace(0.015, 0.06, 4) * seam.iod
    out = []
    for sign in (-1.0, 1.0):
        t = np.repeat(sign * ts, len(depth))
        o = np.tile(depth, len(ts))
        upper = seam.to_image(t, seam.seam("upper", t)[0] - o)
        lower = seam.to_image(t, seam.seam("lower", t)[0] + o)
        out.append(bilinear_sample(lab, np.concatenate([upper, lower])).mean(axis=0))
    return out[0], out[1]


def _corner_fill(t: np.ndarray) -> np.ndarray:
    """How much of the corner fill (0-1) a crop's column at ``t`` has: 0 to CORNER_FROM of
    the way to a corner, smoothly 1 at it."""
    fill = np.clip((np.abs(t) - CORNER_FROM) / (1.0 - CORNER_FROM), 0.0, 1.0)
    return fill * fill * (3.0 - 2.0 * fill)


def _clear_dark_corners(
    grid: CropGrid, rgb: np.ndarray, alpha: np.ndarray, lips: tuple[np.ndarray, np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    """A photo's crop with its pixels darker than the corner fill made transparent toward
    the corners (as much as the fill comes in, over ``CORNER_CLEAR`` L*): its teeth stay,
    its own dark corners of cavity give way to the lips' shadow (a donor's dark corners
    drawn in a face lit from that side were black wedges there)."""
    fill_l = np.where(grid.t < 0.0, lips[0][0], lips[1][0]) * CORNER_LAB[0]
    lightness = srgb_to_lab(np.clip(rgb, 0.0, 1.0))[..., 0]
    darker = np.clip((fill_l - lightness) / CORNER_CLEAR, 0.0, 1.0)
    return rgb, alpha * (1.0 - _corner_fill(grid.t) * darker)


def _with_corners(
    grid: CropGrid,
    rgb_l: np.ndarray,
    alpha_l: np.ndarray,
    lips: tuple[np.ndarray, np.ndarray],
) -> tuple[np.ndarray, np.ndarray]:
    """The lower crop over the mouth's corners inside the lips (the lips beside each
    corner, :func:`corner_lips`, times CORNER_LAB), so that an opening's corners are the
    lips' shadow, not black wedges of cavity."""
    fill = _corner_fill(grid.t) * (grid.v_lower > -1.0)
    left, right = (lab_to_srgb(side * CORNER_LAB) for side in lips)
    colour = np.where((grid.t < 0.0)[..., None], left, right)
    alpha = alpha_l + (1.0 - alpha_l) * fill
    rgb = (rgb_l * alpha_l[..., None] + colour * ((1.0 - alpha_l) * fill)[..., None]) / np.maximum(
        alpha, 1e-6
    )[..., None]
    return rgb, alpha


def _with_own_opening(
    image: np.ndarray,
    seam: MouthSeam,
    grid: CropGrid,
    rgb_u: np.ndarray,
    alpha_u: np.ndarray,
    rgb_l: np.ndarray,
    alpha_l: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Where the neutral's own lips are apart its pixels between them are the interior
    (its own teeth), split where its upper teeth end (:func:`own_split`). Its own upper
    part replaces the upper layer (another would be a second row of upper teeth); its
    own lower part lies over the lower layer, which shows where the jaw drops further
    than the lips were apart."""
    iod = seam.iod
    if not _own_open(grid, iod):
        return rgb_u, alpha_u, rgb_l, alpha_l
    src = to_float(image)[..., :3]
    height, width = src.shape[:2]
    ys, xs = np.mgrid[0 : grid.shape[0], 0 : grid.shape[1]]
    px = np.clip(xs + int(grid.origin[0]), 0, width - 1)
    py = np.clip(ys + int(grid.origin[1]), 0, height - 1)
    own = src[py, px]
    split = own_split(image, seam, grid)
    inside = (np.abs(grid.t) < 1.0) & (grid.gap > 0)
    own_u = _ramp(grid.v_upper, split) * inside * (grid.v_upper > -1.0)
    own_l = _ramp(grid.v_lower, grid.gap - split) * inside * (grid.v_lower > -1.0)
    # "over": its own lower teeth over the other lower layer (a donor's lower teeth and
    # mouth, or procedural ones and a tongue), which shows where the jaw drops further
    alpha = own_l + (1.0 - own_l) * alpha_l
    rgb = (own * own_l[..., None] + rgb_l * ((1.0 - own_l) * alpha_l)[..., None]) / np.maximum(
        alpha, 1e-6
    )[..., None]
    return own, own_u, rgb, alpha


def _finish_interior(
    image: np.ndarray,
    seam: MouthSeam,
    grid: CropGrid,
    layers: tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]],
    colours: FaceColours,
    cavity: np.ndarray,
    source: str,
    corners: tuple[np.ndarray, np.ndarray] | None = None,
) -> MouthInterior:
    """The interior from its upper and lower ``(rgb, alpha)`` layers: the neutral's own
    opening over them (:func:`_with_own_opening`), the corners filled (:func:`_with_corners`),
    premultiplied; its source is ``"own"`` where the neutral's lips are apart."""
    (rgb_u, alpha_u), (rgb_l, alpha_l) = layers
    rgb_u, alpha_u, rgb_l, alpha_l = _with_own_opening(
        image, seam, grid, rgb_u, alpha_u, rgb_l, alpha_l
    )
    lips = corner_lips(image, seam) if corners is None else corners
    rgb_l, alpha_l = _with_corners(grid, rgb_l, alpha_l, lips)
    return MouthInterior(
        grid.origin,
        _premultiply(rgb_u, alpha_u),
        _premultiply(rgb_l, alpha_l),
        (float(cavity[0]), float(cavity[1]), float(cavity[2])),
        "own" if _own_open(grid, seam.iod) else source,
    )


@_no_underflow
def interior_from_photo(
    image: np.ndarray,
    seam: MouthSeam,
    colours: FaceColours,
    photo: np.ndarray,
    their_seam: MouthSeam,
    their_colours: FaceColours,
    *,
    source: str,
    profile: np.ndarray | None = None,
    stretch: tuple[np.ndarray, np.ndarray] | None = None,
    clear_lip: bool = True,
) -> MouthInterior:
    """The interior of ``photo`` (whose inner lips are apart, seam ``their_seam``) mapped
    onto ``seam``.

    Column by column (``t`` along each chord), the upper crop at ``v_U`` px below the
    upper seam samples the photo ``v_U * k`` below its upper inner lip, ``k`` the IOD
    ratio, down to where the photo's upper teeth end (:func:`split_fractions`: its dark
    line between the rows, or under a smile's upper teeth); the lower crop likewise from
    its lower inner lip up to there. With ``profile``, the opened mouth's gap (pixels) at
    ``PROFILE_T``, ``k`` shrinks per column (to ``STRETCH_MIN`` of itself at most) where
    the opened gap is taller than the photo's, so that its rows reach further into the
    opening (fewer wedges of cavity toward the corners). With ``stretch``, each sheet's
    stretch across the opening at ``PROFILE_T`` (upper, lower; :func:`_stretch`), each
    crop is squeezed by as much as its sheet will stretch it, so that the photo's teeth
    show at their own size (a lower lip drawn down over a narrow band stretched a dropped
    jaw's lower teeth into a tall white blob). The upper crop reaches half a crop pixel
    past the split, opaque where it meets the lower one (it is drawn over it: two
    half-covered edges let the cavity through as a dark line). With ``clear_lip`` (a
    donor's), pixels of the photo's own lip inside its inner lips are cleared; a photo of
    the same person keeps them (its gums and inner lip in the subject's own colours:
    cleared, they opened notches of cavity along its teeth). Colours are moved into
    the subject's light (:func:`match_colour`); the neutral's own opening, if any, comes
    first (:func:`procedural_interior`).
    """
    from elasticgl.core.reference import bilinear_sample

    grid = crop_grid(seam, image.shape[:2])
    t = grid.t.ravel()
    k = np.full(t.shape, their_seam.iod / seam.iod)
    su_d = their_seam.seam("upper", t)[0]
    sl_d = their_seam.seam("lower", t)[0]
    half_d = (sl_d - su_d) / 2.0
    if profile is not None:
        half_s = np.interp(t, PROFILE_T, np.asarray(profile, dtype=np.float64)) / 2.0
        k_col = np.clip(half_d / np.maximum(half_s, 1e-6), STRETCH_MIN * k, k)  # per column
        k = np.where(half_s > 0.5, k_col, k)
    src = to_float(photo)[..., :3]
    corners = corner_lips(image, seam)
    # the photo's rows part where its own upper teeth end (its dark line), not at its
    # middle: a smile's upper teeth ride the upper face whole, never cut in two. The upper
    # layer reaches half a crop pixel further, opaque where the two meet (it lies over the
    # lower one: two half-covered edges would let the cavity show through as a dark line)
    ts, f = split_fractions(photo, their_seam)
    split_d = np.interp(t, ts, f) * np.maximum(2.0 * half_d, 0.0)
    layers = []
    margin = LIP_MARGIN * their_seam.iod
    mags = (np.ones(2), np.ones(2)) if stretch is None else stretch
    for v, start, sign, reach, mag, overlap in (
        (grid.v_upper.ravel(), su_d, 1.0, split_d, mags[0], 0.5),
        (grid.v_lower.ravel(), sl_d, -1.0, 2.0 * half_d - split_d, mags[1], 0.0),
    ):
        ks = k * (1.0 if stretch is None else np.interp(t, PROFILE_T, mag))
        pts = their_seam.to_image(t, start + sign * (v * ks + margin))
        rgb = bilinear_sample(src, pts)
        theirs = srgb_to_lab(np.clip(rgb, 0, 1))
        lab = match_colour(theirs, their_colours, colours)
        fade = np.clip((np.abs(t) - PHOTO_FADE[0]) / (PHOTO_FADE[1] - PHOTO_FADE[0]), 0.0, 1.0)
        fade = 1.0 - fade * fade * (3.0 - 2.0 * fade)
        alpha = _ramp(v * ks, reach + overlap * ks, ks) * fade * (v > -1.0) * (half_d > 0)
        # the photo's own lip inside its inner lips (a band of wet lip that its landmarks
        # left inside, next to a lip): cleared, the subject's own lip and shadow show there;
        # not in the upper crop's last pixel at the split (a tooth's edge blended with the
        # dark line reads as lip there, and clearing it reopened the dark line)
        depth = v * ks + margin  # photo px from this crop's own lip
        near = np.minimum(depth, 2.0 * half_d - depth) < LIP_BAND * their_seam.iod
        near &= (overlap == 0.0) | (v * ks <= reach - ks)
        lipness = np.clip(
            (LIP_LIKE - np.linalg.norm(theirs - their_colours.lips, axis=-1)) / 8.0, 0, 1
        )
        alpha = alpha * (1.0 - lipness * near * clear_lip)
        layers.append((lab_to_srgb(lab).reshape(*grid.shape, 3), alpha.reshape(grid.shape)))
    cavity = lab_to_srgb(colours.lips * CAVITY_LAB)
    upper, lower = (_clear_dark_corners(grid, rgb, alpha, corners) for rgb, alpha in layers)
    return _finish_interior(image, seam, grid, (upper, lower), colours, cavity, source, corners)


def interior_for(
    image: np.ndarray,
    points: np.ndarray,
    seam: MouthSeam,
    mode: str,
    *,
    opening: tuple[float, float],
    photo: tuple[np.ndarray, np.ndarray, str] | None = None,
    profile: np.ndarray | None = None,
    stretch: tuple[np.ndarray, np.ndarray] | None = None,
) -> MouthInterior:
    """The interior ``mode`` names (``auto``, ``procedural``, ``donor:NAME``, or ``photo``
    given as ``(image, landmarks, label)``), for an opened mouth of shape ``opening``
    (the lips' gap at the middle and the mouth's width, IOD).

    ``auto``: the photo when one is given (the same person's), else the bundled donor
    nearest the opening's shape (:func:`elasticgl.face.donors.choose_donor`). ``profile``:
    the opened gap along the chord, ``stretch`` the sheets' (:func:`interior_from_photo`).
    """
    from elasticgl.core.mouth import seam_from_landmarks
    from elasticgl.face.donors import choose_donor, load_donor
    from elasticgl.face.frame import interocular_distance

    colours = face_colours(image, points)
    if mode == "procedural":
        return procedural_interior(image, points, seam, colours=colours)
    if photo is not None and mode in ("auto", "photo"):
        their_image, their_points, label = photo
        their_seam = seam_from_landmarks(
            their_points, interocular_distance(their_points), open_margin=0.0
        )
        if their_seam.gap(np.array([0.0]))[0] >= CLOSED_GAP * their_seam.iod:
            return interior_from_photo(
                image, seam, colours, their_image, their_seam,
                face_colours(their_image, their_points), source=label, profile=profile,
                stretch=stretch, clear_lip=False,
            )  # fmt: skip
    if mode.startswith("donor:"):
        donor = load_donor(mode.split(":", 1)[1])
    else:
        donor = choose_donor(opening)
    their = FaceColours(donor.skin, donor.skin_std, donor.lips, donor.sclera)
    return interior_from_photo(
        image, seam, colours, donor.image, donor.seam, their, source=f"donor:{donor.name}",
        profile=profile, stretch=stretch,
    )  # fmt: skip


@dataclass(frozen=True, eq=False)
class MouthSpec:
    """How to make a mouth layer's interior for the image it is rendered on (the
    :class:`elasticgl.core.mouth.InteriorSource` the pipeline asks once per image).

    ``mode`` is ``auto``, ``procedural`` or ``donor:NAME``; ``photo`` a photo of the same
    person as ``(image, landmarks, label)``; ``points`` the face's landmarks; ``opening``
    the opened mouth's shape (gap, width in IOD) that ``auto`` chooses a donor by.
    """

    mode: str
    points: np.ndarray
    seam: MouthSeam
    opening: tuple[float, float]
    photo: tuple[np.ndarray, np.ndarray, str] | None = None
    profile: tuple[float, ...] | None = None
    #: each sheet's stretch across the opening at PROFILE_T (upper, lower), or None
    stretch: tuple[tuple[float, ...], tuple[float, ...]] | None = None

    @property
    def photo_path(self) -> Path | None:
        """The mouth photo's file, if it came from one (protected from ``-o``)."""
        return None if self.photo is None else Path(self.photo[2])

    @property
    def label(self) -> str:
        """What the manifests record: the mode, or the photo's label."""
        if self.photo is not None and self.mode in ("auto", "photo"):
            return self.photo[2]
        return self.mode

    def prepare(self, image: np.ndarray) -> MouthInterior:
        """The interior crops for ``image`` (uint8 (H, W, 3|4))."""
        return interior_for(
            image[..., :3],
            self.points,
            self.seam,
            self.mode,
            opening=self.opening,
            photo=self.photo,
            profile=None if self.profile is None else np.array(self.profile),
            stretch=None
            if self.stretch is None
            else (np.array(self.stretch[0]), np.array(self.stretch[1])),
        )


def read_mouth_photo(
    path: str | os.PathLike[str],
    landmarks: np.ndarray | str | os.PathLike[str] | None = None,
) -> tuple[np.ndarray, np.ndarray, str]:
    """``--mouth PHOTO``: the photo, its 68 landmarks (``landmarks``: an array or a file;
    else bundled or detected) and its path, or a one-line UserError."""
    from elasticgl.errors import UserError
    from elasticgl.face.landmarks import landmarks_for_image
    from elasticgl.io.images import read_image

    file = Path(path)
    if not file.is_file():
        raise UserError(
            f"--mouth: {str(path)!r} is not auto, closed, procedural, donor:NAME or a photo "
            "that exists"
        )
    image = read_image(file)[..., :3]
    if isinstance(landmarks, np.ndarray):
        points = np.asarray(landmarks, dtype=np.float64)
    else:
        points = landmarks_for_image(file, image, landmarks=landmarks, hint="--mouth-landmarks")
    return image, points, str(file)


def mouth_geometry(
    points: np.ndarray,
    controls: tuple[ControlVector, ...],
    sides: tuple[str, ...],
    jaw: float,
    *,
    mode: str = "auto",
    photo: tuple[np.ndarray, np.ndarray, str] | None = None,
    close: float = 0.0,
) -> tuple[tuple[ControlVector, ...], MouthLayer | None]:
    """The controls that move both sides and the mouth layer of an expression placed on a
    face (``sides`` one per control, ``jaw`` the drop in pixels, ``close`` the fraction
    of the face's own opening the lower lip closes; docs/mouth.md), its interior left to
    a :class:`MouthSpec` that the pipeline prepares on the image.

    ``mode="closed"``, or an expression that does not open (nor closes an open start),
    gives back every control as moving both sides and no layer: the one-sided render,
    exactly.
    """
    from elasticgl.face.mouth_shape import opened_layer

    if mode == "closed":
        return tuple(controls), None
    both, layer = opened_layer(points, controls, sides, jaw, close=close)
    if layer is None:
        return both, None
    spec = MouthSpec(
        mode, np.asarray(points, dtype=np.float64), layer.seam, _opening(both, layer), photo,
        _profile(both, layer), _stretch(both, layer),
    )  # fmt: skip
    return both, dataclasses.replace(layer, source=spec)


def mouth_layer(
    image: np.ndarray,
    points: np.ndarray,
    controls: tuple[ControlVector, ...],
    sides: tuple[str, ...],
    jaw: float,
    *,
    mode: str = "auto",
    photo: tuple[np.ndarray, np.ndarray, str] | None = None,
    close: float = 0.0,
) -> tuple[tuple[ControlVector, ...], MouthLayer | None]:
    """:func:`mouth_geometry` with its interior made for ``image`` now."""
    both, layer = mouth_geometry(points, controls, sides, jaw, mode=mode, photo=photo, close=close)
    if layer is None or layer.source is None:
        return both, layer
    return both, layer.with_interior(layer.source.prepare(image))


def _profile(both: tuple[ControlVector, ...], layer: MouthLayer) -> tuple[float, ...]:
    """The opened mouth's gap (pixels, >= 0) at ``PROFILE_T`` along the chord: the lower
    sheet's seam point minus the upper's, along the normal."""
    from elasticgl.core.mouth import sheet

    seam = layer.seam
    pu = seam.to_image(PROFILE_T, seam.seam("upper", PROFILE_T)[0])
    pl = seam.to_image(PROFILE_T, seam.seam("lower", PROFILE_T)[0])
    with np.errstate(under="ignore"):
        du, _ = sheet(pu, both, layer, "upper")
        dl, _ = sheet(pl, both, layer, "lower")
    gap = np.maximum(((pl + dl) - (pu + du)) @ np.array(seam.normal), 0.0)
    return tuple(float(g) for g in gap)


def _stretch(
    both: tuple[ControlVector, ...], layer: MouthLayer
) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """How much each sheet stretches the opening's first ``STRETCH_BAND`` IOD inside its
    seam, across the chord (output over input length, 0.5-3), at ``PROFILE_T``: (upper,
    lower). The crops are made in the neutral's frame and ride the sheets, so a crop is
    shown that many times its own height there."""
    from elasticgl.core.mouth import sheet

    seam = layer.seam
    n = np.array(seam.normal)
    band = STRETCH_BAND * seam.iod
    out = []
    sides: tuple[tuple[Literal["upper", "lower"], float], ...] = (("upper", 1.0), ("lower", -1.0))
    for side, inward in sides:
        o = seam.seam(side, PROFILE_T)[0]
        p0 = seam.to_image(PROFILE_T, o)
        p1 = seam.to_image(PROFILE_T, o + inward * band)
        with np.errstate(under="ignore"):
            d0, _ = sheet(p0, both, layer, side)
            d1, _ = sheet(p1, both, layer, side)
        grow = (((p1 + d1) - (p0 + d0)) @ n) * inward / band
        out.append(tuple(float(g) for g in np.clip(grow, 0.5, 3.0)))
    return out[0], out[1]


def _opening(both: tuple[ControlVector, ...], layer: MouthLayer) -> tuple[float, float]:
    """The opened mouth's shape in IOD: the lips' gap at the middle (the lower sheet's seam
    point minus the upper's, along the normal) and the corners' distance after the warp."""
    from elasticgl.core.mouth import sheet

    seam = layer.seam
    t = np.array([0.0])
    pu = seam.to_image(t, seam.seam("upper", t)[0])
    pl = seam.to_image(t, seam.seam("lower", t)[0])
    du, _ = sheet(pu, both, layer, "upper")
    dl, _ = sheet(pl, both, layer, "lower")
    n = np.array(seam.normal)
    gap = float(((pl + dl) - (pu + du))[0] @ n)
    corners = seam.to_image(np.array([-1.0, 1.0]), np.zeros(2))
    moved = corners + sheet(corners, both, layer, "upper")[0]
    width = float(np.hypot(*(moved[1] - moved[0])))
    return gap / seam.iod, width / seam.iod


def moved_landmarks(
    points: np.ndarray, both: tuple[ControlVector, ...] | list[ControlVector], layer: MouthLayer
) -> np.ndarray:
    """Where a two-sided render takes each of the face's 68 landmarks (float64 (68, 2)):
    the upper inner lip (61-63) with the upper sheet, the lower one (65-67) with the lower,
    every other point with the sheet of the side it lies on (the upper one outside the
    mouth's slab, where the sheets are one map)."""
    from elasticgl.core.mouth import sheet

    pts = np.asarray(points, dtype=np.float64)
    seam = layer.seam
    t, _ = seam.frame(pts)
    lower = (np.abs(t) < 1.0) & (seam.offset("lower", pts) > 0)
    lower[[61, 62, 63]] = False
    lower[[65, 66, 67]] = True
    with np.errstate(under="ignore"):
        up = pts + sheet(pts, tuple(both), layer, "upper")[0]
        down = pts + sheet(pts, tuple(both), layer, "lower")[0]
    out: np.ndarray = np.where(lower[:, None], down, up)
    return out
