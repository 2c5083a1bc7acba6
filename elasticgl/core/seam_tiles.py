"""Which two-sided tiles need which sheet's solve (docs/mouth.md, docs/speed.md).

The two-sided warp solves the upper sheet at every pixel of the mouth's tiles, and the
lower sheet too wherever the upper one's solution ``y_U`` does not cover the pixel. Far
from the seam one solve decides the pixel, and which one follows from where the pixel lies
relative to the *moved* seam: with ``T_side(y) = y + D_side(y)`` one-to-one (the side fold
check), ``y_side = T_side^-1(x)`` lies in a region ``A`` of the neutral exactly when
``x`` lies in ``T_side(A)``, whose boundary is ``T_side`` of ``A``'s boundary: a polygon
of a few hundred points mapped forward on the CPU.

* ``A`` (the upper sheet may not cover): the slab ``|t| < 1`` below ``s_U - COVER_FAR``,
  inside the face's region (where it may own ``y_U``), grown by ``margin``. A tile clear of
  ``T_U(A)`` is :data:`UPPER`: every pixel is the upper sheet's, wholly (coverage 1).
* ``B`` (deep in the lower face): the slab shrunk by ``margin``, below both seams by more
  than ``COVER_FAR + margin``, inside the region shrunk by ``margin``. A tile inside both
  ``T_U(B)`` and ``T_L(B)`` is :data:`LOWER`: the upper sheet covers none of it and the
  lower sheet all of it, so the pixel is the lower sheet's alone.
* Every other two-sided tile is :data:`BOTH`: the general path.

In each class the shader computes exactly what the general path computes for those
pixels: the same solve, the same sample (``0 * upper + 1 * lower`` is ``lower``). The
tests are on the tile's circumscribed circle grown by ``margin`` output pixels, which
absorbs the GPU's field grids (within 0.1 px of the exact field) and the Newton tolerance.
NumPy only; the cost is O(tiles x polygon points) per layer and vectors.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from elasticgl.core.controls import ControlVector
from elasticgl.core import reference
from elasticgl.core.mouth import COVER_FAR, MouthLayer, jaw_field, side_weight
from elasticgl.core.mouths import mouth_region

#: Tile classes: not two-sided, the general two-sided path, the upper or the lower sheet alone.
NONE, BOTH, UPPER, LOWER = 0, 1, 2, 3
#: Pixels of slack in the neutral and in the output (see the module docstring).
SEAM_MARGIN = 2.0
#: The classes' tile side (pixels): a two-sided tile of the warp's ``tile`` is split into
#: tiles of about this side, so that fewer pixels along the seam take the general path.
SEAM_TILE = 16
#: The polygons' edges are cut into pieces at most this long (pixels) before mapping.
EDGE_STEP = 4.0

Box = tuple[float, float, float, float]


def _clip(poly: np.ndarray, box: Box) -> np.ndarray:
    """Sutherland-Hodgman: ``poly`` (N, 2) clipped to the box (x0, y0, x1, y1)."""
    x0, y0, x1, y1 = box
    planes = ((0, x0, 1.0), (0, x1, -1.0), (1, y0, 1.0), (1, y1, -1.0))
    pts = [tuple(p) for p in poly]
    for axis, bound, sign in planes:
        if not pts:
            break
        out: list[tuple[float, ...]] = []
        for k, cur in enumerate(pts):
            prev = pts[k - 1]
            cin = sign * (cur[axis] - bound) >= 0.0
            pin = sign * (prev[axis] - bound) >= 0.0
            if cin != pin:
                f = (bound - prev[axis]) / (cur[axis] - prev[axis])
                out.append(tuple(p + f * (c - p) for p, c in zip(prev, cur, strict=True)))
            if cin:
                out.append(cur)
        pts = out
    return np.array(pts, dtype=np.float64).reshape(-1, 2)


def _densify(poly: np.ndarray, step: float) -> np.ndarray:
    """The closed polygon with every edge cut into pieces at most ``step`` long."""
    nxt = np.roll(poly, -1, axis=0)
    pieces = np.maximum(1, np.ceil(np.hypot(*(nxt - poly).T) / step)).astype(int)
    parts = [
        a + np.outer(np.arange(k) / k, b - a) for a, b, k in zip(poly, nxt, pieces, strict=True)
    ]
    return np.concatenate(parts) if parts else poly


def _slab_polygon(
    layer: MouthLayer, t_range: tuple[float, float], offset: float, lowest: bool, box: Box
) -> np.ndarray:
    """In the neutral: ``t`` in ``t_range``, ``o`` from the seam plus ``offset`` (the upper
    seam, or with ``lowest`` the lower of both) to below ``box``, clipped to ``box``."""
    seam = layer.seam
    t = np.linspace(t_range[0], t_range[1], max(8, math.ceil(2.0 * seam.half / EDGE_STEP)))
    s = seam.seam("lower" if lowest else "upper", t)[0]
    if lowest:
        s = np.maximum(s, seam.seam("upper", t)[0])
    corners = np.array([(box[0], box[1]), (box[2], box[1]), (box[0], box[3]), (box[2], box[3])])
    far = float(seam.frame(corners)[1].max()) + 1.0
    far = max(far, float((s + offset).max()) + 1.0)
    ends = np.array([t_range[1], t_range[0]])
    curve = seam.to_image(t, s + offset)
    bottom = seam.to_image(ends, np.full(2, far))
    return _clip(np.concatenate([curve, bottom]), box)


def _inside(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """bool (M,): even-odd test of ``points`` (M, 2) against the closed ``poly`` (N, 2)."""
    px, py = points[:, :1], points[:, 1:]
    xi, yi = poly[None, :, 0], poly[None, :, 1]
    nxt = np.roll(poly, -1, axis=0)
    xj, yj = nxt[None, :, 0], nxt[None, :, 1]
    crosses = (yi > py) != (yj > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        at = xi + (py - yi) * (xj - xi) / (yj - yi)
    hits = crosses & (px < at)
    result: np.ndarray = hits.sum(axis=1) % 2 == 1
    return result


def _distance(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """(M,): the distance of ``points`` (M, 2) to the closed polygon's edges."""
    ax, ay = poly[None, :, 0], poly[None, :, 1]
    nxt = np.roll(poly, -1, axis=0)
    bx, by = nxt[None, :, 0] - ax, nxt[None, :, 1] - ay
    px, py = points[:, :1] - ax, points[:, 1:] - ay
    f = np.clip((px * bx + py * by) / np.maximum(bx * bx + by * by, 1e-12), 0.0, 1.0)
    gx, gy = px - f * bx, py - f * by
    result: np.ndarray = np.sqrt((gx * gx + gy * gy).min(axis=1))
    return result


def _near(points: np.ndarray, reach: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """bool (M,): whether the circles (``points``, ``reach``) meet the polygon's box."""
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    result: np.ndarray = np.all(
        (points + reach[:, None] >= lo) & (points - reach[:, None] <= hi), axis=1
    )
    return result


def sheet_displacements(
    points: np.ndarray,
    controls: Sequence[ControlVector],
    layer: MouthLayer,
    mobility: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``D_U`` and ``D_L`` (N, 2) at ``points`` (N, 2): :func:`elasticgl.core.mouth.sheet`'s
    displacements without their Jacobians, the shared terms summed once."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    base = reference.displacement(pts, controls)
    du = reference.displacement(pts, layer.upper)
    dl = reference.displacement(pts, layer.lower)
    if layer.jaw is not None and layer.jaw.drop > 0:
        dl = dl + jaw_field(pts, layer.seam, layer.jaw)[0]
    delta = dl - du
    out = []
    for side in ("upper", "lower"):
        m = side_weight(pts, layer.seam, side)[0]
        d = base + du + m[:, None] * delta
        if mobility is not None:
            d = reference.sample_mobility(mobility, pts)[0][:, None] * d
        out.append(d)
    return out[0], out[1]


def seam_tile_sides(
    layer: MouthLayer,
    controls: Sequence[ControlVector],
    two_sided: np.ndarray,
    width: int,
    height: int,
    *,
    tile: int,
    mobility: np.ndarray | None = None,
    margin: float = SEAM_MARGIN,
) -> tuple[np.ndarray, int]:
    """Each tile's class: int8 (rows', columns') on tiles of side ``tile'`` (returned
    beside it: ``tile`` split towards :data:`SEAM_TILE`), :data:`NONE` outside
    ``two_sided``, else :data:`BOTH`, :data:`UPPER` or :data:`LOWER` (module docstring).

    ``controls`` move both sides (the render's vectors), ``mobility`` (H, W) is the protect
    mask's field if the render has one; ``two_sided`` is bool (rows, columns), the
    ``tile``-pixel tiles the two-sided warp draws (:func:`elasticgl.core.mouth.mouth_tiles`).
    """
    split = max(1, tile // SEAM_TILE)
    tile //= split
    rows, columns = -(-int(height) // tile), -(-int(width) // tile)
    two_sided = np.repeat(np.repeat(two_sided, split, axis=0), split, axis=1)[:rows, :columns]
    sides = np.where(two_sided, BOTH, NONE).astype(np.int8)
    if not two_sided.any():
        return sides, tile
    seam = layer.seam
    region = mouth_region(layer)
    grow = (region[0] - margin, region[1] - margin, region[2] + margin, region[3] + margin)
    shrink = (region[0] + margin, region[1] + margin, region[2] - margin, region[3] - margin)
    dt = margin / seam.half
    j, i = np.nonzero(two_sided)
    x0, y0 = i * tile, j * tile
    x1, y1 = np.minimum(x0 + tile, width), np.minimum(y0 + tile, height)
    centres = np.stack([(x0 + x1) / 2.0, (y0 + y1) / 2.0], axis=1).astype(np.float64)
    reach = 0.5 * np.hypot(x1 - x0, y1 - y0) + margin

    def moved(poly: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        pts = _densify(poly, EDGE_STEP)
        d_upper, d_lower = sheet_displacements(pts, controls, layer, mobility)
        return pts + d_upper, pts + d_lower

    def clear_of(poly: np.ndarray) -> np.ndarray:  # the tile's circle outside the polygon
        result = np.ones(len(centres), dtype=bool)
        near = _near(centres, reach, poly)
        if len(poly) >= 3 and near.any():
            c = centres[near]
            result[near] = ~_inside(c, poly) & (_distance(c, poly) > reach[near])
        return result

    def within(poly: np.ndarray) -> np.ndarray:  # the tile's circle inside the polygon
        result = np.zeros(len(centres), dtype=bool)
        near = _near(centres, -reach, poly)  # circles inside the polygon's box
        if len(poly) >= 3 and near.any():
            c = centres[near]
            result[near] = _inside(c, poly) & (_distance(c, poly) > reach[near])
        return result

    with np.errstate(under="ignore"):
        may_need = _slab_polygon(layer, (-1.0 - dt, 1.0 + dt), -COVER_FAR - margin, False, grow)
        upper = clear_of(moved(may_need)[0]) if len(may_need) >= 3 else np.ones(len(reach), bool)
        deep = _slab_polygon(layer, (-1.0 + dt, 1.0 - dt), COVER_FAR + margin, True, shrink)
        if len(deep) >= 3 and 1.0 - dt > -1.0 + dt:
            by_upper, by_lower = moved(deep)
            lower = within(by_upper) & within(by_lower)
        else:
            lower = np.zeros(len(centres), dtype=bool)
    sides[j[upper], i[upper]] = UPPER
    sides[j[lower], i[lower]] = LOWER
    return sides, tile
