"""Live video in the preview: a camera, or a clip played as if it were one, with the
expression following the face (GL-free: the window draws what this hands it).

:class:`ClipSource` plays a file in real time, looping, dropping frames when the viewer falls
behind, as a camera does; :class:`CameraSource` reads a V4L2 camera through PyAV (Linux:
``/dev/videoN``). :class:`LiveFace` follows the face of each frame with a
:class:`~elasticgl.face.track.FaceTracker`, smooths its landmarks with the causal
:class:`~elasticgl.face.track.OneEuro` filter, and carries the editor's vectors (placed on
the first frame with a face, the *reference*) to each frame by the head motion, so the
controls and sliders act as they do on a photo. :class:`LiveLayers` carries the detail,
mouth and crease layers the same way (made once per track by :mod:`elasticgl.jobs.shot`,
as ``elasticgl video`` makes them once per shot). :class:`RateMeter` measures the frame
rate shown.
"""

from __future__ import annotations

import os
import time
from collections import deque
from collections.abc import Callable, Sequence
from pathlib import Path
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from elasticgl.core.controls import ControlVector
from elasticgl.errors import UserError
from elasticgl.face.frame import interocular_distance
from elasticgl.face.track import FaceTracker, OneEuro, head_motion, moved_controls

if TYPE_CHECKING:
    from elasticgl.core.creases import PreparedCreases
    from elasticgl.core.detail import PreparedDetail
    from elasticgl.core.mouth import MouthLayer
    from elasticgl.face.frame import Similarity
    from elasticgl.jobs.shot import ShotCreases, ShotDetail, ShotMouth


class FrameSource(Protocol):
    """Where live frames come from."""

    size: tuple[int, int]  # (width, height)

    def read(self) -> np.ndarray | None:
        """The newest frame (uint8 RGB (H, W, 3)) if there is one since the last call."""
        ...

    def close(self) -> None: ...


class ClipSource:
    """A clip played as if it were a camera: in real time (by ``clock``), looping.

    :meth:`read` returns the frame due now, or None when that frame was returned already;
    frames a slow viewer could not take are skipped, as a camera's are. ``max_size``
    scales frames down (keeping the aspect) so that their longer side is at most that.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        loop: bool = True,
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        from elasticgl.io.clip import ClipReader

        self.path = Path(path)
        self._reader_type = ClipReader
        self.loop = loop
        self._clock = clock
        self._offset = 0.0  # seconds added to the clip's times (one period per loop)
        self._last_time = 0.0
        self._open()
        first = self._next()
        if first is None:
            raise UserError(f"{self.path}: has no video frames")
        self._pending: tuple[float, Any] | None = first
        self.size = (int(first[1].frame.width), int(first[1].frame.height))
        self.fps = float(self._reader.info.rate)
        self._start = clock()
        self._shown = -1.0
        self.ended = False
        self.frames_read = 0

    def _open(self) -> None:
        self._reader = self._reader_type(self.path, audio=False)
        self._frames = self._reader.frames()

    def _next(self) -> tuple[float, Any] | None:
        """(time, the decoded frame): converted to RGB only if it is shown."""
        item = next(self._frames, None)
        if item is None:
            return None
        self._last_time = item.time
        return (self._offset + item.time, item)

    def read(self) -> np.ndarray | None:
        """The frame due at the current time, or None (nothing new, or the clip ended)."""
        now = self._clock() - self._start
        frame: Any = None  # a ClipFrame
        t_frame = None
        while self._pending is not None and self._pending[0] <= now:
            t_frame, frame = self._pending
            self._pending = self._next()
            if self._pending is None and self.loop:
                self._offset += self._last_time + 1.0 / self.fps
                self._reader.close()
                self._open()
                self._pending = self._next()
        if self._pending is None and frame is None:
            self.ended = True
        if frame is None or t_frame == self._shown:
            return None
        self._shown = t_frame if t_frame is not None else self._shown
        self.frames_read += 1
        return frame.rgb()

    def close(self) -> None:
        self._reader.close()


class CameraSource:
    """A camera (``/dev/videoN`` through PyAV's V4L2 input). Raises a one-line UserError
    when the device does not exist or does not open."""

    def __init__(self, index: int = 0, *, size: tuple[int, int] | None = (640, 480)) -> None:
        from elasticgl.io.clip import _import_av

        device = f"/dev/video{int(index)}"
        if not os.path.exists(device):
            raise UserError(f"--camera {index}: no camera ({device} does not exist)")
        av = _import_av()
        options = {} if size is None else {"video_size": f"{size[0]}x{size[1]}"}
        try:
            self._container = av.open(device, format="v4l2", options=options)
        except (av.error.FFmpegError, OSError, ValueError) as exc:
            text = " ".join(str(exc).split())[:120]
            raise UserError(
                f"--camera {index}: {device} does not open as a camera ({text})"
            ) from None
        stream = self._container.streams.video[0]
        self.size = (int(stream.codec_context.width), int(stream.codec_context.height))
        self._frames = self._container.decode(video=0)

    def read(self) -> np.ndarray | None:
        frame = next(self._frames, None)
        return None if frame is None else np.ascontiguousarray(frame.to_ndarray(format="rgb24"))

    def close(self) -> None:
        self._container.close()


class RateMeter:
    """Frames per second over the last ``window`` seconds of :meth:`tick` calls."""

    def __init__(self, window: float = 2.0, clock: Callable[[], float] = time.perf_counter):
        self.window = float(window)
        self._clock = clock
        self._ticks: deque[float] = deque()
        self.count = 0

    def tick(self) -> None:
        now = self._clock()
        self._ticks.append(now)
        self.count += 1
        while self._ticks and now - self._ticks[0] > self.window:
            self._ticks.popleft()

    @property
    def fps(self) -> float:
        if len(self._ticks) < 2:
            return 0.0
        span = self._ticks[-1] - self._ticks[0]
        return (len(self._ticks) - 1) / span if span > 0 else 0.0


class LiveFace:
    """Follows the face of live frames and carries the editor's vectors with it.

    The first frame with a face is the *reference*: its landmarks are what a preset is
    placed on and what the editor's vectors are in (the photo of the editor). Each later
    frame's landmarks pass the causal One Euro filter (:class:`OneEuro`, reset at each new
    track), and :meth:`controls` moves vectors of the reference to the frame by the head
    motion from the reference's (filtered) landmarks to the frame's.
    """

    def __init__(self, tracker: FaceTracker, *, fps: float = 30.0) -> None:
        self.tracker = tracker
        self.fps = float(fps)
        self.reference: np.ndarray | None = None  # raw landmarks of the reference frame
        self.reference_frame: np.ndarray | None = None
        self._ref_filtered: np.ndarray | None = None
        self._filter: OneEuro | None = None
        self._track: int | None = None
        self.points: np.ndarray | None = None  # the last frame's filtered landmarks
        self.frames = 0
        self.no_face = 0
        #: the tracks followed so far (1: the reference's); a new one starts at the first
        #: frame with a face, after a cut or a loss (the tracker searched again)
        self.shot = 0
        self.shot_start = 0  # the frame count of the shot's first frame
        self.shot_points: np.ndarray | None = None  # that frame's raw landmarks
        self.shot_frame: np.ndarray | None = None  # and the frame
        self.reference_index = 0  # the frame count of the reference

    def update(self, frame: np.ndarray, t: float | None = None) -> bool:
        """Track ``frame`` (uint8 RGB); True when a face is in it."""
        self.frames += 1
        t = self.frames / self.fps if t is None else float(t)
        faces = self.tracker(frame)
        if not faces:
            self.no_face += 1
            self.points = None
            return False
        face = faces[0]
        if face.track != self._track or self._filter is None:
            self._track = face.track
            self._filter = OneEuro(scale=max(interocular_distance(face.points), 1e-9))
            self.shot += 1
            self.shot_start = self.frames
            self.shot_points = np.asarray(face.points, np.float64)
            self.shot_frame = frame
        filtered = self._filter(face.points, t)
        if self.reference is None:
            self.reference = face.points
            self.reference_frame = frame
            self._ref_filtered = face.points
            self.reference_index = self.frames
        self.points = filtered
        return True

    def motion(self) -> Similarity | None:
        """The head motion from the reference to the last frame (None: the reference frame
        itself, or no face)."""
        if self.points is None or self._ref_filtered is None:
            return None
        if self.frames == self.reference_index:
            return None
        return head_motion(self._ref_filtered, self.points)

    def shot_motion(self) -> Similarity | None:
        """The head motion from the shot's first frame to the last frame (None: that
        frame itself, or no face)."""
        if self.points is None or self.shot_points is None or self.frames == self.shot_start:
            return None
        return head_motion(self.shot_points, self.points)

    def controls(self, controls: Sequence[ControlVector]) -> tuple[ControlVector, ...] | None:
        """``controls`` (of the reference frame) moved to the last frame; None: no face."""
        if self.points is None or self._ref_filtered is None:
            return None
        motion = self.motion()
        return tuple(controls) if motion is None else moved_controls(controls, motion)

    def mobility(
        self, parts: tuple[np.ndarray | None, np.ndarray | None], shape: tuple[int, int]
    ) -> np.ndarray | None:
        """The reference's mobility on the last frame (docs/method.md 4.12): ``parts`` = (the
        protect mask's field, fixed in the frame; the face's fade, moved with the head as
        the vectors are), as ``elasticgl video`` carries them; None: nothing protected."""
        fixed, face = parts
        if (fixed is None and face is None) or self.points is None or self._ref_filtered is None:
            return None
        from elasticgl.jobs.shot import FrameMobility

        motion = self.motion()
        field = FrameMobility(fixed, () if face is None else ((face, motion),))
        return field.field((0, 0, int(shape[1]), int(shape[0])))


#: An affine map of pixels (a, b, c, d, e, f): (x, y) -> (a x + b y + c, d x + e y + f).
Affine = tuple[float, float, float, float, float, float]


@dataclass(frozen=True)
class FrameLayers:
    """The layers of one live frame, as the pipeline's ``render_frame`` takes them (None:
    that layer left out): the mouth in the frame's pixels; the detail and the crease map
    each of the frame its layer was made on, with the affine map ``(a, b, c, d, e, f)``
    from the frame's pixels to its (``detail_motion``, ``creases_motion``; None: the same
    pixels), so the GPU moves them."""

    detail: PreparedDetail | None = None
    detail_strength: float = 0.0
    mouth: MouthLayer | None = None
    creases: PreparedCreases | None = None
    detail_motion: Affine | None = None
    creases_motion: Affine | None = None


#: A moved layer is kept (the same arrays, and for the detail and the crease map the same
#: map the GPU samples them through) while the head has carried its landmarks less than
#: this many pixels from where the layer was last moved to
#: (a still head's filtered dlib landmarks on a noisy 640x480 frame wander by 0.4 px from
#: frame to frame, median, 0.7 at the 90th percentile: bench/video.py --live --live-still).
HOLD_PX = 1.0


def _shift(a: Similarity | None, b: Similarity | None, points: np.ndarray) -> float:
    """The largest distance (pixels) between ``points`` moved by ``a`` and by ``b`` (None:
    not moved)."""
    pa = points if a is None else a.apply(points)
    pb = points if b is None else b.apply(points)
    return float(np.sqrt(np.max(np.sum((pa - pb) ** 2, axis=1))))


class LiveLayers:
    """The detail, mouth and crease layers of live frames, as ``elasticgl video`` carries
    them (:mod:`elasticgl.jobs.shot`): each made once and moved with the head to every
    later frame (bilinear), so nothing is prepared per frame. The detail and the crease
    map are moved on the GPU (:meth:`ShotDetail.on_frame
    <elasticgl.jobs.shot.ShotDetail.on_frame>`, :meth:`ShotCreases.on_frame
    <elasticgl.jobs.shot.ShotCreases.on_frame>`): each is uploaded once (the detail's
    pyramids built once) and sampled through the head's motion, so nothing of theirs is
    resampled or uploaded per frame; the mouth's interior is moved on the CPU.

    The layers the editor shows are those of the reference (the first frame with a face).
    The mouth's interior and the crease map are made on the first frame of each track (the
    reference's, then again after a cut or a loss, when the tracker searched again), from
    that frame's pixels and the layers' geometry carried there by the head motion, and
    moved from it; the detail layer (the preset photo's bands) is made once, on the
    reference, and moved from it. The vectors, the mouth's seam and sides, the mobility
    and the detail all move by the motion from the reference, as :meth:`LiveFace.controls`
    moves the editor's vectors. A layer is made again when the editor's layer changes (a
    new preset, another ``creases`` table), not when its strength does (the sliders).

    A moved detail, crease map or mouth interior is kept while the head carries the face's
    landmarks less than :data:`HOLD_PX` from where it was moved to (a still head: the
    layers stand still, and the mouth's interior is not resampled or uploaded again); the
    vectors and the mouth's seam move every frame.
    """

    def __init__(self, face: LiveFace) -> None:
        self.face = face
        self._detail: tuple[Any, ShotDetail] | None = None  # (the spec asked, its shot)
        self._mouth: tuple[tuple[int, int], ShotMouth, np.ndarray] | None = None
        self._creases: tuple[tuple[Any, ...], ShotCreases, np.ndarray] | None = None
        self.made = {"detail": 0, "mouth": 0, "creases": 0}  # layers made so far
        self.notes: list[str] = []  # one line per layer changed to be moved (the window's)
        #: per layer: (what it is of, the motion it was moved by, the moved layer)
        self._held: dict[str, tuple[Any, Similarity | None, Any]] = {}
        self.moves = {"detail": 0, "mouth": 0, "creases": 0}  # layers moved so far

    def _kept(
        self, name: str, key: Any, motion: Similarity | None, points: np.ndarray, make: Any
    ) -> Any:
        """The layer ``name`` of ``key`` moved by ``motion``: the one held if it was moved
        by a motion within :data:`HOLD_PX` of it (over ``points``), else ``make(motion)``."""
        held = self._held.get(name)
        if held is not None and held[0] == key and _shift(held[1], motion, points) < HOLD_PX:
            return held[2]
        moved = make(motion)
        self._held[name] = (key, motion, moved)
        self.moves[name] += 1
        return moved

    def frame(
        self,
        *,
        detail: Any = None,
        detail_strength: float = 1.0,
        mouth: MouthLayer | None = None,
        creases: Any = None,
    ) -> FrameLayers:
        """The layers of the last frame :meth:`LiveFace.update` followed.

        ``detail``: the editor's :class:`~elasticgl.face.detail.DetailSpec` (None: off) at
        ``detail_strength``; ``mouth``: its mouth layer at the strength shown (None:
        closed); ``creases``: its :class:`~elasticgl.face.creases.CreaseSpec` (None: off).
        All of them of the reference frame.
        """
        face = self.face
        shape = None if face.shot_frame is None else face.shot_frame.shape[:2]
        if face.points is None or face.reference_frame is None or shape is None:
            return FrameLayers()
        box = (0, 0, int(shape[1]), int(shape[0]))
        motion = face.motion()
        prepared, detail_map = (
            (None, None) if detail is None else self._moved_detail(detail, motion, box)
        )
        opened = None if mouth is None else self._moved_mouth(mouth, motion, box)
        folds, folds_map = (None, None) if creases is None else self._moved_creases(creases, box)
        return FrameLayers(prepared, float(detail_strength), opened, folds, detail_map, folds_map)

    def _moved_detail(
        self, spec: Any, motion: Similarity | None, box: tuple[int, int, int, int]
    ) -> tuple[PreparedDetail | None, Affine | None]:
        """The detail of ``spec`` (made once, on the reference) and the map from the
        frame's pixels to the reference's (None: the same): moved on the GPU."""
        from elasticgl.jobs.shot import ShotDetail

        if self._detail is None or self._detail[0] is not spec:
            asked = spec
            if getattr(spec, "transfer", "bands") != "bands":
                import dataclasses  # a ratio layer is not moved with the head: bands

                self.notes.append("live frames: the detail layer is carried as bands")
                spec = dataclasses.replace(spec, transfer="bands")
            shot = ShotDetail(spec, self.face.reference_index)
            assert self.face.reference_frame is not None
            try:
                shot.prepare(self.face.reference_frame)
            except UserError as exc:  # the photo is unreadable: the warp alone, once said
                self.notes.append(f"detail off: {exc}")
            self._detail = (asked, shot)
            self.made["detail"] += 1
        shot = self._detail[1]
        prepared = shot.prepared
        if prepared is None or shot.extent is None:
            return None, None

        def make(m: Similarity | None) -> tuple[PreparedDetail, Affine | None]:
            return shot.on_frame(m, box)  # the shot's one layer: uploaded once

        assert self.face.reference is not None
        key = (id(shot), box)
        moved: tuple[PreparedDetail, Affine | None] = self._kept(
            "detail", key, motion, self.face.reference, make
        )
        return moved

    def _moved_mouth(
        self, layer: MouthLayer, motion: Similarity | None, box: tuple[int, int, int, int]
    ) -> MouthLayer | None:
        from elasticgl.jobs.shot import ShotMouth, moved_interior, moved_mouth

        if not layer.opens:
            return None
        face = self.face
        key = (face.shot, id(layer.source))
        if self._mouth is None or self._mouth[0] != key:
            assert face.shot_frame is not None and face.shot_points is not None
            to_shot = self._to_shot()
            here = layer if to_shot is None else _with_source(layer, to_shot)
            shot = ShotMouth(here, face.shot_start)
            shot.prepare(face.shot_frame)
            self._mouth = (key, shot, face.shot_points)
            self.made["mouth"] += 1
        key, shot, points = self._mouth
        moved = moved_mouth(layer, None, motion, box)
        interior = shot.interior
        if interior is not None:
            made = interior

            def make(m: Similarity | None) -> Any:
                return made if m is None else moved_interior(made, m)

            interior = self._kept("mouth", key, self.face.shot_motion(), points, make)
        return moved.with_interior(interior)

    def _moved_creases(
        self, spec: Any, box: tuple[int, int, int, int]
    ) -> tuple[PreparedCreases, Affine | None]:
        """The crease layer of ``spec`` (its map made on the track's first frame) at its
        strength, and the map from the frame's pixels to the map's (None: the frame's
        own): moved on the GPU after the track's first frame."""
        from elasticgl.jobs.shot import ShotCreases

        face = self.face
        key = (face.shot, spec.vectors)
        if self._creases is None or self._creases[0] != key:
            assert face.shot_frame is not None and face.shot_points is not None
            to_shot = self._to_shot()
            if to_shot is not None:  # the face and its vectors where this track began
                import dataclasses

                vectors = tuple((moved_controls((c,), to_shot)[0], s) for c, s in spec.vectors)
                spec = dataclasses.replace(spec, faces=(face.shot_points,), vectors=vectors)
            shot = ShotCreases(spec, face.shot_start)
            shot.prepare(face.shot_frame)
            self._creases = (key, shot, face.shot_points)
            self.made["creases"] += 1
        key, shot, points = self._creases
        strength = float(spec.strength)

        def make(m: Similarity | None) -> tuple[PreparedCreases, Affine | None]:
            return shot.on_frame(m, box, strength)  # the shot's one map: uploaded once

        result: tuple[PreparedCreases, Affine | None] = self._kept(
            "creases", (key, strength, box), face.shot_motion(), points, make
        )
        return result

    def _to_shot(self) -> Similarity | None:
        """The motion from the reference to the shot's first frame (None: the same)."""
        face = self.face
        if face.shot_start == face.reference_index or face.reference is None:
            return None
        assert face.shot_points is not None
        return head_motion(face.reference, face.shot_points)


def _with_source(layer: MouthLayer, motion: Similarity) -> MouthLayer:
    """``layer`` of the reference carried to another frame by ``motion``, with an interior
    source for that frame (a :class:`~elasticgl.face.mouth.MouthSpec` with its landmarks and
    seam moved; another source as it is)."""
    import dataclasses

    from elasticgl.core.mouth import MouthLayer
    from elasticgl.face.mouth import MouthSpec
    from elasticgl.jobs.shot import moved_mouth

    moved = moved_mouth(layer, None, motion, (0, 0, 0, 0))
    source = layer.source
    if isinstance(source, MouthSpec):
        seam = moved_mouth(MouthLayer(source.seam), None, motion, (0, 0, 0, 0)).seam
        source = dataclasses.replace(source, points=motion.apply(source.points), seam=seam)
    return dataclasses.replace(moved, source=source)


def open_source(camera: int | None, clip: str | os.PathLike[str] | None) -> Any:
    """The :class:`FrameSource` ``--camera N`` or ``--source CLIP`` asks for."""
    if clip is not None:
        return ClipSource(clip)
    return CameraSource(0 if camera is None else camera)


class LiveFeed:
    """What the preview's app needs for live video: the source, the face following, the
    frame-rate meter and an optional recording of the rendered frames.

    ``record``: a video file (``.mp4``, ...) the rendered frames are written to at the
    source's frame rate R, timed by when each shown frame was captured: a frame captured
    ``t`` seconds after the first recorded one is the recording's frame ``round(t R)``,
    and stays on until the next one's (a slow viewer's frames are held; a frame captured
    within a slot already filled starts at the next), so the recording plays at the speed
    it was seen (closed by :meth:`close`, atomically).
    """

    def __init__(
        self,
        source: Any,
        face: LiveFace,
        *,
        record: str | os.PathLike[str] | None = None,
        clock: Callable[[], float] = time.perf_counter,
        first: np.ndarray | None = None,
    ) -> None:
        self.source = source
        self.face = face
        #: the layers carried to each frame (:class:`LiveLayers`)
        self.layers = LiveLayers(face)
        #: a frame :meth:`LiveFace.update` followed already, shown first (the reference)
        self._first_frame = first
        self.meter = RateMeter(clock=clock)
        self.frame: np.ndarray | None = None  # the frame shown
        self.captured: float | None = None  # when it was taken from the source (clock)
        self.shown = 0
        self._clock = clock
        self._writer: Any = None
        self._rate = float(getattr(source, "fps", 30.0))
        self._first: float | None = None  # the first recorded frame's capture time
        #: frames written to the recording (a shown frame may be written several times)
        self.recorded = 0
        self._held: np.ndarray | None = None  # the frame on screen, to hold until the next
        self.record_path = None if record is None else Path(record)
        if record is not None:
            from elasticgl.io.video import open_video

            self._writer = open_video(record, fps=self._rate)

    def poll(self) -> bool:
        """Take the source's next frame if there is one and follow its face; True if so."""
        if self._first_frame is not None:  # followed already: shown as it is
            frame, self._first_frame = self._first_frame, None
        else:
            frame = self.source.read()
            if frame is None:
                return False
            self.face.update(frame)
        self.captured = self._clock()
        self.frame = frame
        return True

    def controls(self, controls: Sequence[ControlVector]) -> tuple[ControlVector, ...]:
        """The editor's ``controls`` on the frame shown (none where it has no face)."""
        moved = self.face.controls(controls)
        return () if moved is None else moved

    def mobility(self, parts: tuple[np.ndarray | None, np.ndarray | None]) -> np.ndarray | None:
        """The editor's mobility ``parts`` on the frame shown (:meth:`LiveFace.mobility`)."""
        if self.frame is None:
            return None
        return self.face.mobility(parts, self.frame.shape[:2])

    @property
    def recording(self) -> bool:
        """Whether the rendered frames are being written to a file."""
        return self._writer is not None

    def shown_frame(self, rendered: np.ndarray) -> None:
        """A frame was rendered and shown: count it, record it."""
        self.shown += 1
        self.meter.tick()
        if self._writer is None:
            return
        taken = self._clock() if self.captured is None else self.captured
        if self._first is None:
            self._first = taken
        slot = round((taken - self._first) * self._rate)  # its frame of the recording
        picture = np.array(rendered[..., :3])
        if slot < self.recorded:  # its slot is filled: it is on screen from the next one
            self._held = picture
            return
        while self.recorded < slot and self._held is not None:  # the last frame stays on
            self._writer.write(self._held)
            self.recorded += 1
        self._writer.write(picture)
        self.recorded = slot + 1
        self._held = picture

    def summary(self) -> str:
        """One line: frames shown, their rate, frames without a face."""
        return (
            f"live: {self.shown} frames shown, {self.meter.fps:.1f} fps over the last "
            f"{self.meter.window:g} s, {self.face.no_face} without a face"
        )

    def close(self) -> Path | None:
        """Finish the recording (if any) and close the source; returns the recording."""
        try:
            if self._writer is not None:
                self._writer.close()
                self._writer = None
                return self.record_path
            return None
        finally:
            self.source.close()
