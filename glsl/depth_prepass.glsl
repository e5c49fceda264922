#version 330
// Optional pre-pass: hardware depth -> linear view depth, and/or normals from depth.
// LINEARIZE: u_depth holds window-space depth in [0, 1] (REVERSED_Z: 1 = near);
// RECONSTRUCT_NORMALS: writes view-space normals from depth (central differences picking the
// smaller-difference side, so silhouettes do not smear);
// WORLD_NORMALS: u_normal holds world-space normals, rotated into view space by u_view_rot.
#if defined VERTEX_SHADER
#include "fullscreen.glsl"
#elif defined FRAGMENT_SHADER
uniform sampler2D u_depth;
uniform ivec2 u_size;
uniform float u_near;
uniform float u_far;
uniform float u_tan_half_fov;
uniform float u_ortho_half_height;   // 0: perspective; > 0: orthographic, half its height
uniform float u_aspect;
uniform int u_flip_y;
#ifdef WORLD_NORMALS
uniform sampler2D u_normal;
uniform mat3 u_view_rot;
#endif
layout(location = 0) out vec4 o_depth;
layout(location = 1) out vec4 o_normal;
#include "geometry.glsl"

float linear_depth(ivec2 t) {
    t = clamp(t, ivec2(0), u_size - ivec2(1));
    float z = texelFetch(u_depth, t, 0).r;
#ifdef LINEARIZE
#ifdef REVERSED_Z
    z = 1.0 - z;
#endif
    if (!(z < 1.0) || !(z >= 0.0)) return 0.0;   // cleared far plane = no geometry
    if (u_ortho_half_height > 0.0) return u_near + z * (u_far - u_near);   // linear in z
    float ndc = z * 2.0 - 1.0;
    return 2.0 * u_near * u_far / (u_far + u_near - ndc * (u_far - u_near));
#else
    return is_geometry(z) ? z : 0.0;
#endif
}

vec3 view_pos(ivec2 t, float d) {
    vec2 n = (vec2(t) + 0.5) / vec2(u_size) * 2.0 - 1.0;
    if (u_flip_y == 0) n.y = -n.y;
    if (u_ortho_half_height > 0.0)
        return vec3(n.x * u_ortho_half_height * u_aspect, n.y * u_ortho_half_height, -d);
    return vec3(n.x * u_tan_half_fov * u_aspect * d, n.y * u_tan_half_fov * d, -d);
}

void main() {
    ivec2 t = ivec2(gl_FragCoord.xy);
    float d = linear_depth(t);
    o_depth = vec4(d, 0.0, 0.0, 1.0);
    vec3 n = vec3(0.0);
#ifdef RECONSTRUCT_NORMALS
    if (d > 0.0) {
        vec3 p = view_pos(t, d);
        vec3 best[2];
        for (int axis = 0; axis < 2; ++axis) {
            ivec2 e = axis == 0 ? ivec2(1, 0) : ivec2(0, 1);
            float da = linear_depth(t + e), db = linear_depth(t - e);
            vec3 pa = view_pos(t + e, da) - p, pb = p - view_pos(t - e, db);
            bool use_a = da > 0.0 && (db == 0.0 || abs(da - d) <= abs(db - d));
            best[axis] = use_a ? pa : pb;
        }
        n = normal_of_edges(best[0], best[1]);
        if (dot(n, u_ortho_half_height > 0.0 ? vec3(0.0, 0.0, -1.0) : p) > 0.0) n = -n;
    }
#endif
#ifdef WORLD_NORMALS
    vec3 nw = texelFetch(u_normal, t, 0).xyz;
    n = dot(nw, nw) > 0.0 ? normalize(u_view_rot * nw) : vec3(0.0);
#endif
    o_normal = vec4(n, 1.0);
}
#endif
