#version 330 core
// Evaluates one vector's elastic force and Jacobian (eq. 3-6, E1) at a node of the coarse
// field grid of docs/method.md 4.3;
// the field pass adds the vectors up by blending (ONE, ONE) into two float targets, for
// the warp pass to sample bilinearly (FIELD_FROM_TEXTURE = 1).
// Node (i, j) sits at field_origin + (i, j) * field_step in image pixels.
#include "controls.glsl"

uniform vec2 field_origin;
uniform float field_step;

flat in int vector_index;

layout(location = 0) out vec4 field_d_j0;  // (d.x, d.y, J[0].x, J[0].y)
layout(location = 1) out vec2 field_j1;    // J[1] (an RG32F target)

void main() {
    vec2 p = field_origin + (gl_FragCoord.xy - 0.5) * field_step;
    vec2 d = vec2(0.0);
    mat2 J = mat2(0.0);
    add_elastic_term(vector_index, p, d, J);
    field_d_j0 = vec4(d, J[0]);
    field_j1 = J[1];
}
