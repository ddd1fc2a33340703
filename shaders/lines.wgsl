// Thick lines: one instanced 4-vertex strip per segment, expanded across its screen
// direction by the width in pixels (wgpu's line primitive is 1 px on most backends).
// Segments crossing the near plane are cut there first, so both ends project.

struct LineIn {
    @builtin(vertex_index) corner: u32,
    @location(0) a: vec3<f32>,
    @location(1) b: vec3<f32>,
    @location(2) color: vec4<f32>,
};

struct LineOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) @interpolate(flat) color: vec4<f32>,
};

@vertex
fn vs_line(in: LineIn) -> LineOut {
    var out: LineOut;
    out.color = in.color;
    let mv = item.model_view;
    var ca = mv * vec4<f32>(in.a, 1.0);
    var cb = mv * vec4<f32>(in.b, 1.0);
    let near = frame.params.x;
    if ca.z < near && cb.z < near {
        // Wholly behind the near plane: a point outside the depth range is clipped.
        out.clip = vec4<f32>(0.0, 0.0, -1.0, 1.0);
        return out;
    }
    if ca.z < near {
        ca = mix(ca, cb, (near - ca.z) / (cb.z - ca.z));
    }
    if cb.z < near {
        cb = mix(cb, ca, (near - cb.z) / (ca.z - cb.z));
    }
    let pa = frame.proj * ca;
    let pb = frame.proj * cb;
    let half_vp = 0.5 * frame.viewport.xy;
    let sa = pa.xy / pa.w * half_vp;
    let sb = pb.xy / pb.w * half_vp;
    var dir = sb - sa;
    let len = length(dir);
    if len < 1e-6 {
        dir = vec2<f32>(1.0, 0.0);
    } else {
        dir = dir / len;
    }
    let across = vec2<f32>(-dir.y, dir.x);
    let end = in.corner >> 1u;
    let side = f32(in.corner & 1u) * 2.0 - 1.0;
    let along = f32(end) * 2.0 - 1.0;
    var p = pa;
    if end == 1u {
        p = pb;
    }
    // Half a width sideways, and half a width past each end (square caps, so the
    // corners of frames and grids close).
    let w = 0.5 * item.params.x;
    let offset_px = across * side * w + dir * along * w;
    out.clip = vec4<f32>(p.xy + offset_px / half_vp * p.w, p.zw);
    return out;
}

@fragment
fn fs_line(in: LineOut) -> @location(0) vec4<f32> {
    return in.color;
}
