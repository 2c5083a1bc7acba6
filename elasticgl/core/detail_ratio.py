"""The ratio-image step of docs/method.md E5c, in NumPy: the GPU ratio pass's reference.

The ratio pass (``shaders/detail_ratio.frag``) multiplies each colour of the warped frame
``T`` by ``exp(s m q)``: ``q`` the limited fine log ratio of an expressive photo over its
own neutral (:func:`elasticgl.face.detail_ratio.log_ratio`), ``m`` the mask, ``s`` the
strength. Like :func:`elasticgl.core.reference.transfer_detail` it works in float grey
levels [0, 255], as the GPU's tolerance is stated in levels.
"""

from __future__ import annotations

import numpy as np


def apply_ratio(
    image: np.ndarray, ratio: np.ndarray, mask: np.ndarray, *, strength: float = 1.0
) -> np.ndarray:
    """``T exp(strength m q)`` per colour channel, alpha unchanged (docs/method.md E5c).

    Parameters
    ----------
    image
        ndarray (H, W, 3) or (H, W, 4), uint8 or float, in grey levels 0-255.
    ratio
        float ndarray (H, W): ``q``, the log ratio.
    mask
        float ndarray (H, W) in [0, 1]: ``m``.
    strength
        ``s`` >= 0; 0 gives ``image`` exactly.

    Returns
    -------
    float64 ndarray of ``image``'s shape, in levels, not clipped or rounded.
    """
    t = np.asarray(image, dtype=np.float64)
    q = np.asarray(ratio, dtype=np.float64)
    m = np.asarray(mask, dtype=np.float64)
    if t.ndim != 3 or t.shape[2] not in (3, 4):
        raise ValueError(f"image must have shape (H, W, 3) or (H, W, 4), got {t.shape}")
    if q.shape != t.shape[:2] or m.shape != t.shape[:2]:
        raise ValueError(f"ratio and mask must have shape {t.shape[:2]}, got {q.shape}, {m.shape}")
    strength = float(strength)
    if not (strength >= 0.0 and np.isfinite(strength)):
        raise ValueError(f"strength must be finite and >= 0, got {strength!r}")
    out: np.ndarray = t.copy()
    out[..., :3] *= np.exp(strength * m * q)[..., None]
    return out
