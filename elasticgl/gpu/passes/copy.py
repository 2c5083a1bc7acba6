"""A plain 1:1 textured copy: the memory floor the bench measures against."""

from __future__ import annotations

import moderngl

from elasticgl.gpu.gl import load_program, release, set_uniform


class CopyPass:
    """Copy a texture into a framebuffer of the same size."""

    def __init__(self, ctx: moderngl.Context) -> None:
        self.ctx = ctx
        self.program = load_program(ctx, "fullscreen.vert", "copy.frag")
        self.vao = ctx.vertex_array(self.program, [])

    def render(self, source: moderngl.Texture, target: moderngl.Framebuffer) -> None:
        """Draw ``source`` into ``target``."""
        target.use()
        source.use(location=0)
        set_uniform(self.program, "source", 0)
        self.vao.render(moderngl.TRIANGLES, vertices=3)

    def release(self) -> None:
        """Release the program and vertex array."""
        release(self.ctx, self.vao, self.program)
