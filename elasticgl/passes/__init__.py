"""Render passes. Each owns its programs, vertex arrays and framebuffers, has ``render()``
and ``release()``, and is handed a context: it never creates one."""

from .copy import CopyPass
from .detail import DetailPass
from .warp import WarpPass

__all__ = ["CopyPass", "DetailPass", "WarpPass"]
