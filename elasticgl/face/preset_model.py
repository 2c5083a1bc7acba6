"""The preset model: landmark-anchored vectors and regions in the canonical face frame.

:class:`Preset` (vectors, detail regions, the ``[check]`` table), :class:`PresetVector`,
:class:`Anchor`, :class:`RegionPoint`, :class:`PresetRegion` and :class:`PresetDetail`:
what a preset file holds (its format: :mod:`elasticgl.face.preset_format`), in IOD
units. :meth:`Preset.place` puts one on a face (:mod:`elasticgl.face.placement`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from elasticgl.core.controls import ControlVector
from elasticgl.core.grid import DETAIL_MODES as _DETAIL_MODES
from elasticgl.core.grid import DetailMode
from elasticgl.core.detail import DetailTransfer
from elasticgl.errors import UserError
from elasticgl.face.mouth_spec import PresetMouth
from elasticgl.face.frame import Similarity, canonical_to_image
from elasticgl.face.landmarks import MIRROR_INDEX, N_LANDMARKS
from elasticgl.face.measures import (
    Pose,
    Requirement,
    check_to_table,
)
from elasticgl.face.placement import (
    PlacedExpression,
    _wrap_degrees,
    check_intensity,
    place_preset,
    place_preset_detail,
    place_vector,
    placement_error,
)

if TYPE_CHECKING:
    from elasticgl.face.preset_sources import DetailSource

#: The preset file format version this package reads and writes.
PRESET_VERSION = 1
#: Detail modes a preset may name (those of :func:`elasticgl.core.reference.transfer_detail`).
DETAIL_MODES = _DETAIL_MODES
#: Defaults of the ``[detail]`` table.
DEFAULT_LEVELS = 2

DEFAULT_MODE: DetailMode = "luma"

DEFAULT_STRENGTH = 1.0

#: Default soft edge of detail regions, in IOD (12 px on a face with an 80 px IOD, the
#: pixel default of :data:`elasticgl.face.detail.DEFAULT_FEATHER`).
DEFAULT_FEATHER = 0.15


# --------------------------------------------------------------------------- anchors


@dataclass(frozen=True)
class Anchor:
    """A point defined by the landmarks: a weighted mean of some of them.

    ``weights`` holds ``(index, weight)`` pairs with the weights summing to 1.
    """

    weights: tuple[tuple[int, float], ...]

    @classmethod
    def of(cls, index: int) -> Anchor:
        """The anchor at one landmark."""
        return cls(((int(index), 1.0),))

    def position(self, points: np.ndarray) -> np.ndarray:
        """The anchor on ``points`` ((68, 2) or (68, 2) of any units); returns (2,) float64."""
        pts = np.asarray(points, dtype=np.float64)
        out = np.zeros(2)
        for index, weight in self.weights:
            out += weight * pts[index]
        return out

    def mirrored(self) -> Anchor:
        """The anchor on the left-right twin landmarks."""
        return Anchor(tuple((MIRROR_INDEX[i], w) for i, w in self.weights))

    @property
    def indices(self) -> tuple[int, ...]:
        """The landmark indices it uses."""
        return tuple(i for i, _ in self.weights)

    def to_toml(self) -> Any:
        """The shortest TOML form: an index, a list of indices (equal weights) or a mix."""
        if len(self.weights) == 1:
            return self.weights[0][0]
        first = self.weights[0][1]
        indices = [i for i, _ in self.weights]
        if len(set(indices)) == len(indices) and all(
            math.isclose(w, first, rel_tol=1e-12) for _, w in self.weights
        ):
            return indices
        return {str(i): w for i, w in self.weights}


# --------------------------------------------------------------------------- vectors


@dataclass(frozen=True)
class PresetVector:
    """One control vector of a preset, in the canonical frame (lengths in IOD).

    At most one of ``angle`` (degrees, counter-clockwise on screen in the canonical frame)
    and ``toward`` (an anchor; the direction points from this vector's point to it plus
    ``toward_offset``) gives the direction; with neither, it points toward ``goal``.
    Exactly one of ``d0`` and ``goal`` gives the strength (see the module docstring).
    """

    anchor: Anchor
    sigma: float
    d0: float | None
    offset: tuple[float, float] = (0.0, 0.0)
    angle: float | None = None
    toward: Anchor | None = None
    toward_offset: tuple[float, float] = (0.0, 0.0)
    sigma_q: float | None = None
    goal: Anchor | None = None
    goal_offset: tuple[float, float] = (0.0, 0.0)
    reach: float = 1.0
    max_d0: float | None = None
    mirror: bool = False
    label: str | None = None
    #: which side of the mouth seam it moves ("upper", "lower", "both"); None: from its
    #: anchor (docs/mouth.md). Only a preset with a ``[mouth]`` table opens the mouth.
    side: str | None = None
    #: placed only when the mouth opens (not in the closed variant, ``--mouth closed``)
    open_only: bool = False
    #: its crease strength (``creases = S``, >= 0): multiplies its share of the crease
    #: layer (docs/method.md E7; :mod:`elasticgl.face.crease_vectors`)
    creases: float = 1.0

    def __post_init__(self) -> None:
        if not (self.creases >= 0 and math.isfinite(self.creases)):
            raise ValueError(f"creases must be finite and >= 0, got {self.creases!r}")
        if self.side is not None and self.side not in ("upper", "lower", "both"):
            raise ValueError(f"side must be 'upper', 'lower' or 'both', got {self.side!r}")
        if self.angle is not None and self.toward is not None:
            raise ValueError("give at most one of angle and toward")
        if (self.d0 is None) == (self.goal is None):
            raise ValueError("give exactly one of d0 and goal")
        if self.angle is None and self.toward is None and self.goal is None:
            raise ValueError("give a direction: angle or toward (or a goal)")
        if not (self.reach > 0 and math.isfinite(self.reach)):
            raise ValueError(f"reach must be > 0, got {self.reach!r}")
        if self.max_d0 is not None and not (self.max_d0 > 0 and math.isfinite(self.max_d0)):
            raise ValueError(f"max_d0 must be > 0 IOD, got {self.max_d0!r}")
        if not (self.sigma > 0 and math.isfinite(self.sigma)):
            raise ValueError(f"sigma must be > 0 IOD, got {self.sigma!r}")
        if self.sigma_q is not None and not (self.sigma_q > 0 and math.isfinite(self.sigma_q)):
            raise ValueError(f"sigma_q must be > 0 IOD, got {self.sigma_q!r}")
        if self.d0 is not None and not (self.d0 >= 0 and math.isfinite(self.d0)):
            raise ValueError(f"d0 must be >= 0 IOD, got {self.d0!r}")

    def mirrored(self) -> PresetVector:
        """The left-right twin: indices through MIRROR_INDEX, x -> -x, angle -> 180 - angle."""
        return replace(
            self,
            anchor=self.anchor.mirrored(),
            offset=(-self.offset[0], self.offset[1]),
            angle=None if self.angle is None else _wrap_degrees(180.0 - self.angle),
            toward=None if self.toward is None else self.toward.mirrored(),
            toward_offset=(-self.toward_offset[0], self.toward_offset[1]),
            goal=None if self.goal is None else self.goal.mirrored(),
            goal_offset=(-self.goal_offset[0], self.goal_offset[1]),
            mirror=False,
        )

    def expanded(self) -> tuple[PresetVector, ...]:
        """This vector (``mirror`` cleared) and, when ``mirror`` is set, its twin."""
        if not self.mirror:
            return (self,)
        return (replace(self, mirror=False), self.mirrored())

    def place(
        self,
        points: np.ndarray,
        frame: Similarity,
        *,
        pose: Pose | None = None,
    ) -> ControlVector:
        """This vector (not its twin) in pixels on a face with landmarks ``points``, at
        intensity 1 (:func:`elasticgl.face.placement.place_vector`)."""
        return place_vector(self, points, frame, pose=pose)

    def to_table(self) -> dict[str, Any]:
        """The ``[[vector]]`` table (round-trips through :func:`parse_vector`)."""
        table: dict[str, Any] = {"anchor": self.anchor.to_toml()}
        if self.label:
            table["label"] = self.label
        if self.offset != (0.0, 0.0):
            table["offset"] = list(self.offset)
        if self.angle is not None:
            table["angle"] = self.angle
        elif self.toward is not None:
            table["toward"] = self.toward.to_toml()
            if self.toward_offset != (0.0, 0.0):
                table["toward_offset"] = list(self.toward_offset)
        table["sigma"] = self.sigma
        if self.sigma_q is not None:
            table["sigma_q"] = self.sigma_q
        if self.goal is None:
            table["d0"] = self.d0
        else:
            table["goal"] = self.goal.to_toml()
            if self.goal_offset != (0.0, 0.0):
                table["goal_offset"] = list(self.goal_offset)
            if self.reach != 1.0:
                table["reach"] = self.reach
            if self.max_d0 is not None:
                table["max_d0"] = self.max_d0
        if self.mirror:
            table["mirror"] = True
        if self.side is not None:
            table["side"] = self.side
        if self.open_only:
            table["open_only"] = True
        if self.creases != 1.0:
            table["creases"] = self.creases
        return table


# --------------------------------------------------------------------------- detail


@dataclass(frozen=True)
class RegionPoint:
    """A polygon vertex of a detail region: an anchor plus an offset in IOD."""

    anchor: Anchor
    offset: tuple[float, float] = (0.0, 0.0)

    def mirrored(self) -> RegionPoint:
        return RegionPoint(self.anchor.mirrored(), (-self.offset[0], self.offset[1]))

    def place(self, points: np.ndarray, frame: Similarity) -> tuple[float, float]:
        p = self.anchor.position(points) + frame.apply_vectors(np.array(self.offset))
        return (float(p[0]), float(p[1]))

    def to_toml(self) -> Any:
        if self.offset == (0.0, 0.0):
            return self.anchor.to_toml()
        return {"anchor": self.anchor.to_toml(), "offset": list(self.offset)}


@dataclass(frozen=True)
class PresetRegion:
    """A detail region: a polygon of landmark-anchored points (and maybe its twin)."""

    points: tuple[RegionPoint, ...]
    mirror: bool = False
    label: str | None = None

    def expanded(self) -> tuple[PresetRegion, ...]:
        if not self.mirror:
            return (self,)
        twin = PresetRegion(tuple(p.mirrored() for p in self.points), False, self.label)
        return (replace(self, mirror=False), twin)

    def to_table(self) -> dict[str, Any]:
        table: dict[str, Any] = {}
        if self.label:
            table["label"] = self.label
        table["points"] = [p.to_toml() for p in self.points]
        if self.mirror:
            table["mirror"] = True
        return table


@dataclass(frozen=True)
class PresetDetail:
    """A preset's ``[detail]`` table.

    ``photo`` is as written in the file (a bundled face name or a path); ``photo_path``
    and ``landmarks_path`` are resolved (None: no photo, or landmarks bundled/detected).
    ``transfer`` is the default detail mode (``"bands"`` or ``"ratio"``, ``--detail-mode``
    overrides it); ``ratio_photo`` and ``ratio_neutral`` (as written: a bundled ratio photo
    or a path) are the ratio transfer's expressive photo and its own neutral, resolved in
    the ``*_path`` fields, their bundled landmarks in ``*_landmarks_path`` (None: detected).
    """

    regions: tuple[PresetRegion, ...]
    photo: str | None = None
    photo_path: Path | None = None
    landmarks: str | None = None
    landmarks_path: Path | None = None
    levels: int = DEFAULT_LEVELS
    first_level: int = 0
    mode: DetailMode = DEFAULT_MODE
    strength: float = DEFAULT_STRENGTH
    feather: float = DEFAULT_FEATHER
    transfer: DetailTransfer = "bands"
    ratio_photo: str | None = None
    ratio_photo_path: Path | None = None
    ratio_photo_landmarks_path: Path | None = None
    ratio_neutral: str | None = None
    ratio_neutral_path: Path | None = None
    ratio_neutral_landmarks_path: Path | None = None

    def to_table(self) -> dict[str, Any]:
        table: dict[str, Any] = {}
        if self.photo is not None:
            table["photo"] = self.photo
        if self.landmarks is not None:
            table["landmarks"] = self.landmarks
        if self.transfer != "bands":
            table["transfer"] = self.transfer
        if self.ratio_photo is not None:
            table["ratio_photo"] = self.ratio_photo
        if self.ratio_neutral is not None:
            table["ratio_neutral"] = self.ratio_neutral
        table["levels"] = self.levels
        if self.first_level:
            table["first_level"] = self.first_level
        table["mode"] = self.mode
        table["strength"] = self.strength
        table["feather"] = self.feather
        table["region"] = [r.to_table() for r in self.regions]
        return table


# --------------------------------------------------------------------------- presets


@dataclass(frozen=True)
class Preset:
    """An expression in the canonical face frame (see the module docstring for the file).

    Attributes
    ----------
    name, description : identify it (the description is one line)
    vectors : the vectors as written (``mirror`` not yet expanded)
    detail : the ``[detail]`` table, or None
    path : the file it was read from, or None
    check : the ``[check]`` table's requirements (:func:`elasticgl.face.measures.parse_check`)
    units : the FACS action unit codes it is written as (``units = [...]``, docs/aus.md)
    unit_vectors : how many of the first ``vectors`` are the units' (the rest its own)
    creases : the preset's crease strength (``creases = S``, default 1): multiplies
        ``--creases`` (docs/method.md E7)
    mouth : the ``[mouth]`` table (docs/mouth.md), or None: the lips stay closed
    """

    name: str
    description: str
    vectors: tuple[PresetVector, ...] = ()
    detail: PresetDetail | None = None
    path: Path | None = None
    check: tuple[Requirement, ...] = ()
    units: tuple[str, ...] = ()
    unit_vectors: int = 0
    creases: float = 1.0
    mouth: PresetMouth | None = None

    @property
    def expanded_vectors(self) -> tuple[PresetVector, ...]:
        """Every vector with the mirrored twins made explicit, in placement order."""
        return tuple(v for vector in self.vectors for v in vector.expanded())

    def place(
        self,
        landmarks: np.ndarray,
        *,
        intensity: float = 1.0,
        detail_photo: str | os.PathLike[str] | None = None,
        detail_landmarks: np.ndarray | str | os.PathLike[str] | None = None,
        image_path: str | os.PathLike[str] | None = None,
        use_detail: bool = True,
        pose: bool = True,
        mouth: bool = False,
        detail_mode: DetailTransfer | None = None,
    ) -> PlacedExpression:
        """Place the preset on a face.

        Parameters
        ----------
        landmarks
            (68, 2) landmarks of the target face, pixels.
        intensity
            Scales every ``d0`` and the detail strength (docs/method.md E6); 0 is the identity.
            Kept for the API: the vectors are placed at 1 and scaled by the expression
            builder's helpers (:func:`~elasticgl.core.controls.scale_controls`,
            :func:`~elasticgl.core.controls.scale_strength`), as
            :func:`elasticgl.expression.build_expression` does.
        detail_photo
            A detail source photo replacing the preset's own ``photo`` (the CLI's
            ``--detail``); its landmarks are ``detail_landmarks`` (an array or a file),
            else bundled (a bundled face) or detected.
        image_path
            The target image's file, if known: when the detail photo is that same file
            (or has the same landmarks) the detail is skipped, with a note.
        use_detail
            False: no detail at all (the CLI's ``--no-detail``).
        detail_mode
            ``--detail-mode``: ``"bands"`` or ``"ratio"`` (docs/method.md E8); None: the
            ``[detail]`` table's own ``transfer``.
        pose
            Foreshorten the far half's vectors on a turned face (see the module docstring);
            False places them as on a frontal face.
        mouth
            True: a preset with a ``[mouth]`` table opens the mouth (its vectors' sides,
            its ``open_only`` vectors and its jaw drop, for a two-sided render,
            docs/mouth.md); False (the default, ``--mouth closed``): its closed variant,
            the one-sided warp of the vectors that are not ``open_only``.

        The placement itself is :func:`elasticgl.face.placement.place_preset` (pure
        geometry) and :meth:`place_detail`.

        Returns
        -------
        PlacedExpression
            Its notes say when the face is turned by more than 30 degrees or does not
            start neutral (smiling, mouth open, brows raised).
        """
        from elasticgl.core.controls import scale_controls, scale_strength

        s = check_intensity(intensity)
        placed = place_preset(self, landmarks, pose=pose, mouth=mouth)
        if s != 1.0:
            try:
                controls = scale_controls(placed.controls, s)
                placed = replace(
                    placed, controls=controls, jaw=placed.jaw * s, close=placed.close * s
                )
            except ValueError:
                pts = np.asarray(landmarks, dtype=np.float64)
                raise placement_error(self, pts, placed.frame, s) from None
        if not use_detail:
            return placed
        placed = self.place_detail(
            placed,
            landmarks,
            detail_photo=detail_photo,
            detail_landmarks=detail_landmarks,
            image_path=image_path,
            detail_mode=detail_mode,
        )
        if s != 1.0 and placed.detail is not None:
            detail = placed.detail.with_strength(scale_strength(placed.detail.strength, s))
            placed = replace(placed, detail=detail)
        return placed

    def place_detail(
        self,
        placed: PlacedExpression,
        landmarks: np.ndarray,
        *,
        detail_photo: str | os.PathLike[str] | None = None,
        detail_landmarks: np.ndarray | str | os.PathLike[str] | None = None,
        image_path: str | os.PathLike[str] | None = None,
        detail_mode: DetailTransfer | None = None,
    ) -> PlacedExpression:
        """``placed`` (this preset on the face ``landmarks``, its controls at the intensity
        they render at) with the preset's detail at its own strength, or a note saying why
        none (:func:`elasticgl.face.placement.place_preset_detail`); the photo and its
        landmarks are read by :func:`elasticgl.face.preset_sources.read_detail_source`.
        ``detail_photo``, ``detail_landmarks``, ``image_path`` and ``detail_mode`` are as
        in :meth:`place`."""
        from elasticgl.face.preset_sources import read_detail_source

        def load(spec: PresetDetail, notes: list[str]) -> DetailSource | None:
            return read_detail_source(
                spec,
                detail_photo=detail_photo,
                detail_landmarks=detail_landmarks,
                image_path=image_path,
                notes=notes,
                detail_mode=detail_mode,
                name=self.name,
            )

        return place_preset_detail(
            self, placed, landmarks, load, detail_photo_given=detail_photo is not None
        )

    @classmethod
    def from_pixel_controls(
        cls,
        controls: Sequence[ControlVector],
        landmarks: np.ndarray,
        *,
        name: str,
        description: str,
        detail: PresetDetail | None = None,
    ) -> Preset:
        """A preset from pixel-space vectors on a face (the inverse of :meth:`place`).

        Each vector is anchored to its nearest landmark; its offset, sigma, sigma_q and d0
        are converted to IOD and its angle to the canonical frame by the inverse of the
        face's :func:`~elasticgl.face.frame.canonical_to_image`. Placing the result on the
        same landmarks gives the same vectors back (to rounding). No ``mirror`` pairs are
        made: every vector is written out.
        """
        pts = np.asarray(landmarks, dtype=np.float64)
        if pts.shape != (N_LANDMARKS, 2) or not np.all(np.isfinite(pts)):
            raise UserError(
                f"landmarks must be a finite ({N_LANDMARKS}, 2) array, got shape {pts.shape}"
            )
        _check_text(name, "name")
        _check_text(description, "description")
        frame = canonical_to_image(pts)
        inverse = frame.inverse()
        vectors = []
        for c in controls:
            p = np.array([c.x, c.y])
            k = int(np.argmin(np.hypot(*(pts - p).T)))
            ox, oy = inverse.apply_vectors(p - pts[k])
            sigma_q = None if c.sigma_q == c.sigma else float(c.sigma_q) / frame.s
            vectors.append(
                PresetVector(
                    anchor=Anchor.of(k),
                    sigma=c.sigma / frame.s,
                    d0=c.d0 / frame.s,
                    offset=(float(ox), float(oy)),
                    angle=_wrap_degrees(c.theta + math.degrees(frame.angle)),
                    sigma_q=sigma_q,
                )
            )
        return cls(name=name, description=description, vectors=tuple(vectors), detail=detail)

    def with_pixel_controls(
        self,
        controls: Sequence[ControlVector],
        landmarks: np.ndarray,
        *,
        tolerance: float = 1e-6,
        mouth: bool = False,
    ) -> Preset:
        """This preset edited so that it places ``controls`` on the face ``landmarks``.

        ``controls`` are pixel-space vectors at intensity 1 that started as this preset's
        :meth:`place` on ``landmarks`` and were then edited (moved, turned, resized, added,
        deleted; the order of the survivors kept). Every control that still equals a placed
        one (to ``tolerance`` pixels and degrees) keeps its vector's own form: anchor mix,
        offsets, ``toward``, ``goal``, ``mirror`` and label, so the preset transfers to
        other faces as before. A mirrored pair whose two twins are both unedited stays one
        ``mirror = true`` vector; when only one twin is left unedited the pair is split and
        that twin is written as a plain vector in its own form (the twin's mirrored
        anchors and offsets). Edited and added controls are re-anchored to their nearest
        landmark as :meth:`from_pixel_controls` does. Unedited controls give back this
        preset's vectors exactly; name, description, detail and mouth are kept, and the
        ``open_only`` vectors (which a closed placement leaves out) go last, unchanged.
        ``mouth=True``: ``controls`` started as the open placement (``place(mouth=True)``,
        every vector, the sides' too), so nothing is appended.
        """
        pts = np.asarray(landmarks, dtype=np.float64)
        placed = self.place(pts, use_detail=False, mouth=mouth)
        unused = list(range(len(placed.controls)))
        origin: list[tuple[int, int] | None] = []
        for c in controls:
            match = next(
                (j for j in unused if _same_control(c, placed.controls[j], tolerance)), None
            )
            if match is None:
                origin.append(None)
            else:
                unused.remove(match)
                origin.append(placed.sources[match])
        edited = [c for c, o in zip(controls, origin, strict=True) if o is None]
        anchored = iter(
            Preset.from_pixel_controls(
                edited, pts, name=self.name, description=self.description
            ).vectors
        )
        kept = {o for o in origin if o is not None}
        vectors: list[PresetVector] = []
        for o in origin:
            if o is None:
                vector = next(anchored)
                if self.mouth is not None and not self.mouth.close_only:
                    # an edited vector moves both lips, as drawn
                    vector = replace(vector, side="both")
                vectors.append(vector)
                continue
            k, twin = o
            vector = self.vectors[k]
            if not vector.mirror:
                vectors.append(vector)
            elif (k, 0) in kept and (k, 1) in kept:
                if twin == 0:  # the pair, once, where it was
                    vectors.append(vector)
            else:
                vectors.append(replace(vector, mirror=False) if twin == 0 else vector.mirrored())
        if not (mouth and self.mouth is not None):
            # the open_only vectors are not in a closed placement: kept, at the end
            vectors.extend(v for v in self.vectors if v.open_only)
        # an edited preset is written vector by vector (its units no longer describe it)
        return replace(self, vectors=tuple(vectors), path=None, units=(), unit_vectors=0)

    def to_table(self) -> dict[str, Any]:
        """The whole preset as a TOML-ready dict (see :func:`save_preset`)."""
        data: dict[str, Any] = {
            "version": PRESET_VERSION,
            "name": self.name,
            "description": self.description,
        }
        own = self.vectors
        if self.units:
            data["units"] = list(self.units)
            own = own[self.unit_vectors :]
        if own:
            data["vector"] = [v.to_table() for v in own]
        if self.detail is not None:
            data["detail"] = self.detail.to_table()
        if self.check:
            data["check"] = check_to_table(self.check)
        if self.creases != 1.0:
            data["creases"] = self.creases
        if self.mouth is not None:
            data["mouth"] = self.mouth.to_table()
        return data


def _same_control(a: ControlVector, b: ControlVector, tolerance: float) -> bool:
    """Whether two pixel-space vectors agree to ``tolerance`` pixels (and degrees)."""
    if a == b:
        return True
    numbers = [
        (a.x, b.x),
        (a.y, b.y),
        (a.sigma, b.sigma),
        (a.sigma_q, b.sigma_q),
        (a.d0, b.d0),
    ]
    if any(abs(float(u) - float(v)) > tolerance for u, v in numbers):
        return False
    return abs(math.remainder(a.theta - b.theta, 360.0)) <= tolerance


def _check_text(value: Any, key: str, *, where: str | None = None) -> str:
    prefix = f"{where}: " if where else ""
    if not isinstance(value, str) or not value.strip():
        raise UserError(f"{prefix}'{key}' must be a non-empty string, got {value!r}")
    if "\n" in value or "\r" in value:
        raise UserError(f"{prefix}'{key}' must be one line")
    return value
