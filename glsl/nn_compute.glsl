#version 430
// One generated network pass as a compute shader: one invocation per output pixel or per
// 2×2 or 4×4 pixel block (pack.json's block), in 8×8 work groups. The generator supplies the
// declarations (textures, sizes, weights, outputs) and the body, bounds checks included. Only
// the shared-memory tile variant (codegen tile=True) uses barrier(): its body checks bounds
// after it.
layout(local_size_x = 8, local_size_y = 8) in;
#include "nn_common.glsl"
//@generated declarations
void main() {
    ivec2 p = ivec2(gl_GlobalInvocationID.xy);
//@generated body
}
