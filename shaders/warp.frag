#version 330 core
// The exact inverse warp of docs/method.md E2, 4.2: out(x) = in(T^-1(x)), T(y) = y + d(y).
// Newton's method on F(y) = y + d(y) - x with the analytic Jacobian of d, started from
// the first-order guess y0 = x - d(x), damped by backtracking (a step that does not
// reduce |F| is halved), until |F| < NEWTON_TOLERANCE px or newton_steps evaluations; then the neutral
// image is sampled bilinearly. A pixel that stops short of the tolerance is flagged in
// the status output, which the pass counts when asked (4.2).
//
// Defines from Python:
//   MAX_CONTROLS        capacity of the Controls block (controls.glsl)
//   FIELD_FROM_TEXTURE  1: d and J come from the field pass's textures (bilinear);
//                       0: the force sum is evaluated per pixel and per step (exact)
//   OUTPUT_POSITIONS    1: write (y, |F(y)|, 0) as floats instead of the colour
//                       (MOUTH: (y_U, y_L), each sheet's solution)
//   NEWTON_TOLERANCE    pixels: a pixel stops once |F(y)| is below it
//                       (core.controls.NEWTON_TOLERANCE)
//   MOBILITY            1: the displacement is m(y) d(y), m the protect mask's mobility
//                       (docs/method.md 4.12), Jacobian m J + d (grad m)^T; 0: d(y)
//                       (MOUTH: each sheet's D_side, m D_side)
//   MOUTH               1: the two-sided warp of docs/mouth.md (mouth.glsl): lips that part
//   MAX_MOUTHS          the faces the Mouths block holds (core.mouths.MAX_MOUTHS; MOUTH)
//   MOUTH_SIDE          0: the general two-sided path; 1 / 2: the upper / lower sheet alone,
//                       on the tiles elasticgl.core.seam_tiles finds it decides (one face,
//                       colour output; the same values the general path gives there)
// requires: FIELD_FROM_TEXTURE, OUTPUT_POSITIONS, NEWTON_TOLERANCE, MOBILITY, MOUTH
// requires: MOUTH_SIDE, MAX_MOUTHS
#include "controls.glsl"

uniform sampler2D neutral;       // the input image, row 0 = top, LINEAR, CLAMP_TO_EDGE
uniform vec2 image_size;         // (W, H) in pixels
uniform int newton_steps;        // at most this many steps, stopping below NEWTON_TOLERANCE

#if FIELD_FROM_TEXTURE
uniform sampler2D field_d_j0_tex;
uniform sampler2D field_j1_tex;
uniform vec2 field_origin;
uniform float field_step;
uniform vec2 field_size;         // the field textures' size; the grid's nodes fill a corner
uniform vec2 field_nodes;        // the grid's nodes (columns, rows)

vec2 field_uv(vec2 p) {
    // clamped to the grid's nodes, as CLAMP_TO_EDGE would on textures of the grid's size:
    // texels beyond the grid are never blended in, whatever room the textures have
    vec2 node = clamp((p - field_origin) / field_step, vec2(0.0), field_nodes - 1.0);
    return (node + 0.5) / field_size;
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

#if MOBILITY
uniform sampler2D mobility_tex;  // R32F of the image's size, row 0 = top, read by texel

// m and grad m at p: bilinear between texel centres, indices clamped to the edge (the
// patch's own gradient), as elasticgl.core.reference.sample_mobility computes them
void mobility_at(vec2 p, out float m, out vec2 grad) {
    ivec2 last = textureSize(mobility_tex, 0) - 1;
    vec2 f = p - 0.5;
    vec2 base = floor(f);
    vec2 w = f - base;
    ivec2 i0 = clamp(ivec2(base), ivec2(0), last);
    ivec2 i1 = clamp(ivec2(base) + 1, ivec2(0), last);
    float v00 = texelFetch(mobility_tex, i0, 0).r;
    float v10 = texelFetch(mobility_tex, ivec2(i1.x, i0.y), 0).r;
    float v01 = texelFetch(mobility_tex, ivec2(i0.x, i1.y), 0).r;
    float v11 = texelFetch(mobility_tex, i1, 0).r;
    float top = v00 + w.x * (v10 - v00);
    float bottom = v01 + w.x * (v11 - v01);
    m = top + w.y * (bottom - top);
    grad = vec2((v10 - v00) + w.y * ((v11 - v01) - (v10 - v00)), bottom - top);
}
#endif

// any field d, J at p times the mobility where there is one (the one-sided warp's and
// each mouth sheet's, mouth.glsl)
void apply_mobility(vec2 p, inout vec2 d, inout mat2 J) {
#if MOBILITY
    float m;
    vec2 grad;
    mobility_at(p, m, grad);
    J = m * J + outerProduct(d, grad);  // d(m d_i)/dx_j = m J_ij + d_i dm/dx_j
    d = m * d;
#endif
}

// the warp's own displacement and Jacobian: d and J, times the mobility where there is one
void warp_field_at(vec2 p, out vec2 d, out mat2 J) {
    field_at(p, d, J);
    apply_mobility(p, d, J);
}

vec2 warp_displacement_at(vec2 p) {
#if MOBILITY
    float m;
    vec2 grad;
    mobility_at(p, m, grad);
    return m * displacement_at(p);
#else
    return displacement_at(p);
#endif
}

layout(location = 0) out vec4 frag;
#if !OUTPUT_POSITIONS
layout(location = 1) out vec4 status;  // .r = 1 where the solve stopped short (R8 target)
#endif

const float ARMIJO = 1e-4;   // a step must cut |F| by at least this fraction of itself
const float MIN_DAMPING = 1.0 / 64.0;  // backtracking halves the step at most 6 times

#include "mouth.glsl"

#if MOUTH && MOUTH_SIDE != 0
#if OUTPUT_POSITIONS || MAX_MOUTHS != 1
#error "one sheet alone is for one face's colour warp"
#endif
void main() {
    load_mouths();
    bool converged;
    // the upper sheet's where its coverage is 1, the lower's where it is 1 and the
    // upper's 0: what the general path below blends there (cu * upper + (1 - cu) * lower)
    vec2 y = solve_sheet(MOUTH_SIDE == 1 ? -1 : 0, gl_FragCoord.xy, converged);
    frag = texture(neutral, y / image_size);
    status = vec4(converged ? 0.0 : 1.0, 0.0, 0.0, 0.0);
}
#elif MOUTH && OUTPUT_POSITIONS
void main() {
    load_mouths();
    vec2 x = gl_FragCoord.xy;
    bool conv_u, conv_l;
    vec2 yu = solve_sheet(-1, x, conv_u);
    // a pixel no face owns is the upper sheet's (the sheets are one map there): y_L = y_U
    int face = owner_of(yu);
    vec2 yl = yu;
    if (face >= 0) yl = solve_sheet(face, x, conv_l);
    frag = vec4(yu, yl);
}
#elif MOUTH
void main() {
    load_mouths();
    vec2 x = gl_FragCoord.xy;
    int face = -1;
    vec2 yu = x, yl = x;
    vec4 upper = vec4(0.0), lower = vec4(0.0);
    float cu = 1.0, cl = 0.0, vu = 0.0, vl = 0.0;
    bool conv_u = false, conv_l = false;
    // pass 0 solves the upper sheet, pass 1 the lower one for the pixels the upper does
    // not cover wholly. A loop, not an if: software GL runs both sides of a branch on
    // every pixel of a SIMD block, but leaves a loop once no pixel of the block is in it
    for (int pass = 0; pass < 2; ++pass) {
        bool up = pass == 0;
        bool converged;
        vec2 y = solve_sheet(up ? -1 : face, x, converged);
        // a pixel no face owns is the upper sheet's (the sheets are one map there)
        if (up) face = owner_of(y);
        float v = 0.0;
        float cover = face < 0 ? 1.0 : side_coverage(max(face, 0), up, y, v);
        vec4 colour = texture(neutral, y / image_size);
        if (up) {
            yu = y;
            conv_u = converged;
            cu = cover;
            vu = v;
            upper = colour;
            // no face's, or its upper face: no blend, no lower solve (most pixels)
            if (cu >= 1.0) break;
        } else {
            yl = y;
            conv_l = converged;
            cl = cover;
            vl = v;
            lower = colour;
        }
    }
    if (cu >= 1.0) {
        frag = upper;
        status = vec4(conv_u ? 0.0 : 1.0, 0.0, 0.0, 0.0);
        return;
    }
    if (cu + cl >= 1.0) {
        frag = cu * upper + (1.0 - cu) * lower;  // the upper lip in front of the lower
    } else {
        vec4 inside = vec4(interior_colour(face, yu, yl, vu, vl), 1.0);
        frag = cu * upper + cl * lower + (1.0 - cu - cl) * inside;
    }
    // the pixel's own side must converge; the other sheet's solve only shades the interior
    bool converged = cl >= 1.0 ? conv_l : (conv_u && conv_l);
    status = vec4(converged ? 0.0 : 1.0, 0.0, 0.0, 0.0);
}
#else
void main() {
    vec2 x = gl_FragCoord.xy;  // pixel centre, image coordinates (row 0 = top)
    vec2 d;
    mat2 J;
    vec2 y = x - warp_displacement_at(x);  // the first-order guess needs no Jacobian
    vec2 accepted = y;  // the last point whose |F| went down, ...
    float accepted_r = 3.0e38;  // ... its |F|, ...
    vec2 step = vec2(0.0);  // ... the Newton step from it ...
    float t = 1.0;  // ... and how much of it y takes
    bool converged = false;
    for (int k = 0; k < newton_steps; ++k) {
        warp_field_at(y, d, J);
        vec2 F = (y - x) + d;  // y - x first: exact for nearby y, even at large coordinates
        float r = length(F);
        if (r < NEWTON_TOLERANCE) {
            converged = true;
            break;
        }
        if (r > (1.0 - ARMIJO * t) * accepted_r && t > MIN_DAMPING) {
            t *= 0.5;  // not enough decrease: back off towards the accepted point
            y = accepted + t * step;
            continue;
        }
        accepted = y;
        accepted_r = r;
        t = 1.0;
        mat2 A = mat2(1.0) + J;
        float det = determinant(A);
        // Newton step; where I + J is singular (a fold) fall back to fixed-point.
        step = abs(det) > 1e-6 ? -(inverse(A) * F) : -F;
        y = accepted + step;
    }
    // out of steps: keep a pending full Newton step (as undamped Newton would), but never
    // a point that backtracking already found worse than the accepted one
    if (!converged && t < 1.0) y = accepted;
#if OUTPUT_POSITIONS
    warp_field_at(y, d, J);
    frag = vec4(y, length((y - x) + d), 0.0);
#else
    frag = texture(neutral, y / image_size);
    status = vec4(converged ? 0.0 : 1.0, 0.0, 0.0, 0.0);
#endif
}
#endif
