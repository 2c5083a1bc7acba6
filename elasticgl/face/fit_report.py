"""The fit's report image (``elasticgl fit --report``): the pair side by side with the
neutral, target and fitted landmarks and the fitted vectors, drawn with Pillow.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from elasticgl.face.fit_dense import FitResult, _describe, _pct, _warp_affine, align_photo

if TYPE_CHECKING:
    from elasticgl.face.flow import FlowSamples


#: Colours of the report's marks.
_NEUTRAL_COLOUR = (255, 255, 255)
_TARGET_COLOUR = (255, 60, 90)
_FIT_COLOUR = (40, 220, 255)


def _font(size: int) -> Any:
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1: the bitmap font only
        return ImageFont.load_default()


def _crop_box(result: FitResult, shape: tuple[int, int]) -> tuple[int, int, int, int]:
    pts = np.vstack([result.neutral, result.target, result.fitted])
    margin = 0.35 * result.iod_px
    height, width = shape
    x0 = max(0, math.floor(pts[:, 0].min() - margin))
    y0 = max(0, math.floor(pts[:, 1].min() - margin))
    x1 = min(width, math.ceil(pts[:, 0].max() + margin))
    y1 = min(height, math.ceil(pts[:, 1].max() + margin))
    return x0, y0, max(x1, x0 + 1), max(y1, y0 + 1)


def draw_report(
    result: FitResult,
    neutral_image: np.ndarray,
    expressive_image: np.ndarray,
    warped: np.ndarray,
    *,
    title: str = "elasticgl fit",
    panel_height: int = 520,
    exaggerate: float | None = None,
) -> np.ndarray:
    """The fit report: residuals and choices as text over four (six) panels of the face.

    1. The neutral photo with the neutral landmarks (white), the expressive landmarks
       mapped onto it by the head motion (red) and the fitted motion (cyan arrows from
       each neutral landmark); motions are drawn ``exaggerate`` times their length
       (default: so the largest is about 0.3 IOD, at least x1).
    2. The fitted control vectors on the neutral photo (:func:`elasticgl.io.overlay.draw_controls`).
    3. The neutral photo warped by the fitted preset (``warped``, rendered by the caller
       with :class:`elasticgl.Renderer`).
    4. The expressive photo, aligned to the neutral one by the head motion.
    5. (A dense fit.) The optical flow used: arrows on the samples (a subset), drawn
       ``exaggerate`` times their length, green to red by falling confidence; samples
       that failed the forward-backward check as grey dots.
    6. (A dense fit.) What the fit leaves: the flow minus the fitted warp at the samples,
       at the same scale.

    Parameters
    ----------
    result : the fit
    neutral_image, warped : uint8 (H, W, 3|4), the neutral photo and its warp
    expressive_image : uint8 (H', W', 3|4), the expressive photo (any size)
    title : the first line of text
    panel_height : height of each panel in pixels

    Returns
    -------
    uint8 (H_report, W_report, 3) RGB array.
    """
    from PIL import Image, ImageDraw

    shape = neutral_image.shape[:2]
    if result.head is not None:
        aligned = align_photo(result.head, expressive_image, shape)
    else:
        aligned = _warp_affine(expressive_image, result.head_motion, (shape[1], shape[0]))
    x0, y0, x1, y1 = _crop_box(result, shape)
    scale = panel_height / (y1 - y0)
    panel_w = max(1, round((x1 - x0) * scale))

    def panel(image: np.ndarray) -> Image.Image:
        crop = Image.fromarray(np.ascontiguousarray(image[y0:y1, x0:x1, :3]))
        return crop.resize((panel_w, panel_height), Image.Resampling.LANCZOS)

    def at(p: np.ndarray) -> tuple[float, float]:
        # elasticgl puts pixel centres at +0.5, Pillow at integers
        return ((p[0] - x0) * scale - 0.5, (p[1] - y0) * scale - 0.5)

    target_motion = result.target - result.neutral
    fitted_motion = result.fitted - result.neutral
    longest = float(np.max(np.hypot(*target_motion.T))) if len(target_motion) else 0.0
    if exaggerate is None:
        exaggerate = max(1.0, round(0.3 * result.iod_px / longest)) if longest > 0 else 1.0

    marks = panel(neutral_image)
    marks = Image.blend(marks, Image.new("RGB", marks.size, (0, 0, 0)), 0.35)
    draw = ImageDraw.Draw(marks, "RGBA")
    dot = max(2.0, panel_height / 220.0)
    line = max(1, round(panel_height / 260.0))
    for n, t, f in zip(result.neutral, target_motion, fitted_motion, strict=True):
        start = at(n)
        tip = at(n + exaggerate * f)
        goal = at(n + exaggerate * t)
        draw.line([start, tip], fill=(*_FIT_COLOUR, 255), width=line + 1)
        _arrow_head(draw, start, tip, size=3.5 * dot, fill=(*_FIT_COLOUR, 255))
        draw.ellipse(
            [goal[0] - dot, goal[1] - dot, goal[0] + dot, goal[1] + dot],
            fill=(*_TARGET_COLOUR, 255),
        )
        draw.ellipse(
            [start[0] - dot, start[1] - dot, start[0] + dot, start[1] + dot],
            fill=(*_NEUTRAL_COLOUR, 255),
            outline=(0, 0, 0, 255),
        )

    from elasticgl.io.overlay import draw_controls

    zoom = max(1, math.ceil(scale))
    drawn = draw_controls(neutral_image, result.controls, scale=zoom)
    vectors = Image.fromarray(drawn[y0 * zoom : y1 * zoom, x0 * zoom : x1 * zoom])
    vectors = vectors.resize((panel_w, panel_height), Image.Resampling.LANCZOS)

    font_size = max(12, round(panel_height / 30))
    small = _font(font_size)
    big = _font(round(font_size * 1.3))
    gap = max(6, font_size // 2)
    line_h = round(font_size * 1.45)
    mirrored = sum(1 for v in result.preset.vectors if v.mirror)
    white, grey, yellow = (255, 255, 255), (215, 215, 215), (255, 235, 150)
    lines = [
        (
            f"landmark residual RMS:  before (no warp) {result.rms_before_px:.2f} px "
            f"= {result.rms_before_pct:.2f}% IOD;  after the fit {result.rms_after_px:.2f} px "
            f"= {result.rms_after_pct:.2f}% IOD",
            yellow,
        ),
        (
            f"{result.vector_count} control vectors ({len(result.preset.vectors)} in the preset, "
            f"{mirrored} mirrored); lambda {result.lam:g}; "
            f"held-out RMS {_pct(result.cv_rms)}",
            grey,
        ),
        (
            f"fold check: min Jacobian det {result.min_det:.2f} (folds at <= 0);  "
            f"IOD {result.iod_px:.1f} px",
            grey,
        ),
        (
            "head motion removed: "
            + (result.head.describe() if result.head else _describe(result.head_motion)),
            grey,
        ),
        (result.unexplained_line(), yellow),
    ]
    if result.preset.mouth is not None:
        lines.append((result.mouth_line(), grey))
    if result.samples is not None:
        lines.insert(
            1,
            (
                f"dense residual (mean flow end-point error over the face, "
                f"{int(result.samples.used.sum())} samples):  before (no warp) "
                f"{result.dense_before_pct:.2f}% IOD;  after the fit "
                f"{result.dense_after_pct:.2f}% IOD",
                yellow,
            ),
        )
    else:
        lines.insert(1, ("dense residual: n/a (landmarks only)", grey))
    grid = [
        (
            marks,
            [
                (f"motion x{exaggerate:g}:  ", white),
                ("neutral  ", _NEUTRAL_COLOUR),
                ("expressive (aligned)  ", _TARGET_COLOUR),
                ("fitted", _FIT_COLOUR),
            ],
        ),
        (vectors, [("fitted vectors: point, direction (d0), sigma circle", white)]),
        (panel(warped), [("neutral warped by the fit", white)]),
        (panel(aligned), [("expressive photo (head motion removed)", white)]),
    ]
    if result.samples is not None and result.sample_fit is not None:
        samples = result.samples
        for name, motion in (
            ("optical flow used", samples.motion),
            ("flow minus the fitted warp", samples.motion - result.sample_fit),
        ):
            image = panel(neutral_image)
            image = Image.blend(image, Image.new("RGB", image.size, (0, 0, 0)), 0.45)
            _draw_samples(image, samples, motion, at, exaggerate, line, dot)
            grid.append((image, [(f"{name} x{exaggerate:g}", white)]))
    width = 2 * panel_w + 3 * gap
    measure = ImageDraw.Draw(Image.new("RGB", (1, 1)))
    lines = [
        (part, colour)
        for text, colour in lines
        for part in _wrap(text, lambda t: measure.textlength(t, font=small), width - 2 * gap)
    ]
    text_h = gap + round(line_h * 1.3) + len(lines) * line_h + gap
    cell_h = panel_height + line_h + gap
    height = text_h + math.ceil(len(grid) / 2) * cell_h
    canvas = Image.new("RGB", (width, height), (24, 24, 28))
    draw = ImageDraw.Draw(canvas)
    draw.text((gap, gap), title, fill=white, font=big)
    y = gap + round(line_h * 1.3)
    for text, colour in lines:
        draw.text((gap, y), text, fill=colour, font=small)
        y += line_h
    for k, (image, caption) in enumerate(grid):
        px = gap + (k % 2) * (panel_w + gap)
        py = text_h + (k // 2) * cell_h
        canvas.paste(image, (px, py))
        x = px
        for text, colour in caption:
            draw.text((x, py + panel_height + gap // 3), text, fill=colour, font=small)
            x += round(draw.textlength(text, font=small))
    return np.asarray(canvas, dtype=np.uint8).copy()


def _wrap(text: str, length: Any, width: float) -> list[str]:
    """``text`` split at ``"; "`` or ``" ("`` into lines no longer than ``width`` (if it can)."""
    out = []
    while length(text) > width:
        cuts = [i for i in range(len(text)) if text.startswith(("; ", " ("), i)]
        fits = [i for i in cuts if length(text[:i]) <= width and text[:i].strip()]
        if not fits:
            break
        cut = fits[-1]
        out.append(text[: cut + (1 if text[cut] == ";" else 0)])
        text = "    " + text[cut + 1 :].lstrip()
    return [*out, text]


def _draw_samples(
    image: Any,
    samples: FlowSamples,
    motion: np.ndarray,
    at: Any,
    exaggerate: float,
    line: int,
    dot: float,
) -> None:
    """Arrows of ``motion`` at every other flow sample, coloured by confidence."""
    from PIL import ImageDraw

    draw = ImageDraw.Draw(image, "RGBA")
    step = max(1.0, 2.0 * samples.spacing_px)
    keep = np.ones(len(samples), dtype=bool)
    cells = np.floor(samples.points / step).astype(int)
    _unique, first = np.unique(cells, axis=0, return_index=True)
    keep[:] = False
    keep[first] = True
    for p, m, c in zip(samples.points[keep], motion[keep], samples.confidence[keep], strict=True):
        start = at(p)
        if c <= 0:
            draw.ellipse(
                [
                    start[0] - 0.6 * dot,
                    start[1] - 0.6 * dot,
                    start[0] + 0.6 * dot,
                    start[1] + 0.6 * dot,
                ],
                fill=(150, 150, 150, 200),
            )
            continue
        colour = (round(255 * (1 - c)), round(80 + 175 * c), 60, 255)
        tip = at(p + exaggerate * m)
        draw.line([start, tip], fill=colour, width=line)
        _arrow_head(draw, start, tip, size=2.5 * dot, fill=colour)


def _arrow_head(
    draw: Any, start: tuple[float, float], tip: tuple[float, float], *, size: float, fill: Any
) -> None:
    dx, dy = tip[0] - start[0], tip[1] - start[1]
    length = math.hypot(dx, dy)
    if length < 1.5:
        return
    ux, uy = dx / length, dy / length
    size = min(size, 0.6 * length)
    back = (tip[0] - size * ux, tip[1] - size * uy)
    left = (back[0] - 0.5 * size * uy, back[1] + 0.5 * size * ux)
    right = (back[0] + 0.5 * size * uy, back[1] - 0.5 * size * ux)
    draw.polygon([tip, left, right], fill=fill)
