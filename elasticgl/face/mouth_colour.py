"""The colours of a mouth's interior (docs/mouth.md, "The interior"): CIE Lab, a face's
Lab statistics (skin, lips, sclera) and the move of a photo's or donor's colours into the
subject's light."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from elasticgl.core.dtypes import to_float
from elasticgl.core.grid import inside_polygon

__all__ = [
    "FaceColours",
    "face_colours",
    "lab_to_srgb",
    "match_colour",
    "srgb_to_lab",
]


def srgb_to_lab(rgb: np.ndarray) -> np.ndarray:
    """CIE L*a*b* (D65) of sRGB values in [0, 1], shape (..., 3)."""
    c = np.asarray(rgb, dtype=np.float64)
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    m = np.array(
        [[0.4124564, 0.3575761, 0.1804375], [0.2126729, 0.7151522, 0.0721750],
         [0.0193339, 0.1191920, 0.9503041]]
    )  # fmt: skip
    xyz = lin @ m.T / np.array([0.95047, 1.0, 1.08883])
    f = np.where(xyz > (6 / 29) ** 3, np.cbrt(xyz), xyz / (3 * (6 / 29) ** 2) + 4 / 29)
    return np.stack(
        [116 * f[..., 1] - 16, 500 * (f[..., 0] - f[..., 1]), 200 * (f[..., 1] - f[..., 2])],
        axis=-1,
    )


def lab_to_srgb(lab: np.ndarray) -> np.ndarray:
    """The inverse of :func:`srgb_to_lab`, clipped to [0, 1]."""
    lab = np.asarray(lab, dtype=np.float64)
    fy = (lab[..., 0] + 16) / 116
    f = np.stack([fy + lab[..., 1] / 500, fy, fy - lab[..., 2] / 200], axis=-1)
    xyz = np.where(f > 6 / 29, f**3, 3 * (6 / 29) ** 2 * (f - 4 / 29))
    xyz = xyz * np.array([0.95047, 1.0, 1.08883])
    m = np.array(
        [[3.2404542, -1.5371385, -0.4985314], [-0.9692660, 1.8760108, 0.0415560],
         [0.0556434, -0.2040259, 1.0572252]]
    )  # fmt: skip
    lin = np.clip(xyz @ m.T, 0.0, 1.0)
    return np.where(lin <= 0.0031308, 12.92 * lin, 1.055 * lin ** (1 / 2.4) - 0.055)


@dataclass(frozen=True)
class FaceColours:
    """Lab means (and the skin's spread) of a face's skin, lips and sclera; ``skin_high``
    the lightness of its lit skin (the cheeks' 90th percentile; None: the mean plus 1.28
    spreads, as a normal spread would give)."""

    skin: np.ndarray
    skin_std: np.ndarray
    lips: np.ndarray
    sclera: np.ndarray
    skin_high: float | None = None

    @property
    def highlight(self) -> float:
        """The lit skin's lightness (L*)."""
        if self.skin_high is not None:
            return float(self.skin_high)
        return float(self.skin[0] + 1.28 * self.skin_std[0])


def _polygon_mask(shape: tuple[int, int], polygon: np.ndarray) -> np.ndarray:
    """bool (H, W): pixel centres inside ``polygon`` (even-odd rule)."""
    height, width = shape
    x0, y0 = np.floor(polygon.min(axis=0)).astype(int)
    x1, y1 = np.ceil(polygon.max(axis=0)).astype(int)
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, width), min(y1, height)
    mask = np.zeros(shape, dtype=bool)
    if x0 >= x1 or y0 >= y1:
        return mask
    ys, xs = np.mgrid[y0:y1, x0:x1] + 0.5
    mask[y0:y1, x0:x1] = inside_polygon(np.stack([xs, ys], axis=-1), polygon)
    return mask


def face_colours(image: np.ndarray, points: np.ndarray) -> FaceColours:
    """The Lab statistics :func:`procedural_interior` and :func:`match_colour` use.

    Skin: both cheeks (between the eye's lower lid, the nose and the mouth corner); lips:
    the outer lip ring outside the inner one; sclera: the brightest quarter of both eyes.
    """
    with np.errstate(under="ignore"):  # fading terms that round to 0 are 0
        return _face_colours(image, points)


def _face_colours(image: np.ndarray, points: np.ndarray) -> FaceColours:
    rgb = to_float(image)[..., :3]
    shape = rgb.shape[:2]
    pts = np.asarray(points, dtype=np.float64)
    lab = srgb_to_lab(rgb)
    cheeks = np.zeros(shape, dtype=bool)
    for eye, nose, corner, jaw in ((41, 31, 48, 3), (46, 35, 54, 13)):
        cheeks |= _polygon_mask(shape, pts[[eye, nose, corner, jaw]])
    lips = _polygon_mask(shape, pts[48:60]) & ~_polygon_mask(shape, pts[60:68])
    eyes = _polygon_mask(shape, pts[36:42]) | _polygon_mask(shape, pts[42:48])

    def mean(mask: np.ndarray, fallback: np.ndarray) -> np.ndarray:
        return lab[mask].mean(axis=0) if mask.sum() >= 4 else fallback

    skin = mean(cheeks, np.array([65.0, 12.0, 18.0]))
    skin_std = lab[cheeks].std(axis=0) if cheeks.sum() >= 4 else np.array([8.0, 3.0, 4.0])
    lip = mean(lips, skin + np.array([-12.0, 14.0, 2.0]))
    if eyes.sum() >= 8:
        bright = lab[eyes][:, 0] >= np.quantile(lab[eyes][:, 0], 0.75)
        sclera = lab[eyes][bright].mean(axis=0)
    else:
        sclera = np.array([min(skin[0] + 20.0, 88.0), 0.0, 4.0])
    high = float(np.quantile(lab[cheeks][:, 0], 0.9)) if cheeks.sum() >= 4 else None
    return FaceColours(skin, np.maximum(skin_std, 1e-3), lip, sclera, high)


def match_colour(lab: np.ndarray, source: FaceColours, target: FaceColours) -> np.ndarray:
    """Move Lab colours (..., 3) from ``source``'s light onto ``target``'s.

    Lightness: shifted by the skins' means; below the skin's mean scaled by their spreads'
    ratio (0.7-1 times), above it by the ratio of their lit skins' rise over the mean
    (:attr:`FaceColours.highlight`), never more than 1 nor than the spreads' ratio, nor
    than the room to white (``(100 - L_t) / (100 - L_s)`` of the skins): a white stays at
    most white, so a donor's clipped teeth are not clipped again on a lighter face and the
    teeth and the lines between them keep their shading. A contrast is shrunk for a flat
    photo but never stretched: a sepia print with a deep shadow on half the face has a wide
    spread, not whiter teeth nor a blacker mouth. A face matched to itself is unchanged.
    Colour: the sclera is the white of each photo, so its ``(a, b)`` is the light's cast;
    a colour's offset from the source's white is scaled by how saturated the target's
    skin is against its white relative to the source's (0 on a grey photo, at most 1.5),
    then added to the target's white. A grey photo's interior is grey, a sepia one's sepia.
    """
    lab = np.asarray(lab, dtype=np.float64)
    ratio = float(np.clip(target.skin_std[0] / source.skin_std[0], 0.7, 1.0))
    out = np.empty_like(lab)
    rel = lab[..., 0] - source.skin[0]
    lit = (target.highlight - target.skin[0]) / max(source.highlight - source.skin[0], 1e-3)
    above = float(np.clip(min(ratio, lit), 0.5, 1.0))
    # and no more than keeps white white: a lighter skin leaves less room above it, and a
    # shift would clip the teeth and the lines between them into one flat white (a dark
    # donor's teeth, 30-45 L* above its skin, on a light face: a white blob)
    above = min(above, (100.0 - target.skin[0]) / max(100.0 - source.skin[0], 1e-3))
    out[..., 0] = target.skin[0] + rel * np.where(rel > 0, above, ratio)
    white_s, white_t = _white_ab(source), _white_ab(target)
    chroma_s = float(np.hypot(*(source.skin[1:] - white_s)))
    chroma_t = float(np.hypot(*(target.skin[1:] - white_t)))
    saturation = float(np.clip(chroma_t / max(chroma_s, 1e-3), 0.0, 1.5))
    out[..., 1:] = white_t + (lab[..., 1:] - white_s) * saturation
    return out


def _white_ab(colours: FaceColours) -> np.ndarray:
    """The ``(a, b)`` of a photo's white: its sclera's, no more saturated than its skin (a
    grey photo's white is grey: its sclera's faint tint is the detector's noise, not the
    light, and would tint the teeth blue)."""
    sclera = np.asarray(colours.sclera[1:], dtype=np.float64)
    skin = float(np.hypot(*colours.skin[1:]))
    return sclera * min(1.0, skin / max(float(np.hypot(*sclera)), 1e-3))
