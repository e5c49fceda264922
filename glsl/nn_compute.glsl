#version 430
// One generated network pass as a compute shader: one invocation per output pixel.
// The generator supplies the declarations (textures, sizes, weights, outputs) and the
// straight-line body (NN_DECLARATIONS / NN_BODY sections). No shared memory and no
// barrier() is used, so the bounds check may return early.
layout(local_size_x = 8, local_size_y = 8) in;
#include "nn_common.glsl"
//@generated declarations
void main() {
    ivec2 p = ivec2(gl_GlobalInvocationID.xy);
    if (outside(p, u_out_size)) return;
//@generated body
}
