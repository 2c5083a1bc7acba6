"""The ratio image of an expressive photo over its own neutral (docs/method.md E5c).

Liu, Shan and Zhang (SIGGRAPH 2001, "Expressive expression mapping with ratio images")
carry a person's expression detail to another face as a *ratio*: where the expressive
photo ``A'`` is darker than the same person's neutral ``A`` (a fold, a crow's foot), the
subject's render is darkened by the same factor. Both photos are first warped onto the
subject's expression geometry, so the ratio sits where the subject's skin now is.

This module makes that ratio, once per spec and image, on the CPU (NumPy): from the two
aligned photos' luma it takes the log ratio of their lightly smoothed values, keeps only
its fine band (a different light in the two photographs is a slow change of the ratio,
and is not an expression), and limits it softly. The GPU pass
(:class:`elasticgl.gpu.passes.detail_ratio.RatioPass`, ``shaders/detail_ratio.frag``)
multiplies it onto each frame; :func:`elasticgl.core.detail_ratio.apply_ratio` is its
NumPy reference.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from elasticgl.core.reference import LUMA_WEIGHTS
from elasticgl.face.detail_gains import gaussian_blur

if TYPE_CHECKING:
    from elasticgl.face.detail import DetailSpec

#: Both aligned photos are blurred with a Gaussian of this sigma (IOD) before the division:
#: it removes the photos' noise and JPEG blocks and forgives a misalignment of about this
#: size (the paper's own smoothing of the ratio), while a nasolabial fold (0.05-0.1 IOD
#: wide) survives. Seen on the development faces: at IOD/80 the source's deep folds came
#: out as hard lines on a young smooth face; at IOD/48 they fold softly.
RATIO_SMOOTH_IOD = 1.0 / 48.0

#: The log ratio minus its own blur at this sigma (IOD) is what is transferred: the two
#: photographs were taken in different light, and a light that differs is a change of the
#: ratio slower than this; folds are narrower. It is what keeps the low-frequency change
#: (bench/detail_harm.py, at sigma IOD/8) under 4 grey levels.
RATIO_HIGHPASS_IOD = 1.0 / 14.0

#: The fine log ratio is limited softly (``L tanh(r / L)``) to ``-RATIO_LIMIT[0]`` where it
#: darkens and ``+RATIO_LIMIT[1]`` where it lightens: a fold darkens skin by at most a
#: factor ``e^-0.4`` = 0.67, and the light side of a fold or a raised cheek is fainter
#: (``e^0.2`` = 1.22); beyond that the ratio is a misaligned edge (a nostril, a lid, a lip)
#: rather than skin. Seen on the development faces: with 0.4 both ways a misaligned nostril
#: left a light spot beside the nose.
RATIO_LIMIT = (0.4, 0.2)

#: Luma floor (grey levels) of the division: a dark patch is not divided by nearly 0.
RATIO_FLOOR = 12.0

#: The band (sigmas in IOD) and the window (IOD) of the neutral photo's local structure
#: energy (:func:`structure_fade`): a nostril, a lip line or a mole is 0.03-0.1 IOD.
STRUCTURE_BAND_IOD = (1.0 / 80.0, 1.0 / 20.0)
STRUCTURE_WINDOW_IOD = 1.0 / 24.0

#: Where the neutral photo's structure energy is this many times its skin's median (first
#: number) the ratio starts to fade, at the second it is off: there a misalignment of the
#: two photos of a few pixels divides an edge by skin (a nostril's rim left a light fleck
#: beside the nose of the sepia development face). The neutral has no smile folds, so the
#: folds the expressive photo adds are kept.
STRUCTURE_FADE = (2.0, 3.0)


def structure_fade(neutral: np.ndarray, skin: np.ndarray, *, iod: float) -> np.ndarray:
    """1 on plain skin of the aligned ``neutral`` (float (H, W, 3), levels), fading to 0
    where its structure (a band-pass of its luma, :data:`STRUCTURE_BAND_IOD`, local RMS over
    :data:`STRUCTURE_WINDOW_IOD`) passes :data:`STRUCTURE_FADE` times its median over
    ``skin`` > 0.9; float64 (H, W)."""
    from elasticgl.face.detail_gains import ENERGY_FLOOR, _smoothstep

    y = np.asarray(neutral, dtype=np.float64)[..., :3] @ LUMA_WEIGHTS
    fine, coarse = (s * iod for s in STRUCTURE_BAND_IOD)
    band = gaussian_blur(y, fine) - gaussian_blur(y, coarse)
    energy = np.sqrt(np.maximum(gaussian_blur(band**2, STRUCTURE_WINDOW_IOD * iod), 0.0))
    sure = skin > 0.9
    if not sure.any():
        return np.ones(y.shape)
    typical = max(float(np.median(energy[sure])), ENERGY_FLOOR)
    return np.asarray(1.0 - _smoothstep(*STRUCTURE_FADE, energy / typical))


def log_ratio(
    expressive: np.ndarray,
    neutral: np.ndarray,
    *,
    iod: float,
    weight: np.ndarray | None = None,
) -> np.ndarray:
    """The limited fine log ratio of two aligned photos of one person (docs/method.md E5c).

    ``r = ln((G_s * Y' + F) / (G_s * Y + F))``, ``q = L tanh((r - G_h * r) / L)``: ``Y'``,
    ``Y`` the luma of the expressive and the neutral photo, ``G_s`` and ``G_h`` Gaussians of
    sigma :data:`RATIO_SMOOTH_IOD` and :data:`RATIO_HIGHPASS_IOD` times ``iod``, ``F`` =
    :data:`RATIO_FLOOR` and ``L`` = :data:`RATIO_LIMIT` (its first value where the fine
    ratio is negative, its second where positive).

    Parameters
    ----------
    expressive, neutral
        float or uint8 ndarrays (H, W, 3) in grey levels 0-255, both aligned to the target.
    iod
        The target face's interocular distance, pixels (> 0).
    weight
        Optional float (H, W) in [0, 1]: where both photos are valid skin. The slow part
        ``G_h * r`` is then the weighted mean ``G_h * (w r) / G_h * w`` (0 where the
        weights vanish), so an eye, a lip or the background next to the skin does not
        leak into the skin's slow ratio.

    Returns
    -------
    float64 ndarray (H, W): ``q``, in ``(-RATIO_LIMIT[0], RATIO_LIMIT[1])``.
    """
    a = np.asarray(expressive, dtype=np.float64)[..., :3]
    b = np.asarray(neutral, dtype=np.float64)[..., :3]
    if a.shape != b.shape or a.ndim != 3:
        raise ValueError(f"the photos must be aligned (H, W, 3) arrays, got {a.shape}, {b.shape}")
    if not iod > 0:
        raise ValueError(f"iod must be > 0, got {iod!r}")
    smooth = RATIO_SMOOTH_IOD * iod
    y_e = gaussian_blur(a @ LUMA_WEIGHTS, smooth)
    y_n = gaussian_blur(b @ LUMA_WEIGHTS, smooth)
    r = np.log((y_e + RATIO_FLOOR) / (y_n + RATIO_FLOOR))
    sigma = RATIO_HIGHPASS_IOD * iod
    if weight is None:
        slow = gaussian_blur(r, sigma)
    else:
        w = np.asarray(weight, dtype=np.float64)
        if w.shape != r.shape:
            raise ValueError(f"weight must have shape {r.shape}, got {w.shape}")
        total = gaussian_blur(w, sigma)
        safe = np.where(total > 1e-6, total, 1.0)
        slow = np.where(total > 1e-6, gaussian_blur(w * r, sigma) / safe, 0.0)
    fine = r - slow
    limit = np.where(fine < 0.0, RATIO_LIMIT[0], RATIO_LIMIT[1])
    return np.asarray(limit * np.tanh(fine / limit))


def prepare_ratio(spec: DetailSpec, target_shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """The mask ``m`` and the log ratio ``q`` of a ``transfer = "ratio"`` spec on a target.

    Both photos (the spec's ``source``, expressive, and its ``neutral``) are warped onto
    the target: over the face mesh to ``landmarks_target`` (the subject's landmarks moved
    by the warp: its expression geometry) when the spec has landmarks, else by the
    similarity of their point pairs. ``m`` is the regions' mask times, with landmarks, the
    :func:`~elasticgl.face.detail_gains.validity` of both alignments (skin in both photos,
    well mapped), times :func:`structure_fade` of the neutral; :func:`log_ratio` weights
    its slow part by the validity.

    Returns
    -------
    (mask, ratio): float32 ndarrays (H, W); both 0 outside a box around the regions.
    """
    from elasticgl.face.detail_align import align_source, align_source_mesh
    from elasticgl.face.detail_gains import VALIDITY_FEATHER_IOD, validity
    from elasticgl.face.detail_regions import _support_box, rasterize_mask

    if spec.neutral is None:
        raise ValueError("a ratio transfer needs the expressive photo's own neutral")
    mask = rasterize_mask(target_shape, spec.regions).astype(np.float64)
    ratio = np.zeros(target_shape, np.float32)
    iod = spec.face_scale()
    margin = int(np.ceil(4.0 * (RATIO_HIGHPASS_IOD + RATIO_SMOOTH_IOD) * iod)) + 2
    box = _support_box(mask, margin=margin)
    if box is None:
        return mask.astype(np.float32), ratio
    rows, cols = box
    sub_shape = (rows.stop - rows.start, cols.stop - cols.start)
    offset = np.array([cols.start, rows.start], dtype=np.float64)
    expressive, neutral = spec.source_image(), spec.neutral_image()
    if spec.landmarks_target is not None:
        assert spec.landmarks_source is not None and spec.landmarks_neutral is not None
        target = spec.landmarks_target - offset
        feather = VALIDITY_FEATHER_IOD * iod
        skin = np.ones(sub_shape)
        aligned = []
        for photo, points in (
            (expressive, spec.landmarks_source),
            (neutral, spec.landmarks_neutral),
        ):
            warped, index = align_source_mesh(photo, points, target, sub_shape)
            skin = skin * validity(points, target, index, feather=feather)
            aligned.append(warped)
    else:
        assert spec.points_neutral is not None
        target = spec.points_target - offset
        skin = mask[box]
        aligned = [
            align_source(photo, points, target, sub_shape, rounded=False)
            for photo, points in ((expressive, spec.points_source), (neutral, spec.points_neutral))
        ]
    sub_mask = mask[box] * skin * structure_fade(aligned[1], skin, iod=iod)
    q = log_ratio(aligned[0], aligned[1], iod=iod, weight=skin)
    out = np.zeros(target_shape, np.float32)
    out[box] = sub_mask
    ratio[box] = np.where(sub_mask > 0.0, q, 0.0)
    return out, ratio
