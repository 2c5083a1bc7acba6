#version 330 core
// One Burt-Adelson reduction, G_{l+1} = reduce(G_l) (docs/method.md 1.5, E5): 5x5 binomial blur
// at the even texels of the finer level, reflect-101 borders. The render target is the
// coarser level, ceil(n / 2) texels per side.
#include "pyramid.glsl"

uniform sampler2D fine;  // G_l
out vec4 frag;

void main() {
    frag = reduce_at(fine, ivec2(gl_FragCoord.xy));
}
