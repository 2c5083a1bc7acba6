"""The warp pass: the elastic-force field and its exact inverse (docs/method.md 1.3, E1, E2).

Two programs: ``field.frag`` evaluates the force sum and its Jacobian on a coarse grid
into two float textures; ``warp.frag`` inverts ``T(y) = y + d(y)`` per output pixel by
Newton steps on that field (sampled bilinearly) and samples the neutral image. With
``field_step=None`` the force sum is evaluated per pixel instead (the exact path).

Only the tiles within the vectors' reach run the warp; the others are a copy
(:mod:`elasticgl.core.tiles`, docs/method.md 4.2): a framebuffer blit of the whole image
when the source is RGBA8 (a memcpy on llvmpipe; the pipeline keeps RGB images as RGBA for
this), else ``warp_copy.frag`` on the still rectangles; the warp draws the moving
rectangles (instanced, from a small texture) over it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import moderngl
import numpy as np

from elasticgl.core.controls import (
    CUTOFF_SIGMAS,
    NEWTON_TOLERANCE,
    STD140_BYTES_PER_CONTROL,
    ControlVector,
    pack_std140,
)
from elasticgl.core.mouth import MouthInterior, MouthLayer, mouth_tiles
from elasticgl.core.mouths import (
    MAX_MOUTHS,
    MOUTHS_BLOCK_BYTES,
    as_layers,
    interior_atlas,
    pack_mouths,
)
from elasticgl.core.seam_tiles import BOTH, LOWER, NONE, UPPER, seam_tile_sides
from elasticgl.core.tiles import TILE, moving_tiles, reach_margin, tile_rects
from elasticgl.gpu.context import max_texture_size, release, uniform_block_capacity
from elasticgl.gpu.sheet_grid import SheetFields
from elasticgl.gpu.shader_loader import ProgramSet, ProgramSource
from elasticgl.gpu.shader_loader import set_uniform as _set

_BINDING = 0
_MOUTHS_BINDING = 1  # the Mouths block (mouth.glsl)
#: Rectangles per row of the rectangle texture (rects.vert's RECTS_PER_ROW).
RECTS_PER_ROW = 256
# texture units: the image, the field's two textures, the rectangles
_UNIT_RECTS = 3
_UNIT_STATUS = 4
_UNIT_INTERIOR = (5, 6)  # the mouth interior's upper and lower crops
_UNIT_MOBILITY = 7

#: A program variant: (``"field"``, ``"warp"``, ``"mouth"``, ``"mouthgrid"``, ``"mouths"``,
#: ``"sheets"``, ``"copy"`` or ``"count"``, FIELD_FROM_TEXTURE, OUTPUT_POSITIONS, MOBILITY);
#: ``"mouth"`` is warp.frag's two-sided warp of one face (MOUTH = 1, MAX_MOUTHS = 1,
#: docs/mouth.md), ``"mouthgrid"`` the same sampling the side fields from their grid
#: (SHEET_GRID = 1, :mod:`elasticgl.gpu.sheet_grid`), which ``"sheets"`` evaluates;
#: ``"mouths"`` is the two-sided warp of several faces (MAX_MOUTHS = core.mouths.MAX_MOUTHS),
#: which sums every face's side fields per pixel; ``"mouth-upper"`` ... ``"mouthgrid-lower"``
#: are one face's colour warp by one sheet alone (MOUTH_SIDE, :mod:`elasticgl.core.seam_tiles`).
#: Colour warps, the copy and the count of
#: pixels that did not converge draw rectangles (rects.vert); the positions output (for
#: tests) covers the whole target.
Variant = tuple[str, bool, bool, bool]

#: Every variant the pass can use (for tests/test_shader_loader.py); the first four compile eagerly.
VARIANTS: tuple[Variant, ...] = (
    ("field", False, False, False),
    ("warp", True, False, False),
    ("warp", False, False, False),
    ("copy", False, False, False),
    ("count", False, False, False),
    *(
        (kind, from_texture, positions, mobility)
        for kind in ("warp", "mouth", "mouthgrid", "mouths")
        for mobility in (False, True)
        for positions in (False, True)
        for from_texture in (True, False)
        if (kind, positions, mobility) != ("warp", False, False)
        and (kind != "mouthgrid" or from_texture)
    ),
    ("sheets", False, False, False),
    *(
        (f"{kind}-{side}", from_texture, False, mobility)
        for kind in ("mouth", "mouthgrid")
        for side in ("upper", "lower")
        for mobility in (False, True)
        for from_texture in (True, False)
        if kind != "mouthgrid" or from_texture
    ),
)
#: MOUTH_SIDE of a one-sheet kind's suffix
_SIDES = {"upper": 1, "lower": 2}


def variant_source(key: Variant, capacity: int) -> ProgramSource:
    """The shader files and defines of a variant, for a Controls block of ``capacity``."""
    kind, from_texture, positions, mobility = key
    kind, _, side = kind.partition("-")
    if kind == "field":
        return "field_splat.vert", "field.frag", {"MAX_CONTROLS": capacity}
    if kind == "copy":
        return "rects.vert", "warp_copy.frag", {"RECTS_PER_ROW": RECTS_PER_ROW}
    if kind == "count":
        return "rects.vert", "status_count.frag", {"RECTS_PER_ROW": RECTS_PER_ROW}
    if kind == "sheets":
        return (
            "fullscreen.vert",
            "sheet_fields.frag",
            {
                "MAX_CONTROLS": capacity,
                "MOUTH": 1,
                "MAX_MOUTHS": 1,  # one face's side fields (the grid is used for one face)
                "SHEET_GRID": 0,
                "NEWTON_TOLERANCE": NEWTON_TOLERANCE,
            },
        )
    defines: dict[str, int | float] = {
        "MAX_CONTROLS": capacity,
        "FIELD_FROM_TEXTURE": int(from_texture),
        "OUTPUT_POSITIONS": int(positions),
        "NEWTON_TOLERANCE": NEWTON_TOLERANCE,
        "MOBILITY": int(mobility),
        "MOUTH": int(kind in ("mouth", "mouthgrid", "mouths")),
        # one face's block is read at constant offsets (about 10 % faster on llvmpipe)
        "MAX_MOUTHS": MAX_MOUTHS if kind == "mouths" else 1,
        "SHEET_GRID": int(kind == "mouthgrid"),
        "MOUTH_SIDE": _SIDES.get(side, 0),
    }
    if positions:
        return "fullscreen.vert", "warp.frag", defines
    return "rects.vert", "warp.frag", defines | {"RECTS_PER_ROW": RECTS_PER_ROW}


@dataclass(frozen=True)
class FieldGrid:
    """Where the coarse field's nodes are: node (i, j) is at ``origin + (i, j) * step``."""

    origin: float
    step: float
    columns: int
    rows: int

    @classmethod
    def covering(cls, width: int, height: int, step: float, margin: float) -> FieldGrid:
        """A grid over ``[-margin, width + margin] x [-margin, height + margin]``."""
        columns = math.ceil((width + 2 * margin) / step) + 1
        rows = math.ceil((height + 2 * margin) / step) + 1
        return cls(-margin, step, columns, rows)


#: Field textures up to this many texels a side are a power of two; larger ones a multiple
#: of FIELD_ROOM_STEP (see _field_room).
FIELD_ROOM_POW2 = 1024
FIELD_ROOM_STEP = 128


def _field_room(nodes: int, limit: int) -> int:
    """The field textures' side for a grid of ``nodes``: the next power of two up to
    :data:`FIELD_ROOM_POW2`, beyond it the next multiple of :data:`FIELD_ROOM_STEP` (at
    most an eighth more memory), never more than ``limit``. A drag changes the grid by a
    few nodes a frame and keeps the textures; the textures are kept only while their size
    is this function's for the new grid, so a render's textures always have the same room
    for the same grid (the window and the command line give the same pixels)."""
    if nodes <= FIELD_ROOM_POW2:
        room = 1 << max(0, nodes - 1).bit_length()
    else:
        room = -(-nodes // FIELD_ROOM_STEP) * FIELD_ROOM_STEP
    return max(nodes, min(room, limit))


class WarpPass:
    """Owns the Controls uniform buffer, the field and warp programs and the field textures.

    Parameters
    ----------
    ctx
        The context to create objects in (not owned).
    capacity
        Control vectors the uniform block holds; default: as many as
        ``GL_MAX_UNIFORM_BLOCK_SIZE`` allows.
    """

    def __init__(self, ctx: moderngl.Context, *, capacity: int | None = None) -> None:
        self.ctx = ctx
        self.capacity = capacity or uniform_block_capacity(ctx, STD140_BYTES_PER_CONTROL)
        self.controls: tuple[ControlVector, ...] = ()
        #: the two-sided layers, one per face (docs/mouth.md, core/mouths.py), (): the
        #: plain warp; their side vectors follow ``controls`` in the uniform buffer, their
        #: seams and jaws fill the Mouths block
        self.mouths: tuple[MouthLayer, ...] = ()
        self.interiors: tuple[MouthInterior, ...] = ()
        self._atlas_size = (1.0, 1.0)
        self._atlas_offsets: tuple[tuple[int, int], ...] = ()
        self._mouths_key: tuple[object, ...] | None = None
        self._interior_textures: tuple[moderngl.Texture, moderngl.Texture] | None = None
        self._uploaded: tuple[object, ...] | None = None
        self._field_textures: tuple[moderngl.Texture, moderngl.Texture] | None = None
        self._field_fbo: moderngl.Framebuffer | None = None
        self.grid: FieldGrid | None = None
        self._written: tuple[int, int, int, int] | None = None  # field texels not zero
        self._grid_controls: tuple[ControlVector, ...] | None = None
        #: statistic: how many times the uniform buffer was written (tests count it)
        self.uploads = 0
        #: draw only the tiles within the vectors' reach, the rest as a copy (tests turn
        #: it off to compare with the warp over the whole target)
        self.tiles = True
        #: the side of a tile in pixels (tests make it small to check the margin tightly)
        self.tile = TILE
        self._rects: moderngl.Texture | None = None
        self._rects_key: tuple[object, ...] | None = None
        self._rect_counts = (0, 0, 0)  # (moving, mouth, still) rectangles in the texture
        #: the mouth rectangles by class (general, upper sheet alone, lower alone), and
        #: whether one face's tiles are classed so (tests turn it off: all general)
        self._mouth_split = (0, 0, 0)
        self.seam_sides = True
        #: the last colour render's tiles: bool (rows, columns), True where the warp ran
        self.moving: np.ndarray | None = None
        # the colour warp also writes a status texture (1 where the solve stopped short);
        # one framebuffer (target's colour, status) per target texture, two at most
        self._status: moderngl.Texture | None = None
        self._status_fbos: dict[moderngl.Texture, moderngl.Framebuffer] = {}
        self._query: moderngl.Query | None = None
        self._counted: int | None = 0  # the last colour render's count, None: not yet
        self._count_fbo: moderngl.Framebuffer | None = None  # where that render drew
        self._source_fbo: tuple[moderngl.Texture, moderngl.Framebuffer] | None = None
        #: the protect mask's mobility (docs/method.md 4.12) as an R32F texture, and a
        #: private copy of what it holds (an upload only on a change)
        self._mobility: moderngl.Texture | None = None
        self._mobility_data: np.ndarray | None = None
        self._mobility_given: np.ndarray | None = None  # a read-only array held, see set_mobility
        #: statistic: how many times a mobility field was uploaded (tests count it)
        self.mobility_uploads = 0
        #: the mouth layer's side fields on a grid (sampled by the two-sided warp on the
        #: field-grid path; tests turn ``sheet_grid`` off to compare with the per-pixel sum)
        self.sheets = SheetFields(ctx)
        self.sheet_grid = True
        self.ubo = ctx.buffer(reserve=self.capacity * STD140_BYTES_PER_CONTROL)
        self.mouths_ubo = ctx.buffer(reserve=MOUTHS_BLOCK_BYTES)
        try:
            # the default programs compile now, so errors surface at construction
            self.programs: ProgramSet[Variant] = ProgramSet(
                ctx,
                lambda key: variant_source(key, self.capacity),
                make_vertex_array=self._vertex_array,
                keys=VARIANTS[:4],
            )
        except BaseException:
            release(ctx, self.ubo, self.mouths_ubo)
            raise

    def _vertex_array(self, program: moderngl.Program) -> moderngl.VertexArray:
        if "Controls" in program:  # the copy has no Controls block
            program["Controls"].binding = _BINDING  # type: ignore[union-attr]
        if "Mouths" in program:
            program["Mouths"].binding = _MOUTHS_BINDING  # type: ignore[union-attr]
        return self.ctx.vertex_array(program, [])

    def _program(
        self, kind: str, from_texture: bool, positions: bool, mobility: bool = False
    ) -> moderngl.VertexArray:
        return self.programs.vao((kind, from_texture, positions, mobility))

    def set_mobility(self, mobility: np.ndarray | None) -> None:
        """The mobility field the warp multiplies its displacement by (None: none).

        ``mobility`` is float (H, W) in [0, 1], the size of the images rendered next;
        uploaded as an R32F texture only when it changed (compared element for element).
        The array given last is taken as unchanged without a look when it is read-only and
        owns its memory (nothing can write it in place): the preview hands the same one
        every frame.
        """
        if mobility is None:
            release(self.ctx, self._mobility)
            self._mobility = None
            self._mobility_data = None
            self._mobility_given = None
            return
        if mobility is self._mobility_given and self._mobility is not None:
            return
        self._mobility_given = None
        data = np.ascontiguousarray(mobility, dtype=np.float32)
        if data.ndim != 2 or not np.all(np.isfinite(data)):
            raise ValueError(f"mobility must be a finite (H, W) array, got {data.shape}")
        frozen = isinstance(mobility, np.ndarray) and mobility.base is None
        frozen = frozen and not mobility.flags.writeable
        if self._mobility_data is not None and np.array_equal(data, self._mobility_data):
            self._mobility_given = mobility if frozen else None
            return
        height, width = data.shape
        if self._mobility is None or self._mobility.size != (width, height):
            release(self.ctx, self._mobility)
            self._mobility = None
            self._mobility = self.ctx.texture((width, height), 1, dtype="f4")
            self._mobility.filter = (moderngl.NEAREST, moderngl.NEAREST)
        self._mobility.write(data.tobytes())
        self.mobility_uploads += 1
        self._mobility_data = data.copy()
        self._mobility_data.flags.writeable = False
        self._mobility_given = mobility if frozen else None

    def reload_shaders(self) -> None:
        """Recompile every program from the shader files; swap them in only if all compile.

        Raises
        ------
        ShaderError
            A shader failed; the programs in use are kept, so rendering goes on.
        """
        self.programs.reload()
        self._grid_controls = None  # evaluate the field again with the new program
        self.sheets.forget()

    @property
    def mouth(self) -> MouthLayer | None:
        """The first (largest) face's layer in use, None: the plain warp."""
        return self.mouths[0] if self.mouths else None

    def set_controls(
        self,
        controls: Sequence[ControlVector],
        mouth: MouthLayer | Sequence[MouthLayer] | None = None,
    ) -> None:
        """Upload the vectors (and the mouth layers' side vectors and seams) if they changed.

        ``mouth`` is one layer or one per face (at most
        :data:`~elasticgl.core.mouths.MAX_MOUTHS`, regions apart:
        :func:`elasticgl.core.mouths.separate`); a layer is used only when it opens
        (:attr:`MouthLayer.opens`) and has an interior; without one the render is the
        plain warp, bit for bit.
        """
        controls = tuple(controls)
        layers = tuple(
            layer for layer in as_layers(mouth) if layer.opens and layer.interior is not None
        )
        if len(layers) > MAX_MOUTHS:
            raise ValueError(f"{len(layers)} mouths do not fit the Mouths block ({MAX_MOUTHS} max)")
        sides = tuple(c for layer in layers for c in (*layer.upper, *layer.lower))
        total = len(controls) + len(sides)
        if total > self.capacity:
            raise ValueError(
                f"{total} control vectors do not fit this GPU's uniform block "
                f"({self.capacity} max, from GL_MAX_UNIFORM_BLOCK_SIZE)"
            )
        interiors = tuple(layer.interior for layer in layers if layer.interior is not None)
        offsets = self._set_interiors(interiors) if layers else ()
        mouths_key = (layers, len(controls), offsets, tuple(id(i) for i in interiors))
        if layers and mouths_key != self._mouths_key:  # self.interiors holds those ids
            self.mouths_ubo.write(pack_mouths(layers, len(controls), offsets))
            self._mouths_key = mouths_key
        self.mouths = layers
        key = (controls, sides)
        if key == self._uploaded and self.uploads:
            self.controls = controls
            return
        if total:
            self.ubo.write(pack_std140((*controls, *sides)))
        self.controls = controls
        self._uploaded = key
        self.uploads += 1

    def _set_interiors(self, interiors: tuple[MouthInterior, ...]) -> tuple[tuple[int, int], ...]:
        """Upload the faces' crops as two atlases (only when the interiors changed) and
        return each crop's offset in them."""
        same = len(interiors) == len(self.interiors) and all(
            a is b for a, b in zip(interiors, self.interiors, strict=True)
        )
        if same and self._interior_textures is not None:
            return self._atlas_offsets
        release(self.ctx, *(self._interior_textures or ()))
        self._interior_textures = None
        upper, lower, offsets = interior_atlas(interiors)
        textures = []
        for atlas in (upper, lower):
            height, width = atlas.shape[:2]
            tex = self.ctx.texture((width, height), 4, np.ascontiguousarray(atlas), dtype="f4")
            tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
            tex.repeat_x = tex.repeat_y = False
            textures.append(tex)
        self._interior_textures = (textures[0], textures[1])
        self._atlas_size = (float(upper.shape[1]), float(upper.shape[0]))
        self._atlas_offsets = offsets
        self.interiors = interiors
        return offsets

    def _set_mouth_uniforms(self, program: moderngl.Program) -> None:
        assert self.mouths and self._interior_textures
        _set(program, "mouth_count", len(self.mouths))
        for unit, name, tex in zip(
            _UNIT_INTERIOR,
            ("interior_upper", "interior_lower"),
            self._interior_textures,
            strict=True,
        ):
            tex.use(location=unit)
            _set(program, name, unit)
        _set(program, "interior_atlas", self._atlas_size)

    def _ensure_field(self, width: int, height: int, step: float) -> FieldGrid:
        reach = sum(c.d0 for c in self.controls)
        if self.mouths:  # the sheets' inverses may land further out
            reach += max(
                sum(c.d0 for c in (*layer.upper, *layer.lower))
                + (0.0 if layer.jaw is None else layer.jaw.drop)
                for layer in self.mouths
            )
        margin = step * math.ceil(min(max(reach, 2 * step), 128.0) / step)
        grid = FieldGrid.covering(width, height, step, margin)
        limit = max_texture_size(self.ctx)
        if max(grid.columns, grid.rows) > limit:
            # a wide image at a fine step: coarsen just enough to fit one texture
            step = (max(width, height) + 2 * margin) / (limit - 2)
            grid = FieldGrid.covering(width, height, step, margin)
        room = (_field_room(grid.columns, limit), _field_room(grid.rows, limit))
        if self.grid is not None and self._field_textures is not None:
            if self.grid == grid and self._grid_controls == self.controls:
                return grid  # nothing changed: the field is still valid
            if self._field_textures[0].size == room:
                # the same textures (a drag changes the grid by a few nodes a frame): the
                # grid fills their corner
                self.grid = grid
                self._evaluate_field()
                return grid
            self._release_field()
        textures = (
            self.ctx.texture(room, 4, dtype="f4"),
            self.ctx.texture(room, 2, dtype="f4"),  # J[1]: two floats, less to blend
        )
        for tex in textures:
            tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
            tex.repeat_x = tex.repeat_y = False
        self._field_textures = textures
        self._field_fbo = self.ctx.framebuffer(color_attachments=list(textures))
        self._field_fbo.clear(0.0, 0.0, 0.0, 0.0)  # new textures hold whatever memory had
        self._written = None
        self.grid = grid
        self._evaluate_field()
        return grid

    def _splat_box(self) -> tuple[int, int, int, int] | None:
        """The texels the field pass's quads cover, as a viewport (x, y, w, h); None: none.

        The same rectangle as field_splat.vert draws for each vector (its cutoff radius
        plus one texel), one texel wider for rounding, clamped to the grid.
        """
        grid = self.grid
        assert grid is not None
        box: tuple[int, int, int, int] | None = None
        for c in self.controls:
            reach = CUTOFF_SIGMAS * max(c.sigma, c.sigma_q)
            half = reach / grid.step + 2.0
            cx = (c.x - grid.origin) / grid.step + 0.5
            cy = (c.y - grid.origin) / grid.step + 0.5
            x0 = max(0, math.floor(cx - half))
            y0 = max(0, math.floor(cy - half))
            x1 = min(grid.columns, math.ceil(cx + half))
            y1 = min(grid.rows, math.ceil(cy + half))
            if x0 >= x1 or y0 >= y1:
                continue
            if box is not None:
                x0, y0 = min(x0, box[0]), min(y0, box[1])
                x1, y1 = max(x1, box[2]), max(y1, box[3])
            box = (x0, y0, x1, y1)
        if box is None:
            return None
        return (box[0], box[1], box[2] - box[0], box[3] - box[1])

    def _evaluate_field(self) -> None:
        assert self._field_fbo is not None and self.grid is not None
        vao = self._program("field", False, False)
        program = vao.program
        self._field_fbo.use()
        self.ctx.viewport = (0, 0, self.grid.columns, self.grid.rows)  # the grid's corner
        # only the texels the last evaluation wrote are non-zero: clear those alone (the
        # whole grid is several times the image's bytes; the moving part is often small)
        if self._written is not None:
            self._field_fbo.clear(0.0, 0.0, 0.0, 0.0, viewport=self._written)
        self._written = self._splat_box()
        self.ubo.bind_to_uniform_block(_BINDING)
        _set(program, "field_origin", (self.grid.origin, self.grid.origin))
        _set(program, "field_step", self.grid.step)
        _set(program, "field_size", (float(self.grid.columns), float(self.grid.rows)))
        if self.controls:
            # one quad per vector over the nodes it reaches, summed by additive blending
            self.ctx.enable(moderngl.BLEND)
            self.ctx.blend_equation = (moderngl.FUNC_ADD, moderngl.FUNC_ADD)  # colour, alpha
            self.ctx.blend_func = moderngl.ONE, moderngl.ONE
            try:
                vao.render(moderngl.TRIANGLE_STRIP, vertices=4, instances=len(self.controls))
            finally:
                self.ctx.disable(moderngl.BLEND)
        self._grid_controls = self.controls

    def render(
        self,
        source: moderngl.Texture,
        target: moderngl.Framebuffer,
        *,
        iterations: int,
        field_step: float | None,
        output_positions: bool = False,
    ) -> None:
        """Warp ``source`` into ``target`` (same size) with the current vectors.

        ``field_step`` is the coarse field grid spacing in pixels, or None to evaluate the
        force sum per pixel. ``output_positions`` writes ``(y, |F(y)|, 0)`` instead of
        colour (``target`` must then be a float target).
        """
        width, height = source.size
        from_texture = field_step is not None
        if from_texture:
            grid = self._ensure_field(width, height, float(field_step))  # type: ignore[arg-type]
        if not output_positions:
            moving, mouth, still = self._ensure_rects(width, height, field_step)
        masked = self._mobility is not None
        if masked and self._mobility.size != (width, height):  # type: ignore[union-attr]
            raise ValueError(
                f"the mobility field is {self._mobility.size}, the image {(width, height)}"  # type: ignore[union-attr]
            )
        two_sided = "mouth" if len(self.mouths) == 1 else "mouths"  # one face or several
        if len(self.mouths) == 1 and from_texture and self.sheet_grid:
            # exactly one mouth open: its side fields from their grid where that is cheaper;
            # several faces sum theirs per pixel (docs/mouth.md, docs/speed.md)
            self.ubo.bind_to_uniform_block(_BINDING)
            self.mouths_ubo.bind_to_uniform_block(_MOUTHS_BINDING)
            if self._ensure_sheets():
                two_sided = "mouthgrid"
        kinds = (
            ["warp"]
            if not self.mouths
            else [two_sided]
            if output_positions
            else ["warp", two_sided]
        )
        if not output_positions and two_sided != "mouths":  # the one-sheet tiles' programs
            counts = zip(_SIDES, self._mouth_split[1:], strict=True)
            kinds += [f"{two_sided}-{side}" for side, n in counts if n]
        vaos = [self._program(kind, from_texture, output_positions, masked) for kind in kinds]
        target.use()
        self.ubo.bind_to_uniform_block(_BINDING)
        if self.mouths:
            self.mouths_ubo.bind_to_uniform_block(_MOUTHS_BINDING)
        source.use(location=0)
        if masked:
            assert self._mobility is not None
            self._mobility.use(location=_UNIT_MOBILITY)
        if from_texture:
            assert self._field_textures is not None
            self._field_textures[0].use(location=1)
            self._field_textures[1].use(location=2)
        for kind, each in zip(kinds, vaos, strict=True):
            program = each.program
            _set(program, "neutral", 0)
            _set(program, "image_size", (float(width), float(height)))
            _set(program, "newton_steps", int(iterations))  # the shader's uniform name
            _set(program, "control_count", len(self.controls))
            if masked:
                _set(program, "mobility_tex", _UNIT_MOBILITY)
            if from_texture:
                assert self._field_textures is not None
                _set(program, "field_d_j0_tex", 1)
                _set(program, "field_j1_tex", 2)
                _set(program, "field_origin", (grid.origin, grid.origin))
                _set(program, "field_step", grid.step)
                # the textures' size: texel (i + 0.5) / size holds node i (the grid fills a
                # corner of textures that may be larger)
                texture_size = self._field_textures[0].size
                _set(program, "field_size", (float(texture_size[0]), float(texture_size[1])))
                _set(program, "field_nodes", (float(grid.columns), float(grid.rows)))
            if kind.partition("-")[0] == two_sided:
                self._set_mouth_uniforms(program)
            if kind.partition("-")[0] == "mouthgrid":
                self.sheets.bind(program)
        vao = vaos[0]
        if output_positions:
            vao.render(moderngl.TRIANGLES, vertices=3)
            return
        if still and source.components == 4 and source.dtype == "f1":
            # the whole image by a blit (a memcpy for RGBA8 to RGBA8), the moving tiles
            # drawn over it
            self.ctx.copy_framebuffer(target, self._source_framebuffer(source))
        elif still:
            copy = self._program("copy", False, False)
            _set(copy.program, "neutral", 0)
            self._draw_rects(copy, moving + mouth, still, (width, height))
        self._count_fbo = self._status_target(target)
        self._count_fbo.use()
        self._draw_rects(vao, 0, moving, (width, height))
        first, split = moving, iter(vaos[1:])
        for count in self._mouth_split if mouth else ():  # general, upper alone, lower alone
            if count:
                self._draw_rects(next(split), first, count, (width, height))
            first += count
        target.use()
        self._counted = None if moving + mouth else 0

    def _ensure_sheets(self) -> bool:
        """The mouth layer's side fields on their grid (evaluated when the layer or its place
        in the Controls block changed); False: the layer needs the per-pixel sum."""
        assert self.mouth is not None
        vao = self._program("sheets", False, False)
        return self.sheets.ensure(
            self.mouth,
            len(self.controls),
            vao.program,
            lambda: vao.render(moderngl.TRIANGLES, vertices=3),
            self._set_mouth_uniforms,
        )

    def _source_framebuffer(self, source: moderngl.Texture) -> moderngl.Framebuffer:
        """A framebuffer around ``source`` to blit from (kept while the texture is)."""
        if self._source_fbo is None or self._source_fbo[0] is not source:
            if self._source_fbo is not None:
                release(self.ctx, self._source_fbo[1])
            self._source_fbo = (source, self.ctx.framebuffer(color_attachments=[source]))
        return self._source_fbo[1]

    def _status_target(self, target: moderngl.Framebuffer) -> moderngl.Framebuffer:
        """A framebuffer of ``target``'s colour texture and the status texture."""
        colour = target.color_attachments[0]
        assert isinstance(colour, moderngl.Texture)
        if self._status is None or self._status.size != colour.size:
            self._release_status()
            self._status = self.ctx.texture(colour.size, 1)
        fbo = self._status_fbos.get(colour)
        if fbo is None:
            if len(self._status_fbos) >= 2:  # the pipeline has two targets at most
                release(self.ctx, *self._status_fbos.values())
                self._status_fbos.clear()
            fbo = self._status_fbos[colour] = self.ctx.framebuffer(
                color_attachments=[colour, self._status]
            )
        return fbo

    def unconverged(self) -> int:
        """How many pixels of the last colour render stopped short of ``|F| < NEWTON_TOLERANCE`` px.

        Those pixels ran out of Newton steps (``iterations``) before the residual met the
        tolerance, even with the damped step (docs/method.md 4.2). Counted on the GPU when
        first asked (an occlusion query over the moving tiles: it waits for the render).
        """
        if self._counted is not None:
            return self._counted
        fbo = self._count_fbo
        assert self._status is not None and fbo is not None
        if self._query is None:
            self._query = self.ctx.query(samples=True)
        vao = self._program("count", False, False)
        self._status.use(location=_UNIT_STATUS)
        _set(vao.program, "status", _UNIT_STATUS)
        mask = fbo.color_mask
        fbo.color_mask = ((False,) * 4,) * 2  # type: ignore[assignment]  # count, no writes
        fbo.use()
        try:
            with self._query:
                moving = self._rect_counts[0] + self._rect_counts[1]
                self._draw_rects(vao, 0, moving, self._status.size)
        finally:
            fbo.color_mask = mask
            fbo.use()
        self._counted = int(self._query.samples)
        return self._counted

    def _ensure_rects(
        self, width: int, height: int, field_step: float | None
    ) -> tuple[int, int, int]:
        """Classify the tiles for the current vectors and upload their rectangles: the
        plain warp's moving tiles, then the two-sided warp's (docs/mouth.md), then the
        still ones."""
        mobility = self.mobility_uploads if self._mobility is not None else None
        key: tuple[object, ...] = (self.controls, self.mouths, width, height, field_step)
        key += (self.tiles, self.tile, self.seam_sides, mobility)
        if key != self._rects_key or self._rects is None:
            shape = (-(-height // self.tile), -(-width // self.tile))
            margin = reach_margin(field_step)
            if self.tiles:
                mask = moving_tiles(self.controls, width, height, margin=margin, tile=self.tile)
            else:
                mask = np.ones(shape, dtype=bool)
            two_sided = np.zeros(shape, dtype=bool)
            for layer in self.mouths:
                two_sided |= mouth_tiles(layer, width, height, margin=margin + 1.0, tile=self.tile)
            if self.mouths:
                if not self.tiles:
                    two_sided[:] = True
            plain = tile_rects(mask & ~two_sided, width, height, self.tile)
            sides, side_tile = np.where(two_sided, BOTH, NONE), self.tile
            if len(self.mouths) == 1 and self.tiles and self.seam_sides:
                sides, side_tile = seam_tile_sides(
                    self.mouths[0], self.controls, two_sided, width, height,
                    tile=self.tile, mobility=self._mobility_data,
                )  # fmt: skip
            split = [tile_rects(sides == c, width, height, side_tile) for c in (BOTH, UPPER, LOWER)]
            split = [r[r[:, 4] > 0] for r in split]
            mouth_rects = np.concatenate(split)
            still = tile_rects(mask | two_sided, width, height, self.tile)
            still = still[still[:, 4] == 0]
            rects = np.concatenate([plain[plain[:, 4] > 0], mouth_rects, still])
            count = len(rects)
            rows = -(-count // RECTS_PER_ROW)
            data = np.zeros((rows * RECTS_PER_ROW, 4), dtype=np.float32)
            data[:count] = rects[:, :4]
            if self._rects is None or self._rects.size[1] < rows:
                release(self.ctx, self._rects)
                self._rects = None
                self._rects = self.ctx.texture((RECTS_PER_ROW, rows), 4, dtype="f4")
                self._rects.filter = (moderngl.NEAREST, moderngl.NEAREST)
            self._rects.write(data.tobytes(), viewport=(0, 0, RECTS_PER_ROW, rows))
            moving = int((plain[:, 4] > 0).sum())
            self._rect_counts = (moving, len(mouth_rects), len(still))
            self._mouth_split = (len(split[0]), len(split[1]), len(split[2]))
            self._rects_key = key
            self.moving = mask | two_sided
        return self._rect_counts

    def _draw_rects(
        self, vao: moderngl.VertexArray, first: int, count: int, size: tuple[int, int]
    ) -> None:
        if count == 0:
            return
        assert self._rects is not None
        self._rects.use(location=_UNIT_RECTS)
        _set(vao.program, "rects", _UNIT_RECTS)
        _set(vao.program, "rect_first", first)
        _set(vao.program, "target_size", (float(size[0]), float(size[1])))
        vao.render(moderngl.TRIANGLE_STRIP, vertices=4, instances=count)

    @property
    def mobility_texture(self) -> moderngl.Texture | None:
        """The protect mask's mobility texture (R32F, read by texel), or None: for a later
        pass that takes the warp's own field (the crease pass)."""
        return self._mobility

    @property
    def field_textures(self) -> tuple[moderngl.Texture, moderngl.Texture] | None:
        """The field textures of the last grid evaluation (``grid``), for a later pass that
        samples the same field (the crease pass); None before the first grid render."""
        return self._field_textures

    def read_field(self) -> tuple[FieldGrid, bytes, bytes]:
        """The last evaluated field grid and its two float textures' bytes (for tests)."""
        assert self.grid is not None and self._field_textures is not None

        grid = self.grid

        def corner(texture: moderngl.Texture) -> bytes:  # the grid's nodes, row by row
            width, height = texture.size
            data = np.frombuffer(texture.read(), np.float32)
            data = data.reshape(height, width, texture.components)
            return data[: grid.rows, : grid.columns].tobytes()

        return (grid, corner(self._field_textures[0]), corner(self._field_textures[1]))

    def _release_field(self) -> None:
        release(self.ctx, self._field_fbo, *(self._field_textures or ()))
        self._field_fbo = None
        self._field_textures = None
        self.grid = None
        self._grid_controls = None

    def release(self) -> None:
        """Release every GL object this pass made."""
        self._release_field()
        release(self.ctx, self._rects)
        # moderngl 5 has no Query.release(): its one query object goes with the context
        self._rects = self._query = None
        self._rects_key = None
        self._release_status()
        release(self.ctx, *(self._interior_textures or ()))
        self._interior_textures = None
        self.interiors = ()
        self.mouths = ()
        self._mouths_key = None
        self.set_mobility(None)
        if self._source_fbo is not None:
            release(self.ctx, self._source_fbo[1])
            self._source_fbo = None
        self.sheets.release()
        self.programs.release()
        release(self.ctx, self.ubo, self.mouths_ubo)

    def _release_status(self) -> None:
        release(self.ctx, *self._status_fbos.values(), self._status)
        self._status_fbos.clear()
        self._status = None
        self._count_fbo = None
        self._counted = 0
