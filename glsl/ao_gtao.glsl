#version 330
// GTAO (Jimenez et al. 2016): per slice, the two horizons are found in screen space and the
// cosine-weighted visibility is integrated analytically against the normal projected into the
// slice. Radius R bounds the horizon search. Defines: SLICES, STEPS (STEP_POWER, TAP_PLANE:
// ao_common.glsl; PACK_DEPTH: ao_packed.glsl).
#if defined VERTEX_SHADER
#include "fullscreen.glsl"
#elif defined FRAGMENT_SHADER
#include "ao_common.glsl"
uniform float u_power;
uniform float u_falloff;   // fraction of R over which occluders fade out
out vec4 o_ao;

// cos of the horizon angle from v on one side (sgn = ±1) of a slice, -1 where none. A
// function called once per side rather than a loop over the two sides: the same AO bit for
// bit, less time on llvmpipe (as VBAO's side_mask). fall (the fade range) is per pixel.
float side_horizon(ivec2 t, vec2 dir, float sgn, float jitter2, float step_px, vec3 p, vec3 n,
                   vec3 v, float fall) {
    float best = -1.0;
    for (int s = 1; s <= STEPS; ++s) {
        ivec2 si;
        vec2 st;
        if (!march_texel(t, dir, sgn, s, jitter2, step_px, si, st)) break;
        vec3 q;
        if (!march_point(t, si, st, n, q)) continue;
        vec3 hv = q - p;
        float l = length(hv);
        if (l < 1e-12) continue;
        float c = dot(hv / l, v);
        float fade = clamp((u_radius - l) / fall, 0.0, 1.0);
        best = max(best, mix(-1.0, c, fade));
    }
    return best;
}

void main() {
    ivec2 t = ivec2(gl_FragCoord.xy);
    float d;
    vec3 p, n;
    if (!surface_at(t, d, p, n)) { o_ao = ao_output(1.0, 0.0); return; }
    vec3 v = -view_ray(p);
    float step_px, jitter, jitter2;
    march_setup(t, d, STEPS, step_px, jitter, jitter2);
    float fall = max(u_falloff * u_radius, 1e-12);
    float vis = 0.0;
    for (int i = 0; i < SLICES; ++i) {
        float phi = (float(i) + jitter) * (PI / float(SLICES));
        vec2 dir;
        float np_len, gamma;
        if (!slice_frame(phi, t, d, p, n, v, dir, np_len, gamma)) continue;
        float h[2];
        h[0] = acos(clamp(side_horizon(t, dir, 1.0, jitter2, step_px, p, n, v, fall), -1.0,
                          1.0));
        h[1] = -acos(clamp(side_horizon(t, dir, -1.0, jitter2, step_px, p, n, v, fall), -1.0,
                           1.0));
        // clamp horizons to the hemisphere of the projected normal
        float h1 = gamma + max(h[1] - gamma, -0.5 * PI);
        float h0 = gamma + min(h[0] - gamma, 0.5 * PI);
        float sg = sin(gamma), cg = cos(gamma);
        float a0 = 0.25 * (-cos(2.0 * h0 - gamma) + cg + 2.0 * h0 * sg);
        float a1 = 0.25 * (-cos(2.0 * h1 - gamma) + cg + 2.0 * h1 * sg);
        vis += np_len * (a0 + a1);
    }
    o_ao = ao_output(pow(clamp(vis / float(SLICES), 0.0, 1.0), u_power), d, n);
}
#endif
