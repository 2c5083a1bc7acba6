#version 330 core
// Evaluates the elastic field d and its Jacobian (eq. 3-6, E1) on a coarse grid, one
// texel per grid node, for the warp pass to sample bilinearly (FIELD_FROM_TEXTURE = 1).
// Node (i, j) sits at field_origin + (i, j) * field_step in image pixels.
#include "controls.glsl"

uniform vec2 field_origin;
uniform float field_step;

layout(location = 0) out vec4 field_d_j0;  // (d.x, d.y, J[0].x, J[0].y)
layout(location = 1) out vec4 field_j1;    // (J[1].x, J[1].y, 0, 0)

void main() {
    vec2 p = field_origin + (gl_FragCoord.xy - 0.5) * field_step;
    vec2 d;
    mat2 J;
    elastic_field(p, d, J);
    field_d_j0 = vec4(d, J[0]);
    field_j1 = vec4(J[1], 0.0, 0.0);
}
