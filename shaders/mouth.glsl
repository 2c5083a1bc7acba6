// The two-sided field of docs/mouth.md (elasticgl.core.mouth is its float64 statement):
// the mouth seam splits the face into an upper and a lower sheet,
//   D_side(y) = d_b + d_u + m_side(y) (d_l + d_j - d_u),
//   m_U = m_s (1 - T),  m_L = m_s (1 - T) + T,  m_s = smoothstep(-w, w, o - o_0),
//   T(t) = (1 - t^4)^2 inside the slab |t| < 1,
// each inverted by the damped Newton solve of docs/method.md 4.2; a pixel is the upper
// sheet's where its y_U lies above the upper inner lip, the lower's where y_L lies below
// the lower inner lip, and the interior where neither (anti-aliased by coverage).
// With MOBILITY each sheet is m D_side (docs/method.md 4.12).
// Needs field_at (d_b), apply_mobility (warp.frag) and add_elastic_term (controls.glsl)
// before it.
// Several faces (elasticgl.core.mouths): each face k has its own seam, sides, jaw and
// interior in the Mouths block; the upper sheet D_U sums every face's upper part, face k's
// lower sheet D_L,k takes face k's lower part instead; a pixel whose y_U lies in face k's
// slab and region is face k's (the first such), any other pixel is the upper sheet's.
// Needs MAX_MOUTHS, injected from Python: 1 for one face (the block's indices are then
// constants, which llvmpipe reads faster), else core.mouths.MAX_MOUTHS.
// SHEET_GRID (one face only, MAX_MOUTHS = 1): the face's side fields are sampled from
// their grid (elasticgl/gpu/sheet_grid.py, sheet_fields.frag) instead of summed per pixel;
// several faces always sum per pixel (docs/mouth.md, docs/speed.md).
// requires: MOUTH, MAX_MOUTHS, SHEET_GRID
#if MOUTH
// One face is MOUTH_VEC4S vec4 (packed by elasticgl.core.mouths.pack_mouths):
//   0 (centre.xy, axis.xy)         the chord's midpoint and unit direction e (pixels)
//   1 (half, iod, o_0, w)          half the chord, the IOD, the split (pixels)
//   2 seam_upper c0..c3, 3 seam_lower c0..c3, 4 (upper c4, lower c4, 0, 0)
//   5 jaw_a (hinge midpoint x, y, half hinge distance, drop); drop 0: none
//   6 jaw_b (chin x, y, neck fade, 0)
//   7 (first upper, upper count, first lower, lower count) side vectors in Controls
//   8 the support box (x0, y0, x1, y1): the face's parts are 0 outside it
//   9 the region box: where the face may own a pixel's y_U
//   10 (interior origin.xy, interior size.xy), 11 (atlas offset.xy, 0, 0)
//   12 (cavity rgb, 0)
#define MOUTH_VEC4S 13
layout(std140) uniform Mouths {
    vec4 mouth_data[MOUTH_VEC4S * MAX_MOUTHS];
};
uniform int mouth_count;
uniform sampler2D interior_upper;  // every face's premultiplied RGBA crop, side by side
uniform sampler2D interior_lower;
uniform vec2 interior_atlas;       // the atlases' size (texels)

#if MAX_MOUTHS == 1
// one face: its block read once per pixel into locals, then at constant offsets
vec4 mouth_local[MOUTH_VEC4S];
void load_mouths() {
    for (int k = 0; k < MOUTH_VEC4S; ++k) mouth_local[k] = mouth_data[k];
}
vec4 mouth_vec(int face, int k) { return mouth_local[k]; }
#else
void load_mouths() {}
vec4 mouth_vec(int face, int k) { return mouth_data[MOUTH_VEC4S * face + k]; }
#endif
vec2 mouth_centre(int face) { return mouth_vec(face, 0).xy; }
vec2 mouth_axis(int face) { return mouth_vec(face, 0).zw; }
float mouth_half(int face) { return mouth_vec(face, 1).x; }
float mouth_iod(int face) { return mouth_vec(face, 1).y; }
vec2 mouth_split(int face) { return mouth_vec(face, 1).zw; }

bool in_box(vec4 box, vec2 p) {
    return p.x >= box.x && p.x <= box.z && p.y >= box.y && p.y <= box.w;
}

const float BACK_DARK = 0.3;   // core/mouth.py's shading constants
const float DEPTH_SCALE = 0.06;
const float LIP_SHADOW = 0.025;
const float UPPER_SHADE = 0.45;
const float LOWER_SHADE = 0.25;
const float COVER_FAR = 8.0;    // pixels from a seam beyond which coverage is 0 or 1

vec2 mouth_normal(int face) {
    vec2 e = mouth_axis(face);
    return vec2(-e.y, e.x);
}

float smooth_step_d(float lo, float hi, float x, out float slope) {
    float s = clamp((x - lo) / (hi - lo), 0.0, 1.0);
    slope = 6.0 * s * (1.0 - s) / (hi - lo);
    return s * s * (3.0 - 2.0 * s);
}

// the seam's offset s(t) and slope; the lower seam never above the upper one
float seam_offset(int face, bool upper, float t, out float slope) {
    vec4 cu = mouth_vec(face, 2);
    vec4 cl = mouth_vec(face, 3);
    vec2 c4 = mouth_vec(face, 4).xy;
    float vu = c4.x, su = 0.0, vl = c4.y, sl = 0.0;
    for (int k = 3; k >= 0; --k) {
        su = su * t + vu;
        vu = vu * t + cu[k];
        sl = sl * t + vl;
        vl = vl * t + cl[k];
    }
    if (upper || vl < vu) {
        slope = su;
        return vu;
    }
    slope = sl;
    return vl;
}

// d_j and its Jacobian, added to d, J
void add_jaw(int face, vec2 p, inout vec2 d, inout mat2 J) {
    vec4 jaw_a = mouth_vec(face, 5);
    vec3 jaw_b = mouth_vec(face, 6).xyz;
    if (!(jaw_a.w > 0.0)) return;
    vec2 e = mouth_axis(face);
    vec2 n = mouth_normal(face);
    vec2 split = mouth_split(face);
    float pp = dot(p - jaw_a.xy, e) / jaw_a.z;
    if (abs(pp) >= 1.0) return;
    float q1 = 1.0 - pp * pp;
    float a = q1 * q1;
    float da = -4.0 * pp * q1 / jaw_a.z;
    float o = dot(p - mouth_centre(face), n);
    float dtop;
    float top = smooth_step_d(split.x - 2.0 * split.y, split.x - split.y, o, dtop);
    float dneck_s;
    float neck = 1.0 - smooth_step_d(0.0, jaw_b.z, dot(p - jaw_b.xy, n), dneck_s);
    vec2 grad = da * top * neck * e + a * (dtop * neck - top * dneck_s) * n;
    d += jaw_a.w * a * top * neck * n;
    J += outerProduct(jaw_a.w * n, grad);
}

// m_side and its gradient
float side_weight(int face, bool upper, vec2 p, out vec2 grad) {
    vec2 e = mouth_axis(face);
    vec2 n = mouth_normal(face);
    vec2 split = mouth_split(face);
    float half_chord = mouth_half(face);
    float t = dot(p - mouth_centre(face), e) / half_chord;
    float o = dot(p - mouth_centre(face), n);
    float dms;
    float ms = smooth_step_d(-split.y, split.y, o - split.x, dms);
    float tp = 0.0, dtp = 0.0;
    if (abs(t) < 1.0) {
        float q = 1.0 - t * t * t * t;
        tp = q * q;
        dtp = -8.0 * t * t * t * q;
    }
    float m = ms * (1.0 - tp);
    grad = dms * (1.0 - tp) * n - ms * dtp / half_chord * e;
    if (!upper) {
        m += tp;
        grad += dtp / half_chord * e;
    }
    return m;
}

#if SHEET_GRID && MAX_MOUTHS != 1
#error "the side-field grid holds one face's fields (MAX_MOUTHS = 1)"
#endif

// face's side fields at p: d_u, J_u (the upper side's vectors) and delta = d_l + d_j - d_u,
// J_delta (the lower side's and the jaw's less the upper's); ``lower`` false: the lower
// side's terms and the jaw are left out (where m_side and its gradient are 0 they are
// multiplied by 0). SHEET_GRID: sampled from the side-field grid (sheet_fields.frag).
#if SHEET_GRID
uniform sampler2D sheet_tex0;   // (d_u, J_u[0]) on the side-field grid, LINEAR
uniform sampler2D sheet_tex1;   // (J_u[1], delta)
uniform sampler2D sheet_tex2;   // (J_delta[0], J_delta[1])
uniform vec2 sheet_origin;      // node (0, 0) in pixels
uniform float sheet_step;       // node spacing, pixels
uniform vec2 sheet_nodes;       // the grid's nodes (columns, rows) = its textures' size
uniform float sheet_scale;      // this layer's amounts over the held fields' (<= 1)

void side_fields(
    int face, vec2 p, bool lower, out vec2 du, out mat2 ju, out vec2 delta, out mat2 jd
) {
    // clamped to the grid (the fields are 0 on its border: it covers their support)
    vec2 node = clamp((p - sheet_origin) / sheet_step, vec2(0.0), sheet_nodes - 1.0);
    vec2 uv = (node + 0.5) / sheet_nodes;
    vec4 a = sheet_scale * texture(sheet_tex0, uv);
    vec4 b = sheet_scale * texture(sheet_tex1, uv);
    vec4 c = sheet_scale * texture(sheet_tex2, uv);
    du = a.xy;
    ju = mat2(a.zw, b.xy);
    delta = b.zw;
    jd = mat2(c.xy, c.zw);
}
#else
void side_fields(
    int face, vec2 p, bool lower, out vec2 du, out mat2 ju, out vec2 delta, out mat2 jd
) {
    ivec4 ranges = ivec4(mouth_vec(face, 7));
    du = vec2(0.0);
    ju = mat2(0.0);
    vec2 dl = vec2(0.0);
    mat2 jl = mat2(0.0);
    for (int k = 0; k < ranges.y; ++k) add_elastic_term(ranges.x + k, p, du, ju);
    if (lower) {
        for (int k = 0; k < ranges.w; ++k) add_elastic_term(ranges.z + k, p, dl, jl);
        add_jaw(face, p, dl, jl);
    }
    delta = dl - du;
    jd = jl - ju;
}
#endif

// face's part P_side of a sheet, added to d, J: 0 outside its support box (the grid is
// sampled everywhere, as one face's two-sided warp did before several faces: its
// bilinear values reach a node's spacing past the box)
void add_face_part(int face, bool upper, vec2 p, inout vec2 d, inout mat2 J) {
#if !SHEET_GRID
    if (!in_box(mouth_vec(face, 8), p)) return;
#endif
    vec2 grad;
    float m = side_weight(face, upper, p, grad);
    vec2 du, delta;
    mat2 ju, jd;
    side_fields(face, p, m != 0.0 || grad != vec2(0.0), du, ju, delta, jd);
    d += du + m * delta;
    J += ju + m * jd + outerProduct(delta, grad);
}

// D_U (lower_face < 0) or D_L,lower_face: every face's upper part but lower_face's lower
void sheet_at(int lower_face, vec2 p, out vec2 d, out mat2 J) {
    field_at(p, d, J);
#if MAX_MOUTHS == 1
    add_face_part(0, lower_face != 0, p, d, J);  // one face: no loop
#else
    for (int f = 0; f < mouth_count; ++f) add_face_part(f, f != lower_face, p, d, J);
#endif
    apply_mobility(p, d, J);  // m D_side, m J_side + D_side (grad m)^T (MOBILITY)
}

// the damped Newton solve of warp.frag's main, on one sheet
vec2 solve_sheet(int lower_face, vec2 x, out bool converged) {
    vec2 d;
    mat2 J;
    sheet_at(lower_face, x, d, J);
    vec2 y = x - d;
    vec2 accepted = y;
    float accepted_r = 3.0e38;
    vec2 step = vec2(0.0);
    float t = 1.0;
    converged = false;
    for (int k = 0; k < newton_steps; ++k) {
        sheet_at(lower_face, y, d, J);
        vec2 F = (y - x) + d;
        float r = length(F);
        if (r < NEWTON_TOLERANCE) {
            converged = true;
            break;
        }
        if (r > (1.0 - ARMIJO * t) * accepted_r && t > MIN_DAMPING) {
            t *= 0.5;
            y = accepted + t * step;
            continue;
        }
        accepted = y;
        accepted_r = r;
        t = 1.0;
        mat2 A = mat2(1.0) + J;
        float det = determinant(A);
        step = abs(det) > 1e-6 ? -(inverse(A) * F) : -F;
        y = accepted + step;
    }
    if (!converged && t < 1.0) y = accepted;
    return y;
}

// the face that owns y_U (its slab and region), -1: none
int owner_of(vec2 yu) {
    for (int f = 0; f < mouth_count; ++f) {
        float t = dot(yu - mouth_centre(f), mouth_axis(f)) / mouth_half(f);
        if (abs(t) < 1.0 && in_box(mouth_vec(f, 9), yu)) return f;
    }
    return -1;
}

// v = o - s(t) below face's seam, and how much of the pixel the side covers
float side_coverage(int face, bool upper, vec2 y, out float v) {
    vec2 e = mouth_axis(face);
    vec2 n = mouth_normal(face);
    float half_chord = mouth_half(face);
    float t = dot(y - mouth_centre(face), e) / half_chord;
    float slope;
    v = dot(y - mouth_centre(face), n) - seam_offset(face, upper, t, slope);
    if (abs(t) >= 1.0) return upper ? 1.0 : 0.0;
    // far from the seam the pixel is wholly on one side: no Jacobian needed (COVER_FAR)
    if (abs(v) > COVER_FAR) return (upper ? v < 0.0 : v > 0.0) ? 1.0 : 0.0;
    vec2 d;
    mat2 J;
    sheet_at(upper ? -1 : face, y, d, J);
    vec2 grad_x = inverse(transpose(mat2(1.0) + J)) * (n - slope / half_chord * e);
    float g = max(length(grad_x), 1e-6);
    return clamp(0.5 + (upper ? -v : v) / g, 0.0, 1.0);
}

// one face's crop in an atlas, sampled as CLAMP_TO_EDGE samples a texture of its own
vec4 interior_texel(sampler2D atlas, int face, vec2 y) {
    vec4 box = mouth_vec(face, 10);
    vec2 at = clamp(y - box.xy, vec2(0.5), box.zw - 0.5) + mouth_vec(face, 11).xy;
    return texture(atlas, at / interior_atlas);
}

vec3 interior_colour(int face, vec2 yu, vec2 yl, float vu, float vl) {
    vec4 up = interior_texel(interior_upper, face, yu);
    vec4 lo = interior_texel(interior_lower, face, yl);
    float iod = mouth_iod(face);
    float d_up = max(vu, 0.0) / iod;
    float d_lo = max(-vl, 0.0) / iod;
    float back = BACK_DARK + (1.0 - BACK_DARK) * exp(-min(d_up, d_lo) / DEPTH_SCALE);
    vec3 base = lo.rgb + (1.0 - lo.a) * mouth_vec(face, 12).rgb * back;
    vec3 colour = up.rgb + (1.0 - up.a) * base;
    // the nearer lip's shadow, not both compounded (a thin corner went black)
    float shade = 1.0 - max(UPPER_SHADE * exp(-d_up / LIP_SHADOW),
                            LOWER_SHADE * exp(-d_lo / LIP_SHADOW));
    return colour * shade;
}
#endif
