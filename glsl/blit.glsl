#version 330
// Shows a texture on the window (u_grey: replicate the red channel, for AO-only views).
#if defined VERTEX_SHADER
#include "fullscreen.glsl"
#elif defined FRAGMENT_SHADER
uniform sampler2D u_tex;
uniform int u_grey;
out vec4 o_color;
void main() {
    vec4 c = texelFetch(u_tex, ivec2(gl_FragCoord.xy), 0);
    o_color = u_grey != 0 ? vec4(c.rrr, 1.0) : vec4(c.rgb, 1.0);
}
#endif
