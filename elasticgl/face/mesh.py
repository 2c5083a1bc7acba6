"""A face mesh over the 68 landmarks, and the piecewise-affine map between two faces.

The detail pass (docs/method.md 1.5, E5b) aligns a detail photo to the target feature to
feature: both faces get the same nodes (the 68 landmarks, 10 forehead points above the
brows and a ring around the face), one triangulation of those nodes (Delaunay, computed
once on the canonical face of :mod:`elasticgl.face.frame`), and each target triangle is
mapped onto its source triangle by the affine map of their corners. Cheek lands on
cheek and fold on fold, whatever the two faces' shapes and head turns, where a single
similarity would only match the eyes, nose and mouth on average.

NumPy only (no GL, no SciPy).
"""

from __future__ import annotations

import functools

import numpy as np

from elasticgl.core.grid import inside_polygon
from elasticgl.face.frame import CANONICAL_SHAPE, canonical_to_image
from elasticgl.face.landmarks import JAW, LEFT_BROW, N_LANDMARKS, RIGHT_BROW

#: How far the forehead points sit above the brow points, in IOD (canonical "up"): the
#: brows' own 68-point layout ends at the brows, and forehead wrinkles lie above them.
FOREHEAD_IOD = 0.45

#: The ring around the face: the face outline (jaw, then the forehead points) pushed
#: away from its centre by this factor, so that a margin of skin, hair and background is
#: mapped smoothly too (the transfer is faded out there, see :mod:`elasticgl.face.detail`).
RING_SCALE = 1.35

BROWS: tuple[int, ...] = RIGHT_BROW + LEFT_BROW
#: Node indices: 0-67 the landmarks, then the forehead points (one per brow point, in
#: brow order 17-26), then the ring (one per outline node).
FOREHEAD_NODES: tuple[int, ...] = tuple(range(N_LANDMARKS, N_LANDMARKS + len(BROWS)))
#: The face outline, clockwise on screen: jaw 0-16, then the forehead from 26 back to 17.
OUTLINE_NODES: tuple[int, ...] = JAW + tuple(reversed(FOREHEAD_NODES))
RING_NODES: tuple[int, ...] = tuple(
    range(FOREHEAD_NODES[-1] + 1, FOREHEAD_NODES[-1] + 1 + len(OUTLINE_NODES))
)
N_NODES = RING_NODES[-1] + 1


def face_nodes(landmarks: np.ndarray) -> np.ndarray:
    """The mesh nodes of a face: (105, 2) float64 pixels (see the ``*_NODES`` indices).

    Parameters
    ----------
    landmarks
        (68, 2) landmarks, pixels.
    """
    pts = np.asarray(landmarks, dtype=np.float64)
    if pts.shape != (N_LANDMARKS, 2):
        raise ValueError(f"landmarks must have shape ({N_LANDMARKS}, 2), not {pts.shape}")
    up = canonical_to_image(pts).apply_vectors(np.array([0.0, -FOREHEAD_IOD]))
    forehead = pts[list(BROWS)] + up
    nodes = np.concatenate([pts, forehead])
    outline = nodes[list(OUTLINE_NODES)]
    centre = outline.mean(axis=0)
    ring = centre + RING_SCALE * (outline - centre)
    return np.concatenate([nodes, ring])


def signed_areas(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Signed areas (T,) of ``triangles`` (T, 3) over ``points`` (N, 2); > 0 is clockwise
    on screen (counter-clockwise in x-right, y-up terms, the usual positive orientation
    with y flipped)."""
    a, b, c = (points[triangles[:, k]] for k in range(3))
    return 0.5 * (
        (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    )


def delaunay(points: np.ndarray) -> np.ndarray:
    """The Delaunay triangulation of ``points`` (N, 2) by Bowyer-Watson insertion.

    Deterministic for given points (inserted in index order; a point on a circumcircle,
    up to a relative 1e-12, does not break its triangle). Returns (T, 3) int64 vertex
    indices, every triangle with a positive :func:`signed_areas`.
    """
    pts = np.asarray(points, dtype=np.float64)
    n = len(pts)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre, span = (lo + hi) / 2, float(np.max(hi - lo)) or 1.0
    big = np.array(
        [
            centre + np.array([-20 * span, -20 * span]),
            centre + np.array([20 * span, -20 * span]),
            centre + np.array([0, 20 * span]),
        ]
    )
    all_pts = np.concatenate([pts, big])
    triangles: list[tuple[int, int, int]] = [(n, n + 1, n + 2)]

    def circle(t: tuple[int, int, int]) -> tuple[float, float, float]:
        (ax, ay), (bx, by), (cx, cy) = all_pts[list(t)]
        d = 2 * (ax * (by - cy) + bx * (cy - ay) + cx * (ay - by))
        ux = (
            (ax * ax + ay * ay) * (by - cy)
            + (bx * bx + by * by) * (cy - ay)
            + (cx * cx + cy * cy) * (ay - by)
        ) / d
        uy = (
            (ax * ax + ay * ay) * (cx - bx)
            + (bx * bx + by * by) * (ax - cx)
            + (cx * cx + cy * cy) * (bx - ax)
        ) / d
        return ux, uy, (ax - ux) ** 2 + (ay - uy) ** 2

    circles = {triangles[0]: circle(triangles[0])}
    for i in range(n):
        px, py = all_pts[i]
        bad = []
        for t in triangles:
            ux, uy, r2 = circles[t]
            if (px - ux) ** 2 + (py - uy) ** 2 < r2 * (1 - 1e-12):
                bad.append(t)
        edges: dict[tuple[int, int], int] = {}
        for t in bad:
            for e in ((t[0], t[1]), (t[1], t[2]), (t[2], t[0])):
                key = (min(e), max(e))
                edges[key] = edges.get(key, 0) + 1
        for t in bad:
            triangles.remove(t)
            del circles[t]
        for (a, b), count in edges.items():
            if count == 1:
                t = (a, b, i)
                triangles.append(t)
                circles[t] = circle(t)
    kept = np.array([t for t in triangles if max(t) < n], dtype=np.int64).reshape(-1, 3)
    flip = signed_areas(pts, kept) < 0
    kept[flip] = kept[flip][:, [0, 2, 1]]
    return kept


@functools.lru_cache(maxsize=1)
def face_triangles() -> np.ndarray:
    """The mesh's triangulation: Delaunay of :func:`face_nodes` of the canonical face.

    (T, 3) int64, read-only; the same table serves every face.
    """
    tri = delaunay(face_nodes(CANONICAL_SHAPE))
    tri.setflags(write=False)
    return tri


@functools.lru_cache(maxsize=1)
def skin_triangles() -> np.ndarray:
    """Which :func:`face_triangles` cover skin: bool (T,), read-only.

    Decided once on the canonical face: a triangle is skin when its centroid lies inside
    the face outline (:data:`OUTLINE_NODES`) and outside the eyes (36-41, 42-47) and the
    inner mouth (60-67). The ring's triangles (hair, ears, background) are not.
    """
    from elasticgl.face.landmarks import LEFT_EYE, MOUTH_INNER, RIGHT_EYE

    nodes = face_nodes(CANONICAL_SHAPE)
    tri = face_triangles()
    centroids = nodes[tri].mean(axis=1)

    skin = inside_polygon(centroids, nodes[list(OUTLINE_NODES)])
    for hole in (RIGHT_EYE, LEFT_EYE, MOUTH_INNER):
        skin &= ~inside_polygon(centroids, nodes[list(hole)])
    skin.setflags(write=False)
    return skin


def piecewise_affine_map(
    src_nodes: np.ndarray,
    dst_nodes: np.ndarray,
    triangles: np.ndarray,
    shape: tuple[int, int],
) -> tuple[np.ndarray, np.ndarray]:
    """For each pixel centre of a target image, its source position under the mesh map.

    Each target triangle (``dst_nodes[triangles]``) is mapped onto its source triangle by
    the affine map of their corners (barycentric coordinates carried over).

    Parameters
    ----------
    src_nodes, dst_nodes
        (N, 2) node positions in the source and the target, pixels.
    triangles
        (T, 3) node indices.
    shape
        (H, W) of the target.

    Returns
    -------
    positions
        float64 (H, W, 2): source positions; NaN where no triangle covers the pixel.
    index
        int64 (H, W): the triangle that covers each pixel (the first one, where folded
        triangles overlap), -1 where none does.
    """
    height, width = shape
    positions = np.full((height, width, 2), np.nan)
    index = np.full((height, width), -1, dtype=np.int64)
    src = np.asarray(src_nodes, dtype=np.float64)
    dst = np.asarray(dst_nodes, dtype=np.float64)
    for k, (i, j, m) in enumerate(np.asarray(triangles)):
        d0, d1, d2 = dst[i], dst[j], dst[m]
        e1, e2 = d1 - d0, d2 - d0
        det = e1[0] * e2[1] - e1[1] * e2[0]
        if abs(det) < 1e-9:
            continue
        corners = np.stack([d0, d1, d2])
        x0, y0 = np.floor(corners.min(axis=0) - 0.5).astype(int)
        x1, y1 = np.ceil(corners.max(axis=0) + 0.5).astype(int)
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, width), min(y1, height)
        if x0 >= x1 or y0 >= y1:
            continue
        xs = np.arange(x0, x1) + 0.5
        ys = np.arange(y0, y1) + 0.5
        px = xs[None, :] - d0[0]
        py = ys[:, None] - d0[1]
        b1 = (px * e2[1] - py * e2[0]) / det
        b2 = (py * e1[0] - px * e1[1]) / det
        b0 = 1.0 - b1 - b2
        eps = -1e-9
        inside = (b0 >= eps) & (b1 >= eps) & (b2 >= eps)
        free = index[y0:y1, x0:x1] == -1
        take = inside & free
        if not take.any():
            continue
        s0, s1, s2 = src[i], src[j], src[m]
        sx = b0 * s0[0] + b1 * s1[0] + b2 * s2[0]
        sy = b0 * s0[1] + b1 * s1[1] + b2 * s2[1]
        block = positions[y0:y1, x0:x1]
        block[..., 0] = np.where(take, sx, block[..., 0])
        block[..., 1] = np.where(take, sy, block[..., 1])
        index[y0:y1, x0:x1] = np.where(take, k, index[y0:y1, x0:x1])
    return positions, index


def triangle_distortion(
    src_nodes: np.ndarray, dst_nodes: np.ndarray, triangles: np.ndarray, scale: float
) -> np.ndarray:
    """How far each triangle's map departs from a similarity of scale ``scale``.

    For the affine map target -> source of each triangle, with linear part ``M``, the
    singular values ``s1 >= s2`` of ``M * scale`` (``scale``: the overall source -> target
    magnification, so an undistorted triangle gives 1, 1) give the distortion
    ``max(s1, 1 / s2)``: 1 for a similarity of that scale, 2 for a triangle stretched or
    squashed by 2 in some direction. A folded triangle (its orientation flipped in either
    face, or degenerate) gives ``inf``.

    Returns
    -------
    float64 (T,).
    """
    src = np.asarray(src_nodes, dtype=np.float64)
    dst = np.asarray(dst_nodes, dtype=np.float64)
    tri = np.asarray(triangles)
    out = np.full(len(tri), np.inf)
    area_src = signed_areas(src, tri)
    area_dst = signed_areas(dst, tri)
    ok = (area_src > 1e-9) & (area_dst > 1e-9)
    for k in np.flatnonzero(ok):
        i, j, m = tri[k]
        d = np.column_stack([dst[j] - dst[i], dst[m] - dst[i]])
        s = np.column_stack([src[j] - src[i], src[m] - src[i]])
        linear = s @ np.linalg.inv(d) * scale
        s1, s2 = np.linalg.svd(linear, compute_uv=False)
        out[k] = max(s1, 1.0 / s2) if s2 > 0 else np.inf
    return out
