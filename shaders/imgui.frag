#version 330 core
// Dear ImGui's fragments: vertex colour times the font texture
// (display only: no docs/method.md equation).
uniform sampler2D atlas;
in vec2 frag_uv;
in vec4 frag_colour;
out vec4 frag;
void main() {
    frag = frag_colour * texture(atlas, frag_uv);
}
