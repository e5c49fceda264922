#version 330
// HBAO (Bavoil, Sainz & Dimitrov 2008): per direction, march in screen space and keep the
// highest horizon above the tangent plane; AO = 1 - mean(sin h - sin t) with a distance falloff.
// Defines: DIRECTIONS, STEPS.
#if defined VERTEX_SHADER
#include "fullscreen.glsl"
#elif defined FRAGMENT_SHADER
#include "ao_common.glsl"
uniform float u_power;
out vec4 o_ao;
void main() {
    ivec2 t = ivec2(gl_FragCoord.xy);
    float d;
    vec3 p, n;
    if (!surface_at(t, d, p, n)) { o_ao = vec4(1.0); return; }
    float rad_px = u_radius * texels_per_unit(d);
    float step_px = max(rad_px / float(STEPS + 1), 1.0);
    float jitter = ign(t);
    float sum = 0.0;
    for (int i = 0; i < DIRECTIONS; ++i) {
        float a = (float(i) + jitter) * (2.0 * PI / float(DIRECTIONS));
        vec2 dir = texel_dir(vec2(cos(a), sin(a)));
        // tangent direction in view space along this screen direction
        vec3 pn = view_pos(vec2(t) + dir, d);
        vec3 tv = pn - p;
        tv -= n * dot(tv, n);
        float tan_t = tv.z / max(length(tv.xy), 1e-12);
        float sin_t = tan_t * inversesqrt(1.0 + tan_t * tan_t);
        float best = sin_t;
        float acc = 0.0;
        for (int s = 1; s <= STEPS; ++s) {
            vec2 st = vec2(t) + dir * (float(s) - 0.5 + jitter) * step_px;
            ivec2 si = ivec2(floor(st + 0.5));
            if (any(lessThan(si, ivec2(0))) || any(greaterThanEqual(si, u_size))) break;
            float ds = depth_at(si);
            if (ds == 0.0) continue;
            vec3 h = view_pos(vec2(si), ds) - p;
            float l2 = dot(h, h);
            if (l2 > u_radius * u_radius || l2 < 1e-24) continue;
            float sin_h = h.z * inversesqrt(l2);   // elevation towards the camera (+z)
            if (sin_h > best) {
                float w = 1.0 - l2 / (u_radius * u_radius);
                acc += (sin_h - best) * w;
                best = sin_h;
            }
        }
        sum += acc;
    }
    o_ao = vec4(pow(clamp(1.0 - sum / float(DIRECTIONS), 0.0, 1.0), u_power));
}
#endif
