"""An expression applied to the faces of a video clip, in one pass (``elasticgl video``).

The clip is decoded once. Four stages run at once on their own threads, with bounded
queues between them (the GL context stays on the calling thread):

1. **decode**: the frames and the audio packets, in file order;
2. **track and plan**: each frame's faces followed by a
   :class:`~elasticgl.face.track.FaceTracker` (a full search on the first frame, after a
   cut and where tracking is lost, the shape predictor in the last box otherwise), then
   planned by a :class:`~elasticgl.jobs.clip_plan.ClipPlanner` once its smoother has seen
   :data:`~elasticgl.jobs.clip_plan.LOOKAHEAD_SECONDS` more (the frames between are held,
   decoded); a shot's layers are made on its first frame here, and each frame's layers
   moved to it (:mod:`elasticgl.jobs.shot`). In a large frame only the box the vectors
   can reach (:func:`render_box`) is converted to RGB, warped and put back into the
   decoded planes; the rest is encoded as it was decoded;
3. **render** (the calling thread): the warp, the detail, the mouth and the creases on the
   GPU;
4. **encode**: the frames back to YUV and encoded, the audio packets copied in file order.

A frame with no face, or with the expression at strength 0, is encoded from its own
decoded picture. The output keeps the input's frame count, size, frame rate and
timestamps, and its audio streams as they are (:class:`~elasticgl.io.clip.ClipWriter`). It
is written to a temporary file renamed when complete: an error or Ctrl-C leaves nothing
behind.
"""

from __future__ import annotations

import contextlib
import collections
import os
import queue
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from elasticgl.core.controls import ControlVector, FieldStep
from elasticgl.core.detail import PreparedDetail
from elasticgl.errors import UserError
from elasticgl.face.track import FaceTracker, TrackerStats
from elasticgl.io.clip import (
    AudioPacket,
    ClipFrame,
    ClipReader,
    ClipWriter,
    yuv420_crop_rgb,
    yuv420_paste_rgb,
)
from elasticgl.io.images import atomic_output
from elasticgl.io.progress import ProgressBar
from elasticgl.jobs.clip_plan import LOOKAHEAD_SECONDS, ClipExpression, ClipPlanner, FramePlan
from elasticgl.jobs.shot import moved_creases, moved_extent, moved_mouth

if TYPE_CHECKING:
    from elasticgl.core.creases import PreparedCreases
    from elasticgl.core.mouth import MouthLayer
    from elasticgl.gpu.renderer import Renderer

#: Items each queue between two stages holds at most (frames in flight: memory is bounded).
QUEUE_SIZE = 4


@dataclass
class ClipReport:
    """What :func:`video_clip` (or :func:`render_clip`) did."""

    frames: int = 0
    rendered: int = 0
    unchanged: int = 0
    no_face: int = 0
    audio_packets: int = 0
    wall: float = 0.0
    stages: dict[str, float] = field(default_factory=dict)
    #: what the tracker did (None: the plan was given)
    tracking: TrackerStats | None = None

    @property
    def fps(self) -> float:
        """Frames per second of the pass, wall clock."""
        return self.frames / self.wall if self.wall > 0 else 0.0


def _estimate_frames(reader: ClipReader) -> int | None:
    info = reader.info
    if info.frames:
        return info.frames
    if info.duration:
        return round(info.duration * float(info.rate))
    return None


class _StopError(Exception):
    """A stage was told to stop (another stage failed or the user interrupted)."""


def _put(q: queue.Queue[Any], item: Any, stop: threading.Event) -> None:
    while True:
        if stop.is_set():
            raise _StopError
        try:
            q.put(item, timeout=0.05)
            return
        except queue.Full:
            continue


def _get(q: queue.Queue[Any], stop: threading.Event) -> Any:
    while True:
        if stop.is_set():
            raise _StopError
        try:
            return q.get(timeout=0.05)
        except queue.Empty:
            continue


_DONE = object()


class _Stage(threading.Thread):
    """A pipeline stage on its own thread; its error is kept for the caller to raise."""

    def __init__(self, name: str, work: Callable[[], None], stop: threading.Event) -> None:
        super().__init__(name=f"elasticgl-{name}", daemon=True)
        self._work = work
        self._stop_event = stop
        self.error: BaseException | None = None
        self.seconds = 0.0

    def run(self) -> None:
        start = time.perf_counter()
        try:
            self._work()
        except _StopError:
            pass
        except BaseException as exc:  # handed to the calling thread
            self.error = exc
            self._stop_event.set()
        finally:
            self.seconds = time.perf_counter() - start


@contextlib.contextmanager
def _running(*stages: _Stage) -> Iterator[None]:
    """Start ``stages``; on leaving, stop them (on an error) and join them; re-raise the
    first stage's error."""
    stop = stages[0]._stop_event
    for s in stages:
        s.start()
    try:
        yield
    except BaseException:
        stop.set()
        for s in stages:
            _join(s)
        raise
    for s in stages:
        _join(s)
    for s in stages:
        if s.error is not None:
            raise s.error


def _join(stage: _Stage) -> None:
    while stage.is_alive():
        try:
            stage.join(timeout=0.1)
        except KeyboardInterrupt:  # a second Ctrl-C: the stage stops at its next item
            stage._stop_event.set()


def _raise_stage_errors(stages: Iterable[_Stage]) -> None:
    for s in stages:
        if s.error is not None:
            raise s.error


# --------------------------------------------------------------------------- the jobs

#: Frames of fewer pixels are rendered whole; in larger ones only the box the vectors can
#: reach (:func:`render_box`) is converted to RGB, warped and put back, the rest of the
#: picture kept as decoded (no colour round trip, a fraction of the GPU's work).
CROP_MIN_PIXELS = 200_000
#: The box reaches this many sigmas (the larger of sigma, sigma_q) from each control point,
#: plus twice its d0: beyond, a vector moves pixels by less than 4e-4 of its d0.
SUPPORT_SIGMAS = 4.0
#: Box corners are multiples of this (even, for 4:2:0 chroma; and a few sizes only, so the
#: GPU's textures are rarely made again).
CROP_ALIGN = 32
#: A box larger than this part of the frame: the frame is rendered whole.
CROP_MAX_FRACTION = 0.6


def render_box(
    controls: Sequence[ControlVector], width: int, height: int
) -> tuple[int, int, int, int] | None:
    """The part ``(x0, y0, x1, y1)`` of a ``width`` x ``height`` frame that ``controls``
    can change, aligned to :data:`CROP_ALIGN`; None: render the whole frame (a small
    frame, or vectors that reach most of it)."""
    if width * height < CROP_MIN_PIXELS or not controls:
        return None
    reach = [SUPPORT_SIGMAS * max(c.sigma, c.sigma_q or c.sigma) + 2 * c.d0 + 2 for c in controls]
    x0 = min(c.x - r for c, r in zip(controls, reach, strict=True))
    y0 = min(c.y - r for c, r in zip(controls, reach, strict=True))
    x1 = max(c.x + r for c, r in zip(controls, reach, strict=True))
    y1 = max(c.y + r for c, r in zip(controls, reach, strict=True))
    a = CROP_ALIGN
    bx0, by0 = max(0, int(x0 // a) * a), max(0, int(y0 // a) * a)
    bx1 = min(width - width % 2, -int(-x1 // a) * a)
    by1 = min(height - height % 2, -int(-y1 // a) * a)
    if bx1 - bx0 < 16 or by1 - by0 < 16:
        return None
    if (bx1 - bx0) * (by1 - by0) > CROP_MAX_FRACTION * width * height:
        return None
    return (bx0, by0, bx1, by1)


def _union(
    box: tuple[int, int, int, int] | None,
    extent: tuple[float, float, float, float] | None,
    width: int,
    height: int,
) -> tuple[int, int, int, int] | None:
    """``box`` grown to hold ``extent`` (aligned), or None where that is most of the frame."""
    if box is None or extent is None:
        return box
    a = CROP_ALIGN
    x0 = max(0, min(box[0], int(extent[0] // a) * a))
    y0 = max(0, min(box[1], int(extent[1] // a) * a))
    x1 = min(width - width % 2, max(box[2], -int(-extent[2] // a) * a))
    y1 = min(height - height % 2, max(box[3], -int(-extent[3] // a) * a))
    if (x1 - x0) * (y1 - y0) > CROP_MAX_FRACTION * width * height:
        return None
    return (x0, y0, x1, y1)


@dataclass
class _Job:
    """One frame's render: the RGB to warp (the frame or its box), its vectors and layers
    in those pixels, and how to put the result back."""

    rgb: np.ndarray
    controls: tuple[ControlVector, ...]
    box: tuple[int, int, int, int] | None = None
    packed: np.ndarray | None = None  # the frame's yuv420p planes, to paste the box into
    full: np.ndarray | None = None  # or its RGB, to paste the box into
    colorspace: int | None = None
    detail: PreparedDetail | None = None
    detail_strength: float = 0.0
    #: the map from the frame's pixels to ``detail``'s (its shot's first frame's; None: same)
    detail_motion: tuple[float, float, float, float, float, float] | None = None
    #: the same for ``creases`` (its shot's map; None: the frame's own)
    creases_motion: tuple[float, float, float, float, float, float] | None = None
    mouth: MouthLayer | None = None
    creases: PreparedCreases | None = None
    mobility: np.ndarray | None = None  # the frame's mobility field there (None: 1)
    out: np.ndarray | None = None

    @property
    def vectors(self) -> int:
        """How many control vectors the render takes (the mouth's sides included)."""
        sides = 0 if self.mouth is None else len(self.mouth.upper) + len(self.mouth.lower)
        return len(self.controls) + sides


def _start_shot(item: ClipFrame, plan: FramePlan) -> None:
    """Make the layers of the shots that start on ``item`` (once each, on its RGB)."""
    if plan.starts:
        full = item.rgb()
        for shot in plan.starts:
            shot.prepare(full)


def _mouth_extent(
    plan: FramePlan,
) -> tuple[MouthLayer | None, tuple[float, float, float, float] | None]:
    """The frame's mouth layer at its strength, in the frame's pixels, and its reach."""
    if plan.layers.mouth is None:
        return None, None
    from elasticgl.core.mouth import support_box

    shot, motion, strength = plan.layers.mouth
    layer = moved_mouth(shot.layer.scaled(strength), None, motion, (0, 0, 0, 0))
    return layer, support_box(layer, margin=2.0)


def _merged_creases(
    entries: Sequence[tuple[Any, Any, float]], region: tuple[int, int, int, int]
) -> tuple[PreparedCreases | None, tuple[float, float, float, float, float, float] | None]:
    """The frame's crease layers over ``region``, and the map from the region's pixels to
    the layer's (None: the same). One face's: its shot's map, moved on the GPU
    (:meth:`~elasticgl.jobs.shot.ShotCreases.on_frame`). Several faces': one map moved on
    the CPU; where faces meet, the stronger weight's region (as
    :meth:`~elasticgl.face.creases.CreaseSpec.prepare` merges them), the first face's
    shading."""
    from elasticgl.core.creases import PreparedCreases

    entries = [e for e in entries if e[0].prepared is not None and e[2] > 0.0]  # 0: none
    if len(entries) == 1:
        shot, motion, strength = entries[0]
        layer, mapping = shot.on_frame(motion, region, strength)
        return layer, mapping
    merged: PreparedCreases | None = None
    for shot, motion, strength in entries:
        one = moved_creases(shot, motion, region, strength)
        if merged is None:
            merged = one
            continue
        base, other = np.array(merged.map), one.map
        take = other[..., 0] > base[..., 0]
        base[take, :6] = other[take, :6]
        base[..., 6:8] = np.maximum(base[..., 6:8], other[..., 6:8])
        merged = PreparedCreases(base, merged.shading)
    return merged, None


def _prepare(crop: bool) -> Callable[[ClipFrame, FramePlan], _Job | None]:
    """A frame's job from its plan: the layers moved to it, the box cut out."""

    def prepare(item: ClipFrame, plan: FramePlan) -> _Job | None:
        _start_shot(item, plan)
        if not plan.renders:
            return None
        controls = plan.controls
        width, height = item.frame.width, item.frame.height
        layer = plan.detail
        extent = None
        if layer is not None:
            if layer.shot.extent is None:
                layer = None
            else:
                extent = moved_extent(layer.shot.extent, layer.motion)
        mouth, reach = _mouth_extent(plan)
        box = None
        if crop and width * height >= CROP_MIN_PIXELS:
            box = render_box(controls, width, height) if controls else None
            if controls and box is not None:
                box = _union(_union(box, extent, width, height), reach, width, height)
            elif not controls and extent is not None:
                box = _union((width, height, 0, 0), extent, width, height)
        region = box if box is not None else (0, 0, width, height)
        job = _Job(np.empty((0, 0, 3), np.uint8), controls, box)
        if layer is not None and layer.shot.prepared is not None and layer.strength > 0:
            job.detail, job.detail_motion = layer.shot.on_frame(layer.motion, region)
            job.detail_strength = layer.strength
        if plan.layers.mouth is not None and mouth is not None:
            shot, motion, strength = plan.layers.mouth
            job.mouth = moved_mouth(shot.layer.scaled(strength), shot.interior, motion, region)
        if plan.layers.creases and controls:
            job.creases, job.creases_motion = _merged_creases(plan.layers.creases, region)
        if plan.mobility is not None and controls:
            job.mobility = plan.mobility.field(region)
        if box is None:
            job.rgb = item.rgb()
            return job
        x0, y0, x1, y1 = box
        job.controls = tuple(c.replace(x=c.x - x0, y=c.y - y0, angle=c.theta) for c in controls)
        packed = item.yuv420() if not item.has_rgb else None
        if packed is not None:
            job.rgb = yuv420_crop_rgb(packed, box, item.colorspace)
            job.packed, job.colorspace = packed, item.colorspace
            return job
        job.full = item.rgb()
        job.rgb = np.ascontiguousarray(job.full[y0:y1, x0:x1])
        return job

    return prepare


def _finish(writer: ClipWriter, item: ClipFrame, job: _Job | None) -> None:
    """Encode ``item`` with ``job``'s rendered pixels in place."""
    if job is None or job.out is None:
        writer.write(item)
    elif job.box is None:
        writer.write(item, job.out)
    elif job.packed is not None:
        yuv420_paste_rgb(job.packed, job.box, job.out, job.colorspace)
        writer.write(item, yuv420=job.packed)
    else:
        assert job.full is not None
        x0, y0, x1, y1 = job.box
        job.full = np.array(job.full)
        job.full[y0:y1, x0:x1] = job.out
        writer.write(item, job.full)


def _render_one(
    renderer: Renderer, job: _Job, iterations: int | None, field_step: FieldStep
) -> np.ndarray:
    frame = renderer.submit(
        job.rgb,
        job.controls,
        detail=job.detail,
        detail_strength=job.detail_strength if job.detail is not None else None,
        iterations=iterations,
        field_step=field_step,
        mouth=job.mouth,
        mobility=job.mobility,
        creases=job.creases,
        detail_motion=job.detail_motion,
        creases_motion=job.creases_motion,
    )
    out = renderer.read(frame)
    return out[..., :3] if out.shape[2] == 4 else out


# --------------------------------------------------------------------------- the pass

#: Plan of a decoded frame: the (index, plan) pairs final now (the frame's own or earlier
#: ones); and, at the end of the clip, the rest.
Planning = tuple[
    Callable[[ClipFrame], list[tuple[int, FramePlan]]], Callable[[], list[tuple[int, FramePlan]]]
]


def _planned(
    items: Iterable[ClipFrame | AudioPacket],
    planning: Planning,
    prepare: Callable[[ClipFrame, FramePlan], _Job | None],
    seconds: dict[str, float],
) -> Iterator[tuple[ClipFrame | AudioPacket, _Job | None, FramePlan | None]]:
    """Each item of ``items`` in file order once its frame is planned, with its job."""
    plan_of, rest = planning
    held: collections.deque[ClipFrame | AudioPacket] = collections.deque()
    clock = time.perf_counter

    def release(ready: list[tuple[int, FramePlan]]) -> Iterator[Any]:
        for index, plan in ready:
            while held:
                item = held.popleft()
                if isinstance(item, AudioPacket):
                    yield item, None, None
                    continue
                assert item.index == index, (item.index, index)
                t0 = clock()
                job = prepare(item, plan)
                seconds["prepare"] = seconds.get("prepare", 0.0) + clock() - t0
                yield item, job, plan
                break

    for item in items:
        held.append(item)
        if isinstance(item, ClipFrame):
            t0 = clock()
            ready = plan_of(item)
            seconds["track"] = seconds.get("track", 0.0) + clock() - t0
            yield from release(ready)
    yield from release(rest())
    while held:  # audio after the last frame
        yield held.popleft(), None, None


def _count(report: ClipReport, plan: FramePlan | None, rendered: bool) -> None:
    report.frames += 1
    if rendered:
        report.rendered += 1
    elif plan is None or not plan.face:
        report.no_face += 1
    else:
        report.unchanged += 1


def _run(
    path: str | os.PathLike[str],
    output: str | os.PathLike[str],
    planning: Callable[[ClipReader], Planning],
    *,
    renderer: Renderer | None,
    crf: int | None,
    lossless: bool,
    iterations: int | None,
    field_step: FieldStep,
    progress: bool | None,
    label: str | None,
    threads: bool,
    crop: bool,
    name: str,
) -> ClipReport:
    output = Path(output)
    report = ClipReport()
    start = time.perf_counter()
    prepare = _prepare(crop)
    with atomic_output(output) as tmp, ClipReader(path) as reader:
        total = _estimate_frames(reader)
        writer = ClipWriter(
            tmp, reader, crf=crf, lossless=lossless, extension=output.suffix, name=output
        )
        bar = ProgressBar(total, label=label or output.name, unit="frames", enabled=progress)
        steps = (planning(reader), prepare, renderer, iterations, field_step, name)
        try:
            with bar:
                (_threaded if threads else _serial)(reader, writer, steps, report, bar)
            writer.close()
        except BaseException:
            writer.abort()
            raise
        report.audio_packets = writer.audio_packets
    report.wall = time.perf_counter() - start
    return report


def _render_job(renderer: Renderer | None, job: _Job, steps: tuple[Any, ...]) -> None:
    assert renderer is not None
    iterations, field_step, name = steps[3:]
    if job.vectors > renderer.capacity:
        raise UserError(
            f"{name}: {job.vectors} control vectors in one frame do not fit this GPU "
            f"({renderer.capacity} at most)"
        )
    job.out = _render_one(renderer, job, iterations, field_step)


def _serial(
    reader: ClipReader,
    writer: ClipWriter,
    steps: tuple[Any, ...],
    report: ClipReport,
    bar: ProgressBar,
) -> None:
    planning, prepare, renderer = steps[:3]
    clock = time.perf_counter
    seconds: dict[str, float] = {"render": 0.0, "encode": 0.0}
    for thing, job, plan in _planned(reader, planning, prepare, seconds):
        if isinstance(thing, AudioPacket):
            writer.copy(thing)
            continue
        t0 = clock()
        if job is not None:
            _render_job(renderer, job, steps)
        t1 = clock()
        _finish(writer, thing, job)
        seconds["render"] += t1 - t0
        seconds["encode"] += clock() - t1
        _count(report, plan, job is not None)
        bar.update()
    report.stages = seconds


def _threaded(
    reader: ClipReader,
    writer: ClipWriter,
    steps: tuple[Any, ...],
    report: ClipReport,
    bar: ProgressBar,
) -> None:
    planning, prepare, renderer = steps[:3]
    stop = threading.Event()
    decoded: queue.Queue[Any] = queue.Queue(QUEUE_SIZE)
    planned: queue.Queue[Any] = queue.Queue(QUEUE_SIZE)
    rendered: queue.Queue[Any] = queue.Queue(QUEUE_SIZE)
    seconds: dict[str, float] = {}

    def decode() -> None:
        for item in reader:
            _put(decoded, item, stop)
        _put(decoded, _DONE, stop)

    def items() -> Iterator[Any]:
        while (item := _get(decoded, stop)) is not _DONE:
            yield item

    def plan() -> None:
        for entry in _planned(items(), planning, prepare, seconds):
            _put(planned, entry, stop)
        _put(planned, _DONE, stop)

    def encode() -> None:
        while (item := _get(rendered, stop)) is not _DONE:
            thing, job = item
            if isinstance(thing, AudioPacket):
                writer.copy(thing)
            else:
                _finish(writer, thing, job)

    stages = [
        _Stage(n, w, stop) for n, w in (("decode", decode), ("plan", plan), ("encode", encode))
    ]
    render_seconds = 0.0
    with _running(*stages):
        while True:
            try:
                item = _get(planned, stop)
            except _StopError:
                break
            if item is _DONE:
                with contextlib.suppress(_StopError):  # the failed stage's error is raised
                    _put(rendered, _DONE, stop)
                break
            thing, job, frame_plan = item
            if job is not None:
                t0 = time.perf_counter()
                _render_job(renderer, job, steps)
                render_seconds += time.perf_counter() - t0
            try:
                _put(rendered, (thing, job), stop)
            except _StopError:
                break
            if isinstance(thing, ClipFrame):
                _count(report, frame_plan, job is not None)
                bar.update()
    _raise_stage_errors(stages)
    report.stages = {
        "decode": stages[0].seconds,
        "track": seconds.get("track", 0.0),
        "prepare": seconds.get("prepare", 0.0),
        "render": render_seconds,
        "encode": stages[2].seconds,
    }


def video_clip(
    path: str | os.PathLike[str],
    output: str | os.PathLike[str],
    expression: ClipExpression,
    tracker: FaceTracker,
    *,
    renderer: Renderer,
    smooth: bool = True,
    crf: int | None = None,
    lossless: bool = False,
    iterations: int | None = None,
    field_step: FieldStep = "auto",
    progress: bool | None = None,
    label: str | None = None,
    threads: bool = True,
    crop: bool = True,
) -> ClipReport:
    """Apply ``expression`` to the faces ``tracker`` follows through ``path``, into
    ``output`` (atomically), decoding the clip once.

    ``smooth=False`` places the vectors on each frame's raw landmarks. ``threads=False``
    runs the stages one after another on this thread (for measuring what the overlap
    gains); ``crop=False`` renders every frame whole (see :data:`CROP_MIN_PIXELS`).
    Returns a :class:`ClipReport` (its ``tracking``: what the tracker did).
    """

    def planning(reader: ClipReader) -> Planning:
        info = reader.info
        rate = float(info.rate) if info.rate else 25.0
        total = _estimate_frames(reader) or 0
        planner = ClipPlanner(
            expression,
            smooth=smooth,
            lookahead=max(1, round(LOOKAHEAD_SECONDS * rate)),
            horizon=[k / rate for k in range(total)],
        )

        def plan_of(item: ClipFrame) -> list[tuple[int, FramePlan]]:
            faces = tracker(item.rgb())
            if item.frame.width * item.frame.height >= CROP_MIN_PIXELS:
                item.forget_rgb()  # held until planned: the box is converted again
            return planner.push(item.index, item.time, faces)

        return plan_of, planner.finish

    report = _run(
        path,
        output,
        planning,
        renderer=renderer,
        crf=crf,
        lossless=lossless,
        iterations=iterations,
        field_step=field_step,
        progress=progress,
        label=label,
        threads=threads,
        crop=crop,
        name=str(path),
    )
    report.tracking = tracker.stats
    return report


def render_clip(
    path: str | os.PathLike[str],
    output: str | os.PathLike[str],
    plan: Sequence[FramePlan | tuple[ControlVector, ...] | None],
    *,
    renderer: Renderer | None,
    crf: int | None = None,
    lossless: bool = False,
    iterations: int | None = None,
    field_step: FieldStep = "auto",
    progress: bool | None = None,
    label: str | None = None,
    threads: bool = True,
    crop: bool = True,
) -> ClipReport:
    """Render a given ``plan`` over the frames of ``path`` into ``output``, atomically:
    ``plan[k]`` is frame ``k``'s :class:`~elasticgl.jobs.clip_plan.FramePlan` or its
    vectors (None or empty: the frame passes unchanged). Options as :func:`video_clip`."""
    plans = [
        p if isinstance(p, FramePlan) else FramePlan(tuple(p or ()), face=p is not None)
        for p in plan
    ]

    def planning(_reader: ClipReader) -> Planning:
        def plan_of(item: ClipFrame) -> list[tuple[int, FramePlan]]:
            return [(item.index, plans[item.index] if item.index < len(plans) else FramePlan())]

        return plan_of, list

    return _run(
        path,
        output,
        planning,
        renderer=renderer,
        crf=crf,
        lossless=lossless,
        iterations=iterations,
        field_step=field_step,
        progress=progress,
        label=label,
        threads=threads,
        crop=crop,
        name=str(path),
    )
