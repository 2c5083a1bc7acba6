#version 330 core
// The warp on the tiles that no vector reaches (docs/method.md 4.2): there d = 0, the
// Newton solve stops at y = x, and the warp is this copy of the neutral image.
uniform sampler2D neutral;
out vec4 frag;
void main() {
    frag = texelFetch(neutral, ivec2(gl_FragCoord.xy), 0);
}
