"""Every face's mouth opened (docs/mouth.md, "Several faces"): the expression builder's
mouth step for presets and scenes alike, on the faces' placements."""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from elasticgl.core.controls import ControlVector
from elasticgl.core.mouth import MouthLayer
from elasticgl.errors import UserError
from elasticgl.face.placement import PlacedExpression

__all__ = [
    "MOUTH_MAX_YAW_DEGREES",
    "face_layer",
    "mouth_mode",
    "named_source",
    "open_mouths",
    "too_turned_to_open",
]


def mouth_mode(value: str) -> str:
    """``auto``, ``closed``, ``procedural``, ``donor:NAME``, or ``photo`` for a path."""
    from elasticgl.face.mouth_spec import check_mouth_mode

    value = check_mouth_mode(value, where="--mouth")
    if value in ("auto", "closed", "procedural") or value.startswith("donor:"):
        return value
    return "photo"


def open_mouths(
    placed: Sequence[PlacedExpression],
    faces: Sequence[np.ndarray],
    *,
    mouth: str,
    mouth_landmarks: np.ndarray | str | os.PathLike[str] | None,
    named: str | None,
    base: Path | None,
    reclose: Callable[[int], PlacedExpression],
) -> tuple[
    list[PlacedExpression],
    tuple[ControlVector, ...],
    tuple[tuple[MouthLayer, ...], tuple[tuple[int, str], ...]],
]:
    """Open every face's mouth that can (:func:`elasticgl.core.mouths.separate`): the
    faces' placements (a face left closed as ``reclose(k)`` gives it: its closed variant),
    the controls that move both sides of every face, and ``(layers, closed)``: the opened
    faces' layers, largest first, and each face left closed with the reason. ``mouth`` is
    ``--mouth`` (``mouth_landmarks`` its photo's points); ``named`` is the interior's source
    a preset's or scene's ``[mouth]`` table names (relative paths from ``base``)."""
    from elasticgl.core.mouths import separate

    turned = {
        k: why
        for k, one in enumerate(placed)
        if one.opens and mouth == "auto" and (why := too_turned_to_open(faces[k])) is not None
    }
    geometry = [
        face_layer(one, faces[k], k, mouth, mouth_landmarks, named=named, base=base)
        if one.opens and k not in turned
        else (tuple(one.controls), None)
        for k, one in enumerate(placed)
    ]
    kept, crowded = separate([layer for _, layer in geometry])
    closed = tuple(sorted((*crowded, *turned.items())))
    out = list(placed)
    for k, _ in closed:
        out[k] = reclose(k)
    controls: list[ControlVector] = []
    layers: list[MouthLayer] = []
    for k, one in enumerate(out):
        both, layer = geometry[k]
        if k in kept and layer is not None:
            controls.extend(both)
            layers.append(layer)
        else:
            controls.extend(one.controls)
    return out, tuple(controls), (tuple(layers), closed)


#: Beyond this estimated yaw (degrees) ``--mouth auto`` keeps a face's mouth closed: the
#: detector's lip contour of a face turned this far is often off the lips (on the 35-degree
#: development face it lay on the cheek), and an opening drawn there tears the cheek. An
#: explicit ``--mouth`` (a photo, a donor, procedural) still opens it.
MOUTH_MAX_YAW_DEGREES = 30.0


def too_turned_to_open(points: np.ndarray) -> str | None:
    """Why ``--mouth auto`` keeps this face's mouth closed (its turn), or None."""
    from elasticgl.face.measures import estimate_pose

    yaw = estimate_pose(points).yaw
    if abs(yaw) <= MOUTH_MAX_YAW_DEGREES:
        return None
    return (
        f"the face is turned {abs(yaw):.0f} degrees (more than {MOUTH_MAX_YAW_DEGREES:g}), where"
        " the landmarks' lips are not reliable; --mouth procedural or donor:NAME opens it"
    )


def face_layer(
    placed: PlacedExpression,
    points: np.ndarray,
    face: int,
    mouth: str,
    mouth_landmarks: np.ndarray | str | os.PathLike[str] | None,
    *,
    named: str | None,
    base: Path | None,
) -> tuple[tuple[ControlVector, ...], MouthLayer | None]:
    """The controls that move both sides and the layer that opens face ``face``'s mouth
    (its landmarks ``points``); with ``--mouth auto`` the ``[mouth]`` table's ``named``
    source (a path relative to ``base``) counts. A photo is of face 0's person: the other
    faces take ``auto``."""
    from elasticgl.face.mouth import mouth_geometry, read_mouth_photo

    value, landmarks = mouth, mouth_landmarks
    if value == "auto" and named is not None:
        value, landmarks = named, None
        if mouth_mode(named) == "photo" and base is not None:
            value = str(base / named)
    mode = mouth_mode(value)
    photo = None
    if mode == "photo" and face > 0:
        mode = "auto"
    elif mode == "photo":
        photo = read_mouth_photo(value, landmarks)
    return mouth_geometry(
        points,
        tuple(placed.controls),
        placed.sides,
        placed.jaw,
        mode=mode,
        photo=photo,
        close=placed.close,
    )


def named_source(preset: str) -> tuple[str | None, Path | None]:
    """The interior source the ``[mouth]`` table of the preset ``preset`` (a name or a
    file) names, and the folder its relative paths start from, read from its file (a placed
    preset does not keep it); (None, None) without one, or for what is no preset file."""
    from elasticgl.face.presets import load_preset

    try:
        loaded = load_preset(preset)
    except UserError:
        return None, None
    if loaded.mouth is None or loaded.mouth.source is None:
        return None, None
    return loaded.mouth.source, None if loaded.path is None else Path(loaded.path).parent
