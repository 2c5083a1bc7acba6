"""The ratio pass: the ratio-image detail on the GPU (docs/method.md E8).

Per frame the warped image ``T`` is multiplied by ``exp(strength m q)``
(``shaders/detail_ratio.frag``): ``q`` the limited fine log ratio of an expressive photo
over its own neutral and ``m`` the mask, both prepared on the CPU
(:class:`elasticgl.core.detail.PreparedDetail` with ``transfer = "ratio"``) and uploaded
once, as one RG32F texture. The factor is exactly 1 where ``m = 0``, so the pass copies
``T`` by a framebuffer blit and draws only the box around the mask's support (scissored).
NumPy reference: :func:`elasticgl.core.detail_ratio.apply_ratio`.
"""

from __future__ import annotations

import moderngl
import numpy as np

from elasticgl.gpu.context import release
from elasticgl.gpu.shader_loader import ProgramSet, ProgramSource

#: The one program (for tests/test_shader_loader.py).
VARIANTS: dict[str, ProgramSource] = {"ratio": ("fullscreen.vert", "detail_ratio.frag", {})}


class RatioPass:
    """Owns the ratio program, the uploaded (q, m) texture and the blit framebuffer.

    Parameters
    ----------
    ctx
        The context to create objects in (not owned).
    """

    def __init__(self, ctx: moderngl.Context) -> None:
        self.ctx = ctx
        self.programs: ProgramSet[str] = ProgramSet(ctx, VARIANTS.__getitem__, keys=VARIANTS)
        self.size: tuple[int, int] | None = None  # (width, height)
        self._ratio: moderngl.Texture | None = None
        self._box: tuple[int, int, int, int] | None = None  # (x, y, w, h) of the support
        self._image: moderngl.Texture | None = None
        self._image_fbo: moderngl.Framebuffer | None = None
        #: statistic: how many times a ratio was uploaded (tests count it)
        self.builds = 0

    @property
    def has_source(self) -> bool:
        """Whether :meth:`set_ratio` has uploaded a ratio."""
        return self._ratio is not None

    def set_ratio(self, ratio: np.ndarray, mask: np.ndarray) -> None:
        """Upload ``q`` (float (H, W), finite) and ``m`` (float (H, W) in [0, 1])."""
        q = np.asarray(ratio)
        m = np.asarray(mask)
        if q.ndim != 2 or m.shape != q.shape or q.dtype.kind != "f" or m.dtype.kind != "f":
            raise ValueError(
                f"ratio and mask must be float ndarrays of one shape (H, W), got "
                f"{q.dtype} {q.shape} and {m.dtype} {m.shape}"
            )
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(m))):
            raise ValueError("ratio and mask must be finite")
        if m.size and (m.min() < 0.0 or m.max() > 1.0):
            raise ValueError("mask values must be in [0, 1]")
        self.clear()
        height, width = q.shape
        data = np.ascontiguousarray(np.stack([q, m], axis=-1), dtype=np.float32)
        tex = self.ctx.texture((width, height), 2, data.tobytes(), dtype="f4")
        tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
        tex.repeat_x = tex.repeat_y = False
        self._ratio = tex
        rows = np.flatnonzero(np.any(m > 0, axis=1))
        cols = np.flatnonzero(np.any(m > 0, axis=0))
        if len(rows):
            self._box = (
                int(cols[0]),
                int(rows[0]),
                int(cols[-1]) - int(cols[0]) + 1,
                int(rows[-1]) - int(rows[0]) + 1,
            )
        self.size = (width, height)
        self.builds += 1

    def render(
        self, image: moderngl.Texture, target: moderngl.Framebuffer, *, strength: float = 1.0
    ) -> None:
        """Draw ``image * exp(strength m q)`` into ``target`` (alpha: ``image``'s)."""
        if self._ratio is None or self.size is None:
            raise RuntimeError("no ratio: call set_ratio() first")
        if image.size != self.size:
            raise ValueError(
                f"the ratio is {self.size[0]}x{self.size[1]} but the image is "
                f"{image.size[0]}x{image.size[1]}; prepare it for the image first"
            )
        self.ctx.copy_framebuffer(target, self._framebuffer_of(image))  # T, exactly
        if self._box is None or strength == 0.0:
            return
        target.use()
        image.use(location=0)
        self._ratio.use(location=1)
        self.programs.set_uniform("ratio", "image", 0)
        self.programs.set_uniform("ratio", "ratio", 1)
        self.programs.set_uniform("ratio", "strength", float(strength))
        self.ctx.scissor = self._box
        try:
            self.programs.vao("ratio").render(moderngl.TRIANGLES, vertices=3)
        finally:
            self.ctx.scissor = None

    def _framebuffer_of(self, image: moderngl.Texture) -> moderngl.Framebuffer:
        if image is not self._image or self._image_fbo is None:
            release(self.ctx, self._image_fbo)
            self._image_fbo = self.ctx.framebuffer(color_attachments=[image])
            self._image = image
        return self._image_fbo

    def reload_shaders(self) -> None:
        """Recompile from the shader files; on a ``ShaderError`` the program in use stays."""
        self.programs.reload()

    def clear(self) -> None:
        """Drop the uploaded ratio (the program stays)."""
        release(self.ctx, self._ratio)
        self._ratio = None
        self._box = None
        self.size = None

    def release(self) -> None:
        """Release every GL object this pass made."""
        self.clear()
        release(self.ctx, self._image_fbo)
        self._image = self._image_fbo = None
        self.programs.release()
