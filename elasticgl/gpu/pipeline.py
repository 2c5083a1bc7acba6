"""The pipeline: composes the passes over one image. It never creates a context.

Passes: the warp (docs/method.md 1.3, E2), then, when a detail source is set, the
Laplacian-pyramid detail transfer (1.5, E5) on the warped frame, then, when a crease layer
is asked for, the creases and bulges of the warp's strain (E7), all on the GPU.

The same pipeline serves the headless :class:`elasticgl.Renderer`, the preview window
and video export; each hands it the context it owns.

The pipeline is the one owner of what is on the GPU: :meth:`Pipeline.set_image` uploads
only an image that differs from the one the source texture holds, :meth:`Pipeline.use_detail`
uploads a prepared detail and builds its pyramids only for a new one, and
:meth:`Pipeline.render_frame` is the per-frame call (image, vectors, prepared detail, detail
strength) that the renderer, animation and the window all make. Callers never keep their
own copy of that decision.

The detail arrives prepared (:class:`elasticgl.core.detail.PreparedDetail`: aligned,
gain-equalised, masked on the CPU, by :mod:`elasticgl.face`), and so do the creases
(:class:`elasticgl.core.creases.PreparedCreases`: the crease map and the shading); nothing
here does face work.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import moderngl
import numpy as np

from elasticgl.core.creases import CreaseShading, PreparedCreases
from elasticgl.core.detail import PreparedDetail
from elasticgl.core.controls import (
    DEFAULT_NEWTON_STEPS,
    ControlVector,
    FieldStep,
    resolve_field_step,
)
from elasticgl.errors import UserError
from elasticgl.gpu.gl import max_texture_size, release
from elasticgl.gpu.passes import DetailPass, WarpPass
from elasticgl.gpu.passes.creases import CreasePass
from elasticgl.gpu.passes.detail_ratio import RatioPass
from elasticgl.core.grid import DETAIL_MODES
from elasticgl.core.mouths import as_layers

if TYPE_CHECKING:
    from elasticgl.core.mouth import InteriorSource, MouthInterior, MouthLayer


class Pipeline:
    """Owns the image texture, the output target and the passes, in a context it is given."""

    def __init__(self, ctx: moderngl.Context) -> None:
        self.ctx = ctx
        self.warp_pass = WarpPass(ctx)
        self.source: moderngl.Texture | None = None
        self.output: moderngl.Texture | None = None
        self.output_fbo: moderngl.Framebuffer | None = None
        self._positions: moderngl.Texture | None = None
        self._positions_fbo: moderngl.Framebuffer | None = None
        self.components = 4
        self._image: np.ndarray | None = None  # a read-only copy of what `source` holds
        self._rgba: np.ndarray | None = None  # scratch: an RGB image with alpha 255 added
        #: statistic: how many times image data went to the GPU (tests and benches count it)
        self.uploads = 0
        self.detail_pass: DetailPass | None = None  # made on the first set_detail()
        # the ratio-image detail (docs/method.md E8), made on the first set_ratio_detail()
        self.ratio_pass: RatioPass | None = None
        self.detail_transfer = "bands"  # which of the two passes holds the detail
        self.detail_mode = "rgb"
        self.detail_first_level = 0
        self._detail_strength = 1.0
        self._warped: moderngl.Texture | None = None  # the warp's output when detail follows
        self._warped_fbo: moderngl.Framebuffer | None = None
        # the prepared detail the detail pass holds, if any (kept, not only its id, so that
        # its id cannot be reused meanwhile)
        self._detail_held: PreparedDetail | None = None
        #: statistic: how many times a detail source was uploaded (:meth:`set_detail`)
        self.detail_uploads = 0
        self._last_iterations: int | None = None  # Newton steps of the last warp, if any
        self.crease_pass: CreasePass | None = None  # made on the first set_creases()
        self._creased: moderngl.Texture | None = None  # the detail's output when creases follow
        self._creased_fbo: moderngl.Framebuffer | None = None
        # the prepared creases whose map the crease pass holds (kept, not only its id)
        self._creases_held: PreparedCreases | None = None
        #: statistic: how many times a crease map was uploaded (:meth:`set_creases`)
        self.crease_uploads = 0
        # the mouth interiors made for (source, image upload), one per face, kept
        # (set_controls)
        self._interiors: list[tuple[InteriorSource, int, MouthInterior]] = []

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) of the current image."""
        if self.source is None:
            raise RuntimeError("no image: call set_image() first")
        return self.source.size

    def check_image(self, image: np.ndarray) -> None:
        """Raise for arrays the pipeline cannot take (dtype, shape, size)."""
        if not isinstance(image, np.ndarray) or image.dtype != np.uint8:
            raise ValueError(
                f"image must be a uint8 ndarray, got {getattr(image, 'dtype', image)!r}"
            )
        if image.ndim != 3 or image.shape[2] not in (3, 4):
            raise ValueError(f"image must have shape (H, W, 3) or (H, W, 4), got {image.shape}")
        if image.shape[0] == 0 or image.shape[1] == 0:
            raise ValueError(f"image is empty: shape {image.shape} (H and W must be >= 1)")
        limit = max_texture_size(self.ctx)
        height, width = image.shape[:2]
        if max(width, height) > limit:
            raise UserError(
                f"image {width}x{height} is larger than this GPU's GL_MAX_TEXTURE_SIZE "
                f"({limit}x{limit}); scale it down"
            )

    def set_image(self, image: np.ndarray) -> None:
        """Make ``image`` (uint8 (H, W, 3|4)) the neutral texture; upload only on a change.

        The change test is exact: ``image`` is compared, element for element, with a
        private read-only copy of the last upload (``np.array_equal``: about half the cost
        of the upload it saves on llvmpipe). Identity alone would miss an array edited in
        place, and a sampled fingerprint would miss a small edit, so neither is used. The
        copy costs the memory of one more image.
        """
        self.check_image(image)
        kept = self._image
        if (
            kept is not None
            and self.source is not None
            and kept.shape == image.shape
            and np.array_equal(kept, image)
        ):
            return
        height, width, components = image.shape
        if components == 3:
            # RGB goes up as RGBA (alpha 255, what sampling RGB gives): the warp pass then
            # copies the tiles no vector reaches by a framebuffer blit, a memcpy on llvmpipe
            # (RGB to RGBA blits convert texel by texel, as slow as a copy pass)
            if self._rgba is None or self._rgba.shape[:2] != (height, width):
                self._rgba = np.empty((height, width, 4), np.uint8)
                self._rgba[..., 3] = 255
            self._rgba[..., :3] = image
            data = self._rgba
        else:
            data = np.ascontiguousarray(image)
        if self.source is None or self.source.size != (width, height):
            self._release_image()
            self.source = self.ctx.texture((width, height), 4, data, alignment=1)
            self.source.filter = (moderngl.LINEAR, moderngl.LINEAR)
            self.source.repeat_x = self.source.repeat_y = False
            self.output = self.ctx.texture((width, height), 4)
            self.output.repeat_x = self.output.repeat_y = False
            self.output_fbo = self.ctx.framebuffer(color_attachments=[self.output])
        else:
            self.source.write(data, alignment=1)
        if kept is not None and kept.shape == image.shape:
            kept.flags.writeable = True
            np.copyto(kept, image)
        else:
            kept = np.array(image, copy=True)
        kept.flags.writeable = False
        self._image = kept
        self.components = components
        self.uploads += 1

    def set_controls(
        self,
        controls: Sequence[ControlVector],
        mouth: MouthLayer | Sequence[MouthLayer] | None = None,
    ) -> None:
        """Set the control vectors and the mouth layers, one per face (uploaded only when
        they change).

        A layer without an interior gets its source's, made for the current image once
        (kept while the source and the image are the same; a drag or an animation that
        only rescales the layer reuses it).
        """
        layers = tuple(
            layer.with_interior(self._mouth_interior(layer.source))
            if layer.interior is None and layer.source is not None and layer.opens
            else layer
            for layer in as_layers(mouth)
        )
        kept = {id(layer.source) for layer in layers}
        self._interiors = [one for one in self._interiors if id(one[0]) in kept]
        self.warp_pass.set_controls(controls, layers)

    def _mouth_interior(self, source: InteriorSource) -> MouthInterior:
        for held, upload, interior in self._interiors:  # which upload `source` holds
            if held is source and upload == self.uploads:
                return interior
        if self._image is None:
            raise RuntimeError("no image: call set_image() before a mouth layer")
        self._interiors = [one for one in self._interiors if one[0] is not source]
        made = source.prepare(self._image)
        self._interiors.append((source, self.uploads, made))
        return made

    @property
    def has_detail(self) -> bool:
        """Whether a detail source is set (see :meth:`set_detail`, :meth:`set_ratio_detail`)."""
        if self.detail_transfer == "ratio":
            return self.ratio_pass is not None and self.ratio_pass.has_source
        return self.detail_pass is not None and self.detail_pass.has_source

    @property
    def detail_strength(self) -> float:
        """The detail weight; set it per frame (E6) without rebuilding the cached pyramids."""
        return self._detail_strength

    @detail_strength.setter
    def detail_strength(self, strength: float) -> None:
        strength = float(strength)
        if not (strength >= 0.0 and strength != float("inf")):
            raise ValueError(f"detail strength must be finite and >= 0, got {strength!r}")
        self._detail_strength = strength

    def set_detail(
        self,
        source: np.ndarray | None,
        mask: np.ndarray | None,
        *,
        levels: int = 1,
        mode: str = "rgb",
        strength: float = 1.0,
        first_level: int = 0,
    ) -> None:
        """Set (or with ``None, None`` clear) the detail the second pass blends in.

        Parameters
        ----------
        source
            uint8 ndarray (H, W, 3), already aligned to the image (:mod:`elasticgl.face.detail`).
        mask
            float ndarray (H, W) in [0, 1].
        levels, mode, strength, first_level
            As :func:`elasticgl.core.reference.transfer_detail`.

        The source's Laplacian and the mask's Gaussian pyramids are built on the GPU here,
        once, and reused by every :meth:`render` until the next ``set_detail``. Prefer
        :meth:`use_detail`, which calls this only for a new prepared detail.
        """
        self._detail_held = None  # whatever was prepared, the pass now holds this
        if self.ratio_pass is not None:
            self.ratio_pass.clear()
        self.detail_transfer = "bands"
        if source is None and mask is None:
            if self.detail_pass is not None:
                self.detail_pass.clear()
            return
        if source is None or mask is None:
            raise ValueError("give both a detail source and a mask, or neither (to clear)")
        if mode not in DETAIL_MODES:
            raise ValueError(f"mode must be one of {DETAIL_MODES}, got {mode!r}")
        if isinstance(first_level, bool) or not 0 <= int(first_level) < int(levels):
            raise ValueError(f"first_level must be 0..levels - 1, got {first_level!r}")
        self.detail_strength = strength
        if self.detail_pass is None:
            self.detail_pass = DetailPass(self.ctx)
        self.detail_pass.set_source(source, mask, levels=levels)
        self.detail_mode = mode
        self.detail_first_level = int(first_level)
        self.detail_uploads += 1

    def set_ratio_detail(
        self, ratio: np.ndarray, mask: np.ndarray, *, strength: float = 1.0
    ) -> None:
        """Make the ratio image the detail (docs/method.md E8): ``ratio`` the log ratio
        ``q`` and ``mask`` ``m`` (float (H, W)); each frame is multiplied by
        ``exp(strength m q)``. Clears a band detail. Prefer :meth:`use_detail`."""
        self._detail_held = None
        if self.detail_pass is not None:
            self.detail_pass.clear()
        self.detail_strength = strength
        if self.ratio_pass is None:
            self.ratio_pass = RatioPass(self.ctx)
        self.ratio_pass.set_ratio(ratio, mask)
        self.detail_transfer = "ratio"
        self.detail_uploads += 1

    @property
    def has_creases(self) -> bool:
        """Whether a crease map is set (see :meth:`set_creases`)."""
        return self.crease_pass is not None and self.crease_pass.has_map

    def set_creases(self, crease_map: np.ndarray | None) -> None:
        """Set (or with ``None`` clear) the crease map of docs/method.md E7: float
        (H, W, 8) ``(w, P_x, P_y, k, theta, g, b, s)`` in pixels of the image
        (:func:`elasticgl.face.creases.crease_map`). Prefer :meth:`use_creases`."""
        self._creases_held = None
        if crease_map is None:
            if self.crease_pass is not None:
                self.crease_pass.clear()
            return
        if self.crease_pass is None:
            self.crease_pass = CreasePass(self.ctx, self.warp_pass)
        self.crease_pass.set_map(crease_map)
        self.crease_uploads += 1

    def use_creases(self, creases: PreparedCreases) -> CreaseShading:
        """Make the prepared ``creases`` the crease layer: its map uploaded only when it is
        not the one the crease pass holds (compared by identity: a
        :class:`~elasticgl.core.creases.PreparedCreases` is frozen, its map read-only).
        Returns its shading. Another PreparedCreases of the same map (a video shot's, at
        each frame's strength) is not uploaded again."""
        if not isinstance(creases, PreparedCreases):
            raise TypeError(f"creases must be PreparedCreases, got {type(creases).__name__}")
        held = self._creases_held
        if held is None or creases.map is not held.map or not self.has_creases:
            self.set_creases(creases.map)
            self._creases_held = creases
        return creases.shading

    def use_detail(self, detail: PreparedDetail) -> None:
        """Make the prepared ``detail`` the detail source: uploaded, and its pyramids built,
        only when it is not the one the detail pass holds (compared by identity: a
        :class:`~elasticgl.core.detail.PreparedDetail` is frozen and its arrays read-only).
        The mode and first level are its own; the strength is set per frame
        (:attr:`detail_strength`, :meth:`render_frame`)."""
        if not isinstance(detail, PreparedDetail):
            raise TypeError(f"detail must be a PreparedDetail, got {type(detail).__name__}")
        if detail.transfer == "ratio":
            if detail is not self._detail_held or not self.has_detail:
                assert detail.ratio is not None
                self.set_ratio_detail(detail.ratio, detail.mask, strength=self._detail_strength)
                self._detail_held = detail
            return
        if detail is not self._detail_held or not self.has_detail:
            self.set_detail(
                detail.source,
                detail.mask,
                levels=detail.levels,
                mode=detail.mode,
                strength=self._detail_strength,
                first_level=detail.first_level,
            )
            self._detail_held = detail
        self.detail_mode = detail.mode
        self.detail_first_level = detail.first_level

    def render_frame(
        self,
        image: np.ndarray,
        controls: Sequence[ControlVector],
        *,
        detail: PreparedDetail | None = None,
        detail_strength: float = 1.0,
        iterations: int | None = None,
        field_step: FieldStep = "auto",
        mouth: MouthLayer | Sequence[MouthLayer] | None = None,
        mobility: np.ndarray | None = None,
        creases: PreparedCreases | None = None,
        detail_motion: tuple[float, float, float, float, float, float] | None = None,
        creases_motion: tuple[float, float, float, float, float, float] | None = None,
    ) -> moderngl.Texture:
        """One frame: warp ``image`` by ``controls``, blend ``detail`` in and fold the
        ``creases`` (docs/method.md E7); no readback.

        The per-frame call of every user of the pipeline: the image is uploaded, and the
        prepared detail, only when they changed (:meth:`set_image`, :meth:`use_detail`);
        the vectors only when they changed. ``detail`` is prepared for ``image`` (its
        :attr:`~elasticgl.core.detail.PreparedDetail.shape` is the image's);
        ``detail_strength`` is the blend weight; ``detail=None`` renders the warp alone (a
        held detail is kept for later frames). ``mobility`` (float (H, W) in [0, 1], the
        protect mask, docs/method.md 4.12) multiplies the displacement; None: none.
        ``creases`` (prepared for ``image``, by :mod:`elasticgl.face.creases`) adds the
        crease pass; None or strength 0 skips it, so the frame is the same, bit for bit.
        ``detail_motion`` (a, b, c, d, e, f): ``detail`` is another frame's (a video shot's
        first, of any size), and ``image``'s point (x, y) is its (a x + b y + c,
        d x + e y + f) (:meth:`DetailPass.render <elasticgl.gpu.passes.detail.DetailPass.render>`):
        it stays uploaded from frame to frame. ``creases_motion`` the same for ``creases``
        (a similarity: :meth:`CreasePass.render <elasticgl.gpu.passes.creases.CreasePass.render>`).
        Returns the output texture.
        """
        self.set_image(image)
        self.warp_pass.set_mobility(mobility)
        if detail is not None:
            if detail_motion is not None and detail.transfer == "ratio":
                raise ValueError("detail_motion takes a band detail, not a ratio image")
            if detail_motion is None and detail.shape != image.shape[:2]:
                raise ValueError(
                    f"the detail was prepared for {detail.shape[1]}x{detail.shape[0]}, "
                    f"the image is {image.shape[1]}x{image.shape[0]}"
                )
            self.use_detail(detail)
            self.detail_strength = detail_strength
        shading = None
        if creases is not None and creases.shading.strength > 0.0:
            if creases_motion is None and creases.shape != image.shape[:2]:
                raise ValueError(
                    f"the creases were prepared for {creases.shape[1]}x{creases.shape[0]}, "
                    f"the image is {image.shape[1]}x{image.shape[0]}"
                )
            shading = self.use_creases(creases)
        self.set_controls(controls, mouth)
        return self.render(
            iterations=iterations,
            field_step=field_step,
            detail=detail is not None,
            creases=shading,
            detail_motion=detail_motion,
            creases_motion=creases_motion,
        )

    def _ensure_creased(
        self, size: tuple[int, int]
    ) -> tuple[moderngl.Texture, moderngl.Framebuffer]:
        if self._creased is None or self._creased.size != size:
            release(self.ctx, self._creased_fbo, self._creased)
            self._creased = self.ctx.texture(size, 4)
            self._creased.repeat_x = self._creased.repeat_y = False
            self._creased_fbo = self.ctx.framebuffer(color_attachments=[self._creased])
        assert self._creased_fbo is not None
        return self._creased, self._creased_fbo

    def _ensure_warped(
        self, size: tuple[int, int]
    ) -> tuple[moderngl.Texture, moderngl.Framebuffer]:
        if self._warped is None or self._warped.size != size:
            self._release_warped()
            self._warped = self.ctx.texture(size, 4)
            self._warped.repeat_x = self._warped.repeat_y = False
            self._warped_fbo = self.ctx.framebuffer(color_attachments=[self._warped])
        assert self._warped_fbo is not None
        return self._warped, self._warped_fbo

    def reset_state(self) -> None:
        """Put the fixed-function state the passes assume: no blending, depth test, face
        culling or scissor. The context is handed in (a window may draw a UI with blending
        in between), so the pipeline sets it rather than trusting it."""
        self.ctx.disable(moderngl.BLEND | moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        self.ctx.scissor = None

    def render(
        self,
        *,
        iterations: int | None = None,
        field_step: FieldStep = "auto",
        warp: bool = True,
        detail: bool = True,
        creases: CreaseShading | None = None,
        detail_motion: tuple[float, float, float, float, float, float] | None = None,
        creases_motion: tuple[float, float, float, float, float, float] | None = None,
    ) -> moderngl.Texture:
        """Run the passes into the output texture and return it (no readback).

        ``warp=False`` skips the warp (the image goes to the detail pass as it is; needs a
        detail source); ``detail=False`` skips the detail pass even when one is set.
        ``creases`` shades the folds of docs/method.md E7 onto the warped (and detailed)
        frame when a crease map is set (:meth:`set_creases`); ``None`` or strength 0 skips
        the crease pass, so the frame is the same, bit for bit, as without one.
        ``detail_motion`` (a band detail only) and ``creases_motion`` as
        :meth:`render_frame`.
        """
        if self.source is None or self.output_fbo is None or self.output is None:
            raise RuntimeError("no image: call set_image() first")
        use_detail = detail and self.has_detail
        if not warp and not use_detail:
            raise ValueError("render(warp=False) needs a detail source: call set_detail()")
        use_creases = warp and creases is not None and creases.strength > 0.0 and self.has_creases
        self.reset_state()
        image = self.source
        self._last_iterations = None
        final = self.output_fbo
        creased: moderngl.Texture | None = None
        if use_creases:
            creased, final = self._ensure_creased(self.source.size)
        field = resolve_field_step(field_step, self.warp_pass.controls)
        if warp:
            target = final
            if use_detail:
                image, target = self._ensure_warped(self.source.size)
            steps = DEFAULT_NEWTON_STEPS if iterations is None else int(iterations)
            self.warp_pass.render(self.source, target, iterations=steps, field_step=field)
            self._last_iterations = steps
        if use_detail and self.detail_transfer == "ratio":
            assert self.ratio_pass is not None
            self.ratio_pass.render(image, final, strength=self._detail_strength)
        elif use_detail:
            assert self.detail_pass is not None
            self.detail_pass.render(
                image,
                final,
                strength=self._detail_strength,
                mode=self.detail_mode,
                first_level=self.detail_first_level,
                motion=detail_motion,
            )
        if use_creases:
            assert self.crease_pass is not None and creases is not None and creased is not None
            self.crease_pass.render(
                creased, self.output_fbo, creases, field_step=field, motion=creases_motion
            )
        return self.output

    def unconverged(self) -> tuple[int, int]:
        """``(pixels, iterations)`` of the last :meth:`render`: how many pixels' inverse
        solve stopped short of its tolerance (docs/method.md 4.2), and the Newton steps it
        had; ``(0, 0)`` when that render did not warp or took no steps (``iterations=0``
        asks for the first-order map ``x - d(x)``, which claims no tolerance). Waits for
        the render."""
        if not self._last_iterations:
            return (0, 0)
        return (self.warp_pass.unconverged(), self._last_iterations)

    def read(self) -> np.ndarray:
        """Read the output back: uint8 (H, W, C) with the input's channel count."""
        if self.output_fbo is None:
            raise RuntimeError("nothing rendered yet")
        width, height = self.size
        data: bytes = self.output_fbo.read(components=self.components, alignment=1)
        out = np.frombuffer(data, dtype=np.uint8)
        frame: np.ndarray = out.reshape(height, width, self.components).copy()
        return frame

    def render_positions(
        self, *, iterations: int | None = None, field_step: FieldStep = "auto"
    ) -> np.ndarray:
        """The inverse map the warp samples with: float32 (H, W, 3) of ``(y_x, y_y, |F(y)|)``;
        with an opening mouth layer (H, W, 4) of each sheet's solution ``(y_U, y_L)``."""
        width, height = self.size
        if self._positions is None or self._positions.size != (width, height):
            self._release_positions()
            self._positions = self.ctx.texture((width, height), 4, dtype="f4")
            self._positions_fbo = self.ctx.framebuffer(color_attachments=[self._positions])
        assert self.source is not None and self._positions_fbo is not None
        self.reset_state()
        self.warp_pass.render(
            self.source,
            self._positions_fbo,
            iterations=DEFAULT_NEWTON_STEPS if iterations is None else int(iterations),
            field_step=resolve_field_step(field_step, self.warp_pass.controls),
            output_positions=True,
        )
        data: bytes = self._positions_fbo.read(components=4, dtype="f4")
        out = np.frombuffer(data, dtype=np.float32)
        channels = 4 if self.warp_pass.mouth is not None else 3
        frame: np.ndarray = out.reshape(height, width, 4)[..., :channels].copy()
        return frame

    def _release_image(self) -> None:
        release(self.ctx, self.output_fbo, self.output, self.source)
        self.source = self.output = None
        self.output_fbo = None
        self._image = None
        self._rgba = None

    def _release_warped(self) -> None:
        release(self.ctx, self._warped_fbo, self._warped)
        self._warped = None
        self._warped_fbo = None

    def _release_positions(self) -> None:
        release(self.ctx, self._positions_fbo, self._positions)
        self._positions = None
        self._positions_fbo = None

    def reload_shaders(self) -> None:
        """Recompile the passes' programs from the shader files (the preview's hot reload).

        Each pass swaps in its new programs only when all of them compile; on a
        :class:`elasticgl.gpu.gl.ShaderError` the programs in use are kept.
        """
        self.warp_pass.reload_shaders()
        if self.detail_pass is not None:
            self.detail_pass.reload_shaders()
        if self.ratio_pass is not None:
            self.ratio_pass.reload_shaders()
        if self.crease_pass is not None:
            self.crease_pass.reload_shaders()

    def release(self) -> None:
        """Release every GL object the pipeline and its passes made."""
        release(self.ctx, self._creased_fbo, self._creased)
        self._creased = None
        self._creased_fbo = None
        if self.crease_pass is not None:
            self.crease_pass.release()
            self.crease_pass = None
        self._creases_held = None
        self._release_positions()
        self._release_warped()
        self._release_image()
        self.warp_pass.release()
        if self.detail_pass is not None:
            self.detail_pass.release()
            self.detail_pass = None
        if self.ratio_pass is not None:
            self.ratio_pass.release()
            self.ratio_pass = None
        self._detail_held = None
