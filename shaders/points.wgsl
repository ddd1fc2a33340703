// Point splats: one triangle per point around a disc cut out in the fragment shader. Size in
// pixels (offset in clip space) or metres (offset in the camera frame before projection,
// so splats shrink with distance).

// Point data, pulled by index: llvmpipe (and lavapipe) run one pipeline pass per
// instance of an instanced draw, so small instances cost microseconds each; a plain draw
// of 3 vertices per point keeps the vertex shader on full SIMD batches, and one triangle
// (rather than a quad's two) halves the triangle setup that dominates tiny splats.
// Positions are packed x, y, z floats (array<vec3<f32>> would pad to 16 bytes).
@group(2) @binding(0) var<storage, read> point_xyz: array<f32>;
// sRGBA bytes, r in the low byte.
@group(2) @binding(1) var<storage, read> point_rgba: array<u32>;

struct PointOut {
    @builtin(position) clip: vec4<f32>,
    // Disc coordinates in [-1, 1]^2, x right and y down in the image.
    @location(0) disc: vec2<f32>,
    @location(1) @interpolate(flat) color: vec3<f32>,
};

@vertex
fn vs_point(@builtin(vertex_index) vi: u32) -> PointOut {
    // Every `params.w`-th point (the level of detail's stride; 1 draws all).
    let i = (vi / 3u) * max(u32(item.params.w), 1u);
    let k = vi % 3u;
    // The equilateral triangle whose inscribed circle is the unit disc: corners at
    // distance 2 from the centre, (-√3, -1), (√3, -1), (0, 2).
    let disc = vec2<f32>(
        select(select(0.0, 1.7320508, k == 1u), -1.7320508, k == 0u),
        select(-1.0, 2.0, k == 2u),
    );
    let position = vec3<f32>(point_xyz[3u * i], point_xyz[3u * i + 1u], point_xyz[3u * i + 2u]);
    let cam = item.model_view * vec4<f32>(position, 1.0);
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
    out.color = unpack4x8unorm(point_rgba[i]).rgb;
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
