"""Warp fields of batch outputs: ``.field.npy`` and Middlebury ``.flo`` files, landmarks.

A field is float32 (H, W, 2): at ``[j, i]`` the input position (x, y), pixels, that output
pixel centre (i + 0.5, j + 0.5) samples (:meth:`elasticgl.gpu.renderer.Renderer.field`).
NumPy only.
"""

from __future__ import annotations

import io
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from elasticgl.core import reference
from elasticgl.core.controls import ControlVector
from elasticgl.core.grid import pixel_centres

#: The tag that opens a Middlebury ``.flo`` file (the float 202021.25, b"PIEH").
FLO_TAG = 202021.25


def field_paths(output: Path) -> tuple[Path, Path]:
    """(``x.field.npy``, ``x.flo``) beside ``output`` ``x.png``."""
    stem = output.name[: -len(output.suffix)] if output.suffix else output.name
    return output.with_name(f"{stem}.field.npy"), output.with_name(f"{stem}.flo")


def npy_bytes(field: np.ndarray) -> bytes:
    """The ``.npy`` file of a float32 (H, W, 2) field."""
    buffer = io.BytesIO()
    np.save(buffer, np.ascontiguousarray(field, dtype=np.float32), allow_pickle=False)
    return buffer.getvalue()


def flo_bytes(field: np.ndarray) -> bytes:
    """The Middlebury ``.flo`` file of a field: the flow from each output pixel to its source.

    The flow at ``[j, i]`` is ``field[j, i] - (i + 0.5, j + 0.5)`` (pixels): where the
    output pixel's content was in the input.
    """
    field = np.asarray(field, dtype=np.float32)
    height, width = field.shape[:2]
    flow = (field - pixel_centres((height, width)).astype(np.float32)).astype("<f4")
    header = np.array([FLO_TAG], "<f4").tobytes() + np.array([width, height], "<i4").tobytes()
    return header + flow.tobytes()


def read_flo(path: str | os.PathLike[str]) -> np.ndarray:
    """Read a Middlebury ``.flo`` file: float32 (H, W, 2) flow (u, v), pixels."""
    data = Path(path).read_bytes()
    if len(data) < 12 or np.frombuffer(data[:4], "<f4")[0] != np.float32(FLO_TAG):
        raise ValueError(f"{path}: not a Middlebury .flo file")
    width, height = (int(v) for v in np.frombuffer(data[4:12], "<i4"))
    return np.frombuffer(data[12:], "<f4").reshape(height, width, 2).astype(np.float32)


def push_forward(points: np.ndarray, controls: Sequence[ControlVector]) -> np.ndarray:
    """Where input points land in the output: ``T(p) = p + d(p)`` (eq. 3-6), float64 (N, 2)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if not controls:
        return pts.copy()
    with np.errstate(under="ignore"):  # far from every vector the terms are exact zeros
        return pts + reference.displacement(pts, controls)
