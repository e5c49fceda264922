#version 330
// Crytek SSAO (Mittring 2007): sphere samples around the point, no normals; a sample behind
// the depth buffer occludes. A flat surface occludes half the sphere, so the open fraction
// is doubled before the power curve.
#if defined VERTEX_SHADER
#include "fullscreen.glsl"
#elif defined FRAGMENT_SHADER
#include "ao_common.glsl"
uniform vec3 u_kernel[SAMPLES];   // unit-ball points
uniform float u_power;
out vec4 o_ao;
void main() {
    ivec2 t = ivec2(gl_FragCoord.xy);
    float d = depth_at(t);
    if (d == 0.0) { o_ao = vec4(1.0); return; }
    vec3 p = view_pos(vec2(t), d);
    float a = ign(t) * 2.0 * PI;
    mat3 rot = mat3(cos(a), sin(a), 0.0, -sin(a), cos(a), 0.0, 0.0, 0.0, 1.0);
    float occ = 0.0;
    for (int i = 0; i < SAMPLES; ++i) {
        vec3 s = p + rot * u_kernel[i] * u_radius;
        if (s.z >= -1e-6 * d) continue;
        float ds = depth_at(ivec2(floor(project(s) + 0.5)));
        if (ds == 0.0) continue;
        float range = smoothstep(0.0, 1.0, u_radius / max(abs(d - ds), 1e-12));
        occ += (ds < -s.z ? 1.0 : 0.0) * range;
    }
    float open = clamp(2.0 * (1.0 - occ / float(SAMPLES)), 0.0, 1.0);
    o_ao = vec4(pow(open, u_power));
}
#endif
