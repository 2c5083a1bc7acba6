"""The headless renderer: one EGL context, one pipeline, NumPy in and out.

:meth:`Renderer.warp` is the warp alone; :meth:`Renderer.transfer_detail` the detail pass
alone; :meth:`Renderer.render` both, the paper's two stages (docs/method.md 1.4, 1.5).
"""

from __future__ import annotations

from collections.abc import Sequence
from types import TracebackType
from typing import TYPE_CHECKING

import moderngl
import numpy as np

from elasticgl.core.controls import ControlVector
from elasticgl.gpu.gl import create_context, renderer_string
from elasticgl.core.controls import FieldStep
from elasticgl.gpu.pipeline import Pipeline

if TYPE_CHECKING:
    from elasticgl.face.detail import DetailSpec


class Renderer:
    """Renders warps headless on the GPU; a context manager that owns its GL context.

    Every GL object it makes belongs to it and is released by :meth:`close`.

    Parameters
    ----------
    backend
        Context backend for :func:`elasticgl.gpu.gl.create_context` (default ``"egl"``).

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
        # the DetailSpec and image shape whose aligned source and mask the pipeline holds
        self._detail_key: tuple[DetailSpec, tuple[int, int], np.ndarray] | None = None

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
        """Warp ``image`` by the elastic forces of ``controls`` (exact inverse, docs/method.md E2).

        Parameters
        ----------
        image
            uint8 ndarray of shape (H, W, 3) or (H, W, 4).
        controls
            Control vectors in pixels.
        iterations
            At most this many Newton steps of the inverse; each pixel stops once its
            residual is below 1e-3 px
            (default :data:`elasticgl.core.controls.DEFAULT_NEWTON_STEPS`).
        field_step
            ``"auto"`` (default): the force sum is evaluated on a grid whose spacing keeps
            the bilinear error below :data:`elasticgl.core.controls.FIELD_TOLERANCE` px;
            a number: that spacing in pixels; ``"exact"``: evaluated per pixel.

        Returns
        -------
        uint8 ndarray of the input's shape.
        """
        self._check_open()
        self.pipeline.set_image(image)
        self.pipeline.set_controls(controls)
        self.pipeline.render(iterations=iterations, field_step=field_step, detail=False)
        return self.pipeline.read()

    def transfer_detail(
        self,
        target: np.ndarray,
        source: np.ndarray,
        mask: np.ndarray,
        *,
        levels: int = 1,
        mode: str = "rgb",
        strength: float = 1.0,
        first_level: int = 0,
    ) -> np.ndarray:
        """The detail pass alone: :func:`elasticgl.core.reference.transfer_detail` on the GPU.

        Parameters
        ----------
        target, source
            uint8 ndarrays (H, W, 3), already aligned to each other.
        mask
            float ndarray (H, W) in [0, 1]: where the source's detail is taken.
        levels, mode, strength, first_level
            Pyramid levels ``first_level <= l < levels`` to blend (``levels=1`` = the
            paper's step), ``"rgb"`` or ``"luma"``, and the weight (>= 0).

        Returns
        -------
        uint8 ndarray (H, W, 3).
        """
        self._check_open()
        if not isinstance(target, np.ndarray) or target.ndim != 3 or target.shape[2] != 3:
            raise ValueError(f"target must be a uint8 ndarray (H, W, 3), got {target!r:.60}")
        self.pipeline.set_image(target)
        self._detail_key = None  # the pipeline's detail is now this one
        self.pipeline.set_detail(
            source, mask, levels=levels, mode=mode, strength=strength, first_level=first_level
        )
        self.pipeline.render(warp=False)
        return self.pipeline.read()

    def render(
        self,
        image: np.ndarray,
        controls: Sequence[ControlVector],
        *,
        detail: DetailSpec | None = None,
        intensity: float = 1.0,
        iterations: int | None = None,
        field_step: FieldStep = "auto",
    ) -> np.ndarray:
        """Warp ``image`` and blend ``detail`` into the warped frame, in one go on the GPU.

        Parameters
        ----------
        image
            uint8 ndarray (H, W, 3) or (H, W, 4) (alpha is kept from the warp).
        controls
            Control vectors in pixels.
        detail
            The detail source, its alignment and regions
            (:class:`elasticgl.face.detail.DetailSpec`);
            None renders the warp alone (as :meth:`warp`).
        intensity
            Expression intensity s >= 0 (E6): scales every ``d0`` and the detail strength.
        iterations, field_step
            As :meth:`warp`.

        The aligned source and the mask are prepared once per (``detail`` object, image
        size) and their pyramids kept on the GPU, so rendering frames of one animation
        only warps and blends.

        Raises
        ------
        UserError
            The detail source cannot be read, or ``levels`` is more than the image allows.
        """
        self._check_open()
        intensity = float(intensity)
        if not (intensity >= 0.0 and intensity != float("inf")):
            raise ValueError(f"intensity must be finite and >= 0, got {intensity!r}")
        if intensity != 1.0:
            controls = [c.scaled(intensity) for c in controls]
        if detail is None:
            return self.warp(image, controls, iterations=iterations, field_step=field_step)
        self.pipeline.set_image(image)
        shape = (int(image.shape[0]), int(image.shape[1]))
        key = self._detail_key
        rgb = np.asarray(image)[..., :3]
        if (
            key is None
            or key[0] is not detail
            or key[1] != shape
            or not (key[2] is image or np.array_equal(key[2], rgb))
        ):
            self._detail_key = None
            # the gain is measured on this image: prepare again for another one
            aligned, mask = detail.prepare(shape, target=rgb)
            self.pipeline.set_detail(
                aligned,
                mask,
                levels=detail.levels,
                mode=detail.mode,
                first_level=detail.first_level,
            )
            self._detail_key = (detail, shape, rgb.copy())
        self.pipeline.detail_mode = detail.mode
        self.pipeline.detail_first_level = detail.first_level
        self.pipeline.detail_strength = detail.strength * intensity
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
