#version 330
// HBAO (Bavoil, Sainz & Dimitrov 2008): per direction, march in screen space and keep the
// highest horizon above the tangent plane; AO = 1 - mean(sum of sin h increments) with a
// distance falloff. Elevations are measured from the tangent plane itself (sin h = h·n/|h|,
// as HBAO+ does), not from a per-direction tangent vector: a sample rounded to a pixel centre
// still lies in a flat floor's plane, so flat surfaces stay open; u_angle_bias (sin of the
// bias angle) absorbs depth quantisation on curved surfaces. Defines: DIRECTIONS, STEPS.
#if defined VERTEX_SHADER
#include "fullscreen.glsl"
#elif defined FRAGMENT_SHADER
#include "ao_common.glsl"
uniform float u_power;
uniform float u_angle_bias;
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
        float best = u_angle_bias;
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
            float sin_h = dot(h, n) * inversesqrt(l2);   // elevation above the tangent plane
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
