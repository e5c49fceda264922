// What a pass that the depth-aware denoise reads writes (the horizon passes GTAO and VBAO, and a
// separable denoise's x pass): AO `ao` at a pixel of geometry depth `d` (0 on background).
// PACK_DEPTH: (ao, d) into an RG target, so the denoise reads each tap's AO and depth in one
// fetch (on a CPU rasteriser a fetch costs more than the few multiply-adds of a tap; the same
// AO bit for bit); else AO alone. PACK_NORMAL (with PACK_DEPTH, for a denoise that weighs
// normals, DENOISE_NORMAL_SQUARINGS): (ao, d, the pixel's unit view-space normal `n`
// octahedron-encoded) into an RGBA target.
#if defined PACK_NORMAL || defined DENOISE_NORMAL_SQUARINGS
// A unit vector as a point of the square [-1, 1]² (the octahedral map: exact in fp32 to a few
// ulp after oct_decode), and back.
vec2 oct_encode(vec3 n) {
    n /= abs(n.x) + abs(n.y) + abs(n.z);
    vec2 e = n.xy;
    if (n.z < 0.0)
        e = (1.0 - abs(e.yx)) * vec2(e.x >= 0.0 ? 1.0 : -1.0, e.y >= 0.0 ? 1.0 : -1.0);
    return e;
}

vec3 oct_decode(vec2 e) {
    vec3 n = vec3(e, 1.0 - abs(e.x) - abs(e.y));
    float f = max(-n.z, 0.0);
    n.x += n.x >= 0.0 ? -f : f;
    n.y += n.y >= 0.0 ? -f : f;
    return normalize(n);
}
#endif

#ifdef PACK_NORMAL
vec4 ao_output_packed(float ao, float d, vec2 n_oct) {
    return vec4(ao, d, n_oct);
}
#endif

vec4 ao_output(float ao, float d, vec3 n) {
#ifdef PACK_NORMAL
    return vec4(ao, d, oct_encode(n));
#elif defined PACK_DEPTH
    return vec4(ao, d, 0.0, 0.0);
#else
    return vec4(ao);
#endif
}

vec4 ao_output(float ao, float d) {
    return ao_output(ao, d, vec3(0.0, 0.0, 1.0));
}
