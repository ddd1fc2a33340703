//! The completion pipeline on real data: scans of the shared meshes and of procedural
//! shapes with known ground truth.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::float_cmp)]

use std::path::{Path, PathBuf};
use std::sync::Arc;
use tosc::plugin::ProgramError;

use tosc::cloud::io::{read_mesh, write_cloud};
use tosc::cloud::{Attribute, PointCloud};
use tosc::generate::import::{ImportParams, list_candidates, read_reference_sample};
use tosc::generate::{GenerateError, GeneratorSpec, PriorParams};
use tosc::geom::kdtree::KdTree;
use tosc::geom::metrics::chamfer_l2;
use tosc::pipeline::{
    Evaluation, Event, Pipeline, PipelineInput, PipelineParams, ShapeModel, Stage, StageError,
    Worker,
};
use tosc::plugin::CommandParams;
use tosc::regions::RegionMethod;
use tosc::session::Session;
use tosc::shapes::{Category, ScanParams, scan};

const MUG: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/assets/objects/pybullet_mug.obj"
);
const BOTTLE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/assets/objects/robosuite_bottle.stl"
);
const EXAMPLE: &str = env!("CARGO_BIN_EXE_tosc-example-generator");

/// One noisy, occluded view of a mesh: (partial, complete ground truth).
fn scan_mesh(mesh: &tosc::cloud::TriMesh, seed: u64) -> (PointCloud, PointCloud) {
    let params = ScanParams {
        views: 1,
        seed,
        ..ScanParams::default()
    };
    let s = scan(mesh, &params).unwrap().into_iter().next().unwrap();
    (s.partial, s.complete)
}

fn fast_params() -> PipelineParams {
    let mut p = PipelineParams::default();
    p.generate.generator = GeneratorSpec::Prior(PriorParams {
        templates: 4,
        ..PriorParams::default()
    });
    p
}

fn pipeline(cloud: PointCloud, category: Category, task: &str, params: PipelineParams) -> Pipeline {
    let mut p = Pipeline::new(params, None);
    p.set_input(PipelineInput {
        cloud,
        category: category.into(),
        task: task.into(),
    });
    p
}

fn mean_dist(from: &[[f32; 3]], to: &[[f32; 3]]) -> f64 {
    let tree = KdTree::new(to);
    from.iter()
        .map(|p| f64::from(tree.nearest(p).unwrap().dist2.sqrt()))
        .sum::<f64>()
        / from.len() as f64
}

#[test]
fn prior_candidates_differ_across_lambda_and_large_lambda_stays_close() {
    let mesh = read_mesh(Path::new(MUG)).unwrap();
    let (partial, _) = scan_mesh(&mesh, 3);
    let mut p = pipeline(
        partial,
        Category::Mug,
        "pour water from the mug",
        fast_params(),
    );
    p.run_quiet(Stage::Generate).unwrap();
    let g = p.generate_output().unwrap();
    assert_eq!(g.candidates.len(), 4);
    let input = &p.input_output().unwrap().cloud.positions;
    let d: Vec<f64> = g
        .candidates
        .iter()
        .map(|c| mean_dist(&c.cloud.positions, input))
        .collect();
    // Monotone: the larger λ, the closer the generated shape stays to the observation.
    assert!(
        d.windows(2).all(|w| w[1] < w[0]),
        "gen -> input distances {d:?}"
    );
    // Visibly different: the λ = 0.3 shape keeps far more of the unobserved side.
    let (lo, hi) = (&g.candidates[0].cloud, &g.candidates[3].cloud);
    assert!(
        lo.len() > hi.len() + 300,
        "{} vs {} points",
        lo.len(),
        hi.len()
    );
    assert!(d[0] > 1.5 * d[3], "{d:?}");
    let prior = g.prior.as_ref().unwrap();
    assert_eq!(prior.category, Some(Category::Mug));
    assert!(!prior.symmetries.is_empty(), "a mug has a mirror plane");
}

#[test]
fn prior_completion_reduces_chamfer_to_ground_truth() {
    // A real mesh and a procedural shape whose seed is outside the template range.
    let mug = read_mesh(Path::new(MUG)).unwrap();
    let bottle = tosc::shapes::generate(Category::Bottle, 1000).mesh;
    for (mesh, category, task) in [
        (&mug, Category::Mug, "drink from the mug"),
        (&bottle, Category::Bottle, "pour from the bottle"),
    ] {
        let (partial, truth) = scan_mesh(mesh, 5);
        let mut p = pipeline(partial, category, task, fast_params());
        p.run_quiet(Stage::Fuse).unwrap();
        let input = &p.input_output().unwrap().cloud.positions;
        let before = chamfer_l2(input, &truth.positions).unwrap();
        let fused = &p.fuse_output().unwrap().candidates;
        assert_eq!(fused[1].len(), 2048);
        for (i, c) in fused.iter().enumerate() {
            let after = chamfer_l2(&c.positions, &truth.positions).unwrap();
            assert!(
                after < 0.6 * before,
                "{category} candidate {i}: CD-l2 {after:.3e} vs input alone {before:.3e}"
            );
        }
        // Fusion keeps observed points unmoved.
        let obs = fused[0].mask("observed").unwrap();
        let input_tree = KdTree::new(input);
        for (q, _) in fused[0].positions.iter().zip(obs).filter(|(_, o)| **o) {
            assert_eq!(input_tree.nearest(q).unwrap().dist2, 0.0);
        }
    }
}

#[test]
fn parts_regions_follow_the_task() {
    // A procedural mug (seed outside the template range) seen from its handle's side: the
    // scan carries the true part labels to compare with.
    let mesh = tosc::shapes::generate(Category::Mug, 1000).mesh;
    let params = ScanParams {
        views: 1,
        seed: 1,
        viewpoints: tosc::shapes::Viewpoints::Directions(vec![[0.8, 0.5, 0.35]]),
        ..ScanParams::default()
    };
    let partial = scan(&mesh, &params).unwrap().remove(0).partial;
    let mut p = pipeline(
        partial,
        Category::Mug,
        "pour water from the mug",
        fast_params(),
    );
    p.run_quiet(Stage::Regions).unwrap();
    let r = p.regions_output().unwrap();
    assert_eq!(r.parts, vec!["handle".to_string()]);
    assert_eq!(r.intent.as_deref(), Some("use"));
    let input = &p.input_output().unwrap().cloud;
    let (labels, names) = input.labels("part").unwrap();
    let handle = names.iter().position(|n| n == "handle").unwrap() as u32;
    let truth: Vec<bool> = labels.iter().map(|&l| l == handle).collect();
    let inter = truth
        .iter()
        .zip(&r.input)
        .filter(|(a, b)| **a && **b)
        .count();
    let union = truth
        .iter()
        .zip(&r.input)
        .filter(|(a, b)| **a || **b)
        .count();
    let iou = inter as f64 / union as f64;
    assert!(
        truth.iter().filter(|&&b| b).count() > 50,
        "the handle is in view"
    );
    assert!(iou > 0.6, "handle IoU of the transferred mask {iou:.3}");
    for m in &r.candidates {
        let m = m.as_ref().unwrap();
        assert!(m.iter().any(|&b| b) && !m.iter().all(|&b| b));
    }
}

#[test]
fn changing_w_task_reruns_align_and_after_only() {
    let mesh = read_mesh(Path::new(BOTTLE)).unwrap();
    let (partial, _) = scan_mesh(&mesh, 2);
    let mut p = pipeline(partial, Category::Bottle, "open the bottle", fast_params());
    p.run_quiet(Stage::Fuse).unwrap();
    assert_eq!(p.recomputed().len(), 7);
    let before = p.align_output().unwrap().clone();

    p.params.align.icp.w_task = 5.0;
    p.run_quiet(Stage::Fuse).unwrap();
    assert_eq!(p.recomputed(), &[Stage::Align, Stage::Fuse]);
    let after = p.align_output().unwrap();
    assert!(
        after.search_reused,
        "the global search must come from the cache"
    );
    assert_eq!(after.search, before.search);
    assert!(after.candidates.iter().all(|c| c.task_term));
    assert_ne!(
        after.candidates[0].transform,
        before.candidates[0].transform
    );
    // The residuals are kept for the convergence plot and fall overall. (Not strictly at
    // every step: the point-to-surface refinement minimises a robust loss, and the plotted
    // point-to-point residual can rise by a fraction of a percent near convergence.)
    let res = &after.candidates[0].refine.residuals;
    assert!(res.len() >= 2);
    let (first, last) = (res[0], res[res.len() - 1]);
    let min = res.iter().copied().fold(f64::INFINITY, f64::min);
    assert!(last < first && last <= min * 1.01, "{res:?}");

    // Nothing changed: nothing re-runs.
    p.run_quiet(Stage::Fuse).unwrap();
    assert!(p.recomputed().is_empty());
    // A fusion parameter: fusion only.
    p.params.fuse.points = 1024;
    p.run_quiet(Stage::Fuse).unwrap();
    assert_eq!(p.recomputed(), &[Stage::Fuse]);
    assert_eq!(p.fuse_output().unwrap().candidates[0].len(), 1024);
    // Scales: generation and everything after, not the viewpoint or depth.
    p.params.generate.scales = vec![0.2, 0.8];
    p.run_quiet(Stage::Fuse).unwrap();
    assert_eq!(
        p.recomputed(),
        &[Stage::Generate, Stage::Regions, Stage::Align, Stage::Fuse]
    );
}

/// A test double for the DAE: plausibility from the distance to the ground truth; the
/// "restoration" is the ground truth's first points.
struct TruthScorer(Vec<[f32; 3]>);

impl ShapeModel for TruthScorer {
    fn name(&self) -> String {
        "truth-scorer".into()
    }
    fn evaluate(&self, clouds: &[Vec<[f32; 3]>]) -> Result<Vec<Evaluation>, StageError> {
        Ok(clouds
            .iter()
            .map(|c| {
                let cd = chamfer_l2(c, &self.0).unwrap() as f32;
                let mu = vec![cd * 1e3; 4];
                Evaluation {
                    plausibility: tosc::pipeline::score::plausibility_from_mu(&mu),
                    mu,
                    sigma: vec![1.0; 4],
                }
            })
            .collect())
    }
    fn restore(&self, _cloud: &[[f32; 3]]) -> Result<Vec<[f32; 3]>, StageError> {
        Ok(self.0[..2048].to_vec())
    }
    /// It compares with the ground truth in the observation's frame.
    fn canonical(&self) -> bool {
        false
    }
}

#[test]
fn score_needs_a_model_and_earlier_results_stand() {
    let mesh = tosc::shapes::generate(Category::Mug, 1001).mesh;
    let (partial, truth) = scan_mesh(&mesh, 1);
    let mut p = pipeline(partial, Category::Mug, "hold the mug", fast_params());
    let err = p.run_quiet(Stage::Restore).unwrap_err();
    assert_eq!(err.stage, Stage::Score);
    assert!(matches!(*err.source, StageError::NoModel));
    assert!(err.to_string().contains("no plausibility model"), "{err}");
    assert!(p.fuse_output().is_some() && p.score_output().is_none());

    p.set_model(Some(Arc::new(TruthScorer(truth.positions.clone()))));
    p.run_quiet(Stage::Restore).unwrap();
    assert_eq!(p.recomputed(), &[Stage::Score, Stage::Restore]);
    let s = p.score_output().unwrap();
    let cds: Vec<f64> = p
        .fuse_output()
        .unwrap()
        .candidates
        .iter()
        .map(|c| chamfer_l2(&c.positions, &truth.positions).unwrap())
        .collect();
    let best_cd = cds
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))
        .unwrap()
        .0;
    assert_eq!(s.best, best_cd);
    assert_eq!(p.restore_output().unwrap().chosen, best_cd);
    // The restored shape carries the chosen candidate's task region (nearest fused point).
    let restored = &p.restore_output().unwrap().restored;
    let Some(tosc::cloud::Attribute::Mask(task)) = restored.attributes.get("task") else {
        panic!("restored cloud has no task mask");
    };
    let fused_task = match p.fuse_output().unwrap().candidates[best_cd]
        .attributes
        .get("task")
    {
        Some(tosc::cloud::Attribute::Mask(m)) => m.iter().filter(|&&t| t).count(),
        _ => 0,
    };
    let n_task = task.iter().filter(|&&t| t).count();
    assert_eq!(task.len(), restored.len());
    // "hold" covers the whole mug here, so the share is compared, not a strict subset.
    let fused_len = p.fuse_output().unwrap().candidates[best_cd].len();
    #[allow(clippy::cast_precision_loss)]
    let (a, b) = (
        n_task as f64 / task.len() as f64,
        fused_task as f64 / fused_len as f64,
    );
    assert!(fused_task > 0 && (a - b).abs() < 0.15, "{a} vs {b}");
    assert_eq!(s.kl_terms[0].len(), 4);
    // The user's choice re-runs the restore stage only.
    p.params.restore.choose = Some((best_cd + 1) % 4);
    p.run_quiet(Stage::Restore).unwrap();
    assert_eq!(p.recomputed(), &[Stage::Restore]);
    assert!(p.restore_output().unwrap().user_choice);
    p.params.restore.choose = Some(9);
    let err = p.run_quiet(Stage::Restore).unwrap_err();
    assert_eq!(err.stage, Stage::Restore);
    assert!(p.score_output().is_some());
}

fn command_params(mode: &str, timeout_s: f64) -> PipelineParams {
    let mut p = PipelineParams::default();
    p.generate.generator = GeneratorSpec::Command(CommandParams {
        program: PathBuf::from(EXAMPLE),
        args: vec!["--mode".into(), mode.into()],
        timeout_s,
        ..CommandParams::default()
    });
    p
}

#[test]
fn command_protocol_end_to_end_and_its_failures() {
    let mesh = read_mesh(Path::new(BOTTLE)).unwrap();
    let (partial, _) = scan_mesh(&mesh, 4);
    let mut p = pipeline(
        partial,
        Category::Bottle,
        "pour",
        command_params("ok", 60.0),
    );
    p.run_quiet(Stage::Fuse).unwrap();
    let g = p.generate_output().unwrap();
    assert_eq!(
        g.candidates.iter().map(|c| c.scale).collect::<Vec<_>>(),
        vec![0.3, 0.5, 0.7, 0.9]
    );
    assert!(g.candidates.iter().all(|c| c.image.is_some()));
    assert_eq!(g.candidates[0].image.as_ref().unwrap().width, 400);
    assert!(p.fuse_output().is_some());

    for (mode, check) in [
        ("hang", "did not finish within"),
        ("fail", "failing on purpose"),
        ("garbage", "not a valid tosc-generate-result JSON"),
        ("partial", "partial output"),
        ("missing", "shape_0.ply"),
    ] {
        let timeout = if mode == "hang" { 1.0 } else { 60.0 };
        p.params = command_params(mode, timeout);
        let err = p.run_quiet(Stage::Fuse).unwrap_err();
        assert_eq!(err.stage, Stage::Generate, "{mode}");
        let text = err.to_string();
        assert!(text.contains(check), "{mode}: {text}");
        if mode == "hang" {
            assert!(matches!(
                *err.source,
                StageError::Generate(GenerateError::Program(ProgramError::Timeout { .. }))
            ));
        }
        // Earlier results intact; the failed stage's stale result is gone.
        assert!(p.depth_output().is_some(), "{mode}");
        assert!(
            p.generate_output().is_none() && p.fuse_output().is_none(),
            "{mode}"
        );
    }
}

#[test]
fn import_layouts() {
    let mesh = read_mesh(Path::new(MUG)).unwrap();
    let (partial, truth) = scan_mesh(&mesh, 6);

    // Layout 2: lambda_<λ>.<ext>, a cloud and a mesh, an image.
    let dir = tempfile::tempdir().unwrap();
    write_cloud(&dir.path().join("lambda_0.9.ply"), &truth).unwrap();
    tosc::cloud::io::write_mesh(&dir.path().join("lambda_0.4.obj"), &mesh).unwrap();
    let grey = tosc::generate::RgbaImage {
        width: 2,
        height: 1,
        rgba: vec![0; 8],
    };
    write_png(&dir.path().join("lambda_0.4.png"), &grey);
    let listed = list_candidates(dir.path()).unwrap();
    assert_eq!(
        listed.iter().map(|c| c.scale).collect::<Vec<_>>(),
        vec![0.4, 0.9]
    );
    assert!(listed[0].image.is_some() && listed[1].image.is_none());

    let mut params = fast_params();
    params.generate.generator = GeneratorSpec::Import(ImportParams {
        dir: dir.path().to_path_buf(),
    });
    let mut p = pipeline(partial.clone(), Category::Mug, "hold the mug", params);
    p.run_quiet(Stage::Fuse).unwrap();
    let g = p.generate_output().unwrap();
    assert_eq!(g.candidates.len(), 2);
    assert!(g.candidates[0].mesh.is_some() && g.candidates[0].image.is_some());
    assert_eq!(g.candidates[1].cloud.len(), 2048);
    // The imported truth, aligned by the search, lies on the input.
    let aligned = &p.align_output().unwrap().candidates[1].aligned;
    let input = &p.input_output().unwrap().cloud.positions;
    let d = mean_dist(input, aligned);
    // Nearly as close as the truth in its own place (sampling spacing plus scan noise; the
    // chamfer minimum between two samplings is itself slightly off, see geom::icp's docs).
    let resampled = &p.generate_output().unwrap().candidates[1].cloud.positions;
    let baseline = mean_dist(input, resampled);
    assert!(
        d < 1.3 * baseline,
        "input -> aligned truth {d}, in place {baseline}"
    );

    // Layout 3: the reference's per-sample files.
    let reference = tempfile::tempdir().unwrap();
    write_cloud(&reference.path().join("partial_point_cloud.ply"), &partial).unwrap();
    write_cloud(&reference.path().join("complete.npy"), &truth).unwrap();
    std::fs::write(
        reference.path().join("viewpoint.json"),
        r#"[{"final_viewpoint": [0.1, 0.2, 0.3]}, {"final_viewpoint": [0.0, 0.0, 0.5], "guidence": "pour tea", "sample_identifier": "OIShape_partial_test_CATE_mug_OBJ(x)"}]"#,
    )
    .unwrap();
    let sample = read_reference_sample(reference.path()).unwrap();
    assert_eq!(sample.guidance.as_deref(), Some("pour tea"));
    assert_eq!(sample.partial.len(), partial.len());
    assert_eq!(sample.complete.unwrap().len(), truth.len());
    let listed = list_candidates(reference.path()).unwrap();
    assert_eq!(listed.len(), 1);
    assert_eq!(listed[0].scale, 1.0);

    // Layout 1 with a broken manifest: a clear error.
    let broken = tempfile::tempdir().unwrap();
    std::fs::write(broken.path().join("candidates.json"), "{").unwrap();
    let e = list_candidates(broken.path()).unwrap_err().to_string();
    assert!(e.contains("candidates.json"), "{e}");
    let empty = tempfile::tempdir().unwrap();
    assert!(
        list_candidates(empty.path())
            .unwrap_err()
            .to_string()
            .contains("no candidates")
    );
}

fn write_png(path: &Path, img: &tosc::generate::RgbaImage) {
    let file = std::fs::File::create(path).unwrap();
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), img.width, img.height);
    enc.set_color(png::ColorType::Rgba);
    enc.set_depth(png::BitDepth::Eight);
    enc.write_header()
        .unwrap()
        .write_image_data(&img.rgba)
        .unwrap();
}

#[test]
fn manual_and_imported_regions() {
    let mesh = read_mesh(Path::new(MUG)).unwrap();
    let (mut partial, _) = scan_mesh(&mesh, 3);
    // A painted selection: the upper half of the scan.
    let mid = partial.positions.iter().map(|p| p[1]).sum::<f32>() / partial.len() as f32;
    let sel: Vec<bool> = partial.positions.iter().map(|p| p[1] > mid).collect();
    partial
        .attributes
        .insert("selection".into(), Attribute::Mask(sel));
    let mut params = fast_params();
    params.regions.method = RegionMethod::Manual;
    let mut p = pipeline(partial.clone(), Category::Mug, "", params);
    p.run_quiet(Stage::Align).unwrap();
    let input = p.input_output().unwrap().cloud.clone();
    let r = p.regions_output().unwrap();
    assert_eq!(r.input, input.mask("selection").unwrap());
    // Candidates had no mask: transferred at alignment.
    let a = p.align_output().unwrap();
    assert!(
        a.candidates
            .iter()
            .all(|c| c.mask_transferred && c.task_term)
    );

    // Imported: an image-space mask of the whole depth view marks the visible points only.
    let dir = tempfile::tempdir().unwrap();
    let k = p.depth_output().unwrap().camera.intrinsics;
    let white = tosc::generate::RgbaImage {
        width: k.width,
        height: k.height,
        rgba: vec![255; (k.width * k.height * 4) as usize],
    };
    write_png(&dir.path().join("input_mask.png"), &white);
    std::fs::write(
        dir.path().join("candidate_1_mask.txt"),
        "1\n".repeat(p.generate_output().unwrap().candidates[1].cloud.len()),
    )
    .unwrap();
    p.params.regions.method = RegionMethod::Import {
        dir: dir.path().to_path_buf(),
    };
    p.run_quiet(Stage::Regions).unwrap();
    assert_eq!(p.recomputed(), &[Stage::Regions]);
    let r = p.regions_output().unwrap();
    let visible = p.viewpoint_output().unwrap().viewpoint.visible.len();
    let marked = r.input.iter().filter(|&&b| b).count();
    assert!(
        marked > visible / 2 && marked < input.len(),
        "{marked} marked, {visible} visible"
    );
    assert!(r.candidates[0].is_none());
    assert!(r.candidates[1].as_ref().unwrap().iter().all(|&b| b));
    // A wrong-length mask file is a clear error.
    std::fs::write(dir.path().join("candidate_1_mask.txt"), "1\n0\n").unwrap();
    let e = p.run_quiet(Stage::Regions).unwrap_err().to_string();
    assert!(
        e.contains("candidate_1_mask.txt") && e.contains("2 entries"),
        "{e}"
    );
}

#[test]
fn regions_command_protocol_end_to_end() {
    let mesh = read_mesh(Path::new(MUG)).unwrap();
    let (partial, _) = scan_mesh(&mesh, 3);
    let mut params = fast_params();
    params.generate.scales = vec![0.3, 0.9];
    let job_dir = tempfile::tempdir().unwrap();
    params.regions.method = RegionMethod::Command(CommandParams {
        program: PathBuf::from(EXAMPLE),
        args: vec!["--mode".into(), "regions".into()],
        timeout_s: 60.0,
        job_dir: Some(job_dir.path().to_path_buf()),
        images: false,
    });
    let mut p = pipeline(partial, Category::Mug, "pour water", params);
    p.run_quiet(Stage::Regions).unwrap();
    // The job it saw, and the mask it drew in the depth camera, projected onto the input.
    let job: serde_json::Value =
        serde_json::from_slice(&std::fs::read(job_dir.path().join("job.json")).unwrap()).unwrap();
    assert_eq!(job["format"], "tosc-regions-job");
    assert_eq!(job["candidates"].as_array().unwrap().len(), 2);
    assert!(job_dir.path().join("input_mask.png").is_file());
    let r = p.regions_output().unwrap();
    let input = &p.input_output().unwrap().cloud;
    let marked: Vec<usize> = (0..input.len()).filter(|&i| r.input[i]).collect();
    assert!(
        !marked.is_empty() && marked.len() < input.len() / 2,
        "{} of {} marked",
        marked.len(),
        input.len()
    );
    // The nearest third of the depth range: marked points are nearer the camera.
    let eye = p.depth_output().unwrap().camera.pose.position;
    let dist = |i: usize| {
        let q = input.positions[i];
        ((q[0] - eye[0]).powi(2) + (q[1] - eye[1]).powi(2) + (q[2] - eye[2]).powi(2)).sqrt()
    };
    let mean = |idx: &[usize]| idx.iter().map(|&i| dist(i)).sum::<f32>() / idx.len() as f32;
    let rest: Vec<usize> = (0..input.len()).filter(|&i| !r.input[i]).collect();
    assert!(mean(&marked) < mean(&rest));
    // A failing program names itself and leaves the earlier stages standing.
    if let RegionMethod::Command(c) = &mut p.params.regions.method {
        c.args = vec!["--mode".into(), "regions-fail".into()];
        c.job_dir = None;
    }
    let e = p.run_quiet(Stage::Regions).unwrap_err();
    assert_eq!(e.stage, Stage::Regions);
    let text = e.to_string();
    assert!(
        text.contains("regions program") && text.contains("status"),
        "{text}"
    );
    assert!(p.generate_output().is_some() && p.regions_output().is_none());
}

#[test]
fn worker_reports_each_stage_and_cancels() {
    let mesh = read_mesh(Path::new(BOTTLE)).unwrap();
    let (partial, _) = scan_mesh(&mesh, 7);
    let p = pipeline(partial, Category::Bottle, "hold", fast_params());
    let w = Worker::spawn(p, Stage::Fuse);
    let mut finished = Vec::new();
    for e in w.events() {
        if let Event::Finished { stage, cached, .. } = e {
            assert!(!cached);
            finished.push(stage);
        }
    }
    let (p, r) = w.join();
    r.unwrap();
    assert_eq!(finished, Stage::ALL[..7].to_vec());
    let mut p = p.unwrap();

    // Cancelled before it starts: the first stage to compute reports it.
    p.params.generate.scales = vec![0.5];
    let w = Worker::spawn(p, Stage::Fuse);
    w.cancel();
    let (p, r) = w.join();
    let err = r.unwrap_err();
    assert!(matches!(*err.source, StageError::Cancelled), "{err}");
    assert!(p.unwrap().depth_output().is_some());
}

#[test]
fn session_replay_is_bit_identical() {
    let mesh = read_mesh(Path::new(MUG)).unwrap();
    let (partial, _) = scan_mesh(&mesh, 8);
    let dir = tempfile::tempdir().unwrap();
    let input_path = dir.path().join("scan.ply");
    write_cloud(&input_path, &partial).unwrap();
    let cloud = tosc::cloud::io::read_cloud(&input_path).unwrap();
    let mut params = fast_params();
    params.seed = 11;
    params.align.icp.w_task = 2.0;
    let mut p = pipeline(cloud, Category::Mug, "pour water", params);
    let err = p.run_quiet(Stage::Restore).unwrap_err();
    assert_eq!(err.stage, Stage::Score);
    let session_path = dir.path().join("sessions").join("run.json");
    std::fs::create_dir_all(session_path.parent().unwrap()).unwrap();
    let s = Session::record(&p, &input_path, None, 1.0, Stage::Restore, &session_path).unwrap();
    assert_eq!(s.input.path, PathBuf::from("../scan.ply"));
    assert_eq!(s.results.len(), 7);
    s.save(&session_path).unwrap();
    let loaded = Session::load(&session_path).unwrap();
    assert_eq!(loaded, s);
    let r = loaded.replay(&session_path, None, None).unwrap();
    assert!(r.identical(), "mismatched {:?}", r.mismatched);
    assert_eq!(r.matched.len(), 7);
    assert_eq!(
        r.pipeline.fuse_output().unwrap(),
        p.fuse_output().unwrap(),
        "bit-identical fused candidates"
    );
    // A changed input is refused.
    let mut other = partial.clone();
    other.positions[0][0] += 1e-3;
    write_cloud(&input_path, &other).unwrap();
    let e = loaded
        .replay(&session_path, None, None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("SHA-256"), "{e}");
}

#[test]
fn cli_run_and_replay_on_the_bundled_sample() {
    let root = env!("CARGO_MANIFEST_DIR");
    let dir = tempfile::tempdir().unwrap();
    let session = dir.path().join("s.json");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_tosc"))
        .current_dir(root)
        .args([
            "run",
            "assets/samples/pybullet_mug_partial.ply",
            "--category",
            "mug",
            "--task",
            "pour water from the mug",
            "--scales",
            "0.3,0.9",
            "--json",
            "--session",
        ])
        .arg(&session)
        .arg("-o")
        .arg(dir.path().join("out"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let c = v["candidates"].as_array().unwrap();
    assert_eq!(c.len(), 2);
    assert_eq!(c[1]["scale"].as_f64().unwrap() as f32, 0.9);
    // The shipped DAE scores every candidate, so the run goes through to the restoration.
    assert!(v["stopped"].is_null(), "{}", v["stopped"]);
    let chosen = v["chosen"].as_u64().unwrap() as usize;
    assert!(chosen < c.len());
    // Scored in the fitted prior's canonical frame, the real mug's candidates look like the
    // mugs the DAE learned (in the scan's own pose they all scored ≈ 0.0003).
    for cand in c {
        let p = cand["plausibility"].as_f64().unwrap();
        assert!(p.is_finite() && p > 0.5, "{p}");
    }
    for f in [
        "restored.ply",
        "input.ply",
        "candidate_1_fused.ply",
        "candidate_0_aligned.ply",
        "depth.png",
        "report.json",
    ] {
        assert!(dir.path().join("out").join(f).is_file(), "{f}");
    }
    let fused = tosc::cloud::io::read_cloud(&dir.path().join("out/candidate_1_fused.ply")).unwrap();
    assert!(fused.mask("observed").is_some() && fused.mask("task").is_some());
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_tosc"))
        .arg("replay")
        .arg(&session)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("identical"));
}

/// The example session in `sessions/` still replays bit for bit with this code and the
/// shipped DAE (a change that moves any stage's result must re-record it:
/// `tosc run assets/samples/pybullet_mug_partial.ply --category mug --task "pour water
/// from the mug" --sensor assets/samples/pybullet_mug_scan.json --session
/// sessions/mug_pour.json`).
///
/// On the CPU class it was recorded on (`machine` in the file) it replays bit for bit; on
/// another, tract's kernels round the model's stages (score, restore) differently in the
/// last bits, so there every earlier stage must still be identical and only those two may
/// differ (the replay says so).
#[test]
fn the_example_session_replays() {
    let root = env!("CARGO_MANIFEST_DIR");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_tosc"))
        .current_dir(root)
        .args(["replay", "sessions/mug_pour.json"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    let session: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(format!("{root}/sessions/mug_pour.json")).unwrap(),
    )
    .unwrap();
    let recorded_on = session["machine"]
        .as_str()
        .expect("the example records its CPU class");
    if recorded_on == tosc::session::machine_class() {
        assert!(out.status.success(), "{stderr}");
        assert!(stderr.contains("identical"), "{stderr}");
    } else {
        // The note appears only when the model's stages alone differ, on another CPU class.
        assert!(
            out.status.success() || stderr.contains("(recorded on a"),
            "{stderr}"
        );
    }
}

/// The README's mug seen from its scan camera (`assets/samples/pybullet_mug_scan.json`):
/// from the depth view's estimated viewpoint, near the horizon, every template fits
/// upside down (its closed bottom where the mug is open); with the sensor's position the
/// prior stands upright, along the mesh's +z, and lies closer to the ground truth.
#[test]
fn the_sensor_turns_the_readme_mug_upright() {
    let root = env!("CARGO_MANIFEST_DIR");
    let cloud = tosc::cloud::io::read_cloud(Path::new(&format!(
        "{root}/assets/samples/pybullet_mug_partial.ply"
    )))
    .unwrap();
    let truth = tosc::cloud::io::read_cloud(Path::new(&format!(
        "{root}/assets/samples/pybullet_mug_complete.npy"
    )))
    .unwrap();
    let scan: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(format!("{root}/assets/samples/pybullet_mug_scan.json")).unwrap(),
    )
    .unwrap();
    let sensor: [f32; 3] =
        serde_json::from_value(scan["camera"]["pose"]["position"].clone()).unwrap();
    let fit = |sensor: Option<[f32; 3]>| {
        let mut params = PipelineParams::default();
        params.generate.generator = GeneratorSpec::Prior(PriorParams {
            sensor,
            ..PriorParams::default()
        });
        let mut p = pipeline(
            cloud.clone(),
            Category::Mug,
            "pour water from the mug",
            params,
        );
        p.run_quiet(Stage::Generate).unwrap();
        p.generate_output().unwrap().prior.clone().unwrap()
    };
    let (estimated, seen) = (fit(None), fit(Some(sensor)));
    let up = seen.up();
    assert!(up[2] > 0.95, "up {up:?}");
    let cd = |prior: &tosc::generate::prior::FittedPrior| {
        chamfer_l2(&prior.cloud.positions, &truth.positions).unwrap()
    };
    let (before, after) = (cd(&estimated), cd(&seen));
    eprintln!(
        "prior up {:?} -> {up:?}; CD-l2 to the ground truth {:.3e} -> {after:.3e} ({:.2}x)",
        estimated.up(),
        before,
        before / after
    );
    assert!(after < 0.7 * before, "{before:.3e} -> {after:.3e}");
}

/// The README's main job: the virtual scan of the YCB test split's mug
/// (`assets/samples/ycb_025_mug_*`, `scripts/ycb_sample.sh`) with its scan camera. The
/// restored shape stands upright (+y, the mesh's frame) and is far closer to the truth
/// than the scan, in metres (`docs/evaluation.md`'s protocol).
#[test]
fn the_readme_main_job_restores_the_ycb_mug() {
    let root = env!("CARGO_MANIFEST_DIR");
    let read = |f: &str| {
        tosc::cloud::io::read_cloud(Path::new(&format!("{root}/assets/samples/{f}"))).unwrap()
    };
    let (cloud, truth) = (
        read("ycb_025_mug_partial.ply"),
        read("ycb_025_mug_complete.npy"),
    );
    let scan: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(format!("{root}/assets/samples/ycb_025_mug_scan.json")).unwrap(),
    )
    .unwrap();
    let sensor: [f32; 3] =
        serde_json::from_value(scan["camera"]["pose"]["position"].clone()).unwrap();
    let mut params = PipelineParams::default();
    params.generate.generator = GeneratorSpec::Prior(PriorParams {
        sensor: Some(sensor),
        ..PriorParams::default()
    });
    let dae = tosc::models::Dae::load_default().expect("the shipped DAE");
    let mut p = Pipeline::new(params, Some(Arc::new(dae)));
    p.set_input(PipelineInput {
        cloud: cloud.clone(),
        category: Category::Mug.into(),
        task: "pour water from the mug".into(),
    });
    p.run_quiet(Stage::Restore).unwrap();
    let up = p.generate_output().unwrap().prior.as_ref().unwrap().up();
    assert!(up[1] > 0.95, "up {up:?}");
    let restored = &p.restore_output().unwrap().restored.positions;
    let (before, after) = (
        chamfer_l2(&cloud.positions, &truth.positions).unwrap(),
        chamfer_l2(restored, &truth.positions).unwrap(),
    );
    eprintln!(
        "CD-l2 (m^2) scan {before:.3e} -> restored {after:.3e} ({:.1}x)",
        before / after
    );
    assert!(after < 0.25 * before, "{before:.3e} -> {after:.3e}");
}
