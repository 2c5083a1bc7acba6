"""The mouth layer's side fields on a grid of their own (docs/mouth.md, docs/method.md 4.3).

The two-sided warp (warp.frag with MOUTH) needs, at every Newton step of every pixel, the
upper side's field ``d_u`` and ``delta = d_l + d_j - d_u`` (the lower side's vectors and
the jaw less the upper's), with their Jacobians. Summed per pixel that is several vectors
and the jaw per step, most of the two-sided tiles' cost on software GL. Like the field pass
for the vectors, :class:`SheetFields` evaluates them once per layer at the nodes of a grid
over the layer's support box (``sheet_fields.frag``, three RGBA32F textures) and the warp
samples them bilinearly (``SHEET_GRID = 1``): a drag of a vector re-evaluates nothing here,
an animation once a frame (the layer scales).

The grid's spacing keeps the bilinear error within :data:`SHEET_TOLERANCE` pixels, by the
curvature bound of :func:`elasticgl.core.controls.auto_field_step` for the side vectors and
the analogous bound for the jaw's profile; where that would need nodes finer than
:data:`SHEET_STEP_MIN` (or too many), :func:`sheet_step` says None and the warp sums the
side fields per pixel, as the exact path (``field_step="exact"``) always does.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

import moderngl
import numpy as np

from elasticgl.core.controls import (
    FIELD_STEP_RANGE,
    FIELD_TOLERANCE,
    auto_field_step,
)
from elasticgl.core.mouth import MouthLayer, support_box
from elasticgl.gpu.context import max_texture_size, release
from elasticgl.gpu.shader_loader import set_uniform as _set

#: The side fields' interpolation error budget (pixels), on top of the vectors' field
#: grid's (:data:`~elasticgl.core.controls.FIELD_TOLERANCE`, 0.08): together within the
#: 0.1 px the two-sided warp's tolerances assume (tests/test_mouth.py).
SHEET_TOLERANCE = 0.02
#: At most this many nodes, at least this spacing (pixels); a finer or larger grid is left
#: to the per-pixel sum. The grid covers the layer's support box only; with several nodes
#: a pixel its textures leave the cache and sampling them costs more than it saves
#: (bench/warp.py's mouth rows on the 915x1016 portrait).
MAX_NODES = 1 << 20
SHEET_STEP_MIN = 0.4
#: The texture units of the three side-field textures.
UNITS = (8, 9, 10)


def sheet_step(layer: MouthLayer) -> float | None:
    """The side-field grid's spacing (pixels) for ``layer``, or None: sum per pixel.

    Half the budget each to the side vectors and to the jaw: bilinear interpolation on a
    grid of spacing h errs by at most ``h^2 / 8 (|f_xx| + |f_yy|)``.
    """
    budget = SHEET_TOLERANCE / 2.0
    steps = []
    sides = [c for c in (*layer.upper, *layer.lower) if c.d0 > 0]
    if sides:
        lo, _ = FIELD_STEP_RANGE
        step = auto_field_step(sides)  # at FIELD_TOLERANCE; h scales as sqrt(tolerance)
        if not step > lo:  # clamped: the bound asks for less than lo, how much is unknown
            return None
        steps.append(step * math.sqrt(budget / FIELD_TOLERANCE))
    jaw = layer.jaw
    if jaw is not None and jaw.drop > 0:
        # d_j = drop a(p) top(o) neck(o) n (core.mouth.jaw_field), p along the axis in half
        # widths: |a''| <= 8, |a'| <= 1.54; each smoothstep's |s''| <= 6 / width^2 and
        # |s'| <= 1.5 / width, the top's and the neck's at different o. In any axes
        # |f_xx| + |f_yy| <= |f_ee| + |f_nn| + 2 |f_en|.
        width, neck = layer.seam.split_width, jaw.neck
        curvature = jaw.drop * (
            8.0 / jaw.half**2
            + 6.0 / min(width, neck) ** 2
            + 2.0 * 1.54 * 1.5 / (jaw.half * min(width, neck))
        )
        steps.append(math.sqrt(8.0 * budget / curvature))
    if not steps:
        return None
    step = min(steps)
    return step if step >= SHEET_STEP_MIN else None


#: A new layer's fields are evaluated at this many times its amounts where the grid allows.
HEADROOM = 2.0


def _shape(layer: MouthLayer) -> tuple[object, ...]:
    """Everything of ``layer``'s side fields but its amounts (the vectors' ``d0``, the drop)."""
    sides = tuple(replace(c, d0=1.0) for c in (*layer.upper, *layer.lower))
    jaw = layer.jaw
    return (layer.seam, len(layer.upper), sides, None if jaw is None else replace(jaw, drop=1.0))


def _amounts(layer: MouthLayer) -> tuple[float, ...]:
    drop = 0.0 if layer.jaw is None else layer.jaw.drop
    return (*(c.d0 for c in (*layer.upper, *layer.lower)), drop)


def _factor(amounts: tuple[float, ...], held: tuple[float, ...]) -> float | None:
    """The one ``f`` with ``amounts == f * held`` (to 1e-12 relative), or None."""
    pairs = [(a, h) for a, h in zip(amounts, held, strict=True) if a or h]
    if not pairs or any(h == 0.0 for _, h in pairs):
        return None
    factor = pairs[0][0] / pairs[0][1]
    if all(abs(a - factor * h) <= 1e-12 * abs(a) for a, h in pairs):
        return factor
    return None


def _with_amounts(layer: MouthLayer, factor: float) -> MouthLayer:
    """``layer`` with every side ``d0`` and the drop times ``factor``, the jaw's neck kept
    (:meth:`MouthLayer.scaled` may widen it): exactly ``factor`` times the fields."""
    jaw = None if layer.jaw is None else replace(layer.jaw, drop=layer.jaw.drop * factor)
    return replace(
        layer,
        upper=tuple(replace(c, d0=c.d0 * factor) for c in layer.upper),
        lower=tuple(replace(c, d0=c.d0 * factor) for c in layer.lower),
        jaw=jaw,
    )


class SheetFields:
    """Owns the side-field grid's textures; evaluates them for a layer when it changes.

    Parameters
    ----------
    ctx
        The context (not owned).
    """

    def __init__(self, ctx: moderngl.Context) -> None:
        self.ctx = ctx
        self._textures: tuple[moderngl.Texture, ...] = ()
        self._fbo: moderngl.Framebuffer | None = None
        self._key: tuple[object, ...] | None = None
        self._amounts: tuple[float, ...] | None = None  # the held fields' amounts
        #: the layer's amounts over the held fields' (the warp multiplies the fields by it)
        self.scale = 1.0
        #: (origin x, origin y, step, columns, rows) of the grid evaluated last
        self.grid: tuple[float, float, float, int, int] | None = None
        #: statistic: how many times the fields were evaluated (tests count it)
        self.evaluations = 0

    def ensure(
        self,
        layer: MouthLayer,
        first: int,
        program: moderngl.Program,
        draw: Callable[[], None],
        set_mouth_uniforms: Callable[[moderngl.Program], None],
    ) -> bool:
        """Make the held side fields ``layer``'s; False when the layer needs the per-pixel
        sum (:func:`sheet_step` None). ``first`` is the index of the layer's first side
        vector in the Controls block; ``draw`` draws ``program``'s full-viewport triangle.

        The fields are linear in the side vectors' ``d0`` and the jaw's drop: a layer that
        is the held one with every amount times ``f <= 1`` (an animation's frame, the
        opening slider) reuses them at :attr:`scale` ``f`` (the error scales by ``f`` too).
        A new layer is evaluated with :data:`HEADROOM` times its amounts where the grid
        allows it, so that an animation on its way up re-evaluates a few times, not every
        frame; a power of two, so the held layer itself gets the same values."""
        shape = (_shape(layer), first)
        amounts = _amounts(layer)
        if shape == self._key and self._amounts is not None:
            factor = _factor(amounts, self._amounts)
            if factor is not None and factor <= 1.0:
                self.scale = factor
                return self.grid is not None
        self._key = shape
        self.grid = None
        self._amounts = amounts
        self.scale = 1.0
        chosen = None
        for held in (_with_amounts(layer, HEADROOM), layer):
            step = sheet_step(held)
            box = None if step is None else support_box(held, 2.0 * step)
            if step is None or box is None:
                continue
            columns = math.ceil((box[2] - box[0]) / step) + 1
            rows = math.ceil((box[3] - box[1]) / step) + 1
            if columns * rows <= MAX_NODES and max(columns, rows) <= max_texture_size(self.ctx):
                chosen = (held, step, box, columns, rows)
                break
        if chosen is None:
            return False
        held, step, box, columns, rows = chosen
        self._amounts = _amounts(held)
        self.scale = _factor(amounts, self._amounts) or 1.0
        if not self._textures or self._textures[0].size != (columns, rows):
            self._release_textures()
            self._textures = tuple(
                self.ctx.texture((columns, rows), 4, dtype="f4") for _ in range(3)
            )
            for texture in self._textures:
                texture.filter = (moderngl.LINEAR, moderngl.LINEAR)
                texture.repeat_x = texture.repeat_y = False
            self._fbo = self.ctx.framebuffer(color_attachments=list(self._textures))
        assert self._fbo is not None
        self._fbo.use()
        self.ctx.viewport = (0, 0, columns, rows)
        set_mouth_uniforms(program)
        _set(program, "side_amounts", float(HEADROOM) if held is not layer else 1.0)
        _set(program, "node_origin", (float(box[0]), float(box[1])))
        _set(program, "node_step", float(step))
        draw()
        self.grid = (float(box[0]), float(box[1]), float(step), columns, rows)
        self.evaluations += 1
        return True

    def bind(self, program: moderngl.Program) -> None:
        """Bind the textures and the grid's uniforms for warp.frag (SHEET_GRID = 1)."""
        assert self.grid is not None and self._textures
        x0, y0, step, columns, rows = self.grid
        for unit, texture, name in zip(
            UNITS, self._textures, ("sheet_tex0", "sheet_tex1", "sheet_tex2"), strict=True
        ):
            texture.use(location=unit)
            _set(program, name, unit)
        _set(program, "sheet_origin", (x0, y0))
        _set(program, "sheet_step", step)
        _set(program, "sheet_scale", float(self.scale))
        _set(program, "sheet_nodes", (float(columns), float(rows)))

    def read(self) -> np.ndarray:
        """The fields of the layer last ensured, float32 (rows, columns, 12) (tests): the
        held ones times :attr:`scale`."""
        assert self.grid is not None
        _, _, _, columns, rows = self.grid
        parts = [
            np.frombuffer(t.read(), np.float32).reshape(rows, columns, 4) for t in self._textures
        ]
        fields: np.ndarray = np.concatenate(parts, axis=2) * np.float32(self.scale)
        return fields

    def forget(self) -> None:
        """Evaluate again at the next :meth:`ensure` (new programs)."""
        self._key = None
        self._amounts = None
        self.grid = None

    def _release_textures(self) -> None:
        release(self.ctx, self._fbo, *self._textures)
        self._fbo = None
        self._textures = ()

    def release(self) -> None:
        """Release the textures and the framebuffer."""
        self._release_textures()
        self.forget()
