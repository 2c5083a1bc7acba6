"""A scene's mouth (docs/mouth.md, "Scenes"): which face and which side of its mouth seam
each pixel vector moves.

A scene's vectors are in pixels and name no landmark, so a vector belongs to the face
whose mouth centre (the midpoint of corners 48 and 54) is nearest its control point, and
a vector that names no ``side`` takes one from where its point lies on that face, as a
preset vector's side follows its anchors (:func:`elasticgl.face.mouth_spec.default_side`):

* ``"upper"`` over the mouth's width (``|t| < 1`` along the chord) between the nose's
  base (landmark 33) and the upper inner lip (:data:`ON_SEAM` above it): the upper lip;
* ``"lower"`` inside the jaw line from cheek to cheek (landmarks 3-13) and below the lower
  inner lip (beyond the corners: below where the smooth split has turned wholly to the
  lower side, ``o > o_0 + w``): the lower lip, the chin and the jaw;
* ``"both"`` anywhere else (within :data:`ON_SEAM` of a seam, as the corners are, the
  cheeks, everything above).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from elasticgl.core.controls import ControlVector
from elasticgl.core.grid import inside_polygon
from elasticgl.core.mouth import MouthSeam, seam_from_landmarks
from elasticgl.face.placement import PlacedExpression

__all__ = ["ON_SEAM", "nearest_faces", "position_side", "scene_placements", "vector_sides"]

#: a vector within this many IOD of an inner-lip seam (the corners) moves both sides
ON_SEAM = 0.03


def nearest_faces(controls: Sequence[ControlVector], faces: Sequence[np.ndarray]) -> np.ndarray:
    """int (N,): the face (index into ``faces``, each (68, 2)) whose mouth centre is
    nearest each vector's control point."""
    centres = np.array([(np.asarray(f)[48] + np.asarray(f)[54]) / 2.0 for f in faces])
    points = np.array([(c.x, c.y) for c in controls], dtype=np.float64).reshape(-1, 2)
    dist = np.linalg.norm(points[:, None, :] - centres[None, :, :], axis=2)
    nearest: np.ndarray = np.argmin(dist, axis=1)
    return nearest


def position_side(point: tuple[float, float], face: np.ndarray, seam: MouthSeam) -> str:
    """The side a vector at ``point`` (pixels) moves on ``face`` (68, 2) with its ``seam``
    (module docstring)."""
    pts = np.asarray(face, dtype=np.float64)
    p = np.array([point], dtype=np.float64)
    t, o = seam.frame(p)
    t0, o0 = float(t[0]), float(o[0])
    nose = float(seam.frame(pts[[33]])[1][0])
    within = abs(t0) < 1.0
    clamped = np.array([min(max(t0, -1.0), 1.0)])
    near = ON_SEAM * seam.iod
    if within and nose <= o0 < float(seam.seam("upper", clamped)[0][0]) - near:
        return "upper"
    split = seam.split_offset + seam.split_width  # beyond it the split is wholly lower
    below = o0 > float(seam.seam("lower", clamped)[0][0]) + near if within else o0 > split
    if below and bool(inside_polygon(p[0], pts[3:14])):
        return "lower"
    return "both"


def vector_sides(
    controls: Sequence[ControlVector],
    sides: Sequence[str | None],
    faces: Sequence[np.ndarray],
) -> tuple[tuple[int, ...], tuple[str, ...]]:
    """Each vector's face (its nearest, :func:`nearest_faces`) and side: its own ``side``
    where it names one (``sides`` one per vector or empty), else from its position
    (:func:`position_side`)."""
    from elasticgl.face.frame import interocular_distance

    if not controls or not faces:
        return (), ()
    owner = nearest_faces(controls, faces)
    seams = [
        seam_from_landmarks(np.asarray(f, dtype=np.float64), interocular_distance(f)) for f in faces
    ]
    named = list(sides) + [None] * (len(controls) - len(sides))
    out = []
    for c, k, side in zip(controls, owner, named, strict=True):
        out.append(side if side is not None else position_side((c.x, c.y), faces[k], seams[k]))
    return tuple(int(k) for k in owner), tuple(out)


def scene_placements(
    controls: Sequence[ControlVector],
    sides: Sequence[str | None],
    faces: Sequence[np.ndarray],
    jaw: float,
) -> list[PlacedExpression]:
    """A scene's vectors as one placement per face (:func:`vector_sides`): each face's own
    vectors with their sides, and a jaw drop of ``jaw`` IOD (the face's own) where the face
    has any vector."""
    from elasticgl.face.frame import interocular_distance

    owner, named = vector_sides(controls, sides, faces)
    placed = []
    for k, points in enumerate(faces):
        mine = [i for i, face in enumerate(owner) if face == k]
        placed.append(
            PlacedExpression(
                tuple(controls[i] for i in mine),
                sides=tuple(named[i] for i in mine),
                jaw=jaw * interocular_distance(points) if mine else 0.0,
            )
        )
    return placed
