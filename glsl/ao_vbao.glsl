#version 330
// Screen-space AO with visibility bitmasks (Therrien, Levesque, Gilet 2023): GTAO's slices,
// but instead of one horizon per side each sample occludes the range of angles between its
// front face and its back face (the surface pushed back by a thickness along the view ray),
// marked in a 32-sector bitmask over the slice's hemisphere; so thin geometry (poles, leaves,
// railings) occludes only what it covers and light passes behind it. Sectors are uniform in
// sin(angle from the projected normal), i.e. cosine-weighted within the slice, and each slice
// is weighted by the projected normal's length, as GTAO does. R bounds the search; u_thickness
// is the assumed depth of every surface, a fraction of R. Defines: SLICES, STEPS (STEP_POWER,
// TAP_PLANE: ao_common.glsl; PACK_DEPTH: ao_packed.glsl).
#if defined VERTEX_SHADER
#include "fullscreen.glsl"
#elif defined FRAGMENT_SHADER
#include "ao_common.glsl"
uniform float u_power;
uniform float u_falloff;     // fraction of R over which occluders fade out
uniform float u_thickness;   // assumed surface thickness, fraction of R
out vec4 o_ao;

const int SECTORS = 32;

// the sectors whose centres lie in [a0, b0] (fractions of the hemisphere, 0 <= a0 <= b0 <= 1):
// centres, not any overlap, so a plane seen edge-on (both ends at 0 or 1) occludes nothing
uint sector_bits(float a0, float b0) {
    int a = int(clamp(ceil(a0 * float(SECTORS) - 0.5), 0.0, float(SECTORS)));
    int b = int(clamp(floor(b0 * float(SECTORS) - 0.5) + 1.0, 0.0, float(SECTORS)));
    if (b <= a) return 0u;
    uint hi = b >= SECTORS ? 0xFFFFFFFFu : ((1u << uint(b)) - 1u);
    uint lo = (1u << uint(a)) - 1u;
    return hi & ~lo;
}

// sin of a face's angle from the projected normal on one side, clamped to ±pi/2: the angle is
// sgn·acos(c) − gamma for c = cos(angle from v), in [−pi/2, 3pi/2] on side + and
// [−3pi/2, pi/2] on side −, so where its cosine is negative it lies beyond the side's end
// (the clamp gives sgn); else sin(sgn·A − gamma) = sgn·sin A·cos gamma − cos A·sin gamma with
// cos A = c, sin A = sqrt(1 − c²). No transcendentals per tap (acos and sin cost most of
// a tap on a CPU rasteriser); the same value as sin(clamp(sgn·acos(c) − gamma)) within
// rounding. The clamped sine rises with the angle, so min/max of it order the faces.
float side_sin(float c, float sgn, float cg, float sg) {
    c = clamp(c, -1.0, 1.0);
    float s = sqrt(max(1.0 - c * c, 0.0));
    return c * cg + sgn * s * sg < 0.0 ? sgn : sgn * s * cg - c * sg;
}

// set bits of x (bitCount needs GLSL 4.00; these passes are GLSL 3.30)
int popcount32(uint x) {
    x = x - ((x >> 1u) & 0x55555555u);
    x = (x & 0x33333333u) + ((x >> 2u) & 0x33333333u);
    x = (x + (x >> 4u)) & 0x0F0F0F0Fu;
    return int((x * 0x01010101u) >> 24u);
}

// The sectors that one side (sgn = ±1) of a slice's march covers. A function called once per
// side rather than a loop over the two sides: the same AO bit for bit, ~10 % less time on
// llvmpipe. thick, r2 (R²) and inv_fall (1 / the fade range) are per pixel.
uint side_mask(ivec2 t, vec2 dir, float sgn, float jitter2, float step_px, vec3 p, vec3 n,
               vec3 v, float thick, float r2, float inv_fall, float cg, float sg) {
    uint mask = 0u;
    for (int s = 1; s <= STEPS; ++s) {
        ivec2 si;
        vec2 st;
        if (!march_texel(t, dir, sgn, s, jitter2, step_px, si, st)) break;
        vec3 q;
        if (!march_point(t, si, st, n, q)) continue;
        vec3 front = q - p;
        float lf2 = dot(front, front);
        if (lf2 < 1e-24 || lf2 > r2) continue;
        float il = inversesqrt(lf2), lf = lf2 * il;
        if (lf >= u_radius) continue;           // faded out entirely
        float fade = min((u_radius - lf) * inv_fall, 1.0);
        vec3 back = front + view_ray(q) * thick;   // the surface pushed away
        // front and back faces as angles from v on this side (no wrap-around: the
        // back face tends towards pi, behind the surface), then from the normal, as
        // the sines of those angles (side_sin)
        float sf = side_sin(dot(front, v) * il, sgn, cg, sg);
        float sb = side_sin(dot(back, v) * inversesqrt(dot(back, back)), sgn, cg, sg);
        // cosine-weighted sectors: uniform in sin(angle); a fading occluder covers
        // a proportionally narrower range
        float a = 0.5 * (min(sf, sb) + 1.0), b = 0.5 * (max(sf, sb) + 1.0);
        mask |= sector_bits(a, a + (b - a) * fade);
    }
    return mask;
}

void main() {
    ivec2 t = ivec2(gl_FragCoord.xy);
    float d;
    vec3 p, n;
    if (!surface_at(t, d, p, n)) { o_ao = ao_output(1.0, 0.0); return; }
    vec3 v = -view_ray(p);
    float step_px, jitter, jitter2;
    march_setup(t, d, STEPS, step_px, jitter, jitter2);
    float thick = u_thickness * u_radius;
    // per pixel, not per tap: the fade's scale, R² (taps are rejected on the squared length,
    // and one inversesqrt gives both the length and the unit direction)
    float inv_fall = 1.0 / max(u_falloff * u_radius, 1e-12);
    float r2 = u_radius * u_radius;
    float vis = 0.0, weight = 0.0;
    for (int i = 0; i < SLICES; ++i) {
        float phi = (float(i) + jitter) * (PI / float(SLICES));
        // angles in the slice are measured from v, positive towards +dir (as GTAO's
        // horizons); gamma is the projected normal's, so the hemisphere is gamma ± pi/2
        vec2 dir;
        float np_len, gamma;
        if (!slice_frame(phi, t, d, p, n, v, dir, np_len, gamma)) continue;
        float cg = cos(gamma), sg = sin(gamma);
        uint mask = side_mask(t, dir, 1.0, jitter2, step_px, p, n, v, thick, r2, inv_fall, cg,
                              sg)
                  | side_mask(t, dir, -1.0, jitter2, step_px, p, n, v, thick, r2, inv_fall, cg,
                              sg);
        vis += np_len * (1.0 - float(popcount32(mask)) / float(SECTORS));
        weight += np_len;
    }
    float ao = weight > 0.0 ? vis / weight : 1.0;
    o_ao = ao_output(pow(clamp(ao, 0.0, 1.0), u_power), d, n);
}
#endif
