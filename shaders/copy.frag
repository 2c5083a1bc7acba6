#version 330 core
// A plain textured copy at 1:1, the memory floor the bench compares against
// (display only: no docs/method.md equation).
uniform sampler2D source;
out vec4 frag;
void main() {
    frag = texelFetch(source, ivec2(gl_FragCoord.xy), 0);
}
