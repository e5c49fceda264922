#version 330
// Shows AO in context: ambient light modulated by AO (optionally with the multi-bounce
// approximation of Jimenez et al. 2016 for an albedo) plus one directional light.
#if defined VERTEX_SHADER
#include "fullscreen.glsl"
#elif defined FRAGMENT_SHADER
uniform sampler2D u_ao;
uniform sampler2D u_depth;
uniform sampler2D u_normal;
uniform vec3 u_light_dir;     // view space, towards the light
uniform float u_ambient;
uniform float u_direct;
uniform float u_albedo;
uniform int u_multibounce;
uniform int u_has_ao;        // 0: shade without AO (no AO effect requested)
out vec4 o_color;

vec3 multibounce(float v, vec3 albedo) {
    vec3 a = 2.0404 * albedo - 0.3324;
    vec3 b = -4.7951 * albedo + 0.6417;
    vec3 c = 2.7552 * albedo + 0.6903;
    return max(vec3(v), ((v * a + b) * v + c) * v);
}

void main() {
    ivec2 t = ivec2(gl_FragCoord.xy);
    float d = texelFetch(u_depth, t, 0).r;
    if (!(d > 0.0)) { o_color = vec4(0.55, 0.65, 0.8, 1.0); return; }
    vec3 n = normalize(texelFetch(u_normal, t, 0).xyz);
    float ao = u_has_ao != 0 ? texelFetch(u_ao, t, 0).r : 1.0;
    vec3 albedo = vec3(u_albedo);
    vec3 occ = u_multibounce != 0 ? multibounce(ao, albedo) : vec3(ao);
    vec3 c = albedo * (u_ambient * occ + u_direct * max(dot(n, normalize(u_light_dir)), 0.0));
    o_color = vec4(pow(c, vec3(1.0 / 2.2)), 1.0);
}
#endif
