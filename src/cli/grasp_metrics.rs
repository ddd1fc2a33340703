//! `tosc grasp-metrics --object MESH --grasps FILE [--hand shadow|mano:FILE] [--no-physics]`:
//! penetration depth and volume, contact, diversity and the simulated tests of given grasps.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, ValueEnum};
use serde::Serialize;

use super::GlobalArgs;
use super::common::{emit, load, progress};
use crate::cloud::io::Geometry;
use crate::grasp::{
    DepthMode, Diversity, GraspMetrics, MetricParams, ObjectShape, PhysicsObject, PhysicsParams,
    Summary, diversity, evaluate_with_physics, summarise,
};
use crate::hand::{GraspFile, load_hand};

/// Depth measure, as on the command line.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum DepthArg {
    /// Distance to the object surface.
    Surface,
    /// Distance to the nearest object vertex (the reference's variant).
    NearestVertex,
}

/// Arguments of `tosc grasp-metrics`.
#[derive(Debug, Args)]
pub struct GraspMetricsArgs {
    /// The object: a closed mesh (ground truth), or a cloud (oriented points; see docs/hands.md).
    #[arg(long)]
    pub object: PathBuf,
    /// Grasp vectors: JSON (`[[…]]` or `{"grasps": [[…]], "normalised": bool}`) or NPY/NPZ (K×D).
    #[arg(long)]
    pub grasps: PathBuf,
    /// `shadow` (bundled) or `mano:FILE.npz`.
    #[arg(long, default_value = "shadow")]
    pub hand: String,
    /// The vectors are normalised to [-1, 1] (else physical units).
    #[arg(long)]
    pub normalised: bool,
    /// Contact threshold, metres.
    #[arg(long, default_value_t = 0.005)]
    pub contact_threshold: f32,
    /// Penetration-volume lattice pitch, metres (5 mm as in the reference; finer is closer).
    #[arg(long, default_value_t = 0.005)]
    pub voxel: f32,
    /// Penetration-depth measure.
    #[arg(long, value_enum, default_value_t = DepthArg::Surface)]
    pub depth: DepthArg,
    /// Skip the simulated displacement and six-direction tests.
    #[arg(long)]
    pub no_physics: bool,
}

#[derive(Serialize)]
struct Report {
    object: PathBuf,
    hand: String,
    object_kind: &'static str,
    object_volume_cm3: f32,
    convex_parts: Option<usize>,
    params: MetricParams,
    physics: Option<PhysicsParams>,
    summary: Summary,
    diversity: Diversity,
    grasps: Vec<GraspMetrics>,
}

pub(super) fn run(g: &GlobalArgs, a: &GraspMetricsArgs) -> anyhow::Result<()> {
    let hand = load_hand(&a.hand)?;
    let object = match load(g, &a.object)? {
        Geometry::Mesh(m) => ObjectShape::from_mesh(&m),
        Geometry::Cloud(c) => ObjectShape::from_cloud(&c),
    }
    .with_context(|| format!("object {}", a.object.display()))?;
    let grasps = GraspFile::read(&a.grasps)?
        .physical(hand.as_ref(), a.normalised)
        .with_context(|| format!("grasps {}", a.grasps.display()))?;
    let params = MetricParams {
        contact_threshold: a.contact_threshold,
        voxel_pitch: a.voxel,
        depth_mode: match a.depth {
            DepthArg::Surface => DepthMode::Surface,
            DepthArg::NearestVertex => DepthMode::NearestVertex,
        },
    };
    let physics_params = PhysicsParams::default();
    let physics = if a.no_physics {
        None
    } else {
        Some(PhysicsObject::from_object(&object)?)
    };
    let bar = progress(g, grasps.len() as u64, "grasps");
    let mut metrics = Vec::with_capacity(grasps.len());
    for (k, x) in grasps.iter().enumerate() {
        let m = evaluate_with_physics(
            &object,
            physics.as_ref().map(|p| (p, &physics_params)),
            hand.as_ref(),
            x,
            &params,
        )
        .with_context(|| format!("grasp {k}"))?;
        metrics.push(m);
        bar.inc(1);
    }
    bar.finish_and_clear();
    let report = Report {
        object: a.object.clone(),
        hand: hand.name().to_owned(),
        object_kind: if object.is_mesh() { "mesh" } else { "cloud" },
        object_volume_cm3: object.volume() * 1e6,
        convex_parts: physics.as_ref().map(|p| p.parts),
        params,
        physics: physics.as_ref().map(|_| physics_params),
        summary: summarise(&metrics),
        diversity: diversity(hand.as_ref(), &grasps)?,
        grasps: metrics,
    };
    emit(g, &report, || text(&report))
}

fn text(r: &Report) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{} grasps ({} hand) on {} ({}, {:.2} cm³)",
        r.summary.grasps,
        r.hand,
        r.object.display(),
        r.object_kind,
        r.object_volume_cm3
    );
    let _ = writeln!(
        s,
        "  #  depth cm  volume cm³  contact  displacement cm  six-dir"
    );
    for (k, m) in r.grasps.iter().enumerate() {
        let _ = writeln!(
            s,
            "{k:>3}  {:>8.3}  {:>10.3}  {:>7}  {:>15}  {}",
            m.penetration_depth_cm,
            m.penetration_volume_cm3,
            if m.contact { "yes" } else { "no" },
            m.displacement_cm.map_or("-".into(), |d| format!("{d:.3}")),
            m.six_direction
                .as_ref()
                .map_or("-", |d| if d.success { "pass" } else { "fail" }),
        );
    }
    super::grasp_metrics::summary_text(&mut s, &r.summary, &r.diversity);
    s
}

/// The summary and diversity lines under a grasp table (`tosc grasp-metrics`, `tosc grasp`).
pub(super) fn summary_text(s: &mut String, sm: &Summary, d: &Diversity) {
    use std::fmt::Write as _;
    let _ = write!(
        s,
        "mean depth {:.3} cm, mean volume {:.3} cm³, contact ratio {:.1} %",
        sm.mean_penetration_depth_cm, sm.mean_penetration_volume_cm3, sm.contact_ratio_percent
    );
    if let (Some(m), Some(sd)) = (sm.mean_displacement_cm, sm.std_displacement_cm) {
        let _ = write!(s, ", displacement {m:.3} ± {sd:.3} cm");
    }
    if let Some(p) = sm.six_direction_success_percent {
        let _ = write!(s, ", six-direction success {p:.1} %");
    }
    let _ = write!(
        s,
        "\ndiversity: joint std {:.3} (normalised), translation std {:.2} cm, mean rotation angle {:.1}°",
        d.joint_std, d.translation_std_cm, d.rotation_mean_angle_deg
    );
}
