#version 330 core
// The ratio-image detail of docs/method.md E8 (Liu, Shan and Zhang 2001, "Expressive
// expression mapping with ratio images"): the warped frame T is multiplied, colour by
// colour, by the expressive photo's shading ratio to its own neutral,
//   out = T exp(s m q),
// q the limited fine log ratio (both photos warped to the subject's expression geometry,
// made on the CPU by elasticgl.face.detail_ratio), m the mask, s the strength (a uniform,
// set per frame). exp(0) = 1: where m = 0 or s = 0 the frame is T exactly.
// NumPy reference: elasticgl.core.detail_ratio.apply_ratio.
uniform sampler2D image;   // T: the warped frame
uniform sampler2D ratio;   // (q, m) in red and green, float32
uniform float strength;

out vec4 frag;

void main() {
    ivec2 i = ivec2(gl_FragCoord.xy);
    vec4 t = texelFetch(image, i, 0);
    vec2 qm = texelFetch(ratio, i, 0).rg;
    frag = vec4(t.rgb * exp(strength * qm.y * qm.x), t.a);
}
