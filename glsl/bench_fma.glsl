#version 430
// The GL implementation's fp32 FMA ceiling (`deepao bench fma`): eight independent vec4 fma
// chains an invocation, ITERATIONS deep, and one store so that nothing is optimised away. No
// other memory traffic: what a kernel of multiply-adds could reach at best on this renderer.
layout(local_size_x = 64) in;
layout(std430, binding = 0) writeonly buffer Out { vec4 o[]; };
uniform float u_m;

void main() {
    uint i = gl_GlobalInvocationID.x;
    vec4 a0 = vec4(float(i)), a1 = a0 + 1.0, a2 = a0 + 2.0, a3 = a0 + 3.0,
         a4 = a0 + 4.0, a5 = a0 + 5.0, a6 = a0 + 6.0, a7 = a0 + 7.0;
    vec4 m = vec4(u_m), c = vec4(0.5);
    for (int k = 0; k < ITERATIONS; ++k) {
        a0 = fma(a0, m, c); a1 = fma(a1, m, c); a2 = fma(a2, m, c); a3 = fma(a3, m, c);
        a4 = fma(a4, m, c); a5 = fma(a5, m, c); a6 = fma(a6, m, c); a7 = fma(a7, m, c);
    }
    o[i] = a0 + a1 + a2 + a3 + a4 + a5 + a6 + a7;
}
