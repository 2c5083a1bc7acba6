"""Expression animation: the frames of a timeline, and a video of them (docs/method.md E6).

    from elasticgl.animate import frames, render_animation
    from elasticgl.io.timeline import Timeline

    timeline = Timeline.from_presets(["happy"], duration=2.0, loop="ping-pong")
    render_animation(image, timeline, "happy.mp4", fps=24, landmarks=points)

    for frame in frames(image, timeline, fps=24, landmarks=points):
        ...                                   # uint8 (H, W, C), one at a time

Each preset of the timeline is placed once, at intensity 1, on the face's landmarks. For a
frame at time ``t`` every preset's vectors get ``d0`` times its weight
``Timeline.weights(t)`` and the frame renders their union: displacement is a sum, so the
union is the blend (:func:`elasticgl.face.presets.combine`). The detail pass takes one photo,
that of the preset with the largest ``weight * strength``, at ``strength * weight``.
A negative weight (a key with ``intensity < 0``) turns that preset's vectors around.

Streaming: frames are rendered, read back and handed on one at a time; nothing keeps a
frame after it is yielded, so memory does not grow with the number of frames.

Overlapping the readback with rendering was measured (``bench/animate.py``) and is not
done: on llvmpipe the readback is 1-2 % of a frame; ``glReadPixels`` into a pixel buffer
object waits for the render just as a plain readback does; and rendering frame ``i + 1``
(flushed with ``glFlush``) while frame ``i`` is encoded can hide at most the encode (about
6 % of a frame for MP4, 15 % for GIF) and measured no reliable gain on a 2-core machine,
where llvmpipe's threads already use every core.
"""

from __future__ import annotations

import dataclasses
import math
from concurrent.futures import CancelledError, Future, ThreadPoolExecutor
import os
from collections.abc import Generator, Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from elasticgl.core.controls import ControlVector, scale_controls
from elasticgl.errors import UserError
from elasticgl.core.controls import FieldStep
from elasticgl.expression import ExpressionRequest, build_expression
from elasticgl.core.folds import FOLD_STEP, FOLDS, FoldReport
from elasticgl.face.presets import PlacedExpression, Preset, combine, load_preset
from elasticgl.io.progress import ProgressBar
from elasticgl.io.timeline import NEUTRAL, Timeline
from elasticgl.io.video import VideoWriter, open_video

if TYPE_CHECKING:
    from elasticgl.face.creases import CreaseSpec
    from elasticgl.gpu.renderer import Frame, Renderer

#: Frames per second when neither the caller nor the timeline says.
DEFAULT_FPS = 24.0

PresetLike = Preset | PlacedExpression


# --------------------------------------------------------------------------- placement


def place_presets(
    names: Iterable[str],
    landmarks: np.ndarray | None,
    *,
    presets: Mapping[str, PresetLike] | None = None,
    detail: bool = True,
    image_path: str | os.PathLike[str] | None = None,
    shape: tuple[int, ...] | None = None,
    mouth: bool | str = False,
    detail_mode: str | None = None,
) -> dict[str, PlacedExpression]:
    """Place each named preset once, at intensity 1, on the face: each is built by
    :func:`elasticgl.expression.build_expression` (one preset, one face, intensity 1), and
    a frame's weights scale them (:func:`~elasticgl.core.controls.scale_controls`, in
    :func:`~elasticgl.face.presets.combine`).

    Parameters
    ----------
    names
        Preset names (a timeline's :attr:`~elasticgl.io.timeline.Timeline.presets`);
        ``"neutral"`` is skipped (it has no vectors).
    landmarks
        (68, 2) landmarks of the face, pixels; may be None when every name is given as a
        :class:`~elasticgl.face.presets.PlacedExpression` in ``presets``.
    presets
        Name -> a :class:`~elasticgl.face.presets.Preset` (placed here) or an already placed
        expression (used as it is). Names not in it are loaded with
        :func:`~elasticgl.face.presets.load_preset` (a bundled name or a ``.toml`` path).
    detail
        False: place without the detail pass (``--no-detail``).
    image_path
        The image's file, if known (a preset's detail photo that is the image is skipped).
    shape
        The image's shape (H, W, ...), recorded in the built expressions (placement itself
        does not depend on it); None: unknown, (0, 0).
    mouth
        Place the presets with a ``[mouth]`` table open (their sides, ``open_only``
        vectors and jaw, docs/mouth.md); False: their closed variants. True is ``--mouth
        auto`` (a face turned past the limit keeps its closed variant); a ``--mouth`` mode
        (``procedural``, ``donor:NAME``) opens it as ``render`` does.
    detail_mode
        ``--detail-mode``: ``"bands"`` or ``"ratio"`` (docs/method.md E8); None: each
        preset's own.

    Returns
    -------
    dict of name -> PlacedExpression, in the order of ``names``.

    Raises
    ------
    UserError
        An unknown preset, or landmarks missing where a preset must be placed.
    """
    given = dict(presets or {})
    out: dict[str, PlacedExpression] = {}
    for name in names:
        if name == NEUTRAL or name in out:
            continue
        item = given.get(name)
        if item is None:
            item = load_preset(name)
        if isinstance(item, PlacedExpression):
            out[name] = item if detail else dataclasses.replace(item, detail=None)
            continue
        if not isinstance(item, Preset):
            raise TypeError(f"presets[{name!r}] must be a Preset or a PlacedExpression")
        if landmarks is None:
            raise UserError(f"preset {name!r} needs the face's landmarks to be placed")
        request = ExpressionRequest(
            presets=((item, 1.0),),
            faces=(landmarks,),
            use_detail=detail,
            detail_mode=detail_mode,
            image_path=image_path,
            mouth=mouth if isinstance(mouth, str) else "auto" if mouth else "closed",
        )
        built = build_expression(request, shape=(0, 0) if shape is None else shape)
        (out[name],) = built.placed
    return out


def _reversed(placed: PlacedExpression) -> PlacedExpression:
    """The expression with every vector turned around (``d -> -d``), without detail."""
    controls = tuple(c.replace(angle=(c.theta + 180.0) % 360.0) for c in placed.controls)
    return PlacedExpression(controls, None, placed.frame, placed.notes, placed.name)


class _Union:
    """Weighted unions of placed expressions, with the reversed ones cached."""

    def __init__(self, placed: Mapping[str, PlacedExpression]) -> None:
        self.placed = dict(placed)
        self._reversed: dict[str, PlacedExpression] = {}

    def parts(self, weights: Mapping[str, float]) -> tuple[list[PlacedExpression], list[float]]:
        items, factors = [], []
        for name, weight in weights.items():
            w = float(weight)
            if name == NEUTRAL or w == 0.0:
                continue
            try:
                p = self.placed[name]
            except KeyError:
                raise KeyError(f"preset {name!r} was not placed ({list(self.placed)})") from None
            if w < 0:
                if name not in self._reversed:
                    self._reversed[name] = _reversed(p)
                p, w = self._reversed[name], -w
            items.append(p)
            factors.append(w)
        return items, factors

    def __call__(
        self, weights: Mapping[str, float]
    ) -> tuple[tuple[ControlVector, ...], Any, float]:
        """(controls, the intensity-1 detail spec or None, its weight) for ``weights``.

        The controls are :func:`~elasticgl.face.presets.combine`'s; the detail is chosen by its
        rule (largest ``weight * strength``, the first on a tie) but returned unscaled, so
        that its cached pyramids are reused from frame to frame.
        """
        items, factors = self.parts(weights)
        controls = combine(items, factors).controls if items else ()
        best: tuple[float, Any, float] | None = None
        for p, w in zip(items, factors, strict=True):
            if p.detail is not None:
                score = w * p.detail.strength
                if best is None or score > best[0]:
                    best = (score, p.detail, w)
        if best is None or best[0] <= 0:
            return controls, None, 0.0
        return controls, best[1], best[2]


def expression_at(
    placed: Mapping[str, PlacedExpression], weights: Mapping[str, float]
) -> PlacedExpression:
    """The expression one frame renders: the weighted union of ``placed`` for ``weights``.

    ``weights`` is :meth:`Timeline.weights` at some time; ``neutral`` and zero weights add
    nothing, a negative weight adds that preset's vectors turned around (no detail). The
    result can be rendered as a still: ``renderer.render(image, e.controls, detail=e.detail)``
    gives exactly the frame :func:`frames` yields for those weights.
    """
    return combine(*_Union(placed).parts(weights))


def key_folds(
    timeline: Timeline,
    placed: Mapping[str, PlacedExpression],
    shape: tuple[int, int],
    *,
    step: float = FOLD_STEP,
    mobility: np.ndarray | None = None,
) -> list[tuple[float, str, FoldReport, tuple[ControlVector, ...]]]:
    """The keys of ``timeline`` whose expression folds (docs/method.md 4.4), checked in bulk.

    At a key's time the face shows that key's preset alone at the key's intensity, so its
    vectors are the preset's scaled by one number: the keys of one preset (and sign) are
    checked in one pass (:meth:`elasticgl.core.folds.FoldCache.check_scaled` of the one fold
    cache, which samples the Jacobian once for the scales it has not checked yet). 1,600 keys
    of three presets cost three checks, not 1,600.

    Returns
    -------
    list of (t, preset, report, controls) for each folding key, in time order.
    """
    groups: dict[tuple[str, bool], list[tuple[float, str, float]]] = {}
    for key in timeline.keys:
        weights = {k: w for k, w in timeline.weights(key.t).items() if w != 0.0}
        if not weights:
            continue
        if len(weights) == 1:
            ((name, w),) = weights.items()
        else:  # not a key of one preset (never at a key's own time): alone
            name, w = f"{key.t!r}", 1.0
        groups.setdefault((name, w < 0), []).append((key.t, key.preset, abs(w)))
    found = []
    for (name, negative), members in groups.items():
        if name in placed or name == NEUTRAL:
            unit = expression_at(placed, {name: -1.0 if negative else 1.0}).controls
        else:
            unit = expression_at(placed, timeline.weights(members[0][0])).controls
        if not unit:
            continue
        reports = FOLDS.check_scaled(
            unit, shape, [m[2] for m in members], step=step, mobility=mobility
        )
        for (t, preset, w), report in zip(members, reports, strict=True):
            if report.folds:
                found.append((t, preset, report, scale_controls(unit, w)))
    return sorted(found, key=lambda item: item[0])


# --------------------------------------------------------------------------- rendering


def _check_image(image: Any) -> np.ndarray:
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8:
        raise ValueError(f"image must be a uint8 ndarray, got {getattr(image, 'dtype', image)!r}")
    if image.ndim != 3 or image.shape[2] not in (3, 4) or 0 in image.shape:
        raise ValueError(f"image must have shape (H, W, 3) or (H, W, 4), got {image.shape}")
    return image


class FrameRenderer:
    """Renders one image under changing preset weights: the loop inside :func:`frames`.

    ``submit(weights)`` issues a frame's render (the union of the placed presets at those
    weights, and the detail pass at its weight); ``read()`` waits for it and reads it back.
    Both go through the renderer's per-frame API (:meth:`Renderer.submit
    <elasticgl.gpu.renderer.Renderer.submit>`, :meth:`~elasticgl.gpu.renderer.Renderer.read`),
    which prepares each placed preset's detail once (the one cache of prepared details)
    and whose pipeline uploads the image and that detail only when they change, so the
    frames only warp and blend. Used by ``bench/animate.py`` to
    time the stages and try other loops; most code wants :func:`frames`.

    Other renders on the same renderer between frames are fine: the renderer sets the
    image and the detail source again, and renders a frame overwritten before it was read
    again.
    """

    def __init__(
        self,
        renderer: Renderer,
        image: np.ndarray,
        placed: Mapping[str, PlacedExpression],
        *,
        iterations: int | None = None,
        field_step: FieldStep = "auto",
        landmarks: np.ndarray | None = None,
        mouth: str = "closed",
        mobility: np.ndarray | None = None,
        creases: CreaseSpec | None = None,
    ) -> None:
        self.renderer = renderer
        self.pipeline = renderer.pipeline
        self.image = _check_image(image)
        self.iterations = iterations
        self.field_step = field_step
        self.mobility = mobility  # the protect mask's, for every frame (docs/method.md 4.12)
        #: the crease layer of every frame (one spec: its map is prepared once; the folds
        #: deepen with the frame's strain, docs/method.md E7)
        self.creases = creases
        self._union = _Union(placed)
        self._frame: Frame | None = None  # of the last submit
        self.frames_submitted = 0
        self.landmarks = landmarks
        self.mouth = mouth
        self._mouth_sources: dict[str, Any] = {}  # one interior source per opening preset

    def submit(self, weights: Mapping[str, float], opening: float = 1.0) -> None:
        """Issue the render of the frame with these preset weights (does not wait);
        ``opening`` scales the mouth layer on top of them (a timeline key's ``opening``)."""
        controls, spec, w = self._union(weights)
        layer = None
        opened = self._mouth_layer(weights)
        if opened is not None:
            controls, layer = opened
            if opening != 1.0:
                layer = layer.scaled(opening)
        self._frame = self.renderer.submit(
            self.image,
            controls,
            detail=spec,
            detail_strength=None if spec is None else spec.strength * w,
            iterations=self.iterations,
            field_step=self.field_step,
            mouth=layer,
            mobility=self.mobility,
            creases=self.creases,
        )
        self.frames_submitted += 1

    def _mouth_layer(self, weights: Mapping[str, float]) -> Any:
        """(both sides' controls, the frame's mouth layer), or None: nothing opens. The
        interior's source is the one of the opening preset with the largest weight, made
        once, so the pipeline prepares its interior once for the whole clip."""
        if self.mouth == "closed" or self.landmarks is None:
            return None
        from elasticgl.face.mouth import mouth_geometry
        from elasticgl.face.open_mouths import face_layer, named_source

        items, factors = self._union.parts(weights)
        union = combine(items, factors) if items else None
        if union is None or not union.opens:
            return None
        opening = [(float(w), n) for n, w in weights.items() if self._opens(n) and w > 0]
        _, key = max(opening, key=lambda pair: pair[0])
        if key not in self._mouth_sources:
            # the source as render makes it: the preset's [mouth] table's own under auto
            named, base = named_source(key)
            _, unit = face_layer(
                self._union.placed[key], self.landmarks, 0, self.mouth, None,
                named=named, base=base,
            )  # fmt: skip
            self._mouth_sources[key] = None if unit is None else unit.source
        both, layer = mouth_geometry(
            self.landmarks, union.controls, union.sides, union.jaw, mode=self.mouth,
            close=union.close,
        )  # fmt: skip
        if layer is None:
            return None
        return both, dataclasses.replace(layer, source=self._mouth_sources[key])

    def _opens(self, name: str) -> bool:
        placed = self._union.placed.get(name)
        return placed is not None and placed.opens

    def read(self) -> np.ndarray:
        """Wait for the last submitted frame and read it back: uint8 (H, W, C), a new array."""
        if self._frame is None:
            raise RuntimeError("nothing submitted yet")
        return self.renderer.read(self._frame)

    def close(self) -> None:
        """Nothing to release: the renderer stays open, its caches consistent."""


def frames(
    image: np.ndarray,
    timeline: Timeline,
    *,
    fps: float,
    landmarks: np.ndarray | None = None,
    presets: Mapping[str, PresetLike] | None = None,
    renderer: Renderer | None = None,
    detail: bool = True,
    iterations: int | None = None,
    field_step: FieldStep = "auto",
    image_path: str | os.PathLike[str] | None = None,
    mouth: str = "closed",
    mobility: np.ndarray | None = None,
    creases: float = 0.0,
) -> Generator[np.ndarray, None, None]:
    """The frames of ``timeline`` over ``image``, rendered one at a time.

    Parameters
    ----------
    image
        The neutral face: uint8 ndarray (H, W, 3) or (H, W, 4).
    timeline
        Which presets, at what weight, when (:class:`elasticgl.io.timeline.Timeline`).
    fps
        Frames per second: the frames are at ``timeline.frame_times(fps)``.
    landmarks
        (68, 2) landmarks of the face, pixels (needed to place presets).
    presets
        As :func:`place_presets`: name -> Preset or PlacedExpression; other names are
        loaded by :func:`~elasticgl.face.presets.load_preset`.
    renderer
        A :class:`~elasticgl.gpu.renderer.Renderer` to use; None: one is made for the
        iteration and closed when it ends (or the generator is closed).
    detail
        False: no detail pass.
    iterations, field_step
        As :meth:`Renderer.warp <elasticgl.gpu.renderer.Renderer.warp>`.
    image_path
        The image's file, if known (see :func:`place_presets`).
    mouth
        ``closed`` (default): the presets' closed variants; ``auto``, ``procedural`` or
        ``donor:NAME``: the presets that open part the lips as their weights rise, the
        interior made once for the clip (docs/mouth.md).
    creases
        The crease strength (``--creases``, docs/method.md E7), times the mean of the
        timeline's presets' own ``creases``; 0 (the default) renders without the layer.
        The same layer serves every frame: the folds deepen smoothly with the strain.

    Returns
    -------
    A generator of ``timeline.frame_count(fps)`` uint8 ndarrays of the image's shape. Each
    is a new array the generator does not keep; ``close()`` it to stop early (that
    releases a renderer it made).

    Raises
    ------
    UserError
        At the call, before any rendering: bad ``fps``, an unknown preset, missing
        landmarks.
    """
    _check_image(image)
    if not isinstance(timeline, Timeline):
        raise TypeError(f"timeline must be a Timeline, not {type(timeline).__name__}")
    times = timeline.frame_times(fps)
    return _placed_frames(
        image,
        timeline,
        times,
        landmarks=landmarks,
        presets=presets,
        renderer=renderer,
        detail=detail,
        iterations=iterations,
        field_step=field_step,
        image_path=image_path,
        mouth=mouth,
        mobility=mobility,
        creases=creases,
    )


def _placed_frames(
    image: np.ndarray,
    timeline: Timeline,
    times: np.ndarray,
    *,
    landmarks: np.ndarray | None,
    presets: Mapping[str, PresetLike] | None,
    renderer: Renderer | None,
    detail: bool,
    iterations: int | None,
    field_step: FieldStep,
    image_path: str | os.PathLike[str] | None,
    mouth: str,
    mobility: np.ndarray | None,
    creases: float,
) -> Generator[np.ndarray, None, None]:
    """The frames of ``timeline`` at ``times``: its presets placed (and their crease layer
    made) once, at the call, then rendered one at a time (:func:`frames`,
    :func:`sample_frames`)."""
    placed = place_presets(
        timeline.presets,
        landmarks,
        presets=presets,
        detail=detail,
        image_path=image_path,
        shape=image.shape,
        mouth=mouth,
    )
    spec = crease_spec(creases, landmarks, timeline.presets, presets, placed=placed)
    return _generate(
        image,
        timeline,
        times,
        placed,
        renderer,
        iterations,
        field_step,
        landmarks,
        mouth,
        mobility,
        spec,
    )


def crease_spec(
    strength: float,
    landmarks: np.ndarray | None,
    names: Sequence[str],
    presets: Mapping[str, PresetLike] | None = None,
    *,
    placed: Mapping[str, PlacedExpression] | None = None,
) -> CreaseSpec | None:
    """The crease layer of an animation: ``strength`` times the mean ``creases`` of the
    presets ``names`` (docs/method.md E7); None when it is 0 or there are no landmarks.

    With the ``placed`` presets, vectors with their own ``creases = S`` scale the layer by
    their share of the motion (:mod:`elasticgl.face.crease_vectors`), from every preset's
    vectors at intensity 1: one map for the whole animation, so the layer still only
    deepens with ``d0(t)`` and never shimmers."""
    from elasticgl.face.creases import CreaseSpec

    strength = float(strength)
    if not (strength >= 0.0 and math.isfinite(strength)):
        raise ValueError(f"creases must be finite and >= 0, got {strength!r}")
    if strength == 0.0 or landmarks is None:
        return None
    factors = []
    for name in names:
        if name == NEUTRAL:
            continue
        given = (presets or {}).get(name)
        if isinstance(given, Preset):
            factors.append(given.creases)
            continue
        try:  # a placed preset does not keep its file's factor: read it from the file
            factors.append(load_preset(name).creases)
        except UserError:  # action units ("AU12+L46") and other built expressions: 1
            factors.append(1.0)
    strength *= sum(factors) / len(factors) if factors else 1.0
    vectors = tuple(
        pair
        for one in (placed or {}).values()
        if one.creases and len(one.creases) == len(one.controls)
        for pair in zip(one.controls, one.creases, strict=True)
    )
    if vectors:  # every preset's other vectors count too (their share of the motion)
        vectors = tuple(
            pair
            for one in (placed or {}).values()
            for pair in zip(one.controls, one.creases or (1.0,) * len(one.controls), strict=True)
        )
    face = (np.asarray(landmarks, dtype=np.float64),)
    return CreaseSpec(face, strength, vectors) if strength else None


def _generate(
    image: np.ndarray,
    timeline: Timeline,
    times: np.ndarray,
    placed: dict[str, PlacedExpression],
    renderer: Renderer | None,
    iterations: int | None,
    field_step: FieldStep,
    landmarks: np.ndarray | None = None,
    mouth: str = "closed",
    mobility: np.ndarray | None = None,
    creases: CreaseSpec | None = None,
) -> Generator[np.ndarray, None, None]:
    own = renderer is None
    if renderer is None:
        from elasticgl.gpu.renderer import Renderer

        renderer = Renderer()
    try:
        source = FrameRenderer(
            renderer,
            image,
            placed,
            iterations=iterations,
            field_step=field_step,
            landmarks=landmarks,
            mouth=mouth,
            mobility=mobility,
            creases=creases,
        )
        try:
            for t in times:
                source.submit(timeline.weights(t), timeline.opening(t))
                frame = source.read()
                yield frame
                del frame  # keep nothing of a frame once it is handed on
        finally:
            source.close()
    finally:
        if own:
            renderer.close()


#: Frames :func:`sample_frames` renders for a GIF's clip palette by default.
PALETTE_SAMPLES = 8


def sample_frames(
    image: np.ndarray,
    timeline: Timeline,
    *,
    fps: float,
    count: int = PALETTE_SAMPLES,
    landmarks: np.ndarray | None = None,
    presets: Mapping[str, PresetLike] | None = None,
    renderer: Renderer | None = None,
    detail: bool = True,
    iterations: int | None = None,
    field_step: FieldStep = "auto",
    image_path: str | os.PathLike[str] | None = None,
    mouth: str = "closed",
    mobility: np.ndarray | None = None,
    creases: float = 0.0,
) -> list[np.ndarray]:
    """``count`` frames of the clip, evenly spread over it (first and last included).

    A first pass for what needs the whole clip before its first frame is written: the
    one palette of a GIF (:func:`elasticgl.io.video.clip_palette`). Arguments as
    :func:`frames`; the frames are rendered again when the clip is written.
    """
    _check_image(image)
    times = timeline.frame_times(fps)
    pick = np.unique(np.linspace(0, len(times) - 1, max(1, min(count, len(times)))).round())
    return list(
        _placed_frames(
            image,
            timeline,
            times[pick.astype(int)],
            landmarks=landmarks,
            presets=presets,
            renderer=renderer,
            detail=detail,
            iterations=iterations,
            field_step=field_step,
            image_path=image_path,
            mouth=mouth,
            mobility=mobility,
            creases=creases,
        )
    )


# --------------------------------------------------------------------------- writing


def write_frames(
    writer: VideoWriter,
    frames_iter: Iterable[np.ndarray],
    *,
    total: int | None = None,
    progress: bool | None = None,
    label: str | None = None,
) -> int:
    """Write every frame of ``frames_iter`` to ``writer``, with a progress bar.

    ``progress``: None draws the bar only on a terminal (stderr), True / False force it.
    The writer is not closed here. Returns the number of frames written. The iterator is
    closed at the end (also on an error), which releases a renderer it made.

    Frames are encoded on a worker thread, one behind: frame ``k`` is encoded while the
    next is rendered and read back (PyAV releases the GIL while it encodes; on 2-core
    llvmpipe this measured no gain, docs/animate.md). At most two frames are alive. An
    error in either stops both; the frame being encoded is finished before the error
    propagates, so the writer's abort never races a write.
    """
    bar = ProgressBar(total, label=label or writer.path.name, unit="frames", enabled=progress)
    count = 0
    pending: Future[None] | None = None
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="elasticgl-encode") as pool:
        try:
            with bar:
                for frame in frames_iter:
                    if pending is not None:
                        pending.result()  # the previous frame is written (or its error)
                        count += 1
                        bar.update()
                    pending = pool.submit(writer.write, frame)
                    del frame
                if pending is not None:
                    done, pending = pending, None
                    done.result()
                    count += 1
                    bar.update()
        finally:
            if pending is not None:
                _wait_quietly(pending)
            close = getattr(frames_iter, "close", None)
            if close is not None:
                close()
    return count


def _wait_quietly(pending: Future[None]) -> None:
    """Let a write in flight finish while an error propagates (one frame's encode)."""
    while True:
        try:
            pending.exception()  # waits; a write's own error is dropped for the first one
            return
        except KeyboardInterrupt:  # a second Ctrl-C: the first is on its way already
            continue
        except CancelledError:
            return


def render_animation(
    image: np.ndarray,
    timeline: Timeline,
    output: str | os.PathLike[str],
    *,
    fps: float,
    landmarks: np.ndarray | None = None,
    presets: Mapping[str, PresetLike] | None = None,
    renderer: Renderer | None = None,
    detail: bool = True,
    loop: bool | None = None,
    lossless: bool = True,
    progress: bool | None = None,
    iterations: int | None = None,
    field_step: FieldStep = "auto",
    image_path: str | os.PathLike[str] | None = None,
    quality: int | None = None,
    dither: str | None = None,
    creases: float = 0.0,
) -> int:
    """Render ``timeline`` over ``image`` into the video file (or folder) ``output``.

    Frames stream from :func:`frames` into :func:`elasticgl.io.video.open_video` (the path's
    extension picks the format) one at a time, with a :class:`~elasticgl.io.progress.ProgressBar`.

    Parameters
    ----------
    image, timeline, fps, landmarks, presets, renderer, detail, iterations, field_step,
    image_path, creases
        As :func:`frames`.
    output
        ``.mp4``, ``.webm``, ``.gif``, ``.webp``, ``.apng`` / ``.png``, or a folder.
    loop
        GIF / WebP / APNG: play forever or once; None: forever unless the timeline's loop
        mode is ``once``.
    lossless
        WebP: lossless (default) or lossy quality 90.
    quality, dither
        As :func:`elasticgl.io.video.open_video`. A GIF gets one palette for the clip,
        from :data:`PALETTE_SAMPLES` frames rendered first (:func:`sample_frames`).
    progress
        None: a progress bar on stderr when it is a terminal; True / False force it.

    Returns
    -------
    int: the number of frames written.

    The output is written to a temporary file beside it and renamed when complete; an
    error or KeyboardInterrupt removes the temporary and leaves an existing ``output``
    untouched. Everything (presets, landmarks, fps, the output path, PyAV for ``.mp4``) is
    checked before the first frame is rendered.
    """
    # what the frames are made of: the clip, and for a GIF its palette's sampled pass
    source: dict[str, Any] = dict(
        fps=fps,
        landmarks=landmarks,
        presets=presets,
        renderer=renderer,
        detail=detail,
        iterations=iterations,
        field_step=field_step,
        image_path=image_path,
        creases=creases,
    )
    gen = frames(image, timeline, **source)
    if loop is None:
        loop = timeline.loop != "once"
    try:
        writer = open_video(
            output, fps=fps, loop=loop, lossless=lossless, quality=quality, dither=dither
        )
    except BaseException:
        gen.close()
        raise
    with writer:
        if writer.format == "gif":  # one palette for the clip, from a first pass
            from elasticgl.io.video import clip_palette

            samples = sample_frames(image, timeline, **source)
            colors = min(255, writer.colors)  # type: ignore[attr-defined]
            writer.set_palette(clip_palette(samples, colors=colors))  # type: ignore[attr-defined]
        return write_frames(
            writer, gen, total=timeline.frame_count(fps), progress=progress, label=Path(output).name
        )
