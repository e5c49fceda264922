#version 330
// The host's lighting pass: albedo × (ambient × AO + diffuse).
in vec2 uv;
uniform sampler2D g_normal;
uniform sampler2D g_albedo;
uniform sampler2D ao;
uniform vec3 light_dir;
out vec4 color;
void main() {
    vec4 a = texture(g_albedo, uv);
    if (a.a == 0.0) { color = vec4(0.55, 0.65, 0.8, 1.0); return; }
    float diffuse = max(dot(normalize(texture(g_normal, uv).xyz), -light_dir), 0.0);
    color = vec4(a.rgb * (0.6 * texture(ao, uv).r + 0.5 * diffuse), 1.0);
}
