"""The pipeline: composes the passes over one image. It never creates a context.

The same pipeline serves the headless :class:`elasticgl.Renderer`, the preview window
and video export; each hands it the context it owns.
"""

from __future__ import annotations

from collections.abc import Sequence

import moderngl
import numpy as np

from .controls import ControlVector, auto_field_step
from .errors import UserError
from .gl import max_texture_size, release
from .passes import WarpPass

#: Newton steps of the inverse warp by default (METHOD.md E2; measured in tests/test_renderer.py).
DEFAULT_NEWTON_STEPS = 3

FieldStep = float | str | None


def resolve_field_step(field_step: FieldStep, controls: Sequence[ControlVector]) -> float | None:
    """``"auto"`` -> :func:`auto_field_step`; ``"exact"`` or None -> per-pixel (None)."""
    if field_step is None or field_step == "exact":
        return None
    if field_step == "auto":
        return auto_field_step(controls)
    step = float(field_step)
    if not step > 0:
        raise ValueError(f"field_step must be > 0 pixels, 'auto' or 'exact', got {field_step!r}")
    return step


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
        self.image_uploads = 0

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
        limit = max_texture_size(self.ctx)
        height, width = image.shape[:2]
        if max(width, height) > limit:
            raise UserError(
                f"image {width}x{height} is larger than this GPU's GL_MAX_TEXTURE_SIZE "
                f"({limit}x{limit}); scale it down"
            )

    def set_image(self, image: np.ndarray) -> None:
        """Upload ``image`` (uint8 (H, W, 3|4)) as the neutral texture."""
        self.check_image(image)
        height, width, components = image.shape
        data = np.ascontiguousarray(image)
        if (
            self.source is None
            or self.source.size != (width, height)
            or (self.source.components != components)
        ):
            self._release_image()
            self.source = self.ctx.texture((width, height), components, data, alignment=1)
            self.source.filter = (moderngl.LINEAR, moderngl.LINEAR)
            self.source.repeat_x = self.source.repeat_y = False
            self.output = self.ctx.texture((width, height), 4)
            self.output.repeat_x = self.output.repeat_y = False
            self.output_fbo = self.ctx.framebuffer(color_attachments=[self.output])
        else:
            self.source.write(data, alignment=1)
        self.components = components
        self.image_uploads += 1

    def set_controls(self, controls: Sequence[ControlVector]) -> None:
        """Set the control vectors (uploaded only when they change)."""
        self.warp_pass.set_controls(controls)

    def render(
        self, *, iterations: int | None = None, field_step: FieldStep = "auto"
    ) -> moderngl.Texture:
        """Run the passes into the output texture and return it (no readback)."""
        if self.source is None or self.output_fbo is None or self.output is None:
            raise RuntimeError("no image: call set_image() first")
        self.warp_pass.render(
            self.source,
            self.output_fbo,
            newton_steps=DEFAULT_NEWTON_STEPS if iterations is None else int(iterations),
            field_step=resolve_field_step(field_step, self.warp_pass.controls),
        )
        return self.output

    def read(self) -> np.ndarray:
        """Read the output back: uint8 (H, W, C) with the input's channel count."""
        if self.output_fbo is None:
            raise RuntimeError("nothing rendered yet")
        width, height = self.size
        data = self.output_fbo.read(components=self.components, alignment=1)
        return np.frombuffer(data, dtype=np.uint8).reshape(height, width, self.components).copy()

    def render_positions(
        self, *, iterations: int | None = None, field_step: FieldStep = "auto"
    ) -> np.ndarray:
        """The inverse map the warp samples with: float32 (H, W, 3) of ``(y_x, y_y, |F(y)|)``."""
        width, height = self.size
        if self._positions is None or self._positions.size != (width, height):
            self._release_positions()
            self._positions = self.ctx.texture((width, height), 4, dtype="f4")
            self._positions_fbo = self.ctx.framebuffer(color_attachments=[self._positions])
        assert self.source is not None and self._positions_fbo is not None
        self.warp_pass.render(
            self.source,
            self._positions_fbo,
            newton_steps=DEFAULT_NEWTON_STEPS if iterations is None else int(iterations),
            field_step=resolve_field_step(field_step, self.warp_pass.controls),
            output_positions=True,
        )
        data = self._positions_fbo.read(components=4, dtype="f4")
        return np.frombuffer(data, dtype=np.float32).reshape(height, width, 4)[..., :3].copy()

    def _release_image(self) -> None:
        release(self.ctx, self.output_fbo, self.output, self.source)
        self.source = self.output = None
        self.output_fbo = None

    def _release_positions(self) -> None:
        release(self.ctx, self._positions_fbo, self._positions)
        self._positions = None
        self._positions_fbo = None

    def release(self) -> None:
        """Release every GL object the pipeline and its passes made."""
        self._release_positions()
        self._release_image()
        self.warp_pass.release()
