"""Render passes. Each owns its programs, vertex arrays and framebuffers, has ``render()``
and ``release()``, and is handed a context: it never creates one. The ImGui pass
(:mod:`elasticgl.gpu.passes.imgui`, the preview's panel) needs ``imgui-bundle`` and is not
imported here."""

from elasticgl.gpu.passes.copy import CopyPass
from elasticgl.gpu.passes.detail import DetailPass
from elasticgl.gpu.passes.present import PresentPass
from elasticgl.gpu.passes.warp import WarpPass

__all__ = ["CopyPass", "DetailPass", "PresentPass", "WarpPass"]
