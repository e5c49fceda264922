#version 330
// Depth-aware spatial denoise (5×5, Gaussian × depth similarity), as GTAO's spatial pass.
// DENOISE_AXIS 0 or 1: one axis (x or y) of its separable approximation, 5 taps instead of 25
// (two passes, x then y; the Gaussian is separable, the depth weight is taken per pass).
#if defined VERTEX_SHADER
#include "fullscreen.glsl"
#elif defined FRAGMENT_SHADER
uniform sampler2D u_ao;
uniform sampler2D u_depth;
uniform ivec2 u_size;
uniform float u_sharpness;   // relative depth difference that halves a weight
out vec4 o_ao;
#include "geometry.glsl"
void main() {
    ivec2 t = ivec2(gl_FragCoord.xy);
    float d = texelFetch(u_depth, t, 0).r;
    if (!is_geometry(d)) { o_ao = vec4(1.0); return; }
#if !defined DENOISE_AXIS
    const int RX = 2, RY = 2;
#elif DENOISE_AXIS == 0
    const int RX = 2, RY = 0;
#else
    const int RX = 0, RY = 2;
#endif
    float sum = 0.0, wsum = 0.0;
    for (int y = -RY; y <= RY; ++y) {
        for (int x = -RX; x <= RX; ++x) {
            ivec2 s = clamp(t + ivec2(x, y), ivec2(0), u_size - ivec2(1));
            float ds = texelFetch(u_depth, s, 0).r;
            if (!is_geometry(ds)) continue;
            float rel = abs(ds - d) / d / u_sharpness;
            float w = exp(-0.5 * float(x * x + y * y) / 2.25) / (1.0 + rel * rel);
            sum += w * texelFetch(u_ao, s, 0).r;
            wsum += w;
        }
    }
    o_ao = vec4(sum / max(wsum, 1e-12));
}
#endif
