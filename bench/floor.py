"""The floor of a per-pixel pass that reads a map: one fetch and one sample against a copy.

    python bench/floor.py [--size 1024] [--repeats 15]

Inverting the warp on a coarse grid (storing T^-1 at the grid's nodes) would leave a
per-pixel pass that fetches the stored map once, bilinearly, and samples the image once.
This bench times the least such a pass can cost on this GL device, with no warp code at
all: one full-screen triangle into an RGBA8 target that

  copy      samples the RGBA8 image (the floor every column is divided by)
  rgba32f   fetches a displacement from a float map a third of the image's size (RGBA32F,
            bilinear) and samples the image there; likewise rg32f, rg16f and rg8 (the
            storage a half-float or 8-bit map would save)
  tiles     the rgba32f pass drawn as 32-px instanced quads (how the warp pass draws the
            tiles that move) instead of one triangle
  mrt       the rgba32f pass writing a second, R8 target too (the warp pass's status)

Medians of --repeats frames after warm-up, glFinish included, and each against the copy.
On the 2-core llvmpipe machine a fetch and a sample cost 1.7-1.8x the copy whatever the
map's format; the field pass of 32 vectors adds about 1.6x (bench/warp.py's "field"
column), so no warp that reads an inverse map stays within 2.5x the copy there.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import moderngl
import numpy as np

VERTEX = """#version 330
void main() {
    vec2 p = vec2(float(gl_VertexID & 1), float(gl_VertexID >> 1)) * 4.0 - 1.0;
    gl_Position = vec4(p, 0.0, 1.0);
}"""
TILE_VERTEX = """#version 330
uniform int tiles_per_row;
uniform float tile;
uniform float size;
void main() {
    vec2 t = vec2(float(gl_InstanceID % tiles_per_row), float(gl_InstanceID / tiles_per_row));
    vec2 corner = vec2(float(gl_VertexID & 1), float((gl_VertexID >> 1) & 1));
    gl_Position = vec4((t + corner) * tile / size * 2.0 - 1.0, 0.0, 1.0);
}"""
COPY = """#version 330
uniform sampler2D image;
uniform float size;
out vec4 colour;
void main() { colour = texture(image, gl_FragCoord.xy / size); }"""
FETCH = """#version 330
uniform sampler2D image;
uniform sampler2D map;
uniform float size;
layout(location = 0) out vec4 colour;
#if STATUS
layout(location = 1) out vec4 status;
#endif
void main() {
    vec2 d = texture(map, gl_FragCoord.xy / size).xy;
    colour = texture(image, (gl_FragCoord.xy - d) / size);
#if STATUS
    status = vec4(0.0);
#endif
}"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--size", type=int, default=1024, help="image side in pixels")
    parser.add_argument("--repeats", type=int, default=15)
    args = parser.parse_args()
    size = args.size
    ctx = moderngl.create_standalone_context(backend="egl")
    rng = np.random.default_rng(0)
    image = ctx.texture((size, size), 4, rng.integers(0, 256, (size, size, 4), np.uint8))
    image.filter = (moderngl.LINEAR, moderngl.LINEAR)
    out = ctx.texture((size, size), 4)
    status = ctx.texture((size, size), 1)
    target = ctx.framebuffer([out])
    target_mrt = ctx.framebuffer([out, status])
    nodes = size // 3 + 2
    maps = {}
    for name, components, dtype, numpy_type in (
        ("rgba32f", 4, "f4", np.float32),
        ("rg32f", 2, "f4", np.float32),
        ("rg16f", 2, "f2", np.float16),
        ("rg8", 2, "f1", np.uint8),
    ):
        data = rng.uniform(0, 255 if dtype == "f1" else 2, (nodes, nodes, components))
        texture = ctx.texture((nodes, nodes), components, data.astype(numpy_type), dtype=dtype)
        texture.filter = (moderngl.LINEAR, moderngl.LINEAR)
        maps[name] = texture

    def program(vertex: str, fragment: str, status_out: bool = False) -> moderngl.Program:
        source = fragment.replace("#version 330", f"#version 330\n#define STATUS {int(status_out)}")
        prog = ctx.program(vertex_shader=vertex, fragment_shader=source)
        prog["size"].value = float(size)  # type: ignore[union-attr]
        return prog

    def pass_of(prog: moderngl.Program, fbo, texture, *, tiles: bool = False) -> Callable[[], None]:  # type: ignore[no-untyped-def]
        vao = ctx.vertex_array(prog, [])
        if tiles:
            prog["tiles_per_row"].value = size // 32  # type: ignore[union-attr]
            prog["tile"].value = 32.0  # type: ignore[union-attr]

        def run() -> None:
            fbo.use()
            image.use(0)
            prog["image"].value = 0  # type: ignore[union-attr]
            if texture is not None:
                texture.use(1)
                prog["map"].value = 1  # type: ignore[union-attr]
            if tiles:
                vao.render(moderngl.TRIANGLE_STRIP, vertices=4, instances=(size // 32) ** 2)
            else:
                vao.render(moderngl.TRIANGLES, vertices=3)
            ctx.finish()

        return run

    passes = {"copy": pass_of(program(VERTEX, COPY), target, None)}
    for name, texture in maps.items():
        passes[name] = pass_of(program(VERTEX, FETCH), target, texture)
    passes["tiles"] = pass_of(program(TILE_VERTEX, FETCH), target, maps["rgba32f"], tiles=True)
    passes["mrt"] = pass_of(program(VERTEX, FETCH, True), target_mrt, maps["rgba32f"])
    times: dict[str, list[float]] = {k: [] for k in passes}
    for run in passes.values():
        run()
        run()
    for _ in range(args.repeats):
        for name, run in passes.items():
            start = time.perf_counter()
            run()
            times[name].append((time.perf_counter() - start) * 1000)
    print(f"GL: {ctx.info['GL_RENDERER']}; {size}x{size}, map {nodes}x{nodes} nodes")
    copy = statistics.median(times["copy"])
    for name, values in times.items():
        ms = statistics.median(values)
        print(f"{name:>8} {ms:7.2f} ms {ms / copy:6.2f}x")
    ctx.release()


if __name__ == "__main__":
    main()
