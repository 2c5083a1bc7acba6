"""The NumPy reference: the maths of METHOD.md written for clarity, not speed.

This module is the truth the GPU path is tested against. Every function loops over
control vectors in plain NumPy, in float64.

Warp section (METHOD.md 1.2-1.3, E1, E2):
    r_i = R . u, r_q = R . n                                  (eq. 1, 2)
    g   = exp(-r_i^2 / (2 sigma_i^2)) * exp(-r_q^2 / (2 sigma_q^2))   (eq. 3 with E1)
    d   = sum_k d0_k * g_k * u_k                             (eq. 4-6, summed)
    out(x) = in(T^-1(x)),  T(y) = y + d(y)                   (E2)
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .controls import ControlVector


def _terms(points: np.ndarray, c: ControlVector) -> tuple[np.ndarray, ...]:
    """Per-vector quantities at ``points`` (N, 2): g, r_i, r_q, u, n."""
    u = np.array(c.direction)
    n = np.array([-u[1], u[0]])  # the unit normal of u
    rel = points - np.array([c.x, c.y])  # R = A - P1
    r_i = rel @ u  # eq. 1
    r_q = rel @ n  # eq. 2
    sigma_q = c.sigma_q if c.sigma_q is not None else c.sigma
    g = np.exp(-(r_i**2) / (2 * c.sigma**2)) * np.exp(-(r_q**2) / (2 * sigma_q**2))  # eq. 3
    return g, r_i, r_q, u, n


def displacement(points: np.ndarray, controls: Sequence[ControlVector]) -> np.ndarray:
    """The displacement field ``d`` (eq. 3-6 with E1, summed over vectors).

    Parameters
    ----------
    points
        ndarray of shape (N, 2): positions (x, y) in pixels.
    controls
        The control vectors.

    Returns
    -------
    ndarray of shape (N, 2), float64: ``d(A)`` in pixels.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    d = np.zeros_like(points)
    for c in controls:
        g, _, _, u, _ = _terms(points, c)
        d += c.d0 * g[:, None] * u[None, :]  # eq. 4-6: d = d0 |F| (cos theta, sin theta)
    return d


def jacobian(points: np.ndarray, controls: Sequence[ControlVector]) -> np.ndarray:
    """The Jacobian ``grad d`` at ``points``: ndarray (N, 2, 2), ``J[:, i, j] = dd_i/dx_j``.

    For one vector ``d = d0 g u`` and ``grad g = -g (r_i / sigma_i^2 u + r_q / sigma_q^2 n)``.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    jac = np.zeros((len(points), 2, 2))
    for c in controls:
        g, r_i, r_q, u, n = _terms(points, c)
        sigma_q = c.sigma_q if c.sigma_q is not None else c.sigma
        grad_g = -g[:, None] * (
            (r_i / c.sigma**2)[:, None] * u[None, :] + (r_q / sigma_q**2)[:, None] * n[None, :]
        )
        jac += c.d0 * u[None, :, None] * grad_g[:, None, :]
    return jac


def pixel_centres(shape: tuple[int, int]) -> np.ndarray:
    """Pixel-centre positions of an image of ``shape = (H, W)``: ndarray (H, W, 2)."""
    height, width = shape
    xs = np.arange(width) + 0.5
    ys = np.arange(height) + 0.5
    return np.stack(np.meshgrid(xs, ys), axis=-1)


def inverse_map(
    shape: tuple[int, int], controls: Sequence[ControlVector], *, iterations: int = 12
) -> np.ndarray:
    """For each output pixel centre ``x``, the source position ``y`` with ``y + d(y) = x``.

    Newton's method on ``F(y) = y + d(y) - x`` with the analytic Jacobian, started from
    the first-order guess ``y_0 = x - d(x)`` (E2). Where ``I + J`` is singular (a fold) the
    step falls back to the fixed-point step ``y <- x - d(y)``.

    Returns
    -------
    ndarray of shape (H, W, 2), float64.
    """
    x = pixel_centres(shape).reshape(-1, 2)
    y = x - displacement(x, controls)
    for _ in range(iterations):
        residual = y + displacement(y, controls) - x
        jac = jacobian(y, controls)
        a = 1 + jac[:, 0, 0]
        b = jac[:, 0, 1]
        c = jac[:, 1, 0]
        d = 1 + jac[:, 1, 1]
        det = a * d - b * c
        ok = np.abs(det) > 1e-6
        safe = np.where(ok, det, 1.0)
        step_x = np.where(ok, (d * residual[:, 0] - b * residual[:, 1]) / safe, residual[:, 0])
        step_y = np.where(ok, (-c * residual[:, 0] + a * residual[:, 1]) / safe, residual[:, 1])
        y = y - np.stack([step_x, step_y], axis=1)
    return y.reshape(*shape, 2)


def bilinear_sample(image: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """Sample ``image`` (H, W, C) bilinearly at ``positions`` (..., 2), clamping to the edge.

    Positions are in pixels with pixel centres at ``i + 0.5`` (GL_LINEAR with
    CLAMP_TO_EDGE samples the same way). Returns float64 of shape (..., C).
    """
    image = np.asarray(image, dtype=np.float64)
    height, width = image.shape[:2]
    fx = positions[..., 0] - 0.5
    fy = positions[..., 1] - 0.5
    x0 = np.floor(fx)
    y0 = np.floor(fy)
    wx = (fx - x0)[..., None]
    wy = (fy - y0)[..., None]
    x0i = x0.astype(np.int64)
    y0i = y0.astype(np.int64)

    def at(yy: np.ndarray, xx: np.ndarray) -> np.ndarray:
        return image[np.clip(yy, 0, height - 1), np.clip(xx, 0, width - 1)]

    top = at(y0i, x0i) * (1 - wx) + at(y0i, x0i + 1) * wx
    bottom = at(y0i + 1, x0i) * (1 - wx) + at(y0i + 1, x0i + 1) * wx
    return top * (1 - wy) + bottom * wy


def warp(
    image: np.ndarray, controls: Sequence[ControlVector], *, iterations: int = 12
) -> np.ndarray:
    """The exact inverse warp ``out(x) = in(T^-1(x))`` (E2), bilinear, edge-clamped.

    Parameters
    ----------
    image
        uint8 ndarray (H, W, C).
    controls
        The control vectors in pixels.
    iterations
        Newton steps for the inverse (12 reaches float64 precision where fold-free).

    Returns
    -------
    float64 ndarray (H, W, C) in the input's value range (not rounded).
    """
    positions = inverse_map(image.shape[:2], controls, iterations=iterations)
    return bilinear_sample(image, positions)


def first_order_warp(image: np.ndarray, controls: Sequence[ControlVector]) -> np.ndarray:
    """The first-order backward map ``out(x) = in(x - d(x))``: what a naive renderer does."""
    x = pixel_centres(image.shape[:2])
    y = x - displacement(x.reshape(-1, 2), controls).reshape(x.shape)
    return bilinear_sample(image, y)
