// The elastic force of docs/method.md 1.2-1.3 with E1, summed over the control vectors.
// Needs MAX_CONTROLS (a define injected from Python: the uniform block's capacity).
// requires: MAX_CONTROLS
//
// Each vector is two vec4 in std140 (packed by elasticgl.core.controls.pack_std140):
//   a = (P1.x, P1.y, u.x, u.y)
//   b = (1 / (2 sigma_i^2), 1 / (2 sigma_q^2), d0, (cutoff radius)^2)
layout(std140) uniform Controls {
    vec4 control_data[2 * MAX_CONTROLS];
};
uniform int control_count;

// One vector's term, added to d and J:
// d_k(p) = d0_k g_k(p) u_k                                       (eq. 3-6, E1)
// g    = exp(-r_i^2 / (2 sigma_i^2) - r_q^2 / (2 sigma_q^2)),  r_i = R.u (eq. 1), r_q = R.n (eq. 2)
// J_k  = grad d_k = d0_k u_k (grad g_k)^T,  grad g = -2 g (r_i a_i u + r_q a_q n)
// J is column-major as GLSL stores it: J[j] = dd/dx_j.
void add_elastic_term(int k, vec2 p, inout vec2 d, inout mat2 J) {
    vec4 a = control_data[2 * k];
    vec4 b = control_data[2 * k + 1];
    vec2 R = p - a.xy;
    if (dot(R, R) > b.w) return;  // beyond CUTOFF_SIGMAS (5): < 3.7e-6 d0 (docs/method.md 4.1)
    vec2 u = a.zw;
    vec2 n = vec2(-u.y, u.x);
    float r_i = dot(R, u);
    float r_q = dot(R, n);
    float g = exp(-(r_i * r_i * b.x + r_q * r_q * b.y));
    float s = b.z * g;
    d += s * u;
    vec2 grad_g = -2.0 * (r_i * b.x * u + r_q * b.y * n);  // grad g / g
    J += outerProduct(s * u, grad_g);
}

// The resultant: d(p) = sum_k d_k(p), J(p) = sum_k J_k(p).
void elastic_field(vec2 p, out vec2 d, out mat2 J) {
    d = vec2(0.0);
    J = mat2(0.0);
    for (int k = 0; k < control_count; ++k) {
        add_elastic_term(k, p, d, J);
    }
}
