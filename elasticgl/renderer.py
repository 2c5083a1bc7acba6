"""The headless renderer: one EGL context, one pipeline, NumPy in and out."""

from __future__ import annotations

from collections.abc import Sequence
from types import TracebackType

import moderngl
import numpy as np

from .controls import ControlVector
from .gl import create_context, renderer_string
from .pipeline import FieldStep, Pipeline


class Renderer:
    """Renders warps headless on the GPU; a context manager that owns its GL context.

    Every GL object it makes belongs to it and is released by :meth:`close`.

    Parameters
    ----------
    backend
        Context backend for :func:`elasticgl.gl.create_context` (default ``"egl"``).

    Raises
    ------
    RuntimeError
        EGL/OpenGL cannot start; the message says what to install.
    """

    def __init__(self, *, backend: str | None = "egl") -> None:
        self.ctx: moderngl.Context = create_context(backend=backend)
        try:
            self.pipeline = Pipeline(self.ctx)
        except BaseException:
            self.ctx.release()
            raise
        self._closed = False

    @property
    def gl_renderer(self) -> str:
        """The GL renderer and version strings, e.g. ``llvmpipe (LLVM 15.0.6, 256 bits) / 4.5``."""
        return renderer_string(self.ctx)

    @property
    def capacity(self) -> int:
        """How many control vectors one render takes (from GL_MAX_UNIFORM_BLOCK_SIZE)."""
        return self.pipeline.warp_pass.capacity

    def warp(
        self,
        image: np.ndarray,
        controls: Sequence[ControlVector],
        *,
        iterations: int | None = None,
        field_step: FieldStep = "auto",
    ) -> np.ndarray:
        """Warp ``image`` by the elastic forces of ``controls`` (exact inverse, METHOD.md E2).

        Parameters
        ----------
        image
            uint8 ndarray of shape (H, W, 3) or (H, W, 4).
        controls
            Control vectors in pixels.
        iterations
            Newton steps of the inverse (default :data:`elasticgl.pipeline.DEFAULT_NEWTON_STEPS`).
        field_step
            ``"auto"`` (default): the force sum is evaluated on a grid whose spacing keeps
            the bilinear error below :data:`elasticgl.controls.FIELD_TOLERANCE` px;
            a number: that spacing in pixels; ``"exact"``: evaluated per pixel.

        Returns
        -------
        uint8 ndarray of the input's shape.
        """
        self._check_open()
        self.pipeline.set_image(image)
        self.pipeline.set_controls(controls)
        self.pipeline.render(iterations=iterations, field_step=field_step)
        return self.pipeline.read()

    def inverse_map(
        self,
        shape: tuple[int, int],
        controls: Sequence[ControlVector],
        *,
        iterations: int | None = None,
        field_step: FieldStep = "auto",
    ) -> np.ndarray:
        """The GPU's inverse map for an image of ``shape = (H, W)``.

        Returns float32 (H, W, 3): the source position ``y`` sampled for each output pixel
        and the shader's own residual ``|y + d(y) - x|`` for the field it uses.
        """
        self._check_open()
        height, width = shape
        if self.pipeline.source is None or self.pipeline.size != (width, height):
            self.pipeline.set_image(np.zeros((height, width, 4), np.uint8))
        self.pipeline.set_controls(controls)
        return self.pipeline.render_positions(iterations=iterations, field_step=field_step)

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("this Renderer is closed")
        # Several renderers may live in one process: make ours the current context.
        self.ctx.__enter__()

    def close(self) -> None:
        """Release every GL object and the context. Safe to call twice."""
        if self._closed:
            return
        self._closed = True
        self.ctx.__enter__()
        self.pipeline.release()
        self.ctx.release()

    def __enter__(self) -> Renderer:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
