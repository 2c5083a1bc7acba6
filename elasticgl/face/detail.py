"""Detail transfer inputs (docs/method.md 1.5, E5, 4.5): regions, masks, alignment, the scene table.

The paper copies wrinkles and shading from an expressive photo of another person into the
warped face, region by region, with a Laplacian pyramid. elasticgl aligns that photo to the
target first and selects regions by polygons with a feathered edge. The pyramid step
itself is :func:`elasticgl.core.reference.transfer_detail` (NumPy) and
:class:`elasticgl.gpu.passes.DetailPass` (GPU); everything else happens once, on the CPU,
in :meth:`DetailSpec.prepare` (docs/method.md E5b):

- *alignment*: when both faces have their 68 landmarks (presets, ``--detail PHOTO``) the
  photo is warped onto the target piecewise-affinely over a mesh of the landmarks
  (:mod:`elasticgl.face.mesh`), so cheek lands on cheek on a turned or differently shaped
  face; a scene file's point pairs give a least-squares similarity;
- *gain*: each blended band of the aligned photo is scaled by the ratio of the local
  band energy of the target over its own (:func:`band_gains`), so a lighter, darker,
  softer or harder photo adds its folds at the target's contrast;
- *validity*: the mask is faded out where the aligned photo is not skin (outside its face
  outline, inside its eyes and mouth), where mesh triangles fold or stretch too far
  (:func:`validity`), where its band energy is far above the target's, or far below
  (:data:`ENERGY_FADE`), and where the target's is far above its own skin's
  (:data:`SKIN_FADE`: a hat, hair, glasses).

The prepared source is the target with the photo's gain-equalised bands put in place of
its own (levels ``first_level .. levels - 1``), so the GPU pass, unchanged, stays a pure
band replacement that is tested pixel by pixel against the reference.

A scene file's detail section::

    [detail]
    source = "astronaut.png"          # relative to the scene file
    points_source = [[x, y], ...]     # >= 2 points in the source photo, pixels
    points_target = [[x, y], ...]     # the same points in the target image, pixels
    levels = 4                        # blend pyramid levels l < levels (default 1)
    first_level = 2                   # ... and l >= first_level (default 0, the paper's)
    mode = "luma"                     # "rgb" (the paper) or "luma" (the default)
    strength = 1.0                    # >= 0 (default 1)
    feather = 12.0                    # default feather of the regions, pixels

    [[detail.region]]
    polygon = [[x, y], [x, y], [x, y], ...]   # target pixels, >= 3 points
    feather = 16.0                            # optional, overrides [detail] feather

This module uses NumPy and Pillow only (no GL).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image, UnidentifiedImageError

from elasticgl.errors import UserError
from elasticgl.io.files import MAX_IMAGE_BYTES, check_regular_file
from elasticgl.face.frame import Similarity, fit_similarity
from elasticgl.io.images import read_image
from elasticgl.core.grid import DETAIL_MODES, DetailMode, max_levels, pixel_centres
from elasticgl.core.reference import (
    LUMA_WEIGHTS,
    bilinear_sample,
    collapse,
    expand,
    laplacian_pyramid,
    reduce,
)

#: Feather radius in pixels when neither the region nor ``[detail]`` gives one: wide
#: enough that no edge of the region shows in the bundled smile scene (looked at in
#: docs/images/detail_triptych.png), narrow enough to keep the detail where it is put.
DEFAULT_FEATHER = 12.0

#: Polygons with less area than this (square pixels) are degenerate.
MIN_POLYGON_AREA = 1.0

#: The strongest detail: the pass adds ``strength x`` the source's bands in place of the
#: target's; past 4x the added bands clip to black or white instead of adding folds.
MAX_DETAIL_STRENGTH = 4.0

#: Default detail mode: luminance only, so a photo of another person adds no skin colour.
DEFAULT_MODE: DetailMode = "luma"

#: Band gains are clamped to this range (:func:`band_gains`): a photo 4 times softer or
#: harder than the target is evened out, beyond that it is not trusted further.
GAIN_RANGE = (0.25, 4.0)

#: The local band energy is the RMS of a band under a Gaussian window of this sigma, in
#: IOD (at least 3 wavelengths of the band): wide enough that a fold is a small part of
#: what it averages, narrow enough to follow light that falls off across a face.
ENERGY_SIGMA_IOD = 0.3

#: Where the photo's local band energy is this many times the target's (first number)
#: the transfer starts to fade, and at the second it is off: hair, glasses, a shadow edge
#: or teeth are far stronger than anything skin has. The same holds the other way round
#: (the target's energy that many times the photo's): there the target has something
#: the photo has not (a hat, a fringe, glasses), which the transfer would wipe out.
ENERGY_FADE = (4.0, 8.0)

#: Where the target's local band energy is this many times its typical skin's (the median
#: over the valid face) the transfer starts to fade, at the second it is off: the target
#: has something there that is not skin at that band (a hat, hair, glasses, the
#: background), which replacing the band would wipe out. Measured on the development
#: faces: skin in the detail regions stays below 2 (99th percentile), a knitted hat with
#: coins on the forehead is at 2.2-3.4.
SKIN_FADE = (2.0, 3.0)

#: A mesh triangle stretched or squashed by more than the first factor (against the
#: faces' overall scale) starts to fade, at the second it is off; folded ones are off.
STRETCH_FADE = (2.0, 3.0)

#: Soft edge of the validity masks (face outline, eyes, mouth, bad triangles), in IOD.
VALIDITY_FEATHER_IOD = 0.06

#: Energies below this (grey levels) count as this: no division by 0 on a flat patch.
ENERGY_FLOOR = 0.5

#: The coarsest band a preset's detail blends, in IOD of the target: level ``l`` (whose
#: structures are about ``2^l`` px) only if ``2^l <= MAX_BAND_IOD * IOD``. Coarser bands
#: hold shading (a cheek's roundness, the light) rather than folds; measured on the
#: development faces, each of them alone adds 3-4 grey levels of low-frequency change
#: (bench/detail_harm.py), the finer ones under 2.
MAX_BAND_IOD = 1.0 / 16.0

DETAIL_KEYS = (
    "source",
    "points_source",
    "points_target",
    "levels",
    "first_level",
    "mode",
    "strength",
    "feather",
    "region",
)
REGION_KEYS = ("polygon", "feather")


# --------------------------------------------------------------------------- validation


def _points(value: Any, *, minimum: int) -> np.ndarray:
    """``value`` as a float64 (K, 2) array of finite points, K >= minimum; else ValueError."""
    if isinstance(value, np.ndarray):
        array = np.asarray(value, dtype=np.float64)
    else:
        if not isinstance(value, (list, tuple)) or not all(
            isinstance(p, (list, tuple))
            and len(p) == 2
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in p)
            for p in value
        ):
            raise ValueError(f"must be a list of [x, y] points, got {value!r}")
        array = np.array(value, dtype=np.float64).reshape(-1, 2)
    if array.ndim != 2 or array.shape[1] != 2:
        raise ValueError(f"must be a list of [x, y] points, got shape {array.shape}")
    if len(array) < minimum:
        raise ValueError(f"needs at least {minimum} points, got {len(array)}")
    if not np.all(np.isfinite(array)):
        raise ValueError("must be finite numbers")
    array.setflags(write=False)
    return array


def _levels(value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"must be an integer >= 1, got {value!r}")
    if value < 1:
        raise ValueError(f"must be >= 1, got {value!r}")
    return int(value)


def _first_level(value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"must be an integer >= 0, got {value!r}")
    if value < 0:
        raise ValueError(f"must be >= 0, got {value!r}")
    return int(value)


def _mode(value: Any) -> str:
    if value not in DETAIL_MODES:
        raise ValueError(f"must be one of {', '.join(map(repr, DETAIL_MODES))}, got {value!r}")
    return str(value)


def _nonnegative(value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ValueError(f"must be a number >= 0, got {value!r}")
    number = float(value)
    if not math.isfinite(number) or number < 0:
        raise ValueError(f"must be finite and >= 0, got {value!r}")
    return number


def polygon_area(polygon: np.ndarray) -> float:
    """Unsigned shoelace area of a (K, 2) polygon, square pixels."""
    x, y = polygon[:, 0], polygon[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


# --------------------------------------------------------------------------- regions


@dataclass(frozen=True, eq=False)
class Region:
    """A detail region: a polygon in target pixels with a feathered edge.

    Parameters
    ----------
    polygon
        (K, 2) vertices (x, y) in target pixel coordinates, K >= 3, not self-overlapping
        (inside is decided by the even-odd rule).
    feather
        Half-width of the soft edge in pixels: the mask is 0.5 on the polygon's outline and
        ramps smoothly to 1 at ``feather`` px inside and to 0 at ``feather`` px outside.
        0 gives a hard edge.
    """

    polygon: np.ndarray
    feather: float = DEFAULT_FEATHER

    def __post_init__(self) -> None:
        polygon = _points(self.polygon, minimum=3)
        area = polygon_area(polygon)
        if area < MIN_POLYGON_AREA:
            raise ValueError(
                f"is degenerate: area {area:.3g} px^2 (its points lie on a line or coincide)"
            )
        object.__setattr__(self, "polygon", polygon)
        object.__setattr__(self, "feather", _nonnegative(self.feather))


def _signed_distance(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Distance from ``points`` (N, 2) to the polygon's outline; positive inside (even-odd)."""
    px, py = points[:, 0], points[:, 1]
    inside = np.zeros(len(points), dtype=bool)
    distance = np.full(len(points), np.inf)
    for a, b in zip(polygon, np.roll(polygon, -1, axis=0), strict=True):
        edge = b - a
        length2 = float(edge @ edge)
        if length2 > 0:
            t = np.clip(((px - a[0]) * edge[0] + (py - a[1]) * edge[1]) / length2, 0.0, 1.0)
        else:
            t = np.zeros(len(points))
        dx = px - (a[0] + t * edge[0])
        dy = py - (a[1] + t * edge[1])
        distance = np.minimum(distance, np.hypot(dx, dy))
        # even-odd crossing test of a ray towards +x
        straddles = (a[1] > py) != (b[1] > py)
        x_cross = a[0] + (py - a[1]) * edge[0] / np.where(straddles, edge[1], 1.0)
        inside ^= straddles & (px < x_cross)
    return np.where(inside, distance, -distance)


def rasterize_mask(shape: tuple[int, int], regions: Sequence[Region]) -> np.ndarray:
    """The detail mask of ``regions`` on an image of ``shape = (H, W)``.

    Each region is evaluated at pixel centres as ``smoothstep(-f, f, signed distance)``
    (f = its feather; a hard inside test when f = 0); overlapping regions take the maximum.

    Returns
    -------
    float32 ndarray (H, W) in [0, 1].
    """
    height, width = shape
    mask = np.zeros((height, width), dtype=np.float64)
    for region in regions:
        f = region.feather
        lo = np.floor(region.polygon.min(axis=0) - f - 1).astype(int)
        hi = np.ceil(region.polygon.max(axis=0) + f + 1).astype(int)
        x0, y0 = max(lo[0], 0), max(lo[1], 0)
        x1, y1 = min(hi[0], width), min(hi[1], height)
        if x0 >= x1 or y0 >= y1:
            continue
        centres = pixel_centres((y1 - y0, x1 - x0)) + np.array([x0, y0])
        sd = _signed_distance(centres.reshape(-1, 2), region.polygon).reshape(y1 - y0, x1 - x0)
        if f > 0:
            t = np.clip((sd + f) / (2 * f), 0.0, 1.0)
            value = t * t * (3.0 - 2.0 * t)
        else:
            value = (sd > 0).astype(np.float64)
        mask[y0:y1, x0:x1] = np.maximum(mask[y0:y1, x0:x1], value)
    return mask.astype(np.float32)


# --------------------------------------------------------------------------- alignment


def align_source(
    source_image: np.ndarray,
    points_source: np.ndarray,
    points_target: np.ndarray,
    target_shape: tuple[int, int],
    *,
    rounded: bool = True,
) -> np.ndarray:
    """Warp ``source_image`` onto the target frame by the similarity fitted to point pairs.

    The least-squares similarity ``S`` with ``S(points_source) ~ points_target``
    (:func:`elasticgl.face.frame.fit_similarity`) is inverted per target pixel centre and
    the source sampled bilinearly (edge-clamped, :func:`elasticgl.core.reference.bilinear_sample`).
    Where ``S`` shrinks the source by more than 2, the source is first reduced by the
    pyramid's own ``reduce`` (so it does not alias).

    Parameters
    ----------
    source_image
        uint8 ndarray (h, w, 3) or (h, w, 4) (alpha dropped).
    points_source, points_target
        (K, 2) pixel positions in the source and the target, K >= 2.
    target_shape
        (H, W) of the target image.
    rounded
        True: round to uint8; False: return the float64 samples.

    Returns
    -------
    uint8 (or float64) ndarray (H, W, 3).
    """
    image = np.asarray(source_image)[..., :3].astype(np.float64)
    transform = fit_similarity(np.asarray(points_source), np.asarray(points_target))
    image, count = _reduce_for(image, transform.s)
    for _ in range(count):
        # coarse pixel centre x_c sits on fine pixel centre 2 x_c - 0.5
        transform = transform.compose(Similarity(2.0, 0.0, (-0.5, -0.5)))
    positions = transform.inverse().apply(pixel_centres(target_shape))
    sampled = bilinear_sample(image, positions)
    return _to_uint8(sampled) if rounded else sampled


def finest_levels_limit(iod: float) -> int:
    """The most ``levels`` a preset's detail may blend on a face of this IOD (pixels), >= 1.

    Level ``l`` is blended only if ``2^l <= MAX_BAND_IOD * iod``; level 0 always may be.
    """
    if iod <= 0 or not math.isfinite(iod):
        return 1
    return max(1, math.floor(math.log2(max(MAX_BAND_IOD * iod, 1.0))) + 1)


def _reduce_for(image: np.ndarray, scale: float) -> tuple[np.ndarray, int]:
    """``image`` reduced while the map to the target shrinks it by more than 2."""
    count = 0
    while scale < 0.5 and min(image.shape[:2]) >= 2:
        image = reduce(image)
        scale *= 2.0
        count += 1
    return image, count


def align_source_mesh(
    source_image: np.ndarray,
    landmarks_source: np.ndarray,
    landmarks_target: np.ndarray,
    target_shape: tuple[int, int],
) -> tuple[np.ndarray, np.ndarray]:
    """Warp ``source_image`` onto the target piecewise-affinely over the face mesh.

    Both faces' :func:`elasticgl.face.mesh.face_nodes` are triangulated alike
    (:func:`~elasticgl.face.mesh.face_triangles`) and each target pixel centre is sampled
    (bilinearly, edge-clamped) at its barycentric image in the source; pixels no
    triangle covers take the similarity fitted to the 68 landmarks. Where the faces'
    overall scale shrinks the source by more than 2 it is reduced first (no aliasing).

    Parameters
    ----------
    source_image
        uint8 ndarray (h, w, 3|4) (alpha dropped).
    landmarks_source, landmarks_target
        (68, 2) landmarks of the source and the target, pixels.
    target_shape
        (H, W) of the target.

    Returns
    -------
    aligned
        float64 ndarray (H, W, 3), not rounded.
    index
        int64 (H, W): the mesh triangle of each target pixel, -1 outside the mesh.
    """
    from elasticgl.face import mesh

    image = np.asarray(source_image)[..., :3].astype(np.float64)
    src_nodes = mesh.face_nodes(landmarks_source)
    dst_nodes = mesh.face_nodes(landmarks_target)
    transform = fit_similarity(np.asarray(landmarks_source), np.asarray(landmarks_target))
    image, count = _reduce_for(image, transform.s)
    for _ in range(count):
        # coarse pixel centre x_c sits on fine pixel centre 2 x_c - 0.5
        transform = transform.compose(Similarity(2.0, 0.0, (-0.5, -0.5)))
        src_nodes = (src_nodes + 0.5) / 2.0
    positions, index = mesh.piecewise_affine_map(
        src_nodes, dst_nodes, mesh.face_triangles(), target_shape
    )
    outside = index < 0
    if outside.any():
        rows, cols = np.nonzero(outside)
        centres = np.stack([cols + 0.5, rows + 0.5], axis=-1)
        m = transform.inverse().matrix  # written out: (N, 2) @ (2, 2) is slow in NumPy
        positions[outside] = np.stack(
            [
                m[0, 0] * centres[:, 0] + m[0, 1] * centres[:, 1] + m[0, 2],
                m[1, 0] * centres[:, 0] + m[1, 1] * centres[:, 1] + m[1, 2],
            ],
            axis=-1,
        )
    return bilinear_sample(image, positions), index


# --------------------------------------------------------------------------- gain, validity


def _smoothstep(edge0: float, edge1: float, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - edge0) / (edge1 - edge0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _upsample(level: np.ndarray, shape: tuple[int, int], times: int) -> np.ndarray:
    """A level-``times`` array brought to level 0 of ``shape`` by repeated ``expand``."""
    from elasticgl.core.grid import pyramid_shapes

    shapes = pyramid_shapes(shape, times)
    for l in reversed(range(times)):
        level = expand(level, shapes[l])
    return level


def band_energy(band: np.ndarray, sigma: float) -> np.ndarray:
    """Local band energy: ``sqrt(G_sigma * band^2)``, a smoothed local RMS (same shape)."""
    return np.sqrt(np.maximum(gaussian_blur(np.asarray(band) ** 2, sigma), 0.0))


def band_gains(
    source_luma: np.ndarray,
    target_luma: np.ndarray,
    *,
    levels: int,
    first_level: int,
    sigma: float,
) -> tuple[list[np.ndarray | None], list[np.ndarray | None]]:
    """Per blended level, the gain ``clamp(E_T / E_S)`` and the energy ratio ``E_S / E_T``.

    ``E`` is :func:`band_energy` of the level's Laplacian band (luma, at the level's own
    resolution, window ``sigma / 2^l`` level pixels, at least 3 of the band's wavelengths
    of about 2^(l+1) px); both floored at :data:`ENERGY_FLOOR`; the gain is clamped to
    :data:`GAIN_RANGE`.

    Returns
    -------
    (gains, ratios): lists of ``levels`` entries, None for the levels not blended.
    """
    bands_s = laplacian_pyramid(source_luma, levels)
    bands_t = laplacian_pyramid(target_luma, levels)
    gains: list[np.ndarray | None] = [None] * levels
    ratios: list[np.ndarray | None] = [None] * levels
    for l in range(first_level, levels):
        window = max(sigma / 2**l, 3.0)
        e_s = np.maximum(band_energy(bands_s[l], window), ENERGY_FLOOR)
        e_t = np.maximum(band_energy(bands_t[l], window), ENERGY_FLOOR)
        gains[l] = np.clip(e_t / e_s, *GAIN_RANGE)
        ratios[l] = e_s / e_t
    return gains, ratios


def validity(
    landmarks_source: np.ndarray,
    landmarks_target: np.ndarray,
    index: np.ndarray,
    *,
    feather: float,
) -> np.ndarray:
    """Where the mesh-aligned source is skin, well mapped: float64 (H, W) in [0, 1].

    Per mesh triangle (``index``: the triangle map of :func:`align_source_mesh`), 1 for
    a skin triangle (:func:`elasticgl.face.mesh.skin_triangles`: inside the face outline
    of jaw and forehead, not the eyes or the inner mouth) whose map is within
    :data:`STRETCH_FADE` of a similarity, fading to 0 beyond, 0 for folded ones and
    outside the mesh; then softly eroded (a Gaussian blur of sigma ``feather`` px,
    ``clip(2 b - 1, 0, 1)``), so it is 0 on the edge of what is not valid and reaches
    about 1 at ``2 feather`` px inside what is.
    """
    from elasticgl.face import mesh

    nodes_t = mesh.face_nodes(landmarks_target)
    nodes_s = mesh.face_nodes(landmarks_source)
    scale = fit_similarity(np.asarray(landmarks_source), np.asarray(landmarks_target)).s
    distortion = mesh.triangle_distortion(nodes_s, nodes_t, mesh.face_triangles(), scale)
    good = 1.0 - _smoothstep(*STRETCH_FADE, np.where(np.isfinite(distortion), distortion, 1e9))
    good = good * mesh.skin_triangles()
    per_pixel = np.where(index >= 0, good[np.maximum(index, 0)], 0.0)
    return np.clip(2.0 * gaussian_blur(per_pixel, feather) - 1.0, 0.0, 1.0)


# --------------------------------------------------------------------------- the spec


@dataclass(frozen=True, eq=False)
class DetailSpec:
    """Everything the detail pass needs besides the target image.

    Parameters
    ----------
    source
        The expressive photo: a path, or a uint8 ndarray (h, w, 3|4).
    points_source, points_target
        (K, 2) corresponding points (pixels) in the source and the target, K >= 2.
    regions
        Where detail is taken, in target pixels.
    levels, mode, strength, first_level
        As :func:`elasticgl.core.reference.transfer_detail` (``mode`` defaults to
        ``"luma"`` here: the photo is of another person).
    landmarks_source, landmarks_target
        Optional (68, 2) landmarks of the photo and of the target (pixels; for a preset
        the target's are those moved by the warp). With both, the photo is aligned
        piecewise-affinely over the face mesh and the mask is faded where it is not
        valid skin (:func:`validity`); without, by the similarity of the point pairs.
    origin
        What error messages name (e.g. ``"scene.toml: [detail]"``).
    """

    source: Path | np.ndarray
    points_source: np.ndarray
    points_target: np.ndarray
    regions: tuple[Region, ...]
    levels: int = 1
    mode: DetailMode = DEFAULT_MODE
    strength: float = 1.0
    first_level: int = 0
    landmarks_source: np.ndarray | None = field(default=None, kw_only=True)
    landmarks_target: np.ndarray | None = field(default=None, kw_only=True)
    origin: str = field(default="detail", kw_only=True)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        checks = {
            "points_source": lambda v: _points(v, minimum=2),
            "points_target": lambda v: _points(v, minimum=2),
            "levels": _levels,
            "mode": _mode,
            "strength": _nonnegative,
            "first_level": _first_level,
        }
        for name, check in checks.items():
            try:
                set_(self, name, check(getattr(self, name)))
            except ValueError as exc:
                raise UserError(f"{self.origin}: '{name}' {exc}") from None
        if self.first_level >= self.levels:
            raise UserError(
                f"{self.origin}: 'first_level' = {self.first_level} must be below 'levels' "
                f"= {self.levels} (levels first_level..levels - 1 are blended)"
            )
        if len(self.points_source) != len(self.points_target):
            raise UserError(
                f"{self.origin}: 'points_source' has {len(self.points_source)} points but "
                f"'points_target' has {len(self.points_target)}; they must pair up"
            )
        try:
            fit_similarity(self.points_source, self.points_target)
        except UserError as exc:
            raise UserError(f"{self.origin}: 'points_source'/'points_target': {exc}") from None
        for name in ("landmarks_source", "landmarks_target"):
            value = getattr(self, name)
            if value is not None:
                array = np.array(value, dtype=np.float64)
                if array.shape != (68, 2) or not np.all(np.isfinite(array)):
                    raise ValueError(f"{name} must be a finite (68, 2) array")
                array.setflags(write=False)
                set_(self, name, array)
        if (self.landmarks_source is None) != (self.landmarks_target is None):
            raise ValueError("give both landmarks_source and landmarks_target, or neither")
        set_(self, "regions", tuple(self.regions))
        if not all(isinstance(r, Region) for r in self.regions):
            raise TypeError("regions must be Region objects")
        if not isinstance(self.source, np.ndarray):
            set_(self, "source", Path(self.source))

    @classmethod
    def from_table(cls, table: Mapping[str, Any], *, file: Path) -> DetailSpec:
        """Parse a scene file's ``[detail]`` table; ``source`` is relative to ``file``.

        Raises
        ------
        UserError
            One line naming ``file`` and the key: an unknown key, a missing source file,
            fewer than two point pairs or counts that differ, a degenerate polygon,
            levels < 1 or more than the source image allows, an unknown mode, a negative
            or non-finite strength or feather.
        """
        where = f"{file}: [detail]"
        if not isinstance(table, Mapping):
            raise UserError(f"{where}: must be a table")
        for key in table:
            if key not in DETAIL_KEYS:
                raise UserError(f"{where}: unknown key '{key}' (allowed: {', '.join(DETAIL_KEYS)})")
        for key in ("source", "points_source", "points_target", "region"):
            if key not in table:
                what = "[[detail.region]] table" if key == "region" else f"key '{key}'"
                raise UserError(f"{where}: missing {what}")

        source_value = table["source"]
        if not isinstance(source_value, str) or not source_value:
            raise UserError(f"{where}: 'source' must be an image path, got {source_value!r}")
        source = (Path(file).parent / source_value).resolve()  # relative to the scene file
        if not source.exists():
            raise UserError(f"{where}: 'source': no such file {source}")
        try:  # a folder, pipe or device: named, never opened
            check_regular_file(source, what="detail source photo", limit=MAX_IMAGE_BYTES)
        except UserError as exc:
            raise UserError(f"{where}: 'source': {exc}") from None

        def parse(key: str, check: Any, default: Any) -> Any:
            try:
                return check(table.get(key, default))
            except ValueError as exc:
                raise UserError(f"{where}: '{key}' {exc}") from None

        feather = parse("feather", _nonnegative, DEFAULT_FEATHER)
        regions_value = table["region"]
        if not isinstance(regions_value, list) or not regions_value:
            raise UserError(f"{where}: 'region' must be one or more [[detail.region]] tables")
        regions = []
        for number, item in enumerate(regions_value, start=1):
            at = f"{file}: [[detail.region]] {number}"
            if not isinstance(item, Mapping):
                raise UserError(f"{at}: must be a table with 'polygon'")
            for key in item:
                if key not in REGION_KEYS:
                    raise UserError(
                        f"{at}: unknown key '{key}' (allowed: {', '.join(REGION_KEYS)})"
                    )
            if "polygon" not in item:
                raise UserError(f"{at}: missing key 'polygon'")
            try:
                region_feather = _nonnegative(item.get("feather", feather))
            except ValueError as exc:
                raise UserError(f"{at}: 'feather' {exc}") from None
            try:
                regions.append(Region(item["polygon"], region_feather))
            except ValueError as exc:
                raise UserError(f"{at}: 'polygon' {exc}") from None

        spec = cls(
            source,
            table["points_source"],
            table["points_target"],
            tuple(regions),
            levels=table.get("levels", 1),
            mode=table.get("mode", DEFAULT_MODE),
            strength=table.get("strength", 1.0),
            first_level=table.get("first_level", 0),
            origin=where,
        )
        try:
            with Image.open(source) as img:
                img.size  # noqa: B018 - opening checks the file is an image
        except (OSError, UnidentifiedImageError) as exc:
            raise UserError(f"{where}: 'source': cannot read {source} ({exc})") from None
        # the pyramid is built on the source once aligned to the target, so its levels are
        # checked against the target's size in prepare(), not against the source's here
        return spec

    def with_strength(self, strength: float) -> DetailSpec:
        """A copy with another ``strength`` (>= 0): the CLI's ``--detail-strength``."""
        return dataclasses.replace(self, strength=strength)

    def check_levels(self, shape: tuple[int, int], *, what: str = "the image") -> None:
        """Raise a :class:`UserError` if ``levels`` is more than ``shape = (H, W)`` allows."""
        limit = max_levels(shape)
        if self.levels > limit:
            raise UserError(
                f"{self.origin}: 'levels' = {self.levels} is more than {what} "
                f"({shape[1]}x{shape[0]}) allows (at most {limit})"
            )

    def source_image(self) -> np.ndarray:
        """The source photo as uint8 (h, w, 3|4) (read from disk if a path)."""
        if isinstance(self.source, np.ndarray):
            return self.source
        return read_image(self.source)

    def face_scale(self) -> float:
        """The target face's size in pixels: its IOD, or for point pairs alone their RMS
        distance from their centroid (about 0.6 IOD for eyes, nose tip and mouth corners)."""
        if self.landmarks_target is not None:
            from elasticgl.face.frame import interocular_distance

            return interocular_distance(self.landmarks_target)
        spread = self.points_target - self.points_target.mean(axis=0)
        return float(np.sqrt(np.mean(np.sum(spread**2, axis=1)))) / 0.6

    def prepare(
        self, target_shape: tuple[int, int], *, target: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """The source and the mask that the pyramid step blends, for a target.

        Parameters
        ----------
        target_shape
            (H, W) of the target.
        target
            The target image (uint8 (H, W, 3|4)) whose local band energy sets the gain;
            the unwarped input is close enough to the warped frame: the energy is a local
            RMS over :data:`ENERGY_SIGMA_IOD` (0.3 IOD) and an expression moves skin by
            about a third of that, so the window sees nearly the same skin. None: no gain
            and no energy fade (the aligned photo as it is).

        Returns
        -------
        source
            uint8 (H, W, 3): with ``target``, the target with its bands ``first_level ..
            levels - 1`` replaced by the aligned photo's, each times its gain
            (:func:`band_gains`; the other bands are the target's, never blended);
            without, the aligned photo.
        mask
            float32 (H, W) in [0, 1]: the regions' mask times :func:`validity` (with
            landmarks) and the energy fade (with ``target``).
        """
        self.check_levels(target_shape)
        mask = rasterize_mask(target_shape, self.regions).astype(np.float64)
        if target is not None:
            target = np.asarray(target)
            if target.ndim != 3 or target.shape[:2] != tuple(target_shape):
                raise ValueError(f"target must be ({target_shape[0]}, {target_shape[1]}, 3|4)")
            target = target[..., :3]
        # Everything is computed in a window around the mask: the pass reads the source only
        # where the mask's pyramid is nonzero (2^(levels + 2) + 2 px around it; docs of
        # elasticgl.gpu.passes.detail), the energy window and the mesh's feathers add a
        # margin. Its corner is on the coarsest level's grid, so the pyramid's samples
        # there fall where they fall on the whole image; outside it the source is the
        # target (with one) or 0 (without), under a zero mask.
        scale = self.face_scale()
        margin = 2 ** (self.levels + 2) + 2 + math.ceil(ENERGY_SIGMA_IOD * scale)
        box = _support_box(mask, margin=margin, grid=2**self.levels)
        if box is None:
            empty = target.copy() if target is not None else np.zeros((*target_shape, 3), np.uint8)
            return empty, mask.astype(np.float32)
        rows, cols = box
        sub_shape = (rows.stop - rows.start, cols.stop - cols.start)
        offset = np.array([cols.start, rows.start], dtype=np.float64)
        image = self.source_image()
        sub_mask = mask[box]
        if self.landmarks_source is not None and self.landmarks_target is not None:
            aligned, index = align_source_mesh(
                image, self.landmarks_source, self.landmarks_target - offset, sub_shape
            )
            feather = VALIDITY_FEATHER_IOD * scale
            skin = validity(
                self.landmarks_source, self.landmarks_target - offset, index, feather=feather
            )
            sub_mask = sub_mask * skin
        else:
            aligned = align_source(
                image, self.points_source, self.points_target - offset, sub_shape, rounded=False
            )
            skin = sub_mask  # no landmarks: the regions stand for the face's skin
        if target is None:
            source = np.zeros((*target_shape, 3), np.uint8)
            source[box] = _to_uint8(aligned)
        else:
            prepared, fade = self._equalise(aligned, target[box].astype(np.float64), skin)
            source = target.copy()
            source[box] = _to_uint8(prepared)
            sub_mask = sub_mask * fade
        mask = np.zeros(target_shape, np.float32)
        mask[box] = sub_mask
        return source, mask

    def _equalise(
        self, aligned: np.ndarray, target: np.ndarray, skin: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(target with the aligned photo's gain-equalised bands in place, energy fade).

        ``skin`` (H, W) in [0, 1] says where the target's typical skin energy is taken.
        """
        from elasticgl.core.reference import gaussian_pyramid

        shape = target.shape[:2]
        luma_t, luma_a = target @ LUMA_WEIGHTS, aligned @ LUMA_WEIGHTS
        sigma = ENERGY_SIGMA_IOD * self.face_scale()
        gains, ratios = band_gains(
            luma_a, luma_t, levels=self.levels, first_level=self.first_level, sigma=sigma
        )
        bands_ty = laplacian_pyramid(luma_t, self.levels)
        skin_levels = gaussian_pyramid(skin, self.levels)
        fade = np.ones(shape)
        if self.mode == "luma":
            bands_a = laplacian_pyramid(luma_a, self.levels)
            bands_t = laplacian_pyramid(luma_t, self.levels)
        else:
            bands_a = laplacian_pyramid(aligned, self.levels)
            bands_t = laplacian_pyramid(target, self.levels)
        change = [np.zeros_like(b) for b in bands_t]
        for l in range(self.first_level, self.levels):
            gain, ratio = gains[l], ratios[l]
            assert gain is not None and ratio is not None
            far = np.maximum(ratio, 1.0 / ratio)  # either way round
            keep = 1.0 - _smoothstep(*ENERGY_FADE, far)
            sure = skin_levels[l] > 0.9
            if sure.any():
                e_t = band_energy(bands_ty[l], max(sigma / 2**l, 3.0))
                typical = max(float(np.median(e_t[sure])), ENERGY_FLOOR)
                keep = keep * (1.0 - _smoothstep(*SKIN_FADE, e_t / typical))
            fade *= _upsample(keep, shape, l)
            if self.mode == "rgb":
                gain = gain[..., None]
            change[l] = gain * bands_a[l] - bands_t[l]
        delta = collapse(change)
        if self.mode == "luma":
            delta = delta[..., None]  # an equal change in R, G and B changes Y alone
        return target + delta, np.clip(fade, 0.0, 1.0)


def _to_uint8(image: np.ndarray) -> np.ndarray:
    return np.clip(np.round(image), 0, 255).astype(np.uint8)


def _support_box(mask: np.ndarray, *, margin: int, grid: int = 1) -> tuple[slice, slice] | None:
    """(rows, columns) of the nonzero pixels of ``mask`` grown by ``margin``, its start on
    multiples of ``grid``, clipped to the mask; None if the mask is all 0."""
    rows = np.flatnonzero(np.any(mask > 0, axis=1))
    cols = np.flatnonzero(np.any(mask > 0, axis=0))
    if len(rows) == 0:
        return None
    height, width = mask.shape
    r0 = max(int(rows[0]) - margin, 0) // grid * grid
    c0 = max(int(cols[0]) - margin, 0) // grid * grid
    return (
        slice(r0, min(int(rows[-1]) + 1 + margin, height)),
        slice(c0, min(int(cols[-1]) + 1 + margin, width)),
    )


# --------------------------------------------------------------------------- the harm measure


def gaussian_blur(image: np.ndarray, sigma: float) -> np.ndarray:
    """A Gaussian blur of a 2-D float array (std ``sigma`` pixels), edges renormalised.

    Separable, as two products with (n, n) Gaussian matrices whose rows are normalised to
    sum 1 (so a constant stays constant up to the edge). ``sigma <= 0`` returns a copy.

    Returns
    -------
    float64 ndarray of ``image``'s shape.
    """
    a = np.asarray(image, dtype=np.float64)
    if sigma <= 0:
        return a.copy()

    def matrix(n: int) -> np.ndarray:
        offsets = (np.arange(n)[:, None] - np.arange(n)[None, :]) / sigma
        near = np.abs(offsets) < 8.0  # beyond 8 sigma the weight is below 1e-14: 0
        k = np.where(near, np.exp(-0.5 * np.where(near, offsets, 0.0) ** 2), 0.0)
        return k / k.sum(axis=1, keepdims=True)

    return matrix(a.shape[0]) @ a @ matrix(a.shape[1]).T


@dataclass(frozen=True)
class DetailChange:
    """What a detail pass changed in a render, in grey levels (BT.601 luma, 0-255).

    Attributes
    ----------
    blotch
        The blotch figure: the 99th percentile, inside the face box, of ``|G * diff|``,
        ``diff`` the luma of (render with detail - render without), ``G`` a Gaussian of
        sigma IOD/8. A wrinkle is a thin line, so a transfer that adds wrinkles and not
        shades keeps this near 0.
    fine
        The fine-band energy: the RMS of ``diff - G * diff`` inside ``region`` (the detail
        mask where it is >= 0.5; the face box when no mask is given): the structure the
        pass added, which must stay visible.
    fine_p99
        The 99th percentile of ``|diff - G * diff|`` in the same pixels.
    """

    blotch: float
    fine: float
    fine_p99: float


def face_box(landmarks: np.ndarray, shape: tuple[int, int]) -> tuple[slice, slice]:
    """(rows, columns) of the landmarks' bounding box, clipped to an image of ``shape``."""
    pts = np.asarray(landmarks, dtype=np.float64)
    x0, y0 = np.floor(pts.min(axis=0)).astype(int)
    x1, y1 = np.ceil(pts.max(axis=0)).astype(int)
    height, width = shape
    return slice(max(y0, 0), min(y1, height)), slice(max(x0, 0), min(x1, width))


def detail_change(
    with_detail: np.ndarray,
    without_detail: np.ndarray,
    landmarks: np.ndarray,
    *,
    region: np.ndarray | None = None,
) -> DetailChange:
    """The blotch figure and the fine-band energy of a detail pass (see :class:`DetailChange`).

    Parameters
    ----------
    with_detail, without_detail
        uint8 (or float, 0-255) ndarrays (H, W, 3|4): the same render with and without
        the detail pass (alpha ignored).
    landmarks
        (68, 2) landmarks of the face in the render (pixels): they give the IOD and the
        face box (their bounding box).
    region
        Optional float (H, W) detail mask: the fine figures are taken where it is >= 0.5.
    """
    from elasticgl.core.reference import LUMA_WEIGHTS
    from elasticgl.face.frame import interocular_distance

    a = np.asarray(with_detail, dtype=np.float64)[..., :3]
    b = np.asarray(without_detail, dtype=np.float64)[..., :3]
    if a.shape != b.shape:
        raise ValueError(f"the two renders differ in shape: {a.shape} and {b.shape}")
    diff = (a - b) @ LUMA_WEIGHTS
    sigma = interocular_distance(landmarks) / 8.0
    rows, cols = face_box(landmarks, diff.shape)
    # blur a window 3 sigma wider than the box: the box's values are then exact
    pad = math.ceil(3 * sigma)
    r0, r1 = max(rows.start - pad, 0), min(rows.stop + pad, diff.shape[0])
    c0, c1 = max(cols.start - pad, 0), min(cols.stop + pad, diff.shape[1])
    window = diff[r0:r1, c0:c1]
    low = gaussian_blur(window, sigma)
    inner = (slice(rows.start - r0, rows.stop - r0), slice(cols.start - c0, cols.stop - c0))
    blotch = float(np.percentile(np.abs(low[inner]), 99)) if low[inner].size else 0.0
    high = window - low
    if region is None:
        pick = np.zeros(window.shape, dtype=bool)
        pick[inner] = True
    else:
        pick = np.asarray(region)[r0:r1, c0:c1] >= 0.5
    if not pick.any():
        return DetailChange(blotch, 0.0, 0.0)
    values = high[pick]
    return DetailChange(
        blotch,
        float(np.sqrt(np.mean(values**2))),
        float(np.percentile(np.abs(values), 99)),
    )


def blotch_figure(
    with_detail: np.ndarray, without_detail: np.ndarray, landmarks: np.ndarray
) -> float:
    """The blotch figure of :class:`DetailChange` alone, grey levels."""
    return detail_change(with_detail, without_detail, landmarks).blotch
