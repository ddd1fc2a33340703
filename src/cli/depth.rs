//! `tosc depth CLOUD|MESH --camera X,Y,Z [--target X,Y,Z] [--width --height --focal] -o
//! depth.png`: a 16-bit depth PNG in millimetres and its JSON camera sidecar.

use std::path::PathBuf;

use clap::Args;
use serde::Serialize;

use super::GlobalArgs;
use super::common::{RecordArgs, emit, finish_recording, load, parse_vec3};
use crate::cloud::io::Geometry;
use crate::geom::camera::{Camera, Intrinsics};
use crate::geom::depth::io::{sidecar_path, write_depth};
use crate::geom::depth::render_mesh;
use crate::geom::depth::splat::{SplatParams, SplatRadius, render_cloud};
use crate::geom::hpr::{HprRadius, hpr};
use crate::record::paths;
use crate::render::color::{ColorBy, MESH_DEFAULT};

/// Arguments of `tosc depth`.
#[derive(Debug, Args)]
pub struct DepthArgs {
    /// A cloud (splatted) or a mesh (ray cast).
    pub input: PathBuf,
    /// Camera centre X,Y,Z, metres.
    #[arg(long, value_parser = parse_vec3, allow_hyphen_values = true)]
    pub camera: [f32; 3],
    /// Point the camera looks at (default: the centre of the bounding box).
    #[arg(long, value_parser = parse_vec3, allow_hyphen_values = true)]
    pub target: Option<[f32; 3]>,
    /// Image width, pixels.
    #[arg(long, default_value_t = 400)]
    pub width: u32,
    /// Image height, pixels.
    #[arg(long, default_value_t = 300)]
    pub height: u32,
    /// Focal length, pixels (principal point at the centre).
    #[arg(long, default_value_t = 250.0)]
    pub focal: f32,
    /// Splat radius for clouds, pixels (default: from the point spacing).
    #[arg(long)]
    pub splat_px: Option<f32>,
    /// Splat every point of a cloud, not only those HPR finds visible from the camera.
    #[arg(long)]
    pub all_points: bool,
    /// Output PNG (the camera goes beside it as .json).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Rerun recording.
    #[command(flatten)]
    pub record: RecordArgs,
}

#[derive(Serialize)]
struct DepthOut<'a> {
    output: &'a PathBuf,
    sidecar: PathBuf,
    width: u32,
    height: u32,
    valid_pixels: usize,
    camera: Camera,
}

pub(super) fn run(g: &GlobalArgs, a: &DepthArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        a.width > 0 && a.height > 0 && a.width <= 16384 && a.height <= 16384,
        "--width and --height must be between 1 and 16384"
    );
    anyhow::ensure!(
        a.focal.is_finite() && a.focal > 0.0,
        "--focal must be positive"
    );
    let geometry = load(g, &a.input)?;
    let bounds = geometry
        .bounds()
        .ok_or_else(|| anyhow::anyhow!("no point: {}", a.input.display()))?;
    let target = a.target.unwrap_or_else(|| bounds.center());
    let camera = Camera::looking_at(
        Intrinsics::centered(a.width, a.height, a.focal),
        a.camera,
        target,
    );
    let rec = a.record.recorder()?;
    rec.set_stage(0, "input")?;
    let image = match geometry {
        Geometry::Mesh(m) => {
            rec.log_mesh(paths::INPUT, &m, &ColorBy::Solid(MESH_DEFAULT))?;
            render_mesh(&m, &camera)?
        }
        Geometry::Cloud(c) => {
            rec.log_cloud(paths::INPUT, &c, &ColorBy::Rgb)?;
            // Splat only what the camera can see: discs of the far side would otherwise show
            // through the gaps between front discs of a sparse cloud.
            let points = if a.all_points || c.len() < 4 {
                c.positions
            } else {
                let visible = hpr(&c.positions, a.camera, HprRadius::default())?;
                visible.iter().map(|&i| c.positions[i]).collect()
            };
            let radius = a.splat_px.map_or(SplatRadius::Auto, SplatRadius::Pixels);
            render_cloud(&points, &camera, &SplatParams { radius })
        }
    };
    write_depth(&a.output, &image, &camera)?;
    rec.set_stage(2, "depth")?;
    rec.log_camera(paths::VIEWPOINT, &camera)?;
    rec.log_depth(paths::VIEWPOINT_DEPTH, &image)?;
    finish_recording(rec)?;
    let out = DepthOut {
        output: &a.output,
        sidecar: sidecar_path(&a.output),
        width: image.width,
        height: image.height,
        valid_pixels: image.valid_count(),
        camera,
    };
    emit(g, &out, || {
        format!(
            "wrote {} ({}×{}, {} pixels with depth) and {}",
            a.output.display(),
            out.width,
            out.height,
            out.valid_pixels,
            out.sidecar.display()
        )
    })
}
