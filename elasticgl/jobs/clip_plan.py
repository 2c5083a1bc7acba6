"""What each frame of a clip renders: the expression placed once per shot and moved with the
head (``elasticgl video``; :mod:`elasticgl.jobs.clip` runs it).

A *segment* is a run of frames of one tracked face; it ends at a cut, a loss or the face
leaving (a new search starts new tracks). Its landmarks are smoothed forward and backward
(:class:`~elasticgl.face.track.StreamSmoother`, a bounded look-ahead so the clip is decoded
once). On its first frame the expression is placed once, on that frame's raw landmarks, and
its layers are chosen once: the detail, the mouth and the crease layer each of the part
whose strength (over the rest of the clip) times its own is largest, made on that frame
(:mod:`elasticgl.jobs.shot`). Every later frame of the segment shows the same expression
carried by the head's motion (the similarity between the smoothed landmarks of the two
frames, :func:`~elasticgl.face.track.head_motion`), at the strengths of the frame's time:
nothing is chosen again per frame, so nothing flickers. The faces of a frame add up.

Scene vectors (``--controls``) are pixels of the face they were written for
(:attr:`ClipExpression.owner`): they follow that face alone, and after a new search the
face nearest to where it was seen last.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from elasticgl.core.controls import ControlVector, scale_controls
from elasticgl.errors import UserError
from elasticgl.face.track import StreamSmoother, TrackedFace, head_motion, moved_controls
from elasticgl.jobs.shot import (
    FrameDetail,
    FrameLayers,
    FrameMobility,
    ShotCreases,
    ShotDetail,
    ShotMouth,
)

if TYPE_CHECKING:
    from elasticgl.core.mouth import MouthLayer
    from elasticgl.face.creases import CreaseSpec
    from elasticgl.face.detail import DetailSpec
    from elasticgl.face.frame import Similarity

#: Place an expression on a face: its (68, 2) landmarks (the first frame of a segment)
#: -> name -> the vectors at strength 1, in pixels of that frame.
Placer = Callable[[np.ndarray], Mapping[str, Sequence[ControlVector]]]
#: The strength of each named part at a time (seconds from the clip's start).
Weights = Callable[[float], Mapping[str, float]]

#: How far ahead (seconds) the file smoother looks: each frame is planned this long after
#: it is decoded (the frames between are held, decoded, in memory).
LOOKAHEAD_SECONDS = 1.5


@dataclass(frozen=True)
class ClipExpression:
    """What to apply: how to place it on a face, and how strong it is when.

    ``place(points)`` gives the named parts of the expression at strength 1 on a face
    with those landmarks; ``weights(t)`` the strength of each part at time ``t``. A part
    of negative weight is applied turned around (as :mod:`elasticgl.animate` does). Each
    layer callable is called after ``place`` on the same points, once per segment.
    """

    place: Placer
    weights: Weights
    #: name -> the part's detail layer at strength 1 (the parts without one left out);
    #: None: no detail pass
    detail: Callable[[np.ndarray], Mapping[str, DetailSpec]] | None = None
    #: the segment's mobility: (the protect mask's field, fixed in the frame; the face's
    #: fade on that frame, moved with the head), either None; None: nothing protected
    mobility: Callable[[np.ndarray], tuple[np.ndarray | None, np.ndarray | None]] | None = None
    #: name -> the part's mouth layer at strength 1 (its interior made on the shot's first
    #: frame); None: the mouth stays closed
    mouth: Callable[[np.ndarray], Mapping[str, MouthLayer]] | None = None
    #: name -> the part's crease spec; None: no crease layer
    creases: Callable[[np.ndarray], Mapping[str, CreaseSpec]] | None = None
    #: pixel vectors: which of the faces of the first frame with a face (their landmarks)
    #: they were written for; None: every face gets the expression placed on it
    owner: Callable[[Sequence[np.ndarray]], int] | None = None


@dataclass
class FramePlan:
    """One frame's render: its vectors (every face's, moved), its layers, whether a face
    was tracked in it."""

    controls: tuple[ControlVector, ...] = ()
    face: bool = False
    detail: FrameDetail | None = None
    mobility: FrameMobility | None = None
    layers: FrameLayers = field(default_factory=FrameLayers)
    #: the shots' layers whose first frame this is (made on it, whatever its strength)
    starts: tuple[ShotDetail | ShotMouth | ShotCreases, ...] = ()

    @property
    def renders(self) -> bool:
        """Whether anything changes the frame (else it is encoded as it was decoded)."""
        return bool(self.controls) or self.detail is not None


def _turned(c: ControlVector) -> ControlVector:
    return c.replace(angle=(c.theta + 180.0) % 360.0)


def at_weights(
    parts: Mapping[str, Sequence[ControlVector]], weights: Mapping[str, float]
) -> list[ControlVector]:
    """The parts' vectors at their weights (negative: turned around), in one list."""
    out: list[ControlVector] = []
    for name, weight in weights.items():
        w = float(weight)
        if w == 0.0 or name not in parts:
            continue
        vectors = parts[name] if w > 0 else [_turned(c) for c in parts[name]]
        out.extend(scale_controls(vectors, abs(w)))  # intensity: the one place (E6)
    return out


def _choose(strengths: Mapping[str, float], weights: Sequence[Mapping[str, float]]) -> str | None:
    """The part whose peak weight over ``weights`` times its own strength is largest (and
    positive), or None."""
    best: tuple[float, str] | None = None
    for name, strength in strengths.items():
        peak = max((float(w.get(name, 0.0)) for w in weights), default=0.0) * strength
        if peak > 0 and (best is None or peak > best[0]):
            best = (peak, name)
    return None if best is None else best[1]


@dataclass(eq=False)
class _Segment:
    """One tracked face's run of frames while it is planned."""

    track: int
    smoother: StreamSmoother | None
    frames: list[int] = field(default_factory=list)  # pushed, not yet planned
    first: np.ndarray | None = None  # the raw landmarks of its first frame
    start: np.ndarray | None = None  # its first frame's smoothed landmarks
    placed: bool = False
    owned: bool = True
    parts: Mapping[str, Sequence[ControlVector]] = field(default_factory=dict)
    detail: tuple[str, ShotDetail] | None = None
    mouth: tuple[str, ShotMouth] | None = None
    creases: tuple[str, ShotCreases] | None = None
    fixed: np.ndarray | None = None
    fade: np.ndarray | None = None
    count: int = 0  # frames planned


@dataclass
class _Pending:
    time: float
    waiting: int  # faces not yet planned
    plan: FramePlan


class ClipPlanner:
    """Plans the frames of a clip as they are tracked, each ``lookahead`` frames later.

    Call :meth:`push` with each frame's index, time and tracked faces, in order; it returns
    the ``(index, FramePlan)`` pairs that are now final, in order. :meth:`finish` returns
    the rest. ``horizon``: the times (seconds) the clip's frames are expected at, for
    choosing each shot's layers over the rest of the clip (None: the shot's first frame).
    """

    def __init__(
        self,
        expression: ClipExpression,
        *,
        smooth: bool = True,
        lookahead: int = 24,
        horizon: Sequence[float] | None = None,
    ) -> None:
        self.expression = expression
        self.smooth = smooth
        self.lookahead = max(1, int(lookahead))
        self.horizon = np.asarray(horizon if horizon is not None else (), np.float64)
        self._segments: dict[int, _Segment] = {}
        self._pending: dict[int, _Pending] = {}
        self._next = 0  # the next index to hand out
        self._last_time: float | None = None
        self._owner: int | None = None  # the track the scene's vectors follow
        self._owner_points: np.ndarray | None = None
        self._raw: dict[tuple[int, int], np.ndarray] = {}  # (track, index) -> raw points

    def push(
        self, index: int, time: float, faces: Sequence[TrackedFace]
    ) -> list[tuple[int, FramePlan]]:
        """Add frame ``index`` (the next one) with its ``faces``; returns what is final."""
        if self._last_time is not None and time <= self._last_time:
            time = self._last_time + 1e-6  # a repeated timestamp nudged by a microsecond
        self._last_time = time
        self._pending[index] = _Pending(time, len(faces), FramePlan(face=bool(faces)))
        present = {f.track for f in faces}
        for track in [t for t in self._segments if t not in present]:
            self._end(track)
        self._follow_owner(faces)
        for f in faces:
            segment = self._segments.get(f.track)
            if segment is None:
                smoother = StreamSmoother(self.lookahead) if self.smooth else None
                segment = self._segments[f.track] = _Segment(f.track, smoother)
                segment.owned = self.expression.owner is None or f.track == self._owner
            segment.frames.append(index)
            self._raw[(f.track, index)] = np.asarray(f.points, np.float64)
            if segment.smoother is None:
                self._plan(segment, np.asarray(f.points, np.float64))
            else:
                for value in segment.smoother.push(f.points, time):
                    self._plan(segment, value)
        return self._ready()

    def finish(self) -> list[tuple[int, FramePlan]]:
        """The clip has ended: every frame not yet given."""
        for track in list(self._segments):
            self._end(track)
        return self._ready()

    def _follow_owner(self, faces: Sequence[TrackedFace]) -> None:
        """Which track carries pixel vectors: on the first frame with faces, the face the
        expression names; after a new search, the new face nearest to where it was."""
        if self.expression.owner is None or not faces:
            return
        tracks = {f.track: f for f in faces}
        if self._owner is None and self._owner_points is None:
            chosen = faces[int(self.expression.owner([f.points for f in faces]))]
            self._owner = chosen.track
        elif self._owner not in tracks and self._owner_points is not None:
            fresh = [f for f in faces if f.track not in self._segments]
            if fresh:
                last = self._owner_points.mean(axis=0)
                near = min(fresh, key=lambda f: float(np.hypot(*(f.points.mean(axis=0) - last))))
                self._owner = near.track
        if self._owner in tracks:
            self._owner_points = np.asarray(tracks[self._owner].points, np.float64)

    def _end(self, track: int) -> None:
        segment = self._segments.pop(track)
        if segment.smoother is not None:
            for value in segment.smoother.finish():
                self._plan(segment, value)

    def _place(self, segment: _Segment, index: int) -> None:
        """The segment's expression and layers, once, on its first frame's raw points."""
        segment.placed = True
        if not segment.owned:
            return
        ex = self.expression
        raw = self._raw[(segment.track, index)]
        segment.first = raw
        try:
            segment.parts = ex.place(raw)
            details = ex.detail(raw) if ex.detail is not None else {}
            mouths = ex.mouth(raw) if ex.mouth is not None else {}
            creases = ex.creases(raw) if ex.creases is not None else {}
            fixed, fade = ex.mobility(raw) if ex.mobility is not None else (None, None)
        except UserError as exc:
            raise UserError(f"frame {index}: {exc}") from None
        segment.fixed, segment.fade = fixed, fade
        time = self._pending[index].time
        later = self.horizon[self.horizon > time] if len(self.horizon) else ()
        weights = [ex.weights(time)] + [ex.weights(float(t)) for t in later]
        name = _choose({n: s.strength for n, s in details.items()}, weights)
        if name is not None:
            segment.detail = (name, ShotDetail(details[name], index))
        name = _choose({n: 1.0 for n, m in mouths.items() if m.opens}, weights)
        if name is not None:
            segment.mouth = (name, ShotMouth(mouths[name], index))
        name = _choose({n: s.strength for n, s in creases.items() if s.strength > 0}, weights)
        if name is not None:
            segment.creases = (name, ShotCreases(creases[name], index))

    def _plan(self, segment: _Segment, smoothed: np.ndarray) -> None:
        """Plan the segment's next frame with its smoothed landmarks."""
        index = segment.frames.pop(0)
        pending = self._pending[index]
        if not segment.placed:
            self._place(segment, index)
            segment.start = smoothed
            made = (segment.detail, segment.mouth, segment.creases)
            pending.plan.starts += tuple(one[1] for one in made if one is not None)
        self._raw.pop((segment.track, index), None)
        k, segment.count = segment.count, segment.count + 1
        if segment.owned:
            self._add(segment, pending, index, smoothed, k)
        pending.waiting -= 1

    def _add(
        self, segment: _Segment, pending: _Pending, index: int, smoothed: np.ndarray, k: int
    ) -> None:
        plan = pending.plan
        weights = self.expression.weights(pending.time)
        motion: Similarity | None = None
        if k > 0 and segment.start is not None:
            motion = head_motion(segment.start, smoothed)
        controls = at_weights(segment.parts, weights)
        if motion is not None and controls:
            controls = list(moved_controls(controls, motion))
        plan.controls = (*plan.controls, *controls)
        if segment.fixed is not None or segment.fade is not None:
            faces = () if segment.fade is None else ((segment.fade, motion),)
            here = FrameMobility(segment.fixed, faces)
            plan.mobility = here if plan.mobility is None else plan.mobility.joined(here)
        if segment.detail is not None and plan.detail is None:
            name, shot = segment.detail
            w = float(weights.get(name, 0.0))
            if w > 0:
                plan.detail = FrameDetail(shot, motion, shot.spec.strength * w)
        layers = plan.layers
        if segment.mouth is not None and layers.mouth is None:
            name, mouth = segment.mouth
            w = float(weights.get(name, 0.0))
            if w > 0:
                layers = FrameLayers((mouth, motion, w), layers.creases)
        if segment.creases is not None and controls:
            _name, creases = segment.creases
            entry = (creases, motion, creases.spec.strength)
            layers = FrameLayers(layers.mouth, (*layers.creases, entry))
        plan.layers = layers

    def _ready(self) -> list[tuple[int, FramePlan]]:
        out = []
        while self._next in self._pending and self._pending[self._next].waiting <= 0:
            out.append((self._next, self._pending.pop(self._next).plan))
            self._next += 1
        return out


def plan_clip(
    times: Sequence[float],
    faces: Sequence[Sequence[TrackedFace]],
    expression: ClipExpression,
    *,
    smooth: bool = True,
    lookahead: int = 24,
) -> list[FramePlan]:
    """Every frame's plan at once, for frames at ``times`` with their tracked ``faces``."""
    planner = ClipPlanner(expression, smooth=smooth, lookahead=lookahead, horizon=times)
    plans: list[FramePlan] = []
    for index, (t, found) in enumerate(zip(times, faces, strict=True)):
        plans += [p for _i, p in planner.push(index, float(t), found)]
    plans += [p for _i, p in planner.finish()]
    return plans
