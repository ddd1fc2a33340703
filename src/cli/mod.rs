//! The `tosc` command line: one subcommand per file, each a thin shell over the library.
//!
//! Conventions shared by every command: `--json` prints exactly one JSON object on stdout
//! (logs and progress go to stderr and progress bars are hidden); `--scale K` multiplies
//! every input coordinate by K (0.01 for centimetres, 0.001 for millimetres); errors name
//! the file and the problem.

mod align;
mod batch;
mod common;
mod convert;
mod dataset;
mod demo;
mod depth;
mod eval;
mod grasp;
mod grasp_metrics;
mod hand;
mod hpr;
mod info;
mod metrics;
mod render;
mod run;
mod sample;
mod score;
mod synth;
mod view;

use clap::{Args, Parser, Subcommand};

pub use common::init_logging;

/// TOSC Inspector: look inside a task-oriented shape completion and grasping pipeline.
#[derive(Debug, Parser)]
#[command(name = "tosc", version, about, long_about = None)]
pub struct Cli {
    /// Options every command takes.
    #[command(flatten)]
    pub global: GlobalArgs,
    /// What to do (the inspector window when none is given).
    #[command(subcommand)]
    pub command: Option<Command>,
}

/// Options every command takes.
#[derive(Debug, Clone, Args)]
pub struct GlobalArgs {
    /// Print one JSON object on stdout (and nothing else there).
    #[arg(long, global = true)]
    pub json: bool,
    /// Multiply input coordinates by K (e.g. 0.001 for a mesh in millimetres).
    #[arg(long, global = true, default_value_t = 1.0, value_name = "K")]
    pub scale: f32,
    /// More log output (-v info, -vv debug); `RUST_LOG` overrides.
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    pub verbose: u8,
    /// Only errors on stderr, no progress bars.
    #[arg(short, long, global = true)]
    pub quiet: bool,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Points, faces, extent and attributes of a cloud or mesh file.
    Info(info::InfoArgs),
    /// Sample points from a mesh surface (uniform by area, or farthest point).
    Sample(sample::SampleArgs),
    /// Convert between formats (PLY, PCD, XYZ, NPY, NPZ, OBJ, STL, glTF/GLB).
    Convert(convert::ConvertArgs),
    /// Hidden Point Removal: the points visible from a camera position.
    Hpr(hpr::HprArgs),
    /// The viewpoint that sees most points under HPR (the paper's stage 1).
    Viewpoint(hpr::ViewpointArgs),
    /// Render a 16-bit depth PNG (millimetres) of a cloud or mesh, with a JSON camera.
    Depth(depth::DepthArgs),
    /// Align SOURCE onto TARGET: scale-aware, task-weighted ICP (the paper's Eq. 1).
    Align(align::AlignArgs),
    /// Completion metrics of a prediction against a ground truth.
    Metrics(metrics::MetricsArgs),
    /// Generate a procedural object with part labels.
    Synth(synth::SynthArgs),
    /// Virtual partial scans of a mesh (the OakInk-PartialPC recipe).
    Scan(synth::ScanArgs),
    /// The main job on bundled data: scan, viewpoint, depth, align, metrics.
    Demo(demo::DemoArgs),
    /// Render clouds and meshes into one PNG, offscreen (no window or display needed).
    Render(render::RenderArgs),
    /// Write a posed hand mesh (Shadow hand or a MANO-format model).
    Hand(hand::HandArgs),
    /// `FlowGrasp` grasps on a shape for a task (stage 9), with their metrics, hand meshes and
    /// the flow.
    Grasp(grasp::GraspArgs),
    /// Grasp metrics of given grasp vectors: penetration, contact, diversity, physics.
    GraspMetrics(grasp_metrics::GraspMetricsArgs),
    /// Task-oriented shape completion, stages 0–8: viewpoint, depth, candidates per λ, task
    /// regions, Eq. 1 alignment, fusion, score, restoration.
    Run(run::RunArgs),
    /// Run a saved session again and check every stage result is bit-identical.
    Replay(run::ReplayArgs),
    /// Open the inspector window (the default when no command is given).
    View(view::ViewArgs),
    /// Make a training or test data set (`tosc dataset dae`: DAE candidates and targets).
    Dataset(dataset::DatasetArgs),
    /// DAE plausibility of candidate clouds (Eq. 7), the terms behind it, the restored cloud.
    Score(score::ScoreArgs),
    /// Completion quality of the full method and its ablations on a procedural benchmark
    /// (CD-ℓ2, F@1%, DCD, overall and on the task region; a markdown table).
    Eval(eval::EvalArgs),
    /// Many cases through the pipeline into one run directory: per-case reports, sessions,
    /// thumbnails, failure flags and an HTML report (docs/batch.md).
    Batch(Box<batch::BatchArgs>),
    /// Per-case deltas between two batch runs: regressions and improvements ranked.
    Compare(batch::CompareArgs),
}

/// The one line `tosc` prints for a failed command: the error and its causes, outermost
/// first, joined by ": ", leaving out a cause whose text an outer link already shows (many
/// errors, ours and other crates', print their source in their own message too; anyhow's
/// `{:#}` would then repeat it: "x: x").
#[must_use]
pub fn error_message(err: &anyhow::Error) -> String {
    let mut out = String::new();
    for link in err.chain() {
        let text = link.to_string();
        if text.is_empty() || out.contains(&text) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&text);
    }
    out
}

/// Runs a parsed command line.
///
/// # Errors
/// Whatever the command met, with context naming the file or step.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    let g = &cli.global;
    match cli
        .command
        .unwrap_or_else(|| Command::View(view::ViewArgs::default()))
    {
        Command::Info(a) => info::run(g, &a),
        Command::Sample(a) => sample::run(g, &a),
        Command::Convert(a) => convert::run(g, &a),
        Command::Hpr(a) => hpr::run_hpr(g, &a),
        Command::Viewpoint(a) => hpr::run_viewpoint(g, &a),
        Command::Depth(a) => depth::run(g, &a),
        Command::Align(a) => align::run(g, &a),
        Command::Metrics(a) => metrics::run(g, &a),
        Command::Synth(a) => synth::run_synth(g, &a),
        Command::Scan(a) => synth::run_scan(g, &a),
        Command::Demo(a) => demo::run(g, &a),
        Command::Render(a) => render::run(g, &a),
        Command::Hand(a) => hand::run(g, &a),
        Command::Grasp(a) => grasp::run(g, &a),
        Command::GraspMetrics(a) => grasp_metrics::run(g, &a),
        Command::Run(a) => run::run(g, &a),
        Command::Replay(a) => run::replay(g, &a),
        Command::View(a) => view::run(g, &a),
        Command::Dataset(a) => dataset::run(g, &a),
        Command::Score(a) => score::run(g, &a),
        Command::Eval(a) => eval::run(g, &a),
        Command::Batch(a) => batch::run(g, &a),
        Command::Compare(a) => batch::compare(g, &a),
    }
}

#[cfg(test)]
mod tests {
    use super::error_message;

    #[derive(Debug, thiserror::Error)]
    #[error("stage input failed: {0}")]
    struct Outer(#[source] Inner);

    #[derive(Debug, thiserror::Error)]
    #[error("the cloud has 1 point")]
    struct Inner;

    #[test]
    fn error_message_leaves_out_causes_already_shown() {
        // The outer error prints its source and returns it: anyhow's `{:#}` repeats it.
        let err = anyhow::Error::new(Outer(Inner)).context("one.xyz");
        assert_eq!(
            format!("{err:#}"),
            "one.xyz: stage input failed: the cloud has 1 point: the cloud has 1 point"
        );
        assert_eq!(
            error_message(&err),
            "one.xyz: stage input failed: the cloud has 1 point"
        );
        let plain = anyhow::anyhow!("no such file").context("cannot read a.ply");
        assert_eq!(error_message(&plain), "cannot read a.ply: no such file");
    }
}
