#version 330 core
// G-buffer pass: linear view-space depth and camera-facing view-space unit normals.
// Attachment 0 (R32F): depth = -z_view, 0 where nothing was drawn (cleared).
// Attachment 1 (RGBA32F): xyz = normal, w = 1 where geometry.

#if defined VERTEX_SHADER
uniform mat4 u_model_view;   // scene-local world -> view
uniform mat4 u_projection;
in vec3 in_position;
in vec3 in_normal;           // authored normal or face normal, scene-local world space
out vec3 v_position;         // view space
out vec3 v_normal;           // view space (not normalised)

void main() {
    vec4 p = u_model_view * vec4(in_position, 1.0);
    v_position = p.xyz;
    // Rigid view transform: the normal matrix is the rotation part itself.
    v_normal = mat3(u_model_view) * in_normal;
    gl_Position = u_projection * p;
}

#elif defined FRAGMENT_SHADER
in vec3 v_position;
in vec3 v_normal;
layout(location = 0) out float out_depth;
layout(location = 1) out vec4 out_normal;

void main() {
    vec3 n = v_normal;
    float len2 = dot(n, n);
    if (!(len2 > 1e-30) || isinf(len2)) {
        // Degenerate authored normal: fall back to the face normal of the rasterised plane.
        n = cross(dFdx(v_position), dFdy(v_position));
        len2 = dot(n, n);
    }
    n = len2 > 0.0 ? n * inversesqrt(len2) : vec3(0.0, 0.0, 1.0);
    // Face the camera (the eye is at the origin of view space).
    if (dot(n, v_position) > 0.0) n = -n;
    out_depth = -v_position.z;
    out_normal = vec4(n, 1.0);
}
#endif
