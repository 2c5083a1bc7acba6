"""Files and streams: images, TOML, scenes, timelines, video, drawings and progress bars.

Import rule: may use :mod:`elasticgl.core`; never moderngl or glfw.
"""
