"""What a video shot carries from its first frame to the others (:mod:`elasticgl.jobs.clip`):
its detail layer (:class:`ShotDetail`, :class:`FrameDetail`), its mobility field
(:class:`FrameMobility`, docs/method.md 4.12), its mouth layer (:class:`ShotMouth`:
docs/mouth.md) and its crease layer (:class:`ShotCreases`: docs/method.md E7), each chosen
and made once on the shot's first frame and moved with the head to each later frame
(bilinear), so nothing is chosen or prepared again per frame.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from elasticgl.core.creases import PreparedCreases
    from elasticgl.core.detail import PreparedDetail
    from elasticgl.core.mouth import MouthInterior, MouthLayer
    from elasticgl.face.creases import CreaseSpec
    from elasticgl.face.detail import DetailSpec
    from elasticgl.face.frame import Similarity


@dataclass(eq=False)
class ShotDetail:
    """A segment's detail layer: chosen once (the part whose strength times its detail's
    strength is largest over the segment), prepared once on the segment's first frame
    (:meth:`DetailSpec.prepare <elasticgl.face.detail.DetailSpec.prepare>`), then moved
    with the head to each frame."""

    spec: DetailSpec
    start: int  # the frame it is prepared on
    prepared: tuple[np.ndarray, np.ndarray] | None = None  # (source, mask) of that frame
    extent: tuple[float, float, float, float] | None = None  # the mask's box there
    #: the layer as the GPU takes it, cut to ``region`` of the shot's first frame (made by
    #: the first :meth:`on_frame`; kept, so the GPU uploads it and builds its pyramids once)
    layer: PreparedDetail | None = None
    region: tuple[int, int, int, int] | None = None

    def prepare(self, image: np.ndarray) -> None:
        """Prepare the layer on the shot's first frame ``image`` (uint8 (H, W, 3)), once."""
        if self.prepared is not None:
            return
        self.prepared = self.spec.prepare(image.shape[:2], target=image)
        ys, xs = np.nonzero(self.prepared[1] > 0)
        if len(xs):
            self.extent = (xs.min() - 2.0, ys.min() - 2.0, xs.max() + 3.0, ys.max() + 3.0)

    def on_frame(
        self, motion: Similarity | None, region: tuple[int, int, int, int]
    ) -> tuple[PreparedDetail, tuple[float, float, float, float, float, float] | None]:
        """The layer of a frame whose ``region`` (x0, y0, x1, y1 of the frame) is rendered,
        the head moved by ``motion`` from the shot's first frame: the shot's one prepared
        detail and the affine map ``(a, b, c, d, e, f)`` from the region's pixels to its
        (``detail_motion`` of :meth:`Renderer.submit <elasticgl.gpu.renderer.Renderer.submit>`;
        None: the same pixels). The GPU samples its bands there (bilinear), so nothing is
        resampled on the CPU or uploaded per frame; :func:`moved_layer` is the CPU's move.

        The layer is cut to the first call's region when that is the shot's first frame
        (``motion`` None: that frame's render is then exact), else to the mask's box and
        the pyramid's reach around it.
        """
        from elasticgl.core.detail import PreparedDetail

        if self.prepared is None:
            raise RuntimeError("prepare() the shot's first frame first")
        if self.layer is None or self.region is None:
            source, mask = self.prepared
            height, width = mask.shape
            cut = region
            if motion is not None:
                reach = 2 ** (self.spec.levels + 2) + 2
                x0, y0, x1, y1 = self.extent or (0.0, 0.0, float(width), float(height))
                cut = (
                    max(int(x0) - reach, 0),
                    max(int(y0) - reach, 0),
                    min(int(np.ceil(x1)) + reach, width),
                    min(int(np.ceil(y1)) + reach, height),
                )
            a0, b0, a1, b1 = cut
            self.layer = PreparedDetail(
                np.ascontiguousarray(source[b0:b1, a0:a1]),
                np.ascontiguousarray(mask[b0:b1, a0:a1]),
                self.spec.levels,
                self.spec.mode,
                self.spec.first_level,
            )
            self.region = cut
        lx, ly = self.region[:2]
        if motion is None:
            if region == self.region:
                return self.layer, None
            return self.layer, (1.0, 0.0, region[0] - lx, 0.0, 1.0, region[1] - ly)
        a, b, tx, d, e, ty = _affine(motion, region)
        return self.layer, (a, b, tx - lx, d, e, ty - ly)


@dataclass(frozen=True)
class FrameDetail:
    """The detail of one frame: its shot's layer, moved by ``motion`` (from the shot's
    first frame; None: that frame itself), blended at ``strength``."""

    shot: ShotDetail
    motion: Similarity | None
    strength: float


@dataclass(frozen=True)
class FrameMobility:
    """What multiplies one frame's displacement (docs/method.md 4.12): ``fixed`` (the
    protect mask's field, in the frame's pixels; None: 1) times the largest of ``faces``'
    fields (each a segment's face fade on its first frame and the motion from there to
    this frame; none: 1)."""

    fixed: np.ndarray | None = None
    faces: tuple[tuple[np.ndarray, Similarity | None], ...] = ()

    def field(self, box: tuple[int, int, int, int]) -> np.ndarray | None:
        """The float32 field over ``box`` (x0, y0, x1, y1) of the frame; None where it is
        1 everywhere there (as the expression builder gives for a still)."""
        x0, y0, x1, y1 = box
        out: np.ndarray | None = None
        for face, motion in self.faces:
            moved = moved_field(face, motion, box)
            out = moved if out is None else np.maximum(out, moved)
        if self.fixed is not None:
            part = self.fixed[y0:y1, x0:x1].astype(np.float32)
            out = part if out is None else out * part
        if out is None or bool(np.all(out == 1.0)):
            return None
        return np.ascontiguousarray(out, dtype=np.float32)

    def joined(self, other: FrameMobility) -> FrameMobility:
        """This frame's field with another face's (the fixed parts: the smaller)."""
        if self.fixed is None or other.fixed is None or self.fixed is other.fixed:
            fixed = self.fixed if other.fixed is None else other.fixed
        else:
            fixed = np.minimum(self.fixed, other.fixed)
        return FrameMobility(fixed, self.faces + other.faces)


def moved_extent(
    extent: tuple[float, float, float, float], motion: Similarity | None
) -> tuple[float, float, float, float]:
    if motion is None:
        return extent
    x0, y0, x1, y1 = extent
    corners = motion.apply(np.array([[x0, y0], [x1, y0], [x0, y1], [x1, y1]], float))
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    return (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))


def _affine(motion: Similarity, box: tuple[int, int, int, int]) -> tuple[float, ...]:
    """Pillow's affine coefficients for pixels of ``box`` moved by ``motion``: output pixel
    p of the box is frame point p + (x0, y0), which the shot's frame had at motion^-1 of
    it (Pillow's affine maps output to input coordinates)."""
    inv = motion.inverse()
    (a, b), (d, e) = inv.linear
    tx, ty = inv.apply(np.array([box[0], box[1]], float))
    return (a, b, tx, d, e, ty)


class _Pictures:
    """Pillow images of the arrays a shot moves on every frame, made once per array (the
    last few kept, each with its array, so an id is never reused while kept); a float
    field is cut to where it is nonzero (and 2 pixels more: it is 0 beyond)."""

    def __init__(self, size: int = 8) -> None:
        self.size = size
        self._lock = threading.Lock()
        self._kept: OrderedDict[int, tuple[np.ndarray, Any, tuple[int, int]]] = OrderedDict()

    def get(self, array: np.ndarray, *, crop: bool) -> tuple[Any, tuple[int, int]]:
        """(Pillow image, the array pixel at its top-left corner)."""
        with self._lock:
            kept = self._kept.get(id(array))
            if kept is not None and kept[0] is array:
                self._kept.move_to_end(id(array))
                return kept[1], kept[2]
        from PIL import Image

        origin = (0, 0)
        part = array
        if crop:
            ys, xs = np.nonzero(array > 0)
            if len(xs):
                h, w = array.shape[:2]
                x0, y0 = max(int(xs.min()) - 2, 0), max(int(ys.min()) - 2, 0)
                x1, y1 = min(int(xs.max()) + 3, w), min(int(ys.max()) + 3, h)
                part, origin = array[y0:y1, x0:x1], (x0, y0)
        if part.ndim == 2:
            image = Image.fromarray(np.ascontiguousarray(part, dtype=np.float32), mode="F")
        else:
            image = Image.fromarray(np.ascontiguousarray(part))
        with self._lock:
            self._kept[id(array)] = (array, image, origin)
            while len(self._kept) > self.size:
                self._kept.popitem(last=False)
        return image, origin


_PICTURES = _Pictures()


def _transformed(
    array: np.ndarray, motion: Similarity, box: tuple[int, int, int, int], *, crop: bool
) -> np.ndarray:
    """``array`` (of the shot's first frame) moved by ``motion``, over ``box`` (bilinear);
    with ``crop``, only where its nonzero part lands is resampled (0 elsewhere)."""
    from PIL import Image

    image, (ox, oy) = _PICTURES.get(array, crop=crop)
    width, height = box[2] - box[0], box[3] - box[1]
    x0, y0, x1, y1 = 0, 0, width, height
    if crop:  # the box's part that the kept picture's rectangle lands on
        w, h = image.size
        corners = motion.apply(np.array([[ox, oy], [ox + w, oy], [ox, oy + h], [ox + w, oy + h]]))
        x0 = min(max(int(np.floor(corners[:, 0].min())) - 1 - box[0], 0), width)
        y0 = min(max(int(np.floor(corners[:, 1].min())) - 1 - box[1], 0), height)
        x1 = max(min(int(np.ceil(corners[:, 0].max())) + 1 - box[0], width), x0)
        y1 = max(min(int(np.ceil(corners[:, 1].max())) + 1 - box[1], height), y0)
    if x1 <= x0 or y1 <= y0:  # it lands outside the box
        return np.zeros((height, width, *np.asarray(image).shape[2:]), np.asarray(image).dtype)
    part_box = (box[0] + x0, box[1] + y0, box[0] + x1, box[1] + y1)
    a, b, tx, d, e, ty = _affine(motion, part_box)
    coeffs = (a, b, tx - ox, d, e, ty - oy)
    moved = np.asarray(
        image.transform(
            (x1 - x0, y1 - y0), Image.Transform.AFFINE, coeffs, Image.Resampling.BILINEAR
        )
    )
    if (x0, y0, x1, y1) == (0, 0, width, height):
        return moved
    out = np.zeros((height, width, *moved.shape[2:]), moved.dtype)
    out[y0:y1, x0:x1] = moved
    return out


def moved_field(
    field: np.ndarray, motion: Similarity | None, box: tuple[int, int, int, int]
) -> np.ndarray:
    """A float (H, W) field of the shot's frame moved by ``motion`` and cut to ``box``
    (bilinear; 0 beyond the frame, as the face's fade is there)."""
    x0, y0, x1, y1 = box
    if motion is None:
        return np.array(field[y0:y1, x0:x1], np.float32)
    moved = _transformed(field, motion, box, crop=True)
    return np.clip(moved.astype(np.float32), 0.0, 1.0)


def moved_layer(
    prepared: tuple[np.ndarray, np.ndarray],
    motion: Similarity | None,
    box: tuple[int, int, int, int],
) -> tuple[np.ndarray, np.ndarray]:
    """The shot's (source, mask) moved by ``motion`` and cut to ``box`` (bilinear)."""
    source, mask = prepared
    x0, y0, x1, y1 = box
    if motion is None:
        return (
            np.ascontiguousarray(source[y0:y1, x0:x1]),
            np.ascontiguousarray(mask[y0:y1, x0:x1]),
        )
    return _transformed(source, motion, box, crop=False), moved_field(mask, motion, box)


# --------------------------------------------------------------------------- mouth, creases


def _to_box(motion: Similarity | None, box: tuple[int, int, int, int]) -> Similarity:
    """The shot's frame -> the pixels of ``box`` of this frame: ``motion`` (None: none),
    then the box's corner taken to the origin."""
    from elasticgl.face.frame import Similarity

    moved = Similarity() if motion is None else motion
    return Similarity(1.0, 0.0, (-box[0], -box[1])).compose(moved)


@dataclass(eq=False)
class ShotMouth:
    """A segment's mouth layer at strength 1 (the part chosen once, as the detail is), its
    interior made once on the segment's first frame (donor or source chosen and its colours
    matched there), then the whole layer moved with the head to each frame."""

    layer: MouthLayer
    start: int
    interior: MouthInterior | None = None  # made on the shot's first frame

    def prepare(self, image: np.ndarray) -> None:
        """Make the interior for the shot's first frame ``image`` (uint8 (H, W, 3)), once."""
        if self.interior is None and self.layer.source is not None and self.layer.opens:
            self.interior = self.layer.source.prepare(image)


@dataclass(eq=False)
class ShotCreases:
    """A segment's crease layer: its spec at strength 1, prepared once on the segment's
    first frame (the map, the skin, the light), cut to where the map reaches, then moved
    with the head to each frame."""

    spec: CreaseSpec
    start: int
    prepared: PreparedCreases | None = None
    origin: tuple[int, int] = (0, 0)  # the top-left corner of ``prepared``'s map in the frame
    regions: np.ndarray | None = None  # (n, 5) each region's (P_x, P_y, k, theta, g)
    planes: np.ndarray | None = None  # (h, w, 4) the map's (w, b, s, region index)
    #: ``prepared`` with its centres in its own pixels: what the GPU moves (on_frame)
    moving: PreparedCreases | None = None

    def prepare(self, image: np.ndarray) -> None:
        """Prepare the layer for the shot's first frame ``image`` (uint8 (H, W, 3)), once,
        keeping the part of the map its support reaches (and a pixel more)."""
        if self.prepared is not None:
            return
        from elasticgl.core.creases import PreparedCreases

        full = self.spec.prepare(image)
        ys, xs = np.nonzero(full.map[..., 7] > 0)
        if len(xs) == 0:
            x0, y0, x1, y1 = 0, 0, 1, 1
        else:
            height, width = full.shape
            x0, y0 = max(int(xs.min()) - 2, 0), max(int(ys.min()) - 2, 0)
            x1, y1 = min(int(xs.max()) + 3, width), min(int(ys.max()) + 3, height)
        self.prepared = PreparedCreases(full.map[y0:y1, x0:x1], full.shading)
        self.origin = (x0, y0)
        # the regions' own values (centre, wavelength, angle, selectivity) once each, and
        # each pixel's region: moving the map then resamples 4 planes, not 8
        values, index = np.unique(
            self.prepared.map[..., 1:6].reshape(-1, 5), axis=0, return_inverse=True
        )
        self.regions = values.astype(np.float64)
        planes = np.concatenate(
            [
                self.prepared.map[..., [0, 6, 7]],
                index.reshape(self.prepared.shape)[..., None].astype(np.float32),
            ],
            axis=-1,
        )
        self.planes = np.ascontiguousarray(planes, dtype=np.float32)

    def on_frame(
        self, motion: Similarity | None, region: tuple[int, int, int, int], strength: float
    ) -> tuple[PreparedCreases, tuple[float, float, float, float, float, float] | None]:
        """The layer of a frame whose ``region`` (x0, y0, x1, y1) is rendered, the head
        moved by ``motion`` from the shot's first frame, at ``strength``: on the first
        frame (``motion`` None) the map as prepared, over the region (as
        :func:`moved_creases`: that frame renders what ``render`` renders); on the others
        the shot's one map (uploaded once) and the affine map ``(a, b, c, d, e, f)`` from
        the region's pixels to its (``creases_motion`` of :meth:`Renderer.submit
        <elasticgl.gpu.renderer.Renderer.submit>`): the GPU samples it there and moves
        its centres, wavelengths and angles with the head, so nothing is resampled or
        uploaded per frame. :func:`moved_creases` is the CPU's move."""
        import dataclasses

        if self.prepared is None:
            raise RuntimeError("prepare() the shot's first frame first")
        if motion is None:
            return moved_creases(self, None, region, strength), None
        shading = self.prepared.shading
        shading = dataclasses.replace(
            shading,
            strength=float(strength),
            bulge=shading.bulge * motion.s,
            bulge_step=max(shading.bulge_step * motion.s, 1.0),
        )
        if self.moving is None:  # the map with its centres in its own pixels, once
            from elasticgl.core.creases import PreparedCreases

            own = np.array(self.prepared.map)
            own[..., 1] -= self.origin[0]
            own[..., 2] -= self.origin[1]
            self.moving = PreparedCreases(own, self.prepared.shading)
        a, b, tx, d, e, ty = _affine(motion, region)
        ox, oy = self.origin
        return self.moving.with_shading(shading), (a, b, tx - ox, d, e, ty - oy)


@dataclass(frozen=True)
class FrameLayers:
    """The mouth and crease layers of one frame: each its shot's, moved by ``motion`` (from
    the shot's first frame), at the frame's strength (0: left out)."""

    mouth: tuple[ShotMouth, Similarity | None, float] | None = None
    creases: tuple[tuple[ShotCreases, Similarity | None, float], ...] = ()


def moved_mouth(
    layer: MouthLayer,
    interior: MouthInterior | None,
    motion: Similarity | None,
    box: tuple[int, int, int, int],
) -> MouthLayer:
    """``layer`` (and ``interior``, made on the shot's first frame) moved by ``motion``
    into the pixels of ``box``: the seam's centre and the jaw's points moved, its axis
    turned, its lengths (the seams' offsets, the half chord, the IOD, the drop) scaled, the
    side vectors moved as the others are, and the interior's crops resampled (bilinear)."""
    from elasticgl.core.mouth import JawDrop, MouthSeam
    from elasticgl.face.track import moved_controls

    if motion is None and box[:2] == (0, 0):  # the shot's first frame, whole: as it is
        return type(layer)(layer.seam, layer.upper, layer.lower, layer.jaw, interior, None)
    m = _to_box(motion, box)
    seam = layer.seam
    centre = m.apply(np.array(seam.centre))
    axis = m.apply_vectors(np.array(seam.axis)) / m.s
    moved_seam = MouthSeam(
        (float(centre[0]), float(centre[1])),
        (float(axis[0]), float(axis[1])),
        seam.half * m.s,
        tuple(c * m.s for c in seam.upper),
        tuple(c * m.s for c in seam.lower),
        seam.iod * m.s,
    )
    jaw = layer.jaw
    if jaw is not None:
        origin, chin = m.apply(np.array(jaw.origin)), m.apply(np.array(jaw.chin))
        jaw = JawDrop(
            (float(origin[0]), float(origin[1])),
            jaw.half * m.s,
            (float(chin[0]), float(chin[1])),
            jaw.drop * m.s,
            jaw.neck * m.s,
        )
    return type(layer)(
        moved_seam,
        moved_controls(layer.upper, m),
        moved_controls(layer.lower, m),
        jaw,
        None if interior is None else moved_interior(interior, m),
        None,
    )


def moved_interior(interior: MouthInterior, m: Similarity) -> MouthInterior:
    """The interior's crops moved by ``m`` (bilinear, transparent beyond them)."""
    from PIL import Image

    from elasticgl.core.mouth import MouthInterior

    height, width = interior.upper.shape[:2]
    ox, oy = interior.origin
    corners = m.apply(
        np.array([[ox, oy], [ox + width, oy], [ox, oy + height], [ox + width, oy + height]])
    )
    x0, y0 = (int(np.floor(v)) - 1 for v in corners.min(axis=0))
    x1, y1 = (int(np.ceil(v)) + 1 for v in corners.max(axis=0))
    inv = m.inverse()
    (a, b), (d, e) = inv.linear
    tx, ty = inv.apply(np.array([x0, y0], float))
    coeffs = (a, b, tx - ox, d, e, ty - oy)
    size = (x1 - x0, y1 - y0)

    def move(crop: np.ndarray) -> np.ndarray:
        planes = [
            np.asarray(
                Image.fromarray(np.ascontiguousarray(crop[..., c]), mode="F").transform(
                    size, Image.Transform.AFFINE, coeffs, Image.Resampling.BILINEAR
                ),
                dtype=np.float32,
            )
            for c in range(4)
        ]
        return np.clip(np.stack(planes, axis=-1), 0.0, 1.0)

    return MouthInterior(
        (float(x0), float(y0)),
        move(interior.upper),
        move(interior.lower),
        interior.cavity,
        interior.source,
    )


def moved_creases(
    shot: ShotCreases, motion: Similarity | None, box: tuple[int, int, int, int], strength: float
) -> PreparedCreases:
    """The shot's prepared creases moved by ``motion`` into the pixels of ``box`` at
    ``strength``: each pixel's map values from the shot's first frame at ``motion^-1``
    (the weights, the bulge and the support bilinear; the region, and with it its centre,
    wavelength, fold angle and selectivity, from the nearest pixel), the centres moved,
    the wavelengths scaled and the fold angles turned with the face; the shading's lengths
    scaled. Only the part of ``box`` the shot's map reaches is resampled."""
    import dataclasses
    import math

    from PIL import Image

    from elasticgl.core.creases import PreparedCreases

    assert shot.prepared is not None and shot.planes is not None and shot.regions is not None
    shading = shot.prepared.shading
    if motion is None:  # the shot's first frame: the map as prepared, cut to the box
        return PreparedCreases(_pasted(shot, box), shading.with_strength(float(strength)))
    m = _to_box(motion, box)
    h, w = shot.prepared.shape
    ox, oy = shot.origin
    corners = m.apply(np.array([[ox, oy], [ox + w, oy], [ox, oy + h], [ox + w, oy + h]], float))
    width, height = box[2] - box[0], box[3] - box[1]
    x0, y0 = (max(int(np.floor(v)) - 1, 0) for v in corners.min(axis=0))
    x1 = min(int(np.ceil(corners[:, 0].max())) + 1, width)
    y1 = min(int(np.ceil(corners[:, 1].max())) + 1, height)
    out = np.zeros((height, width, 8), np.float32)
    if x1 > x0 and y1 > y0:
        inv = m.inverse()
        (a, b), (d, e) = inv.linear
        tx, ty = inv.apply(np.array([x0, y0], float))
        coeffs = (a, b, tx - ox, d, e, ty - oy)
        size = (x1 - x0, y1 - y0)
        part = out[y0:y1, x0:x1]
        for c, channel in enumerate((0, 6, 7, -1)):
            plane = Image.fromarray(shot.planes[..., c], mode="F")
            rule = Image.Resampling.NEAREST if channel < 0 else Image.Resampling.BILINEAR
            moved = np.asarray(plane.transform(size, Image.Transform.AFFINE, coeffs, rule))
            if channel >= 0:
                part[..., channel] = moved
                continue
            regions = shot.regions.copy()
            regions[:, 0:2] = m.apply(regions[:, 0:2])
            regions[:, 2] /= m.s
            regions[:, 3] = np.mod(regions[:, 3] + m.angle, math.pi)
            part[..., 1:6] = regions[np.clip(moved.astype(np.intp), 0, len(regions) - 1)]
        part[..., 7] = (part[..., 7] > 0).astype(np.float32)
    shading = dataclasses.replace(
        shading,
        strength=float(strength),
        bulge=shading.bulge * m.s,
        bulge_step=max(shading.bulge_step * m.s, 1.0),
    )
    return PreparedCreases(out, shading)


def _pasted(shot: ShotCreases, box: tuple[int, int, int, int]) -> np.ndarray:
    """The shot's map over ``box`` of its own first frame (0 where it was cut away), the
    centres in the box's pixels."""
    assert shot.prepared is not None
    x0, y0, x1, y1 = box
    out = np.zeros((y1 - y0, x1 - x0, 8), np.float32)
    source = shot.prepared.map
    ox, oy = shot.origin
    h, w = source.shape[:2]
    ax0, ay0 = max(ox, x0), max(oy, y0)
    ax1, ay1 = min(ox + w, x1), min(oy + h, y1)
    if ax0 < ax1 and ay0 < ay1:
        out[ay0 - y0 : ay1 - y0, ax0 - x0 : ax1 - x0] = source[
            ay0 - oy : ay1 - oy, ax0 - ox : ax1 - ox
        ]
    if x0 or y0:
        out[..., 1] -= x0
        out[..., 2] -= y0
    return out
