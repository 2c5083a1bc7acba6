"""The GPU side: the GL context, shader loading, the passes, the pipeline and the renderer.

Import rule: this is the only subpackage (with :mod:`elasticgl.apps.preview`'s window
shell) that imports moderngl; nothing outside it imports from it at module level, so
``import elasticgl`` and every non-GPU module stay free of GL.
"""
