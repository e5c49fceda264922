#version 330
// The host's G-buffer pass: positive linear view depth (0 where nothing was drawn), world-space
// normal and albedo, as a typical deferred renderer stores them.
#if defined VERTEX_SHADER
in vec3 in_position;
in vec3 in_normal;
uniform mat4 m_proj;
uniform mat4 m_view;
uniform mat4 m_model;
out float v_view_z;
out vec3 v_normal;
void main() {
    vec4 p = m_view * m_model * vec4(in_position, 1.0);
    v_view_z = -p.z;
    v_normal = mat3(m_model) * in_normal;
    gl_Position = m_proj * p;
}
#elif defined FRAGMENT_SHADER
in float v_view_z;
in vec3 v_normal;
uniform vec3 albedo;
layout(location = 0) out float g_view_z;
layout(location = 1) out vec4 g_normal;
layout(location = 2) out vec4 g_albedo;
void main() {
    g_view_z = v_view_z;
    g_normal = vec4(normalize(v_normal), 0.0);
    g_albedo = vec4(albedo, 1.0);
}
#endif
