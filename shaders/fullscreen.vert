#version 330 core
// One triangle that covers the viewport; no vertex buffer (gl_VertexID only).
// Fragment shaders work in gl_FragCoord pixels of their render target: the centre of
// pixel (i, j) is (i + 0.5, j + 0.5), the convention of docs/method.md section 2.
void main() {
    vec2 corner = vec2(float((gl_VertexID << 1) & 2), float(gl_VertexID & 2));
    gl_Position = vec4(corner * 2.0 - 1.0, 0.0, 1.0);
}
