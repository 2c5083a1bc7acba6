"""Faces followed through a clip, and their landmarks smoothed over time.

Tracking (:class:`FaceTracker`). dlib's face detector searches the whole frame on the
first frame, after a cut (:class:`CutDetector`) and where tracking is lost; on every other
frame the shape predictor alone places the 68 points in a box carried from the last
frames (a few milliseconds, against a tenth of a second or more for a search), and now
and then the detector looks again near the face only, to re-anchor that box. Tracking is
lost when the new points are not the old face moved (their similarity fit leaves more
than :data:`LOST_RESIDUAL_IOD` of the inter-ocular distance, or the scale jumps by more
than :data:`LOST_SCALE_JUMP`) or when the face leaves the frame.

Smoothing. The raw points jitter by about a pixel from frame to frame; the vectors placed
on them would make the whole warp shimmer. :class:`OneEuro` is the One Euro filter (Casiez,
Roussel and Vogel, CHI 2012): a first-order low-pass whose cutoff rises with the speed of
the face, so a still face is smoothed hard and a fast turn little; it is causal, for live
use. :func:`smooth_zero_phase` runs it forward and then backward over a whole shot, so the
lag of one pass is cancelled by the lead of the other (zero phase), for files. Speeds and
cutoffs are in inter-ocular distances (IOD) per second and hertz, so the same settings
serve a small and a large face at any frame rate.

Nothing here touches the GPU; dlib is only loaded by :class:`DlibDetector`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal, Protocol

import numpy as np

from elasticgl.core.controls import ControlVector
from elasticgl.errors import UserError
from elasticgl.face.frame import FIT_WEIGHTS, Similarity, fit_similarity, interocular_distance

#: Box = (left, top, right, bottom), pixels of the frame (dlib's inclusive convention).
Box = tuple[int, int, int, int]

#: Tracking is lost when the new points leave more than this RMS residual (IOD) after the
#: least-squares similarity from the previous frame's points: the predictor has slid off
#: the face (a real face between two frames moves by far less than this besides motion).
LOST_RESIDUAL_IOD = 0.12
#: ... or when the face's scale changes by more than this factor from one frame to the next.
LOST_SCALE_JUMP = 1.25
#: The box stays the detector's own while the face has moved less than this (IOD) and
#: zoomed less than this (log scale) since: the predictor's points grow and shrink with
#: its box, so a box that follows each frame's points lets their jitter add up.
BOX_SHIFT_IOD = 0.1
BOX_ZOOM = 0.1
#: Re-anchoring replaces the box by the detector's when they overlap less than this (IoU):
#: the detector's boxes jump by its cells (8 px) from frame to frame; each new box would
#: move the points.
REANCHOR_OVERLAP = 0.7
#: A search near a tracked face reduces its crop so the face box is about this wide (px).
NEAR_FACE_PX = 100
#: A face narrower than this (IOD, pixels) is not tracked: the predictor is not reliable.
MIN_IOD_PX = 8.0

#: One Euro settings for live use (cutoffs in Hz, beta in 1 / IOD): a still face is
#: smoothed at ``min_cutoff``; each IOD per second of speed adds ``beta`` Hz.
LIVE_MIN_CUTOFF = 0.5
LIVE_BETA = 10.0
#: ... and for files (each of the two passes; the pair is zero-phase).
FILE_MIN_CUTOFF = 0.3
FILE_BETA = 15.0
#: The cutoff of the speed estimate that drives the adaptive cutoff (Hz).
D_CUTOFF = 1.0


# --------------------------------------------------------------------------- smoothing


def _alpha(cutoff: np.ndarray | float, dt: float) -> np.ndarray | float:
    tau = 1.0 / (2.0 * math.pi * cutoff)
    return 1.0 / (1.0 + tau / dt)


class OneEuro:
    """The One Euro filter over arrays of landmarks (causal; one face at a time).

    Parameters
    ----------
    min_cutoff
        Cutoff (Hz) of a still face: lower is smoother and lags a slow drift more.
    beta
        Hz of cutoff added per IOD per second of the face's speed: higher lags a fast
        motion less.
    d_cutoff
        Cutoff (Hz) of the speed estimate.
    scale
        The length in pixels of one unit (the face's IOD): speeds are in scales per second.

    The speed that opens the cutoff is that of the whole head (:func:`_speed`: the points'
    velocities fitted by a shift, turn and zoom), so every point is smoothed alike and the
    face keeps its shape.
    """

    def __init__(
        self,
        *,
        min_cutoff: float = LIVE_MIN_CUTOFF,
        beta: float = LIVE_BETA,
        d_cutoff: float = D_CUTOFF,
        scale: float = 1.0,
    ) -> None:
        for name, value in (("min_cutoff", min_cutoff), ("d_cutoff", d_cutoff), ("scale", scale)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")
        if not (math.isfinite(beta) and beta >= 0):
            raise ValueError(f"beta must be finite and >= 0, got {beta!r}")
        self.min_cutoff = float(min_cutoff)
        self.beta = float(beta)
        self.d_cutoff = float(d_cutoff)
        self.scale = float(scale)
        self.reset()

    def reset(self, start: np.ndarray | None = None) -> None:
        """Forget the past: the next sample is taken as it is (``start``: the next sample
        is filtered from this state instead, e.g. an estimate from later samples)."""
        self._start = None if start is None else np.asarray(start, dtype=np.float64).copy()
        self._x: np.ndarray | None = None
        self._dx: np.ndarray | None = None
        self._t: float | None = None

    def __call__(self, x: np.ndarray, t: float) -> np.ndarray:
        """Filter the sample ``x`` (any shape, pixels; (68, 2) for a face) taken at time
        ``t`` (seconds, increasing); returns the filtered sample, float64."""
        x = np.asarray(x, dtype=np.float64)
        if self._x is None or self._t is None or self._dx is None:
            self._dx, self._t = np.zeros_like(x), float(t)
            self._x = x.copy() if self._start is None else self._start
            if self._start is not None and self._start.shape != x.shape:
                raise ValueError(f"start of shape {self._start.shape}, sample {x.shape}")
            return self._x.copy()
        if x.shape != self._x.shape:
            raise ValueError(f"sample of shape {x.shape}, the filter holds {self._x.shape}")
        dt = float(t) - self._t
        if not dt > 0:
            raise ValueError(f"times must increase, got {t!r} after {self._t!r}")
        dx = (x - self._x) / dt
        self._dx = self._dx + _alpha(self.d_cutoff, dt) * (dx - self._dx)
        speed = _speed(self._dx, self._x) / self.scale
        a = _alpha(self.min_cutoff + self.beta * speed, dt)
        self._x = self._x + a * (x - self._x)
        self._t = float(t)
        return self._x.copy()


def _speed(velocity: np.ndarray, points: np.ndarray) -> float:
    """The speed (pixels / s) of the head moving its points ``points`` (N, 2) at ``velocity``.

    The velocities are fitted, least squares, by the motion field of a similarity (a shift,
    a turn and a zoom: ``v(z) = a + b (z - c)`` in complex numbers); the speed is that
    field's RMS over the points. The fit averages the points' own jitter away, so a still
    face jittering by a pixel reads as almost still. Other shapes: the median ``|velocity|``.
    """
    v = np.asarray(velocity, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 2 or len(v) < 3:
        return float(np.median(np.abs(v))) if v.size else 0.0
    z = points[:, 0] + 1j * points[:, 1]
    zv = v[:, 0] + 1j * v[:, 1]
    zc = z - z.mean()
    a = zv.mean()
    spread = float(np.mean(np.abs(zc) ** 2))
    b = complex(np.mean(np.conj(zc) * (zv - a))) / spread if spread > 0 else 0j
    return math.sqrt(abs(a) ** 2 + abs(b) ** 2 * spread)


def _check_series(points: np.ndarray, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pts = np.asarray(points, dtype=np.float64)
    ts = np.asarray(times, dtype=np.float64)
    if pts.ndim < 1 or ts.shape != (len(pts),):
        raise ValueError(f"times must have shape ({len(pts)},), got {ts.shape}")
    if len(ts) > 1 and not np.all(np.diff(ts) > 0):
        raise ValueError("times must increase")
    return pts, ts


def one_euro(
    points: np.ndarray,
    times: np.ndarray,
    *,
    min_cutoff: float = LIVE_MIN_CUTOFF,
    beta: float = LIVE_BETA,
    d_cutoff: float = D_CUTOFF,
    scale: float | None = None,
    start: np.ndarray | None = None,
) -> np.ndarray:
    """:class:`OneEuro` run over a series: ``points`` (T, ...) at ``times`` (T,) seconds.

    ``scale``: pixels per unit of speed; None: the median IOD of the series when it is of
    (T, 68, 2) landmarks, else 1. ``start``: the filter's state before the first sample
    (None: the first sample). Returns float64 (T, ...).
    """
    pts, ts = _check_series(points, times)
    if scale is None:
        scale = _series_scale(pts)
    f = OneEuro(min_cutoff=min_cutoff, beta=beta, d_cutoff=d_cutoff, scale=scale)
    f.reset(start)
    return np.stack([f(p, t) for p, t in zip(pts, ts, strict=True)]) if len(pts) else pts.copy()


def smooth_zero_phase(
    points: np.ndarray,
    times: np.ndarray,
    *,
    min_cutoff: float = FILE_MIN_CUTOFF,
    beta: float = FILE_BETA,
    d_cutoff: float = D_CUTOFF,
    scale: float | None = None,
) -> np.ndarray:
    """Forward-backward One Euro smoothing of a whole series (zero phase, for files).

    The series is filtered forward in time, and the result filtered again backward: the
    first pass lags a motion, the second leads it by as much, so a head turn is not
    delayed; a still stretch is smoothed by both. The forward pass starts from a backward
    pass's estimate of the first sample, not from the first sample itself, so that one
    noisy first frame does not leave a transient at the start. Arguments as
    :func:`one_euro`; each pass uses them. Returns float64 of the shape of ``points``.
    """
    pts, ts = _check_series(points, times)
    if len(pts) < 2:
        return pts.copy()
    if scale is None:
        scale = _series_scale(pts)
    options: dict[str, Any] = dict(min_cutoff=min_cutoff, beta=beta, d_cutoff=d_cutoff)
    first = one_euro(pts[::-1], -ts[::-1], scale=scale, **options)[-1]
    forward = one_euro(pts, ts, scale=scale, start=first, **options)
    backward = one_euro(forward[::-1], -ts[::-1], scale=scale, **options)
    return np.ascontiguousarray(backward[::-1])


class StreamSmoother:
    """:func:`smooth_zero_phase` of a series that arrives one sample at a time, each sample
    final ``lookahead`` samples later (so a clip is decoded once, not once to track and
    again to render).

    The forward pass runs as samples come; the backward pass for sample ``k`` starts at
    sample ``k + lookahead`` (or the series' end, once :meth:`finish` says it has ended)
    from the forward value there, instead of from the series' end. The backward filter
    forgets its start as ``(1 - alpha)^lookahead`` (a still face at 24 fps with the file
    settings: 0.16 after one second, of a start that differs from the whole pass's by a
    fraction of the smoothed jitter); a series no longer than ``lookahead + 1`` is smoothed
    exactly as :func:`smooth_zero_phase` does (tests/test_track.py).
    """

    def __init__(
        self,
        lookahead: int,
        *,
        min_cutoff: float = FILE_MIN_CUTOFF,
        beta: float = FILE_BETA,
        d_cutoff: float = D_CUTOFF,
    ) -> None:
        if isinstance(lookahead, bool) or not isinstance(lookahead, int) or lookahead < 1:
            raise ValueError(f"lookahead must be a whole number >= 1, got {lookahead!r}")
        self.lookahead = lookahead
        self._options: dict[str, Any] = dict(min_cutoff=min_cutoff, beta=beta, d_cutoff=d_cutoff)
        self._raw: list[np.ndarray] = []
        self._times: list[float] = []
        self._forward: list[np.ndarray] = []
        self._filter: OneEuro | None = None
        self._scale = 1.0
        self._done = 0

    def push(self, points: np.ndarray, t: float) -> list[np.ndarray]:
        """Add the sample ``points`` at time ``t`` (increasing); returns the smoothed
        samples that are now final, in order (none until ``lookahead`` more have come)."""
        if self._times and not float(t) > self._times[-1]:
            raise ValueError(f"times must increase, got {t!r} after {self._times[-1]!r}")
        self._raw.append(np.asarray(points, dtype=np.float64))
        self._times.append(float(t))
        out = []
        while len(self._raw) - 1 - self._done >= self.lookahead:
            out.append(self._smoothed(self._done + self.lookahead))
        return out

    def finish(self) -> list[np.ndarray]:
        """The series has ended: the samples not yet given, smoothed."""
        out = []
        while self._done < len(self._raw):
            out.append(self._smoothed(len(self._raw) - 1))
        return out

    def _smoothed(self, end: int) -> np.ndarray:
        """Sample ``self._done`` smoothed, the backward pass starting at sample ``end``."""
        if len(self._raw) < 2:
            self._done += 1
            return self._raw[0].copy()
        if self._filter is None:  # the first window: the forward pass's start, the scale
            window = np.stack(self._raw[: end + 1])
            ts = np.array(self._times[: end + 1])
            self._scale = _series_scale(window)
            first = one_euro(window[::-1], -ts[::-1], scale=self._scale, **self._options)[-1]
            self._filter = OneEuro(scale=self._scale, **self._options)
            self._filter.reset(first)
        while len(self._forward) <= end:
            k = len(self._forward)
            self._forward.append(self._filter(self._raw[k], self._times[k]))
        back = OneEuro(scale=self._scale, **self._options)
        k = self._done
        value = self._forward[end]
        for j in range(end, k - 1, -1):
            value = back(self._forward[j], -self._times[j])
        self._done += 1
        return value

    @property
    def pending(self) -> int:
        """Samples pushed and not yet given."""
        return len(self._raw) - self._done


def _series_scale(pts: np.ndarray) -> float:
    if pts.ndim == 3 and pts.shape[1:] == (68, 2) and len(pts):
        iod = float(np.median([interocular_distance(p) for p in pts]))
        if iod > 0:
            return iod
    return 1.0


# --------------------------------------------------------------------------- cuts


class CutDetector:
    """Says when a frame starts a new shot: its small grey thumbnail's histogram differs
    from the previous frame's by more than ``threshold`` (half the L1 distance of the
    normalised 32-bin histograms: 0 alike, 1 disjoint), or the thumbnails themselves by
    more than ``mean_levels`` on average. A pan or a moving head changes a few percent
    of either; a cut between two shots most of it."""

    THUMB = 32

    def __init__(self, *, threshold: float = 0.35, mean_levels: float = 40.0) -> None:
        self.threshold = float(threshold)
        self.mean_levels = float(mean_levels)
        self._last: tuple[np.ndarray, np.ndarray] | None = None

    @classmethod
    def thumbnail(cls, image: np.ndarray) -> np.ndarray:
        """A THUMB x THUMB grey thumbnail (block means, float32 levels) of an RGB frame."""
        img = np.asarray(image)
        step = max(1, min(img.shape[0], img.shape[1]) // (4 * cls.THUMB))  # 4+ samples a cell
        img = img[::step, ::step]
        grey = img[..., :3].mean(axis=2, dtype=np.float32) if img.ndim == 3 else img
        h, w = grey.shape
        n = cls.THUMB
        ys = (np.arange(n + 1) * h) // n
        xs = (np.arange(n + 1) * w) // n
        # sums over blocks by cumulative sums on the reduced rows and columns
        rows = np.add.reduceat(grey.astype(np.float32), ys[:-1], axis=0)
        both = np.add.reduceat(rows, xs[:-1], axis=1)
        counts = np.outer(np.diff(ys), np.diff(xs)).astype(np.float32)
        return both / np.maximum(counts, 1)

    def __call__(self, image: np.ndarray) -> bool:
        """True when ``image`` starts a new shot (the first frame does)."""
        thumb = self.thumbnail(image)
        hist = np.histogram(thumb, bins=32, range=(0.0, 256.0))[0].astype(np.float64)
        hist /= max(1.0, hist.sum())
        last, self._last = self._last, (thumb, hist)
        if last is None or last[0].shape != thumb.shape:
            return True
        distance = 0.5 * float(np.abs(hist - last[1]).sum())
        mean = float(np.abs(thumb - last[0]).mean())
        return distance > self.threshold or mean > self.mean_levels

    def reset(self) -> None:
        """The next frame starts a shot."""
        self._last = None


# --------------------------------------------------------------------------- detection


class Detector(Protocol):
    """What :class:`FaceTracker` needs of a landmark detector."""

    def detect(
        self, image: np.ndarray, *, upsample: int | None = None
    ) -> list[tuple[np.ndarray, Box]]:
        """Every face: its (68, 2) points and detector box, largest first (``upsample``:
        the detector's, None: its own default)."""
        ...

    def predict(self, image: np.ndarray, box: Box) -> np.ndarray:
        """The (68, 2) points the shape predictor places in ``box``."""
        ...


class DlibDetector:
    """dlib's frontal face detector and 68-point shape predictor.

    A frame wider than ``search_width`` pixels is searched on a copy reduced to it (a
    search costs in proportion to the pixels); the shape predictor always runs at full
    size. Points are in elasticgl pixel coordinates (dlib's indices + 0.5).
    """

    def __init__(self, *, search_width: int = 640, upsample: int = 1) -> None:
        from elasticgl.face.landmarks import LANDMARKS_HINT, predictor_path

        try:
            import dlib
        except ImportError:
            raise UserError(
                "tracking faces needs dlib: pip install 'elasticgl[landmarks]'"
            ) from None
        path = predictor_path()
        if path is None:
            raise UserError(f"the 68-point landmark model is not installed ({LANDMARKS_HINT})")
        self._dlib = dlib
        self._detector = dlib.get_frontal_face_detector()
        self._predictor = dlib.shape_predictor(str(path))
        self.search_width = int(search_width)
        self.upsample = int(upsample)
        self.searches = 0
        self.predictions = 0

    @staticmethod
    def _rgb(image: np.ndarray) -> np.ndarray:
        img = np.asarray(image)
        if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] not in (3, 4):
            raise ValueError(f"image must be uint8 (H, W, 3|4), got {img.dtype} {img.shape}")
        return np.ascontiguousarray(img[..., :3])

    def detect(
        self, image: np.ndarray, *, upsample: int | None = None
    ) -> list[tuple[np.ndarray, Box]]:
        """Every face found in ``image``, largest first: (points, box in frame pixels);
        ``upsample``: times the search doubles the image (None: ``self.upsample``)."""
        rgb = self._rgb(image)
        w = rgb.shape[1]
        factor = 1
        while w // factor > self.search_width:
            factor += 1
        searched = rgb if factor == 1 else np.ascontiguousarray(_reduce(rgb, factor))
        self.searches += 1
        rects = self._detector(searched, self.upsample if upsample is None else upsample)
        boxes = []
        for r in rects:
            box = (
                int(r.left() * factor),
                int(r.top() * factor),
                int((r.right() + 1) * factor - 1),
                int((r.bottom() + 1) * factor - 1),
            )
            boxes.append(box)
        boxes.sort(key=lambda b: -(b[2] - b[0]) * (b[3] - b[1]))
        return [(self._predict(rgb, b), b) for b in boxes]

    def predict(self, image: np.ndarray, box: Box) -> np.ndarray:
        """The shape predictor's points in ``box`` of ``image``."""
        return self._predict(self._rgb(image), box)

    def _predict(self, rgb: np.ndarray, box: Box) -> np.ndarray:
        self.predictions += 1
        shape = self._predictor(rgb, self._dlib.rectangle(*(int(v) for v in box)))
        pts = np.array([[shape.part(i).x, shape.part(i).y] for i in range(68)], np.float64)
        return pts + 0.5


def _reduce(rgb: np.ndarray, factor: int) -> np.ndarray:
    """``rgb`` (uint8 (H, W, 3) or (H, W)) reduced by an integer ``factor`` (block means,
    Pillow's ``reduce``; a partial last block is averaged over what it has)."""
    from PIL import Image

    return np.asarray(Image.fromarray(np.ascontiguousarray(rgb)).reduce(factor))


# --------------------------------------------------------------------------- tracking


@dataclass(frozen=True)
class TrackedFace:
    """One face in one frame.

    Attributes
    ----------
    track : the id of the track it belongs to (a new id after a cut or a loss)
    points : (68, 2) raw landmarks, pixels
    box : the detector-style box it was predicted in
    detected : True on a frame where the detector searched (a track's first frame)
    """

    track: int
    points: np.ndarray
    box: Box
    detected: bool


@dataclass
class _Track:
    id: int
    points: np.ndarray  # the last raw points
    anchor_points: np.ndarray  # points predicted in anchor_box
    anchor_box: Box  # a box the detector drew
    filter: OneEuro
    filtered: np.ndarray  # the last points through the live filter
    age: int = 0


def _centre(points: np.ndarray) -> np.ndarray:
    return np.asarray(points, np.float64).mean(axis=0)


def _box_overlap(a: Box, b: Box) -> float:
    ix = max(0, min(a[2], b[2]) - max(a[0], b[0]) + 1)
    iy = max(0, min(a[3], b[3]) - max(a[1], b[1]) + 1)
    inter = ix * iy
    area = (a[2] - a[0] + 1) * (a[3] - a[1] + 1) + (b[2] - b[0] + 1) * (b[3] - b[1] + 1)
    return inter / max(1, area - inter)


@dataclass
class TrackerStats:
    """What a tracker did: frames seen, detector searches (full or near a face), cuts,
    losses, frames with no face."""

    frames: int = 0
    searches: int = 0
    cuts: int = 0
    lost: int = 0
    no_face: int = 0


class FaceTracker:
    """Follows one face (``face=N``, largest first) or every face (``face="all"``).

    Parameters
    ----------
    detector
        A :class:`Detector` (e.g. :class:`DlibDetector`).
    face
        Which face to follow: its index among the faces found, largest first, at each full
        search; or ``"all"``.
    anchor_every
        Every this many frames of a track the detector looks again near the face (a crop
        around its box, a small part of a full search) and the box is re-anchored to what
        it draws (0: never).
    cuts
        A :class:`CutDetector`, or None to never look for cuts.
    fps
        The frame rate the box filter assumes.

    The box each frame's points are predicted in is the detector's box of the track's
    anchor frame, kept while the face stays in it (:data:`BOX_SHIFT_IOD`,
    :data:`BOX_ZOOM`) and otherwise carried by the head motion from that frame's points
    to the last frame's points through a live :class:`OneEuro` filter. Deriving the box
    from each frame's raw points instead lets it wander: the predictor's points scale with
    its box, so each frame's jitter (a few percent of the IOD on a small face) becomes the
    next frame's box and adds up. Re-anchoring to the detector bounds what drift remains.

    Call it on each frame in order; it returns the faces of that frame.
    """

    def __init__(
        self,
        detector: Detector,
        *,
        face: int | Literal["all"] = 0,
        anchor_every: int = 8,
        cuts: CutDetector | None = None,
        fps: float = 30.0,
    ) -> None:
        if face != "all" and (not isinstance(face, int) or isinstance(face, bool) or face < 0):
            raise ValueError(f"face must be an index >= 0 or 'all', got {face!r}")
        self.detector = detector
        self.face = face
        self.anchor_every = int(anchor_every)
        self.cuts = CutDetector() if cuts is None else cuts
        self.fps = float(fps)
        self.stats = TrackerStats()
        self._tracks: list[_Track] = []
        self._next_id = 0

    def reset(self) -> None:
        """Drop every track: the next frame is searched."""
        self._tracks = []

    def _new_track(self, points: np.ndarray, box: Box) -> _Track:
        filt = OneEuro(scale=max(interocular_distance(points), 1e-9))
        filtered = filt(points, self.stats.frames / self.fps)
        track = _Track(self._next_id, points, points, box, filt, filtered)
        self._next_id += 1
        return track

    def _box_for(self, track: _Track) -> Box:
        """The box to predict in: the track's box, moved with the face (by the motion from
        the box's own points to the last frame's, through the live filter) only once the
        face has left it; the box's points move with it."""
        box = track.anchor_box
        try:
            motion = fit_similarity(track.anchor_points, track.filtered, weights=FIT_WEIGHTS)
        except UserError:
            return box
        iod = interocular_distance(track.anchor_points)
        centre = _centre(track.anchor_points)
        shift = float(np.hypot(*(motion.apply(centre) - centre)))
        if shift <= BOX_SHIFT_IOD * iod and abs(math.log(motion.s)) <= BOX_ZOOM:
            return box  # the face is still in its box
        middle = np.array([(box[0] + box[2] + 1) / 2, (box[1] + box[3] + 1) / 2])
        cx, cy = motion.apply(middle)
        w = (box[2] - box[0] + 1) * motion.s
        h = (box[3] - box[1] + 1) * motion.s
        moved = (round(cx - w / 2), round(cy - h / 2), round(cx + w / 2 - 1), round(cy + h / 2 - 1))
        track.anchor_box, track.anchor_points = moved, track.filtered
        return moved

    def _search(self, image: np.ndarray) -> list[TrackedFace]:
        self.stats.searches += 1
        found = self.detector.detect(image)
        if self.face != "all":
            index = int(self.face)
            found = found[index : index + 1] if index < len(found) else []
        # a search always starts new tracks: their smoothing and placement start afresh
        tracks = [self._new_track(points, box) for points, box in found]
        pairs = zip(tracks, found, strict=True)
        out = [TrackedFace(t.id, t.points, b, True) for t, (_p, b) in pairs]
        self._tracks = tracks
        return out

    def _lost(self, image: np.ndarray, old: np.ndarray, new: np.ndarray) -> bool:
        h, w = image.shape[:2]
        iod_old, iod_new = interocular_distance(old), interocular_distance(new)
        if iod_new < MIN_IOD_PX or not np.all(np.isfinite(new)):
            return True
        ratio = iod_new / max(iod_old, 1e-9)
        if not (1.0 / LOST_SCALE_JUMP <= ratio <= LOST_SCALE_JUMP):
            return True
        cx, cy = _centre(new)
        if not (0 <= cx < w and 0 <= cy < h):
            return True
        try:
            sim = fit_similarity(old, new, weights=FIT_WEIGHTS)
        except UserError:
            return True
        residual = np.sqrt(np.mean(np.sum((sim.apply(old) - new) ** 2, axis=1)))
        return bool(residual > LOST_RESIDUAL_IOD * iod_new)

    def _near(self, image: np.ndarray, box: Box) -> Box | None:
        """The detector's box overlapping ``box`` in a crop of ``image`` around it. The crop
        is reduced so the face is about :data:`NEAR_FACE_PX` wide and searched without
        upsampling: a small part of a full search's cost."""
        h, w = image.shape[:2]
        bw, bh = box[2] - box[0] + 1, box[3] - box[1] + 1
        x0, y0 = max(0, box[0] - bw // 2), max(0, box[1] - bh // 2)
        x1, y1 = min(w, box[2] + bw // 2 + 1), min(h, box[3] + bh // 2 + 1)
        if x1 - x0 < 8 or y1 - y0 < 8:
            return None
        self.stats.searches += 1
        factor = max(1, bw // NEAR_FACE_PX)
        crop = image[y0:y1, x0:x1]
        if factor > 1:
            crop = _reduce(crop, factor)
        crop = np.ascontiguousarray(crop)
        local = (box[0] - x0, box[1] - y0, box[2] - x0, box[3] - y0)
        best: tuple[float, Box] | None = None
        upsample = 0 if bw // factor >= 80 else 1
        for _p, b in self.detector.detect(crop, upsample=upsample):
            b = (b[0] * factor, b[1] * factor, (b[2] + 1) * factor - 1, (b[3] + 1) * factor - 1)
            overlap = _box_overlap(b, local)
            if overlap > 0.3 and (best is None or overlap > best[0]):
                best = (overlap, b)
        if best is None:
            return None
        b = best[1]
        return (b[0] + x0, b[1] + y0, b[2] + x0, b[3] + y0)

    def _follow(self, image: np.ndarray, track: _Track) -> TrackedFace | None:
        """The track's face in this frame, or None where it is lost."""
        box = self._box_for(track)
        points = self.detector.predict(image, box)
        if self._lost(image, track.points, points):
            return None
        track.age += 1
        if self.anchor_every > 0 and track.age % self.anchor_every == 0:
            found = self._near(image, box)
            if found is not None and _box_overlap(found, box) < REANCHOR_OVERLAP:
                box = found  # the box has drifted off the detector's: take the detector's
                points = self.detector.predict(image, box)
                track.anchor_box, track.anchor_points = box, points
        track.points = points
        track.filtered = track.filter(points, self.stats.frames / self.fps)
        return TrackedFace(track.id, points, box, False)

    def __call__(self, image: np.ndarray) -> list[TrackedFace]:
        """The faces of the next frame (uint8 (H, W, 3|4) or grey (H, W)), tracked from
        the last."""
        self.stats.frames += 1
        cut = self.cuts(image) if self.cuts is not None else False
        if cut and self.stats.frames > 1:
            self.stats.cuts += 1
        if cut or not self._tracks:
            faces = self._search(image)
        else:
            faces = []
            lost = False
            for track in self._tracks:
                face = self._follow(image, track)
                if face is None:
                    lost = True
                    break
                faces.append(face)
            if lost:
                self.stats.lost += 1
                faces = self._search(image)
        if not faces:
            self.stats.no_face += 1
        return faces


def track_ids(frames: Sequence[Sequence[TrackedFace]]) -> list[int]:
    """The ids of the tracks in ``frames`` (each frame's faces), in order of first sight."""
    seen: dict[int, None] = {}
    for faces in frames:
        for f in faces:
            seen.setdefault(f.track, None)
    return list(seen)


def moved_controls(
    controls: Sequence[ControlVector], motion: Similarity
) -> tuple[ControlVector, ...]:
    """``controls`` carried by the head's ``motion``: each point moved, each length (sigma,
    sigma_q, d0) scaled and each direction turned with it."""
    turn = math.degrees(motion.angle)  # positive turns +x toward +y: clockwise on screen
    out = []
    for c in controls:
        x, y = motion.apply(np.array([c.x, c.y]))
        sigma_q = c.sigma_q if c.sigma_q is not None else c.sigma
        out.append(
            ControlVector(
                float(x),
                float(y),
                c.sigma * motion.s,
                c.d0 * motion.s,
                angle=(c.theta - turn) % 360.0,
                sigma_q=sigma_q * motion.s,
            )
        )
    return tuple(out)


def head_motion(reference: np.ndarray, points: np.ndarray) -> Similarity:
    """The similarity carrying the face from ``reference`` to ``points`` ((68, 2) each),
    fitted on the points expressions move little (:data:`~elasticgl.face.frame.FIT_WEIGHTS`)."""
    return fit_similarity(reference, points, weights=FIT_WEIGHTS)
