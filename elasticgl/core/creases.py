"""Creases from the warp's own strain: the maths and its NumPy reference (docs/method.md E7).

Where the expression compresses skin, skin folds across the compression. Per output pixel
centre ``x`` (E7):

    y0 = x - d(x),   y1 = y0 - (I + J(y0))^-1 (y0 + d(y0) - x)   (one Newton step, 4.2)
    A  = I + J(y0)                     the forward Jacobian of T at the skin point
    s_min, v = the smaller singular value of A and its right singular vector
    c  = clamp(1 - s_min, 0, 1)        compression; 0 where nothing compresses
    q  = clamp((s_max - s_min) / ANISOTROPY, 0, 1)   skin squeezed evenly bunches, not folds
    (w, P, k, theta, g) = crease map at y1: weight, region centre P (px), 1 / wavelength k
                      (px^-1), the fold normal n = (cos theta, sin theta) the region
                      expects and how much g (a = 0 where the map's support s at y0 is 0)
    u  = normalize((1 - g) v + g (v . n) n)   the direction the folds run across (v where
                                       g = 0; the region's own normal n where g = 1)
    t  = k (y1 - P) . u                fold phase in cycles, across the fold lines
    K' = min(K, (1 / (2 pi k AA_SIGMA))^2, 3.75)   the sharpness the pixel grid can show
    f  = exp(-K' (1 - cos 2 pi t))     fold profile: 1 in a fold's valley
    e  = G_s c q / (1 + G_s c q / SATURATION)  the fold's share of the squeeze (G_s =
                                       STRAIN_GAIN),
                                       at most SATURATION
    o  = 1 - g + g (v . n)^2           a fold across the expected direction only, where g = 1
    a  = strength * e * o * w * smoothstep(MIN_WAVELENGTH, 2 MIN_WAVELENGTH, 1 / k)
    s  = a D 2 pi K' sin(2 pi t) f (u . l) / l_z    the fold's slope toward the light
    r_f = (1 - SHADE_LIMIT tanh(OCCLUSION D a (f - f_mean(K')) / SHADE_LIMIT))
          (1 + SLOPE_LIMIT tanh(s / SLOPE_LIMIT))

Bulges, where skin gathers and rounds (the bulge weight ``b`` of the map, at ``y0``):

    G(y) = clamp(1 - det A(y), 0, 1)   how much area the skin lost: it gathers
    h(y) = strength B b(y) G(y) / (1 + G(y) / SATURATION)      bulge height, pixels
    grad h = (h(y0 + delta e_x) - h(y0 - delta e_x), h(y0 + delta e_y) - h(y0 - delta e_y))
             / (2 delta)
    z = (the mean of h at those four points - h(y0)) / delta     < 0 on a bulge's top
    r   = (1 - grad h . l_xy / l_z) / sqrt(1 + |grad h|^2) (1 - CURVATURE z)
    r_b = 1 + BULGE_LIMIT tanh((r - 1) / BULGE_LIMIT)          (1 where b(y0) = 0)
    r_b <- 1 + (r_b - 1) (1 - q + q (v . x_f)^2)   a selective bulge (b < 0, |b| its
                                                 weight): skin squeezed along the face's
                                                 horizontal x_f gathers there, not across
    ratio = (r_f > 1 ? (1 + r_f) / 2 : r_f) r_b   a fold's lit side brightens half as
                                                 much as its shade darkens
    out_c = clamp(warped_c * ratio ** (1 + (TINT_c - 1) min(chroma / CHROMA, 1)), 0, 255)
                chroma = (max - min) / max of the pixel's RGB; alpha kept

``h = -a D f / k`` is the fold's height (``D`` its depth over its wavelength ``1 / k``:
narrow folds are shallow), its slope along the image ``grad h = a D 2 pi K' sin(2 pi t) f u``
(through ``t`` only: ``a`` and ``u`` vary over many wavelengths), shaded by Lambert's law
to first order against the photo's light ``l = (l_x, l_y, l_z)`` (a unit vector, ``l_z``
toward the viewer), the slope's shading bounded softly by ``SLOPE_LIMIT`` (a side light
must not turn a shallow fold into an engraved groove with a white rim). The valley's
width ``1 / (2 pi k sqrt K')`` px is at least ``AA_SIGMA`` px, so a fold is never
narrower than the pixel grid can draw (no stair-stepped or shimmering line), and folds
whose wavelength is under ``2 MIN_WAVELENGTH`` px fade out: a small face folds softly,
its finest lines not at all. The valley is darkened by ``OCCLUSION`` against the profile's mean
over a period, ``f_mean(K) = e^-K I_0(K)``, so a field of folds darkens its valleys and
lightens their crests without shading the region as a whole (the blotch figure of E5b
stays low). ``f`` and ``sin`` are even and odd in ``t`` and ``u`` enters as ``u (u . l)``
(``u`` is odd in ``v``), so the sign of the singular vector does not matter. A fold
brightens half as much as it darkens: skin scatters light into its shadows, and a crest as
bright as its valley is dark reads as a carving or a drawn white line. In coloured skin the
shade is warmer than a grey multiple of the skin (light scattered under the skin comes back
red): the ratio acts per channel with the exponents ``TINT``, in proportion to the pixel's
own chroma, so a grey photo stays grey. Every term carries ``strength`` and the strain, so
the layer is exactly the warped image where nothing compresses or ``strength = 0``.

Images here are float levels [0, 255], as in :func:`elasticgl.core.reference.transfer_detail`
(the GPU tolerance is stated in levels).
"""

from __future__ import annotations

from collections.abc import Sequence
import copy
import dataclasses
from dataclasses import dataclass

import numpy as np

from elasticgl.core.controls import ControlVector
from elasticgl.core.grid import pixel_centres
from elasticgl.core.reference import bilinear_sample, displacement, jacobian, sample_mobility

#: How much a fold's valley is darkened per unit of depth ``D a`` (ambient occlusion of
#: the fold: a shallow fold of a smooth face darkens less), and the most it darkens (the
#: tanh's bound, a fraction of the skin's value): a valley that went black reads as ink.
OCCLUSION = 4.0
SHADE_LIMIT = 0.4
#: The most a fold's slope toward (or away from) the light changes skin, a fraction of its
#: value (the tanh's bound): shading beyond it reads as a carving, not a fold.
SLOPE_LIMIT = 0.12
#: The narrowest fold valley drawn, pixels (the profile's standard deviation across the
#: fold): below it a valley is thinner than a pixel and aliases into a drawn, stepped line.
AA_SIGMA = 0.9
#: Folds of a wavelength under twice this (pixels) fade out, and vanish under it.
MIN_WAVELENGTH = 3.0
#: The largest sharpness the profile takes (the domain of :func:`profile_mean`).
MAX_SHARPNESS = 3.75
#: The most compression a fold takes up: ``e`` rises as ``c q`` at first (so the layer
#: scales with intensity) and never passes this (a fold does not deepen without bound).
SATURATION = 0.15
#: How much a small compression counts before it saturates: a gentle squeeze (a nose
#: wrinkled by 10 % compression) folds visibly, a strong one no deeper than SATURATION.
STRAIN_GAIN = 2.0
#: The difference of singular values at which a compression folds fully (below it, skin
#: squeezed nearly evenly in every direction has no fold direction: it bunches).
ANISOTROPY = 0.08
#: The most a bulge brightens or darkens skin (a fraction of its value, a tanh's bound:
#: no plateau with an edge): a cheek that rounds catches the light, it does not shine.
BULGE_LIMIT = 0.08
#: How much a bulge's curvature shades it: its rounded top (the height above its four
#: neighbours' mean, over the step) catches light and its base, where it meets the skin
#: around, falls into shade, whatever the light's direction (a frontally lit lift reads).
CURVATURE = 1.5
#: The per-channel exponents of the ratio in saturated skin (R, G, B), and the chroma
#: ``(max - min) / max`` at which they apply fully (greyer pixels take them in proportion).
TINT = (0.8, 1.0, 1.15)
CHROMA = 0.3
#: Where ``|det(I + J)|`` is below this the Newton step falls back to fixed point (as 4.2).
SINGULAR_DET = 1e-6


@dataclass(frozen=True)
class CreaseShading:
    """The per-face constants of E7.

    Attributes
    ----------
    depth
        ``D``: a fold's depth over its wavelength at full compression (dimensionless).
    sharpness
        ``K`` >= 0: 0 is a sine of folds, larger is narrower valleys.
    light
        ``(l_x, l_y, l_z)``: unit vector toward the light, image axes (x right, y down),
        ``l_z > 0`` toward the viewer.
    strength
        The crease strength (``--creases``); 0 leaves the image exactly as it is.
    bulge
        ``B``: a bulge's height in pixels at full gathering.
    bulge_step
        ``delta``: the step of the bulge's finite differences, pixels (> 0).
    axis
        ``x_f``: the face's horizontal in the image, a unit vector; a selective bulge
        (``b < 0`` in the map) gathers only with compression along it.
    """

    depth: float
    sharpness: float
    light: tuple[float, float, float]
    strength: float = 1.0
    bulge: float = 0.0
    bulge_step: float = 2.0
    axis: tuple[float, float] = (1.0, 0.0)

    def __post_init__(self) -> None:
        ax, ay = (float(v) for v in self.axis)
        if not abs(float(np.hypot(ax, ay)) - 1.0) < 1e-6:
            raise ValueError(f"axis must be a unit vector, got {self.axis!r}")
        if not (float(self.bulge_step) > 0.0 and np.isfinite(self.bulge_step)):
            raise ValueError(f"bulge_step must be finite and > 0, got {self.bulge_step!r}")
        for name in ("depth", "sharpness", "strength", "bulge"):
            value = float(getattr(self, name))
            if not (value >= 0.0 and np.isfinite(value)):
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        lx, ly, lz = (float(v) for v in self.light)
        norm = float(np.sqrt(lx * lx + ly * ly + lz * lz))
        if not (lz > 0.0 and abs(norm - 1.0) < 1e-6):
            raise ValueError(f"light must be a unit vector with l_z > 0, got {self.light!r}")

    @property
    def profile_mean(self) -> float:
        """``f_mean = e^-K I_0(K)``: the mean of the fold profile over one period, at the
        face's sharpness ``K`` (capped at MAX_SHARPNESS)."""
        k = min(float(self.sharpness), MAX_SHARPNESS)
        return float(np.exp(-k) * np.i0(k))

    def with_strength(self, strength: float) -> CreaseShading:
        """The same shading at another crease strength."""
        return dataclasses.replace(self, strength=float(strength))


def strain(forward: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Singular values and the compressed direction of forward Jacobians ``A = I + J``.

    Parameters
    ----------
    forward
        ndarray (N, 2, 2): ``A[:, i, j] = dT_i / dy_j``.

    Returns
    -------
    (s_min, s_max, v): ndarrays (N,), (N,), (N, 2); ``v`` the unit right singular vector of
    ``s_min`` (the source direction that ``T`` shortens most), sign arbitrary.
    """
    a = np.asarray(forward, dtype=np.float64)
    ata = np.einsum("nki,nkj->nij", a, a)  # A^T A, symmetric
    p, q, r = ata[:, 0, 0], ata[:, 0, 1], ata[:, 1, 1]
    mean = 0.5 * (p + r)
    radius = np.hypot(0.5 * (p - r), q)
    low = np.maximum(mean - radius, 0.0)
    high = mean + radius
    # eigenvector of the smaller eigenvalue: the better conditioned of two formulas
    v1 = np.stack([q, low - p], axis=-1)
    v2 = np.stack([low - r, q], axis=-1)
    use1 = (np.abs(low - p) >= np.abs(low - r))[:, None]
    v = np.where(use1, v1, v2)
    length = np.hypot(v[:, 0], v[:, 1])
    isotropic = length < 1e-12  # A^T A = m I: every direction is equally compressed
    v = np.where(
        isotropic[:, None], np.array([1.0, 0.0]), v / np.where(isotropic, 1, length)[:, None]
    )
    return np.sqrt(low), np.sqrt(high), v


def profile_mean(sharpness: np.ndarray) -> np.ndarray:
    """``e^-K I_0(K)`` for ``0 <= K <= 3.75``: Abramowitz and Stegun 9.8.1 (error under
    2e-7), the polynomial the shader evaluates too."""
    t = (np.asarray(sharpness, dtype=np.float64) / 3.75) ** 2
    i0 = 1.0 + t * (
        3.5156229
        + t * (3.0899424 + t * (1.2067492 + t * (0.2659732 + t * (0.0360768 + t * 0.0045813))))
    )
    mean: np.ndarray = np.exp(-np.asarray(sharpness, dtype=np.float64)) * i0
    return mean


def smoothstep(edge0: float, edge1: float, x: np.ndarray) -> np.ndarray:
    """GLSL's ``smoothstep``: 0 below ``edge0``, 1 above ``edge1``, a cubic between."""
    t = np.clip((np.asarray(x, dtype=np.float64) - edge0) / (edge1 - edge0), 0.0, 1.0)
    step: np.ndarray = t * t * (3.0 - 2.0 * t)
    return step


def fold_ratio(
    depth_a: np.ndarray,
    phase: np.ndarray,
    along_light: np.ndarray,
    shading: CreaseShading,
    wavenumber: np.ndarray,
) -> np.ndarray:
    """E7's fold shading ``r_f`` from ``a = strength e o w``, the phase ``t``, ``v . l`` and
    the map's ``k`` (px^-1; all ndarrays of one shape); 1 where ``a = 0``."""
    wavelength = 1.0 / np.maximum(wavenumber, 1e-6)
    limit = (wavelength / (2.0 * np.pi * AA_SIGMA)) ** 2
    sharp = np.minimum(np.minimum(limit, shading.sharpness), MAX_SHARPNESS)
    mean = np.where(sharp < shading.sharpness, profile_mean(sharp), shading.profile_mean)
    depth_a = depth_a * smoothstep(MIN_WAVELENGTH, 2.0 * MIN_WAVELENGTH, wavelength)
    turn = 2.0 * np.pi * phase
    profile = np.exp(-sharp * (1.0 - np.cos(turn)))
    slope = depth_a * shading.depth * 2.0 * np.pi * sharp * np.sin(turn) * profile
    lz = shading.light[2]
    deep = OCCLUSION * shading.depth * depth_a * (profile - mean)
    occlusion = SHADE_LIMIT * np.tanh(deep / SHADE_LIMIT)
    lit = SLOPE_LIMIT * np.tanh(slope * along_light / (lz * SLOPE_LIMIT))
    ratio: np.ndarray = (1.0 - occlusion) * (1.0 + lit)
    return ratio


def warp_field(
    points: np.ndarray, controls: Sequence[ControlVector], mobility: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray]:
    """The warp's own displacement and Jacobian at ``points`` (N, 2): ``d`` and ``J``, or
    with the protect mask's ``mobility`` (H, W) ``m d`` and ``m J + d grad(m)^T``
    (docs/method.md 4.12)."""
    d = displacement(points, controls)
    jac = jacobian(points, controls)
    if mobility is None:
        return d, jac
    m, grad = sample_mobility(mobility, points)
    return m[:, None] * d, m[:, None, None] * jac + d[:, :, None] * grad[:, None, :]


def crease_layer(
    warped: np.ndarray,
    controls: Sequence[ControlVector],
    crease_map: np.ndarray,
    shading: CreaseShading,
    *,
    mobility: np.ndarray | None = None,
) -> np.ndarray:
    """The crease layer of E7 on a warped image, in float64: the reference for the GPU pass.

    Parameters
    ----------
    warped
        ndarray (H, W, C), float levels [0, 255]: the warped (and detailed) frame.
    controls
        The control vectors the frame was warped with.
    crease_map
        ndarray (H, W, 8) float, in source (neutral) pixels: ``(w, P_x, P_y, k, theta, g,
        b, s)`` (:func:`elasticgl.face.creases.crease_map`); sampled bilinearly, edge
        clamped. Where ``s`` sampled at ``y0`` is 0 the pixel is left as it is.
    shading
        The per-face constants.
    mobility
        The protect mask's mobility (float (H, W) in [0, 1], docs/method.md 4.12) the warp
        multiplied its displacement by; the strain is then that field's. None: none.

    Returns
    -------
    ndarray (H, W, C) float64 in [0, 255]; alpha (C = 4) kept.
    """
    warped = np.asarray(warped, dtype=np.float64)
    cmap = np.asarray(crease_map, dtype=np.float64)
    height, width = warped.shape[:2]
    x = pixel_centres((height, width)).reshape(-1, 2)
    y0 = x - warp_field(x, controls, mobility)[0]
    d0, jac0 = warp_field(y0, controls, mobility)
    forward = jac0 + np.eye(2)[None]
    residual = y0 + d0 - x
    det = np.linalg.det(forward)
    safe = np.abs(det) > SINGULAR_DET
    solve = np.linalg.solve(
        np.where(safe[:, None, None], forward, np.eye(2)[None]), residual[..., None]
    )[..., 0]
    y1 = y0 - np.where(safe[:, None], solve, residual)
    s_min, s_max, v = strain(forward)
    compression = np.clip(1.0 - s_min, 0.0, 1.0)
    anisotropy = np.clip((s_max - s_min) / ANISOTROPY, 0.0, 1.0)
    sample = bilinear_sample(cmap, y1).reshape(-1, 8)
    weight, centre, k = sample[:, 0], sample[:, 1:3], sample[:, 3]
    normal = np.stack([np.cos(sample[:, 4]), np.sin(sample[:, 4])], axis=-1)
    along = np.einsum("ni,ni->n", v, normal)
    orientation = 1.0 - sample[:, 5] + sample[:, 5] * along**2
    # the fold runs across u: the squeeze's direction, turned toward the expected normal by
    # the selectivity (a single crease follows its own line, not a line through P across v)
    g = sample[:, 5]
    u = (1.0 - g)[:, None] * v + (g * along)[:, None] * normal
    length = np.hypot(u[:, 0], u[:, 1])
    u = np.where((length > 1e-9)[:, None], u / np.where(length > 1e-9, length, 1.0)[:, None], v)
    phase = k * np.einsum("ni,ni->n", y1 - centre, u)
    light = np.array(shading.light[:2])
    squeeze = STRAIN_GAIN * compression * anisotropy
    depth_a = shading.strength * squeeze / (1.0 + squeeze / SATURATION) * orientation * weight
    at_y0 = bilinear_sample(cmap[..., 6:8], y0).reshape(-1, 2)  # (b, s) at y0
    supported = at_y0[:, 1] != 0.0
    depth_a = np.where(supported, depth_a, 0.0)
    ratio = fold_ratio(depth_a, phase, u @ light, shading, k)
    ratio = np.where(ratio > 1.0, 0.5 * (1.0 + ratio), ratio)
    bw = at_y0[:, 0]
    bulgy = supported & (bw != 0.0) & (shading.strength * shading.bulge > 0.0)
    if bulgy.any():
        bulged = bulge_ratio(
            y0[bulgy], np.abs(bw[bulgy]), det[bulgy], controls, cmap, shading, mobility
        )
        # a selective bulge (b < 0) gathers only where skin is squeezed along the face's
        # horizontal (or evenly: q = 0)
        along = (v[bulgy] @ np.array(shading.axis)) ** 2
        q = anisotropy[bulgy]
        share = np.where(bw[bulgy] < 0.0, 1.0 - q + q * along, 1.0)
        ratio[bulgy] *= 1.0 + (bulged - 1.0) * share
    out = warped.reshape(-1, warped.shape[2]).copy()
    out[:, :3] *= tinted(out[:, :3], ratio)
    shaded: np.ndarray = np.clip(out, 0.0, 255.0).reshape(warped.shape)
    return shaded


def tinted(rgb: np.ndarray, ratio: np.ndarray) -> np.ndarray:
    """The per-channel factors ``ratio ** (1 + (TINT - 1) min(chroma / CHROMA, 1))`` (N, 3)
    of pixels ``rgb`` (N, 3) and their ratios (N,) > 0."""
    high = rgb.max(axis=1)
    chroma = np.where(high > 0.0, (high - rgb.min(axis=1)) / np.where(high > 0, high, 1), 0.0)
    share = np.minimum(chroma / CHROMA, 1.0)
    exponent = 1.0 + (np.array(TINT) - 1.0)[None, :] * share[:, None]
    factors: np.ndarray = ratio[:, None] ** exponent
    return factors


def bulge_height(weight: np.ndarray, det: np.ndarray, shading: CreaseShading) -> np.ndarray:
    """E7's bulge height ``h`` (pixels) from the bulge weight ``b`` and ``det A``."""
    gather = np.clip(1.0 - det, 0.0, 1.0)
    height: np.ndarray = shading.strength * shading.bulge * weight * gather
    saturated: np.ndarray = height / (1.0 + gather / SATURATION)
    return saturated


def bulge_ratio(
    y0: np.ndarray,
    weight: np.ndarray,
    det: np.ndarray,
    controls: Sequence[ControlVector],
    crease_map: np.ndarray,
    shading: CreaseShading,
    mobility: np.ndarray | None = None,
) -> np.ndarray:
    """E7's bulge shading ``r_b`` at skin points ``y0`` (N, 2), with ``b`` and ``det A``
    there; the central differences sample the map and the analytic Jacobian."""
    step = shading.bulge_step
    here = bulge_height(weight, det, shading)
    heights = []
    for offset in ((step, 0.0), (-step, 0.0), (0.0, step), (0.0, -step)):
        p = y0 + np.array(offset)
        b = np.abs(bilinear_sample(crease_map[..., 6:7], p).reshape(-1))
        d = np.linalg.det(warp_field(p, controls, mobility)[1] + np.eye(2)[None])
        heights.append(bulge_height(b, d, shading))
    east, west, south, north = heights
    gx, gy = (east - west) / (2.0 * step), (south - north) / (2.0 * step)
    rise = (east + west + south + north) / 4.0 - here  # < 0 on the top, > 0 at the base
    lx, ly, lz = shading.light
    ratio = (1.0 - (gx * lx + gy * ly) / lz) / np.sqrt(1.0 + gx * gx + gy * gy)
    ratio = ratio * (1.0 - CURVATURE * rise / step)
    limited: np.ndarray = 1.0 + BULGE_LIMIT * np.tanh((ratio - 1.0) / BULGE_LIMIT)
    return limited


@dataclass(frozen=True, eq=False)
class PreparedCreases:
    """A crease layer prepared for one image on the CPU (by :mod:`elasticgl.face.creases`):
    what the GPU pass takes. Frozen, its map read-only, compared by identity (the pipeline
    uploads a map only when it is not the one it holds).

    Attributes
    ----------
    map
        float32 (H, W, 8) ``(w, P_x, P_y, k, theta, g, b, s)`` in the image's pixels
        (:func:`crease_layer`'s ``crease_map``).
    shading
        The per-face constants, the strength among them.
    """

    map: np.ndarray
    shading: CreaseShading

    def __post_init__(self) -> None:
        data = np.array(self.map, dtype=np.float32)
        if data.ndim != 3 or data.shape[2] != 8:
            raise ValueError(f"a crease map must have shape (H, W, 8), got {data.shape}")
        data.flags.writeable = False
        object.__setattr__(self, "map", data)

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) of the image it was prepared for."""
        return (int(self.map.shape[0]), int(self.map.shape[1]))

    @property
    def strength(self) -> float:
        """The crease strength (0: the layer is off)."""
        return self.shading.strength

    def with_shading(self, shading: CreaseShading) -> PreparedCreases:
        """The same map (shared: it is read-only, so the GPU keeps it uploaded) with
        another ``shading`` (a video frame's strength and scale)."""
        if not isinstance(shading, CreaseShading):
            raise TypeError(f"shading must be a CreaseShading, got {type(shading).__name__}")
        other = copy.copy(self)  # no __post_init__: the map is not copied
        object.__setattr__(other, "shading", shading)
        return other
