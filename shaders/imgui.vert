#version 330 core
// Dear ImGui's vertices (the preview window's panel and overlay): positions in window
// pixels, top-left origin (display only: no docs/method.md equation).
uniform mat4 projection;
in vec2 position;
in vec2 uv;
in vec4 colour;
out vec2 frag_uv;
out vec4 frag_colour;
void main() {
    frag_uv = uv;
    frag_colour = colour;
    gl_Position = projection * vec4(position, 0.0, 1.0);
}
