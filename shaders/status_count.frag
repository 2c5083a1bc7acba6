#version 330 core
// Counts the pixels whose inverse solve stopped short of the tolerance
// (docs/method.md 4.2): drawn over the warp's moving tiles inside an occlusion query, it keeps only the
// fragments that warp.frag flagged in its status output. Colour writes are masked off.
uniform sampler2D status;  // R8: 1 where the solve stopped short
out vec4 frag;
void main() {
    if (texelFetch(status, ivec2(gl_FragCoord.xy), 0).r < 0.5) discard;
    frag = vec4(0.0);
}
