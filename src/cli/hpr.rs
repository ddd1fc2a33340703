//! `tosc hpr CLOUD --camera X,Y,Z [--gamma G | --radius R]` and `tosc viewpoint CLOUD`:
//! Hidden Point Removal and the paper's viewpoint search (stage 1).

use std::path::PathBuf;

use clap::Args;
use serde::Serialize;

use super::GlobalArgs;
use super::common::{RecordArgs, emit, finish_recording, load_points, parse_vec3};
use crate::cloud::io;
use crate::geom::camera::Intrinsics;
use crate::geom::hpr::{DEFAULT_GAMMA, HprRadius, hpr};
use crate::geom::viewpoint::{
    DEFAULT_DIRECTIONS, DEFAULT_SMOOTHING_PASSES, DEFAULT_VIEWPOINT_GAMMA, ViewpointParams,
    best_viewpoint,
};
use crate::record::paths;
use crate::render::color::{ColorBy, MASK_SELECTED};

/// The flipping radius, as on the command line.
#[derive(Debug, Args)]
#[group(multiple = false)]
pub struct RadiusArgs {
    /// Katz's γ: R = max‖p − C‖ · 10^γ (default 1.5 for `hpr`, 1.0 for `viewpoint`: see
    /// the library docs of `DEFAULT_GAMMA` and `DEFAULT_VIEWPOINT_GAMMA` for why).
    #[arg(long)]
    pub gamma: Option<f32>,
    /// The flipping radius R in metres, directly (`Open3D`'s `radius`).
    #[arg(long)]
    pub radius: Option<f32>,
}

impl RadiusArgs {
    /// The radius asked for, or γ = `default_gamma`.
    fn get(&self, default_gamma: f32) -> HprRadius {
        match (self.gamma, self.radius) {
            (_, Some(r)) => HprRadius::Radius(r),
            (Some(g), None) => HprRadius::Gamma(g),
            (None, None) => HprRadius::Gamma(default_gamma),
        }
    }
}

/// Arguments of `tosc hpr`.
#[derive(Debug, Args)]
pub struct HprArgs {
    /// Cloud (or mesh, surface-sampled).
    pub cloud: PathBuf,
    /// Camera centre X,Y,Z (metres, the cloud's frame).
    #[arg(long, value_parser = parse_vec3, allow_hyphen_values = true)]
    pub camera: [f32; 3],
    /// Flipping radius.
    #[command(flatten)]
    pub radius: RadiusArgs,
    /// Write the visible points (with their attributes) here.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// Points sampled from a mesh given as CLOUD.
    #[arg(long, default_value_t = 16384)]
    pub mesh_samples: usize,
}

#[derive(Serialize)]
struct HprOut {
    visible: Vec<usize>,
    count: usize,
    total: usize,
}

pub(super) fn run_hpr(g: &GlobalArgs, a: &HprArgs) -> anyhow::Result<()> {
    let cloud = load_points(g, &a.cloud, a.mesh_samples)?;
    let visible = hpr(&cloud.positions, a.camera, a.radius.get(DEFAULT_GAMMA))?;
    if let Some(out) = &a.output {
        io::write_cloud(out, &cloud.select(&visible))?;
    }
    let out = HprOut {
        count: visible.len(),
        total: cloud.len(),
        visible,
    };
    emit(g, &out, || {
        format!(
            "{} of {} points visible from {:?} ({:.1} %)",
            out.count,
            out.total,
            a.camera,
            100.0 * out.count as f64 / out.total.max(1) as f64
        )
    })
}

/// Arguments of `tosc viewpoint`.
#[derive(Debug, Args)]
pub struct ViewpointArgs {
    /// Cloud (or mesh, surface-sampled).
    pub cloud: PathBuf,
    /// Candidate directions M on the Fibonacci sphere.
    #[arg(long, default_value_t = DEFAULT_DIRECTIONS)]
    pub directions: usize,
    /// Camera distance from the centroid, metres (default: fit the 400×300, f = 250 camera).
    #[arg(long)]
    pub distance: Option<f32>,
    /// Flipping radius.
    #[command(flatten)]
    pub radius: RadiusArgs,
    /// γ of the radius that first picks the side the surface faces (`none`: search the
    /// whole sphere with the direction radius alone, the paper's plain rule).
    #[arg(long, default_value = "0.5")]
    pub side_gamma: String,
    /// Smoothing passes (points projected onto their local planes) before the search.
    #[arg(long, default_value_t = DEFAULT_SMOOTHING_PASSES)]
    pub smoothing: usize,
    /// Include the visibility of every direction in the output.
    #[arg(long)]
    pub scores: bool,
    /// Points sampled from a mesh given as CLOUD.
    #[arg(long, default_value_t = 16384)]
    pub mesh_samples: usize,
    /// Rerun recording.
    #[command(flatten)]
    pub record: RecordArgs,
}

#[derive(Serialize)]
struct ViewpointOut {
    camera: [f32; 3],
    target: [f32; 3],
    direction: [f32; 3],
    distance: f32,
    visible: usize,
    total: usize,
    #[serde(skip_serializing_if = "Option::is_none")]
    scores: Option<Vec<([f32; 3], usize)>>,
}

pub(super) fn run_viewpoint(g: &GlobalArgs, a: &ViewpointArgs) -> anyhow::Result<()> {
    let cloud = load_points(g, &a.cloud, a.mesh_samples)?;
    let params = ViewpointParams {
        directions: a.directions,
        distance: a.distance,
        intrinsics: Intrinsics::default(),
        hpr: a.radius.get(DEFAULT_VIEWPOINT_GAMMA),
        side_hpr: match a.side_gamma.as_str() {
            "none" => None,
            g => Some(HprRadius::Gamma(g.parse().map_err(|_| {
                anyhow::anyhow!("--side-gamma: expected a number or `none`, got {g:?}")
            })?)),
        },
        smoothing_passes: a.smoothing,
    };
    let vp = best_viewpoint(&cloud.positions, &params)?;
    let rec = a.record.recorder()?;
    rec.set_stage(0, "input")?;
    rec.log_cloud(paths::INPUT, &cloud, &ColorBy::Rgb)?;
    rec.set_stage(1, "viewpoint")?;
    rec.log_camera(paths::VIEWPOINT, &vp.camera(params.intrinsics))?;
    let visible: Vec<[f32; 3]> = vp.visible.iter().map(|&i| cloud.positions[i]).collect();
    rec.log_positions(paths::INPUT_VISIBLE, &visible, MASK_SELECTED, None)?;
    finish_recording(rec)?;
    let out = ViewpointOut {
        camera: vp.camera_pos,
        target: vp.target,
        direction: vp.direction,
        distance: vp.distance,
        visible: vp.visible.len(),
        total: cloud.len(),
        scores: a.scores.then(|| vp.scores.clone()),
    };
    emit(g, &out, || {
        format!(
            "camera [{:.4}, {:.4}, {:.4}] (direction [{:.3}, {:.3}, {:.3}], {:.3} m from the centroid): \
             {} of {} points visible, best of {} directions",
            out.camera[0],
            out.camera[1],
            out.camera[2],
            out.direction[0],
            out.direction[1],
            out.direction[2],
            out.distance,
            out.visible,
            out.total,
            a.directions
        )
    })
}
