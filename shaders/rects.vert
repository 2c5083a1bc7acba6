#version 330 core
// Instance k draws rectangle rect_first + k of the `rects` texture as a four-vertex strip:
// the warp pass draws its moving tiles with warp.frag and the others with copy.frag
// (docs/method.md 4.2: beyond every vector's cutoff d = 0, so the warp is a copy there).
// Rectangles are (x0, y0, x1, y1) in pixels of the render target, RECTS_PER_ROW a row.
// requires: RECTS_PER_ROW

uniform sampler2D rects;    // RGBA32F, NEAREST: one rectangle a texel
uniform int rect_first;     // the first rectangle of this draw
uniform vec2 target_size;   // (W, H) in pixels

void main() {
    int index = rect_first + gl_InstanceID;
    vec4 rect = texelFetch(rects, ivec2(index % RECTS_PER_ROW, index / RECTS_PER_ROW), 0);
    vec2 corner = vec2(float(gl_VertexID & 1), float((gl_VertexID >> 1) & 1));
    vec2 pixel = mix(rect.xy, rect.zw, corner);
    gl_Position = vec4(pixel / target_size * 2.0 - 1.0, 0.0, 1.0);
}
