"""Where and how a face creases: crease maps from landmarks, the photo's light, its skin.

The crease layer (docs/method.md E7, :mod:`elasticgl.core.creases`) folds skin only inside
a crease map: capsules (a segment and a half-width) placed on the 68 landmarks in the
canonical frame (4.6), one per place where faces crease: forehead lines, the furrows and
the horizontal lines between the brows, the nose bridge and its sides, beside the eyes,
the nasolabial line, below the mouth corners, the chin. Each has its fold wavelength in
IOD: a periodic region (forehead, nose, eye corners) folds in several parallel lines; a
single crease (a furrow, the nasolabial line) has a wavelength four times its half-width,
so only the valley through its middle falls inside it.

The per-face constants come from the neutral photo: the fold's depth and sharpness from
the face's size and its own fine-band skin texture (a smooth face folds softly, a textured
one in sharp lines), the light from the face's shading (a plane fitted to its blurred luma).
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from elasticgl.core.controls import ControlVector
from elasticgl.core.creases import CreaseShading, PreparedCreases
from elasticgl.core.grid import pixel_centres
from elasticgl.core.reference import LUMA_WEIGHTS, expand, reduce
from elasticgl.face.detail import face_box, gaussian_blur
from elasticgl.face.frame import Similarity, canonical_to_image
from elasticgl.face.landmarks import MIRROR_INDEX

Anchor = tuple[tuple[int, float], ...]  # (landmark, weight) pairs, weights summing to 1


@dataclass(frozen=True)
class CreaseRegion:
    """One capsule of the crease map, in the canonical frame (lengths in IOD).

    The segment runs from ``anchor(start) + start_offset`` to ``anchor(end) + end_offset``;
    the weight is 1 within ``0.4 * half_width`` of it and falls smoothly to 0 at
    ``half_width`` (a bulge's from the segment itself), times ``gain``. Folds have
    ``wavelength`` IOD, their phase origin at the segment's middle. ``selectivity`` ``g``
    in [0, 1] keeps only compression along ``across`` (a canonical direction; None: across
    the segment): the fold's depth is multiplied by ``1 - g + g (v . n)^2``. ``mirror``
    also places its left-right twin. A ``bulge`` region does not fold: skin gathered there
    rounds (its weight is ``b``); a bulge with ``selectivity > 0`` gathers only where skin
    is squeezed along the face's horizontal (stored as ``b < 0``).
    """

    label: str
    start: Anchor
    start_offset: tuple[float, float]
    end: Anchor
    end_offset: tuple[float, float]
    half_width: float
    wavelength: float
    gain: float = 1.0
    mirror: bool = False
    selectivity: float = 0.0
    across: tuple[float, float] | None = None
    bulge: bool = False


def _a(*pairs: tuple[int, float]) -> Anchor:
    return tuple(pairs)


#: The crease map, written for the subject's right side (the image's left) where mirrored.
CREASE_REGIONS: tuple[CreaseRegion, ...] = (
    # forehead lines (AU1+2): horizontal folds over the forehead
    CreaseRegion(
        "forehead",
        _a((19, 1.0)),
        (0.0, -0.38),
        _a((24, 1.0)),
        (0.0, -0.38),
        0.28,
        0.13,
        selectivity=0.6,
        across=(0.0, 1.0),
    ),
    # the vertical furrows between the brows (AU4): one valley each
    # (placed from the inner brows' midpoint: the furrows keep their spacing on a face whose
    # brows nearly meet, instead of crossing once a frown draws the brows together)
    CreaseRegion(
        "glabella furrow",
        _a((21, 0.5), (22, 0.5)),
        (-0.1, -0.14),
        _a((21, 0.5), (22, 0.5)),
        (-0.09, 0.04),
        0.06,
        0.24,
        gain=1.0,
        mirror=True,
        selectivity=1.0,
    ),
    # the horizontal lines across the nose root (AU4, AU9)
    CreaseRegion(
        "nose root",
        _a((27, 1.0)),
        (-0.1, -0.03),
        _a((27, 1.0)),
        (0.1, -0.03),
        0.08,
        0.12,
        gain=0.8,
        selectivity=1.0,
        across=(0.0, 1.0),
    ),
    # the nose bridge (AU9): horizontal wrinkles on its upper half, below the root
    CreaseRegion(
        "nose bridge",
        _a((27, 1.0)),
        (0.0, 0.12),
        _a((28, 1.0)),
        (0.0, 0.06),
        0.1,
        0.085,
        gain=2.0,
        selectivity=1.0,
        across=(0.0, 1.0),
    ),
    # the nose's sides (AU9): oblique folds between the bridge and the inner eye corners
    CreaseRegion(
        "nose side",
        _a((28, 0.6), (39, 0.4)),
        (0.0, 0.0),
        _a((29, 0.6), (31, 0.4)),
        (-0.05, 0.0),
        0.09,
        0.1,
        gain=1.0,
        mirror=True,
        selectivity=0.7,
        across=(0.0, 1.0),
    ),
    # beside the eyes (AU6, crow's feet): folds fanning from the outer corner
    CreaseRegion(
        "eye corner",
        _a((36, 1.0)),
        (-0.09, -0.08),
        _a((36, 1.0)),
        (-0.12, 0.14),
        0.1,
        0.085,
        gain=2.0,
        mirror=True,
    ),
    # the lower-lid furrow below the eye (AU6): one valley under the lid
    CreaseRegion(
        "lower lid",
        _a((41, 1.0)),
        (-0.06, 0.1),
        _a((40, 1.0)),
        (0.04, 0.1),
        0.05,
        0.2,
        mirror=True,
        selectivity=1.0,
    ),
    # the nasolabial line: nose wing to beside the mouth corner, one valley
    CreaseRegion(
        "nasolabial",
        _a((31, 1.0)),
        (-0.13, 0.03),
        _a((48, 1.0)),
        (-0.1, 0.0),
        0.05,
        0.2,
        gain=2.0,
        mirror=True,
        selectivity=1.0,
    ),
    # below the mouth corners (AU15): one valley down and out
    CreaseRegion(
        "mouth corner",
        _a((48, 1.0)),
        (-0.02, 0.05),
        _a((48, 1.0)),
        (-0.06, 0.22),
        0.045,
        0.18,
        mirror=True,
        selectivity=1.0,
    ),
    # where skin gathers and rounds (docs/method.md E7, bulges): the cheek lifted in a smile
    # (AU6, AU12), the brows bunched by a frown (AU4), the chin pushed up (AU17); the
    # nasolabial fold deepens by its own crease (a bulge beside it lit the upper lip's
    # squeeze in anger and disgust as a bright patch)
    CreaseRegion(
        "cheek",
        _a((41, 1.0)),
        (-0.1, 0.38),
        _a((40, 1.0)),
        (0.0, 0.4),
        0.2,
        1.0,
        mirror=True,
        bulge=True,
    ),
    CreaseRegion(
        "brow bunch",
        _a((21, 1.0)),
        (0.02, -0.04),
        _a((22, 1.0)),
        (-0.02, -0.04),
        0.11,
        1.0,
        selectivity=1.0,  # brows drawn together (AU4) bunch; lifted ones (AU1+2) do not
        bulge=True,
    ),
    CreaseRegion(
        "chin boss",
        _a((8, 1.0)),
        (-0.05, -0.22),
        _a((8, 1.0)),
        (0.05, -0.22),
        0.16,
        1.0,
        bulge=True,
    ),
    # the chin (AU17): the line under the lower lip and the chin's dimpling
    CreaseRegion("chin", _a((57, 1.0)), (-0.12, 0.12), _a((57, 1.0)), (0.12, 0.12), 0.12, 0.09),
)


def _mirrored(region: CreaseRegion) -> CreaseRegion:
    def flip(anchor: Anchor) -> Anchor:
        return tuple((MIRROR_INDEX[i], w) for i, w in anchor)

    return CreaseRegion(
        region.label + " (left)",
        flip(region.start),
        (-region.start_offset[0], region.start_offset[1]),
        flip(region.end),
        (-region.end_offset[0], region.end_offset[1]),
        region.half_width,
        region.wavelength,
        region.gain,
        selectivity=region.selectivity,
        across=None if region.across is None else (-region.across[0], region.across[1]),
        bulge=region.bulge,
    )


def placed_regions(regions: Sequence[CreaseRegion] = CREASE_REGIONS) -> list[CreaseRegion]:
    """Every region with the mirrored ones' twins added."""
    out: list[CreaseRegion] = []
    for region in regions:
        out.append(region)
        if region.mirror:
            out.append(_mirrored(region))
    return out


def _place(
    anchor: Anchor, offset: tuple[float, float], points: np.ndarray, frame: Similarity
) -> np.ndarray:
    base = sum(w * points[i] for i, w in anchor)
    return np.asarray(base, dtype=np.float64) + frame.apply_vectors(np.array([offset]))[0]


def crease_map(
    landmarks: np.ndarray,
    shape: tuple[int, int],
    *,
    image: np.ndarray | None = None,
    regions: Sequence[CreaseRegion] = CREASE_REGIONS,
) -> np.ndarray:
    """The crease map of a face: float32 (H, W, 8) ``(w, P_x, P_y, k, theta, g, b, s)`` per
    pixel centre.

    ``w`` is the weight of the strongest fold region there, ``P`` its segment's middle
    (pixels) moved by a smooth fixed wander of at most about PHASE_JITTER of its fold
    wavelength (:func:`canonical_noise`: the lines' spacing varies and they wobble as skin's
    do, instead of a ruled ladder), ``k`` one over its wavelength (px^-1), ``theta`` in [0,
    pi) the angle of the fold normal it expects (image axes: ``n = (cos theta, sin
    theta)``), ``g`` its selectivity (:class:`CreaseRegion`), ``b`` the weight of the
    strongest bulge region (negative for a selective one) and ``s`` 1 within
    :data:`SUPPORT_RADIUS` px of a nonzero ``w`` or ``b`` (where the crease pass computes).
    ``w`` is modulated along the folds by a fixed smooth pattern (:func:`fold_modulation`),
    so a long line fades as skin's do instead of running on evenly. Where no region reaches,
    ``w = 0`` and ``(P, k)`` are those of the nearest-weighted region (any value would do:
    ``w = 0`` adds nothing).
    With the neutral ``image`` (uint8 (H, W, 3|4)), ``w`` is also multiplied by its skin
    likelihood (:func:`skin_likelihood`), so hair, a hat, brows or glasses do not fold
    (``b`` too).
    """
    points = np.asarray(landmarks, dtype=np.float64)
    frame = canonical_to_image(points)
    iod = frame.s
    height, width = shape
    out = np.zeros((height, width, 8), dtype=np.float32)
    best = np.full((height, width), -np.inf)
    jitter = np.zeros((height, width))  # how far P may wander there, pixels
    centres = pixel_centres((height, width))
    for region in placed_regions(regions):
        a = _place(region.start, region.start_offset, points, frame)
        b = _place(region.end, region.end_offset, points, frame)
        half = region.half_width * iod
        x0, y0 = np.floor(np.minimum(a, b) - half).astype(int)
        x1, y1 = np.ceil(np.maximum(a, b) + half).astype(int) + 1
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, width), min(y1, height)
        if x0 >= x1 or y0 >= y1:
            continue
        p = centres[y0:y1, x0:x1]
        seg = b - a
        length2 = float(seg @ seg)
        t = np.clip(((p - a) @ seg) / length2, 0.0, 1.0) if length2 > 0 else np.zeros(p.shape[:2])
        distance = np.hypot(*np.moveaxis(p - (a + t[..., None] * seg), -1, 0)) / half
        # a fold: smoothstep(1, 0.4, distance); a bulge rounds off over its whole width
        ramp = np.clip((1.0 - distance) / (1.0 if region.bulge else 0.6), 0.0, 1.0)
        weight = region.gain * ramp * ramp * (3.0 - 2.0 * ramp)
        if region.bulge:  # b < 0: a selective bulge; the stronger weight wins
            bulge = out[y0:y1, x0:x1, 6]
            signed = -weight if region.selectivity > 0.0 else weight
            stronger = np.abs(signed) > np.abs(bulge)
            bulge[stronger] = signed[stronger]
            continue
        # rank by weight, ties (the zero rim) by nearness, so every pixel near a region
        # carries that region's centre
        rank = weight - 1e-3 * distance
        window = best[y0:y1, x0:x1]
        take = rank > window
        window[take] = rank[take]
        mid = 0.5 * (a + b)
        if region.across is None:
            normal = np.array([-seg[1], seg[0]]) if length2 > 0 else np.array([0.0, 1.0])
        else:
            normal = frame.apply_vectors(np.array([region.across]))[0]
        theta = float(np.arctan2(normal[1], normal[0])) % np.pi
        values = [0.0, mid[0], mid[1], 1.0 / (region.wavelength * iod), theta, region.selectivity]
        target = out[y0:y1, x0:x1, :6]
        target[take] = np.array(values)
        target[..., 0][take] = np.minimum(weight[take], 2.0)
        reach = min(region.wavelength, 2.0 * region.half_width) * iod
        jitter[y0:y1, x0:x1][take] = PHASE_JITTER * reach
    out[..., 0] *= fold_modulation(points, (height, width)).astype(np.float32)
    # the phase origin P wanders smoothly (a fixed pattern in the face's frame)
    for axis, seed in ((1, MODULATION_SEED + 1), (2, MODULATION_SEED + 2)):
        wander = canonical_noise(points, (height, width), JITTER_SCALE, seed)
        out[..., axis] += (jitter * wander).astype(np.float32)
    if image is not None:
        skin = skin_likelihood(image, points).astype(np.float32)
        out[..., 0] *= skin
        out[..., 6] *= skin
    out[..., 7] = support((out[..., 0] > 0.0) | (out[..., 6] != 0.0), SUPPORT_RADIUS)
    return out


#: How far (pixels) the map's support channel reaches beyond its nonzero weights: the
#: crease pass skips a pixel whose first-order skin point has no support, which is exact
#: while the Newton step moves that point by less than this (docs/method.md E7).
SUPPORT_RADIUS = 8


def support(mask: np.ndarray, radius: int) -> np.ndarray:
    """1.0 within ``radius`` pixels (a square) of a True pixel of ``mask``, else 0.0."""
    out: np.ndarray = np.asarray(mask, dtype=bool)
    for axis in (0, 1):
        padded = np.pad(out, [(radius, radius) if a == axis else (0, 0) for a in (0, 1)])
        windows = np.lib.stride_tricks.sliding_window_view(padded, 2 * radius + 1, axis=axis)
        out = np.asarray(windows.any(axis=-1))
    return out.astype(np.float32)


#: The fold modulation's correlation length, in IOD, and its seed (a fixed pattern: the
#: same face gets the same map every time, so nothing changes from frame to frame).
MODULATION_SCALE = 0.16
MODULATION_SEED = 23


def fold_modulation(landmarks: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """A fixed smooth pattern in [0.5, 1.05] over the face box (1 elsewhere): white noise
    in the canonical frame blurred at MODULATION_SCALE IOD, so it moves and scales with the
    face, as ``clip(0.8 + 0.3 z, 0.5, 1.05)``, ``z`` the blurred noise over its std. Its
    correlation length is a few fold wavelengths, so a line fades along its length instead
    of breaking into dashes."""
    z = canonical_noise(landmarks, shape, MODULATION_SCALE, MODULATION_SEED)
    inside = z != 0.0
    out = np.ones(shape)
    out[inside] = np.clip(0.8 + 0.3 * z[inside], 0.5, 1.05)
    return out


def canonical_noise(
    landmarks: np.ndarray, shape: tuple[int, int], scale: float, seed: int
) -> np.ndarray:
    """Smooth unit-variance noise over the face box (0 elsewhere): white noise on a grid of
    cells ``scale / 2`` IOD in the canonical frame, blurred over two cells and sampled
    bilinearly, so it moves and scales with the face; a fixed pattern per ``seed``."""
    points = np.asarray(landmarks, dtype=np.float64)
    frame = canonical_to_image(points)
    out = np.zeros(shape)
    rows, cols = face_box(points, shape)
    pad = int(0.8 * frame.s)
    rows = slice(max(rows.start - pad, 0), min(rows.stop, shape[0]))
    cols = slice(max(cols.start, 0), min(cols.stop, shape[1]))
    cell = scale / 2.0
    grid = np.random.default_rng(seed).standard_normal((96, 96))
    noise = gaussian_blur(grid, 2.0)
    noise /= noise.std()
    ys, xs = np.mgrid[rows, cols]
    canonical = frame.inverse().apply(np.stack([xs + 0.5, ys + 0.5], -1).reshape(-1, 2))
    sampled = _bilinear(noise, canonical / cell + 48.0).reshape(xs.shape)
    out[rows, cols] = np.where(sampled == 0.0, 1e-12, sampled)
    return out


#: How far the folds' phase wanders, in cycles of a periodic region's wavelength (a single
#: crease: of half its wavelength), and the scale of that wander (IOD): lines keep a skin's
#: uneven spacing and wobble instead of a ruled ladder.
PHASE_JITTER = 0.22
JITTER_SCALE = 0.3


def _bilinear(grid: np.ndarray, index: np.ndarray) -> np.ndarray:
    """``grid`` sampled at fractional (column, row) ``index`` (N, 2), edges clamped."""
    n_rows, n_cols = grid.shape
    x = np.clip(index[:, 0], 0, n_cols - 1.001)
    y = np.clip(index[:, 1], 0, n_rows - 1.001)
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - x0, y - y0
    top = grid[y0, x0] * (1 - fx) + grid[y0, x0 + 1] * fx
    bottom = grid[y0 + 1, x0] * (1 - fx) + grid[y0 + 1, x0 + 1] * fx
    sampled: np.ndarray = top * (1 - fy) + bottom * fy
    return sampled


def skin_likelihood(image: np.ndarray, landmarks: np.ndarray) -> np.ndarray:
    """How much each pixel looks like the face's skin, float (H, W) in [0, 1].

    On the image blurred at IOD/40, against the skin patches' medians: its chroma (the
    colour over its luma) 1 within ``1.5 u`` of theirs, 0 beyond ``3 u``,
    ``u = max(3 MAD, CHROMA_UNIT)`` (MAD the patches' median absolute chroma deviation),
    times its luma 1 within a factor ``e^SHADOW_NEAR`` of theirs and 0 beyond ``e^SHADOW_FAR``:
    skin in a side light's shadow is still skin (it keeps its chroma and is not much
    darker), a brow, hair or a hat is much darker or of another colour. Then blurred at
    IOD/25: the weights it multiplies have no steep edge (a bulge is shaded by its height's
    slope, and a step in its weight would draw a rim). Only the face box is computed;
    outside it, 0.
    """
    points = np.asarray(landmarks, dtype=np.float64)
    frame = canonical_to_image(points)
    shape = image.shape[:2]
    out = np.zeros(shape)
    rows, cols = face_box(points, shape)
    pad = int(0.8 * frame.s)
    rows = slice(max(rows.start - pad, 0), min(rows.stop + pad // 3, shape[0]))
    cols = slice(max(cols.start - pad // 3, 0), min(cols.stop + pad // 3, shape[1]))
    rgb = np.asarray(image, dtype=np.float64)[rows, cols, :3]
    blurred = np.stack([gaussian_blur(rgb[..., c], frame.s / 40.0) for c in range(3)], -1)
    mask = _skin_mask(points, shape, frame)[rows, cols]
    if mask.sum() < 16:
        out[rows, cols] = 1.0
        return out
    luma = np.maximum(blurred @ LUMA_WEIGHTS, 1.0)
    chroma = blurred / luma[..., None]
    median = np.median(chroma[mask], axis=0)
    mad = float(np.median(np.linalg.norm(chroma[mask] - median, axis=1)))
    unit = max(3.0 * mad, CHROMA_UNIT)
    hue = np.clip((3.0 - np.linalg.norm(chroma - median, axis=-1) / unit) / 1.5, 0.0, 1.0)
    darker = np.abs(np.log(luma / float(np.median(luma[mask]))))
    light = np.clip((SHADOW_FAR - darker) / (SHADOW_FAR - SHADOW_NEAR), 0.0, 1.0)
    out[rows, cols] = gaussian_blur(hue * light, frame.s / 25.0)
    return out


#: The chroma distance unit's floor (chroma is RGB over luma: 0.06 is about 12 levels of
#: 200), and the log-luma distances within which skin is skin and beyond which it is not.
CHROMA_UNIT = 0.06
SHADOW_NEAR = 0.8
SHADOW_FAR = 1.3


# --------------------------------------------------------------------------- the face's light


#: Landmark polygons of the skin the light and texture are measured on: the cheeks below
#: the eyes and the forehead above the brows (canonical offsets from landmarks, IOD).
def _skin_mask(points: np.ndarray, shape: tuple[int, int], frame: Similarity) -> np.ndarray:
    iod = frame.s
    height, width = shape
    centres = pixel_centres((height, width))
    mask = np.zeros((height, width), dtype=bool)
    patches = [
        (points[[40, 41]].mean(axis=0) + frame.apply_vectors(np.array([[-0.05, 0.35]]))[0], 0.16),
        (points[[46, 47]].mean(axis=0) + frame.apply_vectors(np.array([[0.05, 0.35]]))[0], 0.16),
        (points[[19, 24]].mean(axis=0) + frame.apply_vectors(np.array([[0.0, -0.3]]))[0], 0.16),
        (points[[28, 29]].mean(axis=0), 0.06),
        (points[8] + frame.apply_vectors(np.array([[0.0, -0.15]]))[0], 0.1),
    ]
    for centre, radius in patches:
        d = np.hypot(*np.moveaxis(centres - centre, -1, 0))
        mask |= d < radius * iod
    return mask


#: The most the estimated light leans from the viewer, degrees (a stronger side light
#: would shade every fold as a relief carving).
MAX_TILT = 40.0


def estimate_light(image: np.ndarray, landmarks: np.ndarray) -> tuple[float, float, float]:
    """The dominant light direction from the face's shading: a unit ``(l_x, l_y, l_z)``.

    The luma blurred at IOD/6 on the skin patches (cheeks, forehead, nose, chin) is fitted
    by a plane ``Y = Y0 + g . (x - x0)``; the light leans toward ``g`` by the angle whose
    tangent is ``|g| IOD / Y0`` (the relative change of brightness across one IOD), at most
    MAX_TILT degrees from the viewer.
    """
    points = np.asarray(landmarks, dtype=np.float64)
    frame = canonical_to_image(points)
    rows, cols = face_box(points, image.shape[:2])
    luma = np.asarray(image, dtype=np.float64)[rows, cols, :3] @ LUMA_WEIGHTS
    blurred = gaussian_blur(luma, frame.s / 6.0)
    mask = _skin_mask(points, image.shape[:2], frame)[rows, cols]
    if mask.sum() < 16:
        return (0.0, 0.0, 1.0)
    ys, xs = np.nonzero(mask)
    design = np.stack([np.ones(len(xs)), xs - xs.mean(), ys - ys.mean()], axis=1)
    coef, *_ = np.linalg.lstsq(design, blurred[ys, xs], rcond=None)
    level, gx, gy = (float(c) for c in coef)
    slope = float(np.hypot(gx, gy))
    if slope == 0.0 or level <= 0.0:
        return (0.0, 0.0, 1.0)
    tilt = min(np.arctan(slope * frame.s / level), np.radians(MAX_TILT))
    sin_t, cos_t = float(np.sin(tilt)), float(np.cos(tilt))
    return (sin_t * gx / slope, sin_t * gy / slope, cos_t)


def skin_texture(image: np.ndarray, landmarks: np.ndarray) -> float:
    """The face's fine-band skin texture: RMS of the luma's two finest Laplacian bands on
    the skin patches, over their mean luma (a smooth face about 0.01, a lined one 0.03+)."""
    points = np.asarray(landmarks, dtype=np.float64)
    frame = canonical_to_image(points)
    rows, cols = face_box(points, image.shape[:2])
    luma = np.asarray(image, dtype=np.float64)[rows, cols, :3] @ LUMA_WEIGHTS
    mask = _skin_mask(points, image.shape[:2], frame)[rows, cols]
    if mask.sum() < 16 or min(luma.shape) < 8:
        return 0.0
    coarse = expand(expand(reduce(reduce(luma)), reduce(luma).shape), luma.shape)
    fine = luma - coarse
    return float(np.sqrt(np.mean(fine[mask] ** 2)) / max(np.mean(luma[mask]), 1.0))


#: A bulge's height at full gathering, and the step of its finite differences, in IOD.
BULGE_IOD = 0.3
BULGE_STEP_IOD = 0.15
#: A fold's depth over its wavelength at full compression (before the texture's gain).
DEPTH = 0.6
#: The texture figure of a face that folds at sharpness 1.5 and depth gain 1.
TEXTURE_UNIT = 0.05
#: The range of the depth's gain from the texture: a smooth young face folds at 0.4 of the
#: depth, a deeply lined one at 1.5.
DEPTH_GAIN = (0.4, 1.5)
#: The softest fold profile: softer, a field of folds reads as even stripes.
MIN_SHARPNESS = 1.2


def crease_shading(
    image: np.ndarray, landmarks: np.ndarray, *, strength: float = 1.0
) -> CreaseShading:
    """The per-face constants of E7 from the neutral photo and its landmarks.

    ``sharpness = clamp(1.5 r, 1.2, 2.5)`` and ``depth = DEPTH clamp(0.3 + 0.7 r, 0.4, 1.5)``,
    ``r = skin_texture / TEXTURE_UNIT``; the light from :func:`estimate_light`. Wavelengths
    are in IOD (the crease map), so the folds scale with the face; so are the bulge's height
    ``BULGE_IOD`` and its difference step ``BULGE_STEP_IOD``.
    """
    iod = canonical_to_image(np.asarray(landmarks, dtype=np.float64)).s
    rough = skin_texture(image, landmarks) / TEXTURE_UNIT
    sharpness = float(np.clip(1.5 * rough, MIN_SHARPNESS, 2.5))
    depth = float(DEPTH * np.clip(0.3 + 0.7 * rough, *DEPTH_GAIN))
    light = estimate_light(image, landmarks)
    frame = canonical_to_image(np.asarray(landmarks, dtype=np.float64))
    across = frame.apply_vectors(np.array([[1.0, 0.0]]))[0]
    axis = across / float(np.hypot(*across))
    return CreaseShading(
        depth,
        sharpness,
        light,
        float(strength),
        bulge=BULGE_IOD * iod,
        bulge_step=max(BULGE_STEP_IOD * iod, 1.0),
        axis=(float(axis[0]), float(axis[1])),
    )


# --------------------------------------------------------------------------- the crease figure


def _region_label(label: str) -> str:
    return label.removesuffix(" (left)")


def crease_figure(
    render: np.ndarray,
    neutral: np.ndarray,
    landmarks: np.ndarray,
    *,
    regions: Sequence[CreaseRegion] = CREASE_REGIONS,
) -> dict[str, float]:
    """Per region: the fine-band energy across its folds, render over neutral.

    The luma's band between Gaussian blurs of IOD/120 and IOD/20 (folds of 0.05-0.2 IOD),
    differentiated along the region's fold normal (``across``, or across its segment; the
    gradient's length for a region that folds in any direction), RMS over the region
    (weight >= 0.5, both sides together), in the render divided by the same in the neutral
    photo: 1 is no change, 2 twice the fold energy. Both images are uint8 (H, W, 3|4) of
    one shape; ``landmarks`` are the neutral's (the regions are placed on them).
    """
    points = np.asarray(landmarks, dtype=np.float64)
    frame = canonical_to_image(points)
    iod = frame.s
    shape = neutral.shape[:2]
    rows, cols = face_box(points, shape)
    pad = int(0.8 * iod)
    rows = slice(max(rows.start - pad, 0), min(rows.stop, shape[0]))
    cols = slice(max(cols.start, 0), min(cols.stop, shape[1]))

    def band(image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        luma = np.asarray(image, dtype=np.float64)[rows, cols, :3] @ LUMA_WEIGHTS
        fine = gaussian_blur(luma, iod / 120.0) - gaussian_blur(luma, iod / 20.0)
        gy, gx = np.gradient(fine)
        return gx, gy

    bands = {"render": band(render), "neutral": band(neutral)}
    out: dict[str, float] = {}
    groups: dict[str, list[CreaseRegion]] = {}
    for region in placed_regions(regions):
        if not region.bulge:  # a bulge has no folds to measure
            groups.setdefault(_region_label(region.label), []).append(region)
    for label, members in groups.items():
        energy = {}
        weights = [crease_map(points, shape, regions=[m])[rows, cols] for m in members]
        for name, (gx, gy) in bands.items():
            values = []
            for member, cmap in zip(members, weights, strict=True):
                pick = cmap[..., 0] >= 0.5
                if not pick.any():
                    continue
                if member.selectivity > 0.0:
                    theta = cmap[..., 4][pick]
                    values.append(gx[pick] * np.cos(theta) + gy[pick] * np.sin(theta))
                else:
                    values.append(np.hypot(gx[pick], gy[pick]))
            energy[name] = float(np.sqrt(np.mean(np.concatenate(values) ** 2))) if values else 0.0
        out[label] = energy["render"] / energy["neutral"] if energy["neutral"] > 0 else 0.0
    return out


# --------------------------------------------------------------------------- the spec


@dataclass(frozen=True, eq=False)
class CreaseSpec:
    """The crease layer of one render: the faces it folds and its strength (E7).

    Frozen and compared by identity: :meth:`prepared` makes its map and shading once per
    image (on the CPU, :data:`PREPARED`), and the pipeline uploads them once
    (:meth:`elasticgl.gpu.pipeline.Pipeline.use_creases`).

    Attributes
    ----------
    faces
        The (68, 2) landmarks of each face in the image (largest first).
    strength
        ``--creases S``: 0 off, 1 the default depth.
    vectors
        ``(control vector, crease strength)`` pairs when some vector carries its own
        ``creases = S``: the map's weights are scaled by their share of the motion
        (:func:`elasticgl.face.crease_vectors.vector_crease_weights`); empty: all 1.
    """

    faces: tuple[np.ndarray, ...]
    strength: float = 1.0
    vectors: tuple[tuple[ControlVector, float], ...] = ()

    def __post_init__(self) -> None:
        strength = float(self.strength)
        if not (strength >= 0.0 and np.isfinite(strength)):
            raise ValueError(f"crease strength must be finite and >= 0, got {self.strength!r}")
        if not self.faces:
            raise ValueError("a crease spec needs at least one face's landmarks")
        faces = tuple(np.array(points, dtype=np.float64) for points in self.faces)
        for points in faces:
            if points.shape != (68, 2):
                raise ValueError(f"landmarks must have shape (68, 2), got {points.shape}")
            points.flags.writeable = False
        object.__setattr__(self, "faces", faces)
        object.__setattr__(self, "strength", strength)

    def with_strength(self, strength: float) -> CreaseSpec:
        """The same faces at another strength (a new spec: prepared again)."""
        return CreaseSpec(self.faces, strength, self.vectors)

    def prepare(self, image: np.ndarray) -> PreparedCreases:
        """The crease map of every face (where faces meet, the stronger weight's region)
        and the shading of the first (largest) face, for the neutral ``image`` (uint8
        (H, W, 3|4)): the pass takes one light and one skin per render. Computed each
        call; :meth:`prepared` keeps the last few."""
        shape = image.shape[:2]
        merged = crease_map(self.faces[0], shape, image=image)
        for points in self.faces[1:]:
            other = crease_map(points, shape, image=image)
            take = other[..., 0] > merged[..., 0]
            merged[take, :6] = other[take, :6]
            stronger = np.abs(other[..., 6]) > np.abs(merged[..., 6])
            merged[stronger, 6] = other[stronger, 6]
            merged[..., 7] = np.maximum(merged[..., 7], other[..., 7])
        if self.vectors:  # per-vector crease strengths (face/crease_vectors.py)
            from elasticgl.face.crease_vectors import vector_crease_weights

            c = vector_crease_weights(shape, self.vectors, where=merged[..., 7] > 0)
            merged[..., 0] *= c
            merged[..., 6] *= c
        shading = crease_shading(image, self.faces[0], strength=self.strength)
        return PreparedCreases(merged, shading)

    def prepared(self, image: np.ndarray) -> PreparedCreases:
        """:meth:`prepare` through the module's cache (:data:`PREPARED`): the same spec on
        the same image (compared element for element) is prepared once."""
        return PREPARED.prepare(self, image)


class CreaseCache:
    """Prepared creases by (spec, image): the last ``size`` kept (thread-safe). Each entry
    holds the map (32 bytes a pixel) and a copy of the image's RGB (3 bytes a pixel)."""

    def __init__(self, size: int = 2) -> None:
        self.size = int(size)
        self._lock = threading.Lock()
        self._entries: OrderedDict[int, tuple[CreaseSpec, np.ndarray, PreparedCreases]] = (
            OrderedDict()
        )
        #: statistic: how many preparations ran (tests and benches count it)
        self.prepared = 0

    def prepare(self, spec: CreaseSpec, image: np.ndarray) -> PreparedCreases:
        """``spec`` prepared for ``image`` (uint8 (H, W, 3|4))."""
        rgb = np.asarray(image)[..., :3]
        with self._lock:
            entry = self._entries.get(id(spec))
            if entry is not None and entry[0] is spec and np.array_equal(entry[1], rgb):
                self._entries.move_to_end(id(spec))
                return entry[2]
        result = spec.prepare(image)
        kept = np.array(rgb, copy=True)
        kept.flags.writeable = False
        with self._lock:
            self.prepared += 1
            self._entries[id(spec)] = (spec, kept, result)
            self._entries.move_to_end(id(spec))
            while len(self._entries) > self.size:
                self._entries.popitem(last=False)
        return result

    def clear(self) -> None:
        """Forget every entry."""
        with self._lock:
            self._entries.clear()


#: The one cache of prepared creases (two: an animation between two faces' specs).
PREPARED = CreaseCache()
