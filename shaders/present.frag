#version 330 core
// Presents the pipeline's output in the preview window (display only: no docs/method.md equation):
// `viewport` is the image's rectangle (fit to the window, aspect kept, maybe zoomed past the
// window's edges; the GL viewport is then only its visible part), and the image is
// flipped vertically because the pipeline keeps image row 0 (the top) at texture row 0 while
// the window's framebuffer row 0 is the bottom.
uniform sampler2D image;
uniform vec4 viewport;  // x, y, width, height of the image in framebuffer pixels (GL, y up)
out vec4 frag;
void main() {
    vec2 uv = (gl_FragCoord.xy - viewport.xy) / viewport.zw;
    frag = vec4(texture(image, vec2(uv.x, 1.0 - uv.y)).rgb, 1.0);
}
