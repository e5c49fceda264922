#version 330
// Depth-aware spatial denoise (5×5, Gaussian × depth similarity), as GTAO's spatial pass.
// DENOISE_AXIS 0 or 1: one axis (x or y) of its separable approximation, 5 taps instead of 25
// (two passes, x then y; the Gaussian is separable, the depth weight is taken per pass).
// u_ao holds (AO, geometry depth or 0): the PACK_DEPTH output (ao_packed.glsl) of the pass
// before, so each tap reads both in one fetch. PACK_DEPTH: this pass writes (AO, depth) too,
// for the next denoise pass. AO_IMAGE: u_ao is loaded as an rg32f image (u_ao_img, the same
// texture) instead of fetched: the same values, cheaper on llvmpipe (ao_common.glsl).
// DENOISE_NORMAL_SQUARINGS m: each tap's weight also × max(n·n', 0)^(2^m), n and n' the pixel's
// and the tap's view-space normals, which u_ao then carries octahedron-encoded in .ba
// (PACK_NORMAL of the pass before): the blur stays on one surface across creases, where the
// depth runs on and the depth weight cannot tell. PACK_NORMAL here: the x pass hands the
// normals on to the y pass.
// DENOISE_RADIUS r (separable passes only; 2 unless defined): 2r + 1 taps, the Gaussian's
// σ = (r + 1) / 2 px (σ 1.5 at r = 2).
#ifdef AO_IMAGE
#extension GL_ARB_shader_image_load_store : require
#endif
#if defined VERTEX_SHADER
#include "fullscreen.glsl"
#elif defined FRAGMENT_SHADER
uniform sampler2D u_ao;      // (AO, depth)
uniform ivec2 u_size;
uniform float u_sharpness;   // relative depth difference that halves a weight
out vec4 o_ao;
#include "geometry.glsl"
#include "ao_packed.glsl"
#ifdef AO_IMAGE
#ifdef DENOISE_NORMAL_SQUARINGS
layout(rgba32f) readonly uniform image2D u_ao_img;
#else
layout(rg32f) readonly uniform image2D u_ao_img;
#endif
#define AO_TEXEL(t) imageLoad(u_ao_img, t)
#else
#define AO_TEXEL(t) texelFetch(u_ao, t, 0)
#endif

void main() {
    ivec2 t = ivec2(gl_FragCoord.xy);
    vec4 c = AO_TEXEL(t);
    float d = c.g;
    if (!is_geometry(d)) { o_ao = ao_output(1.0, 0.0); return; }
#ifdef DENOISE_NORMAL_SQUARINGS
    vec3 n = oct_decode(c.ba);
#endif
#ifndef DENOISE_RADIUS
#define DENOISE_RADIUS 2
#endif
    const float SIGMA2 = 0.25 * float((DENOISE_RADIUS + 1) * (DENOISE_RADIUS + 1));
#if !defined DENOISE_AXIS
    const int RX = DENOISE_RADIUS, RY = DENOISE_RADIUS;
#elif DENOISE_AXIS == 0
    const int RX = DENOISE_RADIUS, RY = 0;
#else
    const int RX = 0, RY = DENOISE_RADIUS;
#endif
    float sum = 0.0, wsum = 0.0;
    for (int y = -RY; y <= RY; ++y) {
        for (int x = -RX; x <= RX; ++x) {
            ivec2 s = clamp(t + ivec2(x, y), ivec2(0), u_size - ivec2(1));
            vec4 ad = AO_TEXEL(s);
            if (!is_geometry(ad.y)) continue;
            float rel = abs(ad.y - d) / d / u_sharpness;
            float w = exp(-0.5 * float(x * x + y * y) / SIGMA2) / (1.0 + rel * rel);
#ifdef DENOISE_NORMAL_SQUARINGS
            float cn = max(dot(n, oct_decode(ad.ba)), 0.0);
            for (int k = 0; k < DENOISE_NORMAL_SQUARINGS; ++k) cn *= cn;
            w *= cn;
#endif
            sum += w * ad.x;
            wsum += w;
        }
    }
#ifdef PACK_NORMAL
    o_ao = ao_output_packed(sum / max(wsum, 1e-12), d, c.ba);
#else
    o_ao = ao_output(sum / max(wsum, 1e-12), d);
#endif
}
#endif
