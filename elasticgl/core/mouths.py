"""Several mouths in one render (docs/mouth.md, "Several faces"): each face's own seam,
sides, jaw, interior and fold check. NumPy only, float64: the truth ``shaders/mouth.glsl``
is tested against for more than one face.

Each face ``k`` has a mouth layer ``L_k`` (:class:`~elasticgl.core.mouth.MouthLayer`); its
part of a sheet is ``P_k,side(y) = D_side(y) - d_b(y)`` of :func:`elasticgl.core.mouth.sheet`,
which is exactly 0 outside the layer's support box (its side vectors' cutoff discs and its
jaw's box, :func:`elasticgl.core.mouth.support_box`). The sheets of the render are

    D_U(y)   = d_b(y) + sum_j P_j,upper(y)                        (every face's upper side)
    D_L,k(y) = d_b(y) + sum_(j != k) P_j,upper(y) + P_k,lower(y)  (face k's lower side)

(with a protect mask, ``m`` times each, docs/method.md 4.12). A pixel ``x`` solves the upper
sheet first, ``y_U``. Face ``k`` owns the pixel when ``y_U`` lies in its slab ``|t_k| < 1``
and in its region (:func:`mouth_region`: its support box and its seams' own box, beyond
which both of its sides are the one map and its coverage is 0 or 1); the first such face
(the largest: faces come largest first) wins. An owned pixel solves ``D_L,k`` for ``y_L``
and is composed from face ``k``'s coverages and interior as one face's is; any other pixel
is the neutral at ``y_U``. With one face this is :func:`elasticgl.core.mouth.warp`.

Two faces whose slabs cross inside their regions would each cut the other's lips, so
:func:`separate` keeps the first of them open and closes the other (fields that merely
overlap are fine: one face's parts add to the other's sheets as any vector does); at most
:data:`MAX_MOUTHS` open per render.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from elasticgl.core import reference
from elasticgl.core.controls import ControlVector
from elasticgl.core.grid import pixel_centres
from elasticgl.core.mouth import (
    COVER_FAR,
    MouthInterior,
    MouthLayer,
    SideFolds,
    composite,
    coverage,
    interior_colour,
    sheet,
    support_box,
)

__all__ = [
    "MAX_MOUTHS",
    "Box",
    "as_layers",
    "face_sheet",
    "find_faces_folds",
    "interior_atlas",
    "mouth_region",
    "owners",
    "pack_mouths",
    "separate",
    "warp_faces",
]

#: The most mouths one render opens: the shader's ``Mouths`` block holds this many faces
#: (the ``MAX_MOUTHS`` define). A larger face's mouth is kept before a smaller one's.
MAX_MOUTHS = 8

Box = tuple[float, float, float, float]


def as_layers(mouth: MouthLayer | Sequence[MouthLayer] | None) -> tuple[MouthLayer, ...]:
    """``mouth`` as a tuple of layers: () for None, one for a layer."""
    if mouth is None:
        return ()
    if isinstance(mouth, MouthLayer):
        return (mouth,)
    return tuple(mouth)


def _seam_box(layer: MouthLayer) -> Box:
    """The box around the slab's part between its seams, ``COVER_FAR`` px beyond each."""
    seam = layer.seam
    t = np.linspace(-1.0, 1.0, 65)
    upper = seam.seam("upper", t)[0] - COVER_FAR
    lower = seam.seam("lower", t)[0] + COVER_FAR
    pts = np.concatenate([seam.to_image(t, upper), seam.to_image(t, lower)])
    # the quartic between samples may bulge a little: a pixel's slack
    return (
        float(pts[:, 0].min()) - 1.0,
        float(pts[:, 1].min()) - 1.0,
        float(pts[:, 0].max()) + 1.0,
        float(pts[:, 1].max()) + 1.0,
    )


def mouth_region(layer: MouthLayer) -> Box:
    """Where face ``layer`` may own a pixel's ``y_U``: its support box (1 px wider) and its
    seams' box, as one box (x0, y0, x1, y1) in the neutral's pixels."""
    boxes = [_seam_box(layer)]
    support = support_box(layer, 1.0)
    if support is not None:
        boxes.append(support)
    b = np.array(boxes)
    return (
        float(b[:, 0].min()),
        float(b[:, 1].min()),
        float(b[:, 2].max()),
        float(b[:, 3].max()),
    )


def _inside(points: np.ndarray, box: Box) -> np.ndarray:
    return (
        (points[:, 0] >= box[0])
        & (points[:, 0] <= box[2])
        & (points[:, 1] >= box[1])
        & (points[:, 1] <= box[3])
    )


def _zone_points(layer: MouthLayer, count: int = 33) -> np.ndarray:
    """Points (count^2, 2) over where ``layer`` may own a pixel: its slab's part inside
    its region (the region's corners' offsets from the chord bound it across)."""
    seam = layer.seam
    x0, y0, x1, y1 = mouth_region(layer)
    corners = np.array([(x0, y0), (x1, y0), (x0, y1), (x1, y1)])
    _, o = seam.frame(corners)
    t, o = np.meshgrid(np.linspace(-1.0, 1.0, count), np.linspace(o.min(), o.max(), count))
    pts = seam.to_image(t.ravel(), o.ravel())
    inside: np.ndarray = pts[_inside(pts, (x0, y0, x1, y1))]
    return inside


def _zones_meet(a: MouthLayer, b: MouthLayer) -> bool:
    """Whether the places where ``a`` and ``b`` may own a pixel meet (sampled both ways)."""
    return bool(
        (owners(_zone_points(a), [b]) == 0).any() or (owners(_zone_points(b), [a]) == 0).any()
    )


def separate(
    layers: Sequence[MouthLayer | None],
) -> tuple[tuple[int, ...], tuple[tuple[int, str], ...]]:
    """Which of the faces' ``layers`` (largest face first; None: that face stays closed)
    open in one render: ``(indices, closed)``, ``closed`` naming each face left closed
    and why. A face opens when it opens at all, fewer than :data:`MAX_MOUTHS` opened
    before it and the place where it may own a pixel (its slab within its region) meets no
    such place of a face opened before it. (Their fields may overlap: each face's parts
    add to the others' sheets as any vector does.)"""
    kept: list[int] = []
    closed: list[tuple[int, str]] = []
    opened: dict[int, MouthLayer] = {}
    for k, layer in enumerate(layers):
        if layer is None or not layer.opens:
            continue
        near = next((j for j in kept if _zones_meet(opened[j], layer)), None)
        if near is not None:
            closed.append((k, f"its mouth is too close to face {near}'s to open beside it"))
        elif len(kept) >= MAX_MOUTHS:
            closed.append((k, f"at most {MAX_MOUTHS} mouths open in one render"))
        else:
            kept.append(k)
            opened[k] = layer
    return tuple(kept), tuple(closed)


def owners(points: np.ndarray, layers: Sequence[MouthLayer]) -> np.ndarray:
    """int (N,): the face that owns each ``y_U`` of ``points`` (N, 2), -1 where none."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    owner = np.full(len(pts), -1, dtype=np.int64)
    for k, layer in enumerate(layers):
        t, _ = layer.seam.frame(pts)
        mine = (owner < 0) & (np.abs(t) < 1.0) & _inside(pts, mouth_region(layer))
        owner[mine] = k
    return owner


def face_sheet(
    points: np.ndarray,
    controls: Sequence[ControlVector],
    layers: Sequence[MouthLayer],
    face: int,
    *,
    mobility: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``D_L,face`` (N, 2) and its Jacobian (N, 2, 2) at ``points``; ``face=-1``: ``D_U``
    (module docstring). With ``mobility`` (H, W): ``m D`` and ``m J + D (grad m)^T``."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    d = reference.displacement(pts, controls)
    jac = reference.jacobian(pts, controls)
    for k, layer in enumerate(layers):
        part, part_jac = sheet(pts, (), layer, "lower" if k == face else "upper")
        d, jac = d + part, jac + part_jac
    return reference.with_mobility(mobility, pts, d, jac)


def warp_faces(
    image: np.ndarray,
    controls: Sequence[ControlVector],
    layers: Sequence[MouthLayer],
    *,
    iterations: int = 60,
    mobility: np.ndarray | None = None,
) -> np.ndarray:
    """The two-sided warp of several faces: float64 (H, W, C) in [0, 1], not quantised.

    ``image`` is uint8 or float [0, 1]; every layer must have its interior set. The faces'
    regions must not overlap (:func:`separate`).
    """
    from elasticgl.core.dtypes import to_float

    if any(layer.interior is None for layer in layers):
        raise ValueError("every mouth layer needs its interior: use layer.with_interior()")
    src = to_float(image)
    shape = src.shape[:2]
    x = pixel_centres(shape).reshape(-1, 2)

    def upper(y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return face_sheet(y, controls, layers, -1, mobility=mobility)

    yu = reference.newton_inverse(x, upper, iterations=iterations)
    out = reference.bilinear_sample(src, yu)
    owner = owners(yu, layers)
    for k, layer in enumerate(layers):
        mine = np.flatnonzero(owner == k)
        if not len(mine):
            continue

        def lower(y: np.ndarray, k: int = k) -> tuple[np.ndarray, np.ndarray]:
            return face_sheet(y, controls, layers, k, mobility=mobility)

        yl = reference.newton_inverse(x[mine], lower, iterations=iterations)
        ym = yu[mine]
        cu = coverage(ym, upper(ym)[1], layer.seam, "upper")
        cl = coverage(yl, lower(yl)[1], layer.seam, "lower")
        assert layer.interior is not None
        with np.errstate(under="ignore"):  # exp(-depth) far inside: 0
            inside = interior_colour(layer.interior, layer.seam, ym, yl)
        if src.shape[2] == 4:
            inside = np.concatenate([inside, np.ones((len(inside), 1))], axis=1)
        out[mine] = composite(out[mine], reference.bilinear_sample(src, yl), inside, cu, cl)
    return out.reshape(*shape, src.shape[2])


def find_faces_folds(
    controls: Sequence[ControlVector],
    layers: Sequence[MouthLayer],
    shape: tuple[int, int],
    *,
    step: float = 2.0,
    mobility: np.ndarray | None = None,
) -> tuple[SideFolds, ...]:
    """Each face's fold check: ``det(I + grad D)`` of ``D_U`` and of its ``D_L,k`` sampled
    on a grid of ``step`` over its support box (where its sheets differ from the rest),
    every face's parts included; with one face,
    :func:`~elasticgl.core.mouth.find_side_folds`."""
    height, width = shape
    out = []
    for k, layer in enumerate(layers):
        box = support_box(layer)
        x0, y0 = max(box[0], 0.0) if box else 0.0, max(box[1], 0.0) if box else 0.0
        x1 = min(box[2], float(width)) if box else 0.0
        y1 = min(box[3], float(height)) if box else 0.0
        if box is None or x0 >= x1 or y0 >= y1:
            out.append(SideFolds(1.0, 1.0, None))
            continue
        gx, gy = np.meshgrid(np.arange(x0 + 0.5, x1, step), np.arange(y0 + 0.5, y1, step))
        pts = np.stack([gx.ravel(), gy.ravel()], axis=1)
        worst: list[tuple[float, tuple[float, float] | None]] = []
        for face in (-1, k):
            low, at = np.inf, None
            for start in range(0, len(pts), 1 << 14):
                chunk = pts[start : start + (1 << 14)]
                with np.errstate(under="ignore"):
                    _, jac = face_sheet(chunk, controls, layers, face, mobility=mobility)
                det = (1 + jac[:, 0, 0]) * (1 + jac[:, 1, 1]) - jac[:, 0, 1] * jac[:, 1, 0]
                j = int(np.argmin(det))
                if det[j] < low:
                    low, at = float(det[j]), (float(chunk[j, 0]), float(chunk[j, 1]))
            worst.append((low, at))
        where = worst[0][1] if worst[0][0] <= worst[1][0] else worst[1][1]
        out.append(SideFolds(worst[0][0], worst[1][0], where))
    return tuple(out)


# ------------------------------------------------------------------------ for the shader

#: vec4 per face in the shader's ``Mouths`` block (mouth.glsl's MOUTH_VEC4S).
MOUTH_VEC4S = 13
#: bytes of the ``Mouths`` block: :data:`MAX_MOUTHS` faces.
MOUTHS_BLOCK_BYTES = 16 * MOUTH_VEC4S * MAX_MOUTHS


def interior_atlas(
    interiors: Sequence[MouthInterior],
) -> tuple[np.ndarray, np.ndarray, tuple[tuple[int, int], ...]]:
    """Every face's interior crops side by side: the upper and the lower atlas, float32
    (h, w, 4) premultiplied RGBA, and each crop's offset (x, y) in texels. The shader
    clamps its reads to a crop's texel centres, so no crop bleeds into its neighbour."""
    crops = list(interiors)
    if not crops:
        raise ValueError("no interiors to lay out")
    width = sum(c.upper.shape[1] for c in crops)
    height = max(c.upper.shape[0] for c in crops)
    upper = np.zeros((height, width, 4), np.float32)
    lower = np.zeros((height, width, 4), np.float32)
    offsets = []
    x = 0
    for c in crops:
        h, w = c.upper.shape[:2]
        upper[:h, x : x + w] = c.upper
        lower[:h, x : x + w] = c.lower
        offsets.append((x, 0))
        x += w
    return upper, lower, tuple(offsets)


def pack_mouths(
    layers: Sequence[MouthLayer], first_side: int, offsets: Sequence[tuple[int, int]]
) -> bytes:
    """The ``Mouths`` block (shaders/mouth.glsl) of ``layers``: their side vectors follow
    one another in the Controls block from index ``first_side`` (each layer's upper, then
    its lower), their crops lie at ``offsets`` in the atlases (:func:`interior_atlas`);
    padded to :data:`MAX_MOUTHS` faces."""
    if len(layers) > MAX_MOUTHS:
        raise ValueError(f"{len(layers)} mouths do not fit the Mouths block ({MAX_MOUTHS} max)")
    rows = np.zeros((MAX_MOUTHS, MOUTH_VEC4S, 4), np.float32)
    index = first_side
    for k, layer in enumerate(layers):
        seam, interior = layer.seam, layer.interior
        assert interior is not None
        up, lo = tuple(seam.upper), tuple(seam.lower)
        rows[k, 0] = (*seam.centre, *seam.axis)
        rows[k, 1] = (seam.half, seam.iod, seam.split_offset, seam.split_width)
        rows[k, 2] = up[:4]
        rows[k, 3] = lo[:4]
        rows[k, 4] = (up[4], lo[4], 0.0, 0.0)
        jaw = layer.jaw
        if jaw is not None:
            rows[k, 5] = (*jaw.origin, jaw.half, jaw.drop)
            rows[k, 6] = (*jaw.chin, jaw.neck, 0.0)
        else:
            rows[k, 5] = (0.0, 0.0, 1.0, 0.0)
            rows[k, 6] = (0.0, 0.0, 1.0, 0.0)
        n_up, n_lo = len(layer.upper), len(layer.lower)
        rows[k, 7] = (index, n_up, index + n_up, n_lo)
        index += n_up + n_lo
        rows[k, 8] = support_box(layer, 1.0) or (0.0, 0.0, -1.0, -1.0)
        rows[k, 9] = mouth_region(layer)
        height, width = interior.upper.shape[:2]
        rows[k, 10] = (*interior.origin, float(width), float(height))
        rows[k, 11] = (*offsets[k], 0.0, 0.0)
        rows[k, 12] = (*interior.cavity, 0.0)
    return rows.tobytes()
