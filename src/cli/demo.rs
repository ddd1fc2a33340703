//! `tosc demo`: the main job on bundled data, end to end through the foundation: scan a
//! real mesh, pick the HPR viewpoint, render its depth, align a perturbed complete copy back
//! onto the partial scan (Eq. 1's scaled ICP) and measure the result. With `--rrd`,
//! `--connect` or `--spawn` every stage goes to Rerun too (`docs/recording.md`).

use std::path::PathBuf;

use anyhow::Context;
use nalgebra::{Rotation3, Unit, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::GlobalArgs;
use super::common::{RecordArgs, emit, finish_recording, load_mesh};
use crate::cloud::io::{self, atomic_write};
use crate::geom::camera::{Camera, Intrinsics};
use crate::geom::depth::{SplatParams, render_cloud, write_depth};
use crate::geom::icp::{IcpParams, icp};
use crate::geom::metrics::{CompletionMetrics, MetricsParams, completion_metrics};
use crate::geom::sampling::resample;
use crate::geom::umeyama::Similarity;
use crate::geom::viewpoint::{ViewpointParams, best_viewpoint};
use crate::record::{Layout, color_by_parts, paths};
use crate::render::color::{ColorBy, MASK_SELECTED, MESH_DEFAULT, label_color};
use crate::shapes::{ScanParams, scan};

/// Arguments of `tosc demo`.
#[derive(Debug, clap::Args)]
pub struct DemoArgs {
    /// The mesh to scan.
    #[arg(long, default_value = "assets/objects/pybullet_mug.obj")]
    pub mesh: PathBuf,
    /// Seed of the scan and of the perturbation.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output folder.
    #[arg(short, long, default_value = "out/demo")]
    pub output: PathBuf,
    /// Rerun recording.
    #[command(flatten)]
    pub record: RecordArgs,
}

#[derive(Serialize)]
struct DemoReport {
    mesh: PathBuf,
    partial_points: usize,
    scan_camera: [f32; 3],
    viewpoint: [f32; 3],
    viewpoint_visible: usize,
    /// Angle between the chosen viewpoint and the scanner's camera, seen from the centroid:
    /// small when the search finds the side that was observed.
    viewpoint_angle_to_scan_deg: f32,
    depth_valid_pixels: usize,
    perturbation: Similarity,
    recovered: Similarity,
    scale_error_percent: f64,
    rotation_error_deg: f64,
    icp_rmse_m: f64,
    icp_iterations: usize,
    /// The aligned complete copy against the ground truth (unit-sphere normalisation).
    aligned_vs_truth: CompletionMetrics,
    /// The partial scan alone against the ground truth: what completion has to fix.
    partial_vs_truth: CompletionMetrics,
    outputs: Vec<PathBuf>,
}

#[allow(clippy::too_many_lines)] // one linear story, told in order
pub(super) fn run(g: &GlobalArgs, a: &DemoArgs) -> anyhow::Result<()> {
    let mesh = load_mesh(g, &a.mesh)?;
    std::fs::create_dir_all(&a.output)
        .with_context(|| format!("cannot create {}", a.output.display()))?;
    let out = |name: &str| a.output.join(name);
    let rec = a.record.recorder()?;

    // 1. A partial scan, as OakInk-PartialPC makes them (noise, occlusion, 2048 points).
    let params = ScanParams {
        views: 1,
        seed: a.seed,
        ..ScanParams::default()
    };
    let s = scan(&mesh, &params)?
        .into_iter()
        .next()
        .context("the scanner returned no view")?;
    let truth = &s.complete;
    rec.set_stage(0, "input")?;
    rec.log_mesh(paths::TRUTH, &mesh, &ColorBy::Solid(MESH_DEFAULT))?;
    rec.log_cloud(paths::INPUT, &s.partial, &color_by_parts(&s.partial))?;
    rec.log_camera(&paths::scan_camera(s.view_index), &s.camera)?;
    rec.log_depth(&paths::scan_depth(s.view_index), &s.depth)?;

    // 2. Stage 1: the viewpoint that sees most of the partial cloud under HPR.
    let vp = best_viewpoint(&s.partial.positions, &ViewpointParams::default())?;
    let camera: Camera = vp.camera(Intrinsics::default());
    let to_scan = (glam::Vec3::from(s.camera.pose.position) - glam::Vec3::from(vp.target))
        .normalize_or_zero();
    rec.set_stage(1, "viewpoint")?;
    rec.log_camera(paths::VIEWPOINT, &camera)?;
    let viewpoint_angle_to_scan_deg = to_scan
        .dot(glam::Vec3::from(vp.direction))
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees();

    // 3. Stage 2: its depth image (only the visible points are splatted).
    let visible: Vec<[f32; 3]> = vp.visible.iter().map(|&i| s.partial.positions[i]).collect();
    let depth = render_cloud(&visible, &camera, &SplatParams::default());
    write_depth(&out("depth.png"), &depth, &camera)?;
    rec.log_positions(paths::INPUT_VISIBLE, &visible, MASK_SELECTED, None)?;
    rec.set_stage(2, "depth")?;
    rec.log_depth(paths::VIEWPOINT_DEPTH, &depth)?;

    // 4. A "generated" complete shape in its own frame and scale: the truth moved by a
    //    random similarity. Aligning it back is stage 5's job.
    let mut rng = ChaCha8Rng::seed_from_u64(a.seed ^ 0x5eed);
    let axis = Unit::new_normalize(Vector3::new(
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0f64),
    ));
    let rotation = Rotation3::from_axis_angle(&axis, rng.random_range(0.3..2.8f64));
    let perturbation = Similarity::from_parts(
        rng.random_range(0.6..1.6),
        rotation.matrix(),
        &Vector3::new(
            rng.random_range(-0.2..0.2),
            rng.random_range(-0.2..0.2),
            rng.random_range(-0.2..0.2),
        ),
    );
    let generated = resample(truth, 2048, a.seed)?;
    let mut moved = generated.clone();
    moved.positions = perturbation.apply_all(&generated.positions);
    moved.normals = None;
    rec.set_stage(3, "generate")?;
    rec.send_layout(&Layout {
        candidates: 1,
        candidate_images: false,
    })?;
    rec.log_cloud(
        &paths::candidate_generated(0),
        &moved,
        &ColorBy::Solid(label_color(1)),
    )?;

    let result = icp(
        &moved.positions,
        &s.partial.positions,
        None,
        &IcpParams::default(),
    )?;
    rec.set_stage(5, "align")?;
    rec.log_alignment(0, &moved.positions, &result, label_color(1))?;
    let recovered = result.transform;
    // recovered ∘ perturbation should be the identity.
    let residual = recovered.compose(&perturbation);
    let mut aligned = moved.clone();
    aligned.positions = recovered.apply_all(&moved.positions);

    let metrics = MetricsParams::default();
    let aligned_vs_truth = completion_metrics(&aligned.positions, &truth.positions, &metrics)?;
    let partial_vs_truth = completion_metrics(&s.partial.positions, &truth.positions, &metrics)?;
    rec.set_stage(10, "evaluate")?;
    for (name, m) in [
        ("aligned", &aligned_vs_truth),
        ("partial", &partial_vs_truth),
    ] {
        rec.log_scalar(&paths::metric(&format!("{name}/cd_l1")), m.cd_l1)?;
        rec.log_scalar(&paths::metric(&format!("{name}/cd_l2")), m.cd_l2)?;
        rec.log_scalar(&paths::metric(&format!("{name}/fscore")), m.fscore)?;
        rec.log_scalar(&paths::metric(&format!("{name}/dcd")), m.dcd)?;
    }
    rec.log_scalar(
        &paths::metric("scale_error_percent"),
        (residual.scale - 1.0).abs() * 100.0,
    )?;
    rec.log_scalar(
        &paths::metric("rotation_error_deg"),
        residual.rotation_angle().to_degrees(),
    )?;
    finish_recording(rec)?;

    io::write_cloud(&out("partial.ply"), &s.partial)?;
    io::write_cloud(&out("complete.ply"), truth)?;
    io::write_cloud(&out("generated_perturbed.ply"), &moved)?;
    io::write_cloud(&out("aligned.ply"), &aligned)?;
    let report = DemoReport {
        mesh: a.mesh.clone(),
        partial_points: s.partial.len(),
        scan_camera: s.camera.pose.position,
        viewpoint: vp.camera_pos,
        viewpoint_visible: vp.visible.len(),
        viewpoint_angle_to_scan_deg,
        depth_valid_pixels: depth.valid_count(),
        perturbation,
        recovered,
        scale_error_percent: (residual.scale - 1.0).abs() * 100.0,
        rotation_error_deg: residual.rotation_angle().to_degrees(),
        icp_rmse_m: result.rmse,
        // Every iteration of the winning start: probe and settling (point-to-point, probe
        // resolution), full resolution, and the point-to-surface refinement.
        icp_iterations: result.probe_iterations
            + result.iterations
            + result.refinement.as_ref().map_or(0, |r| r.iterations),
        aligned_vs_truth,
        partial_vs_truth,
        outputs: [
            "partial.ply",
            "complete.ply",
            "generated_perturbed.ply",
            "aligned.ply",
            "depth.png",
            "depth.json",
            "report.json",
        ]
        .iter()
        .map(|n| out(n))
        .collect(),
    };
    atomic_write(&out("report.json"), |w| {
        serde_json::to_writer_pretty(&mut *w, &report).map_err(std::io::Error::other)?;
        w.write_all(b"\n")
    })?;
    emit(g, &report, || {
        let m = &report.aligned_vs_truth;
        let p = &report.partial_vs_truth;
        format!(
            "scanned {} from [{:.3}, {:.3}, {:.3}]: {} partial points\n\
             HPR viewpoint [{:.3}, {:.3}, {:.3}] sees {} of them ({:.0}° from the scanner's side); depth image {} valid pixels -> {}\n\
             perturbed copy (scale {:.3}, rotation {:.1}°) aligned back in {} ICP iterations:\n\
             \x20 scale error {:.3} %, rotation error {:.3}°, rmse {:.2} mm\n\
             metrics against the ground truth (unit-sphere normalisation, F@1%):\n\
             \x20 aligned complete copy: CD-ℓ1 {:.5}  CD-ℓ2×10⁴ {:.3}  F {:.3}  DCD {:.3}\n\
             \x20 partial scan alone:    CD-ℓ1 {:.5}  CD-ℓ2×10⁴ {:.3}  F {:.3}  DCD {:.3}\n\
             outputs in {}",
            a.mesh.display(),
            report.scan_camera[0],
            report.scan_camera[1],
            report.scan_camera[2],
            report.partial_points,
            report.viewpoint[0],
            report.viewpoint[1],
            report.viewpoint[2],
            report.viewpoint_visible,
            report.viewpoint_angle_to_scan_deg,
            report.depth_valid_pixels,
            out("depth.png").display(),
            perturbation.scale,
            perturbation.rotation_angle().to_degrees(),
            report.icp_iterations,
            report.scale_error_percent,
            report.rotation_error_deg,
            report.icp_rmse_m * 1e3,
            m.cd_l1,
            m.cd_l2 * 1e4,
            m.fscore,
            m.dcd,
            p.cd_l1,
            p.cd_l2 * 1e4,
            p.fscore,
            p.dcd,
            a.output.display()
        )
    })
}
