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
// requires: MOUTH, SHEET_GRID
#if MOUTH
uniform vec2 mouth_centre;      // the chord's midpoint (pixels)
uniform vec2 mouth_axis;        // its unit direction e; n = (-e.y, e.x) points down the face
uniform float mouth_half;       // half the chord a (pixels)
uniform float seam_upper[5];    // o = sum c_k t^k, lowest power first (pixels)
uniform float seam_lower[5];
uniform vec2 mouth_split;       // (o_0, w) pixels
uniform float mouth_iod;        // the face's interocular distance (pixels)
uniform vec4 jaw_a;             // (hinge midpoint x, y, half hinge distance, drop); drop 0: none
uniform vec3 jaw_b;             // (chin x, y, neck fade) pixels
uniform ivec4 side_ranges;      // (first upper, upper count, first lower, lower count)
uniform sampler2D interior_upper;  // premultiplied RGBA crops of the neutral's frame
uniform sampler2D interior_lower;
uniform vec2 interior_origin;   // the crops' top-left corner (pixels)
uniform vec2 interior_size;     // their size (pixels)
uniform vec3 cavity_colour;

const float BACK_DARK = 0.3;   // core/mouth.py's shading constants
const float DEPTH_SCALE = 0.06;
const float LIP_SHADOW = 0.025;
const float UPPER_SHADE = 0.45;
const float LOWER_SHADE = 0.25;
const float COVER_FAR = 8.0;    // pixels from a seam beyond which coverage is 0 or 1

vec2 mouth_normal() { return vec2(-mouth_axis.y, mouth_axis.x); }

float smooth_step_d(float lo, float hi, float x, out float slope) {
    float s = clamp((x - lo) / (hi - lo), 0.0, 1.0);
    slope = 6.0 * s * (1.0 - s) / (hi - lo);
    return s * s * (3.0 - 2.0 * s);
}

// the seam's offset s(t) and slope; the lower seam never above the upper one
float seam_offset(bool upper, float t, out float slope) {
    float vu = 0.0, su = 0.0, vl = 0.0, sl = 0.0;
    for (int k = 4; k >= 0; --k) {
        su = su * t + vu;
        vu = vu * t + seam_upper[k];
        sl = sl * t + vl;
        vl = vl * t + seam_lower[k];
    }
    if (upper || vl < vu) {
        slope = su;
        return vu;
    }
    slope = sl;
    return vl;
}

// d_j and its Jacobian, added to d, J
void add_jaw(vec2 p, inout vec2 d, inout mat2 J) {
    if (!(jaw_a.w > 0.0)) return;
    vec2 e = mouth_axis;
    vec2 n = mouth_normal();
    float pp = dot(p - jaw_a.xy, e) / jaw_a.z;
    if (abs(pp) >= 1.0) return;
    float q1 = 1.0 - pp * pp;
    float a = q1 * q1;
    float da = -4.0 * pp * q1 / jaw_a.z;
    float o = dot(p - mouth_centre, n);
    float dtop;
    float top = smooth_step_d(mouth_split.x - 2.0 * mouth_split.y,
                              mouth_split.x - mouth_split.y, o, dtop);
    float dneck_s;
    float neck = 1.0 - smooth_step_d(0.0, jaw_b.z, dot(p - jaw_b.xy, n), dneck_s);
    vec2 grad = da * top * neck * e + a * (dtop * neck - top * dneck_s) * n;
    d += jaw_a.w * a * top * neck * n;
    J += outerProduct(jaw_a.w * n, grad);
}

// m_side and its gradient
float side_weight(bool upper, vec2 p, out vec2 grad) {
    vec2 e = mouth_axis;
    vec2 n = mouth_normal();
    float t = dot(p - mouth_centre, e) / mouth_half;
    float o = dot(p - mouth_centre, n);
    float dms;
    float ms = smooth_step_d(-mouth_split.y, mouth_split.y, o - mouth_split.x, dms);
    float tp = 0.0, dtp = 0.0;
    if (abs(t) < 1.0) {
        float q = 1.0 - t * t * t * t;
        tp = q * q;
        dtp = -8.0 * t * t * t * q;
    }
    float m = ms * (1.0 - tp);
    grad = dms * (1.0 - tp) * n - ms * dtp / mouth_half * e;
    if (!upper) {
        m += tp;
        grad += dtp / mouth_half * e;
    }
    return m;
}

// the side fields at p: d_u, J_u (the upper side's vectors) and delta = d_l + d_j - d_u,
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

void side_fields(vec2 p, bool lower, out vec2 du, out mat2 ju, out vec2 delta, out mat2 jd) {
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
void side_fields(vec2 p, bool lower, out vec2 du, out mat2 ju, out vec2 delta, out mat2 jd) {
    du = vec2(0.0);
    ju = mat2(0.0);
    vec2 dl = vec2(0.0);
    mat2 jl = mat2(0.0);
    for (int k = 0; k < side_ranges.y; ++k) add_elastic_term(side_ranges.x + k, p, du, ju);
    if (lower) {
        for (int k = 0; k < side_ranges.w; ++k) add_elastic_term(side_ranges.z + k, p, dl, jl);
        add_jaw(p, dl, jl);
    }
    delta = dl - du;
    jd = jl - ju;
}
#endif

void sheet_at(bool upper, vec2 p, out vec2 d, out mat2 J) {
    field_at(p, d, J);
    vec2 grad;
    float m = side_weight(upper, p, grad);
    vec2 du, delta;
    mat2 ju, jd;
    side_fields(p, m != 0.0 || grad != vec2(0.0), du, ju, delta, jd);
    d += du + m * delta;
    J += ju + m * jd + outerProduct(delta, grad);
    apply_mobility(p, d, J);  // m D_side, m J_side + D_side (grad m)^T (MOBILITY)
}

// the damped Newton solve of warp.frag's main, on one sheet
vec2 solve_sheet(bool upper, vec2 x, out bool converged) {
    vec2 d;
    mat2 J;
    sheet_at(upper, x, d, J);
    vec2 y = x - d;
    vec2 accepted = y;
    float accepted_r = 3.0e38;
    vec2 step = vec2(0.0);
    float t = 1.0;
    converged = false;
    for (int k = 0; k < newton_steps; ++k) {
        sheet_at(upper, y, d, J);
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

// v = o - s(t) below the seam, and how much of the pixel the side covers
float side_coverage(bool upper, vec2 y, out float v) {
    vec2 e = mouth_axis;
    vec2 n = mouth_normal();
    float t = dot(y - mouth_centre, e) / mouth_half;
    float slope;
    v = dot(y - mouth_centre, n) - seam_offset(upper, t, slope);
    if (abs(t) >= 1.0) return upper ? 1.0 : 0.0;
    // far from the seam the pixel is wholly on one side: no Jacobian needed (COVER_FAR)
    if (abs(v) > COVER_FAR) return (upper ? v < 0.0 : v > 0.0) ? 1.0 : 0.0;
    vec2 d;
    mat2 J;
    sheet_at(upper, y, d, J);
    vec2 grad_x = inverse(transpose(mat2(1.0) + J)) * (n - slope / mouth_half * e);
    float g = max(length(grad_x), 1e-6);
    return clamp(0.5 + (upper ? -v : v) / g, 0.0, 1.0);
}

vec3 interior_colour(vec2 yu, vec2 yl, float vu, float vl) {
    vec4 up = texture(interior_upper, (yu - interior_origin) / interior_size);
    vec4 lo = texture(interior_lower, (yl - interior_origin) / interior_size);
    float d_up = max(vu, 0.0) / mouth_iod;
    float d_lo = max(-vl, 0.0) / mouth_iod;
    float back = BACK_DARK + (1.0 - BACK_DARK) * exp(-min(d_up, d_lo) / DEPTH_SCALE);
    vec3 base = lo.rgb + (1.0 - lo.a) * cavity_colour * back;
    vec3 colour = up.rgb + (1.0 - up.a) * base;
    float shade = (1.0 - UPPER_SHADE * exp(-d_up / LIP_SHADOW))
                * (1.0 - LOWER_SHADE * exp(-d_lo / LIP_SHADOW));
    return colour * shade;
}
#endif
