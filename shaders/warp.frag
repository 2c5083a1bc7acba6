#version 330 core
// The exact inverse warp of docs/method.md E2, 4.2: out(x) = in(T^-1(x)), T(y) = y + d(y).
// Newton's method on F(y) = y + d(y) - x with the analytic Jacobian of d, started from
// the first-order guess y0 = x - d(x), until |F| < 1e-3 px or newton_steps steps; then
// the neutral image is sampled bilinearly.
//
// Defines from Python:
//   MAX_CONTROLS        capacity of the Controls block (controls.glsl)
//   FIELD_FROM_TEXTURE  1: d and J come from the field pass's textures (bilinear);
//                       0: the force sum is evaluated per pixel and per step (exact)
//   OUTPUT_POSITIONS    1: write (y, |F(y)|, 0) as floats instead of the colour
// requires: FIELD_FROM_TEXTURE, OUTPUT_POSITIONS
#include "controls.glsl"

uniform sampler2D neutral;       // the input image, row 0 = top, LINEAR, CLAMP_TO_EDGE
uniform vec2 image_size;         // (W, H) in pixels
uniform int newton_steps;        // at most this many steps ...
const float NEWTON_TOLERANCE = 1e-3;  // ... stopping once |F(y)| is below this (pixels)

#if FIELD_FROM_TEXTURE
uniform sampler2D field_d_j0_tex;
uniform sampler2D field_j1_tex;
uniform vec2 field_origin;
uniform float field_step;
uniform vec2 field_size;         // grid nodes (columns, rows)

vec2 field_uv(vec2 p) {
    return ((p - field_origin) / field_step + 0.5) / field_size;
}

void field_at(vec2 p, out vec2 d, out mat2 J) {
    vec2 uv = field_uv(p);
    vec4 t0 = texture(field_d_j0_tex, uv);
    vec2 t1 = texture(field_j1_tex, uv).xy;
    d = t0.xy;
    J = mat2(t0.zw, t1);
}

vec2 displacement_at(vec2 p) {  // d alone: one fetch
    return texture(field_d_j0_tex, field_uv(p)).xy;
}
#else
void field_at(vec2 p, out vec2 d, out mat2 J) {
    elastic_field(p, d, J);
}

vec2 displacement_at(vec2 p) {
    vec2 d;
    mat2 J;
    elastic_field(p, d, J);
    return d;
}
#endif

out vec4 frag;

void main() {
    vec2 x = gl_FragCoord.xy;  // pixel centre, image coordinates (row 0 = top)
    vec2 d;
    mat2 J;
    vec2 y = x - displacement_at(x);  // the first-order guess needs no Jacobian
    for (int k = 0; k < newton_steps; ++k) {
        field_at(y, d, J);
        vec2 F = y + d - x;
        if (dot(F, F) < NEWTON_TOLERANCE * NEWTON_TOLERANCE) break;  // converged
        mat2 A = mat2(1.0) + J;
        float det = determinant(A);
        // Newton step; where I + J is singular (a fold) fall back to fixed-point.
        y -= abs(det) > 1e-6 ? inverse(A) * F : F;
    }
#if OUTPUT_POSITIONS
    field_at(y, d, J);
    frag = vec4(y, length(y + d - x), 0.0);
#else
    frag = texture(neutral, y / image_size);
#endif
}
