// Shared by the classical AO passes: G-buffer access and view-space reconstruction.
// DEPTH_IMAGE: depth is loaded from u_depth_img (the same R32F texture bound read-only as an
// image) instead of fetched from u_depth — the same values; llvmpipe's imageLoad costs about
// half a texelFetch. Included first in a fragment stage, so its #extension comes first.
#ifdef DEPTH_IMAGE
#extension GL_ARB_shader_image_load_store : require
#endif
// Textures are in the host's layout: u_flip_y = 1 when row 0 is the bottom (GL convention),
// 0 when row 0 is the top (images loaded from EXR). Depth is linear view depth, 0 = none.
// Projection: perspective (u_ortho_half_height = 0; u_tan_half_fov) or orthographic
// (u_ortho_half_height = half the view's height in world units; u_tan_half_fov unused).

uniform sampler2D u_depth;
uniform sampler2D u_normal;
uniform ivec2 u_size;
uniform float u_tan_half_fov;   // tan(fov_y / 2)
uniform float u_aspect;         // width / height
uniform int u_flip_y;
uniform float u_radius;         // world-space radius R
uniform float u_ortho_half_height;   // 0: perspective; > 0: orthographic, half its height

const float PI = 3.14159265358979;

#include "geometry.glsl"
#include "ao_packed.glsl"

#ifdef DEPTH_IMAGE
layout(r32f) readonly uniform image2D u_depth_img;
#endif

float depth_at(ivec2 t) {
    t = clamp(t, ivec2(0), u_size - ivec2(1));
#ifdef DEPTH_IMAGE
    float d = imageLoad(u_depth_img, t).r;
#else
    float d = texelFetch(u_depth, t, 0).r;
#endif
    return is_geometry(d) ? d : 0.0;
}

// NDC of texel centre t (y up).
vec2 ndc_of(vec2 t) {
    vec2 n = (t + 0.5) / vec2(u_size) * 2.0 - 1.0;
    return u_flip_y != 0 ? n : vec2(n.x, -n.y);
}

vec2 texel_of_ndc(vec2 n) {
    n = u_flip_y != 0 ? n : vec2(n.x, -n.y);
    return (n + 1.0) * 0.5 * vec2(u_size) - 0.5;
}

vec3 view_pos(vec2 t, float d) {
    vec2 n = ndc_of(t);
    if (u_ortho_half_height > 0.0)
        return vec3(n.x * u_ortho_half_height * u_aspect, n.y * u_ortho_half_height, -d);
    return vec3(n.x * u_tan_half_fov * u_aspect * d, n.y * u_tan_half_fov * d, -d);
}

// Texel position of a view-space point.
vec2 project(vec3 p) {
    if (u_ortho_half_height > 0.0)
        return texel_of_ndc(p.xy / vec2(u_ortho_half_height * u_aspect, u_ortho_half_height));
    float d = -p.z;
    vec2 n = vec2(p.x / (u_tan_half_fov * u_aspect * d), p.y / (u_tan_half_fov * d));
    return texel_of_ndc(n);
}

// Unit direction of the primary ray through view-space point p (from the eye plane under an
// orthographic projection).
vec3 view_ray(vec3 p) {
    return u_ortho_half_height > 0.0 ? vec3(0.0, 0.0, -1.0) : normalize(p);
}

vec3 normal_at(ivec2 t, vec3 p) {
    vec3 n = texelFetch(u_normal, t, 0).xyz;
    float l = dot(n, n);
    if (l > 1e-24 && !isinf(l)) {
        n *= inversesqrt(l);
    } else {
        // No usable normal: reconstruct from depth derivatives of the neighbours.
        vec3 px = view_pos(vec2(t + ivec2(1, 0)), depth_at(t + ivec2(1, 0))) - p;
        vec3 py = view_pos(vec2(t + ivec2(0, 1)), depth_at(t + ivec2(0, 1))) - p;
        n = normal_of_edges(px, py);
        if (n == vec3(0.0)) return vec3(0.0, 0.0, 1.0);
    }
    return dot(n, u_ortho_half_height > 0.0 ? vec3(0.0, 0.0, -1.0) : p) > 0.0 ? -n : n;
}

// Image coordinates (row 0 at the top) of texel t, and screen directions given in image
// coordinates as texel directions: sampling patterns are defined in image space so the
// result does not depend on the host's row order.
vec2 image_coord(ivec2 t) {
    return u_flip_y != 0 ? vec2(float(t.x), float(u_size.y - 1 - t.y)) : vec2(t);
}

vec2 texel_dir(vec2 d) {
    return u_flip_y != 0 ? vec2(d.x, -d.y) : d;
}

// The shading point of this fragment: false on background (then AO = 1).
bool surface_at(ivec2 t, out float d, out vec3 p, out vec3 n) {
    d = depth_at(t);
    if (d == 0.0) return false;
    p = view_pos(vec2(t), d);
    n = normal_at(t, p);
    return true;
}

// Interleaved gradient noise (Jimenez 2014) of texel t: a per-pixel rotation in [0, 1).
float ign(ivec2 t) {
    vec2 c = image_coord(t) + 0.5;
    return fract(52.9829189 * fract(dot(c, vec2(0.06711056, 0.00583715))));
}

// Screen-space length (texels) of a world-space length at depth d.
float texels_per_unit(float d) {
    if (u_ortho_half_height > 0.0) return float(u_size.y) / (2.0 * u_ortho_half_height);
    return float(u_size.y) / (2.0 * u_tan_half_fov * d);
}

// The horizon passes' (GTAO, VBAO) set-up of one shading point: its march step (texels, at
// least 1, `steps` steps over R) and two noise values (slice rotation, step offset).
void march_setup(ivec2 t, float d, int steps, out float step_px, out float jitter,
                 out float jitter2) {
    float rad_px = u_radius * texels_per_unit(d);
    step_px = max(rad_px / float(steps), 1.0);
    jitter = ign(t);
    jitter2 = fract(jitter * 7.31 + 0.5);
}

// The slice at angle phi of the horizon passes: its screen direction (texels), and in the slice
// plane — spanned by v and dir's view-space direction — the projected normal's length and its
// angle gamma from v, positive towards +dir (the normal's hemisphere is gamma ± pi/2). False
// when the normal is perpendicular to the slice.
bool slice_frame(float phi, ivec2 t, float d, vec3 p, vec3 n, vec3 v, out vec2 dir,
                 out float np_len, out float gamma) {
    dir = texel_dir(vec2(cos(phi), sin(phi)));
    vec3 dv = normalize(view_pos(vec2(t) + dir, d) - p);
    vec3 axis = normalize(cross(dv, v));
    vec3 ortho = cross(v, axis);          // in-slice direction, ⟂ v, towards +dir
    vec3 np = n - axis * dot(n, axis);
    np_len = length(np);
    if (np_len < 1e-6) return false;
    float cos_n = clamp(dot(np, v) / np_len, -1.0, 1.0);
    gamma = sign(dot(np, ortho)) * acos(cos_n);
    return true;
}

#ifdef STEP_POWER
// f^STEP_POWER. For a power in halves (STEP_POWER_HALVES = 2 × it, up to 8) products and one
// sqrt, which the compiler unrolls: pow costs two transcendentals a tap on a CPU rasteriser
// (~8 % of a VBAO-low pass on llvmpipe), the product one multiply
float spread_taps(float f) {
#ifdef STEP_POWER_HALVES
    float r = STEP_POWER_HALVES % 2 == 1 ? sqrt(f) : 1.0;
    for (int i = 0; i < STEP_POWER_HALVES / 2; ++i) r *= f;
    return r;
#else
    return pow(f, float(STEP_POWER));
#endif
}
#endif

// Texel si of march step s (1 … STEPS) from t along sgn·dir, and st, the point on the slice's
// line it was rounded from: false once it leaves the image.
bool march_texel(ivec2 t, vec2 dir, float sgn, int s, float jitter2, float step_px,
                 out ivec2 si, out vec2 st) {
#ifdef STEP_POWER
    // taps at ((s - 1 + jitter) / STEPS)^STEP_POWER of the way from 1 texel out to the radius:
    // denser near the centre, where creases a texel or two wide are (XeGTAO's distribution)
    float f = (float(s) - 1.0 + jitter2) / float(STEPS);
    st = vec2(t) + sgn * dir * mix(1.0, float(STEPS) * step_px, spread_taps(f));
#else
    st = vec2(t) + sgn * dir * (float(s) - 1.0 + jitter2) * step_px;
#endif
    si = ivec2(floor(st + 0.5));
    return !(any(lessThan(si, ivec2(0))) || any(greaterThanEqual(si, u_size)));
}

// The view-space point q of march texel si (rounded from st), for the shading texel t and its
// normal n: false where it gives no tap (si is t itself, or there is no geometry there).
// TAP_PLANE: q is moved from si's centre back onto the slice's line at st, along the plane
// through it parallel to the shading point's (the ray through st meets that plane there). A
// tap left at the texel centre lies off the slice, up to half a texel to either side, and the
// horizon is the largest angle over the taps, so on a plane such taps raise false horizons:
// GTAO and VBAO then read an open plane 2-5 % occluded at grazing views, and more with taps
// spread towards the centre; with this it reads 1. (Not moved where the ray is parallel to
// that plane or meets it behind the camera.)
bool march_point(ivec2 t, ivec2 si, vec2 st, vec3 n, out vec3 q) {
    float ds = depth_at(si);
    q = view_pos(vec2(si), ds);
    if (si == t || ds == 0.0) return false;
#ifdef TAP_PLANE
    vec3 o = view_pos(st, 0.0);             // the ray through st: o + w·depth
    vec3 w = view_pos(st, 1.0) - o;
    float den = dot(n, w);
    if (abs(den) > 1e-6) {
        float dd = dot(n, q - o) / den;
        if (dd > 0.0) q = o + w * dd;
    }
#endif
    return true;
}
