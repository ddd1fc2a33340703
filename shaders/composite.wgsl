// Composites the scene target into the caller's render pass (an egui viewport or the
// offscreen PNG target) with optional eye-dome lighting (Boucheny 2009, as in
// CloudCompare and Potree): each pixel darkens by how much its neighbours at `radius`
// pixels stand in front of it, in log depth, so dense point clouds read as surfaces and
// parts in front of others get dark edges. Needs only depth: no normals.

struct Composite {
    // width, height, 1 / width, 1 / height of the scene target
    size: vec4<f32>,
    // strength (0 = off), radius (px), largest log2-depth step counted, 0
    edl: vec4<f32>,
    // x: 1 when the target format encodes sRGB itself (write linear), else 0
    flags: vec4<f32>,
};

@group(0) @binding(0) var<uniform> comp: Composite;
@group(0) @binding(1) var scene_color: texture_2d<f32>;
// Bound as an unfilterable float texture rather than `texture_depth_2d`: GLSL (the GL
// backend) has no texelFetch on depth samplers; WebGPU allows depth formats both ways.
@group(0) @binding(2) var scene_depth: texture_2d<f32>;

struct FullOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) uv: vec2<f32>,
};

@vertex
fn vs_full(@builtin(vertex_index) i: u32) -> FullOut {
    // One triangle covering the viewport: (-1,-1), (3,-1), (-1,3).
    let x = f32(i & 1u) * 4.0 - 1.0;
    let y = f32(i >> 1u) * 4.0 - 1.0;
    var out: FullOut;
    out.clip = vec4<f32>(x, y, 0.0, 1.0);
    out.uv = vec2<f32>(0.5 * x + 0.5, 0.5 - 0.5 * y);
    return out;
}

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

// log2 of the reverse-Z depth value: log2(near) - log2(z), so larger is nearer. The
// background (depth 0, infinitely far) gets a very small value.
fn log_depth(p: vec2<i32>) -> f32 {
    let lim = vec2<i32>(comp.size.xy) - vec2<i32>(1);
    let d = textureLoad(scene_depth, clamp(p, vec2<i32>(0), lim), 0).x;
    if d <= 0.0 {
        return -1.0e4;
    }
    return log2(d);
}

@fragment
fn fs_composite(in: FullOut) -> @location(0) vec4<f32> {
    let lim = vec2<i32>(comp.size.xy) - vec2<i32>(1);
    let p = clamp(vec2<i32>(floor(in.uv * comp.size.xy)), vec2<i32>(0), lim);
    let c = textureLoad(scene_color, p, 0);
    var rgb = c.rgb;
    let srgb_target = comp.flags.x > 0.5;
    // The background stays as it is: darkening it next to points would fill every gap
    // between splats with dark speckle.
    if comp.edl.x > 0.0 && textureLoad(scene_depth, p, 0).x > 0.0 {
        let r = comp.edl.y;
        let here = log_depth(p);
        let offsets = array<vec2<f32>, 8>(
            vec2<f32>(1.0, 0.0), vec2<f32>(-1.0, 0.0), vec2<f32>(0.0, 1.0), vec2<f32>(0.0, -1.0),
            vec2<f32>(0.7071, 0.7071), vec2<f32>(-0.7071, 0.7071),
            vec2<f32>(0.7071, -0.7071), vec2<f32>(-0.7071, -0.7071),
        );
        var response = 0.0;
        for (var k = 0; k < 8; k++) {
            let q = p + vec2<i32>(round(offsets[k] * r));
            // A neighbour nearer than this pixel darkens it (the background is infinitely
            // far and never does); capped so one large step does not go black.
            response += clamp(log_depth(q) - here, 0.0, comp.edl.z);
        }
        let shade = exp(-comp.edl.x * response / 8.0);
        rgb = linear_to_srgb(srgb_to_linear(rgb) * shade);
    }
    if srgb_target {
        rgb = srgb_to_linear(rgb);
    }
    return vec4<f32>(rgb, 1.0);
}
