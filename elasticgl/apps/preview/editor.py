"""The preview window's editing model: vectors, selection, drags, undo, hit testing.

Pure Python (no GL, no glfw) so it is tested without a window. Every coordinate here is in
image pixels (origin top-left, y down, docs/method.md section 2) except in :class:`Letterbox`,
which maps between the image and the window's framebuffer pixels.

Gestures follow the paper's Figure 1: a control vector is a red control point ``P1`` and a
green direction point. Dragging the red point moves the vector, dragging the green point
turns it (only the direction counts, docs/method.md 1.1); scrolling over a vector scales its
sigma (and sigma_q with it), Shift+scroll changes d0. Each gesture is one undo step: the
changes of one drag, of consecutive scroll notches on one vector or of one slider drag are
merged (:meth:`Editor.end_gesture` closes a gesture).
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence
from dataclasses import dataclass

from elasticgl.core.controls import ControlVector

#: sigma is multiplied by this per scroll notch (up enlarges).
SIGMA_STEP = 1.1
#: d0 changes by this many pixels per Shift+scroll notch.
D0_STEP = 0.5
#: smallest sigma a scroll can reach, pixels.
MIN_SIGMA = 0.5
#: a new vector's sigma and d0 when there are none to copy from (pixels), and its angle.
DEFAULT_SIGMA = 15.0
DEFAULT_D0 = 5.0
DEFAULT_ANGLE = 90.0
#: undo steps kept.
HISTORY = 500

POINT = "point"
TIP = "tip"
RING = "ring"


@dataclass(frozen=True)
class Hit:
    """What a position hits: vector ``index``, its ``part`` (``point``, ``tip`` or ``ring``:
    inside the 1-sigma ellipse) and the distance in image pixels (normalised for ``ring``)."""

    index: int
    part: str
    distance: float


@dataclass(frozen=True)
class Letterbox:
    """Where an image of ``image_size`` is drawn in a canvas: fit, aspect kept, centred, or
    zoomed and panned (:class:`View`).

    All fields are framebuffer pixels with the origin at the top-left of the window;
    ``x, y, width, height`` is the drawn rectangle (integers, so the GL viewport is exact),
    which a zoomed view makes larger than the ``canvas`` (x, y, width, height) it is shown in.
    """

    image_size: tuple[int, int]
    x: int
    y: int
    width: int
    height: int
    canvas: tuple[float, float, float, float] | None = None

    @classmethod
    def fit(
        cls,
        image_size: tuple[int, int],
        canvas: tuple[float, float, float, float],
        *,
        zoom: float = 1.0,
        centre: tuple[float, float] | None = None,
    ) -> Letterbox:
        """Fit ``image_size = (W, H)`` into ``canvas = (x, y, w, h)`` (framebuffer pixels),
        magnified ``zoom`` times, with image point ``centre`` (default: the image's centre)
        at the canvas's centre."""
        iw, ih = image_size
        cx, cy, cw, ch = canvas
        scale = zoom * min(cw / iw, ch / ih) if cw > 0 and ch > 0 else 0.0
        width = max(1, round(iw * scale))
        height = max(1, round(ih * scale))
        if centre is None:
            x = round(cx + (cw - width) / 2)
            y = round(cy + (ch - height) / 2)
        else:
            x = round(cx + cw / 2 - centre[0] * width / iw)
            y = round(cy + ch / 2 - centre[1] * height / ih)
        return cls((iw, ih), x, y, width, height, (cx, cy, cw, ch))

    @property
    def scale(self) -> tuple[float, float]:
        """Framebuffer pixels per image pixel, horizontally and vertically."""
        return (self.width / self.image_size[0], self.height / self.image_size[1])

    def to_image(self, fx: float, fy: float) -> tuple[float, float]:
        """Framebuffer pixel position (top-left origin) -> image pixels."""
        sx, sy = self.scale
        return ((fx - self.x) / sx, (fy - self.y) / sy)

    def to_framebuffer(self, x: float, y: float) -> tuple[float, float]:
        """Image pixels -> framebuffer pixel position (top-left origin)."""
        sx, sy = self.scale
        return (self.x + x * sx, self.y + y * sy)

    def contains(self, fx: float, fy: float) -> bool:
        """Whether a framebuffer position lies on the drawn image."""
        return self.x <= fx < self.x + self.width and self.y <= fy < self.y + self.height

    def gl_viewport(self, framebuffer_height: int) -> tuple[int, int, int, int]:
        """The rectangle as a GL viewport (origin bottom-left)."""
        return (self.x, framebuffer_height - self.y - self.height, self.width, self.height)

    def visible(self, framebuffer_height: int) -> tuple[int, int, int, int] | None:
        """The part of the rectangle inside the canvas, as a GL viewport (origin bottom-left);
        None when none of the image is in view."""
        x0, y0, x1, y1 = self.x, self.y, self.x + self.width, self.y + self.height
        if self.canvas is not None:
            cx, cy, cw, ch = self.canvas
            x0, y0 = max(x0, math.floor(cx)), max(y0, math.floor(cy))
            x1, y1 = min(x1, math.ceil(cx + cw)), min(y1, math.ceil(cy + ch))
        if x1 <= x0 or y1 <= y0:
            return None
        return (x0, framebuffer_height - y1, x1 - x0, y1 - y0)


#: The zoom range of a :class:`View`, relative to the image fitted to the canvas.
MIN_ZOOM = 0.5
MAX_ZOOM = 32.0
#: The zoom changes by this factor per wheel notch (Ctrl+wheel) and per + / - key.
ZOOM_STEP = 1.25
#: :meth:`View.frame` leaves this fraction of the framed box's size free on each side.
FRAME_MARGIN = 0.15


@dataclass
class View:
    """The canvas's zoom and pan: ``zoom`` times the fitted size, with image point ``centre``
    (pixels; None: the image's centre) at the canvas's centre. Kept in image terms, so a
    resized window keeps what it frames."""

    zoom: float = 1.0
    centre: tuple[float, float] | None = None

    def box(
        self, image_size: tuple[int, int], canvas: tuple[float, float, float, float]
    ) -> Letterbox:
        """Where the image is drawn in ``canvas`` (framebuffer pixels) with this view."""
        return Letterbox.fit(image_size, canvas, zoom=self.zoom, centre=self.centre)

    def reset(self) -> None:
        """The whole image, fitted (zoom 1, centred)."""
        self.zoom, self.centre = 1.0, None

    def _clamped(self, box: Letterbox, x: float, y: float) -> tuple[float, float]:
        iw, ih = box.image_size  # the canvas centre stays on the image: it cannot get lost
        return (min(max(x, 0.0), float(iw)), min(max(y, 0.0), float(ih)))

    def zoom_at(self, box: Letterbox, fx: float, fy: float, factor: float) -> None:
        """Zoom by ``factor`` (clamped to [MIN_ZOOM, MAX_ZOOM]) keeping the image point under
        framebuffer position (fx, fy) where it is; ``box`` is the current :meth:`box`."""
        zoom = min(max(self.zoom * factor, MIN_ZOOM), MAX_ZOOM)
        if zoom == self.zoom or box.canvas is None:
            return
        px, py = box.to_image(fx, fy)
        cx, cy, cw, ch = box.canvas
        iw, ih = box.image_size
        scale = zoom * min(cw / iw, ch / ih)
        self.zoom = zoom
        self.centre = self._clamped(
            box, px - (fx - (cx + cw / 2)) / scale, py - (fy - (cy + ch / 2)) / scale
        )

    def pan(self, box: Letterbox, dfx: float, dfy: float) -> None:
        """Move the image by (dfx, dfy) framebuffer pixels (a middle-button drag)."""
        iw, ih = box.image_size
        x, y = self.centre if self.centre is not None else (iw / 2, ih / 2)
        sx, sy = box.scale
        self.centre = self._clamped(box, x - dfx / sx, y - dfy / sy)

    def frame(
        self,
        bounds: tuple[float, float, float, float],
        image_size: tuple[int, int],
        canvas: tuple[float, float, float, float],
        *,
        margin: float = FRAME_MARGIN,
    ) -> None:
        """Zoom and pan so that ``bounds`` (x0, y0, x1, y1, image pixels: the face's
        landmarks) fill the canvas with ``margin`` of their size free on each side."""
        x0, y0, x1, y1 = bounds
        iw, ih = image_size
        _cx, _cy, cw, ch = canvas
        w = max(x1 - x0, 1.0) * (1 + 2 * margin)
        h = max(y1 - y0, 1.0) * (1 + 2 * margin)
        fit = min(cw / iw, ch / ih)
        if fit <= 0:
            return
        self.zoom = min(max(min(cw / (w * fit), ch / (h * fit)), MIN_ZOOM), MAX_ZOOM)
        self.centre = ((x0 + x1) / 2, (y0 + y1) / 2)


def handle_position(c: ControlVector, min_length: float = 0.0) -> tuple[float, float]:
    """The green direction point drawn for ``c``: ``P1 + max(d0, min_length) * u``.

    ``min_length`` (image pixels) keeps the handle grabbable for small ``d0``.
    """
    ux, uy = c.direction
    length = max(c.d0, min_length)
    if length <= 0:
        length = c.sigma
    return (c.x + length * ux, c.y + length * uy)


def _ring_distance(c: ControlVector, x: float, y: float) -> float:
    """Distance of (x, y) from ``P1`` in units of the 1-sigma ellipse (1 on the ellipse)."""
    ux, uy = c.direction
    rx, ry = x - c.x, y - c.y
    ri = rx * ux + ry * uy
    rq = -rx * uy + ry * ux
    sq = c.sigma_q
    return math.hypot(ri / c.sigma, rq / sq)


def hit_test(
    controls: Sequence[ControlVector],
    x: float,
    y: float,
    *,
    tolerance: float,
    min_length: float = 0.0,
    prefer: int | None = None,
) -> Hit | None:
    """The vector part at image position (x, y), or None.

    A red or green point within ``tolerance`` image pixels wins (the nearest; on a tie the
    vector ``prefer``, then the red point); otherwise the vector whose 1-sigma ellipse
    contains the position most centrally is hit as ``ring``.
    """
    best: tuple[float, int, int, Hit] | None = None
    for k, c in enumerate(controls):
        for rank, (part, (px, py)) in enumerate(
            ((POINT, (c.x, c.y)), (TIP, handle_position(c, min_length)))
        ):
            d = math.hypot(x - px, y - py)
            if d <= tolerance:
                key = (d, 0 if k == prefer else 1, rank, Hit(k, part, d))
                if best is None or key[:3] < best[:3]:
                    best = key
    if best is not None:
        return best[3]
    ring: Hit | None = None
    for k, c in enumerate(controls):
        d = _ring_distance(c, x, y)
        if d <= 1.0 and (ring is None or d < ring.distance):
            ring = Hit(k, RING, d)
    return ring


def _moved(c: ControlVector, dx: float, dy: float) -> ControlVector:
    changes: dict[str, object] = {"x": c.x + dx, "y": c.y + dy}
    if c.toward is not None:
        changes["toward"] = (c.toward[0] + dx, c.toward[1] + dy)
    return c.replace(**changes)


def angle_towards(c: ControlVector, x: float, y: float) -> float | None:
    """The angle in [0, 360) degrees (CCW on screen from +x) from ``P1`` to (x, y); None at
    ``P1``."""
    dx, dy = x - c.x, y - c.y
    if dx == 0 and dy == 0:
        return None
    return math.degrees(math.atan2(-dy, dx)) % 360.0


@dataclass
class _Drag:
    index: int
    part: str
    start: tuple[float, float]  # cursor at the press, image pixels
    grab: tuple[float, float]  # the grabbed point minus the cursor at the press
    original: ControlVector
    gesture: int


#: an undo step: the vectors, the selection and the vectors' sides
_State = tuple[tuple[ControlVector, ...], int | None, tuple[str | None, ...]]


def _padded(sides: Sequence[str | None], count: int) -> tuple[str | None, ...]:
    """``sides`` cut or padded with None to ``count`` entries."""
    return tuple(sides[:count]) + (None,) * max(0, count - len(sides))


class Editor:
    """The vectors being edited, the selection, the current drag and the undo history.

    ``controls`` are the vectors at full intensity in image pixels; ``sides`` each one's
    ``side`` of the mouth seam (a scene's ``"upper"``, ``"lower"``, ``"both"``, or None where
    it names none; a new vector names none); ``revision`` grows by one on every change, so a
    view can tell when to re-upload them.
    """

    def __init__(self, controls: Sequence[ControlVector] = (), *, history: int = HISTORY) -> None:
        self.controls: tuple[ControlVector, ...] = tuple(controls)
        self.sides: tuple[str | None, ...] = (None,) * len(self.controls)
        self.selected: int | None = None
        self.revision = 0
        self._undo: list[_State] = []
        self._redo: list[_State] = []
        self._history = history
        self._gesture_key: object = None
        self._gestures = 0
        self.drag: _Drag | None = None

    # -- history ----------------------------------------------------------------------------
    def _commit(
        self,
        controls: Sequence[ControlVector],
        *,
        key: object = None,
        sides: Sequence[str | None] | None = None,
    ) -> None:
        """Make ``controls`` current; one undo step unless ``key`` continues the gesture.
        ``sides`` are theirs (default: the current ones, None for vectors added at the end)."""
        controls = tuple(controls)
        if sides is None:
            sides = self.sides[: len(controls)]
        named = _padded(sides, len(controls))
        if controls == self.controls and named == self.sides:
            return
        if key is None or key != self._gesture_key:
            self._undo.append((self.controls, self.selected, self.sides))
            del self._undo[: -self._history]
        self._gesture_key = key
        self._redo.clear()
        self.controls = controls
        self.sides = named
        if self.selected is not None and self.selected >= len(controls):
            self.selected = None
        self.revision += 1

    def end_gesture(self) -> None:
        """Close the current gesture: the next change is a new undo step."""
        self._gesture_key = None

    @property
    def can_undo(self) -> bool:
        """Whether :meth:`undo` has something to undo."""
        return bool(self._undo)

    @property
    def can_redo(self) -> bool:
        """Whether :meth:`redo` has something to redo."""
        return bool(self._redo)

    def undo(self) -> bool:
        """Go back one step; False if there is none."""
        self.cancel_drag()
        if not self._undo:
            return False
        self._redo.append((self.controls, self.selected, self.sides))
        self.controls, self.selected, self.sides = self._undo.pop()
        self._gesture_key = None
        self.revision += 1
        return True

    def redo(self) -> bool:
        """Redo the last undone step; False if there is none."""
        self.cancel_drag()
        if not self._redo:
            return False
        self._undo.append((self.controls, self.selected, self.sides))
        self.controls, self.selected, self.sides = self._redo.pop()
        self._gesture_key = None
        self.revision += 1
        return True

    # -- whole-set changes ------------------------------------------------------------------
    def replace_all(
        self,
        controls: Sequence[ControlVector],
        *,
        record: bool = True,
        sides: Sequence[str | None] = (),
    ) -> None:
        """Replace every vector (a reload from disk), with their ``sides`` (missing ones:
        None); an undo step when ``record``."""
        self.cancel_drag()
        self.end_gesture()
        if record:
            self._commit(controls, sides=sides)
        else:
            self.controls = tuple(controls)
            self.sides = _padded(sides, len(self.controls))
            self._undo.clear()
            self._redo.clear()
            self.revision += 1
        self.end_gesture()
        if self.selected is not None and self.selected >= len(self.controls):
            self.selected = None

    def update(self, index: int, **changes: object) -> None:
        """Change fields of vector ``index`` (``x``, ``y``, ``sigma``, ``sigma_q``, ``d0``,
        ``angle``); a slider drag of one field is one undo step.

        Raises ValueError for invalid values (the vector is left as it was).
        """
        new = self.controls[index].replace(**changes)
        controls = list(self.controls)
        controls[index] = new
        self._commit(controls, key=("edit", index, tuple(sorted(changes))))

    def add(self, x: float, y: float) -> int:
        """Add a vector at (x, y) like the selected one (or the median of all); select it."""
        if self.controls:
            like = (
                self.controls[self.selected]
                if self.selected is not None
                else ControlVector(
                    x,
                    y,
                    statistics.median(c.sigma for c in self.controls),
                    statistics.median(c.d0 for c in self.controls),
                    angle=DEFAULT_ANGLE,
                )
            )
            sigma, d0 = like.sigma, like.d0
            sigma_q = like.sigma_q
        else:
            sigma, d0, sigma_q = DEFAULT_SIGMA, DEFAULT_D0, None
        self.end_gesture()
        self._commit(
            (*self.controls, ControlVector(x, y, sigma, d0, angle=DEFAULT_ANGLE, sigma_q=sigma_q))
        )
        self.end_gesture()
        self.selected = len(self.controls) - 1
        return self.selected

    def delete(self, index: int | None = None) -> bool:
        """Remove vector ``index`` (default: the selected one); False if there is none."""
        index = self.selected if index is None else index
        if index is None or not 0 <= index < len(self.controls):
            return False
        self.cancel_drag()
        self.end_gesture()
        self._commit(
            self.controls[:index] + self.controls[index + 1 :],
            sides=self.sides[:index] + self.sides[index + 1 :],
        )
        self.end_gesture()
        self.selected = None
        return True

    # -- pointer gestures -------------------------------------------------------------------
    def press(self, x: float, y: float, *, tolerance: float, min_length: float = 0.0) -> Hit | None:
        """A button press at image position (x, y): select what it hits, start a drag on a
        red or green point. A press on nothing clears the selection."""
        self.cancel_drag()
        hit = hit_test(
            self.controls, x, y, tolerance=tolerance, min_length=min_length, prefer=self.selected
        )
        self.end_gesture()
        if hit is None:
            self.selected = None
            return None
        self.selected = hit.index
        c = self.controls[hit.index]
        if hit.part in (POINT, TIP):
            px, py = (c.x, c.y) if hit.part == POINT else handle_position(c, min_length)
            self._gestures += 1
            self.drag = _Drag(hit.index, hit.part, (x, y), (px - x, py - y), c, self._gestures)
        return hit

    def move(self, x: float, y: float) -> bool:
        """The cursor moved to (x, y) during a drag; True if a vector changed."""
        drag = self.drag
        if drag is None:
            return False
        c = drag.original
        if drag.part == POINT:
            new = _moved(c, x - drag.start[0], y - drag.start[1])
        else:
            angle = angle_towards(c, x + drag.grab[0], y + drag.grab[1])
            if angle is None:
                return False
            new = c.replace(angle=angle)
        controls = list(self.controls)
        controls[drag.index] = new
        before = self.revision
        self._commit(controls, key=("drag", drag.gesture))
        return self.revision != before

    def release(self) -> None:
        """The button was released: the drag (if any) ends as one undo step."""
        self.drag = None
        self.end_gesture()

    def cancel_drag(self) -> None:
        """Forget a drag in progress (its changes stay; undo reverts them)."""
        if self.drag is not None:
            self.drag = None
            self.end_gesture()

    def scroll(
        self,
        x: float,
        y: float,
        notches: float,
        *,
        d0: bool = False,
        tolerance: float,
        min_length: float = 0.0,
    ) -> Hit | None:
        """Scroll over image position (x, y): ``notches`` > 0 enlarges sigma (times
        :data:`SIGMA_STEP` per notch; sigma_q keeps its ratio) or, with ``d0``, adds
        :data:`D0_STEP` pixels per notch to d0 (never below 0). Returns the vector hit."""
        hit = hit_test(
            self.controls, x, y, tolerance=tolerance, min_length=min_length, prefer=self.selected
        )
        if hit is None or notches == 0:
            return hit
        c = self.controls[hit.index]
        if d0:
            new = c.replace(d0=max(0.0, c.d0 + D0_STEP * notches))
            key: object = ("d0", hit.index)
        else:
            factor = SIGMA_STEP**notches
            sigma = max(MIN_SIGMA, c.sigma * factor)
            sq = c.sigma_q
            new = c.replace(sigma=sigma, sigma_q=sq * sigma / c.sigma)
            key = ("sigma", hit.index)
        controls = list(self.controls)
        controls[hit.index] = new
        self._commit(controls, key=key)
        self.selected = hit.index
        return hit
