//! `tosc align SOURCE TARGET [--source-mask M --target-mask M --w-task W] [--no-scale]`:
//! the paper's Eq. 1 (scale-aware, task-weighted ICP) from the command line.

use std::path::PathBuf;

use clap::{Args, ValueEnum};
use serde::Serialize;

use super::GlobalArgs;
use super::common::{RecordArgs, emit, finish_recording, load_mask, load_points};
use crate::cloud::io;
use crate::geom::icp::{IcpParams, Pairing, TaskMasks, icp};
use crate::record::paths;
use crate::render::color::{ColorBy, label_color};

/// Correspondence directions, as on the command line.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum PairingArg {
    /// Source point → nearest target point (classic ICP).
    SourceToTarget,
    /// Target point → nearest source point (a complete source onto a partial target).
    TargetToSource,
    /// Both directions: the chamfer distance of Eq. 1.
    Symmetric,
}

/// Arguments of `tosc align`.
#[derive(Debug, Args)]
pub struct AlignArgs {
    /// Cloud (or mesh, surface-sampled) to move: the generated shape `P_gen`.
    pub source: PathBuf,
    /// Cloud (or mesh) to align onto: the input `P_in`.
    pub target: PathBuf,
    /// Task region on the source: `@NAME` (a mask attribute of SOURCE), `@NAME=PART` (the
    /// points of a label attribute with that class name or number), or a file (NPY of N
    /// bools/0-1 values, a text file of N 0/1 lines, or a JSON list of indices).
    #[arg(long, value_name = "MASK")]
    pub source_mask: Option<String>,
    /// Task region on the target, as `--source-mask`.
    #[arg(long, value_name = "MASK")]
    pub target_mask: Option<String>,
    /// Weight of the task-region chamfer term of Eq. 1.
    #[arg(long, default_value_t = 1.0)]
    pub w_task: f64,
    /// Rigid alignment only (scale fixed at 1).
    #[arg(long)]
    pub no_scale: bool,
    /// Correspondence directions.
    #[arg(long, value_enum, default_value_t = PairingArg::TargetToSource)]
    pub pairing: PairingArg,
    /// Share of closest pairs kept per iteration (trimmed ICP); 1 keeps all.
    #[arg(long, default_value_t = 1.0)]
    pub trim: f64,
    /// Iterations at most.
    #[arg(long, default_value_t = 60)]
    pub iterations: usize,
    /// One start from the identity instead of the principal-frame starts.
    #[arg(long)]
    pub single_start: bool,
    /// Points sampled from a mesh given as SOURCE or TARGET.
    #[arg(long, default_value_t = 16384)]
    pub mesh_samples: usize,
    /// Write the aligned source here.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// Rerun recording.
    #[command(flatten)]
    pub record: RecordArgs,
}

#[derive(Serialize)]
struct Aligned {
    scale: f64,
    /// Rows of R.
    rotation: [[f64; 3]; 3],
    translation: [f64; 3],
    rmse: f64,
    task_rmse: Option<f64>,
    residuals: Vec<f64>,
    iterations: usize,
    converged: bool,
    start_index: usize,
    starts: usize,
}

pub(super) fn run(g: &GlobalArgs, a: &AlignArgs) -> anyhow::Result<()> {
    let source = load_points(g, &a.source, a.mesh_samples)?;
    let target = load_points(g, &a.target, a.mesh_samples)?;
    let source_mask = a
        .source_mask
        .as_deref()
        .map(|m| load_mask(m, &source, &a.source))
        .transpose()?;
    let target_mask = a
        .target_mask
        .as_deref()
        .map(|m| load_mask(m, &target, &a.target))
        .transpose()?;
    let task = match (&source_mask, &target_mask) {
        (Some(s), Some(t)) => Some(TaskMasks {
            source: s,
            target: t,
        }),
        (None, None) => None,
        _ => anyhow::bail!("Eq. 1's task term needs both --source-mask and --target-mask"),
    };
    let params = IcpParams {
        max_iterations: a.iterations,
        with_scale: !a.no_scale,
        w_task: a.w_task,
        trim_fraction: a.trim,
        pairing: match a.pairing {
            PairingArg::SourceToTarget => Pairing::SourceToTarget,
            PairingArg::TargetToSource => Pairing::TargetToSource,
            PairingArg::Symmetric => Pairing::Symmetric,
        },
        multi_start: !a.single_start,
        ..IcpParams::default()
    };
    let rec = a.record.recorder()?;
    rec.set_stage(0, "input")?;
    rec.log_cloud(paths::INPUT, &target, &ColorBy::Rgb)?;
    rec.log_cloud(
        &paths::candidate_generated(0),
        &source,
        &ColorBy::Solid(label_color(1)),
    )?;
    let result = icp(&source.positions, &target.positions, task, &params)?;
    rec.set_stage(5, "align")?;
    rec.log_alignment(0, &source.positions, &result, label_color(1))?;
    finish_recording(rec)?;
    if let Some(out) = &a.output {
        let mut moved = source.clone();
        moved.positions = result.transform.apply_all(&source.positions);
        moved.normals = None;
        io::write_cloud(out, &moved)?;
    }
    let t = &result.transform;
    let out = Aligned {
        scale: t.scale,
        rotation: t.rotation,
        translation: t.translation,
        rmse: result.rmse,
        task_rmse: result.task_rmse,
        residuals: result.residuals.clone(),
        iterations: result.iterations,
        converged: result.converged,
        start_index: result.start_index,
        starts: result.starts,
    };
    emit(g, &out, || {
        format!(
            "scale {:.5}, rotation {:.3}°, translation [{:.4}, {:.4}, {:.4}] m\n\
             rmse {:.5} m{} after {} iterations ({}), start {} of {}",
            t.scale,
            t.rotation_angle().to_degrees(),
            t.translation[0],
            t.translation[1],
            t.translation[2],
            result.rmse,
            result
                .task_rmse
                .map_or(String::new(), |r| format!(", task rmse {r:.5} m")),
            result.iterations,
            if result.converged {
                "converged"
            } else {
                "iteration limit"
            },
            result.start_index,
            result.starts,
        )
    })
}
