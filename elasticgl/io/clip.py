"""Reading a video clip frame by frame, and writing one back with its timing and sound.

:func:`probe_clip` says what a clip holds (:class:`ClipInfo`). :class:`ClipReader` demuxes
it in file order: each video frame as a :class:`ClipFrame` (with its timestamp) and each
audio packet as it is (:class:`AudioPacket`), so that a writer can copy the sound without
decoding it. :class:`ClipWriter` writes frames with the timestamps they came with, in the
input's time base and frame rate, and copies the audio packets (a remux: no re-encode).

Colour: frames are converted to and from RGB with the input's own YUV matrix (BT.709,
BT.601, ...; swscale's default, BT.601, when the file does not say), and the output is
tagged like the input, so a frame that is not changed comes back as it went in (up to the
encoder's loss; exactly with ``lossless=True``).

Everything here goes through PyAV (the ``elasticgl[video]`` extra). Errors about the
user's file are one-line :class:`~elasticgl.errors.UserError`.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from elasticgl.errors import UserError

#: Output containers by extension, and the video encoder each gets (lossy, lossless).
CONTAINERS = {
    ".mp4": ("libx264", "libx264rgb"),
    ".mov": ("libx264", "libx264rgb"),
    ".mkv": ("libx264", "libx264rgb"),
    ".webm": ("libvpx-vp9", "libvpx-vp9"),
}

#: Encoder options: constant quality (crf), as :mod:`elasticgl.io.video` writes animations.
ENCODER_OPTIONS = {
    "libx264": {"crf": "18", "preset": "medium"},
    "libvpx-vp9": {"crf": "24", "b": "0", "deadline": "good", "cpu-used": "4", "row-mt": "1"},
}
LOSSLESS_OPTIONS = {
    "libx264rgb": {"crf": "0", "preset": "medium"},
    "libvpx-vp9": {"lossless": "1", "deadline": "good", "cpu-used": "4", "row-mt": "1"},
}

#: FFmpeg's colour-space codes (AVColorSpace) that swscale converts with; others: default.
_SWS_COLORSPACE = {1: 1, 4: 4, 5: 5, 6: 5, 7: 7, 9: 9, 10: 9}


def _import_av() -> Any:
    try:
        import av
    except ImportError:
        raise UserError("video needs PyAV: pip install 'elasticgl[video]'") from None
    return av


def containers() -> str:
    """The output extensions, for messages."""
    return ", ".join(CONTAINERS)


@dataclass(frozen=True)
class ClipInfo:
    """What a clip holds.

    Attributes
    ----------
    path : the file
    width, height : frame size, pixels
    frames : frame count the container states (None when it does not)
    rate : the frame rate (frames per second, as the container states its average)
    time_base : the video stream's time base (seconds per timestamp unit)
    duration : seconds (None when unknown)
    audio : the codec name of each audio stream
    codec : the video codec's name
    """

    path: Path
    width: int
    height: int
    frames: int | None
    rate: Fraction
    time_base: Fraction
    duration: float | None
    audio: tuple[str, ...]
    codec: str

    def describe(self) -> str:
        """One line: size, rate, frames, audio."""
        frames = "?" if self.frames is None else str(self.frames)
        sound = ", ".join(self.audio) if self.audio else "no audio"
        return f"{self.width}x{self.height} {float(self.rate):.3g} fps, {frames} frames, {sound}"


def _open_input(path: Path) -> Any:
    av = _import_av()
    if not path.is_file():
        raise UserError(f"{path}: no such file")
    try:
        container = av.open(str(path), "r")
    except (av.error.FFmpegError, UnicodeDecodeError) as exc:
        raise UserError(f"{path}: not a video FFmpeg can read ({_short(exc)})") from None
    if not container.streams.video:
        container.close()
        raise UserError(f"{path}: has no video stream")
    return container


def _short(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text[:160]


def probe_clip(path: str | os.PathLike[str]) -> ClipInfo:
    """The :class:`ClipInfo` of the clip at ``path`` (UserError: unreadable, no video)."""
    path = Path(path)
    container = _open_input(path)
    try:
        return _info(path, container)
    finally:
        container.close()


def _info(path: Path, container: Any) -> ClipInfo:
    v = container.streams.video[0]
    rate = v.average_rate or v.guessed_rate or v.base_rate or Fraction(25)
    duration = None
    if v.duration is not None and v.time_base is not None:
        duration = float(v.duration * v.time_base)
    elif container.duration is not None:
        duration = container.duration / 1_000_000
    return ClipInfo(
        path=path,
        width=int(v.codec_context.width),
        height=int(v.codec_context.height),
        frames=int(v.frames) if v.frames else None,
        rate=Fraction(rate),
        time_base=Fraction(v.time_base) if v.time_base else Fraction(1, 90000),
        duration=duration,
        audio=tuple(a.codec_context.name for a in container.streams.audio),
        codec=str(v.codec_context.name),
    )


@dataclass
class ClipFrame:
    """One decoded video frame.

    Attributes
    ----------
    index : 0, 1, ... in presentation order
    pts : the timestamp in the stream's time base (None if the file gives none)
    time : seconds from the clip's first frame
    frame : the decoded ``av.VideoFrame`` (kept, so an unchanged frame is re-encoded from
        its own pixels)
    """

    index: int
    pts: int | None
    time: float
    frame: Any
    _rgb: np.ndarray | None = field(default=None, repr=False, compare=False)

    def rgb(self) -> np.ndarray:
        """The frame as uint8 RGB (H, W, 3), converted with the file's own YUV matrix
        (once: kept until :meth:`forget_rgb`; read-only)."""
        if self._rgb is None:
            rgb = np.ascontiguousarray(
                self.frame.to_ndarray(format="rgb24", src_colorspace=_sws(self.frame.colorspace))
            )
            rgb.flags.writeable = False
            self._rgb = rgb
        return self._rgb

    @property
    def has_rgb(self) -> bool:
        """Whether :meth:`rgb` has been converted and is kept."""
        return self._rgb is not None

    def forget_rgb(self) -> None:
        """Drop the kept RGB (a frame held for a while need not hold it)."""
        self._rgb = None

    def yuv420(self) -> np.ndarray | None:
        """The frame's planes as PyAV packs them, (H * 3 / 2, W) uint8, when it is
        ``yuv420p`` of even size (else None): a part of it can be changed in place and
        the rest kept as it was decoded, with no colour conversion."""
        f = self.frame
        if f.format.name != "yuv420p" or f.width % 2 or f.height % 2:
            return None
        return np.array(f.to_ndarray())

    @property
    def colorspace(self) -> int | None:
        """The YUV matrix swscale converts this frame with (None: its default)."""
        return _sws(self.frame.colorspace)

    def grey(self) -> np.ndarray:
        """The frame's luma as uint8 (H, W) (the Y plane; cheap: no colour conversion)."""
        return np.ascontiguousarray(self.frame.to_ndarray(format="gray"))


@dataclass
class AudioPacket:
    """An audio packet as demuxed (``stream``: its index among the audio streams)."""

    stream: int
    packet: Any


def _yuv420_planes(packed: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Views of the Y, U and V planes of a packed (H * 3 / 2, W) yuv420p array."""
    h = packed.shape[0] * 2 // 3
    w = packed.shape[1]
    flat = packed.reshape(-1)
    y = flat[: h * w].reshape(h, w)
    u = flat[h * w : h * w + h * w // 4].reshape(h // 2, w // 2)
    v = flat[h * w + h * w // 4 :].reshape(h // 2, w // 2)
    return y, u, v


def yuv420_crop_rgb(
    packed: np.ndarray, box: tuple[int, int, int, int], colorspace: int | None
) -> np.ndarray:
    """The RGB pixels of ``box = (x0, y0, x1, y1)`` (even coordinates) of a packed
    yuv420p frame, converted with ``colorspace``."""
    av = _import_av()
    x0, y0, x1, y1 = box
    y, u, v = _yuv420_planes(packed)
    parts = (
        y[y0:y1, x0:x1],
        u[y0 // 2 : y1 // 2, x0 // 2 : x1 // 2],
        v[y0 // 2 : y1 // 2, x0 // 2 : x1 // 2],
    )
    small = np.concatenate([p.reshape(-1) for p in parts]).reshape(-1, x1 - x0)
    frame = av.VideoFrame.from_ndarray(small, format="yuv420p")
    return np.ascontiguousarray(frame.to_ndarray(format="rgb24", src_colorspace=colorspace))


def yuv420_paste_rgb(
    packed: np.ndarray, box: tuple[int, int, int, int], rgb: np.ndarray, colorspace: int | None
) -> None:
    """Write ``rgb`` (of ``box``'s size) into ``box`` of a packed yuv420p frame, in place."""
    av = _import_av()
    x0, y0, x1, y1 = box
    small = av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb), format="rgb24")
    small = small.reformat(format="yuv420p", dst_colorspace=colorspace).to_ndarray()
    sy, su, sv = _yuv420_planes(small)
    y, u, v = _yuv420_planes(packed)
    y[y0:y1, x0:x1] = sy
    u[y0 // 2 : y1 // 2, x0 // 2 : x1 // 2] = su
    v[y0 // 2 : y1 // 2, x0 // 2 : x1 // 2] = sv


def _sws(colorspace: object) -> int | None:
    try:
        return _SWS_COLORSPACE.get(int(colorspace))  # type: ignore[call-overload]
    except (TypeError, ValueError):
        return None


class ClipReader:
    """Demuxes a clip in file order: its video frames decoded, its audio packets as they are.

    ``audio=False`` skips the audio (a pass that only needs the pictures). Use it in a
    ``with`` block, or :meth:`close` it.
    """

    def __init__(self, path: str | os.PathLike[str], *, audio: bool = True) -> None:
        self.path = Path(path)
        self._container = _open_input(self.path)
        self.info = _info(self.path, self._container)
        self._video = self._container.streams.video[0]
        self._video.thread_type = "AUTO"
        self._audio = list(self._container.streams.audio) if audio else []
        self._start: int | None = None

    @property
    def audio_streams(self) -> list[Any]:
        """The input's audio streams (templates for the writer's)."""
        return list(self._audio)

    @property
    def video_stream(self) -> Any:
        return self._video

    def __iter__(self) -> Iterator[ClipFrame | AudioPacket]:
        """Every video frame (:class:`ClipFrame`) and audio packet, in file order."""
        av = _import_av()
        index = 0
        streams = [self._video, *self._audio]
        audio_index = {s.index: k for k, s in enumerate(self._audio)}
        tb = self.info.time_base
        try:
            for packet in self._container.demux(*streams):
                if packet.stream.type == "audio":
                    if packet.dts is not None:  # the demuxer's flush packet has none
                        yield AudioPacket(audio_index[packet.stream.index], packet)
                    continue
                for frame in packet.decode():
                    yield self._frame(frame, index, tb)
                    index += 1
        except av.error.FFmpegError as exc:
            raise UserError(f"{self.path}: cannot decode frame {index} ({_short(exc)})") from None

    def frames(self) -> Iterator[ClipFrame]:
        """The video frames alone."""
        for item in self:
            if isinstance(item, ClipFrame):
                yield item

    def _frame(self, frame: Any, index: int, tb: Fraction) -> ClipFrame:
        pts = frame.pts
        if pts is not None and self._start is None:
            self._start = int(pts)
        if pts is None:
            time = index / float(self.info.rate)
        else:
            time = float((int(pts) - (self._start or 0)) * tb)
        return ClipFrame(index, None if pts is None else int(pts), time, frame)

    def close(self) -> None:
        """Close the file."""
        self._container.close()

    def __enter__(self) -> ClipReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class ClipWriter:
    """Writes a clip like ``reader``'s: same size, frame rate, time base and timestamps,
    its audio streams copied.

    Parameters
    ----------
    path
        The file to write (its extension picks the container, :data:`CONTAINERS`); the
        caller makes it a temporary file and renames it (see
        :func:`elasticgl.io.images.atomic_output`).
    reader
        The :class:`ClipReader` of the input.
    crf
        The encoder's constant-rate factor (None: its default in :data:`ENCODER_OPTIONS`).
    lossless
        Encode without loss (H.264 in RGB, or lossless VP9 for ``.webm``).
    extension
        The container's extension if ``path``'s own is not it.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        reader: ClipReader,
        *,
        crf: int | None = None,
        lossless: bool = False,
        extension: str | None = None,
        name: str | os.PathLike[str] | None = None,
    ) -> None:
        av = _import_av()
        self.path = Path(path)
        shown = self.path if name is None else Path(name)
        ext = (extension or self.path.suffix).lower()
        if ext not in CONTAINERS:
            raise UserError(f"{shown}: unknown video container {ext!r} (use {containers()})")
        info = reader.info
        codec = CONTAINERS[ext][1 if lossless else 0]
        options = dict((LOSSLESS_OPTIONS if lossless else ENCODER_OPTIONS)[codec])
        if crf is not None and not lossless:
            options["crf"] = str(int(crf))
        self._container = av.open(str(self.path), "w", format=_FORMATS[ext])
        try:
            stream = self._container.add_stream(codec, rate=info.rate, options=options)
            stream.width, stream.height = info.width, info.height
            src = reader.video_stream.codec_context
            self.pix_fmt = self._pix_fmt(codec, src.pix_fmt, info, lossless)
            stream.pix_fmt = self.pix_fmt
            stream.time_base = info.time_base
            stream.codec_context.time_base = info.time_base
            for name in ("colorspace", "color_range", "color_primaries", "color_trc"):
                value = getattr(src, name, None)
                if value is not None and not lossless:
                    with contextlib.suppress(AttributeError, TypeError, ValueError):
                        setattr(stream.codec_context, name, value)
            self._video = stream
            self._audio = []
            for template in reader.audio_streams:
                try:
                    self._audio.append(self._container.add_stream_from_template(template))
                except (av.error.FFmpegError, ValueError) as exc:
                    raise UserError(
                        f"{shown}: the {ext} container cannot hold the input's "
                        f"{template.codec_context.name} audio ({_short(exc)}); use .mkv"
                    ) from None
        except BaseException:
            self._container.close()
            raise
        self._colorspace = _sws(getattr(src, "colorspace", None))
        self._last_pts: int | None = None
        self.frames = 0
        self.audio_packets = 0
        self._closed = False

    @staticmethod
    def _pix_fmt(codec: str, source: str | None, info: ClipInfo, lossless: bool) -> str:
        if codec == "libx264rgb":
            return "rgb24"
        if lossless:  # VP9 lossless: 4:4:4
            return "yuv444p"
        odd = info.width % 2 or info.height % 2
        if source in ("yuv444p", "yuv422p", "yuvj444p", "yuvj422p"):
            return source.replace("yuvj", "yuv")
        return "yuv444p" if odd else "yuv420p"

    def write(
        self, item: ClipFrame, rgb: np.ndarray | None = None, *, yuv420: np.ndarray | None = None
    ) -> None:
        """Encode ``item``'s frame, or ``rgb`` (uint8 (H, W, 3)) or a packed ``yuv420``
        frame (:meth:`ClipFrame.yuv420`) in its place, at its timestamp."""
        av = _import_av()
        if yuv420 is not None:
            frame = av.VideoFrame.from_ndarray(yuv420, format="yuv420p")
            if self.pix_fmt != "yuv420p":
                frame = frame.reformat(
                    format=self.pix_fmt,
                    src_colorspace=_sws(item.frame.colorspace),
                    dst_colorspace=self._colorspace,
                )
        elif rgb is None:
            frame = item.frame
            if frame.format.name != self.pix_fmt:
                frame = frame.reformat(
                    format=self.pix_fmt,
                    src_colorspace=_sws(frame.colorspace),
                    dst_colorspace=self._colorspace,
                )
        else:
            if rgb.dtype != np.uint8 or rgb.shape != (self._video.height, self._video.width, 3):
                raise ValueError(f"frame must be uint8 RGB of the clip's size, got {rgb.shape}")
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb), format="rgb24")
            if self.pix_fmt != "rgb24":
                frame = frame.reformat(format=self.pix_fmt, dst_colorspace=self._colorspace)
        pts = item.pts if item.pts is not None else self._guess_pts(item)
        if self._last_pts is not None and pts <= self._last_pts:
            pts = self._last_pts + 1  # the encoder needs strictly increasing timestamps
        frame.pts = pts
        frame.time_base = self._video.time_base
        self._last_pts = pts
        for packet in self._video.encode(frame):
            self._container.mux(packet)
        self.frames += 1

    def _guess_pts(self, item: ClipFrame) -> int:
        return round(item.time / float(self._video.time_base))

    def copy(self, audio: AudioPacket) -> None:
        """Mux an audio packet from the input as it is."""
        packet = audio.packet
        packet.stream = self._audio[audio.stream]
        self._container.mux(packet)
        self.audio_packets += 1

    def close(self) -> None:
        """Flush the encoder and finish the file."""
        if self._closed:
            return
        self._closed = True
        try:
            for packet in self._video.encode(None):
                self._container.mux(packet)
        finally:
            self._container.close()

    def abort(self) -> None:
        """Close the file without flushing (the caller removes it)."""
        if not self._closed:
            self._closed = True
            with contextlib.suppress(Exception):
                self._container.close()

    def __enter__(self) -> ClipWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


#: FFmpeg's muxer names of the containers.
_FORMATS = {".mp4": "mp4", ".mov": "mov", ".mkv": "matroska", ".webm": "webm"}


def check_clip_output(path: str | os.PathLike[str], source: str | os.PathLike[str]) -> None:
    """Fail early (UserError) when ``path``'s container cannot take ``source``'s streams
    as :class:`ClipWriter` would write them (e.g. AAC audio in ``.webm``)."""
    import io as _io

    av = _import_av()
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in CONTAINERS:
        raise UserError(f"{path}: unknown video container {ext or '(none)'} (use {containers()})")
    with ClipReader(source) as reader, av.open(_io.BytesIO(), "w", format=_FORMATS[ext]) as out:
        for template in reader.audio_streams:
            try:
                out.add_stream_from_template(template)
            except (av.error.FFmpegError, ValueError) as exc:
                raise UserError(
                    f"{path}: the {ext} container cannot hold the input's "
                    f"{template.codec_context.name} audio ({_short(exc)}); use .mkv"
                ) from None


def write_clip(
    path: str | os.PathLike[str],
    frames: Any,
    *,
    rate: Fraction | int = 24,
    tone: float | None = None,
    lossless: bool = False,
) -> int:
    """Write uint8 RGB ``frames`` (an iterable of (H, W, 3)) as a clip at ``rate`` fps,
    with ``tone`` (Hz): a quiet sine as an AAC audio track as long as the clip. For test
    clips and benchmarks; returns the number of frames. Not atomic."""
    av = _import_av()
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in CONTAINERS:
        raise UserError(f"{path}: unknown video container {ext!r} (use {containers()})")
    codec = CONTAINERS[ext][1 if lossless else 0]
    options = dict((LOSSLESS_OPTIONS if lossless else ENCODER_OPTIONS)[codec])
    rate = Fraction(rate)
    count = 0
    with av.open(str(path), "w", format=_FORMATS[ext]) as out:
        video = out.add_stream(codec, rate=rate, options=options)
        audio = out.add_stream("aac", rate=48000) if tone is not None else None
        for rgb in frames:
            if count == 0:
                video.height, video.width = rgb.shape[:2]
                odd = rgb.shape[0] % 2 or rgb.shape[1] % 2
                video.pix_fmt = (
                    "rgb24"
                    if codec == "libx264rgb"
                    else ("yuv444p" if odd or lossless else "yuv420p")
                )
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb), format="rgb24")
            if video.pix_fmt != "rgb24":
                frame = frame.reformat(format=video.pix_fmt)
            frame.pts = count
            frame.time_base = 1 / rate
            for packet in video.encode(frame):
                out.mux(packet)
            count += 1
        for packet in video.encode(None):
            out.mux(packet)
        if audio is not None and tone is not None:
            samples = round(48000 * count / rate)
            t = np.arange(samples) / 48000.0
            wave = (0.2 * np.sin(2 * np.pi * tone * t)).astype(np.float32)[None]
            chunk = 1024
            for start in range(0, samples, chunk):
                frame = av.AudioFrame.from_ndarray(
                    np.ascontiguousarray(wave[:, start : start + chunk]),
                    format="fltp",
                    layout="mono",
                )
                frame.sample_rate = 48000
                frame.pts = start
                for packet in audio.encode(frame):
                    out.mux(packet)
            for packet in audio.encode(None):
                out.mux(packet)
    return count
