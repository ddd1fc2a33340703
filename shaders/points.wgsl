// Point splats: one instanced 4-vertex triangle strip per point, a disc cut out in the
// fragment shader. Size in pixels (offset in clip space) or metres (offset in the camera
// frame before projection, so splats shrink with distance).

struct PointIn {
    @builtin(vertex_index) corner: u32,
    @location(0) position: vec3<f32>,
    @location(1) color: vec4<f32>,
};

struct PointOut {
    @builtin(position) clip: vec4<f32>,
    // Disc coordinates in [-1, 1]^2, x right and y down in the image.
    @location(0) disc: vec2<f32>,
    @location(1) @interpolate(flat) color: vec3<f32>,
};

@vertex
fn vs_point(in: PointIn) -> PointOut {
    let disc = vec2<f32>(f32(in.corner & 1u) * 2.0 - 1.0, f32(in.corner >> 1u) * 2.0 - 1.0);
    let cam = frame.view * (item.model * vec4<f32>(in.position, 1.0));
    var clip: vec4<f32>;
    if item.params.y > 0.5 {
        // Camera frame: +y is image down, like `disc`.
        let r = 0.5 * item.params.x;
        clip = frame.proj * vec4<f32>(cam.xy + disc * r, cam.z, 1.0);
    } else {
        clip = frame.proj * cam;
        // NDC spans 2 over the viewport, so a diameter of D px is D / width in NDC per
        // unit of `disc`; NDC y points up, the image's down.
        let ndc = vec2<f32>(disc.x, -disc.y) * item.params.x * frame.viewport.zw;
        clip = vec4<f32>(clip.xy + ndc * clip.w, clip.zw);
    }
    var out: PointOut;
    out.clip = clip;
    out.disc = disc;
    out.color = in.color.rgb;
    return out;
}

@fragment
fn fs_point(in: PointOut) -> @location(0) vec4<f32> {
    let r2 = dot(in.disc, in.disc);
    if r2 > 1.0 {
        discard;
    }
    if item.params.z > 0.5 {
        // A sphere facing the camera (camera -z is towards the eye).
        let n = vec3<f32>(in.disc, -sqrt(1.0 - r2));
        return vec4<f32>(shade(n, vec3<f32>(0.0, 0.0, -1.0), in.color), 1.0);
    }
    return vec4<f32>(in.color, 1.0);
}
