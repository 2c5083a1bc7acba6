#version 330 core
// The mouth layer's side fields (docs/mouth.md) on a grid of nodes, for warp.frag's
// two-sided warp to sample bilinearly (SHEET_GRID = 1) instead of summing the side vectors
// and the jaw per pixel and Newton step, as the field pass does for the vectors
// (docs/method.md 4.3). Node (i, j) sits at sheet_origin + (i, j) * sheet_step pixels; it
// gets d_u, J_u and delta = d_l + d_j - d_u, J_delta (mouth.glsl's side_fields, summed),
// times side_amounts (elasticgl/gpu/sheet_grid.py: the headroom for an animation).
// One face only (MAX_MOUTHS = 1: the grid is used when exactly one mouth is open; several
// faces sum their side fields per pixel): face 0 of the Mouths block.
// requires: MAX_CONTROLS, MOUTH, MAX_MOUTHS, SHEET_GRID, NEWTON_TOLERANCE
#include "controls.glsl"

// what mouth.glsl's solve needs beside the side fields (unused here)
uniform int newton_steps;
const float ARMIJO = 1e-4;
const float MIN_DAMPING = 1.0 / 64.0;
void field_at(vec2 p, out vec2 d, out mat2 J) {
    d = vec2(0.0);
    J = mat2(0.0);
}
void apply_mobility(vec2 p, inout vec2 d, inout mat2 J) {}

#include "mouth.glsl"

uniform vec2 node_origin;    // node (0, 0) in pixels
uniform float node_step;     // pixels
uniform float side_amounts;  // the fields are stored times this (a power of two: exact)

layout(location = 0) out vec4 sheet0;  // (d_u, J_u[0])
layout(location = 1) out vec4 sheet1;  // (J_u[1], delta)
layout(location = 2) out vec4 sheet2;  // (J_delta[0], J_delta[1])

void main() {
    load_mouths();
    vec2 p = node_origin + (gl_FragCoord.xy - 0.5) * node_step;
    vec2 du, delta;
    mat2 ju, jd;
    side_fields(0, p, true, du, ju, delta, jd);
    sheet0 = side_amounts * vec4(du, ju[0]);
    sheet1 = side_amounts * vec4(ju[1], delta);
    sheet2 = side_amounts * vec4(jd[0], jd[1]);
}
