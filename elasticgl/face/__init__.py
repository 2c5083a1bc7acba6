"""Faces: landmarks, the canonical face frame, presets, detail regions and the fit.

Import rule: may use :mod:`elasticgl.core` and :mod:`elasticgl.io`; never moderngl or glfw.
"""
