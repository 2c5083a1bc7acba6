"""A scene document in the preview: its mouths opened on the photo's faces as ``render``
opens them (docs/mouth.md, "Scenes"), and its saving, each vector's ``side`` and the
``[mouth]`` table included.

No GL, no glfw, no ImGui (as :mod:`elasticgl.apps.preview.model`, which uses it).
"""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from elasticgl.core.controls import ControlVector, scale_controls
from elasticgl.errors import UserError

if TYPE_CHECKING:
    from elasticgl.apps.preview.model import PreviewModel
    from elasticgl.core.mouth import MouthLayer
    from elasticgl.io.scene import Scene

__all__ = ["SceneMouths", "save_scene_document"]


class SceneMouths:
    """The opened mouths of a scene with a ``[mouth]`` table, for the editor's vectors.

    :meth:`split` gives the vectors that move both sides and every opened face's layer
    (at intensity 1), by the expression builder, as ``render --controls`` builds them;
    it is built again only when the vectors or their sides change.

    Parameters
    ----------
    scene
        The parsed scene (its ``[mouth]`` table and its file, for a relative ``source``).
    faces
        The photo's faces' (68, 2) landmarks, largest first.
    mouth
        ``--mouth``: ``auto``, ``procedural`` or ``donor:NAME``.
    shape
        The image's shape.
    """

    def __init__(
        self, scene: Scene, faces: tuple[np.ndarray, ...], mouth: str, shape: tuple[int, ...]
    ) -> None:
        self.scene = scene
        self.faces = faces
        self.mouth = mouth
        self.shape = shape
        self._key: tuple[object, ...] | None = None
        self._split: tuple[tuple[ControlVector, ...], tuple[MouthLayer, ...]] = ((), ())
        #: the notes of the last build (faces left closed)
        self.notes: tuple[str, ...] = ()

    def split(
        self, controls: tuple[ControlVector, ...], sides: tuple[str | None, ...]
    ) -> tuple[tuple[ControlVector, ...], tuple[MouthLayer, ...]]:
        """(the vectors that move both sides, the opened faces' layers); no layer: the
        lips stay closed and the vectors are ``controls`` as they are."""
        key = (controls, sides)
        if key != self._key:
            from elasticgl.expression import ExpressionRequest, build_expression

            scene = replace(self.scene, controls=controls, sides=sides)
            built = build_expression(
                ExpressionRequest(
                    scene=scene,
                    scene_controls=controls,
                    faces=self.faces,
                    use_detail=False,
                    mouth=self.mouth,
                    protect_face=False,
                ),
                shape=self.shape,
            )
            self._key = key
            self._split = (built.controls, built.mouths) if built.mouths else (controls, ())
            self.notes = tuple(text for level, text in built.messages if level == "note")
        return self._split


def scene_mouths(model: PreviewModel, scene: Scene) -> SceneMouths | None:
    """The mouths of ``scene`` on the model's photo: None without a ``[mouth]`` table, with
    ``--mouth closed`` or when no face is found (then a note says so). Its faces are the
    given landmarks' one, else every face found (``render --face all``)."""
    if scene.mouth_table is None or model.mouth_mode == "closed" or not scene.controls:
        return None
    from elasticgl.face.landmarks import faces_for_image

    try:
        if model._landmarks is not None:
            faces: tuple[np.ndarray, ...] = (model._landmarks,)
        else:
            faces = tuple(faces_for_image(model.image_path, model.image))
    except UserError as exc:
        model.message(f"the scene's mouth stays closed: {exc}", "warning")
        return None
    return SceneMouths(scene, faces, model.mouth_mode, model.image.shape)


def save_scene_document(model: PreviewModel, target: Path) -> None:
    """Write the model's vectors as a pixel scene that renders as the window shows it: the
    intensity is baked into d0, intensity times the detail slider into ``[detail]
    strength`` (no ``[detail]`` with the detail switched off), each vector's ``side`` and
    the scene's ``[mouth]`` table are kept; then the saved file is the document."""
    from elasticgl.face.mouth_spec import MAX_JAW
    from elasticgl.io.scene import load_scene, save_scene

    controls = scale_controls(model.editor.controls, model.intensity)
    image = None
    if model.image_path is not None:
        image = Path(
            os.path.relpath(model.image_path.resolve(), target.resolve().parent)
        ).as_posix()
    scene = model.document.scene
    detail_table = scene.detail_table if scene is not None else None
    mouth_table = _rebased_mouth(scene, target)
    # what the window draws: the detail at strength * slider * intensity, or none
    # when it is switched off; the saved table says the same, so it renders alike
    dropped = detail_table is not None and model.detail is not None
    dropped = dropped and not model.detail_enabled
    strength_baked = False
    strength = 0.0
    if dropped:
        detail_table = None
    elif detail_table is not None and model.detail is not None:
        strength = model.detail.strength * model.detail_strength * model.intensity
        if strength != model.detail.strength:
            detail_table = {**detail_table, "strength": strength}
            strength_baked = True
    if mouth_table is not None and model.intensity != 1.0 and "jaw" in mouth_table:
        # the jaw drop scales with the intensity as every d0 does: baked in alike
        jaw = min(float(mouth_table["jaw"]) * model.intensity, MAX_JAW)
        mouth_table = {**mouth_table, "jaw": jaw}
    save_scene(
        target,
        controls,
        image=image,
        detail_table=detail_table,
        # the table's relative paths (its detail source) are relative to the scene
        # it came from; a copy written elsewhere (a bundled scene) rebases them
        base_dir=scene.path.parent if scene is not None and scene.path else None,
        sides=model.editor.sides,
        mouth_table=mouth_table,
    )
    baked = model.intensity != 1.0
    if baked:
        model.editor.replace_all(controls, sides=model.editor.sides)
        model.intensity = 1.0
    saved_scene = load_scene(target)
    model.adopt_scene(saved_scene, target)
    if dropped or strength_baked:
        # show the saved file: its detail (strength baked in) at slider 1, or none
        try:
            from elasticgl.face.detail import scene_detail

            model.detail = scene_detail(saved_scene)
        except UserError as exc:
            model.detail = None
            model.error(f"detail off: {exc}")
        model.detail_strength = 1.0
        model.detail_enabled = True
    model.message(
        f"saved scene ({len(controls)} vectors, pixels) to {target}"
        + (" with the intensity baked into d0" if baked else "")
        + (f", [detail] strength {strength:.3g}" if strength_baked else "")
        + (" without the detail (switched off)" if dropped else "")
    )


def _rebased_mouth(scene: Any, target: Path) -> dict[str, Any] | None:
    """The scene's ``[mouth]`` table with a relative photo ``source`` rewritten relative to
    ``target``'s folder (a named source, ``donor:NAME`` or ``procedural``, as it is)."""
    if scene is None or scene.mouth_table is None:
        return None
    table = dict(scene.mouth_table)
    source = table.get("source")
    if isinstance(source, str) and scene.path is not None:
        from elasticgl.face.open_mouths import mouth_mode

        if mouth_mode(source) == "photo" and not Path(source).is_absolute():
            photo = (scene.path.parent / source).resolve()
            table["source"] = Path(os.path.relpath(photo, target.resolve().parent)).as_posix()
    return table
