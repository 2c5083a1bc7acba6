"""The prepared detail: what the GPU's detail pass takes, made on the CPU (docs/method.md E5b).

:meth:`elasticgl.face.detail.DetailSpec.prepare` aligns the expressive photo to the target,
evens out its bands against the target's and draws the mask; the result, for one spec on
one image, is a :class:`PreparedDetail`. The one cache of them is
:data:`elasticgl.face.detail_cache.DETAILS`; the GPU layer (:mod:`elasticgl.gpu`) receives
these values and never calls face code.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, TypeAlias, get_args

import numpy as np

from elasticgl.core.grid import DETAIL_MODES, DetailMode

#: How the detail is carried: ``"bands"`` replaces Laplacian bands (docs/method.md E5),
#: ``"ratio"`` multiplies by a ratio image (E5c, Liu, Shan and Zhang 2001).
DetailTransfer: TypeAlias = Literal["bands", "ratio"]
DETAIL_TRANSFERS: tuple[DetailTransfer, ...] = get_args(DetailTransfer)


@dataclass(frozen=True, eq=False)
class PreparedDetail:
    """The detail pass's input for one image: its arrays private read-only copies; values
    are compared by identity (the GPU uploads a new one, keeps the one it holds).

    Attributes
    ----------
    source
        uint8 (H, W, 3): the target with its bands ``first_level .. levels - 1`` replaced
        by the aligned photo's (:meth:`~elasticgl.face.detail.DetailSpec.prepare`).
    mask
        float32 (H, W) in [0, 1]: where the source's bands are taken.
    levels, mode, first_level
        As :func:`elasticgl.core.reference.transfer_detail`. The strength is not part of
        it: it is the blend weight, set per frame.
    transfer
        ``"bands"`` (the pyramid pass) or ``"ratio"`` (the ratio pass, docs/method.md E5c:
        ``source`` is then the target itself and unused, ``levels`` 1).
    ratio
        With ``"ratio"``: float32 (H, W), the limited fine log ratio ``q``
        (:func:`elasticgl.core.detail_ratio.apply_ratio`); None with ``"bands"``.
    """

    source: np.ndarray
    mask: np.ndarray
    levels: int = 1
    mode: DetailMode = "luma"
    first_level: int = 0
    transfer: DetailTransfer = "bands"
    ratio: np.ndarray | None = None

    def __post_init__(self) -> None:
        source, mask = self.source, self.mask
        if not isinstance(source, np.ndarray) or source.dtype != np.uint8 or source.ndim != 3:
            raise ValueError(f"source must be a uint8 ndarray (H, W, 3), got {source!r:.60}")
        if source.shape[2] != 3:
            raise ValueError(f"source must have shape (H, W, 3), got {source.shape}")
        if not isinstance(mask, np.ndarray) or mask.shape != source.shape[:2]:
            raise ValueError(f"mask must be an ndarray of shape {source.shape[:2]}")
        if self.mode not in DETAIL_MODES:
            raise ValueError(f"mode must be one of {DETAIL_MODES}, got {self.mode!r}")
        levels, first = self.levels, self.first_level
        if isinstance(levels, bool) or not isinstance(levels, (int, np.integer)) or levels < 1:
            raise ValueError(f"levels must be a whole number >= 1, got {levels!r}")
        if isinstance(first, bool) or not isinstance(first, (int, np.integer)):
            raise ValueError(f"first_level must be a whole number, got {first!r}")
        if not 0 <= first < levels:
            raise ValueError(f"first_level must be 0..levels - 1, got {first!r}")
        if mask.dtype.kind != "f":
            raise ValueError(f"mask must be a float ndarray in [0, 1], got dtype {mask.dtype}")
        if self.transfer not in DETAIL_TRANSFERS:
            raise ValueError(f"transfer must be one of {DETAIL_TRANSFERS}, got {self.transfer!r}")
        ratio = self.ratio
        if (ratio is None) != (self.transfer == "bands"):
            raise ValueError("a ratio array is given with transfer 'ratio', and only then")
        if ratio is not None and (
            not isinstance(ratio, np.ndarray)
            or ratio.shape != mask.shape
            or ratio.dtype.kind != "f"
            or not np.all(np.isfinite(ratio))
        ):
            raise ValueError(f"ratio must be a finite float ndarray of shape {mask.shape}")
        set_ = object.__setattr__
        set_(self, "levels", int(levels))
        set_(self, "first_level", int(first))
        names = ("source", "mask") if ratio is None else ("source", "mask", "ratio")
        for name in names:  # a private read-only copy: the value cannot change
            array = np.array(getattr(self, name), copy=True)
            array.flags.writeable = False
            set_(self, name, array)

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) of the image it was prepared for."""
        return (int(self.source.shape[0]), int(self.source.shape[1]))
