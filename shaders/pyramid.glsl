// Burt-Adelson pyramid kernels for the detail pass (docs/method.md 1.5, E5); the same maths as
// the "detail section" of elasticgl/core/reference.py, pixel for pixel:
//   reduce(G)[j] = sum_{a,b} w[a] w[b] G[2j + (a, b)]               w = [1 4 6 4 1] / 16
//   expand(C)[i] = 4 sum_{a,b} w[a] w[b] up(C)[i + (a, b)]          up(C)[2k] = C[k], else 0
// with reflect-101 borders (dcb|abcd|cba) at the resolution the kernel runs at: the fine
// level for both. Reflect-101 keeps the parity of an index, so in expand only the taps with
// i + a even land on a coarse sample (3 or 2 per axis); the rest are up()'s zeros.
// All indices are texel indices (texelFetch): row 0 is image row 0, no filtering.

const float W5[5] = float[5](0.0625, 0.25, 0.375, 0.25, 0.0625);

// Every tap lies in [-2, n + 1], where reflecting once (twice for n = 2) gives the same
// index as folding by the period 2n - 2; selects, not an integer modulo, which SIMD
// software renderers (llvmpipe) run lane by lane.
int reflect101(int i, int n) {
    int r = abs(i);
    r = r < n ? r : 2 * n - 2 - r;
    return n == 1 ? 0 : abs(r);
}

// reduce(fine) at coarse texel j
vec4 reduce_at(sampler2D fine, ivec2 j) {
    ivec2 n = textureSize(fine, 0);
    int xs[5];
    for (int a = 0; a < 5; ++a) xs[a] = reflect101(2 * j.x + a - 2, n.x);
    vec4 sum = vec4(0.0);
    for (int b = 0; b < 5; ++b) {
        int y = reflect101(2 * j.y + b - 2, n.y);
        vec4 row = vec4(0.0);
        for (int a = 0; a < 5; ++a) row += W5[a] * texelFetch(fine, ivec2(xs[a], y), 0);
        sum += W5[b] * row;
    }
    return sum;
}

// expand(coarse) at fine texel i of a fine level of size n_fine
vec4 expand_at(sampler2D coarse, ivec2 i, ivec2 n_fine) {
    int ax = (i.x & 1) == 0 ? -2 : -1;  // first tap with i + a even
    int ay = (i.y & 1) == 0 ? -2 : -1;
    vec4 sum = vec4(0.0);
    for (int b = ay; b <= 2; b += 2) {
        int y = reflect101(i.y + b, n_fine.y) / 2;
        vec4 row = vec4(0.0);
        for (int a = ax; a <= 2; a += 2) {
            int x = reflect101(i.x + a, n_fine.x) / 2;
            row += W5[a + 2] * texelFetch(coarse, ivec2(x, y), 0);
        }
        sum += W5[b + 2] * row;
    }
    return 4.0 * sum;
}
