"""The detail pass: Laplacian-pyramid detail transfer on the GPU (docs/method.md 1.5, E5).

Per frame, from the warped image ``T`` (a texture the pass never reads back):

1. ``G_{l+1}(T) = reduce(G_l(T))`` for ``l < levels`` (``pyramid_reduce.frag``);
2. from the coarsest blended level down, ``D_l = strength * m_l * (L_l(S) - L_l(T)) +
   expand(D_{l+1})`` with ``L_l(T) = G_l(T) - expand(G_{l+1}(T))`` (``detail_blend.frag``),
   and at ``l = 0`` the output ``T + D_0``.

That is the reference's blend-then-collapse (:func:`elasticgl.core.reference.transfer_detail`)
rearranged by linearity: the target's own bands collapse back to ``T``, so only the change
``D`` is carried down, and ``strength = 0`` or an empty mask gives ``T`` exactly.

``D`` is exactly zero away from the mask: each reduce or expand widens a support by 2
pixels of its level, so ``D_0`` vanishes beyond ``2^(levels + 2) + 2`` pixels of the
mask's nonzero pixels. The pass therefore copies ``T`` to the output and runs the blends
(and the reductions of ``T`` they read) only inside that box, scissored level by level
(:func:`working_boxes`); outside it the output is ``T``, as the full computation gives.
The copy is a framebuffer blit, so ``image`` must be a colour texture that can be a
framebuffer attachment (any RGB(A) 8-bit or float texture).

The source's Laplacian bands ``L_l(S)`` and the mask's Gaussian levels ``m_l`` do not change
between frames of an animation; :meth:`DetailPass.set_source` builds them once, on the GPU
(``pyramid_reduce.frag``, ``pyramid_expand.frag``), and keeps them.

Intermediate levels are float render targets: RGBA16F by default (``dtype="f2"``), RGBA32F
with ``dtype="f4"``. Borders are reflect-101 in the shaders and in the reference.
"""

from __future__ import annotations

import moderngl
import numpy as np

from elasticgl.gpu.context import release
from elasticgl.gpu.shader_loader import ProgramSet, ProgramSource
from elasticgl.core.grid import DETAIL_MODES, max_levels, pyramid_shapes

#: Float formats the pass can keep its levels in (moderngl dtype names).
LEVEL_DTYPES = {"f2": np.float16, "f4": np.float32}


Box = tuple[int, int, int, int]  # (x, y, width, height) in pixels of one level

#: Every program the pass uses (all compile at construction), for tests/test_shader_loader.py:
#: ``reduce`` and ``band`` build pyramids, ``blend<HAS_COARSER><FINAL>`` blends a level,
#: ``carry<FINAL>`` a level below ``first_level`` (strength 0: only the change carries down).
VARIANTS: dict[str, ProgramSource] = {
    "reduce": ("fullscreen.vert", "pyramid_reduce.frag", {}),
    "band": ("fullscreen.vert", "pyramid_expand.frag", {}),
    **{
        f"blend{coarser}{final}": (
            "fullscreen.vert",
            "detail_blend.frag",
            {"HAS_COARSER": coarser, "FINAL": final},
        )
        for coarser in (0, 1)
        for final in (0, 1)
    },
    **{
        f"carry{final}": ("fullscreen.vert", "detail_carry.frag", {"FINAL": final})
        for final in (0, 1)
    },
}


def working_boxes(mask: np.ndarray, levels: int) -> tuple[list[Box | None], list[Box | None]]:
    """Where the pass must compute: ``(blend[l] for l <= levels, reduce[l] for l <= levels)``.

    ``blend[l]`` covers the support of ``D_l`` (``l < levels``; ``blend[levels]`` is its
    half-size, for the margins); ``reduce[l]`` is where ``G_l(T)`` must be valid: it holds
    ``blend[l]`` and the expand footprint of ``blend[l - 1]``, and for the reduction from
    ``l`` to ``l + 1`` the 5-tap footprint of ``reduce[l + 1]``, so its margin doubles
    (plus 4) from each level to the next finer one. All None for an empty mask.
    """
    rows = np.flatnonzero(np.any(mask > 0, axis=1))
    cols = np.flatnonzero(np.any(mask > 0, axis=0))
    if len(rows) == 0:
        return [None] * (levels + 1), [None] * (levels + 1)
    extent = (int(cols[0]), int(rows[0]), int(cols[-1]) + 1, int(rows[-1]) + 1)
    return extent_boxes(extent, mask.shape[:2], levels)


def extent_boxes(
    extent: tuple[int, int, int, int], shape: tuple[int, int], levels: int
) -> tuple[list[Box | None], list[Box | None]]:
    """:func:`working_boxes` of a mask whose nonzero pixels lie in ``extent`` (x0, y0, x1,
    y1; x1, y1 exclusive) of a level 0 of ``shape`` (H, W)."""
    height, width = shape
    shapes = pyramid_shapes((height, width), levels)
    margin = 2 ** (levels + 2) + 2
    x0, x1 = extent[0] - margin, extent[2] + margin
    y0, y1 = extent[1] - margin, extent[3] + margin

    def box(l: int, grow: int) -> Box:
        h, w = shapes[l]
        scale = 2**l
        bx0 = min(max(x0 // scale - 1 - grow, 0), w)
        by0 = min(max(y0 // scale - 1 - grow, 0), h)
        bx1 = max(min(-(-x1 // scale) + 1 + grow, w), bx0)
        by1 = max(min(-(-y1 // scale) + 1 + grow, h), by0)
        return (bx0, by0, bx1 - bx0, by1 - by0)

    grow = [0] * (levels + 1)
    grow[levels] = 2
    for l in reversed(range(levels)):
        grow[l] = 2 * grow[l + 1] + 4
    blend = [box(l, 0) for l in range(levels + 1)]
    if min(blend[0][2:]) <= 0 or extent[2] <= extent[0] or extent[3] <= extent[1]:
        return [None] * (levels + 1), [None] * (levels + 1)  # no mask on this level 0
    return [*blend], [box(l, grow[l]) for l in range(levels + 1)]


class DetailPass:
    """Owns the pyramid programs, the cached source/mask pyramids and the per-frame levels.

    Parameters
    ----------
    ctx
        The context to create objects in (not owned).
    dtype
        Float format of the pyramid levels: ``"f2"`` (RGBA16F, default) or ``"f4"``
        (RGBA32F). See ``tests/test_detail_pass.py`` for the error of each.
    """

    def __init__(self, ctx: moderngl.Context, *, dtype: str = "f2") -> None:
        if dtype not in LEVEL_DTYPES:
            raise ValueError(f"dtype must be one of {tuple(LEVEL_DTYPES)}, got {dtype!r}")
        self.ctx = ctx
        self.dtype = dtype
        self.programs: ProgramSet[str] = ProgramSet(ctx, VARIANTS.__getitem__, keys=VARIANTS)
        self.levels = 0
        self.size: tuple[int, int] | None = None  # (width, height) of level 0
        self._source_bands: list[moderngl.Texture] = []  # L_0(S) .. L_{levels-1}(S)
        self._mask_levels: list[moderngl.Texture] = []  # m_0 .. m_{levels-1}
        self._target_levels: list[tuple[moderngl.Texture, moderngl.Framebuffer]] = []  # G_1..
        self._detail_levels: list[tuple[moderngl.Texture, moderngl.Framebuffer]] = []  # D_1..
        self._blend_boxes: list[Box | None] = []
        self._reduce_boxes: list[Box | None] = []
        self._extent: tuple[int, int, int, int] | None = None  # the mask's nonzero pixels
        self._levels_size: tuple[int, int] | None = None  # level 0 of the per-frame levels
        self._drawn: list[Box | None] | None = None  # the blend boxes D was last drawn in
        self._drawn_reduce: list[Box | None] = []  # and the reduce boxes
        # T goes to the output by a framebuffer blit (45x faster than a copy pass on
        # llvmpipe); the framebuffer around the image texture is kept for the next frame
        self._image: moderngl.Texture | None = None
        self._image_fbo: moderngl.Framebuffer | None = None
        #: statistic: how many times the source/mask pyramids were built (tests count it)
        self.builds = 0

    def reload_shaders(self) -> None:
        """Recompile every program from the shader files; swap them in only if all compile.

        The cached source and mask pyramids stay as the old programs built them; call
        :meth:`set_source` again to rebuild them with the new ones.

        Raises
        ------
        ShaderError
            A shader failed; the programs in use are kept, so rendering goes on.
        """
        self.programs.reload()

    def _texture(self, size: tuple[int, int], components: int) -> moderngl.Texture:
        tex = self.ctx.texture(size, components, dtype=self.dtype)
        tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
        tex.repeat_x = tex.repeat_y = False
        return tex

    def _target(self, size: tuple[int, int]) -> tuple[moderngl.Texture, moderngl.Framebuffer]:
        tex = self._texture(size, 4)
        fbo = self.ctx.framebuffer(color_attachments=[tex])
        # a new texture holds whatever memory had, and passes on a working box write only
        # inside it: zeros outside, so a render never depends on what ran before
        fbo.clear(0.0, 0.0, 0.0, 0.0)
        return tex, fbo

    def _draw(
        self,
        key: str,
        target: moderngl.Framebuffer,
        box: Box | None = None,
        **samplers: moderngl.Texture,
    ) -> None:
        vao = self.programs.vao(key)
        target.use()
        for unit, (name, texture) in enumerate(samplers.items()):
            texture.use(location=unit)
            self.programs.set_uniform(key, name, unit)
        if box is not None:
            self.ctx.scissor = box
        try:
            vao.render(moderngl.TRIANGLES, vertices=3)
        finally:
            if box is not None:
                self.ctx.scissor = None

    @property
    def has_source(self) -> bool:
        """Whether :meth:`set_source` has built pyramids to blend with."""
        return self.levels > 0

    def set_source(self, source: np.ndarray, mask: np.ndarray, *, levels: int) -> None:
        """Upload the aligned source and the mask and build their pyramids on the GPU.

        Parameters
        ----------
        source
            uint8 ndarray (H, W, 3) or (H, W, 4) (alpha ignored), aligned to the target.
        mask
            float ndarray (H, W) in [0, 1].
        levels
            How many of the finest levels to blend, 1..``grid.max_levels((H, W))``.
        """
        if not isinstance(source, np.ndarray) or source.dtype != np.uint8:
            raise ValueError(
                f"source must be a uint8 ndarray, got {getattr(source, 'dtype', source)}"
            )
        if source.ndim != 3 or source.shape[2] not in (3, 4):
            raise ValueError(f"source must have shape (H, W, 3), got {source.shape}")
        height, width = source.shape[:2]
        mask = np.asarray(mask)
        if mask.shape != (height, width) or not np.issubdtype(mask.dtype, np.floating):
            raise ValueError(
                f"mask must be a float ndarray of shape {(height, width)}, got "
                f"{mask.dtype} {mask.shape}"
            )
        if not (np.all(np.isfinite(mask)) and mask.min() >= 0.0 and mask.max() <= 1.0):
            raise ValueError("mask values must be finite and in [0, 1]")
        limit = max_levels((height, width))
        if isinstance(levels, bool) or not isinstance(levels, (int, np.integer)):
            raise ValueError(f"levels must be an integer, got {levels!r}")
        if not 1 <= levels <= limit:
            raise ValueError(
                f"levels must be 1..{limit} for a {width}x{height} image, got {levels}"
            )
        self._release_cache()
        shapes = pyramid_shapes((height, width), levels)
        sizes = [(w, h) for h, w in shapes]
        rgb = np.ascontiguousarray(source[..., :3])
        g0 = self.ctx.texture((width, height), 3, rgb, alignment=1)
        gauss = [g0]
        scratch: list[moderngl.Framebuffer] = []
        self._ensure_levels((width, height), levels)
        self._blend_boxes, self._reduce_boxes = working_boxes(mask, levels)
        rows = np.flatnonzero(np.any(mask > 0, axis=1))
        cols = np.flatnonzero(np.any(mask > 0, axis=0))
        self._extent = (
            (int(cols[0]), int(rows[0]), int(cols[-1]) + 1, int(rows[-1]) + 1)
            if len(rows)
            else None
        )
        try:
            for size in sizes[1:]:  # G_1(S) .. G_levels(S)
                tex, fbo = self._target(size)
                scratch.append(fbo)
                self._draw("reduce", fbo, fine=gauss[-1])
                gauss.append(tex)
            for l in range(levels):  # L_l(S) = G_l(S) - expand(G_{l+1}(S))
                tex, fbo = self._target(sizes[l])
                scratch.append(fbo)
                self._draw("band", fbo, base=gauss[l], coarse=gauss[l + 1])
                self._source_bands.append(tex)
            # m_0 is the mask as given, in float32 (exact; no float16 underflow)
            m0 = self.ctx.texture((width, height), 1, dtype="f4")
            m0.filter = (moderngl.NEAREST, moderngl.NEAREST)
            m0.write(np.ascontiguousarray(mask, dtype=np.float32).tobytes())
            self._mask_levels.append(m0)
            for size in sizes[1:levels]:  # m_1 .. m_{levels-1}
                tex = self._texture(size, 1)
                fbo = self.ctx.framebuffer(color_attachments=[tex])
                scratch.append(fbo)
                self._draw("reduce", fbo, fine=self._mask_levels[-1])
                self._mask_levels.append(tex)
        finally:
            release(self.ctx, *scratch, *gauss)
        self.levels = levels
        for tex in (*self._source_bands, *self._mask_levels):  # sampled between texels
            tex.filter = (moderngl.LINEAR, moderngl.LINEAR)  # when moved (render's motion)
        self.size = (width, height)
        self.builds += 1

    def _ensure_levels(self, size: tuple[int, int], levels: int) -> None:
        """The per-frame levels ``G_1(T) ..`` and ``D_1 ..`` for a level 0 of ``size``
        (made again only for a new size or level count)."""
        if self._levels_size == size and len(self._target_levels) == levels:
            return
        for tex, fbo in (*self._target_levels, *self._detail_levels):
            release(self.ctx, fbo, tex)
        sizes = [(w, h) for h, w in pyramid_shapes((size[1], size[0]), levels)]
        # G_l(T) and D_l are only drawn inside their boxes; _target zeroes new textures,
        # which hold whatever memory they get, so reads near a box edge see no stale values
        self._target_levels = [self._target(one) for one in sizes[1:]]
        self._detail_levels = [self._target(one) for one in sizes[1:levels]]
        self._levels_size = size
        self._drawn = None

    def render(
        self,
        image: moderngl.Texture,
        target: moderngl.Framebuffer,
        *,
        strength: float = 1.0,
        mode: str = "rgb",
        first_level: int = 0,
        motion: tuple[float, float, float, float, float, float] | None = None,
    ) -> None:
        """Blend the cached source detail into ``image`` and draw the result into ``target``.

        ``image`` (the warped frame, any colour texture of the source's size) is read on
        the GPU only; ``target`` gets ``T + D_0`` with ``image``'s alpha. Levels below
        ``first_level`` are drawn with strength 0: they only carry the coarser change down.

        ``motion`` ``(a, b, c, d, e, f)`` says the cached source and mask belong to
        another frame (a video shot's first): the point ``(x, y)`` of ``image`` (pixels,
        origin top-left) is their point ``(a x + b y + c, d x + e y + f)``; ``image`` may
        then have any size. Each level's bands and mask are sampled there (bilinear, 0
        beyond them), so a layer moved with the head needs no upload and no pyramid build
        per frame. None: the same pixels (texel for texel, as without a motion).
        """
        if not self.has_source:
            raise RuntimeError("no detail source: call set_source() first")
        if motion is None and image.size != self.size:
            raise ValueError(
                f"the detail source is {self.size[0]}x{self.size[1]} but the image is "  # type: ignore[index]
                f"{image.size[0]}x{image.size[1]}; align it to the image first"
            )
        if mode not in DETAIL_MODES:
            raise ValueError(f"mode must be one of {DETAIL_MODES}, got {mode!r}")
        if not 0 <= first_level < self.levels:
            raise ValueError(f"first_level must be 0..{self.levels - 1}, got {first_level}")
        self._ensure_levels(image.size, self.levels)
        if motion is None:
            blend, reduce = self._blend_boxes, self._reduce_boxes
        else:
            blend, reduce = self._moved_boxes(image.size, motion)
        if blend != self._drawn:  # D_l must be 0 beyond this frame's boxes
            for _, fbo in self._detail_levels:
                fbo.clear(0.0, 0.0, 0.0, 0.0)
            self._drawn = blend
        self._drawn_reduce = reduce
        gauss = [image] + [tex for tex, _ in self._target_levels]
        self.ctx.copy_framebuffer(target, self._framebuffer_of(image))  # T, exactly

        if blend[0] is None:
            return  # an empty mask: T exactly
        for l in range(self.levels):  # G_{l+1}(T) = reduce(G_l(T))
            self._draw("reduce", self._target_levels[l][1], reduce[l + 1], fine=gauss[l])
        for l in reversed(range(self.levels)):
            coarser = int(l < self.levels - 1)
            final = int(l == 0)
            samplers = {
                "target_level": gauss[l],
                "target_coarser": gauss[l + 1],
                "source_band": self._source_bands[l],
                "mask_level": self._mask_levels[l],
            }
            if coarser:
                samplers["detail_coarser"] = self._detail_levels[l][0]
            out = target if final else self._detail_levels[l - 1][1]
            if l >= first_level:
                key = f"blend{coarser}{final}"
                self.programs.set_uniform(key, "strength", float(strength))
                self.programs.set_uniform(key, "luma", int(mode == "luma"))
                self._set_motion(key, motion, l)
            else:  # strength 0 (a level below the coarsest blended one has a coarser)
                key = f"carry{final}"
                samplers = {k: samplers[k] for k in ("target_level", "detail_coarser")}
            self._draw(key, out, blend[l], **samplers)

    def _set_motion(
        self, key: str, motion: tuple[float, float, float, float, float, float] | None, l: int
    ) -> None:
        """The blend's map from its level-``l`` texels to the cached levels' (texel ``i``
        of level ``l`` is the point ``2^l i + 0.5`` of level 0)."""
        if motion is None:
            self.programs.set_uniform(key, "moved", 0)
            return
        a, b, c, d, e, f = (float(v) for v in motion)
        scale = 2.0**l
        offset = ((a * 0.5 + b * 0.5 + c - 0.5) / scale, (d * 0.5 + e * 0.5 + f - 0.5) / scale)
        self.programs.set_uniform(key, "moved", 1)
        self.programs.set_uniform(key, "source_linear", (a, d, b, e))  # column-major
        self.programs.set_uniform(key, "source_offset", offset)

    def _moved_boxes(
        self, size: tuple[int, int], motion: tuple[float, float, float, float, float, float]
    ) -> tuple[list[Box | None], list[Box | None]]:
        """The working boxes of an image of ``size`` whose mask is the cached one seen
        through ``motion``: its nonzero pixels' box mapped back into the image."""
        if self._extent is None:
            return [None] * (self.levels + 1), [None] * (self.levels + 1)
        a, b, c, d, e, f = (float(v) for v in motion)
        linear = np.array([[a, b], [d, e]])
        x0, y0, x1, y1 = self._extent
        corners = np.array([[x0, y0], [x1, y0], [x0, y1], [x1, y1]], float)
        back = np.linalg.solve(linear, (corners - (c, f)).T).T  # bilinear: a pixel more
        lo = np.floor(back.min(axis=0)).astype(int) - 1
        hi = np.ceil(back.max(axis=0)).astype(int) + 1
        extent = (int(lo[0]), int(lo[1]), int(hi[0]), int(hi[1]))
        return extent_boxes(extent, (size[1], size[0]), self.levels)

    def read_level(self, kind: str, level: int) -> np.ndarray:
        """A cached or last-frame pyramid level as float32 (h, w, C), for tests.

        ``kind``: ``"source_band"`` (``L_l(S)``, l < levels), ``"mask"`` (``m_l``, l < levels,
        C = 1), ``"target"`` (``G_l(T)``, 1 <= l <= levels; computed only inside
        :meth:`target_box`) or ``"detail"`` (``D_l``, 1 <= l < levels). Values are in
        [0, 1] units (the image's 255 is 1).
        """
        tables = {
            "source_band": (self._source_bands, 0),
            "mask": (self._mask_levels, 0),
            "target": ([tex for tex, _ in self._target_levels], 1),
            "detail": ([tex for tex, _ in self._detail_levels], 1),
        }
        if kind not in tables:
            raise ValueError(f"kind must be one of {tuple(tables)}, got {kind!r}")
        textures, first = tables[kind]
        if not first <= level < first + len(textures):
            raise ValueError(f"{kind} level {level} is not kept (levels = {self.levels})")
        tex = textures[level - first]
        data = np.frombuffer(tex.read(), dtype=LEVEL_DTYPES[tex.dtype])
        width, height = tex.size
        return data.reshape(height, width, tex.components).astype(np.float32)

    def _framebuffer_of(self, image: moderngl.Texture) -> moderngl.Framebuffer:
        if image is not self._image or self._image_fbo is None:
            release(self.ctx, self._image_fbo)
            self._image_fbo = self.ctx.framebuffer(color_attachments=[image])
            self._image = image
        return self._image_fbo

    def target_box(self, level: int) -> tuple[slice, slice] | None:
        """(rows, columns) of level ``level`` where ``G_l(T)`` is computed; None if nowhere."""
        box = (self._drawn_reduce or self._reduce_boxes)[level]
        if box is None:
            return None
        x, y, w, h = box
        return slice(y, y + h), slice(x, x + w)

    def _release_cache(self) -> None:
        release(self.ctx, *self._source_bands, *self._mask_levels)
        for tex, fbo in (*self._target_levels, *self._detail_levels):
            release(self.ctx, fbo, tex)
        self._source_bands = []
        self._mask_levels = []
        self._target_levels = []
        self._detail_levels = []
        self._blend_boxes = []
        self._reduce_boxes = []
        self._extent = None
        self._levels_size = None
        self._drawn = None
        self._drawn_reduce = []
        self.levels = 0
        self.size = None

    def clear(self) -> None:
        """Drop the cached source and mask pyramids (the programs stay)."""
        self._release_cache()

    def release(self) -> None:
        """Release every GL object this pass made."""
        self._release_cache()
        release(self.ctx, self._image_fbo)
        self._image = self._image_fbo = None
        self.programs.release()
