#version 330
// The host's full-screen quad (moderngl-window's geometry.quad_fs) for its screen passes.
in vec3 in_position;
out vec2 uv;
void main() {
    uv = in_position.xy * 0.5 + 0.5;
    gl_Position = vec4(in_position, 1.0);
}
