"""The mouth seam and the two-sided field (docs/mouth.md): lips that part, a jaw that drops.

NumPy only, float64: the truth ``shaders/mouth.glsl`` is tested against.

Frame. The seam's chord runs from the mouth corner on the image's left (landmark 48) to
the other (54): centre ``c``, unit axis ``e``, half length ``a``; ``n = (-e_y, e_x)`` is
the unit normal pointing down the face. A point ``y`` has ``t = (y - c) . e / a`` and
``o = (y - c) . n``.

Seams. The upper inner lip (48, 60, 61, 62, 63, 64, 54) and the lower one (48, 60, 67, 66,
65, 64, 54) are each a quartic ``o = s(t)`` fitted by least squares (the lower one is
``max(s_L, s_U)``, so the lips never cross; lips nowhere ``CLOSED_GAP`` apart are closed,
and both seams are their mean; open ones are moved ``OPEN_MARGIN (1 - t^2)`` apart). The
upper side of the face is ``o <= s_U(t)``, the lower side ``o >= s_L(t)``, inside the slab
``|t| < 1``; the neutral's own opening (if any) lies between.

Fields. The vectors that move both sides give ``d_b``; the upper side's give ``d_u``, the
lower side's ``d_l`` and the jaw drop ``d_j``. Each side has one smooth sheet

    D_side(y) = d_b + d_u + m_side(y) (d_l + d_j - d_u)

    m_s(y) = smoothstep(-w, w, o - o_0)             (the smooth split; w = SPLIT_WIDTH IOD)
    T(t)   = (1 - t^4)^2 for |t| < 1, else 0         (the taper: 1 mid-mouth, 0 at corners)
    m_U = m_s (1 - T),   m_L = m_s (1 - T) + T

so ``D_L - D_U = T (d_l + d_j - d_u)``: the sheets differ only inside the slab, and by an
amount that tapers to 0 (with its slope) at the corners, so the field is single-valued and
C1 everywhere except across the seam. A pixel ``x`` is mapped through each sheet's inverse
(the damped Newton solve of docs/method.md 4.2 on ``y + D_side(y) = x``); the upper sheet
owns it when its ``y_U`` lies on the upper side, the lower when ``y_L`` lies on the lower
side, and where neither does the pixel is the mouth interior. Outside the slab the two
sheets are the same map and the upper one owns every pixel.

Jaw. ``d_j = drop A(p) B_top(o) B_neck(q) n``, with ``p`` the position across the jaw
between the two hinges (``p = +-1`` at the hinges, estimated from the jaw line's upper
points 0-1 and 15-16), ``A = (1 - p^2)^2`` (the lower face turns about the hinges: the
middle moves most, the jaw's angles hardly), ``B_neck = 1 - smoothstep(0, f, q)`` fading
below the chin (``q`` below landmark 8, ``f >= NECK_RATIO drop`` so the neck is never
folded) and ``B_top = smoothstep(o_0 - 2 w, o_0 - w, o)`` bounding it above.

Edge. Each side's coverage of ``x`` is ``clamp(0.5 - v / |grad_x v|, 0, 1)`` with ``v`` the
signed offset of its ``y`` from its seam (``grad_x v = (I + J)^-T grad_y v``): an
anti-aliased lip edge one output pixel wide.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal, Protocol, TypeAlias

import numpy as np

from elasticgl.core import reference
from elasticgl.core.controls import CUTOFF_SIGMAS, ControlVector, scale_controls
from elasticgl.core.grid import pixel_centres

Side: TypeAlias = Literal["upper", "lower", "both"]
SIDES: tuple[Side, ...] = ("upper", "lower", "both")

#: the smooth split's half width ``w`` in IOD: beside the corners the cheeks change from
#: the upper side's motion to the lower side's over ``2 w``.
SPLIT_WIDTH = 0.35
#: the neck below the chin fades the jaw drop out over at least this many times the drop
#: (a smoothstep's slope peaks at 1.5 / f, so ``det >= 1 - 1.5 / NECK_RATIO``).
NECK_RATIO = 2.5
#: and over at least this many IOD.
NECK_MIN = 0.9
#: the quartic's degree for each seam.
SEAM_DEGREE = 4
#: a neutral whose inner lips are nowhere further apart than this (IOD) is closed: both
#: seams become their mean, so a landmark's noise opens no sliver of interior.
CLOSED_GAP = 0.06
#: an open neutral's seams lie this far (IOD, times ``1 - t^2``) outside the fitted inner
#: lips: the landmarks sit a pixel or two inside the lips' edge, and the teeth there would
#: otherwise ride the lips (specks of teeth between lips that close over them).
OPEN_MARGIN = 0.012
#: landmarks of the upper and lower inner lips, carried to the outer corners.
UPPER_SEAM = (48, 60, 61, 62, 63, 64, 54)
LOWER_SEAM = (48, 60, 67, 66, 65, 64, 54)
#: landmarks whose mean is each hinge of the jaw (image left, image right).
HINGES = ((0, 1), (15, 16))


def smoothstep(lo: float, hi: float, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``smoothstep(lo, hi, x)`` as GLSL defines it, and its derivative in ``x``."""
    width = hi - lo
    s = np.clip((x - lo) / width, 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s), 6.0 * s * (1.0 - s) / width


def taper(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``T(t) = (1 - t^4)^2`` inside ``|t| < 1`` (else 0) and ``dT/dt``."""
    inside = np.abs(t) < 1.0
    q = np.where(inside, 1.0 - t**4, 0.0)
    return q * q, np.where(inside, -8.0 * t**3 * q, 0.0)


@dataclass(frozen=True)
class MouthSeam:
    """The mouth's chord and its two inner-lip seams, in pixels.

    ``upper`` and ``lower`` are the quartics' coefficients, lowest power first, in
    ``o = sum_k c_k t^k``. ``iod`` is the face's interocular distance in pixels.
    """

    centre: tuple[float, float]
    axis: tuple[float, float]
    half: float
    upper: tuple[float, ...]
    lower: tuple[float, ...]
    iod: float

    @property
    def normal(self) -> tuple[float, float]:
        """The chord's unit normal pointing down the face."""
        return (-self.axis[1], self.axis[0])

    @property
    def split_offset(self) -> float:
        """``o_0``: where the smooth split is half way, the mean of the seams over the slab."""
        return 0.5 * (_mean_poly(self.upper) + _mean_poly(self.lower))

    @property
    def split_width(self) -> float:
        """``w`` in pixels."""
        return SPLIT_WIDTH * self.iod

    def frame(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(t, o)`` of ``points`` (N, 2)."""
        rel = np.asarray(points, dtype=np.float64) - np.array(self.centre)
        return rel @ np.array(self.axis) / self.half, rel @ np.array(self.normal)

    def seam(self, which: Literal["upper", "lower"], t: np.ndarray) -> tuple[np.ndarray, ...]:
        """The seam's offset ``s(t)`` and slope ``ds/dt`` (the lower one never above the upper)."""
        su, du = _poly(self.upper, t)
        if which == "upper":
            return su, du
        sl, dl = _poly(self.lower, t)
        below = sl >= su
        return np.where(below, sl, su), np.where(below, dl, du)

    def offset(self, which: Literal["upper", "lower"], points: np.ndarray) -> np.ndarray:
        """``v = o - s(t)``: signed pixels below that seam (positive down the face)."""
        t, o = self.frame(points)
        v: np.ndarray = o - self.seam(which, t)[0]
        return v

    def gap(self, t: np.ndarray) -> np.ndarray:
        """The neutral's own opening ``s_L(t) - s_U(t)`` in pixels (0 on a closed mouth)."""
        gap: np.ndarray = self.seam("lower", t)[0] - self.seam("upper", t)[0]
        return gap

    def to_image(self, t: np.ndarray, o: np.ndarray) -> np.ndarray:
        """Points (N, 2) at frame coordinates ``(t, o)``."""
        c, e, n = np.array(self.centre), np.array(self.axis), np.array(self.normal)
        pts: np.ndarray = (
            c + np.multiply.outer(np.asarray(t) * self.half, e) + np.multiply.outer(o, n)
        )
        return pts


def _poly(coeffs: Sequence[float], t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(t, dtype=np.float64)
    value = np.zeros_like(t)
    slope = np.zeros_like(t)
    for k in range(len(coeffs) - 1, -1, -1):  # Horner, with the derivative alongside
        slope = slope * t + value
        value = value * t + coeffs[k]
    return value, slope


def _mean_poly(coeffs: Sequence[float]) -> float:
    """The mean of the polynomial over ``t`` in [-1, 1]."""
    return float(sum(c / (k + 1) for k, c in enumerate(coeffs) if k % 2 == 0))


def seam_from_landmarks(
    points: np.ndarray, iod: float, *, open_margin: float = OPEN_MARGIN
) -> MouthSeam:
    """The seam of a face with 68 landmarks ``points`` (68, 2) and its IOD in pixels; an
    open mouth's seams lie ``open_margin`` IOD (times ``1 - t^2``) outside its fitted
    inner lips (0 for a photo whose interior is sampled from its inner lips inward)."""
    pts = np.asarray(points, dtype=np.float64)
    left, right = pts[48], pts[54]
    chord = right - left
    half = float(np.hypot(*chord)) / 2.0
    if not half > 0:
        raise ValueError("the mouth corners 48 and 54 coincide: no mouth seam")
    axis = chord / (2.0 * half)
    centre = (left + right) / 2.0
    normal = np.array([-axis[1], axis[0]])

    def fit(indices: tuple[int, ...]) -> tuple[float, ...]:
        rel = pts[list(indices)] - centre
        t = rel @ axis / half
        o = rel @ normal
        basis = np.vander(t, SEAM_DEGREE + 1, increasing=True)
        coeffs = np.linalg.lstsq(basis, o, rcond=None)[0]
        return tuple(float(v) for v in coeffs)

    upper, lower = fit(UPPER_SEAM), fit(LOWER_SEAM)
    t = np.linspace(-1.0, 1.0, 201)
    if (_poly(lower, t)[0] - _poly(upper, t)[0]).max() < CLOSED_GAP * iod:
        upper = lower = tuple((a + b) / 2.0 for a, b in zip(upper, lower, strict=True))
    else:  # open: each seam OPEN_MARGIN (1 - t^2) further out, onto the lips' edge
        m = open_margin * iod
        upper = (upper[0] - m, upper[1], upper[2] + m, *upper[3:])
        lower = (lower[0] + m, lower[1], lower[2] - m, *lower[3:])
    return MouthSeam(
        (float(centre[0]), float(centre[1])),
        (float(axis[0]), float(axis[1])),
        half,
        upper,
        lower,
        float(iod),
    )


@dataclass(frozen=True)
class JawDrop:
    """The jaw's hinge line and chin, and how far the lower face drops (pixels).

    ``origin`` is the midpoint of the hinges, ``half`` half their distance along the
    seam's axis, ``chin`` landmark 8, ``drop`` the displacement of the middle of the
    lower lip, ``neck`` the fade below the chin (pixels).
    """

    origin: tuple[float, float]
    half: float
    chin: tuple[float, float]
    drop: float
    neck: float

    def scaled(self, factor: float) -> JawDrop:
        """The drop times ``factor`` (the neck fade stays wide enough for the new drop)."""
        drop = self.drop * factor
        return JawDrop(self.origin, self.half, self.chin, drop, max(self.neck, NECK_RATIO * drop))


def jaw_from_landmarks(points: np.ndarray, seam: MouthSeam, drop: float) -> JawDrop:
    """The jaw of a face with 68 landmarks, dropping ``drop`` pixels."""
    pts = np.asarray(points, dtype=np.float64)
    hinge_a = pts[list(HINGES[0])].mean(axis=0)
    hinge_b = pts[list(HINGES[1])].mean(axis=0)
    half = abs(float((hinge_b - hinge_a) @ np.array(seam.axis))) / 2.0
    if not half > 0:
        raise ValueError("the jaw's hinges coincide along the mouth's axis")
    neck = max(NECK_MIN * seam.iod, NECK_RATIO * drop)
    origin = (hinge_a + hinge_b) / 2.0
    return JawDrop(
        (float(origin[0]), float(origin[1])),
        half,
        (float(pts[8, 0]), float(pts[8, 1])),
        float(drop),
        float(neck),
    )


class InteriorSource(Protocol):
    """Makes a layer's interior for the image it is rendered on (once per image: the
    pipeline keeps it), as :class:`elasticgl.face.mouth.MouthSpec` does."""

    def prepare(self, image: np.ndarray) -> MouthInterior:
        """The interior crops for ``image`` (uint8 (H, W, 3|4), the neutral)."""
        ...


@dataclass(frozen=True)
class MouthLayer:
    """What opens the mouth, in pixels: the seam, each side's vectors and the jaw drop.

    The vectors that move both sides stay the render's ordinary controls. ``interior`` is
    what shows between the parted lips; without it, ``source`` makes it for the image the
    layer is rendered on (a layer with neither renders as the one-sided warp).
    """

    seam: MouthSeam
    upper: tuple[ControlVector, ...] = ()
    lower: tuple[ControlVector, ...] = ()
    jaw: JawDrop | None = None
    interior: MouthInterior | None = field(default=None, compare=False)
    source: InteriorSource | None = field(default=None, compare=False)

    @property
    def opens(self) -> bool:
        """Whether the sheets differ anywhere (else the render is the plain warp)."""
        return (
            any(c.d0 > 0 for c in self.upper)
            or any(c.d0 > 0 for c in self.lower)
            or (self.jaw is not None and self.jaw.drop > 0)
        )

    def scaled(self, factor: float) -> MouthLayer:
        """Every side vector's ``d0`` and the jaw drop times ``factor`` (intensity, E6; the
        vectors by :func:`~elasticgl.core.controls.scale_controls`, as every vector is)."""
        return MouthLayer(
            self.seam,
            scale_controls(self.upper, factor),
            scale_controls(self.lower, factor),
            None if self.jaw is None else self.jaw.scaled(factor),
            self.interior,
            self.source,
        )

    def with_interior(self, interior: MouthInterior | None) -> MouthLayer:
        """A copy that shows ``interior`` between the lips."""
        return MouthLayer(self.seam, self.upper, self.lower, self.jaw, interior, self.source)

    def jaw_box(self) -> tuple[float, float, float, float] | None:
        """The jaw field's support as an axis-aligned box (x0, y0, x1, y1), or None."""
        jaw = self.jaw
        if jaw is None or not jaw.drop > 0:
            return None
        seam = self.seam
        e, n = np.array(seam.axis), np.array(seam.normal)
        c = np.array(seam.centre)
        o_top = seam.split_offset - 2.0 * seam.split_width
        o_bottom = float((np.array(jaw.chin) - c) @ n) + jaw.neck
        p0 = float((np.array(jaw.origin) - c) @ e)
        corners = [
            c + (p0 + sx * jaw.half) * e + o * n for sx in (-1.0, 1.0) for o in (o_top, o_bottom)
        ]
        xs = [float(p[0]) for p in corners]
        ys = [float(p[1]) for p in corners]
        return (min(xs), min(ys), max(xs), max(ys))


def jaw_field(points: np.ndarray, seam: MouthSeam, jaw: JawDrop) -> tuple[np.ndarray, np.ndarray]:
    """``d_j`` (N, 2) and its Jacobian (N, 2, 2) at ``points`` (module docstring)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    e, n = np.array(seam.axis), np.array(seam.normal)
    p = (pts - np.array(jaw.origin)) @ e / jaw.half
    inside = np.abs(p) < 1.0
    q1 = np.where(inside, 1.0 - p * p, 0.0)
    a = q1 * q1
    da = np.where(inside, -4.0 * p * q1, 0.0) / jaw.half  # along e
    o = (pts - np.array(seam.centre)) @ n
    o0, w = seam.split_offset, seam.split_width
    top, dtop = smoothstep(o0 - 2.0 * w, o0 - w, o)
    q = (pts - np.array(jaw.chin)) @ n
    neck_s, dneck_s = smoothstep(0.0, jaw.neck, q)
    neck, dneck = 1.0 - neck_s, -dneck_s
    phi = a * top * neck
    grad = (da * top * neck)[:, None] * e + (a * (dtop * neck + top * dneck))[:, None] * n
    d = jaw.drop * phi[:, None] * n
    jac = jaw.drop * n[None, :, None] * grad[:, None, :]
    return d, jac


def side_weight(
    points: np.ndarray, seam: MouthSeam, side: Literal["upper", "lower"]
) -> tuple[np.ndarray, np.ndarray]:
    """``m_side`` at ``points`` (N,) and its gradient (N, 2) (module docstring)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    t, o = seam.frame(pts)
    e, n = np.array(seam.axis), np.array(seam.normal)
    o0, w = seam.split_offset, seam.split_width
    ms, dms = smoothstep(-w, w, o - o0)
    tp, dtp = taper(t)
    m = ms * (1.0 - tp)
    grad = (dms * (1.0 - tp))[:, None] * n - (ms * dtp / seam.half)[:, None] * e
    if side == "lower":
        m = m + tp
        grad = grad + (dtp / seam.half)[:, None] * e
    return m, grad


def sheet(
    points: np.ndarray,
    controls: Sequence[ControlVector],
    layer: MouthLayer,
    side: Literal["upper", "lower"],
    *,
    mobility: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``D_side`` (N, 2) and its Jacobian (N, 2, 2): ``controls`` move both sides.

    With ``mobility`` (H, W), the protect mask's field (docs/method.md 4.12), the sheet is
    ``m D_side`` and its Jacobian ``m J_side + D_side (grad m)^T``.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    d = reference.displacement(pts, controls)
    jac = reference.jacobian(pts, controls)
    du = reference.displacement(pts, layer.upper)
    ju = reference.jacobian(pts, layer.upper)
    dl = reference.displacement(pts, layer.lower)
    jl = reference.jacobian(pts, layer.lower)
    if layer.jaw is not None and layer.jaw.drop > 0:
        dj, jj = jaw_field(pts, layer.seam, layer.jaw)
        dl, jl = dl + dj, jl + jj
    m, grad = side_weight(pts, layer.seam, side)
    delta = dl - du
    d = d + du + m[:, None] * delta
    jac = jac + ju + m[:, None, None] * (jl - ju) + delta[:, :, None] * grad[:, None, :]
    return reference.with_mobility(mobility, pts, d, jac)


def inverse_sheet(
    shape: tuple[int, int],
    controls: Sequence[ControlVector],
    layer: MouthLayer,
    side: Literal["upper", "lower"],
    *,
    iterations: int = 60,
    mobility: np.ndarray | None = None,
) -> np.ndarray:
    """``T_side^-1`` at every pixel centre: (H, W, 2) float64, the damped Newton solve of
    docs/method.md 4.2 (the same steps as :func:`elasticgl.core.reference.inverse_map`);
    with ``mobility``, of ``m D_side`` (:func:`sheet`)."""
    x = pixel_centres(shape).reshape(-1, 2)

    def field(y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return sheet(y, controls, layer, side, mobility=mobility)

    return reference.newton_inverse(x, field, iterations=iterations).reshape(*shape, 2)


def coverage(
    positions: np.ndarray,
    jac: np.ndarray,
    seam: MouthSeam,
    side: Literal["upper", "lower"],
) -> np.ndarray:
    """How much of each output pixel the side covers, (N,) in [0, 1], from its solved
    ``y`` (N, 2) and ``J = grad D_side`` there (N, 2, 2); 1 outside the slab for the upper
    side and 0 there for the lower (the sheets are one map there)."""
    t, o = seam.frame(positions)
    s, ds = seam.seam(side, t)
    v = o - s
    grad_y = np.array(seam.normal)[None, :] - (ds / seam.half)[:, None] * np.array(seam.axis)
    a = np.eye(2)[None] + jac
    # grad_x v = (I + J)^-T grad_y v
    grad_x = np.linalg.solve(np.transpose(a, (0, 2, 1)), grad_y[..., None])[..., 0]
    g = np.maximum(np.hypot(grad_x[:, 0], grad_x[:, 1]), 1e-6)
    sign = -1.0 if side == "upper" else 1.0
    cov = np.clip(0.5 + sign * v / g, 0.0, 1.0)
    # beyond COVER_FAR pixels of its seam a pixel is wholly on one side: the clamp above is
    # 0 or 1 there already unless |grad_x v| > 2 COVER_FAR (a 16-fold squeeze of the sheet)
    cov = np.where(np.abs(v) > COVER_FAR, (sign * v > 0).astype(np.float64), cov)
    outside = np.abs(t) >= 1.0
    return np.where(outside, 1.0 if side == "upper" else 0.0, cov)


# ------------------------------------------------------------------------------- interior


@dataclass(frozen=True, eq=False)
class MouthInterior:
    """What shows between parted lips, in the neutral image's frame.

    ``upper`` and ``lower`` are premultiplied RGBA float32 (h, w, 4) crops in [0, 1] with
    their top-left corner at ``origin`` (pixels) and a transparent border: the upper one is
    sampled where the upper face's inverse lands (upper teeth ride the upper face), the
    lower one where the jaw's lands. ``cavity`` is the colour of the mouth's back (RGB in
    [0, 1]) before its shading.
    """

    origin: tuple[float, float]
    upper: np.ndarray
    lower: np.ndarray
    cavity: tuple[float, float, float]
    source: str = "procedural"

    def __post_init__(self) -> None:
        for name in ("upper", "lower"):
            a = getattr(self, name)
            if a.ndim != 3 or a.shape[2] != 4 or a.dtype != np.float32:
                raise ValueError(f"{name} must be float32 (h, w, 4), got {a.dtype} {a.shape}")
        if self.upper.shape != self.lower.shape:
            raise ValueError("upper and lower interior crops must have one shape")


#: pixels from a seam beyond which a side's coverage is 0 or 1 without its Jacobian
COVER_FAR = 8.0
#: the cavity's shading: its brightness falls to BACK_DARK of the colour toward the back
#: (``DEPTH_SCALE`` IOD from the nearer lip), and the lips shade the first ``LIP_SHADOW``
#: IOD below (above) them by up to UPPER_SHADE (LOWER_SHADE), the nearer lip's only.
BACK_DARK = 0.3
DEPTH_SCALE = 0.06
LIP_SHADOW = 0.025
UPPER_SHADE = 0.45
LOWER_SHADE = 0.25


def interior_colour(
    interior: MouthInterior,
    seam: MouthSeam,
    y_upper: np.ndarray,
    y_lower: np.ndarray,
) -> np.ndarray:
    """The interior's RGB (N, 3) seen through pixels whose sheets land at ``y_upper`` and
    ``y_lower`` (N, 2): upper layer over lower layer over the shaded cavity."""
    origin = np.array(interior.origin)
    up = reference.bilinear_sample(interior.upper, y_upper - origin)
    lo = reference.bilinear_sample(interior.lower, y_lower - origin)
    d_up = np.maximum(seam.offset("upper", y_upper), 0.0) / seam.iod
    d_lo = np.maximum(-seam.offset("lower", y_lower), 0.0) / seam.iod
    depth = np.minimum(d_up, d_lo)
    back = BACK_DARK + (1.0 - BACK_DARK) * np.exp(-depth / DEPTH_SCALE)
    cavity = np.array(interior.cavity)[None, :] * back[:, None]
    base = lo[:, :3] + (1.0 - lo[:, 3:4]) * cavity
    colour = up[:, :3] + (1.0 - up[:, 3:4]) * base
    # the nearer lip's shadow, not both compounded (in a thin corner both lips are near,
    # and their product took the corner to 0.41 of its colour: a black wedge)
    shade = 1.0 - np.maximum(
        UPPER_SHADE * np.exp(-d_up / LIP_SHADOW), LOWER_SHADE * np.exp(-d_lo / LIP_SHADOW)
    )
    shaded: np.ndarray = colour * shade[:, None]
    return shaded


def composite(
    upper: np.ndarray, lower: np.ndarray, inside: np.ndarray, cu: np.ndarray, cl: np.ndarray
) -> np.ndarray:
    """Each pixel from the two sides' colours (N, C), the interior's and their coverages:
    where the sides overlap the upper lip is in front; elsewhere the interior fills what
    neither covers."""
    cu, cl = cu[:, None], cl[:, None]
    overlap = cu + cl >= 1.0
    apart = cu * upper + cl * lower + (1.0 - cu - cl) * inside
    out: np.ndarray = np.where(overlap, cu * upper + (1.0 - cu) * lower, apart)
    return out


def warp(
    image: np.ndarray,
    controls: Sequence[ControlVector],
    layer: MouthLayer,
    *,
    iterations: int = 60,
    mobility: np.ndarray | None = None,
) -> np.ndarray:
    """The two-sided warp with its interior: float64 (H, W, C) in [0, 1], not quantised.

    ``image`` is uint8 or float [0, 1] (docs/method.md 4.10); alpha, if any, is 1 inside.
    ``layer.interior`` must be set. ``mobility`` (H, W): each sheet is ``m D_side``.
    """
    interior = layer.interior
    if interior is None:
        raise ValueError("the mouth layer has no interior: use layer.with_interior()")
    from elasticgl.core.dtypes import to_float

    src = to_float(image)
    shape = src.shape[:2]
    sides = {
        side: inverse_sheet(
            shape, controls, layer, side, iterations=iterations, mobility=mobility
        ).reshape(-1, 2)
        for side in ("upper", "lower")
    }
    yu, yl = sides["upper"], sides["lower"]
    _, ju = sheet(yu, controls, layer, "upper", mobility=mobility)
    _, jl = sheet(yl, controls, layer, "lower", mobility=mobility)
    cu = coverage(yu, ju, layer.seam, "upper")
    cl = coverage(yl, jl, layer.seam, "lower")
    cu_img = reference.bilinear_sample(src, yu)
    cl_img = reference.bilinear_sample(src, yl)
    inside = interior_colour(interior, layer.seam, yu, yl)
    if src.shape[2] == 4:
        inside = np.concatenate([inside, np.ones((len(inside), 1))], axis=1)
    out = composite(cu_img, cl_img, inside, cu, cl)
    return out.reshape(*shape, src.shape[2])


# ---------------------------------------------------------------------------- folds, tiles


@dataclass(frozen=True)
class SideFolds:
    """The smallest ``det(I + grad D_side)`` sampled on each side's sheet, and where."""

    upper: float
    lower: float
    where: tuple[float, float] | None

    @property
    def folds(self) -> bool:
        """Whether either sheet folds."""
        return min(self.upper, self.lower) <= 0.0

    def describe(self) -> str:
        """One line for a warning."""
        if not self.folds:
            return f"no fold (mouth sheets: min det {self.upper:.3f} upper, {self.lower:.3f} lower)"
        x, y = self.where or (0.0, 0.0)
        return (
            f"the mouth's sheets fold (det {min(self.upper, self.lower):.3f} <= 0 near "
            f"({x:.0f}, {y:.0f})): lower the jaw drop or the side vectors' d0"
        )


def support_box(layer: MouthLayer, margin: float = 0.0) -> tuple[float, float, float, float] | None:
    """Where the sheets may differ from the plain field: the side vectors' cutoff discs and
    the jaw's box, as one box (x0, y0, x1, y1) grown by ``margin``; None if nothing opens."""
    boxes = []
    for c in (*layer.upper, *layer.lower):
        if c.d0 > 0:
            r = CUTOFF_SIGMAS * max(c.sigma, c.sigma_q or c.sigma)
            boxes.append((c.x - r, c.y - r, c.x + r, c.y + r))
    jaw = layer.jaw_box()
    if jaw is not None:
        boxes.append(jaw)
    if not boxes:
        return None
    b = np.array(boxes)
    return (
        float(b[:, 0].min()) - margin,
        float(b[:, 1].min()) - margin,
        float(b[:, 2].max()) + margin,
        float(b[:, 3].max()) + margin,
    )


def find_side_folds(
    controls: Sequence[ControlVector],
    layer: MouthLayer,
    shape: tuple[int, int],
    *,
    step: float = 2.0,
    mobility: np.ndarray | None = None,
) -> SideFolds:
    """Sample both sheets' Jacobian determinants on a grid of ``step`` over the support.

    With ``mobility`` (H, W), the masked sheets' (``m D_side``, docs/method.md 4.12), as
    :func:`elasticgl.core.folds.find_folds` samples the masked one-sided field.
    """
    box = support_box(layer)
    if box is None:
        return SideFolds(1.0, 1.0, None)
    height, width = shape
    x0, y0 = max(box[0], 0.0), max(box[1], 0.0)
    x1, y1 = min(box[2], float(width)), min(box[3], float(height))
    if x0 >= x1 or y0 >= y1:
        return SideFolds(1.0, 1.0, None)
    gx, gy = np.meshgrid(np.arange(x0 + 0.5, x1, step), np.arange(y0 + 0.5, y1, step))
    pts = np.stack([gx.ravel(), gy.ravel()], axis=1)
    worst: list[tuple[float, tuple[float, float] | None]] = []
    for side in ("upper", "lower"):
        low, at = math.inf, None
        for start in range(0, len(pts), 1 << 14):
            chunk = pts[start : start + (1 << 14)]
            with np.errstate(under="ignore"):
                _, jac = sheet(chunk, controls, layer, side, mobility=mobility)
            det = (1 + jac[:, 0, 0]) * (1 + jac[:, 1, 1]) - jac[:, 0, 1] * jac[:, 1, 0]
            k = int(np.argmin(det))
            if det[k] < low:
                low, at = float(det[k]), (float(chunk[k, 0]), float(chunk[k, 1]))
        worst.append((low, at))
    where = worst[0][1] if worst[0][0] <= worst[1][0] else worst[1][1]
    return SideFolds(worst[0][0], worst[1][0], where)


def mouth_tiles(
    layer: MouthLayer, width: int, height: int, *, margin: float, tile: int
) -> np.ndarray:
    """bool (rows, columns): the tiles where the two-sided shader must run."""
    columns = -(-int(width) // tile)
    rows = -(-int(height) // tile)
    mask = np.zeros((rows, columns), dtype=bool)
    box = support_box(layer, margin)
    if box is None:
        return mask
    i0, i1 = max(0, math.floor(box[0] / tile)), min(columns, math.floor(box[2] / tile) + 1)
    j0, j1 = max(0, math.floor(box[1] / tile)), min(rows, math.floor(box[3] / tile) + 1)
    mask[j0:j1, i0:i1] = True
    return mask
