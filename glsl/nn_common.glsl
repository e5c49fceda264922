// Fetch helpers shared by the generated network passes (compute and fragment paths).
// Tensors are lists of RGBA textures, one per group of 4 channels; texel (x, y) = pixel
// (column x, row y) of the padded tensor at its level. A fetch outside the consumer's input
// size returns 0 (the conv's zero padding).
// Requires: DEPTH_CLAMP, DEPTH_SCALE (input normalisation; DEPTH_LOG: log2 of d/R, clamped to
// [1/DEPTH_CLAMP, DEPTH_CLAMP]) when HAS_INPUT is defined;
// HAS_PRIOR (a model with a classical AO prior) needs HAS_INPUT.

// fp16 storage: values beyond half's range saturate at ±65504 instead of turning into Inf
// (and Inf − Inf into NaN in the next layer); the numpy reference does the same.
vec4 fp16_saturate(vec4 v) {
    return clamp(v, vec4(-65504.0), vec4(65504.0));
}

bool outside(ivec2 q, ivec2 size) {
    return any(lessThan(q, ivec2(0))) || any(greaterThanEqual(q, size));
}

vec4 fetch_direct(sampler2D t, ivec2 q, ivec2 size) {
    if (outside(q, size)) return vec4(0.0);
    return texelFetch(t, q, 0);
}

// Pooling and upsampling use the texture unit's bilinear filter: intermediate tensors are
// sampled with LINEAR filtering and CLAMP_TO_EDGE wrapping (texelFetch ignores both). At the
// centre of a consumer pixel q, uv = (q + 0.5) / size is
//  * for a 2× finer tensor, the middle of its 2×2 block: the filter averages the four texels
//    with weights 1/4 — exactly 2×2 average pooling;
//  * for a 2× coarser tensor, texel coordinate (q + 0.5) / 2 − 0.5: the filter's weights are
//    PyTorch's bilinear ×2 (align_corners=False) ones, 1/4 and 3/4, and edge clamping is its
//    border rule.
// Both weights are exact in the 8-bit sub-texel precision GPUs filter with.
vec4 sample_at(sampler2D t, ivec2 q, ivec2 size) {
    return texture(t, (vec2(q) + 0.5) / vec2(size));
}

// 2x2 average pooling of a finer tensor `t`, or bilinear x2 upsampling of a coarser one, read
// at the consumer's position q (size: the consumer's input size).
vec4 fetch_filtered(sampler2D t, ivec2 q, ivec2 size) {
    if (outside(q, size)) return vec4(0.0);
    return sample_at(t, q, size);
}

// Taps and weights of bilinear x2 upsampling from a coarse tensor of size `src` at fine
// position q; PyTorch's align_corners=False: s = max((q + 0.5) / 2 - 0.5, 0), edge-clamped.
void up_taps(ivec2 q, ivec2 src, out ivec2 i0, out ivec2 i1, out vec2 l0, out vec2 l1) {
    vec2 s = max((vec2(q) + 0.5) * 0.5 - 0.5, vec2(0.0));
    i0 = ivec2(floor(s));
    i1 = min(i0 + ivec2(1), src - ivec2(1));
    l1 = s - vec2(i0);
    l0 = vec2(1.0) - l1;
}

// Upsampling of a pooled tensor (the U-Net bottleneck), both read here: `t` is the tensor
// before pooling (2× finer than `src`, the pooled size): four filtered pooling samples,
// interpolated here.
// The bilinear blend of up_taps' four cells c00 = (i0.x, i0.y), c10 = (i1.x, i0.y),
// c01 = (i0.x, i1.y), c11 = (i1.x, i1.y).
vec4 up_blend(vec2 l0, vec2 l1, vec4 c00, vec4 c10, vec4 c01, vec4 c11) {
    vec4 a = l0.x * c00 + l1.x * c10;
    vec4 b = l0.x * c01 + l1.x * c11;
    return l0.y * a + l1.y * b;
}

vec4 fetch_up_pool(sampler2D t, ivec2 q, ivec2 size, ivec2 src) {
    if (outside(q, size)) return vec4(0.0);
    ivec2 i0, i1;
    vec2 l0, l1;
    up_taps(q, src, i0, i1, l0, l1);
    return up_blend(l0, l1, sample_at(t, i0, src), sample_at(t, ivec2(i1.x, i0.y), src),
                    sample_at(t, ivec2(i0.x, i1.y), src), sample_at(t, i1, src));
}

// One tap of fetch_up_pool from pooled cells read beforehand (the cells of up_taps(q), in
// up_blend's order): the same sums.
vec4 up_pool_tap(ivec2 q, ivec2 size, ivec2 src, vec4 c00, vec4 c10, vec4 c01, vec4 c11) {
    if (outside(q, size)) return vec4(0.0);
    ivec2 i0, i1;
    vec2 l0, l1;
    up_taps(q, src, i0, i1, l0, l1);
    return up_blend(l0, l1, c00, c10, c01, c11);
}

#ifdef HAS_INPUT
uniform sampler2D u_depth;      // linear view depth, 0 = background
uniform sampler2D u_normal;     // view-space normal in .xyz
uniform ivec2 u_image_size;     // the real (unpadded) image size
uniform float u_radius;         // world-space AO radius R
uniform int u_flip_y;           // 1: host textures have row 0 at the bottom (GL convention)
uniform int u_mirror_x;         // 1: run on the mirror image (x -> W - 1 - x, normals' x negated)
uniform float u_depth_offset;   // added to geometry's depth: 0, or the orthographic footprint
#ifdef HOST_DEPTH_IMAGE
// reads="image" with an R32F depth texture: depth loaded from a read-only image at this
// binding (llvmpipe's imageLoad costs about half a texelFetch), u_depth then unused
layout(r32f, binding = HOST_DEPTH_IMAGE) readonly uniform image2D u_depth_image;
#define HOST_DEPTH(h) imageLoad(u_depth_image, h).r
#else
#define HOST_DEPTH(h) texelFetch(u_depth, h, 0).r
#endif

// The host texel of network position q, and (both flips are their own inverses) the network
// position of host texel q. With u_mirror_x the network sees the view mirrored left to right
// and writes its AO back in the host's layout: the second of two turns (AOSettings.turns).
ivec2 host_texel(ivec2 q) {
    return ivec2(u_mirror_x != 0 ? u_image_size.x - 1 - q.x : q.x,
                 u_flip_y != 0 ? u_image_size.y - 1 - q.y : q.y);
}

#include "geometry.glsl"

bool valid_depth(ivec2 q) {
    float d = HOST_DEPTH(host_texel(q));
    return is_geometry(d);
}

#ifdef DEPTH_LOG
const vec4 INPUT_BACKGROUND = vec4(log2(DEPTH_CLAMP) * DEPTH_SCALE, 0.0, 0.0, 0.0);
#else
const vec4 INPUT_BACKGROUND = vec4(DEPTH_CLAMP * DEPTH_SCALE, 0.0, 0.0, 0.0);
#endif

// The input features of host texel h whose depth d is geometry: normalised depth, unit normal
// (0 where the normal is not finite or has no length).
vec4 input_features(ivec2 h, float d) {
    vec3 n = texelFetch(u_normal, h, 0).xyz;
    if (u_mirror_x != 0) n.x = -n.x;    // a mirrored view's normals point the other way in x
    if (!(finite1(n.x) && finite1(n.y) && finite1(n.z))) n = vec3(0.0);
    float len = sqrt(dot(n, n));
    n = len > 1e-12 ? n / len : vec3(0.0);
#ifdef DEPTH_LOG
    float e = log2(clamp((d + u_depth_offset) / u_radius, 1.0 / DEPTH_CLAMP, DEPTH_CLAMP));
#else
    float e = clamp((d + u_depth_offset) / u_radius, 0.0, DEPTH_CLAMP);
#endif
    return vec4(e * DEPTH_SCALE, n);
}

// Network input features at level-0 position q (padded coordinates).
vec4 fetch_input(ivec2 q, ivec2 size) {
    if (outside(q, size)) return vec4(0.0);
    if (q.x >= u_image_size.x || q.y >= u_image_size.y) return INPUT_BACKGROUND;
    ivec2 h = host_texel(q);
    float d = HOST_DEPTH(h);
    if (!is_geometry(d)) return INPUT_BACKGROUND;
    return input_features(h, d);
}
#endif

#ifdef HAS_PRIOR
uniform sampler2D u_prior;      // the host's classical AO of the model's prior spec (depth's layout)
#ifdef HOST_PRIOR_IMAGE
// as HOST_DEPTH_IMAGE, for an R32F prior
layout(r32f, binding = HOST_PRIOR_IMAGE) readonly uniform image2D u_prior_image;
#define HOST_PRIOR(h) imageLoad(u_prior_image, h).r
#else
#define HOST_PRIOR(h) texelFetch(u_prior, h, 0).r
#endif

const vec4 PRIOR_OPEN = vec4(1.0, 0.0, 0.0, 0.0);

// The prior channel of host texel h over geometry: the classical AO clamped to [0, 1], open
// (1) where it is not finite.
vec4 prior_texel(ivec2 h) {
    float a = HOST_PRIOR(h);
    return finite1(a) ? vec4(clamp(a, 0.0, 1.0), 0.0, 0.0, 0.0) : PRIOR_OPEN;
}

// The prior channel at level-0 position q: prior_texel; 1 on background and in the padding
// beyond the image, 0 outside the consumer's input (as the PyTorch model).
vec4 fetch_prior(ivec2 q, ivec2 size) {
    if (outside(q, size)) return vec4(0.0);
    if (q.x >= u_image_size.x || q.y >= u_image_size.y) return PRIOR_OPEN;
    ivec2 h = host_texel(q);
    if (!is_geometry(HOST_DEPTH(h))) return PRIOR_OPEN;
    return prior_texel(h);
}

// fetch_input(q, size) into x and fetch_prior(q, size) into pr, the same values, with one
// depth read (a compute block's input patch reads both at every texel)
void fetch_input_prior(ivec2 q, ivec2 size, out vec4 x, out vec4 pr) {
    x = vec4(0.0);
    pr = vec4(0.0);
    if (outside(q, size)) return;
    x = INPUT_BACKGROUND;
    pr = PRIOR_OPEN;
    if (q.x >= u_image_size.x || q.y >= u_image_size.y) return;
    ivec2 h = host_texel(q);
    float d = HOST_DEPTH(h);
    if (!is_geometry(d)) return;
    x = input_features(h, d);
    pr = prior_texel(h);
}
#endif
