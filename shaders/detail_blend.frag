#version 330 core
// The detail blend of docs/method.md 1.5 / E5 at pyramid level l, collapsed on the fly:
//   L'_l = L_l(T) + strength * m_l * (L_l(S) - L_l(T)),   L_l(T) = G_l(T) - expand(G_{l+1}(T))
// Collapse is linear and the target's own pyramid collapses back to the target, so only the
// change is carried down the pyramid:
//   D_l = strength * m_l * (L_l(S) - L_l(T)) + expand(D_{l+1}),   result = T + D_0
// (D_levels = 0). With strength 0 or an empty mask D is exactly 0 and T comes back exactly.
// LUMA = 1 (mode "luma"): the change is projected onto BT.601 luma, d -> (Y(d), Y(d), Y(d)),
// which keeps the target's Cb, Cr (an RGB change that leaves Cb = (B-Y)/1.772 and
// Cr = (R-Y)/1.402 fixed is equal in R, G, B); it equals blending Y alone, as the reference
// does, because pyramids, the mask product and the projection are all linear.
//
// MOVED (the uniform ``moved``): the cached L_l(S) and m_l are another frame's (a video shot's
// first), seen through an affine map: this level's texel i is their texel
// source_linear * i + source_offset, sampled bilinearly (m = 0 beyond them).
//
// Defines from Python:
//   HAS_COARSER  1: add expand(D_{l+1}); 0: l = levels - 1, the coarsest blended level
//   FINAL        1: l = 0, write T + D_0 (alpha: T's) to the output; 0: write D_l as floats
// requires: HAS_COARSER, FINAL
#include "pyramid.glsl"

uniform sampler2D target_level;    // G_l(T); at l = 0 the warped image itself
uniform sampler2D target_coarser;  // G_{l+1}(T)
uniform sampler2D source_band;     // L_l(S), cached
uniform sampler2D mask_level;      // m_l = G_l(mask), cached (red channel)
#if HAS_COARSER
uniform sampler2D detail_coarser;  // D_{l+1}
#endif
uniform float strength;
uniform int luma;
uniform int moved;             // 1: sample L_l(S) and m_l through the map below
uniform mat2 source_linear;
uniform vec2 source_offset;

const vec3 LUMA_WEIGHTS = vec3(0.299, 0.587, 0.114);

out vec4 frag;

void main() {
    ivec2 i = ivec2(gl_FragCoord.xy);
    ivec2 n = textureSize(target_level, 0);
    vec4 t = texelFetch(target_level, i, 0);
    float m;
    vec2 uv = vec2(0.0);
    if (moved != 0) {
        vec2 size = vec2(textureSize(mask_level, 0));
        vec2 j = source_linear * vec2(i) + source_offset;
        uv = (j + 0.5) / size;
        bool inside = all(greaterThanEqual(j, vec2(-0.5))) && all(lessThanEqual(j, size - 0.5));
        m = inside ? texture(mask_level, uv).r : 0.0;
    } else {
        m = texelFetch(mask_level, i, 0).r;
    }
    vec3 d = vec3(0.0);
    if (m != 0.0) {  // outside the mask the blend adds exactly 0: skip its 7+ fetches
        vec3 band_t = t.rgb - expand_at(target_coarser, i, n).rgb;
        vec3 band_s = moved != 0 ? texture(source_band, uv).rgb : texelFetch(source_band, i, 0).rgb;
        d = (strength * m) * (band_s - band_t);
        if (luma != 0) d = vec3(dot(d, LUMA_WEIGHTS));
    }
#if HAS_COARSER
    d += expand_at(detail_coarser, i, n).rgb;
#endif
#if FINAL
    frag = vec4(t.rgb + d, t.a);
#else
    frag = vec4(d, 0.0);
#endif
}
