#version 330 core
// The detail blend of docs/method.md 1.5 / E5 at a level below first_level, where the
// strength is 0: the band term of detail_blend.frag vanishes and only the coarser change
// is carried down, D_l = expand(D_{l+1}); at l = 0 the output is T + D_0 (alpha: T's).
// The same sums as detail_blend.frag with strength 0, without its band and mask fetches.
//
// Defines from Python:
//   FINAL  1: l = 0, write T + D_0 to the output; 0: write D_l as floats
// requires: FINAL
#include "pyramid.glsl"

uniform sampler2D target_level;    // G_l(T); at l = 0 the warped image itself
uniform sampler2D detail_coarser;  // D_{l+1}

out vec4 frag;

void main() {
    ivec2 i = ivec2(gl_FragCoord.xy);
    ivec2 n = textureSize(target_level, 0);
    vec3 d = expand_at(detail_coarser, i, n).rgb;
#if FINAL
    vec4 t = texelFetch(target_level, i, 0);
    frag = vec4(t.rgb + d, t.a);
#else
    frag = vec4(d, 0.0);
#endif
}
