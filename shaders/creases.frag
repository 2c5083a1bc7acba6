#version 330 core
// The crease layer of docs/method.md E7: skin folds across the warp's compression.
//   y0 = x - d(x),  y1 = y0 - (I + J(y0))^-1 (y0 + d(y0) - x)     (one Newton step, 4.2)
//   s_min, v = smaller singular value of A = I + J(y0), its right singular vector
//   c = clamp(1 - s_min, 0, 1);  q = clamp((s_max - s_min) / ANISOTROPY, 0, 1)
//   (w, P, k, theta, g) = crease map at y1;  n = (cos theta, sin theta)
//   u = normalize((1 - g) v + g (v . n) n);  t = k (y1 - P) . u;  o = 1 - g + g (v . n)^2
//   K' = min(K, (1 / (2 pi k AA_SIGMA))^2, 3.75)
//   f = exp(-K' (1 - cos 2 pi t));  e = G_s c q / (1 + G_s c q / SATURATION), G_s = STRAIN_GAIN
//   a = strength e o w smoothstep(MIN_WAVELENGTH, 2 MIN_WAVELENGTH, 1 / k)
//   s = a D 2 pi K' sin(2 pi t) f (u . l) / l_z
//   r_f = (1 - SHADE_LIMIT tanh(OCCLUSION D a (f - f_mean(K')) / SHADE_LIMIT))
//         (1 + SLOPE_LIMIT tanh(s / SLOPE_LIMIT))
// bulges (b = the map's bulge weight at y0; none where b = 0):
//   G = clamp(1 - det A, 0, 1);  h = strength B b G / (1 + G / SATURATION)
//   grad h by central differences of step delta; z = (mean of those 4 heights - h) / delta
//   r = (1 - grad h . l / l_z) / sqrt(1 + |grad h|^2) (1 - CURVATURE z)
//   r_b = 1 + BULGE_LIMIT tanh((r - 1) / BULGE_LIMIT), with |b|; where b < 0 (a selective
//   bulge) r_b <- 1 + (r_b - 1) (1 - q + q (v . x_f)^2), x_f the face's horizontal
//   ratio = (r_f > 1 ? (1 + r_f) / 2 : r_f) r_b
//   out = warped * ratio^(1 + (TINT - 1) min(chroma / CHROMA, 1)), chroma = (max-min)/max
//   of the pixel's rgb (alpha kept)
// The NumPy reference is elasticgl/core/creases.py (crease_layer). Pixels whose first-order
// skin point y0 lies beyond the map's support channel are copied (see face/creases.py).
//
// Defines from Python:
//   MAX_CONTROLS        capacity of the Controls block (controls.glsl)
//   FIELD_FROM_TEXTURE  1: d and J from the warp pass's field textures (bilinear);
//                       0: the force sum evaluated per pixel (exact)
//   MOBILITY            1: the warp's displacement is m d (the protect mask, 4.12): the
//                       strain is that field's, J = m J_d + d grad(m)^T
//   BULGES              1: the bulges as above; 0: none (the tiles whose skin points
//                       meet no bulge weight: what the bulge branch leaves them)
// requires: FIELD_FROM_TEXTURE, MOBILITY, BULGES
#include "controls.glsl"

uniform sampler2D warped;        // the warped frame, NEAREST (texelFetch)
uniform sampler2D crease_map;    // (w, P.x, P.y, k) in source pixels, LINEAR, CLAMP_TO_EDGE
uniform sampler2D crease_normal; // (theta, g, b, support), the same
// the map may be another frame's (a video shot's first, moved with the head): the image's
// point p is the map's point map_linear p + map_offset (of a map of map_size texels), and
// a centre P read there is this image's moved_linear P + moved_offset, a wavenumber k its
// k / moved_scale, an angle theta its theta + moved_angle (identity and the image's size: none)
uniform mat2 map_linear;
uniform vec2 map_offset;
uniform vec2 map_size;
uniform mat2 moved_linear;
uniform vec2 moved_offset;
uniform float moved_scale;
uniform float moved_angle;
uniform float strength;          // the crease strength
uniform float depth;             // D, a fold's depth over its wavelength
uniform float sharpness;         // K
uniform float profile_mean;      // f_mean = e^-K I_0(K), the profile's mean over a period
uniform vec3 light;              // unit, toward the light, l.z toward the viewer
uniform float bulge;             // B * strength: a bulge's height (pixels) at full gathering
uniform float bulge_step;        // delta, pixels
uniform vec2 face_axis;          // x_f, the face's horizontal (unit): a selective bulge's
const float OCCLUSION = 4.0;     // core/creases.py OCCLUSION
const float SHADE_LIMIT = 0.4;   // core/creases.py SHADE_LIMIT
const float SLOPE_LIMIT = 0.12;  // core/creases.py SLOPE_LIMIT
const float AA_SIGMA = 0.9;      // core/creases.py AA_SIGMA
const float MIN_WAVELENGTH = 3.0;  // core/creases.py MIN_WAVELENGTH
const float MAX_SHARPNESS = 3.75;  // core/creases.py MAX_SHARPNESS
const float SATURATION = 0.15;   // core/creases.py SATURATION
const float ANISOTROPY = 0.08;   // core/creases.py ANISOTROPY
const float STRAIN_GAIN = 2.0;   // core/creases.py STRAIN_GAIN
const float BULGE_LIMIT = 0.08;  // core/creases.py BULGE_LIMIT
const float CURVATURE = 1.5;     // core/creases.py CURVATURE
const vec3 TINT = vec3(0.8, 1.0, 1.15);  // core/creases.py TINT
const float CHROMA = 0.3;        // core/creases.py CHROMA
const float TAU = 6.283185307179586;

#if FIELD_FROM_TEXTURE
uniform sampler2D field_d_j0_tex;
uniform sampler2D field_j1_tex;
uniform vec2 field_origin;
uniform float field_step;
uniform vec2 field_size;
uniform vec2 field_nodes;

vec2 field_uv(vec2 p) {  // as warp.frag: clamped to the grid's nodes
    vec2 node = clamp((p - field_origin) / field_step, vec2(0.0), field_nodes - 1.0);
    return (node + 0.5) / field_size;
}

void field_at(vec2 p, out vec2 d, out mat2 J) {
    vec2 uv = field_uv(p);
    vec4 t0 = texture(field_d_j0_tex, uv);
    d = t0.xy;
    J = mat2(t0.zw, texture(field_j1_tex, uv).xy);
}

vec2 displacement_at(vec2 p) {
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
uniform sampler2D mobility_tex;  // R32F of the image's size, read by texel (as warp.frag)

// m and grad m, bilinear between texel centres, clamped (core/reference.py sample_mobility)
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

// the warp's own field: m d and m J + d grad(m)^T with the protect mask, else d and J
void warp_field(vec2 p, out vec2 d, out mat2 J) {
    field_at(p, d, J);
#if MOBILITY
    float m;
    vec2 grad;
    mobility_at(p, m, grad);
    J = m * J + outerProduct(d, grad);
    d = m * d;
#endif
}

vec2 warp_displacement(vec2 p) {
#if MOBILITY
    vec2 d;
    mat2 J;
    warp_field(p, d, J);
    return d;
#else
    return displacement_at(p);
#endif
}

out vec4 frag;

// e^-K I_0(K), 0 <= K <= 3.75 (core/creases.py profile_mean: Abramowitz and Stegun 9.8.1)
float mean_of(float k) {
    float t = (k / 3.75) * (k / 3.75);
    float i0 = 1.0 + t * (3.5156229 + t * (3.0899424 + t * (1.2067492 + t * (0.2659732
        + t * (0.0360768 + t * 0.0045813)))));
    return exp(-k) * i0;
}

vec2 map_uv(vec2 p) {
    return (map_linear * p + map_offset) / map_size;
}

float bulge_height(float weight, float det) {
    float gather = clamp(1.0 - det, 0.0, 1.0);
    return bulge * weight * gather / (1.0 + gather / SATURATION);
}

float bulge_at(vec2 p) {
    vec2 d;
    mat2 J;
    warp_field(p, d, J);
    float b = abs(texture(crease_normal, map_uv(p)).z);
    return bulge_height(b, determinant(mat2(1.0) + J));
}

// r_b at y0: the bulge's height there and one step either way along x and y
float bulge_ratio(vec2 y0, float weight, float det) {
    float here = bulge_height(weight, det);
    float east = bulge_at(y0 + vec2(bulge_step, 0.0));
    float west = bulge_at(y0 - vec2(bulge_step, 0.0));
    float south = bulge_at(y0 + vec2(0.0, bulge_step));
    float north = bulge_at(y0 - vec2(0.0, bulge_step));
    vec2 slope = vec2(east - west, south - north) / (2.0 * bulge_step);
    float rise = 0.25 * (east + west + south + north) - here;
    float ratio = (1.0 - dot(slope, light.xy) / light.z) / sqrt(1.0 + dot(slope, slope));
    ratio *= 1.0 - CURVATURE * rise / bulge_step;
    return 1.0 + BULGE_LIMIT * tanh(clamp((ratio - 1.0) / BULGE_LIMIT, -10.0, 10.0));
}

void main() {
    vec2 x = gl_FragCoord.xy;
    vec4 colour = texelFetch(warped, ivec2(x), 0);
    vec2 y0 = x - warp_displacement(x);
    // beyond the map's support (its weights dilated by SUPPORT_RADIUS px) a = 0: skip the
    // strain while the Newton step below moves y0 by less than that radius
    vec4 at_y0 = texture(crease_normal, map_uv(y0));
    if (at_y0.w == 0.0) {
        frag = colour;
        return;
    }
    vec2 d;
    mat2 J;
    warp_field(y0, d, J);
    mat2 A = mat2(1.0) + J;
    vec2 F = (y0 - x) + d;
    float det = determinant(A);
    vec2 y1 = y0 - (abs(det) > 1e-6 ? inverse(A) * F : F);
    // A^T A = [[p, q], [q, r]]; its smaller eigenvalue and eigenvector
    mat2 ata = transpose(A) * A;
    float p = ata[0][0], q = ata[1][0], r = ata[1][1];
    float radius = length(vec2(0.5 * (p - r), q));
    float low = max(0.5 * (p + r) - radius, 0.0);
    vec2 v = abs(low - p) >= abs(low - r) ? vec2(q, low - p) : vec2(low - r, q);
    float len = length(v);
    v = len < 1e-12 ? vec2(1.0, 0.0) : v / len;
    float c = clamp(1.0 - sqrt(low), 0.0, 1.0);
    float spread = clamp((sqrt(0.5 * (p + r) + radius) - sqrt(low)) / ANISOTROPY, 0.0, 1.0);
    vec4 m = texture(crease_map, map_uv(y1));
    float squeeze = STRAIN_GAIN * c * spread;
    float a = strength * squeeze / (1.0 + squeeze / SATURATION) * m.r;
    float raw = 1.0;
    if (a != 0.0) {
        vec4 expected = texture(crease_normal, map_uv(y1));
        float angle = expected.x + moved_angle;
        vec2 normal = vec2(cos(angle), sin(angle));
        float along = dot(v, normal);
        a *= 1.0 - expected.y + expected.y * along * along;
        // the direction the folds run across: v turned toward the region's normal by g
        vec2 u = (1.0 - expected.y) * v + expected.y * along * normal;
        float ulen = length(u);
        u = ulen > 1e-9 ? u / ulen : v;
        float k = m.a / moved_scale;
        float t = k * dot(y1 - (moved_linear * m.gb + moved_offset), u);
        float wavelength = 1.0 / max(k, 1e-6);
        float limit = wavelength / (TAU * AA_SIGMA);
        float sharp = min(min(limit * limit, sharpness), MAX_SHARPNESS);
        float mean = sharp < sharpness ? mean_of(sharp) : profile_mean;
        a *= smoothstep(MIN_WAVELENGTH, 2.0 * MIN_WAVELENGTH, wavelength);
        float profile = exp(-sharp * (1.0 - cos(TAU * t)));
        float slope = a * depth * TAU * sharp * sin(TAU * t) * profile;
        // tanh of a bounded argument: some drivers overflow its exp for large ones
        float lit = SLOPE_LIMIT
            * tanh(clamp(slope * dot(u, light.xy) / (light.z * SLOPE_LIMIT), -10.0, 10.0));
        float shade = OCCLUSION * depth * a * (profile - mean) / SHADE_LIMIT;
        raw = (1.0 - SHADE_LIMIT * tanh(clamp(shade, -10.0, 10.0))) * (1.0 + lit);
    }
    float ratio = raw > 1.0 ? 0.5 * (1.0 + raw) : raw;
#if BULGES
    if (at_y0.z != 0.0 && bulge > 0.0) {
        float share = 1.0;  // a selective bulge (b < 0): squeezed along the face's x only
        if (at_y0.z < 0.0) share = 1.0 - spread + spread * dot(v, face_axis) * dot(v, face_axis);
        ratio *= 1.0 + (bulge_ratio(y0, abs(at_y0.z), det) - 1.0) * share;
    }
#endif
    if (ratio == 1.0) {  // nothing compresses, or no crease here: the frame exactly
        frag = colour;
        return;
    }
    float high = max(colour.r, max(colour.g, colour.b));
    float low_c = min(colour.r, min(colour.g, colour.b));
    float chroma = high > 0.0 ? (high - low_c) / high : 0.0;
    vec3 exponent = 1.0 + (TINT - 1.0) * min(chroma / CHROMA, 1.0);
    frag = vec4(clamp(colour.rgb * pow(vec3(ratio), exponent), 0.0, 1.0), colour.a);
}
