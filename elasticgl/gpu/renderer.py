"""The headless renderer: one EGL context, one pipeline, NumPy in and out.

:meth:`Renderer.warp` is the warp alone; :meth:`Renderer.transfer_detail` the detail pass
alone; :meth:`Renderer.render` both, the paper's two stages (docs/method.md 1.4, 1.5).
:meth:`Renderer.submit` and :meth:`Renderer.read` split a render in two, for loops that
render frames (animation, batch) and want the GPU busy while they do something else.

Threads: a renderer may be used from any thread, one at a time. Each public call makes
its context current on the calling thread and, when it returns, not current again (an EGL
context is current on at most one thread), restoring the context that was current there
before. Calls from two threads at once are serialised. Touch ``ctx`` or ``pipeline``
directly only inside ``with renderer.current():``.

A renderer that is dropped without :meth:`close` is released when it is collected, with a
``ResourceWarning`` (as an unclosed file is): close it, or use it in a ``with`` block.
"""

from __future__ import annotations

import math
import warnings
import weakref
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, replace
from types import TracebackType
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import moderngl
import numpy as np

from elasticgl.core.controls import (
    MAX_NEWTON_STEPS,
    NEWTON_TOLERANCE,
    ControlVector,
    FieldStep,
    scale_controls,
    scale_strength,
)
from elasticgl.core.folds import FOLD_STEP, FOLDS, FoldCache, FoldReport
from elasticgl.core.mouths import as_layers
from elasticgl.errors import ConvergenceWarning, FoldWarning, UserError
from elasticgl.gpu.gl import ContextUse, renderer_string
from elasticgl.gpu.pipeline import Pipeline
from elasticgl.core.creases import PreparedCreases
from elasticgl.core.detail import PreparedDetail

if TYPE_CHECKING:
    from elasticgl.core.mouth import MouthLayer


@runtime_checkable
class DetailSource(Protocol):
    """What ``detail=`` takes besides a :class:`~elasticgl.core.detail.PreparedDetail`: a
    spec that prepares itself for an image on the CPU, before any GL call, through the one
    cache of prepared details (:class:`elasticgl.face.detail.DetailSpec` is one)."""

    @property
    def strength(self) -> float:
        """The detail blend weight at intensity 1."""
        ...

    def prepared(self, image: np.ndarray) -> PreparedDetail:
        """The prepared detail for ``image`` (uint8 (H, W, 3|4))."""
        ...


#: ``detail=`` of :meth:`Renderer.render` and :meth:`Renderer.submit`.
Detail = PreparedDetail | DetailSource


@runtime_checkable
class CreaseSource(Protocol):
    """What ``creases=`` takes besides :class:`~elasticgl.core.creases.PreparedCreases`: a
    spec that prepares itself for an image on the CPU, before any GL call
    (:class:`elasticgl.face.creases.CreaseSpec` is one)."""

    @property
    def strength(self) -> float:
        """The crease strength (0: no layer)."""
        ...

    def prepared(self, image: np.ndarray) -> PreparedCreases:
        """The prepared creases for ``image`` (uint8 (H, W, 3|4))."""
        ...


@dataclass(frozen=True, eq=False)
class Frame:
    """A submitted frame (:meth:`Renderer.submit`): the arguments it was rendered from."""

    image: np.ndarray
    controls: tuple[ControlVector, ...]
    detail: PreparedDetail | None
    detail_strength: float
    iterations: int | None
    field_step: FieldStep
    mouth: tuple[MouthLayer, ...] = ()
    mobility: np.ndarray | None = None
    creases: PreparedCreases | None = None
    detail_motion: tuple[float, float, float, float, float, float] | None = None
    creases_motion: tuple[float, float, float, float, float, float] | None = None


def check_iterations(iterations: object) -> int | None:
    """``iterations`` if it is None or a whole number 0-MAX_NEWTON_STEPS, else a ValueError."""
    if iterations is None:
        return None
    if (
        isinstance(iterations, bool)
        or not isinstance(iterations, (int, np.integer))
        or not 0 <= iterations <= MAX_NEWTON_STEPS
    ):
        raise ValueError(
            f"iterations must be a whole number of Newton steps 0-{MAX_NEWTON_STEPS} "
            f"(None: the default), got {iterations!r:.40}"
        )
    return int(iterations)


class _Owned:
    """What a renderer owns, apart from the renderer: so its finaliser can release it."""

    def __init__(self, use: ContextUse) -> None:
        self.use = use
        self.pipeline: Pipeline | None = None
        self.closed = False

    def release(self) -> None:
        if self.closed:
            return
        self.closed = True
        try:
            if self.pipeline is not None:
                with self.use:
                    self.pipeline.release()
        finally:
            self.use.release()


def _release_unclosed(owned: _Owned, label: str) -> None:
    owned.release()  # first: the warning may be an error (pytest -W error)
    warnings.warn(f"unclosed {label}: call close() or use it in a 'with' block", ResourceWarning, 2)


class Renderer:
    """Renders warps headless on the GPU; a context manager that owns its GL context.

    Every GL object it makes belongs to it and is released by :meth:`close` (or, with a
    ``ResourceWarning``, when it is collected unclosed). It may be used from any thread,
    one at a time (see the module docstring).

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
        use = ContextUse.open(backend=backend)
        self.ctx: moderngl.Context = use.ctx
        self._use = use
        self._owned = _Owned(use)
        try:
            with use:
                self.pipeline = self._owned.pipeline = Pipeline(self.ctx)
        except BaseException:
            self._owned.release()
            raise
        self._last: Frame | None = None  # the frame the pipeline's output holds
        #: the fold checks this renderer asks (the process's one cache by default)
        self.folds: FoldCache = FOLDS
        self._finalizer = weakref.finalize(
            self, _release_unclosed, self._owned, f"Renderer at {id(self):#x}"
        )
        self._finalizer.atexit = False  # at exit the process's memory goes anyway

    @contextmanager
    def current(self) -> Iterator[moderngl.Context]:
        """``with renderer.current() as ctx:`` the renderer's context current on this
        thread, and this thread its only user, for the block (for code that uses ``ctx``
        or ``pipeline`` directly). Public calls inside the block nest."""
        if self._owned.closed:
            raise RuntimeError("this Renderer is closed")
        with self._use as ctx:
            if self._owned.closed:  # closed by another thread while we waited
                raise RuntimeError("this Renderer is closed")
            yield ctx

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` has been called."""
        return self._owned.closed

    @property
    def gl_renderer(self) -> str:
        """The GL renderer and version strings, e.g. ``llvmpipe (LLVM 15.0.6, 256 bits) / 4.5``."""
        with self.current():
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
            residual is below :data:`elasticgl.core.controls.NEWTON_TOLERANCE` px
            (default :data:`elasticgl.core.controls.DEFAULT_NEWTON_STEPS`).
        field_step
            ``"auto"`` (default): the force sum is evaluated on a grid whose spacing keeps
            the bilinear error below :data:`elasticgl.core.controls.FIELD_TOLERANCE` px;
            a number: that spacing in pixels; ``"exact"``: evaluated per pixel.

        Returns
        -------
        uint8 ndarray of the input's shape.
        """
        return self.render(image, controls, iterations=iterations, field_step=field_step)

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
        with self.current():
            if not isinstance(target, np.ndarray) or target.ndim != 3 or target.shape[2] != 3:
                raise ValueError(f"target must be a uint8 ndarray (H, W, 3), got {target!r:.60}")
            self._last = None
            self.pipeline.set_image(target)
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
        detail: Detail | None = None,
        intensity: float = 1.0,
        detail_strength: float | None = None,
        iterations: int | None = None,
        field_step: FieldStep = "auto",
        mouth: MouthLayer | Sequence[MouthLayer] | None = None,
        mobility: np.ndarray | None = None,
        creases: CreaseSource | PreparedCreases | None = None,
    ) -> np.ndarray:
        """Warp ``image`` and blend ``detail`` into the warped frame, in one go on the GPU.

        Parameters
        ----------
        image
            uint8 ndarray (H, W, 3) or (H, W, 4) (alpha is kept from the warp).
        controls
            Control vectors in pixels.
        detail
            The detail: a :class:`elasticgl.face.detail.DetailSpec` (any
            :class:`DetailSource`), prepared for ``image`` on the CPU first, or a
            :class:`~elasticgl.core.detail.PreparedDetail` (its strength 1);
            None renders the warp alone (as :meth:`warp`).
        intensity
            Expression intensity s >= 0 (E6): scales every ``d0`` and the detail strength.
        detail_strength
            The detail blend weight itself, instead of ``detail.strength * intensity``
            (for frames whose vectors are already scaled, as in an animation).
        iterations, field_step
            As :meth:`warp`.
        mouth
            A mouth layer that parts the lips (docs/mouth.md), or one per face (at most
            :data:`~elasticgl.core.mouths.MAX_MOUTHS`, their regions apart:
            :func:`elasticgl.core.mouths.separate`), side vectors and jaw drops scaled by
            ``intensity`` too; None (or layers that do not open) renders exactly the
            one-sided warp.
        mobility
            float (H, W) in [0, 1] of the image's size, or None: the protect mask's
            mobility (docs/method.md 4.12; :attr:`elasticgl.expression.Expression.mobility`),
            which multiplies the displacement (0 keeps a pixel still).
        creases
            The crease layer (docs/method.md E7): a spec (:class:`CreaseSource`, e.g.
            :class:`elasticgl.face.creases.CreaseSpec`), prepared for ``image`` on the CPU
            first (once per spec and image), or :class:`~elasticgl.core.creases.PreparedCreases`;
            folds and bulges from the warp's strain on its faces; None or strength 0 renders
            without it (the same pixels as before the layer existed).

        A spec is prepared (aligned source and mask) only for a new spec or image (the one
        cache of prepared details, :data:`elasticgl.face.detail_cache.DETAILS`), and the
        image and the prepared detail are uploaded, their pyramids built, only when they
        changed (the pipeline decides: :meth:`~elasticgl.gpu.pipeline.Pipeline.set_image`,
        :meth:`~elasticgl.gpu.pipeline.Pipeline.use_detail`), so rendering the frames of
        one animation only warps and blends.

        Warns
        -----
        FoldWarning
            The controls (at ``intensity``) fold the warp; the message names the vectors
            (:func:`elasticgl.core.folds.find_folds`: an O(N) bound clears gentle
            controls, others are sampled only where the bound cannot clear them; the same
            controls on the same size are checked once).

        Raises
        ------
        UserError
            The detail source cannot be read, or ``levels`` is more than the image allows.
        ValueError
            ``iterations`` is not a whole number 0-64, ``intensity`` is negative or not
            finite.
        """
        folded = self._warn_folds(image, controls, intensity, mouth, mobility)
        with self.current():
            frame = self.submit(
                image,
                controls,
                detail=detail,
                intensity=intensity,
                detail_strength=detail_strength,
                iterations=iterations,
                field_step=field_step,
                mouth=mouth,
                mobility=mobility,
                creases=creases,
            )
            # a fold explains pixels that do not converge: one warning, the FoldWarning
            return self._read(frame, warn=not folded, stacklevel=3)

    def fold_report(
        self,
        shape: tuple[int, ...],
        controls: Sequence[ControlVector],
        intensity: float = 1.0,
        mobility: np.ndarray | None = None,
    ) -> FoldReport:
        """The fold check of ``controls`` at ``intensity`` over an image of ``shape``
        ((height, width, ...)): :func:`elasticgl.core.folds.find_folds` on the 2-px grid,
        the very report :meth:`render` warned from when it rendered these (kept, so asking
        after a render costs nothing).

        The report comes from the one fold cache (:data:`elasticgl.core.folds.FOLDS`,
        :attr:`folds`), which the expression builder, the preview and the animation use
        too; its lock keeps each key with its own report across threads.
        """
        return self.folds.check(
            controls, shape, step=FOLD_STEP, scale=float(intensity), mobility=mobility
        )

    def _warn_folds(
        self,
        image: np.ndarray,
        controls: Sequence[ControlVector],
        intensity: float,
        mouth: MouthLayer | Sequence[MouthLayer] | None = None,
        mobility: np.ndarray | None = None,
    ) -> bool:
        """Warn with a :class:`FoldWarning` when ``controls`` at ``intensity`` fold (or a
        mouth layer's sheets do); say if."""
        shape = getattr(image, "shape", None)
        intensity = float(intensity)
        if shape is None or len(shape) < 2 or not (math.isfinite(intensity) and intensity >= 0):
            return False  # submit() names what is wrong
        layers = tuple(layer for layer in as_layers(mouth) if layer.opens)
        if layers and intensity > 0:
            from elasticgl.core.mouths import find_faces_folds

            moved = scale_controls(controls, intensity)
            opened = tuple(layer.scaled(intensity) for layer in layers)
            for sides in find_faces_folds(moved, opened, (shape[0], shape[1]), mobility=mobility):
                if sides.folds:
                    warnings.warn(FoldWarning(sides.describe(), sides), stacklevel=3)
                    return True
        report = self.fold_report(shape, controls, intensity, mobility)
        if report.folds:
            scaled = scale_controls(controls, intensity)
            warnings.warn(FoldWarning(report.describe(scaled), report), stacklevel=3)
            return True
        return False

    def submit(
        self,
        image: np.ndarray,
        controls: Sequence[ControlVector],
        *,
        detail: Detail | None = None,
        intensity: float = 1.0,
        detail_strength: float | None = None,
        iterations: int | None = None,
        field_step: FieldStep = "auto",
        mouth: MouthLayer | Sequence[MouthLayer] | None = None,
        mobility: np.ndarray | None = None,
        creases: CreaseSource | PreparedCreases | None = None,
        detail_motion: tuple[float, float, float, float, float, float] | None = None,
        creases_motion: tuple[float, float, float, float, float, float] | None = None,
    ) -> Frame:
        """Issue the render of one frame (as :meth:`render`) without waiting for it.

        ``detail_motion``: a prepared ``detail`` of another frame seen through an affine
        map (:meth:`Pipeline.render_frame <elasticgl.gpu.pipeline.Pipeline.render_frame>`),
        so a video shot's layer is uploaded once; ``creases_motion`` the same for prepared
        ``creases``. Returns the :class:`Frame` to pass to :meth:`read`.
        """
        iterations = check_iterations(iterations)
        intensity = float(intensity)
        if not (intensity >= 0.0 and intensity != float("inf")):
            raise ValueError(f"intensity must be finite and >= 0, got {intensity!r}")
        controls = scale_controls(controls, intensity)  # the builder's helpers (E6)
        prepared: PreparedDetail | None = None
        strength = 1.0  # the blend weight (unused without a detail)
        if detail is not None:
            with self.current():
                self.pipeline.check_image(image)  # before the preparation reads it
            if isinstance(detail, PreparedDetail):
                prepared, base = detail, 1.0
            elif isinstance(detail, DetailSource):
                # the CPU stage, outside the GL context: the face layer's own cache
                prepared, base = detail.prepared(image), float(detail.strength)
            else:
                raise TypeError(
                    f"detail must be a PreparedDetail or a DetailSpec, got {type(detail).__name__}"
                )
            strength = (
                scale_strength(base, intensity)
                if detail_strength is None
                else float(detail_strength)
            )
        folds: PreparedCreases | None = None
        if creases is not None:
            if not isinstance(creases, (PreparedCreases, CreaseSource)):
                raise TypeError(
                    f"creases must be PreparedCreases or a CreaseSpec, got {type(creases).__name__}"
                )
            if isinstance(creases, PreparedCreases):
                folds = creases
            elif creases.strength > 0.0:
                # the CPU stage (the map, the light, the skin), outside the GL context
                if detail is None:
                    with self.current():
                        self.pipeline.check_image(image)
                folds = creases.prepared(image)
        layers = as_layers(mouth)
        if intensity != 1.0:
            layers = tuple(layer.scaled(intensity) for layer in layers)
        frame = Frame(
            image, controls, prepared, strength, iterations, field_step, layers, mobility, folds
        )
        if detail_motion is not None:
            a, b, c, d, e, f = (float(v) for v in detail_motion)
            frame = replace(frame, detail_motion=(a, b, c, d, e, f))
        if creases_motion is not None:
            a, b, c, d, e, f = (float(v) for v in creases_motion)
            frame = replace(frame, creases_motion=(a, b, c, d, e, f))
        with self.current():
            self._draw(frame)
        return frame

    def _draw(self, frame: Frame) -> None:
        self._last = None
        try:
            self.pipeline.render_frame(
                frame.image,
                frame.controls,
                detail=frame.detail,
                detail_strength=frame.detail_strength,
                iterations=frame.iterations,
                field_step=frame.field_step,
                mouth=frame.mouth,
                mobility=frame.mobility,
                creases=frame.creases,
                detail_motion=frame.detail_motion,
                creases_motion=frame.creases_motion,
            )
        except moderngl.Error as exc:
            raise self._too_large(frame.image, exc) from None
        self._last = frame

    def render_prepared(
        self,
        image: np.ndarray,
        controls: Sequence[ControlVector],
        source: np.ndarray,
        mask: np.ndarray,
        *,
        levels: int,
        mode: str,
        strength: float,
        first_level: int = 0,
        iterations: int | None = None,
        field_step: FieldStep = "auto",
        mobility: np.ndarray | None = None,
    ) -> np.ndarray:
        """Warp ``image`` and blend a detail layer that is already prepared for it (the
        ``source`` and ``mask`` of :meth:`DetailSpec.prepare
        <elasticgl.face.detail.DetailSpec.prepare>`, e.g. prepared once for a video shot and
        moved with the head): uploads them and builds their pyramids on every call.
        ``mobility`` as :meth:`render` (None: nothing protected; a stale field of an
        earlier render is never used). Returns the frame read back, as :meth:`read`."""
        iterations = check_iterations(iterations)
        controls = tuple(controls)
        with self.current():
            self._last = None  # the pipeline's detail and output are this call's now
            self.pipeline.set_image(image)
            self.pipeline.warp_pass.set_mobility(mobility)
            self.pipeline.set_detail(
                source, mask, levels=levels, mode=mode, strength=strength, first_level=first_level
            )
            self.pipeline.detail_strength = strength
            self.pipeline.set_controls(controls)
            self.pipeline.render(iterations=iterations, field_step=field_step, detail=True)
            return self.pipeline.read()

    def _too_large(self, image: np.ndarray, exc: Exception) -> Exception:
        """What a failed render target or texture means for the user: the image is larger
        than this GPU can hold (refused, not tiled: the detail pass's pyramid and the fold
        check span the whole image), a one-line UserError naming the limits; other GL
        errors are returned as they are."""
        text = " ".join(str(exc).split())
        if not any(word in text.lower() for word in ("framebuffer", "texture", "memory")):
            return exc
        from elasticgl.gpu.context import max_texture_size

        height, width = image.shape[:2]
        return UserError(
            f"image {width}x{height}: this GPU could not make its render targets ({text}); "
            f"its GL_MAX_TEXTURE_SIZE is {max_texture_size(self.ctx)} and its memory for "
            "one texture is smaller still: scale the photo down (batch and animate --size)"
        )

    def read(self, frame: Frame) -> np.ndarray:
        """Wait for ``frame`` (from :meth:`submit`) and read it back: a new uint8 array
        of its image's shape. If another call rendered since, it is rendered again.

        Warns with :class:`~elasticgl.errors.ConvergenceWarning` when some pixels' inverse
        warp ran out of Newton steps short of its tolerance (docs/method.md 4.2).
        """
        return self._read(frame, warn=True, stacklevel=3)

    def _read(self, frame: Frame, *, warn: bool, stacklevel: int) -> np.ndarray:
        with self.current():
            if frame is not self._last:
                self._draw(frame)
            out = self.pipeline.read()
            failed, steps = self.pipeline.unconverged() if warn else (0, 0)
        if failed:
            height, width = out.shape[:2]
            warnings.warn(
                f"the inverse warp did not converge at {failed} of {width * height} pixels "
                f"in {steps} Newton steps (residual above {NEWTON_TOLERANCE:g} px): the picture "
                "may be wrong there; raise iterations, or weaken or widen the vectors near a fold",
                ConvergenceWarning,
                stacklevel=stacklevel,
            )
        return out

    def inverse_map(
        self,
        shape: tuple[int, int],
        controls: Sequence[ControlVector],
        *,
        iterations: int | None = None,
        field_step: FieldStep = "auto",
        mouth: MouthLayer | Sequence[MouthLayer] | None = None,
        mobility: np.ndarray | None = None,
    ) -> np.ndarray:
        """The GPU's inverse map for an image of ``shape = (H, W)``.

        Returns float32 (H, W, 3): the source position ``y`` sampled for each output pixel
        and the shader's own residual ``|y + m(y) d(y) - x|`` for the field it uses
        (``mobility`` as :meth:`render`); with a ``mouth`` that opens, (H, W, 4): each
        sheet's solution ``(y_U, y_L)``.
        """
        iterations = check_iterations(iterations)
        with self.current():
            height, width = shape
            if self.pipeline.source is None or self.pipeline.size != (width, height):
                self._last = None  # the output is made again at the new size
                self.pipeline.set_image(np.zeros((height, width, 4), np.uint8))
            self.pipeline.set_controls(controls, mouth)
            self.pipeline.warp_pass.set_mobility(mobility)
            return self.pipeline.render_positions(iterations=iterations, field_step=field_step)

    def field(
        self,
        image_shape: tuple[int, ...],
        controls: Sequence[ControlVector],
        *,
        iterations: int | None = None,
        field_step: FieldStep = "auto",
        mobility: np.ndarray | None = None,
    ) -> np.ndarray:
        """The warp's inverse map: where each output pixel samples the input (E2).

        Parameters
        ----------
        image_shape
            ``(H, W)`` or an image's ``(H, W, C)``.
        controls, iterations, field_step, mobility
            As :meth:`render`; give the same values to get the map of that render.

        Returns
        -------
        float32 ndarray (H, W, 2): at ``[j, i]`` the input position ``(x, y)``, pixels,
        that output pixel centre ``(i + 0.5, j + 0.5)`` samples (bilinearly, edge-clamped).
        """
        shape = (int(image_shape[0]), int(image_shape[1]))
        positions = self.inverse_map(
            shape, controls, iterations=iterations, field_step=field_step, mobility=mobility
        )
        return np.ascontiguousarray(positions[..., :2])

    def close(self) -> None:
        """Release every GL object and the context. Safe to call twice."""
        self._finalizer.detach()
        self._owned.release()

    def __enter__(self) -> Renderer:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
