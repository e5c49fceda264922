#version 330
// Half-resolution input for AO (AOSettings.resolution = 0.5): per 2×2 block, the nearest
// geometry texel's depth and normal (sky only where the whole block is sky). Nearest, not
// averaged: an average of a silhouette's two sides is a surface that exists nowhere.
#if defined VERTEX_SHADER
#include "fullscreen.glsl"
#elif defined FRAGMENT_SHADER
#include "geometry.glsl"
uniform sampler2D u_depth;
uniform sampler2D u_normal;
uniform ivec2 u_src_size;
layout(location = 0) out vec4 o_depth;
layout(location = 1) out vec4 o_normal;
void main() {
    ivec2 t = ivec2(gl_FragCoord.xy);
    float best = 0.0;
    ivec2 at = min(2 * t, u_src_size - ivec2(1));
    for (int k = 0; k < 4; ++k) {
        ivec2 s = min(2 * t + ivec2(k & 1, k >> 1), u_src_size - ivec2(1));
        float d = texelFetch(u_depth, s, 0).r;
        if (is_geometry(d) && (best == 0.0 || d < best)) {
            best = d;
            at = s;
        }
    }
    o_depth = vec4(best, 0.0, 0.0, 1.0);
    o_normal = vec4(texelFetch(u_normal, at, 0).xyz, 1.0);   // consumers sanitise normals
}
#endif
