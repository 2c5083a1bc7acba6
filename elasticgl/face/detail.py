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
    # transfer = "ratio"              # "bands" (default) or "ratio" (docs/method.md E8):
    # neutral = "neutral.jpg"         #   the source's own neutral photo (relative) and
    # points_neutral = [[x, y], ...]  #   the points of points_source in it

    [[detail.region]]
    polygon = [[x, y], [x, y], [x, y], ...]   # target pixels, >= 3 points
    feather = 16.0                            # optional, overrides [detail] feather

This module uses NumPy and Pillow only (no GL).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from elasticgl.core.detail import DETAIL_TRANSFERS, DetailTransfer, PreparedDetail
from elasticgl.errors import UserError
from elasticgl.face.detail_cache import DETAILS
from elasticgl.face.frame import fit_similarity
from elasticgl.io.images import read_image
from elasticgl.core.grid import DetailMode, max_levels
from elasticgl.core.reference import (
    LUMA_WEIGHTS,
    collapse,
    laplacian_pyramid,
)

from elasticgl.face.detail_align import (
    MAX_BAND_IOD,
    align_source,
    finest_levels_limit,
    align_source_mesh,
    _to_uint8,
)
from elasticgl.face.detail_gains import (
    GAIN_RANGE,
    ENERGY_SIGMA_IOD,
    ENERGY_FADE,
    SKIN_FADE,
    STRETCH_FADE,
    VALIDITY_FEATHER_IOD,
    ENERGY_FLOOR,
    _smoothstep,
    _upsample,
    band_energy,
    band_gains,
    validity,
    gaussian_blur,
)
from elasticgl.face.detail_metrics import (
    DetailChange,
    face_box,
    detail_change,
    blotch_figure,
)
from elasticgl.face.detail_regions import (
    _support_box,
    DEFAULT_FEATHER,
    MIN_POLYGON_AREA,
    MAX_DETAIL_STRENGTH,
    DEFAULT_MODE,
    _points,
    _levels,
    _first_level,
    _mode,
    _nonnegative,
    polygon_area,
    Region,
    rasterize_mask,
)
from elasticgl.face.detail_table import (
    DETAIL_KEYS,
    REGION_KEYS,
    parse_detail_table,
    check_source_image,
)

if TYPE_CHECKING:
    from elasticgl.io.scene import Scene

__all__ = [
    "DEFAULT_FEATHER",
    "DEFAULT_MODE",
    "DETAIL_KEYS",
    "ENERGY_FADE",
    "ENERGY_FLOOR",
    "ENERGY_SIGMA_IOD",
    "GAIN_RANGE",
    "MAX_BAND_IOD",
    "MAX_DETAIL_STRENGTH",
    "MIN_POLYGON_AREA",
    "REGION_KEYS",
    "SKIN_FADE",
    "STRETCH_FADE",
    "VALIDITY_FEATHER_IOD",
    "DetailChange",
    "DetailSpec",
    "Region",
    "align_source",
    "align_source_mesh",
    "band_energy",
    "band_gains",
    "blotch_figure",
    "check_source_image",
    "detail_change",
    "face_box",
    "finest_levels_limit",
    "gaussian_blur",
    "parse_detail_table",
    "polygon_area",
    "rasterize_mask",
    "scene_detail",
    "validity",
]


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
    transfer
        ``"bands"`` (the default: band replacement, docs/method.md E5) or ``"ratio"`` (the
        ratio image of ``source`` over ``neutral``, E8: :mod:`elasticgl.face.detail_ratio`).
    neutral
        With ``"ratio"``: the same person's neutral photo (a path or a uint8 ndarray), and
        its ``landmarks_neutral`` (68, 2) when the spec has landmarks, else its
        ``points_neutral`` (the points of ``points_source``, in the neutral photo).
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
    transfer: DetailTransfer = field(default="bands", kw_only=True)
    neutral: Path | np.ndarray | None = field(default=None, kw_only=True)
    landmarks_neutral: np.ndarray | None = field(default=None, kw_only=True)
    points_neutral: np.ndarray | None = field(default=None, kw_only=True)
    #: what :data:`~elasticgl.face.detail_cache.DETAILS` keeps this spec's preparation under:
    #: new for every spec, shared by its :meth:`with_strength` copies (the strength is the
    #: blend weight, which :meth:`prepare` does not use)
    preparation_key: object = field(init=False, repr=False, compare=False, default=None)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "preparation_key", object())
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
        if self.transfer not in DETAIL_TRANSFERS:
            raise UserError(
                f"{self.origin}: 'transfer' must be one of {', '.join(DETAIL_TRANSFERS)}, "
                f"got {self.transfer!r}"
            )
        if self.transfer == "ratio" and self.neutral is None:
            raise UserError(
                f"{self.origin}: a ratio transfer needs 'neutral', the expressive photo's own "
                "neutral (the same person, not smiling)"
            )
        for name in ("landmarks_source", "landmarks_target", "landmarks_neutral"):
            value = getattr(self, name)
            if value is not None:
                array = np.array(value, dtype=np.float64)
                if array.shape != (68, 2) or not np.all(np.isfinite(array)):
                    raise ValueError(f"{name} must be a finite (68, 2) array")
                array.setflags(write=False)
                set_(self, name, array)
        if (self.landmarks_source is None) != (self.landmarks_target is None):
            raise ValueError("give both landmarks_source and landmarks_target, or neither")
        if self.transfer == "ratio":
            if self.landmarks_target is not None and self.landmarks_neutral is None:
                raise ValueError("a ratio transfer with landmarks needs landmarks_neutral")
            if self.landmarks_target is None:
                if self.points_neutral is None:
                    raise UserError(f"{self.origin}: a ratio transfer needs 'points_neutral'")
                try:
                    pts = _points(self.points_neutral, minimum=2)
                except ValueError as exc:
                    raise UserError(f"{self.origin}: 'points_neutral' {exc}") from None
                if len(pts) != len(self.points_source):
                    raise UserError(
                        f"{self.origin}: 'points_neutral' has {len(pts)} points but "
                        f"'points_source' has {len(self.points_source)}; they must pair up"
                    )
                set_(self, "points_neutral", pts)
        if self.neutral is not None and not isinstance(self.neutral, np.ndarray):
            set_(self, "neutral", Path(self.neutral))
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
        kwargs = parse_detail_table(table, file=file)
        spec = cls(**kwargs)
        check_source_image(kwargs["source"], file=file)
        if kwargs["neutral"] is not None:
            check_source_image(kwargs["neutral"], file=file, key="neutral")
        # the pyramid is built on the source once aligned to the target, so its levels are
        # checked against the target's size in prepare(), not against the source's here
        return spec

    def with_strength(self, strength: float) -> DetailSpec:
        """A copy with another ``strength`` (>= 0): the CLI's ``--detail-strength``. It
        shares this spec's :attr:`preparation_key`, so it is not prepared again."""
        copy = dataclasses.replace(self, strength=strength)
        object.__setattr__(copy, "preparation_key", self.preparation_key)
        return copy

    def prepared(self, image: np.ndarray) -> PreparedDetail:
        """This spec prepared for ``image`` (uint8 (H, W, 3|4)) by the one cache of prepared
        details (:data:`elasticgl.face.detail_cache.DETAILS`): :meth:`prepare` runs only
        for a new spec or image. What the renderer's ``detail=`` takes."""
        return DETAILS.prepare(self, image)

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

    def neutral_image(self) -> np.ndarray:
        """The ratio transfer's neutral photo as uint8 (h, w, 3|4) (read if a path)."""
        if self.neutral is None:
            raise ValueError("this spec has no neutral photo (transfer 'bands')")
        if isinstance(self.neutral, np.ndarray):
            return self.neutral
        return read_image(self.neutral)

    def prepare_ratio(self, target_shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        """The mask and the log ratio of a ratio transfer on a target of ``target_shape``
        (:func:`elasticgl.face.detail_ratio.prepare_ratio`)."""
        from elasticgl.face.detail_ratio import prepare_ratio

        return prepare_ratio(self, target_shape)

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


def scene_detail(
    scene: Scene, *, detail_mode: DetailTransfer | None = None, notes: list[str] | None = None
) -> DetailSpec | None:
    """A scene's :class:`~elasticgl.face.detail.DetailSpec` (its ``[detail]`` table, the
    source relative to the scene file), or None without ``[detail]``.

    ``detail_mode`` (``--detail-mode``) replaces the table's ``transfer``; ``"ratio"`` on a
    table without a ``neutral`` photo gives None, with a note in ``notes``.
    """
    if scene.detail_table is None:
        return None
    spec = DetailSpec.from_table(scene.detail_table, file=scene.path or Path("<scene>"))
    if detail_mode is None or detail_mode == spec.transfer:
        return spec
    if detail_mode == "ratio" and spec.neutral is None:
        if notes is not None:
            notes.append(
                "its [detail] has no 'neutral' photo (the source's own neutral): no detail "
                "with --detail-mode ratio"
            )
        return None
    return dataclasses.replace(spec, transfer=detail_mode)
