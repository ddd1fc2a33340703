//! `tosc metrics A B [--threshold T] [--normalize unit-sphere|none]`: completion metrics of a
//! prediction A against a ground truth B.

use std::path::PathBuf;

use clap::{Args, ValueEnum};

use super::GlobalArgs;
use super::common::{emit, load_points};
use crate::geom::metrics::{MetricsParams, Normalize, completion_metrics};

/// Normalisation, as on the command line.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum NormalizeArg {
    /// Both clouds moved and scaled by the ground truth's centroid and radius.
    UnitSphere,
    /// Metres, as given.
    None,
}

/// Arguments of `tosc metrics`.
#[derive(Debug, Args)]
pub struct MetricsArgs {
    /// Prediction (cloud, or mesh: surface-sampled).
    pub prediction: PathBuf,
    /// Ground truth (cloud, or mesh: surface-sampled).
    pub ground_truth: PathBuf,
    /// F-Score threshold τ, in the normalised units (0.01 = the paper's F-Score@1%).
    #[arg(long, default_value_t = 0.01)]
    pub threshold: f64,
    /// Normalisation applied to both clouds before measuring.
    #[arg(long, value_enum, default_value_t = NormalizeArg::UnitSphere)]
    pub normalize: NormalizeArg,
    /// Points sampled from a mesh given as A or B.
    #[arg(long, default_value_t = 16384)]
    pub mesh_samples: usize,
}

pub(super) fn run(g: &GlobalArgs, a: &MetricsArgs) -> anyhow::Result<()> {
    let pred = load_points(g, &a.prediction, a.mesh_samples)?;
    let gt = load_points(g, &a.ground_truth, a.mesh_samples)?;
    let params = MetricsParams {
        threshold: a.threshold,
        normalize: match a.normalize {
            NormalizeArg::UnitSphere => Normalize::UnitSphere,
            NormalizeArg::None => Normalize::None,
        },
        ..MetricsParams::default()
    };
    let m = completion_metrics(&pred.positions, &gt.positions, &params)?;
    emit(g, &m, || {
        format!(
            "CD-ℓ1 {:.6}  CD-ℓ2 {:.6} (×10⁴: {:.3})  F-Score@{} {:.4} (P {:.4}, R {:.4})  DCD {:.4}\n\
             normalisation: {:?} (centroid {:?}, scale {:.6})",
            m.cd_l1,
            m.cd_l2,
            m.cd_l2 * 1e4,
            a.threshold,
            m.fscore,
            m.precision,
            m.recall,
            m.dcd,
            m.normalization.mode,
            m.normalization.centroid,
            m.normalization.scale,
        )
    })
}
