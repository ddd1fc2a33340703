// Triangle meshes, lit from a headlight, both sides; smooth (vertex normals) or flat
// (the face normal from screen-space derivatives of the camera-frame position).

struct MeshIn {
    @location(0) position: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) color: vec4<f32>,
};

struct MeshOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) cam_pos: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) color: vec4<f32>,
};

@vertex
fn vs_mesh(in: MeshIn) -> MeshOut {
    let model_view = item.model_view;
    let cam = model_view * vec4<f32>(in.position, 1.0);
    var out: MeshOut;
    out.clip = frame.proj * cam;
    out.cam_pos = cam.xyz;
    // Model transforms are similarities, so the upper 3x3 maps normals up to scale.
    out.normal = (model_view * vec4<f32>(in.normal, 0.0)).xyz;
    out.color = in.color;
    return out;
}

@fragment
fn fs_mesh(in: MeshOut) -> @location(0) vec4<f32> {
    var n: vec3<f32>;
    if item.params.x > 0.5 {
        n = cross(dpdx(in.cam_pos), dpdy(in.cam_pos));
    } else {
        n = in.normal;
    }
    n = normalize(n);
    let to_eye = normalize(-in.cam_pos);
    // Light both sides: STL and scanned meshes often have inconsistent winding.
    if dot(n, to_eye) < 0.0 {
        n = -n;
    }
    let rgb = shade(n, to_eye, in.color.rgb);
    return vec4<f32>(rgb, in.color.a * item.params.y);
}
