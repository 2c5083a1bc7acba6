"""The one cache of prepared details (docs/method.md E5b): a spec on an image, prepared once.

Preparing a :class:`~elasticgl.face.detail.DetailSpec` for an image (align the photo, even
out its bands against the image's, draw the mask) is the dearest step of a detail render,
and a frame loop (the preview, an animation, a batch of one image) asks for the same one
again and again. :data:`DETAILS` keeps the last few results, each under

- the spec's :attr:`~elasticgl.face.detail.DetailSpec.preparation_key` (specs that differ
  only in strength share one: the strength is the blend weight, not part of the
  preparation), and the image's (H, W);
- a private copy of the image's RGB, compared element for element (``np.array_equal``)
  with the image asked for: the gains are measured on it, so an image edited in place or
  another image of the same size is prepared again.

Memory: each entry holds the prepared source and mask and the copy of the image's RGB, about
11 bytes a pixel; two are kept (an animation moving between two presets' details).

Thread-safe: the table is read and written under a lock; preparations run outside it (two
threads asking for one new key may both prepare it).
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from elasticgl.core.detail import PreparedDetail

if TYPE_CHECKING:
    from elasticgl.face.detail import DetailSpec


@dataclass(frozen=True, eq=False)
class _Entry:
    target: np.ndarray  # read-only copy of the image's RGB the gains were measured on
    prepared: PreparedDetail


class DetailCache:
    """Prepared details by (spec, image): :meth:`prepare` returns the kept value when the
    spec's preparation and the image are the same, else prepares and keeps it (the last
    ``size`` of them)."""

    def __init__(self, size: int = 2) -> None:
        self.size = int(size)
        self._lock = threading.Lock()
        self._entries: OrderedDict[tuple[object, tuple[int, int]], _Entry] = OrderedDict()
        #: statistic: how many preparations ran (tests and benches count it)
        self.prepared = 0

    def prepare(self, spec: DetailSpec, image: np.ndarray) -> PreparedDetail:
        """``spec`` prepared for ``image`` (uint8 (H, W, 3|4); the gains are measured on it).

        Raises
        ------
        UserError
            The detail source cannot be read, or its levels do not fit the image.
        ValueError
            ``image`` is not a uint8 (H, W, 3|4) array.
        """
        if not isinstance(image, np.ndarray) or image.dtype != np.uint8:
            raise ValueError(
                f"image must be a uint8 ndarray, got {getattr(image, 'dtype', image)!r}"
            )
        if image.ndim != 3 or image.shape[2] not in (3, 4):
            raise ValueError(f"image must have shape (H, W, 3) or (H, W, 4), got {image.shape}")
        shape = (int(image.shape[0]), int(image.shape[1]))
        rgb = image[..., :3]
        key = (spec.preparation_key, shape)
        with self._lock:
            entry = self._entries.get(key)
            if entry is not None:
                self._entries.move_to_end(key)
        if entry is not None and np.array_equal(entry.target, rgb):
            return entry.prepared
        if spec.transfer == "ratio":  # docs/method.md E8: the frame times a ratio image
            mask, ratio = spec.prepare_ratio(shape)
            prepared = PreparedDetail(
                np.ascontiguousarray(rgb), mask, mode=spec.mode, transfer="ratio", ratio=ratio
            )
        else:
            source, mask = spec.prepare(shape, target=rgb)
            prepared = PreparedDetail(
                source, mask, levels=spec.levels, mode=spec.mode, first_level=spec.first_level
            )
        target = np.array(rgb, copy=True)
        target.flags.writeable = False
        with self._lock:
            self.prepared += 1
            self._entries[key] = _Entry(target, prepared)
            self._entries.move_to_end(key)
            while len(self._entries) > self.size:
                self._entries.popitem(last=False)
        return prepared

    def clear(self) -> None:
        """Forget every prepared detail."""
        with self._lock:
            self._entries.clear()


#: The process's cache of prepared details (:class:`DetailCache`).
DETAILS = DetailCache()
