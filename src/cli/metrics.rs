//! `tosc metrics A B [--threshold T]`: completion metrics of a prediction A against a
//! ground truth B in both frames of `docs/evaluation.md`, each labelled: metres as given
//! (the object frame; F-Score at T metres) and the ground truth's unit sphere (F-Score at
//! T of its radius).

use std::path::PathBuf;

use clap::Args;
use serde::Serialize;

use super::GlobalArgs;
use super::common::{emit, load_points};
use crate::geom::metrics::{CompletionMetrics, MetricsParams, Normalize, completion_metrics};

/// Arguments of `tosc metrics`.
#[derive(Debug, Args)]
pub struct MetricsArgs {
    /// Prediction (cloud, or mesh: surface-sampled).
    pub prediction: PathBuf,
    /// Ground truth (cloud, or mesh: surface-sampled).
    pub ground_truth: PathBuf,
    /// F-Score threshold τ: metres in the metre frame, radii in the unit sphere (default
    /// 0.01: 1 cm and 1 %, the paper's).
    #[arg(long)]
    pub threshold: Option<f64>,
    /// Points sampled from a mesh given as A or B.
    #[arg(long, default_value_t = 16384)]
    pub mesh_samples: usize,
}

/// One frame's figures, labelled.
#[derive(Debug, Serialize)]
struct FrameMetrics {
    /// What the numbers mean.
    frame: &'static str,
    /// The F-Score threshold in the frame's units.
    fscore_threshold: f64,
    #[serde(flatten)]
    metrics: CompletionMetrics,
}

/// Both frames.
#[derive(Debug, Serialize)]
struct Report {
    metres: FrameMetrics,
    unit_sphere: FrameMetrics,
}

pub(super) fn run(g: &GlobalArgs, a: &MetricsArgs) -> anyhow::Result<()> {
    let pred = load_points(g, &a.prediction, a.mesh_samples)?;
    let gt = load_points(g, &a.ground_truth, a.mesh_samples)?;
    let defaults = MetricsParams::default();
    let threshold = a.threshold.unwrap_or(defaults.threshold);
    let frame = |normalize, frame| -> anyhow::Result<FrameMetrics> {
        let params = MetricsParams {
            threshold,
            normalize,
            ..MetricsParams::default()
        };
        Ok(FrameMetrics {
            frame,
            fscore_threshold: threshold,
            metrics: completion_metrics(&pred.positions, &gt.positions, &params)?,
        })
    };
    let report = Report {
        metres: frame(
            Normalize::None,
            "metres, object frame (as given): CD-l2 in m^2, F-Score at the threshold in m",
        )?,
        unit_sphere: frame(
            Normalize::UnitSphere,
            "unit sphere of the ground truth: CD-l2 in radius^2, F-Score at the threshold in \
             radii",
        )?,
    };
    emit(g, &report, || {
        let line = |name: &str, f: &FrameMetrics, unit: &str| {
            let m = &f.metrics;
            format!(
                "{name}: CD-ℓ1 {:.6}  CD-ℓ2 {:.6e} (×10⁴: {:.4})  F-Score@{threshold}{unit} \
                 {:.4} (P {:.4}, R {:.4})  DCD {:.4}",
                m.cd_l1,
                m.cd_l2,
                m.cd_l2 * 1e4,
                m.fscore,
                m.precision,
                m.recall,
                m.dcd,
            )
        };
        let n = &report.unit_sphere.metrics.normalization;
        format!(
            "{}\n{}\n(unit sphere: centroid {:?}, radius {:.6} m)",
            line("metres (object frame)", &report.metres, " m"),
            line("unit sphere", &report.unit_sphere, " radius"),
            n.centroid,
            n.scale,
        )
    })
}
