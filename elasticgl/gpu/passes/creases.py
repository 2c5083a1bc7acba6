"""The crease pass: skin folds across the warp's compression (docs/method.md E7).

One fragment program (``creases.frag``) over the tiles the crease map can reach: per output
pixel it finds the skin point by a first-order guess and one Newton step on the field the
warp pass already evaluated (or the exact force sum), takes the forward Jacobian's smaller
singular value and direction there, and shades the warped frame by the fold profile of its
crease-map region. The rest of the frame is a framebuffer blit of the input.

Which tiles: a pixel ``x`` computes only where the map's support holds its first-order skin
point ``y0 = x - d(x)``. On the CPU, ``y0`` is evaluated at the corners of every
:data:`TILE`-pixel tile (:func:`elasticgl.core.reference.displacement`: the force sum, no
cutoff); a tile is drawn when the box of its corners' ``y0``, widened by
:data:`TILE_MARGIN` px (the curvature of ``d`` within a tile, and the field grid's 0.1 px),
meets the support (a summed-area table). Every other pixel's shader would copy: the blit
already did. Of those tiles, the ones whose box also meets the bulge weights' support run
the program with the bulge (``BULGES = 1``: four more field evaluations a pixel, which
software GL pays on every pixel of a program that has them); the others run it without,
which is what the bulge branch leaves them (``b = 0`` at their skin points). The NumPy
reference is :func:`elasticgl.core.creases.crease_layer`.
"""

from __future__ import annotations

from collections.abc import Sequence

import moderngl
import numpy as np

from elasticgl.core.controls import ControlVector
from elasticgl.core.creases import CreaseShading
from elasticgl.core.reference import displacement
from elasticgl.core.tiles import tile_rects
from elasticgl.gpu.context import release
from elasticgl.gpu.shader_loader import ProgramSet, ProgramSource
from elasticgl.gpu.shader_loader import set_uniform as _set
from elasticgl.gpu.passes.warp import WarpPass

_BINDING = 0  # the warp pass's Controls binding
_UNIT_WARPED = 0
_UNIT_MAP = 1
_UNIT_FIELD = 2  # and 3
_UNIT_NORMAL = 4
_UNIT_MOBILITY = 5

#: The variants (FIELD_FROM_TEXTURE, MOBILITY, BULGES), for tests/test_shader_loader.py.
VARIANTS: tuple[tuple[bool, bool, bool], ...] = tuple(
    (from_texture, mobility, bulges)
    for bulges in (True, False)
    for mobility in (False, True)
    for from_texture in (True, False)
)
#: An affine map ``(a, b, c, d, e, f)``: the point (x, y) goes to (a x + b y + c, d x + e y + f).
Affine = tuple[float, float, float, float, float, float]
#: The side of the tiles the pass draws, pixels.
TILE = 16
#: How far (pixels) a tile's skin points may stray from the box of its corners' ones.
TILE_MARGIN = 3.0


def variant_source(key: tuple[bool, bool, bool], capacity: int) -> ProgramSource:
    """The shader files and defines of a variant ``(FIELD_FROM_TEXTURE, MOBILITY, BULGES)``."""
    from_texture, mobility, bulges = key
    defines = {
        "MAX_CONTROLS": capacity,
        "FIELD_FROM_TEXTURE": int(from_texture),
        "MOBILITY": int(mobility),
        "BULGES": int(bulges),
    }
    return "crease_tiles.vert", "creases.frag", defines


def summed_area(support: np.ndarray) -> np.ndarray:
    """int64 (H + 1, W + 1): ``table[y, x]`` counts the True pixels of ``support[:y, :x]``."""
    height, width = support.shape
    table = np.zeros((height + 1, width + 1), dtype=np.int64)
    table[1:, 1:] = np.cumsum(np.cumsum(support, axis=0), axis=1)
    return table


def crease_tiles(
    table: np.ndarray,
    controls: Sequence[ControlVector],
    *,
    tile: int = TILE,
    size: tuple[int, int] | None = None,
    motion: Affine | None = None,
) -> np.ndarray:
    """bool (rows, columns): the ``tile``-pixel tiles of an image whose pixels' first-order
    skin points may lie in the support whose :func:`summed_area` is ``table``.

    ``motion`` (with the image's ``size``, (W, H)): the map is another frame's, the
    image's point p its ``motion`` (p) (:meth:`CreasePass.render`)."""
    return crease_tile_sets(table, controls, tile=tile, size=size, motion=motion)[0]


def crease_tile_sets(
    table: np.ndarray,
    controls: Sequence[ControlVector],
    *,
    tile: int = TILE,
    size: tuple[int, int] | None = None,
    motion: Affine | None = None,
    bulges: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`crease_tiles`, and bool (rows, columns) of those whose skin points may also
    lie in the bulges' support (its :func:`summed_area` ``bulges``, of the map's size;
    None: none)."""
    map_height, map_width = table.shape[0] - 1, table.shape[1] - 1
    width, height = (map_width, map_height) if size is None else size
    rows, columns = -(-height // tile), -(-width // tile)
    needed: np.ndarray = np.zeros((rows, columns), dtype=bool)
    bulging: np.ndarray = np.zeros((rows, columns), dtype=bool)
    # only tiles within reach of the support's bounding box can meet it: a skin point is
    # at most sum(d0) from its pixel (|d| <= sum d0 |F|, |F| <= 1), so the force sum is
    # evaluated at those tiles' corners alone (the same values: it is pointwise)
    filled_rows = np.flatnonzero(np.diff(table[:, -1]))
    filled_columns = np.flatnonzero(np.diff(table[-1, :]))
    if not len(filled_rows):
        return needed, bulging
    fx0, fx1 = float(filled_columns[0]), float(filled_columns[-1] + 1)
    fy0, fy1 = float(filled_rows[0]), float(filled_rows[-1] + 1)
    margin = TILE_MARGIN
    linear = np.eye(2)
    offset = np.zeros(2)
    if motion is not None:  # the support's box in the image, and the map's pixels per pixel
        linear = np.array([[motion[0], motion[1]], [motion[3], motion[4]]], float)
        offset = np.array([motion[2], motion[5]], float)
        box = np.array([[fx0, fy0], [fx1, fy0], [fx0, fy1], [fx1, fy1]])
        back = np.linalg.solve(linear, (box - offset).T).T
        (fx0, fy0), (fx1, fy1) = back.min(axis=0), back.max(axis=0)
        margin = TILE_MARGIN * float(np.sqrt(abs(np.linalg.det(linear)))) + 1.0
    reach = sum(abs(c.d0) for c in controls) + TILE_MARGIN + 1.0
    r0 = max(0, int((fy0 - reach) // tile))
    r1 = min(rows, int((fy1 + reach) // tile) + 1)
    c0 = max(0, int((fx0 - reach) // tile))
    c1 = min(columns, int((fx1 + reach) // tile) + 1)
    if r0 >= r1 or c0 >= c1:
        return needed, bulging
    xs = np.minimum(np.arange(c0, c1 + 1) * tile, width).astype(np.float64)
    ys = np.minimum(np.arange(r0, r1 + 1) * tile, height).astype(np.float64)
    corners = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    skin = corners - displacement(corners, controls)
    if motion is not None:
        skin = skin @ linear.T + offset
    skin = skin.reshape(len(ys), len(xs), 2)
    quads = np.stack([skin[:-1, :-1], skin[:-1, 1:], skin[1:, :-1], skin[1:, 1:]])
    low = np.floor(quads.min(axis=0) - margin).astype(np.int64)
    high = np.ceil(quads.max(axis=0) + margin).astype(np.int64)
    x0 = np.clip(low[..., 0], 0, map_width)
    x1 = np.clip(high[..., 0], 0, map_width)
    y0 = np.clip(low[..., 1], 0, map_height)
    y1 = np.clip(high[..., 1], 0, map_height)

    def meets(t: np.ndarray) -> np.ndarray:
        inside: np.ndarray = t[y1, x1] - t[y0, x1] - t[y1, x0] + t[y0, x0] > 0
        return inside

    needed[r0:r1, c0:c1] = meets(table)
    if bulges is not None:
        bulging[r0:r1, c0:c1] = needed[r0:r1, c0:c1] & meets(bulges)
    return needed, bulging


class CreasePass:
    """Owns the crease programs and the crease-map texture; reads the warp pass's field.

    Parameters
    ----------
    ctx
        The context (not owned).
    warp_pass
        The pass whose Controls buffer and field textures this pass samples.
    """

    def __init__(self, ctx: moderngl.Context, warp_pass: WarpPass) -> None:
        self.ctx = ctx
        self.warp_pass = warp_pass
        self.programs: ProgramSet[tuple[bool, bool, bool]] = ProgramSet(
            ctx,
            lambda key: variant_source(key, warp_pass.capacity),
            make_vertex_array=self._vertex_array,
            keys=VARIANTS,
        )
        self._map: moderngl.Texture | None = None
        self._normal: moderngl.Texture | None = None
        self._support: np.ndarray | None = None  # summed_area of the map's support channel
        self._bulges: np.ndarray | None = None  # and of its bulge weights' (None: no bulge)
        #: draw the tiles without bulges by the program without them (tests turn it off)
        self.bulge_tiles = True
        self._bulging_vertices = 0  # the first vertices are the bulging tiles'
        self._bulging_drawn = True  # whether the bulges were asked for (shading.bulge > 0)
        self._tiles_key: tuple[object, ...] | None = None
        self._vertices: moderngl.Buffer | None = None
        self._vaos: dict[tuple[bool, bool, bool], moderngl.VertexArray] = {}
        self._vertex_count = 0
        self._map_version = 0
        self._fbos: dict[moderngl.Texture, moderngl.Framebuffer] = {}
        #: statistic: how many times a crease map was uploaded
        self.uploads = 0

    def _vertex_array(self, program: moderngl.Program) -> moderngl.VertexArray:
        program["Controls"].binding = _BINDING  # type: ignore[union-attr]
        return self.ctx.vertex_array(program, [])  # a placeholder: tiles get their own

    def _tiles_vao(self, key: tuple[bool, bool, bool]) -> moderngl.VertexArray:
        program = self.programs.program(key)
        vao = self._vaos.get(key)
        if vao is None or vao.program is not program:
            assert self._vertices is not None
            release(self.ctx, vao)
            vao = self._vaos[key] = self.ctx.vertex_array(
                program, [(self._vertices, "2f", "pixel")]
            )
        return vao

    def _ensure_tiles(self, width: int, height: int, motion: Affine | None = None) -> int:
        """Upload the triangles of the tiles the current vectors need; their vertex count."""
        controls = self.warp_pass.controls
        key = (
            controls, self._map_version, width, height, motion,
            self.bulge_tiles, self._bulging_drawn,
        )  # fmt: skip
        if key == self._tiles_key:
            return self._vertex_count
        assert self._support is not None
        # no bulge asked for or none in the map: no tile needs them; tests: every tile
        bulges = self._bulges if self._bulging_drawn else None
        needed, bulging = crease_tile_sets(
            self._support, controls, size=(width, height), motion=motion, bulges=bulges
        )
        if bulges is not None and not self.bulge_tiles:
            bulging = needed
        split = [tile_rects(part, width, height, TILE) for part in (bulging, needed & ~bulging)]
        split = [r[r[:, 4] > 0, :4] for r in split]
        self._bulging_vertices = 6 * len(split[0])
        rects = np.concatenate(split)
        x0, y0, x1, y1 = rects.T
        corners = np.stack([x0, y0, x1, y0, x0, y1, x1, y0, x1, y1, x0, y1], axis=1)
        data = np.ascontiguousarray(corners, dtype=np.float32).reshape(-1, 2)
        if len(data):
            if self._vertices is None or self._vertices.size < data.nbytes:
                release(self.ctx, self._vertices, *self._vaos.values())
                self._vaos.clear()
                self._vertices = self.ctx.buffer(reserve=max(data.nbytes, 4096))
            self._vertices.write(data.tobytes())
        self._vertex_count = len(data)
        self._tiles_key = key
        return self._vertex_count

    @property
    def has_map(self) -> bool:
        """Whether a crease map is set."""
        return self._map is not None

    def set_map(self, crease_map: np.ndarray) -> None:
        """Upload a crease map: float (H, W, 8) ``(w, P_x, P_y, k, theta, g, b, s)`` in
        source pixels (two RGBA32F textures; ``s`` the support the pass computes within)."""
        data = np.asarray(crease_map, dtype=np.float32)
        if data.ndim != 3 or data.shape[2] != 8:
            raise ValueError(f"crease map must have shape (H, W, 8), got {data.shape}")
        height, width = data.shape[:2]
        if self._map is None or self._normal is None or self._map.size != (width, height):
            release(self.ctx, self._map, self._normal)
            self._map = self.ctx.texture((width, height), 4, dtype="f4")
            self._normal = self.ctx.texture((width, height), 4, dtype="f4")
            for texture in (self._map, self._normal):
                texture.filter = (moderngl.LINEAR, moderngl.LINEAR)
                texture.repeat_x = texture.repeat_y = False
        self._map.write(np.ascontiguousarray(data[..., :4]).tobytes())
        self._normal.write(np.ascontiguousarray(data[..., 4:]).tobytes())
        self._support = summed_area(data[..., 7] > 0.0)
        # the shader samples b bilinearly: a skin point within a pixel of a weight sees it
        # (TILE_MARGIN covers that pixel)
        self._bulges = summed_area(data[..., 6] != 0.0) if np.any(data[..., 6]) else None
        self._map_version += 1
        self.uploads += 1

    def clear(self) -> None:
        """Forget the crease map (the pass then copies)."""
        release(self.ctx, self._map, self._normal)
        self._map = self._normal = None
        self._support = self._bulges = None
        self._tiles_key = None

    def _framebuffer(self, texture: moderngl.Texture) -> moderngl.Framebuffer:
        fbo = self._fbos.get(texture)
        if fbo is None:
            if len(self._fbos) >= 4:
                release(self.ctx, *self._fbos.values())
                self._fbos.clear()
            fbo = self._fbos[texture] = self.ctx.framebuffer(color_attachments=[texture])
        return fbo

    def render(
        self,
        image: moderngl.Texture,
        target: moderngl.Framebuffer,
        shading: CreaseShading,
        *,
        field_step: float | None,
        motion: Affine | None = None,
    ) -> None:
        """Shade ``image`` (the warped frame) into ``target`` (same size).

        The warp pass must have rendered this frame's vectors (with the same
        ``field_step``), so its Controls buffer and field are this frame's.

        ``motion``: the map is another frame's (a video shot's first, of any size, its
        centres in its own pixels), moved by a similarity: the image's point p is the
        map's ``motion`` (p); the map's centres are moved back into the image, its
        wavenumbers and angles with them, so the map stays uploaded from frame to frame.
        None: the map is the image's.
        """
        width, height = image.size
        self.ctx.copy_framebuffer(target, self._framebuffer(image))
        if self._map is None or self._normal is None or self._support is None:
            return
        if not self.warp_pass.controls or shading.strength == 0.0:
            return
        if motion is None and self._support.shape != (height + 1, width + 1):
            shape = (self._support.shape[0] - 1, self._support.shape[1] - 1)
            raise ValueError(f"the crease map is {shape}, the image {(height, width)}")
        self._bulging_drawn = shading.bulge * shading.strength > 0.0
        count = self._ensure_tiles(width, height, motion)
        if count == 0:
            return
        from_texture = field_step is not None
        mobility = self.warp_pass.mobility_texture
        parts = ((True, 0, self._bulging_vertices), (False, self._bulging_vertices, count))
        for bulges, first, last in parts:
            n = last - first
            if n == 0:
                continue
            vao = self._tiles_vao((from_texture, mobility is not None, bulges))
            program = vao.program
            target.use()
            self.warp_pass.ubo.bind_to_uniform_block(_BINDING)
            image.use(location=_UNIT_WARPED)
            self._map.use(location=_UNIT_MAP)
            self._normal.use(location=_UNIT_NORMAL)
            _set(program, "warped", _UNIT_WARPED)
            _set(program, "crease_map", _UNIT_MAP)
            _set(program, "crease_normal", _UNIT_NORMAL)
            self._set_motion(program, motion, (float(width), float(height)))
            _set(program, "strength", float(shading.strength))
            _set(program, "depth", float(shading.depth))
            _set(program, "sharpness", float(shading.sharpness))
            _set(program, "profile_mean", shading.profile_mean)
            _set(program, "light", tuple(float(v) for v in shading.light))
            _set(program, "bulge", float(shading.bulge * shading.strength))
            _set(program, "bulge_step", float(shading.bulge_step))
            _set(program, "face_axis", tuple(float(v) for v in shading.axis))
            _set(program, "control_count", len(self.warp_pass.controls))
            _set(program, "target_size", (float(width), float(height)))
            if from_texture:
                grid = self.warp_pass.grid
                textures = self.warp_pass.field_textures
                assert grid is not None and textures is not None
                textures[0].use(location=_UNIT_FIELD)
                textures[1].use(location=_UNIT_FIELD + 1)
                _set(program, "field_d_j0_tex", _UNIT_FIELD)
                _set(program, "field_j1_tex", _UNIT_FIELD + 1)
                _set(program, "field_origin", (grid.origin, grid.origin))
                _set(program, "field_step", grid.step)
                size = textures[0].size
                _set(program, "field_size", (float(size[0]), float(size[1])))
                _set(program, "field_nodes", (float(grid.columns), float(grid.rows)))
            if mobility is not None:
                mobility.use(location=_UNIT_MOBILITY)
                _set(program, "mobility_tex", _UNIT_MOBILITY)
            vao.render(moderngl.TRIANGLES, vertices=n, first=first)

    def _set_motion(
        self, program: moderngl.Program, motion: Affine | None, size: tuple[float, float]
    ) -> None:
        """The uniforms of ``motion`` (:meth:`render`): identity for None."""
        assert self._map is not None
        linear: np.ndarray
        back: np.ndarray
        if motion is None:
            linear, offset, back, back_offset = np.eye(2), np.zeros(2), np.eye(2), np.zeros(2)
            map_size = size
        else:
            linear = np.array([[motion[0], motion[1]], [motion[3], motion[4]]], float)
            offset = np.array([motion[2], motion[5]], float)
            back = np.linalg.inv(linear)  # the map's points -> the image's
            back_offset = -back @ offset
            map_size = (float(self._map.width), float(self._map.height))
        scale = float(np.sqrt(abs(np.linalg.det(back))))
        angle = float(np.arctan2(back[1, 0], back[0, 0]))
        _set(program, "map_linear", tuple(float(v) for v in linear.T.ravel()))  # columns
        _set(program, "map_offset", (float(offset[0]), float(offset[1])))
        _set(program, "map_size", map_size)
        _set(program, "moved_linear", tuple(float(v) for v in back.T.ravel()))
        _set(program, "moved_offset", (float(back_offset[0]), float(back_offset[1])))
        _set(program, "moved_scale", scale)
        _set(program, "moved_angle", angle)

    def reload_shaders(self) -> None:
        """Recompile from the shader files; on a ``ShaderError`` the programs in use stay."""
        self.programs.reload()
        release(self.ctx, *self._vaos.values())
        self._vaos.clear()

    def release(self) -> None:
        """Release every GL object this pass made."""
        release(self.ctx, *self._fbos.values(), *self._vaos.values(), self._vertices)
        self._fbos.clear()
        self._vaos.clear()
        self._vertices = None
        self.clear()
        self.programs.release()
