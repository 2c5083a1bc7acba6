"""The preview's Dear ImGui widgets: the panel, the shortcuts window, the shader-error banner
and the overlay of the vectors (drawn as in the paper's Figure 1 on ImGui's background list).

Widgets read and change the :class:`elasticgl.apps.preview.model.PreviewModel`; what only the
window can do (a PNG, a recording, where the image is on screen) they ask of the
:class:`Shell`. Positions here are window units; the model is in image pixels.
"""

from __future__ import annotations

import contextlib
from collections import deque
from typing import TYPE_CHECKING, Protocol, cast

import numpy as np
from imgui_bundle import imgui

from elasticgl.apps.preview.app import MIN_HANDLE, PANEL_WIDTH
from elasticgl.apps.preview.editor import handle_position
from elasticgl.apps.preview.files import shown_path
from elasticgl.apps.preview.model import PreviewModel
from elasticgl.errors import UserError
from elasticgl.io.overlay import GREEN, RED, SIGMA, ellipse_points

if TYPE_CHECKING:
    from elasticgl.io.timeline import EasingName

#: Radius (window units) of the drawn red and green points.
POINT_RADIUS = 5.0

SHORTCUTS = (
    ("drag a red point", "move the vector"),
    ("drag a green point", "turn the vector (only its direction counts)"),
    ("scroll over a vector", "sigma (and sigma_q with it)"),
    ("Shift + scroll", "d0"),
    ("double-click", "add a vector"),
    ("Ctrl + scroll, + / -", "zoom (about the cursor / the centre)"),
    ("middle drag", "pan"),
    ("F / 0", "fit the face / the whole image"),
    ("Delete / Backspace", "remove the selected vector"),
    ("Ctrl+Z / Ctrl+Shift+Z", "undo / redo (also Ctrl+Y)"),
    ("Ctrl+S", "save the vectors (preset or scene)"),
    ("Space", "play / pause neutral -> expression"),
    ("B", "before / after"),
    ("O", "overlay on / off"),
    ("P", "save a PNG of the current frame"),
    ("R", "start / stop recording an MP4 of the window"),
    ("H / F1", "this help"),
    ("Esc", "deselect, close this help"),
    ("Ctrl+Q", "quit"),
)

_LEVEL_COLOURS = {
    "error": (1, 0.4, 0.4, 1),
    "warning": (1, 0.7, 0.2, 1),
    "info": (0.7, 0.8, 0.7, 1),
}


class Shell(Protocol):
    """What the panel needs from the app (:class:`elasticgl.apps.preview.app.PreviewApp`)."""

    model: PreviewModel
    frame_ms: deque[float]
    work_ms: deque[float]

    @property
    def window_size(self) -> tuple[int, int]: ...
    @property
    def image_size(self) -> tuple[int, int]: ...
    @property
    def recording(self) -> bool: ...
    def image_to_window(self, x: float, y: float) -> tuple[float, float]: ...
    def image_per_unit(self) -> float: ...
    def canvas_right(self) -> float: ...
    def screenshot(self) -> object: ...
    def toggle_recording(self) -> object: ...


def _rgba(rgb: tuple[int, int, int], alpha: int = 255) -> int:
    return imgui.IM_COL32(rgb[0], rgb[1], rgb[2], alpha)


class Panel:
    """Builds one ImGui frame of widgets for a :class:`Shell`.

    After :meth:`draw`, ``overlay_rects`` are the floating windows over the canvas (window
    units; clicks there are not the canvas's) and ``busy`` says whether a widget is active.
    """

    def __init__(self) -> None:
        self.overlay_rects: list[tuple[float, float, float, float]] = []
        self.busy = False

    def draw(self, shell: Shell) -> None:
        """Build the widgets of this frame (between ``imgui.new_frame()`` and ``render()``)."""
        model = shell.model
        ww, wh = shell.window_size
        self.overlay_rects = []
        if model.overlay:
            self._draw_overlay(shell)
        if model.shader_error:
            self._draw_banner(shell, model.shader_error)
        if model.show_panel:
            imgui.set_next_window_pos(imgui.ImVec2(ww - PANEL_WIDTH, 0))
            imgui.set_next_window_size(imgui.ImVec2(PANEL_WIDTH, wh))
            flags = (
                imgui.WindowFlags_.no_move
                | imgui.WindowFlags_.no_resize
                | imgui.WindowFlags_.no_collapse
                | imgui.WindowFlags_.no_saved_settings
            )
            imgui.begin("elasticgl", None, flags)
            try:
                self._panel_contents(shell)
            except (UserError, ValueError, OSError) as exc:
                model.error(str(exc))
            imgui.end()
        if model.show_help:
            self._draw_help(shell)
        self.busy = imgui.is_any_item_active()

    def _draw_overlay(self, shell: Shell) -> None:
        draw = imgui.get_background_draw_list()
        _, wh = shell.window_size
        draw.push_clip_rect(imgui.ImVec2(0, 0), imgui.ImVec2(shell.canvas_right(), wh), False)
        unit = shell.image_per_unit()
        white = imgui.IM_COL32(255, 255, 255, 220)
        black = imgui.IM_COL32(0, 0, 0, 255)
        ed = shell.model.editor
        # image -> window is a scale and an offset (the letterbox): two calls, not one a point
        ox, oy = shell.image_to_window(0.0, 0.0)
        ex, ey = shell.image_to_window(1.0, 1.0)
        sx, sy = ex - ox, ey - oy
        for k, c in enumerate(ed.controls):
            selected = k == ed.selected
            ring: list[imgui.ImVec2 | tuple[float, float] | list[float]] = [
                imgui.ImVec2(ox + x * sx, oy + y * sy) for x, y in ellipse_points(c)
            ]
            draw.add_polyline(
                ring,
                white if selected else _rgba(SIGMA, 200),
                2.5 if selected else 1.5,
                imgui.ImDrawFlags_.closed,
            )
            p1 = imgui.ImVec2(*shell.image_to_window(c.x, c.y))
            p2 = imgui.ImVec2(*shell.image_to_window(*handle_position(c, MIN_HANDLE * unit)))
            draw.add_line(p1, p2, white, 2.0 if selected else 1.5)
            draw.add_circle_filled(p2, POINT_RADIUS, _rgba(GREEN))
            draw.add_circle(p2, POINT_RADIUS, black, 0, 1.0)
            draw.add_circle_filled(p1, POINT_RADIUS, _rgba(RED))
            draw.add_circle(p1, POINT_RADIUS, black, 0, 1.0)
            if selected:
                draw.add_circle(p1, POINT_RADIUS + 3, white, 0, 2.0)
        draw.pop_clip_rect()

    def _draw_banner(self, shell: Shell, text: str) -> None:
        draw = imgui.get_foreground_draw_list()
        right = shell.canvas_right()
        height = imgui.get_text_line_height() * 2.2
        draw.add_rect_filled(
            imgui.ImVec2(0, 0), imgui.ImVec2(right, height), imgui.IM_COL32(120, 0, 0, 230)
        )
        draw.push_clip_rect(imgui.ImVec2(0, 0), imgui.ImVec2(right, height), True)
        draw.add_text(
            imgui.ImVec2(8, height * 0.25),
            imgui.IM_COL32(255, 255, 255, 255),
            "shader error (the last good program keeps running): " + text,
        )
        draw.pop_clip_rect()

    def _panel_contents(self, shell: Shell) -> None:
        model = shell.model
        doc = model.document
        name = model.image_path.name if model.image_path is not None else "image"
        width, height = shell.image_size
        imgui.text(f"{name}  {width}x{height}")
        imgui.text_disabled(doc.label)

        # presets
        from elasticgl.face.presets import bundled_preset_names

        names = bundled_preset_names()
        current = -1
        if doc.kind == "preset" and doc.preset is not None:
            with contextlib.suppress(ValueError):
                current = names.index(doc.preset.name)
        items = [*names] if current >= 0 else [*names, "(" + doc.label + ")"]
        shown = current if current >= 0 else len(items) - 1
        changed, picked = imgui.combo("preset", shown, items)
        if changed and picked < len(names) and picked != current:
            model.load_preset(names[picked])

        changed, value = imgui.slider_float("intensity", model.intensity, 0.0, 2.0, "%.2f")
        if changed:
            model.set_intensity(value)
        if model.opens_mouth:  # a preset or scene that parts the lips (docs/mouth.md)
            changed, value = imgui.slider_float("mouth opening", model.opening, 0.0, 1.5, "%.2f")
            if changed:
                model.set_opening(value)

        # animation
        imgui.separator_text("animation: neutral -> expression")
        if imgui.button("pause" if model.playing else "play"):
            model.play(not model.playing)
        imgui.same_line()
        if imgui.button("stop"):
            model.stop()
        imgui.same_line()
        imgui.text(f"weight {model.weight():.2f}")
        changed, speed = imgui.slider_float("speed", model.play_speed, 0.1, 4.0, "%.1fx")
        if changed:
            model.play_speed = max(0.1, speed)
        from elasticgl.io.timeline import EASINGS

        easings = list(EASINGS)
        changed, k = imgui.combo("easing", easings.index(model.easing), easings)
        if changed:
            model.easing = cast("EasingName", easings[k])

        # view and detail
        imgui.separator_text("view")
        _, model.overlay = imgui.checkbox("overlay (O)", model.overlay)
        imgui.same_line()
        _, model.show_before = imgui.checkbox("before (B)", model.show_before)
        if model.detail is not None:
            _, model.detail_enabled = imgui.checkbox("detail", model.detail_enabled)
            imgui.same_line()
            imgui.set_next_item_width(-60)
            changed, s = imgui.slider_float("strength", model.detail_strength, 0.0, 2.0, "%.2f")
            if changed:
                model.detail_strength = max(0.0, s)
            _, model.draft_while_moving = imgui.checkbox(
                "draft while moving (detail when still)", model.draft_while_moving
            )
        else:
            imgui.text_disabled("detail: none in this preset / scene")
        imgui.set_next_item_width(-60)
        changed, c = imgui.slider_float("creases", model.creases, 0.0, 4.0, "%.2f")
        if changed:
            model.creases = max(0.0, c)

        self._unit_sliders(model)
        self._vector_list(model)

        # files
        imgui.separator_text("file")
        if imgui.button("save (Ctrl+S)"):
            model.save()
        imgui.same_line()
        if imgui.button("undo"):
            model.editor.undo()
        imgui.same_line()
        if imgui.button("redo"):
            model.editor.redo()
        if imgui.button("PNG (P)"):
            shell.screenshot()
        imgui.same_line()
        if imgui.button("stop recording (R)" if shell.recording else "record MP4 (R)"):
            shell.toggle_recording()
        imgui.text_disabled(f"saves to {shown_path(model.document.save_path)}")

        # status
        imgui.separator_text("status")
        if shell.frame_ms:
            frame = float(np.median(shell.frame_ms))
            work = float(np.median(shell.work_ms)) if shell.work_ms else 0.0
            fps = 1000.0 / frame if frame > 0 else 0.0
            imgui.text(f"frame {frame:.1f} ms ({fps:.0f} fps), work {work:.1f} ms")
        if model.shader_error:
            imgui.push_text_wrap_pos(0.0)
            imgui.text_colored(imgui.ImVec4(1, 0.4, 0.4, 1), "shader: " + model.shader_error)
            imgui.pop_text_wrap_pos()
        if model.fold_warning:
            imgui.push_text_wrap_pos(0.0)
            imgui.text_colored(imgui.ImVec4(1, 0.7, 0.2, 1), model.fold_warning)
            imgui.pop_text_wrap_pos()
        imgui.push_text_wrap_pos(0.0)
        for level, text in reversed(model.messages):
            colour = _LEVEL_COLOURS.get(level, _LEVEL_COLOURS["info"])
            imgui.text_colored(imgui.ImVec4(*colour), text)
        imgui.pop_text_wrap_pos()
        imgui.text_disabled("H or F1: shortcuts")

    def _unit_sliders(self, model: PreviewModel) -> None:
        """A slider per FACS action unit (docs/aus.md): moving one rebuilds the expression
        as the units on the document's preset."""
        if model.document.kind == "scene":
            return
        if not imgui.collapsing_header("action units"):
            return
        for key, label, value in model.unit_sliders():
            changed, new = imgui.slider_float(f"{label}##au{key}", value, 0.0, 1.0, "%.2f")
            if changed:
                model.set_unit(key, new)

    def _vector_list(self, model: PreviewModel) -> None:
        ed = model.editor
        imgui.separator_text(f"vectors ({len(ed.controls)})")
        rows = min(max(len(ed.controls), 1), 6)
        imgui.begin_child(
            "vectors", imgui.ImVec2(0, rows * imgui.get_text_line_height_with_spacing() + 8)
        )
        for k, c in enumerate(ed.controls):
            label = f"#{k + 1:<3d} ({c.x:6.1f}, {c.y:6.1f})  sigma {c.sigma:4.1f}  d0 {c.d0:4.1f}"
            clicked, _ = imgui.selectable(f"{label}##v{k}", k == ed.selected)
            if clicked:
                ed.selected = k
        if not ed.controls:
            imgui.text_disabled("double-click the face to add a vector")
        imgui.end_child()
        selected = ed.selected
        if selected is None or selected >= len(ed.controls):
            imgui.text_disabled("select a vector to edit it")
            return
        c = ed.controls[selected]
        log = imgui.SliderFlags_.logarithmic
        fields = (
            ("sigma", c.sigma, 0.5, 150.0, "%.2f px", log),
            ("sigma_q", c.sigma_q, 0.5, 150.0, "%.2f px", log),
            ("d0", c.d0, 0.0, 80.0, "%.2f px", 0),
            ("angle", c.theta % 360.0, 0.0, 360.0, "%.1f deg", 0),
        )
        for name, value, lo, hi, fmt, flags in fields:
            changed, new = imgui.slider_float(f"{name}##edit", float(value), lo, hi, fmt, flags)
            if changed:
                try:
                    ed.update(selected, **{name: float(new)})
                except ValueError as exc:
                    model.error(f"vector #{selected + 1}: {exc}")
            if imgui.is_item_deactivated():
                ed.end_gesture()
        if imgui.button("delete vector (Del)"):
            ed.delete(selected)

    def _draw_help(self, shell: Shell) -> None:
        model = shell.model
        _, wh = shell.window_size
        right = shell.canvas_right()
        imgui.set_next_window_pos(imgui.ImVec2(right / 2, wh / 2), 0, imgui.ImVec2(0.5, 0.5))
        flags = imgui.WindowFlags_.always_auto_resize | imgui.WindowFlags_.no_saved_settings
        expanded, still_open = imgui.begin("shortcuts", True, flags)
        if expanded:
            if imgui.begin_table("keys", 2):
                for what, does in SHORTCUTS:
                    imgui.table_next_row()
                    imgui.table_next_column()
                    imgui.text(what)
                    imgui.table_next_column()
                    imgui.text_disabled(does)
                imgui.end_table()
        pos, size = imgui.get_window_pos(), imgui.get_window_size()
        self.overlay_rects.append((pos.x, pos.y, pos.x + size.x, pos.y + size.y))
        imgui.end()
        if still_open is False:
            model.show_help = False
