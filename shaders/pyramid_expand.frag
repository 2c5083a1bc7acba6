#version 330 core
// A Laplacian band, L_l = G_l - expand(G_{l+1}) (docs/method.md 1.5, E5), at the resolution of
// G_l. Used to build the cached Laplacian pyramid of the detail source.
#include "pyramid.glsl"

uniform sampler2D base;    // G_l
uniform sampler2D coarse;  // G_{l+1}
out vec4 frag;

void main() {
    ivec2 i = ivec2(gl_FragCoord.xy);
    frag = texelFetch(base, i, 0) - expand_at(coarse, i, textureSize(base, 0));
}
