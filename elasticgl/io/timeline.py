"""Expression timelines: which presets, at what weight, at each instant (docs/method.md E6).

A :class:`Timeline` is a list of :class:`Key` s. At key time ``t`` the face shows ``preset``
at ``intensity``; between two keys the weights move along the later key's easing curve.
Because displacement is a sum of control vectors, the renderer scales each preset's placed
vectors' ``d0`` (and its detail strength) by that preset's weight from :meth:`Timeline.weights`
and renders their union, so neutral -> happy -> sad is smooth.

The preset name ``neutral`` is an ordinary name here: it takes part in the weights like any
other (so with intensities 1 the weights of a frame sum to 1) but has no vectors, so the
renderer draws nothing for it.
"""

from __future__ import annotations

import bisect
import functools
import itertools
import math
import numbers
import os
import sys
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, TypeAlias, cast, get_args

import numpy as np

from elasticgl.errors import UserError
from elasticgl.io.files import check_nesting, read_text

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

#: Limits: a key's time, a hold and a whole timeline are at most a day (86,400 s); a video
#: has at most MAX_FRAMES frames (11.6 h at 24 fps; the frame-time array is then 8 MB) and
#: a frame rate in FPS_RANGE (a GIF or APNG frame lasts at most 655.35 s, a 16-bit count
#: of centiseconds; faster than 1,000 fps no format keeps distinct frames).
MAX_SECONDS = 86_400.0
MAX_FRAMES = 1_000_000
FPS_RANGE = (0.01, 1000.0)

#: A key's ``opening`` is at most this: the preview's slider goes to 1.5.
MAX_OPENING = 2.0

#: The preset with no vectors: the unchanged input face.
NEUTRAL = "neutral"

#: How a timeline repeats: once, from the start again, or forth and back.
LoopMode: TypeAlias = Literal["once", "loop", "ping-pong"]
#: Loop modes, in the order they are listed in messages.
LOOP_MODES: tuple[LoopMode, ...] = get_args(LoopMode)
#: The names of the easing curves (:data:`EASINGS`).
EasingName: TypeAlias = Literal["linear", "smoothstep", "ease-in", "ease-out", "ease-in-out"]

Easing = Callable[[Any], Any]


def _curve(fn: Callable[[np.ndarray], np.ndarray]) -> Easing:
    """Clip the input to [0, 1]; floats in give floats out, arrays give arrays."""

    @functools.wraps(fn)
    def wrapper(t: Any) -> Any:
        a = np.clip(np.asarray(t, dtype=np.float64), 0.0, 1.0)
        out = fn(a)
        return float(out) if np.ndim(out) == 0 else out

    return wrapper


@_curve
def linear(t: np.ndarray) -> np.ndarray:
    """``t``."""
    return t


@_curve
def smoothstep(t: np.ndarray) -> np.ndarray:
    """``3 t^2 - 2 t^3``: zero slope at both ends."""
    return t * t * (3.0 - 2.0 * t)


@_curve
def ease_in(t: np.ndarray) -> np.ndarray:
    """Cubic ``t^3``: starts slowly."""
    return t * t * t


@_curve
def ease_out(t: np.ndarray) -> np.ndarray:
    """Cubic ``1 - (1 - t)^3``: ends slowly."""
    u = 1.0 - t
    return 1.0 - u * u * u


@_curve
def ease_in_out(t: np.ndarray) -> np.ndarray:
    """Cubic: ``4 t^3`` for ``t < 0.5``, ``1 - (2 - 2 t)^3 / 2`` otherwise."""
    u = 2.0 - 2.0 * t
    return np.where(t < 0.5, 4.0 * t * t * t, 1.0 - u * u * u / 2.0)


#: Easing curves by name: functions [0, 1] -> [0, 1] with f(0) = 0, f(1) = 1, nondecreasing.
#: They take a float (returning a float) or an array (returning an array); inputs are clipped.
EASINGS: dict[str, Easing] = {
    "linear": linear,
    "smoothstep": smoothstep,
    "ease-in": ease_in,
    "ease-out": ease_out,
    "ease-in-out": ease_in_out,
}


def get_easing(name: str) -> Easing:
    """The easing curve called ``name``; :class:`UserError` listing the names if unknown."""
    try:
        return EASINGS[name]
    except (KeyError, TypeError):
        allowed = ", ".join(EASINGS)
        raise UserError(f"unknown ease {name!r} (allowed: {allowed})") from None


def _is_number(value: object) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _number(value: object, field: str) -> float:
    if not _is_number(value):
        raise UserError(f"{field} must be a number (got {type(value).__name__} {value!r})")
    return float(value)  # type: ignore[arg-type]


def _check_loop(loop: object) -> LoopMode:
    if loop not in LOOP_MODES:
        raise UserError(f"unknown loop {loop!r} (allowed: {', '.join(LOOP_MODES)})")
    return cast(LoopMode, loop)


def check_fps(fps: float, *, name: str = "fps") -> float:
    """``fps`` as a float in :data:`FPS_RANGE`, or a one-line :class:`UserError`."""
    lo, hi = FPS_RANGE
    if not (math.isfinite(fps) and lo <= fps <= hi):
        raise UserError(
            f"{name} must be a finite number > 0 of frames per second, in [{lo:g}, {hi:g}] "
            f"(got {fps:g})"
        )
    return float(fps)


def _check_duration(duration: float) -> None:
    if not (math.isfinite(duration) and 0 < duration <= 2 * MAX_SECONDS):
        raise UserError(
            f"duration must be a finite number of seconds > 0 and <= {2 * MAX_SECONDS:g} "
            f"(got {duration:g})"
        )


def _check_hold(hold: object) -> float:
    value = _number(hold, "hold")
    if not (math.isfinite(value) and 0 <= value <= MAX_SECONDS):
        raise UserError(
            f"hold must be a finite number of seconds >= 0 and <= {MAX_SECONDS:g} (got {value:g})"
        )
    return value


#: The largest ``|intensity|`` of a key: far past any face (a preset folds by about 3), and
#: low enough that a preset's d0 times it stays a number of pixels.
MAX_INTENSITY = 1000.0


@dataclass(frozen=True)
class Key:
    """At time ``t`` (seconds, >= 0) the face shows ``preset`` at ``intensity``.

    ``opening`` (0 to :data:`MAX_OPENING`, default 1) scales how far an opening preset
    parts the lips on top of its weight (its side vectors and jaw drop, docs/mouth.md):
    0 keeps the lips together while the rest of the face moves; between keys it moves
    along the later key's easing curve, as the weights do.

    ``ease`` (a name in :data:`EASINGS`) is the curve used to arrive at this key from the
    previous one; the first key's ``ease`` is unused. ``intensity`` may be any finite number
    up to :data:`MAX_INTENSITY` either way (above 1 exaggerates, below 0 inverts). Invalid
    fields raise :class:`UserError`.
    """

    t: float
    preset: str
    intensity: float = 1.0
    ease: EasingName = "smoothstep"
    opening: float = 1.0

    def __post_init__(self) -> None:
        t = _number(self.t, "t")
        if not (math.isfinite(t) and 0 <= t <= MAX_SECONDS):
            raise UserError(
                f"t must be a finite number of seconds >= 0 and <= {MAX_SECONDS:g} (got {t:g})"
            )
        if not isinstance(self.preset, str) or not self.preset:
            raise UserError(f"preset must be a non-empty string (got {self.preset!r})")
        intensity = _number(self.intensity, "intensity")
        if not (math.isfinite(intensity) and abs(intensity) <= MAX_INTENSITY):
            raise UserError(
                f"intensity must be a finite number in [-{MAX_INTENSITY:g}, {MAX_INTENSITY:g}] "
                f"(got {intensity:g})"
            )
        get_easing(self.ease)
        opening = _number(self.opening, "opening")
        if not (math.isfinite(opening) and 0.0 <= opening <= MAX_OPENING):
            raise UserError(f"opening must be a number in [0, {MAX_OPENING:g}] (got {opening:g})")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "intensity", intensity)
        object.__setattr__(self, "opening", opening)


def _round_half_up(x: float) -> int:
    return math.floor(x + 0.5)


class Timeline:
    """Keys in time order, a hold at the end, and a loop mode.

    Parameters
    ----------
    keys
        :class:`Key` s in any order (they are sorted by ``t``; two keys at the same ``t`` are
        an error). If no key is at ``t = 0``, an implicit ``Key(0, "neutral", 1.0)`` starts
        the timeline, so ``[Key(2, "happy")]`` goes from the neutral face to happy in 2 s.
    hold
        Seconds to stay on the last key before finishing or looping (>= 0).
    loop
        ``once``: play the keys, hold, stop (times past the end show the last key).
        ``loop``: the same, repeated; after the hold it jumps back to the first key.
        ``ping-pong``: forward through the keys, hold on the last, backward through them (the
        exact time reverse of the forward pass, easing included), hold on the first; repeat.
    fps
        A suggested frame rate (from a timeline file), or ``None``; :meth:`frame_times` takes
        its rate explicitly.

    The :attr:`duration` (> 0, or :class:`UserError`) is one period: ``T + hold`` for
    ``once`` and ``loop``, ``2 (T + hold)`` for ``ping-pong``, with ``T`` the last key's time.
    """

    def __init__(
        self,
        keys: Iterable[Key],
        *,
        hold: float = 0.0,
        loop: LoopMode = "once",
        fps: float | None = None,
    ) -> None:
        keys = list(keys)
        for key in keys:
            if not isinstance(key, Key):
                raise TypeError(f"Timeline keys must be Key objects, not {type(key).__name__}")
        if not keys:
            raise UserError("a timeline needs at least one key")
        keys.sort(key=lambda k: k.t)
        for a, b in itertools.pairwise(keys):
            if a.t == b.t:
                raise UserError(f"two keys at t = {a.t} ({a.preset!r} and {b.preset!r})")
        if keys[0].t > 0:
            keys.insert(0, Key(0.0, NEUTRAL, 1.0))
        self.keys: tuple[Key, ...] = tuple(keys)
        self.hold = _check_hold(hold)
        self.loop = _check_loop(loop)
        if fps is not None:
            fps = _number(fps, "fps")
            check_fps(fps)
        self.fps = fps
        if not self.duration > 0:
            raise UserError("the timeline lasts 0 s: give a key with t > 0 or a hold > 0")
        self._times = [k.t for k in self.keys]

    # -- description ----------------------------------------------------------------------
    @property
    def end(self) -> float:
        """The last key's time ``T`` (seconds)."""
        return self.keys[-1].t

    @property
    def duration(self) -> float:
        """One period (s): ``T + hold`` for ``once`` / ``loop``, ``2 (T + hold)`` for ping-pong."""
        forward = self.end + self.hold
        return 2.0 * forward if self.loop == "ping-pong" else forward

    @property
    def presets(self) -> tuple[str, ...]:
        """The distinct preset names, in order of first appearance (``neutral`` included)."""
        return tuple(dict.fromkeys(k.preset for k in self.keys))

    def __repr__(self) -> str:
        return f"Timeline({list(self.keys)!r}, hold={self.hold!r}, loop={self.loop!r})"

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Timeline):
            return NotImplemented
        return (self.keys, self.hold, self.loop, self.fps) == (
            other.keys,
            other.hold,
            other.loop,
            other.fps,
        )

    __hash__ = None  # type: ignore[assignment]

    # -- evaluation -----------------------------------------------------------------------
    def key_time(self, t: float) -> float:
        """Map wall time ``t`` (seconds) to a time in ``[0, T]`` along the keys.

        Applies the loop mode and the hold: ``once`` clamps, ``loop`` wraps every
        :attr:`duration`, ``ping-pong`` mirrors.
        """
        t = float(t)
        end, hold = self.end, self.hold
        if self.loop == "once":
            return min(max(t, 0.0), end)
        u = t % self.duration
        if self.loop == "loop":
            return min(u, end)
        # ping-pong: forward [0, T], hold [T, T+h], backward [T+h, 2T+h], hold [2T+h, 2T+2h]
        if u <= end:
            return u
        if u <= end + hold:
            return end
        return max(2.0 * end + hold - u, 0.0)

    def weights(self, t: float) -> dict[str, float]:
        """The weight of each preset at wall time ``t`` (seconds).

        Between key ``a`` (preset A, intensity ia) and the next key ``b`` (B, ib), with
        ``e = ease_b((u - ta) / (tb - ta))`` and ``u = key_time(t)``:
        ``weight(A) = (1 - e) ia`` and ``weight(B) = e ib`` (summed if A == B). Exactly at a
        key, that key's preset has its intensity. Every preset of :attr:`presets` is in the
        result, in that order, with 0.0 when it takes no part, so the keys never change.
        """
        u = self.key_time(t)
        out = dict.fromkeys(self.presets, 0.0)
        keys = self.keys
        i = bisect.bisect_right(self._times, u) - 1
        if i >= len(keys) - 1:
            last = keys[-1]
            out[last.preset] += last.intensity
            return out
        a, b = keys[max(i, 0)], keys[max(i, 0) + 1]
        e = EASINGS[b.ease]((u - a.t) / (b.t - a.t))
        out[a.preset] += (1.0 - e) * a.intensity
        out[b.preset] += e * b.intensity
        return out

    def opening(self, t: float) -> float:
        """The mouth's opening at wall time ``t``: between key ``a`` and the next ``b``,
        ``(1 - e) a.opening + e b.opening`` with :meth:`weights`' ``e``; 1 for a timeline
        whose keys name none."""
        u = self.key_time(t)
        keys = self.keys
        i = bisect.bisect_right(self._times, u) - 1
        if i >= len(keys) - 1:
            return keys[-1].opening
        a, b = keys[max(i, 0)], keys[max(i, 0) + 1]
        e = EASINGS[b.ease]((u - a.t) / (b.t - a.t))
        return float((1.0 - e) * a.opening + e * b.opening)

    def frame_count(self, fps: float) -> int:
        """Frames in a video of one period at ``fps``: ``round(duration * fps)``, at least 2.

        Rounds half up (1.05 s at 10 fps is 11 frames).
        """
        fps = _number(fps, "fps")
        check_fps(fps)
        count = max(2, _round_half_up(self.duration * fps))
        if count > MAX_FRAMES:
            raise UserError(
                f"{self.duration:g} s at {fps:g} fps is {count} frames; at most {MAX_FRAMES} "
                "(shorten the timeline or lower the frame rate)"
            )
        return count

    def frame_times(self, fps: float) -> np.ndarray:
        """Wall times (seconds, float64, shape (n,)) of the ``n = frame_count(fps)`` frames.

        ``once``: ``t_i = i * duration / (n - 1)``: the first frame is exactly the first key
        and the last frame exactly the end (the last key, after the hold), so the frame step
        is ``duration / (n - 1)``, a little over ``1 / fps``.
        ``loop`` and ``ping-pong``: ``t_i = i * duration / n``: the frame at ``duration`` is
        left out because it is the next period's first frame, so the video loops seamlessly.
        Either way, when ``duration * fps`` is a whole number the video played at ``fps``
        lasts exactly ``duration`` (n frames of 1 / fps each).
        """
        n = self.frame_count(fps)
        d = self.duration
        if self.loop == "once":
            times = np.arange(n, dtype=np.float64) * (d / (n - 1))
            times[-1] = d
            return times
        return np.arange(n, dtype=np.float64) * (d / n)

    # -- construction -------------------------------------------------------------------
    @classmethod
    def from_presets(
        cls,
        presets: Sequence[str],
        *,
        duration: float,
        ease: EasingName = "smoothstep",
        loop: LoopMode = "once",
        hold: float = 0.0,
        intensity: float = 1.0,
    ) -> Timeline:
        """The timeline the CLI flags build.

        ``Key(0, "neutral")``, then one key per preset (all at ``intensity``, all arriving
        with ``ease``) evenly spaced up to ``T``, then ``hold`` seconds on the last preset;
        the whole lasts ``duration`` seconds: ``T = duration - hold`` for ``once`` and
        ``loop``, and ``T = duration / 2 - hold`` for ``ping-pong`` (which then comes back
        to neutral and holds there too, so ``duration`` is the whole round trip).
        ``["happy"]`` with duration 2: neutral (0 s) -> happy (2 s).
        ``["happy", "sad"]`` with duration 2: neutral (0 s) -> happy (1 s) -> sad (2 s).
        """
        presets = list(presets)
        if not presets:
            raise UserError("give at least one preset")
        for name in presets:
            if not isinstance(name, str) or not name:
                raise UserError(f"preset must be a non-empty string (got {name!r})")
        d = _number(duration, "duration")
        _check_duration(d)
        hold = _check_hold(hold)
        loop = _check_loop(loop)
        get_easing(ease)
        span = d / 2.0 - hold if loop == "ping-pong" else d - hold
        if not span > 0:
            limit = "half the duration" if loop == "ping-pong" else "the duration"
            raise UserError(f"hold {hold} s leaves no time to move: it must be under {limit}")
        step = span / len(presets)
        keys = [Key(0.0, NEUTRAL, 1.0)]
        for i, name in enumerate(presets, start=1):
            t = span if i == len(presets) else i * step
            keys.append(Key(t, name, intensity, ease))
        return cls(keys, hold=hold, loop=loop)


#: Fields allowed at the top of a timeline file and in each ``[[key]]`` table.
FILE_FIELDS = ("version", "loop", "hold", "fps", "duration", "key")
KEY_FIELDS = ("t", "preset", "intensity", "ease", "opening")


def _check_fields(table: dict[str, Any], allowed: Sequence[str], where: str) -> None:
    for name in table:
        if name not in allowed:
            raise UserError(
                f"unknown field {name!r}{where} (allowed: {', '.join(sorted(allowed))})"
            )


def load_timeline(path: str | os.PathLike[str]) -> Timeline:
    """Read a timeline TOML file.

    ::

        version = 1           # required
        loop = "ping-pong"    # once | loop | ping-pong (default once)
        hold = 0.5            # seconds on the last key (default 0) ...
        # duration = 3.0      # ... or the length of one period instead (not both)
        fps = 30              # suggested frame rate, kept as Timeline.fps

        [[key]]
        t = 1.0               # seconds, >= 0, increasing from key to key
        preset = "happy"      # a bundled name, or a preset file relative to this file
        intensity = 1.0       # default 1.0
        ease = "ease-out"     # default smoothstep

    With ``duration`` the hold is what is left after the last key: ``duration - T`` (or
    ``duration / 2 - T`` for ping-pong). Every problem is a one-line :class:`UserError`
    naming the file (and for TOML syntax errors, the line).
    """
    path = Path(path)
    text = read_text(path, what="timeline file", missing="no such file")
    check_nesting(path, text, what="timeline file")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{path}: invalid TOML: {exc}") from None
    try:
        return _timeline_from_dict(data, base=path.parent)
    except UserError as exc:
        raise UserError(f"{path}: {exc}") from None


def _preset_relative_to(value: Any, base: Path) -> Any:
    """A key's ``preset`` that is a file path, taken relative to the timeline's folder.

    A value is a path as :func:`elasticgl.face.presets.load_preset` decides (it ends in
    ``.toml``, holds a path separator, or names a file), but looked up from ``base``.
    """
    if not isinstance(value, str) or not value or value == NEUTRAL:
        return value
    candidate = Path(value)
    if candidate.is_absolute():
        return value
    if value.endswith(".toml") or "/" in value or os.sep in value or (base / value).is_file():
        return str(base / candidate)
    return value


def _timeline_from_dict(data: dict[str, Any], *, base: Path | None = None) -> Timeline:
    _check_fields(data, FILE_FIELDS, "")
    if "version" not in data:
        raise UserError("missing version = 1 at the top")
    version = data["version"]
    if not isinstance(version, int) or isinstance(version, bool) or version != 1:
        raise UserError(f"version must be 1 (got {version!r})")
    raw_loop = data.get("loop", "once")
    if not isinstance(raw_loop, str):
        raise UserError(f"loop must be a string (got {type(raw_loop).__name__} {raw_loop!r})")
    loop = _check_loop(raw_loop)
    fps = data.get("fps")
    if fps is not None:
        fps = _number(fps, "fps")
        check_fps(fps)
    if "hold" in data and "duration" in data:
        raise UserError("give hold or duration, not both")
    hold = _check_hold(data.get("hold", 0.0))

    raw_keys = data.get("key")
    if raw_keys is None or raw_keys == []:
        raise UserError("no keys: add at least one [[key]] table with t and preset")
    if not isinstance(raw_keys, list) or not all(isinstance(k, dict) for k in raw_keys):
        raise UserError("key must be an array of tables, written [[key]]")
    keys: list[Key] = []
    for i, raw in enumerate(raw_keys, start=1):
        where = f"[[key]] #{i}"
        _check_fields(raw, KEY_FIELDS, f" in {where}")
        for name in ("t", "preset"):
            if name not in raw:
                raise UserError(f"{where}: missing {name}")
        for name in ("preset", "ease"):
            if name in raw and not isinstance(raw[name], str):
                value = raw[name]
                raise UserError(
                    f"{where}: {name} must be a string (got {type(value).__name__} {value!r})"
                )
        if base is not None and "preset" in raw:
            raw = {**raw, "preset": _preset_relative_to(raw["preset"], base)}
        try:
            key = Key(**raw)
        except UserError as exc:
            raise UserError(f"{where}: {exc}") from None
        if keys and key.t <= keys[-1].t:
            raise UserError(
                f"{where}: t = {key.t} is not after the previous key's t = {keys[-1].t} "
                "(keys must be in increasing time order)"
            )
        keys.append(key)

    if "duration" in data:
        duration = _number(data["duration"], "duration")
        _check_duration(duration)
        forward = duration / 2.0 if loop == "ping-pong" else duration
        end = keys[-1].t
        if forward < end:
            what = "half of duration" if loop == "ping-pong" else "duration"
            raise UserError(f"{what} ({forward} s) ends before the last key (t = {end})")
        hold = forward - end
    return Timeline(keys, hold=hold, loop=loop, fps=fps)
