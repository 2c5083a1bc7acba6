"""Dense motion between two registered photos of a face, for the dense fit (docs/method.md E4).

68 landmarks say nothing about the cheeks; the skin texture does. After the expressive photo
is aligned to the neutral one (its head motion removed), :func:`face_flow` computes the
optical flow between them inside the face with OpenCV's DIS (dense inverse search,
``pip install 'elasticgl[fit]'``, the ``opencv-python-headless`` package), both ways:

- forward ``f``: the neutral photo's content at ``y`` is at ``y + f(y)`` in the aligned
  expressive photo (the forward semantics of a control vector's displacement, docs/method.md 2);
- backward ``b``: the same from the expressive photo to the neutral one.

Forward-backward consistency: where the flow is right, ``b(y + f(y)) = -f(y)``; the error
``e = |f(y) + b(y + f(y))|`` gives the confidence ``exp(-e^2 / (2 tau^2))`` with ``tau =``
:data:`FB_TAU_IOD` (0 beyond :data:`FB_REJECT_IOD`): occlusions (teeth appearing), light
changes and flat regions with no texture get little weight. :func:`flow_samples` keeps the
flow at points of a grid (:data:`SAMPLE_SPACING_IOD`) over the face region
(:func:`face_region`: the landmarks' convex hull grown by :data:`REGION_MARGIN_IOD`) with
their confidences; the fit weights them so.

The flow is computed on a crop of the face scaled so that the IOD is at most
:data:`FLOW_IOD_PX` pixels (DIS works at a fixed patch size; larger faces gain nothing but
time), on grey images whose mean and contrast inside the face are matched.
"""

from __future__ import annotations

import importlib.util
import math
from dataclasses import dataclass

from typing import Any

import numpy as np

from elasticgl.errors import UserError
from elasticgl.face.frame import interocular_distance

#: How to get the optical flow.
INSTALL_HINT = "pip install 'elasticgl[fit]' (opencv-python-headless)"
#: The flow is computed with the face scaled to at most this IOD (pixels).
FLOW_IOD_PX = 90.0
#: Forward-backward error scale of the confidence (IOD): 1 % of the IOD.
FB_TAU_IOD = 0.01
#: Forward-backward errors above this (IOD) give confidence 0.
FB_REJECT_IOD = 0.03
#: Spacing of the flow samples (IOD).
SAMPLE_SPACING_IOD = 0.06
#: The face region is the landmarks' convex hull grown by this (IOD).
REGION_MARGIN_IOD = 0.15


def flow_available() -> bool:
    """True when OpenCV (the ``fit`` extra) is installed: the dense fit can run."""
    try:
        return importlib.util.find_spec("cv2") is not None
    except (ImportError, ValueError):
        return False


def _cv2() -> Any:
    try:
        import cv2
    except ImportError:
        raise UserError(f"the dense fit needs OpenCV: {INSTALL_HINT}") from None
    return cv2


@dataclass(frozen=True)
class FaceFlow:
    """The flow between the neutral photo and the aligned expressive one, on a crop.

    Attributes
    ----------
    box : (x0, y0, x1, y1) the crop in neutral pixels
    forward : (h, w, 2) float64 flow in neutral pixels at the crop's pixel centres
    confidence : (h, w) float64 in [0, 1], from the forward-backward check
    fb_error : (h, w) float64 forward-backward error, neutral pixels
    """

    box: tuple[int, int, int, int]
    forward: np.ndarray
    confidence: np.ndarray
    fb_error: np.ndarray


@dataclass(frozen=True)
class FlowSamples:
    """Flow samples for the fit: points, motions and confidences (neutral pixels).

    Attributes
    ----------
    points : (N, 2) sample positions in the neutral photo
    motion : (N, 2) where the content there moved, ``f(points)``
    confidence : (N,) weights in [0, 1]
    spacing_px : the grid spacing, pixels
    """

    points: np.ndarray
    motion: np.ndarray
    confidence: np.ndarray
    spacing_px: float

    def __len__(self) -> int:
        return len(self.points)

    @property
    def used(self) -> np.ndarray:
        """(N,) bool: the samples that passed the forward-backward check (confidence > 0)."""
        return self.confidence > 0

    def mean_error(self, field: np.ndarray | None = None) -> float:
        """Mean end-point error ``|motion - field|`` over the used samples (pixels).

        ``field`` is (N, 2) predicted motion at the points; None: no motion (the error
        is the mean flow length).
        """
        used = self.used
        if not used.any():
            return float("nan")
        diff = self.motion[used] - (0.0 if field is None else field[used])
        return float(np.mean(np.hypot(diff[:, 0], diff[:, 1])))


def _hull(points: np.ndarray) -> np.ndarray:
    """Convex hull (counter-clockwise in a y-down frame's maths sense) of (N, 2) points."""
    pts = sorted(map(tuple, np.asarray(points, dtype=np.float64)))

    def cross(o: tuple, a: tuple, b: tuple) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[tuple] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list[tuple] = []
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


def inside_region(points: np.ndarray, landmarks: np.ndarray, margin: float) -> np.ndarray:
    """(N,) bool: ``points`` within ``margin`` of the landmarks' convex hull (same units)."""
    hull = _hull(landmarks)
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    ok = np.ones(len(p), dtype=bool)
    for a, b in zip(hull, np.roll(hull, -1, axis=0), strict=True):
        edge = b - a
        normal = np.array([edge[1], -edge[0]]) / math.hypot(*edge)  # outward for this order
        ok &= (p - a) @ normal <= margin
    return ok


def face_region(landmarks: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(H, W) bool mask of the face region: the hull grown by :data:`REGION_MARGIN_IOD`."""
    height, width = shape
    ys, xs = np.mgrid[0:height, 0:width]
    centres = np.stack([xs + 0.5, ys + 0.5], axis=-1).reshape(-1, 2)
    margin = REGION_MARGIN_IOD * interocular_distance(landmarks)
    return inside_region(centres, landmarks, margin).reshape(height, width)


def _grey(image: np.ndarray) -> np.ndarray:
    rgb = np.asarray(image[..., :3], dtype=np.float64)
    return rgb @ np.array([0.299, 0.587, 0.114])


def face_flow(
    neutral_image: np.ndarray, aligned_image: np.ndarray, neutral_landmarks: np.ndarray
) -> FaceFlow:
    """Forward flow and its confidence from the neutral photo to the aligned expressive one.

    Parameters
    ----------
    neutral_image, aligned_image : uint8 (H, W, 3|4), the same size; the second is the
        expressive photo with its head motion removed (it lies on the neutral photo)
    neutral_landmarks : (68, 2) neutral landmarks, pixels

    Raises
    ------
    UserError
        OpenCV is not installed (:data:`INSTALL_HINT`).
    """
    cv2 = _cv2()
    lm = np.asarray(neutral_landmarks, dtype=np.float64)
    height, width = neutral_image.shape[:2]
    iod = interocular_distance(lm)
    pad = (REGION_MARGIN_IOD + 0.25) * iod
    x0 = max(0, math.floor(lm[:, 0].min() - pad))
    y0 = max(0, math.floor(lm[:, 1].min() - pad))
    x1 = min(width, math.ceil(lm[:, 0].max() + pad))
    y1 = min(height, math.ceil(lm[:, 1].max() + pad))
    zoom = min(1.0, FLOW_IOD_PX / iod)
    size = (max(8, round((x1 - x0) * zoom)), max(8, round((y1 - y0) * zoom)))

    mask = face_region(lm - (x0, y0), (y1 - y0, x1 - x0))
    crops = []
    for image in (neutral_image, aligned_image):
        grey = _grey(image[y0:y1, x0:x1])
        mean, std = grey[mask].mean(), max(grey[mask].std(), 1e-3)
        grey = np.clip(128.0 + 48.0 * (grey - mean) / std, 0, 255).astype(np.uint8)
        crops.append(cv2.resize(grey, size, interpolation=cv2.INTER_AREA))
    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    fwd = dis.calc(crops[0], crops[1], None).astype(np.float64)
    bwd = dis.calc(crops[1], crops[0], None).astype(np.float64)
    # forward-backward: b at y + f(y), bilinear (OpenCV's pixel centres are integers)
    h, w = fwd.shape[:2]
    gy, gx = np.mgrid[0:h, 0:w].astype(np.float32)
    map_x = gx + fwd[..., 0].astype(np.float32)
    map_y = gy + fwd[..., 1].astype(np.float32)
    back = cv2.remap(
        bwd.astype(np.float32), map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
    ).astype(np.float64)
    error = np.hypot(*(fwd + back).transpose(2, 0, 1))
    outside = (map_x < 0) | (map_y < 0) | (map_x > w - 1) | (map_y > h - 1)
    # back to neutral pixels at the crop's own pixel grid
    sx, sy = (x1 - x0) / w, (y1 - y0) / h
    full = (x1 - x0, y1 - y0)
    fwd_px = fwd * (sx, sy)
    fwd_px = cv2.resize(fwd_px.astype(np.float32), full, interpolation=cv2.INTER_LINEAR)
    err_px = cv2.resize((error * 0.5 * (sx + sy)).astype(np.float32), full)
    out_px = cv2.resize(outside.astype(np.uint8), full, interpolation=cv2.INTER_NEAREST) > 0
    err_px = err_px.astype(np.float64)
    tau, reject = FB_TAU_IOD * iod, FB_REJECT_IOD * iod
    confidence = np.where((err_px <= reject) & ~out_px, np.exp(-(err_px**2) / (2.0 * tau**2)), 0.0)
    return FaceFlow((x0, y0, x1, y1), fwd_px.astype(np.float64), confidence, err_px)


def flow_samples(flow: FaceFlow, neutral_landmarks: np.ndarray) -> FlowSamples:
    """The flow at grid points over the face region (:data:`SAMPLE_SPACING_IOD` apart)."""
    lm = np.asarray(neutral_landmarks, dtype=np.float64)
    iod = interocular_distance(lm)
    x0, y0, x1, y1 = flow.box
    step = SAMPLE_SPACING_IOD * iod
    xs = np.arange(x0 + 0.5 * step, x1, step)
    ys = np.arange(y0 + 0.5 * step, y1, step)
    points = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    points = points[inside_region(points, lm, REGION_MARGIN_IOD * iod)]
    col = np.clip(np.floor(points[:, 0] - x0).astype(int), 0, x1 - x0 - 1)
    row = np.clip(np.floor(points[:, 1] - y0).astype(int), 0, y1 - y0 - 1)
    points = np.stack([x0 + col + 0.5, y0 + row + 0.5], axis=1)
    return FlowSamples(
        points=points,
        motion=flow.forward[row, col],
        confidence=flow.confidence[row, col],
        spacing_px=step,
    )
