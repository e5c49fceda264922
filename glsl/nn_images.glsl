// Included by compute passes generated with reads="image" (codegen.READS), after nn_common.glsl:
// fetch_direct from a read-only image (llvmpipe's imageLoad costs about half a texelFetch). A
// macro, as every pass declares its own images (format and binding).
#define LOAD_DIRECT(img, q, size) (outside(q, size) ? vec4(0.0) : imageLoad(img, q))
