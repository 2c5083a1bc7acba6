"""Render passes. Each owns its programs, vertex arrays and framebuffers, has ``render()``
and ``release()``, and is handed a context: it never creates one."""

from elasticgl.gpu.passes.copy import CopyPass
from elasticgl.gpu.passes.detail import DetailPass
from elasticgl.gpu.passes.warp import WarpPass

__all__ = ["CopyPass", "DetailPass", "WarpPass"]
