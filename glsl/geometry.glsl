// The one rule for "is there geometry at this pixel", shared by every pass (network and
// classical): a finite view depth >= FLT_MIN. Zero, negative, NaN, Inf and denormal depths
// are background (many GPUs flush denormals to zero, so treating them as background is the
// only rule every driver agrees on). The PyTorch and numpy references use the same rule.

bool finite1(float v) { return !(isnan(v) || isinf(v)); }

bool is_geometry(float d) { return d >= 1.17549435e-38 && finite1(d); }

// Unit normal of the plane spanned by two view-space edges, or vec3(0) where they are zero,
// infinite or parallel. The edges are normalised first: at millimetre scale their cross
// product is ~1e-24 long, so any absolute threshold on it would break scale invariance
// (and normalize(0) would be NaN).
vec3 normal_of_edges(vec3 a, vec3 b) {
    float la = dot(a, a), lb = dot(b, b);
    if (!(la > 0.0 && lb > 0.0) || isinf(la) || isinf(lb)) return vec3(0.0);
    vec3 c = cross(a * inversesqrt(la), b * inversesqrt(lb));
    float lc = dot(c, c);
    return lc > 1e-12 ? c * inversesqrt(lc) : vec3(0.0);
}
