#version 140
// One generated network pass as a full-screen fragment pass (GL 3.1 feature set): weights
// as literals (or a UBO), inputs by texelFetch or one bilinear texture() read for pooling and
// ×2 upsampling, one MRT output per channel group.
#if defined VERTEX_SHADER
void main() {
    // full-screen triangle from gl_VertexID
    vec2 c = vec2(float((gl_VertexID << 1) & 2), float(gl_VertexID & 2));
    gl_Position = vec4(c * 2.0 - 1.0, 0.0, 1.0);
}
#elif defined FRAGMENT_SHADER
#include "nn_common.glsl"
//@generated declarations
void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
//@generated body
}
#endif
