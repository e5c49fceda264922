#version 330
// Hemisphere SSAO (normal-oriented kernel, range check). 1 = open, 0 = occluded.
// Defines: SAMPLES (kernel size). Uniforms: u_kernel (unit-ball points, z >= 0), u_power.
#if defined VERTEX_SHADER
#include "fullscreen.glsl"
#elif defined FRAGMENT_SHADER
#include "ao_common.glsl"
uniform vec3 u_kernel[SAMPLES];
uniform float u_power;
uniform float u_bias;       // relative to R
out vec4 o_ao;
void main() {
    ivec2 t = ivec2(gl_FragCoord.xy);
    float d;
    vec3 p, n;
    if (!surface_at(t, d, p, n)) { o_ao = vec4(1.0); return; }
    float a = ign(t) * 2.0 * PI;
    vec3 r = vec3(cos(a), sin(a), 0.0);
    vec3 tg = normalize(abs(dot(r, n)) > 0.99 ? cross(n, vec3(0, 1, 0)) : r - n * dot(r, n));
    mat3 tbn = mat3(tg, cross(n, tg), n);
    float occ = 0.0;
    for (int i = 0; i < SAMPLES; ++i) {
        vec3 s = p + tbn * u_kernel[i] * u_radius;
        if (s.z >= -1e-6 * d) continue;
        vec2 st = project(s);
        float ds = depth_at(ivec2(floor(st + 0.5)));
        if (ds == 0.0) continue;
        float range = smoothstep(0.0, 1.0, u_radius / max(abs(d - ds), 1e-12));
        occ += (ds <= -s.z - u_bias * u_radius ? 1.0 : 0.0) * range;
    }
    o_ao = vec4(pow(clamp(1.0 - occ / float(SAMPLES), 0.0, 1.0), u_power));
}
#endif
