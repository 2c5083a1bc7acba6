"""Detail transfer inputs (docs/method.md 1.5, E5, 4.5): regions, masks, alignment, the scene table.

The paper copies wrinkles and shading from an expressive photo of another person into the
warped face, region by region, with a Laplacian pyramid. elasticgl aligns that photo to the
target first (a least-squares similarity fitted to point pairs, e.g. eye centres, nose tip
and mouth corners from both faces' landmarks) and selects regions by polygons with a
feathered edge. The pyramid step itself is :func:`elasticgl.core.reference.transfer_detail`
(NumPy) and :class:`elasticgl.gpu.passes.DetailPass` (GPU).

A scene file's detail section::

    [detail]
    source = "astronaut.png"          # relative to the scene file
    points_source = [[x, y], ...]     # >= 2 points in the source photo, pixels
    points_target = [[x, y], ...]     # the same points in the target image, pixels
    levels = 4                        # blend pyramid levels l < levels (default 1)
    first_level = 2                   # ... and l >= first_level (default 0, the paper's)
    mode = "luma"                     # "rgb" (the paper) or "luma" (default "rgb")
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
from elasticgl.core.reference import bilinear_sample, reduce

#: Feather radius in pixels when neither the region nor ``[detail]`` gives one: wide
#: enough that no edge of the region shows in the bundled smile scene (looked at in
#: docs/images/detail_triptych.png), narrow enough to keep the detail where it is put.
DEFAULT_FEATHER = 12.0

#: Polygons with less area than this (square pixels) are degenerate.
MIN_POLYGON_AREA = 1.0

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

    Returns
    -------
    uint8 ndarray (H, W, 3).
    """
    image = np.asarray(source_image)[..., :3].astype(np.float64)
    transform = fit_similarity(np.asarray(points_source), np.asarray(points_target))
    while transform.s < 0.5 and min(image.shape[:2]) >= 2:
        image = reduce(image)
        # coarse pixel centre x_c sits on fine pixel centre 2 x_c - 0.5
        transform = transform.compose(Similarity(2.0, 0.0, (-0.5, -0.5)))
    positions = transform.inverse().apply(pixel_centres(target_shape))
    sampled = bilinear_sample(image, positions)
    return np.clip(np.round(sampled), 0, 255).astype(np.uint8)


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
        As :func:`elasticgl.core.reference.transfer_detail`.
    origin
        What error messages name (e.g. ``"scene.toml: [detail]"``).
    """

    source: Path | np.ndarray
    points_source: np.ndarray
    points_target: np.ndarray
    regions: tuple[Region, ...]
    levels: int = 1
    mode: DetailMode = "rgb"
    strength: float = 1.0
    first_level: int = 0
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
            mode=table.get("mode", "rgb"),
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

    def prepare(self, target_shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        """The aligned source (uint8 (H, W, 3)) and the mask (float32 (H, W)) for a target."""
        self.check_levels(target_shape)
        aligned = align_source(
            self.source_image(), self.points_source, self.points_target, target_shape
        )
        return aligned, rasterize_mask(target_shape, self.regions)
