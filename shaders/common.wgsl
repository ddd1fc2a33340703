// Shared by points.wgsl, mesh.wgsl and lines.wgsl (prepended by the renderer).
//
// Frames: world -> camera is OpenCV's (x right, y down, looking along +z); the projection
// is the pinhole's own (src/render/camera.rs), reverse Z with an infinite far plane.
// Colours: vertex colours are sRGB bytes; the scene target stores sRGB-encoded values, so
// unlit colours pass through exactly and lighting decodes, lights, and re-encodes.

struct Frame {
    view: mat4x4<f32>,
    proj: mat4x4<f32>,
    // width, height, 1 / width, 1 / height (pixels)
    viewport: vec4<f32>,
    // unit vector towards the light, camera frame; w: ambient share
    light: vec4<f32>,
    // near plane (m), specular strength, 0, 0
    params: vec4<f32>,
};

struct Item {
    // view · model, computed once per frame on the CPU
    model_view: mat4x4<f32>,
    // points: diameter, size in metres (1) or pixels (0), sphere shading (1), stride (LOD)
    // meshes: flat shading (1) or smooth (0), opacity, 0, 0
    // lines:  width (px), 0, 0, 0
    params: vec4<f32>,
};

@group(0) @binding(0) var<uniform> frame: Frame;
@group(1) @binding(0) var<uniform> item: Item;

fn srgb_to_linear(c: vec3<f32>) -> vec3<f32> {
    let lo = c / 12.92;
    let hi = pow((c + vec3<f32>(0.055)) / 1.055, vec3<f32>(2.4));
    return select(hi, lo, c <= vec3<f32>(0.04045));
}

fn linear_to_srgb(c: vec3<f32>) -> vec3<f32> {
    let x = clamp(c, vec3<f32>(0.0), vec3<f32>(1.0));
    let lo = x * 12.92;
    let hi = 1.055 * pow(x, vec3<f32>(1.0 / 2.4)) - vec3<f32>(0.055);
    return select(hi, lo, x <= vec3<f32>(0.0031308));
}

// Headlight Lambert + Blinn-Phong in linear light. `n` faces the camera; `to_eye` is the
// unit vector from the surface to the eye (camera frame).
fn shade(n: vec3<f32>, to_eye: vec3<f32>, albedo_srgb: vec3<f32>) -> vec3<f32> {
    let albedo = srgb_to_linear(albedo_srgb);
    let l = frame.light.xyz;
    let ambient = frame.light.w;
    let diffuse = max(dot(n, l), 0.0);
    let h = normalize(l + to_eye);
    let spec = frame.params.y * pow(max(dot(n, h), 0.0), 32.0);
    return linear_to_srgb(albedo * (ambient + (1.0 - ambient) * diffuse) + vec3<f32>(spec));
}
