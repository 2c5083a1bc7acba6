"""Module functions in the shape of scikit-image: ``elasticgl.warp`` and ``elasticgl.render``.

Image first, options keyword-only. A ``uint8`` image comes back ``uint8``; a float32 or
float64 image in [0, 1] comes back in its own dtype, in [0, 1] (docs/method.md 4.10). The
GPU works in 8-bit textures, so a float image is quantised to 8 bits on the way in.

Without ``renderer=`` the functions share one :class:`~elasticgl.gpu.renderer.Renderer`,
made on first use and closed when the interpreter exits. A :class:`Renderer` serves one
thread at a time; threads that render at once should each pass their own.

Examples
--------
>>> import numpy as np
>>> import elasticgl
>>> image = np.full((24, 32, 3), 0.5, np.float32)
>>> controls = [elasticgl.ControlVector(16, 12, 6, 3, angle=90)]
>>> out = elasticgl.warp(image, controls)
>>> out.dtype, out.shape, float(out.max())  # a flat image stays flat
(dtype('float32'), (24, 32, 3), 0.501960813999176)
"""

from __future__ import annotations

import atexit
import threading
from collections.abc import Sequence
from typing import TYPE_CHECKING, Literal, TypeAlias

import numpy as np

from elasticgl.core.dtypes import FLOAT_DTYPES, to_float, to_uint8

if TYPE_CHECKING:
    from elasticgl.core.controls import ControlVector
    from elasticgl.core.mouth import MouthLayer
    from elasticgl.expression import Expression
    from elasticgl.face.detail import DetailSpec
    from elasticgl.gpu.renderer import Renderer

#: ``field_step`` as a word: ``"auto"`` (a grid spacing that bounds the error,
#: docs/method.md 4.3) or ``"exact"`` (the force sum per pixel).
FieldStepMode: TypeAlias = Literal["auto", "exact"]

__all__ = ["FieldStepMode", "render", "shared_renderer", "warp"]

_shared: Renderer | None = None
_shared_lock = threading.Lock()


def shared_renderer() -> Renderer:
    """The renderer :func:`warp` and :func:`render` use without ``renderer=``.

    Made on first use (a headless EGL context) and closed at interpreter exit.

    Raises
    ------
    RuntimeError
        EGL/OpenGL cannot start; the message says what to install.
    """
    global _shared
    with _shared_lock:
        if _shared is None:
            from elasticgl.gpu.renderer import Renderer

            _shared = Renderer()
            atexit.register(_close_shared)
        return _shared


def _close_shared() -> None:
    global _shared
    with _shared_lock:
        if _shared is not None:
            _shared.close()
            _shared = None


def _to_gpu(image: np.ndarray) -> tuple[np.ndarray, np.dtype | None]:
    """(uint8 image for the GPU, the float dtype to return or None for uint8)."""
    if not isinstance(image, np.ndarray):
        raise TypeError(f"image must be a NumPy array, got {type(image).__name__}")
    if image.dtype == np.uint8:
        return image, None
    if image.dtype in FLOAT_DTYPES:
        return to_uint8(image), image.dtype
    raise TypeError(f"image dtype must be uint8, float32 or float64, got {image.dtype}")


def _from_gpu(out: np.ndarray, dtype: np.dtype | None) -> np.ndarray:
    return out if dtype is None else to_float(out, dtype)


def warp(
    image: np.ndarray,
    controls: Sequence[ControlVector],
    *,
    iterations: int | None = None,
    field_step: float | FieldStepMode = "auto",
    renderer: Renderer | None = None,
) -> np.ndarray:
    """Warp ``image`` by the elastic forces of ``controls`` (the exact inverse, docs/method.md E2).

    Parameters
    ----------
    image
        ndarray of shape (H, W, 3) or (H, W, 4): uint8 [0, 255], or float32/float64 [0, 1].
    controls
        :class:`~elasticgl.core.controls.ControlVector` objects, in pixels.
    iterations
        At most this many Newton steps of the inverse; each pixel stops once its residual
        is below :data:`~elasticgl.core.controls.NEWTON_TOLERANCE` px (default
        :data:`~elasticgl.core.controls.DEFAULT_NEWTON_STEPS`, docs/method.md 4.2).
        The CLI's ``--iterations``.
    field_step
        ``"auto"`` (default), a grid spacing in pixels, or ``"exact"`` (docs/method.md 4.3).
    renderer
        The :class:`~elasticgl.gpu.renderer.Renderer` to use (default: the shared one).

    Returns
    -------
    ndarray of the input's shape and dtype.

    Warns
    -----
    FoldWarning
        The controls fold the warp (the picture tears there); the message names the
        offending vectors (:class:`~elasticgl.errors.FoldWarning`, docs/method.md 4.4).

    Raises
    ------
    TypeError
        ``image`` is not a uint8, float32 or float64 array.
    ValueError
        A wrong shape, float values above 1, too many vectors for the GPU, or
        ``iterations`` not a whole number 0-64; an image larger than
        ``GL_MAX_TEXTURE_SIZE`` raises :class:`~elasticgl.errors.UserError`, a ValueError too.

    Examples
    --------
    >>> import numpy as np
    >>> import elasticgl
    >>> face = np.zeros((16, 16, 3), np.uint8)
    >>> face[:, 8:] = 200  # a vertical edge at x = 8
    >>> out = elasticgl.warp(face, [elasticgl.ControlVector(8, 8, 3, 2, angle=0)])
    >>> out.dtype, int(face[8, 9, 0]), int(out[8, 9, 0]) < 50  # the edge moved right
    (dtype('uint8'), 200, True)
    """
    data, dtype = _to_gpu(image)
    r = renderer if renderer is not None else shared_renderer()
    return _from_gpu(r.warp(data, controls, iterations=iterations, field_step=field_step), dtype)


def render(
    image: np.ndarray,
    controls: Sequence[ControlVector] | Expression,
    *,
    detail: DetailSpec | None = None,
    intensity: float = 1.0,
    iterations: int | None = None,
    field_step: float | FieldStepMode = "auto",
    renderer: Renderer | None = None,
) -> np.ndarray:
    """Warp ``image`` and blend ``detail`` into the warped face: the paper's two stages.

    Parameters
    ----------
    image
        ndarray (H, W, 3) or (H, W, 4): uint8 [0, 255], or float32/float64 [0, 1].
    controls
        Control vectors in pixels, or an :class:`~elasticgl.expression.Expression` from
        :func:`~elasticgl.expression.build_expression` (its vectors, detail, mouths and
        crease layer, intensity already applied: give neither ``detail`` nor ``intensity``
        with it; ``ExpressionRequest(creases=S)`` asks for the creases, docs/method.md E7;
        every face's mouth opens as its layer says, docs/mouth.md).
    detail
        The detail source, its alignment and regions
        (:class:`~elasticgl.face.detail.DetailSpec`, docs/method.md 4.5), or None for the
        warp alone. A placed preset's is ``placed.detail``.
    intensity
        Expression intensity s >= 0 (docs/method.md E6): scales every ``d0`` and the detail
        strength; 0 gives the input back.
    iterations, field_step, renderer
        As :func:`warp` (which says what it warns about and raises).

    Returns
    -------
    ndarray of the input's shape and dtype.

    Examples
    --------
    A preset placed on the bundled sample face, at half intensity:

    >>> import elasticgl
    >>> from elasticgl.resources import data_dir
    >>> image = elasticgl.read_image(data_dir() / "hopper.jpg")
    >>> points = elasticgl.landmarks_for_image(data_dir() / "hopper.jpg", image)
    >>> placed = elasticgl.load_preset("happy").place(points, use_detail=False)
    >>> out = elasticgl.render(image, placed.controls, intensity=0.5)
    >>> out.shape == image.shape, out.dtype
    (True, dtype('uint8'))
    """
    from elasticgl.expression import Expression

    creases = None
    mouths: tuple[MouthLayer, ...] = ()
    if isinstance(controls, Expression):
        if detail is not None or intensity != 1.0:
            raise ValueError("an Expression carries its detail and intensity: give neither")
        detail = controls.detail
        mobility = controls.mobility  # its protect mask and face fade (docs/method.md 4.12)
        creases = controls.creases
        mouths = controls.mouths
        controls = controls.controls
    else:
        mobility = None
    data, dtype = _to_gpu(image)
    r = renderer if renderer is not None else shared_renderer()
    out = r.render(
        data,
        controls,
        detail=detail,
        intensity=intensity,
        iterations=iterations,
        field_step=field_step,
        mobility=mobility,
        creases=creases,
        mouth=mouths,
    )
    return _from_gpu(out, dtype)
