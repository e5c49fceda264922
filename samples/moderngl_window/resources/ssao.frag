#version 330
// The host's own SSAO (hemisphere kernel in view space, as in LearnOpenGL and
// moderngl-window's example): what DeepAO replaces.
in vec2 uv;
uniform sampler2D g_view_z;
uniform sampler2D g_normal;
uniform mat4 m_proj;
uniform mat4 m_view;
uniform vec3 kernel[32];
uniform float radius;
out float ao;
vec3 view_pos(vec2 st) {
    float z = texture(g_view_z, st).r;
    vec2 ndc = st * 2.0 - 1.0;
    return vec3(ndc.x * z / m_proj[0][0], ndc.y * z / m_proj[1][1], -z);
}
void main() {
    float z = texture(g_view_z, uv).r;
    if (z <= 0.0) { ao = 1.0; return; }
    vec3 p = view_pos(uv);
    vec3 n = normalize(mat3(m_view) * texture(g_normal, uv).xyz);
    vec3 t = normalize(cross(n, abs(n.y) < 0.9 ? vec3(0.0, 1.0, 0.0) : vec3(1.0, 0.0, 0.0)));
    mat3 tbn = mat3(t, cross(n, t), n);
    float occ = 0.0;
    for (int i = 0; i < 32; ++i) {
        vec3 s = p + tbn * kernel[i] * radius;
        vec4 c = m_proj * vec4(s, 1.0);
        vec2 st = c.xy / c.w * 0.5 + 0.5;
        float sz = texture(g_view_z, st).r;
        float range = smoothstep(0.0, 1.0, radius / max(abs(-p.z - sz), 1e-6));
        occ += (sz > 0.0 && sz < -s.z - 0.02 * radius ? 1.0 : 0.0) * range;
    }
    ao = 1.0 - occ / 32.0;
}
