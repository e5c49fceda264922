#version 140
// The mean of two turns of the network (AOSettings.turns = 2): the AO of the view and the AO
// of its mirror image, written back in the host's layout by the second run (u_mirror_x), so
// texel by texel the same pixel. R32F in, R32F out (GL 3.1 feature set).
#if defined VERTEX_SHADER
#include "fullscreen.glsl"
#elif defined FRAGMENT_SHADER
uniform sampler2D u_first;
uniform sampler2D u_second;
out vec4 o_ao;
void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    o_ao = vec4(0.5 * (texelFetch(u_first, p, 0).r + texelFetch(u_second, p, 0).r), 0.0, 0.0, 1.0);
}
#endif
