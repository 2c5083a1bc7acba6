#version 330 core
// The field pass splats: instance k draws one quad over the field-grid nodes within
// vector k's cutoff radius, so each node evaluates only the vectors that reach it
// (eq. 3-6 summed by additive blending, docs/method.md 1.3). Four vertices, a strip.
#include "controls.glsl"

uniform vec2 field_origin;
uniform float field_step;
uniform vec2 field_size;  // grid nodes (columns, rows)

flat out int vector_index;

void main() {
    vector_index = gl_InstanceID;
    vec4 a = control_data[2 * gl_InstanceID];
    float reach = sqrt(control_data[2 * gl_InstanceID + 1].w);
    // node i sits at texel coordinate i + 0.5; pad one texel so no reached node is missed
    vec2 centre = (a.xy - field_origin) / field_step + 0.5;
    vec2 half_size = vec2(reach / field_step + 1.0);
    vec2 corner = vec2(float(gl_VertexID & 1), float((gl_VertexID >> 1) & 1)) * 2.0 - 1.0;
    vec2 texel = clamp(centre + corner * half_size, vec2(0.0), field_size);
    gl_Position = vec4(texel / field_size * 2.0 - 1.0, 0.0, 1.0);
}
