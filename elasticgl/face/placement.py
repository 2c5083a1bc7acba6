"""Placing a preset on a face: pure geometry (docs/method.md E3, E6, 4.7, 4.8).

A preset's vectors (:mod:`elasticgl.face.preset_model`) go onto a face's 68 landmarks
through the similarity :func:`elasticgl.face.frame.canonical_to_image` fitted to it, with
the pose's foreshortening; its detail regions go onto the landmarks after the global warp.
Nothing here reads a file or runs a detector: the detail photo and its landmarks come in
through a loader (:func:`elasticgl.face.preset_sources.read_detail_source` for
:meth:`~elasticgl.face.preset_model.Preset.place`). The file format and its semantics are
described in :mod:`elasticgl.face.preset_format`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from elasticgl.core.controls import SIGMA_RANGE, ControlVector, scale_controls, scale_strength
from elasticgl.core.detail import DetailTransfer
from elasticgl.core.grid import DetailMode
from elasticgl.errors import UserError
from elasticgl.face.mouth_spec import default_side
from elasticgl.face.frame import FIT_WEIGHTS, Similarity, canonical_to_image
from elasticgl.face.landmarks import N_LANDMARKS
from elasticgl.face.measures import (
    YAW_WARN_DEGREES,
    Pose,
    estimate_pose,
    expression_state,
)

if TYPE_CHECKING:
    from elasticgl.face.preset_model import Preset, PresetDetail, PresetVector
    from elasticgl.face.preset_sources import DetailSource

#: ``load_detail(spec, notes)``: the detail photo and its landmarks, or None (with a note).
DetailLoader = Callable[["PresetDetail", list[str]], "DetailSource | None"]

#: Landmarks whose pairs align a detail photo to the target: those the canonical fit uses
#: (eyes, nose, brows, upper jaw), which expressions move little.
ALIGN_INDICES: tuple[int, ...] = tuple(int(i) for i in np.nonzero(FIT_WEIGHTS > 0)[0])


def _wrap_degrees(angle: float) -> float:
    """An angle in (-180, 180]."""
    wrapped = math.remainder(angle, 360.0)
    return 180.0 if wrapped == -180.0 else wrapped + 0.0


def place_vector(
    vector: PresetVector,
    points: np.ndarray,
    frame: Similarity,
    *,
    pose: Pose | None = None,
) -> ControlVector:
    """``vector`` (not its twin) in pixels on a face with landmarks ``points``, at
    intensity 1 (the builder scales it: :func:`elasticgl.core.controls.scale_controls`).

    ``frame`` is the face's :func:`~elasticgl.face.frame.canonical_to_image`; ``pose``
    (:func:`~elasticgl.face.measures.estimate_pose`) foreshortens the horizontal lengths
    on a turned face's sides (None: none).
    """
    from elasticgl.face.frame import CANONICAL_SHAPE

    stretch = np.eye(2)
    if pose is not None:
        x = float((vector.anchor.position(CANONICAL_SHAPE) + np.array(vector.offset))[0])
        r = pose.scale_at(x)
        if r != 1.0:
            c, d = math.cos(frame.angle), math.sin(frame.angle)
            rot = np.array([[c, -d], [d, c]])
            stretch = rot @ np.diag([r, 1.0]) @ rot.T
    anchor = vector.anchor.position(points)
    p1 = anchor + stretch @ frame.apply_vectors(np.array(vector.offset))
    goal = None
    if vector.goal is not None:
        goal = vector.goal.position(points) + frame.apply_vectors(np.array(vector.goal_offset))
    if vector.angle is not None:
        angle = _wrap_degrees(vector.angle - math.degrees(frame.angle))
    else:
        if vector.toward is not None:
            p2 = vector.toward.position(points) + frame.apply_vectors(
                np.array(vector.toward_offset)
            )
            what = "'toward' point"
        else:
            assert goal is not None
            p2, what = goal, "'goal'"
        dx, dy = p2 - p1
        if math.hypot(dx, dy) <= 1e-9 * max(1.0, frame.s):
            if vector.toward is None:  # the goal is reached already: no motion
                dx, dy = 1.0, 0.0
            else:
                raise UserError(
                    f"vector {vector.label or vector.anchor.to_toml()!r}: its {what} "
                    "coincides with its anchor on this face, so it has no direction"
                )
        angle = math.degrees(math.atan2(-dy, dx))
    gain = gain_q = 1.0
    if stretch[0, 1] != 0.0 or stretch[0, 0] != 1.0 or stretch[1, 1] != 1.0:
        # an angle is a canonical direction: foreshorten it; a 'toward' or 'goal'
        # direction comes from this face's landmarks, already foreshortened
        theta = math.radians(angle)
        if vector.angle is not None:
            u = stretch @ np.array([math.cos(theta), -math.sin(theta)])
            angle = math.degrees(math.atan2(-u[1], u[0]))
            theta = math.radians(angle)
        # lengths along and across the (foreshortened) direction shrink as the
        # stretch shrinks those directions: 1 / |stretch^-1 u|
        inverse = np.linalg.inv(stretch)
        u = np.array([math.cos(theta), -math.sin(theta)])
        q = np.array([math.sin(theta), math.cos(theta)])
        gain = 1.0 / float(math.hypot(*(inverse @ u)))
        gain_q = 1.0 / float(math.hypot(*(inverse @ q)))
    if goal is None:
        assert vector.d0 is not None
        d0 = vector.d0 * frame.s * gain
    else:
        theta = math.radians(angle)
        along = float((goal - p1) @ np.array([math.cos(theta), -math.sin(theta)]))
        d0 = vector.reach * max(0.0, along)
        if vector.max_d0 is not None:
            d0 = min(d0, vector.max_d0 * frame.s * gain)
    return ControlVector(
        float(p1[0]),
        float(p1[1]),
        vector.sigma * frame.s * gain,
        d0,
        angle=angle,
        sigma_q=None if vector.sigma_q is None else vector.sigma_q * frame.s * gain_q,
    )


# --------------------------------------------------------------------------- placed


@dataclass(frozen=True)
class PlacedExpression:
    """A preset placed on one face: pixel-space vectors and the aligned detail spec.

    Attributes
    ----------
    controls : the control vectors in pixels (twins included)
    detail : an :class:`elasticgl.face.detail.DetailSpec`, or None (no detail)
    frame : the face's canonical-to-image similarity (``frame.s`` is about its IOD, px)
    notes : one-line remarks on what was skipped and why (the CLI prints them)
    name : the preset's name (combined expressions join the names with '+')
    sources : where each control came from, one ``(vector, twin)`` per control: the index
        in the preset's ``vectors`` and 0 for the vector itself, 1 for its mirrored twin;
        empty when not known (combined expressions)
    sides : which side of the mouth seam each control moves, one per control, when the
        expression opens the mouth (docs/mouth.md); empty: every control moves both
    jaw : the jaw drop in pixels (0: none)
    creases : each control's crease strength (its vector's ``creases = S``), one per
        control; empty: every one 1 (:mod:`elasticgl.face.crease_vectors`)
    close : how much of the face's own opening (its parted lips) the lower lip closes,
        a fraction (0: none; docs/mouth.md); intensity scales it as it scales the jaw
    """

    controls: tuple[ControlVector, ...]
    detail: Any = None
    frame: Similarity = field(default_factory=Similarity.identity)
    notes: tuple[str, ...] = ()
    name: str = ""
    sources: tuple[tuple[int, int], ...] = ()
    sides: tuple[str, ...] = ()
    jaw: float = 0.0
    creases: tuple[float, ...] = ()
    close: float = 0.0

    @property
    def opens(self) -> bool:
        """Whether the expression may need a two-sided render: some control on one side, a
        jaw drop, or lips that close over an open start."""
        return self.jaw > 0 or self.close > 0 or any(s != "both" for s in self.sides)

    def scaled(self, intensity: float) -> PlacedExpression:
        """A copy with every d0, the jaw drop and the detail strength multiplied by
        ``intensity`` (E6)."""
        s = check_intensity(intensity)
        detail = self.detail
        if detail is not None:
            detail = detail.with_strength(scale_strength(detail.strength, s))
        return replace(
            self,
            controls=scale_controls(self.controls, s),
            detail=detail,
            jaw=self.jaw * s,
            close=self.close * s,
        )


def check_intensity(value: float) -> float:
    """``value`` as a float, or a one-line :class:`UserError` unless finite and >= 0."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise UserError(f"intensity must be a number, got {value!r}") from None
    if not (math.isfinite(number) and number >= 0):
        raise UserError(f"intensity must be a finite number >= 0, got {value!r}")
    return number


def combine(
    placed_list: Sequence[PlacedExpression], weights: Sequence[float] | None = None
) -> PlacedExpression:
    """The weighted union of placed expressions (docs/method.md 4.8: displacement is a sum).

    Every vector of ``placed_list[k]`` is kept with its ``d0`` times ``weights[k]``
    (default: all 1). The detail pass takes one photo, so the detail of the combination
    is that of the component with the largest ``weight * strength``, its strength
    multiplied by its weight (a note says when others were dropped). All components must
    be placed on the same face.
    """
    placed_list = list(placed_list)
    if weights is None:
        weights = [1.0] * len(placed_list)
    weights = [check_intensity(w) for w in weights]
    if len(weights) != len(placed_list):
        raise ValueError(f"{len(placed_list)} expressions but {len(weights)} weights")
    if not placed_list:
        return PlacedExpression(())
    controls: list[ControlVector] = []
    sides: list[str] = []
    creases: list[float] = []
    jaw = 0.0
    close = 0.0
    notes: list[str] = []
    best: tuple[float, int] | None = None
    with_detail = 0
    for k, (p, w) in enumerate(zip(placed_list, weights, strict=True)):
        controls.extend(scale_controls(p.controls, w))
        sides.extend(p.sides or ("both",) * len(p.controls))
        creases.extend(p.creases or (1.0,) * len(p.controls))
        jaw += w * p.jaw
        close += w * p.close
        notes.extend(n for n in p.notes if n not in notes)
        if p.detail is not None:
            with_detail += 1
            score = w * p.detail.strength
            if best is None or score > best[0]:
                best = (score, k)
    detail = None
    if best is not None and best[0] > 0:
        k = best[1]
        src = placed_list[k].detail
        detail = src.with_strength(scale_strength(src.strength, weights[k]))
        if with_detail > 1:
            notes.append(
                f"detail from {placed_list[k].name or 'one expression'} only: the detail "
                "pass takes one photo"
            )
    return PlacedExpression(
        tuple(controls),
        detail,
        placed_list[0].frame,
        tuple(notes),
        "+".join(p.name for p in placed_list if p.name),
        sides=tuple(sides) if any(s != "both" for s in sides) else (),
        jaw=jaw,
        creases=tuple(creases) if any(c != 1.0 for c in creases) else (),
        close=close,
    )


def warped_landmarks(points: np.ndarray, controls: Sequence[ControlVector]) -> np.ndarray:
    """Where the global warp takes each landmark: ``T(y) = y + d(y)`` (docs/method.md section 2)."""
    from elasticgl.core.reference import displacement

    pts = np.asarray(points, dtype=np.float64)
    if not controls:
        return pts.copy()
    return pts + displacement(pts, controls)


def _landmarks(landmarks: np.ndarray) -> np.ndarray:
    pts = np.asarray(landmarks, dtype=np.float64)
    if pts.shape != (N_LANDMARKS, 2) or not np.all(np.isfinite(pts)):
        raise UserError(
            f"landmarks must be a finite ({N_LANDMARKS}, 2) array, got shape {pts.shape}"
        )
    return pts


def place_preset(
    preset: Preset, landmarks: np.ndarray, *, pose: bool = True, mouth: bool = False
) -> PlacedExpression:
    """Place ``preset``'s vectors on a face with ``landmarks`` ((68, 2), pixels) at
    intensity 1: pure geometry, no detail (:func:`place_preset_detail` adds it).

    ``pose`` foreshortens a turned face's far half; ``mouth`` opens the mouth of a preset
    with a ``[mouth]`` table (its vectors' sides, its ``open_only`` vectors and its jaw
    drop at intensity 1, docs/mouth.md). The intensity is applied once, by the expression
    builder (:func:`elasticgl.core.controls.scale_controls`, the jaw drop with it).
    See :meth:`elasticgl.face.preset_model.Preset.place`.
    """
    pts = _landmarks(landmarks)
    frame = canonical_to_image(pts)
    face_pose = estimate_pose(pts)
    opening = preset.mouth is not None and mouth
    vectors = preset.expanded_vectors
    keep = [opening or not v.open_only for v in vectors]
    try:
        controls = tuple(
            place_vector(v, pts, frame, pose=face_pose if pose else None)
            for v, kept in zip(vectors, keep, strict=True)
            if kept
        )
    except ValueError:
        raise placement_error(preset, pts, frame, 1.0) from None
    every = ((k, twin) for k, v in enumerate(preset.vectors) for twin in range(1 + v.mirror))
    sources = tuple(source for source, kept in zip(every, keep, strict=True) if kept)
    notes: list[str] = []
    if preset.vectors:
        if abs(face_pose.yaw) > YAW_WARN_DEGREES:
            side = "right" if face_pose.yaw > 0 else "left"
            notes.append(
                f"the face is turned about {abs(face_pose.yaw):.0f} degrees (its {side} "
                f"half toward the camera), more than {YAW_WARN_DEGREES:.0f}: the far "
                "half's pushes are foreshortened, but the expression may read less well"
            )
        state = expression_state(pts)
        if state:
            notes.append(
                f"the face does not start neutral ({', '.join(state)}); this preset is "
                "made for a neutral face (its goal vectors move toward its shape)"
            )
    sides: tuple[str, ...] = ()
    jaw = close = 0.0
    if opening:
        assert preset.mouth is not None
        if not preset.mouth.close_only:  # a closed-lip expression's vectors move both sides
            sides = tuple(
                v.side or default_side(v.anchor.indices)
                for v, kept in zip(vectors, keep, strict=True)
                if kept
            )
        jaw = preset.mouth.jaw * frame.s
        close = preset.mouth.close
        if preset.mouth.gap > 0:
            from elasticgl.face.mouth_shape import jaw_for_gap

            jaw = jaw_for_gap(pts, controls, sides, jaw, preset.mouth.gap, close=close)
    creases = tuple(v.creases for v, kept in zip(vectors, keep, strict=True) if kept)
    return PlacedExpression(
        controls,
        None,
        frame,
        tuple(notes),
        preset.name,
        sources,
        sides=sides,
        jaw=jaw,
        creases=creases if any(c != 1.0 for c in creases) else (),
        close=close,
    )


def place_preset_detail(
    preset: Preset,
    placed: PlacedExpression,
    landmarks: np.ndarray,
    load_detail: DetailLoader,
    *,
    detail_photo_given: bool = False,
) -> PlacedExpression:
    """``placed`` with ``preset``'s detail regions on the face as ``placed.controls`` (at
    the intensity they will render at) warp it, at the preset's own strength (intensity 1).

    ``load_detail(spec, notes)`` gives the detail photo and its landmarks (or None, with a
    note saying why; the file reading lives in :mod:`elasticgl.face.preset_sources`);
    ``detail_photo_given`` says the user named a photo (noted when the preset has no
    regions for it).
    """
    notes = list(placed.notes)
    detail = place_detail(
        preset,
        _landmarks(landmarks),
        placed.frame,
        placed.controls,
        load_detail,
        detail_photo_given,
        notes,
    )
    return replace(placed, detail=detail, notes=tuple(notes))


def placement_error(
    preset: Preset, pts: np.ndarray, frame: Similarity, intensity: float
) -> UserError:
    """Why a vector left :class:`ControlVector`'s ranges: a d0 over its bound at this
    intensity (naming the most it allows), or a face too small for the thinnest sigma."""
    try:
        strongest = max(place_vector(v, pts, frame).d0 for v in preset.expanded_vectors)
    except ValueError:
        return UserError(
            f"the face's eyes are {frame.s:.3g} px apart, too small for preset "
            f"{preset.name!r} (a sigma would fall under {SIGMA_RANGE[0]:g} px); are these "
            "the landmarks of this image?"
        )
    return UserError(
        f"intensity {intensity:g} is too strong for preset {preset.name!r} on this face: its "
        f"d0 would pass {SIGMA_RANGE[1]:g} px; at most {SIGMA_RANGE[1] / strongest:.4g}"
    )


def place_detail(
    preset: Preset,
    pts: np.ndarray,
    frame: Similarity,
    controls: tuple[ControlVector, ...],
    load_detail: DetailLoader,
    detail_photo_given: bool,
    notes: list[str],
) -> Any:
    """The preset's detail regions on the face as ``controls`` warp it, at the preset's
    strength, with the photo ``load_detail`` gives aligned to them (a
    :class:`~elasticgl.face.detail.DetailSpec`), or None with a note."""
    spec = preset.detail
    if spec is None:
        if detail_photo_given:
            notes.append(f"preset {preset.name!r} has no [detail] regions: detail photo ignored")
        return None
    source = load_detail(spec, notes)
    if source is None:
        return None
    photo, image, source_pts = source.path, source.image, source.points
    if source_pts.shape == pts.shape and np.allclose(
        source_pts, pts, atol=1e-6 * max(1.0, frame.s)
    ):
        notes.append(
            f"detail skipped: the detail photo {photo.name} has this face's landmarks, "
            "so it is the image itself"
        )
        return None
    moved = warped_landmarks(pts, controls)
    polygons = [
        [p.place(moved, frame) for p in region.points]
        for r in spec.regions
        for region in r.expanded()
    ]
    return _make_detail_spec(
        image=image,
        source_points=source_pts[list(ALIGN_INDICES)],
        target_points=moved[list(ALIGN_INDICES)],
        source_landmarks=source_pts,
        target_landmarks=moved,
        polygons=polygons,
        feather=spec.feather * frame.s,
        levels=spec.levels,
        first_level=spec.first_level,
        mode=spec.mode,
        strength=spec.strength,
        origin=f"{preset.path or preset.name}: [detail]",
        transfer=source.transfer,
        neutral=source.neutral,
        neutral_landmarks=source.neutral_points,
    )


def _make_detail_spec(
    *,
    image: np.ndarray,
    source_points: np.ndarray,
    target_points: np.ndarray,
    source_landmarks: np.ndarray | None = None,
    target_landmarks: np.ndarray | None = None,
    polygons: list[list[tuple[float, float]]],
    feather: float,
    levels: int,
    first_level: int,
    mode: DetailMode,
    strength: float,
    origin: str,
    transfer: DetailTransfer = "bands",
    neutral: np.ndarray | None = None,
    neutral_landmarks: np.ndarray | None = None,
) -> Any:
    """The :class:`elasticgl.face.detail.DetailSpec` for placed regions and alignment pairs.

    ``levels`` and ``first_level`` are at the source's scale; they are shifted here by
    ``round(log2(m))``, ``m`` the alignment's magnification (see the module docstring),
    and with the target's landmarks ``levels`` is capped so that no band coarser than
    :data:`elasticgl.face.detail.MAX_BAND_IOD` is blended (a fold, not a shade).
    ``transfer = "ratio"`` makes a ratio-image spec (docs/method.md E8) of ``image`` over
    its own ``neutral`` photo (with its ``neutral_landmarks``).
    """
    from elasticgl.face.detail import DetailSpec, Region
    from elasticgl.face.frame import fit_similarity

    magnification = fit_similarity(source_points, target_points).s
    shift = round(math.log2(magnification)) if magnification > 0 else 0
    first_level, levels = max(0, first_level + shift), max(1, levels + shift)
    if target_landmarks is not None:
        from elasticgl.face.detail import finest_levels_limit
        from elasticgl.face.frame import interocular_distance

        levels = min(levels, finest_levels_limit(interocular_distance(target_landmarks)))
    first_level = min(first_level, levels - 1)

    regions = []
    for k, polygon in enumerate(polygons):
        try:
            regions.append(Region(np.array(polygon), feather))
        except ValueError as exc:
            raise UserError(f"{origin} region #{k + 1} on this face: {exc}") from None
    return DetailSpec(
        image,
        source_points,
        target_points,
        tuple(regions),
        levels=levels,
        mode=mode,
        strength=strength,
        first_level=first_level,
        landmarks_source=source_landmarks,
        landmarks_target=target_landmarks,
        origin=origin,
        transfer=transfer,
        neutral=neutral,
        landmarks_neutral=neutral_landmarks,
    )
