#version 330
// Depth-aware bilinear upsampling of half-resolution AO to the full-resolution G-buffer: the
// four bilinear taps are weighted by depth similarity (relative difference, halved at
// u_sharpness); where no tap is similar (a silhouette thinner than a half-res texel), the
// most similar tap is used. Sky stays 1.
#if defined VERTEX_SHADER
#include "fullscreen.glsl"
#elif defined FRAGMENT_SHADER
#include "geometry.glsl"
uniform sampler2D u_ao;         // half resolution
uniform sampler2D u_depth_lo;   // its depth (ao_downsample)
uniform sampler2D u_depth;      // full resolution
uniform ivec2 u_lo_size;
uniform float u_sharpness;
out vec4 o_ao;
void main() {
    ivec2 t = ivec2(gl_FragCoord.xy);
    float d = texelFetch(u_depth, t, 0).r;
    if (!is_geometry(d)) { o_ao = vec4(1.0); return; }
    vec2 s = (vec2(t) + 0.5) * 0.5 - 0.5;
    ivec2 i0 = ivec2(floor(s));
    vec2 f = s - vec2(i0);
    float sum = 0.0, wsum = 0.0, closest = 1e30, fallback = 1.0;
    for (int k = 0; k < 4; ++k) {
        ivec2 o = ivec2(k & 1, k >> 1);
        ivec2 q = clamp(i0 + o, ivec2(0), u_lo_size - ivec2(1));
        float dl = texelFetch(u_depth_lo, q, 0).r;
        if (!is_geometry(dl)) continue;
        float a = texelFetch(u_ao, q, 0).r;
        float rel = abs(dl - d) / d;
        if (rel < closest) { closest = rel; fallback = a; }
        float bw = (o.x == 1 ? f.x : 1.0 - f.x) * (o.y == 1 ? f.y : 1.0 - f.y);
        float x = rel / u_sharpness;
        float w = bw / (1.0 + x * x);
        sum += w * a;
        wsum += w;
    }
    o_ao = vec4(wsum > 1e-3 ? sum / wsum : fallback);
}
#endif
