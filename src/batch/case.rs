//! One case of a batch: the pipeline under a time limit, its session, figures against the
//! truth, thumbnails and recording. Whatever fails is written into the case's report; the
//! batch goes on.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use super::{
    BatchParams, CaseError, CaseReport, CaseSpec, Figures, GraspFigures, GraspSetFigures,
    IcpFigures, Models, ReferenceFigures, RrdMode, StageTime, Status, TruthFigures, case_dir,
};
use crate::cloud::PointCloud;
use crate::cloud::io::{Geometry, read_geometry};
use crate::generate::{FittedPrior, GeneratorSpec};
use crate::geom::metrics::{MetricsParams, Normalize, completion_metrics};
use crate::grasp::{ObjectShape, summarise};
use crate::hand::{GraspFile, load_hand};
use crate::pipeline::grasp::{GraspObject, GraspOrigin, ObjectKind, evaluate_grasps};
use crate::pipeline::{Event, Pipeline, PipelineInput, Stage, view};
use crate::record::{APP_ID, Recorder, Sink, StageLogger};
use crate::render::camera::CameraSpec;
use crate::render::color::ColorBy;
use crate::render::scene::{SceneOptions, Style, compose};
use crate::render::{Edl, Offscreen, Preset, View};
use crate::session::Session;
use crate::shapes::CategoryPrompt;

/// Points sampled on a mesh given as the truth (the evaluation's dense ground truth).
const TRUTH_POINTS: usize = 16_384;
/// Thumbnail size, pixels.
const THUMB: (u32, u32) = (240, 180);

/// The key of a case: its fields, the bytes of every file it reads (not their paths) and
/// the parameters.
#[must_use]
pub fn key(spec: &CaseSpec, params: &BatchParams) -> String {
    let bytes = |p: &Option<PathBuf>| -> Vec<u8> {
        p.as_ref()
            .and_then(|p| std::fs::read(p).ok())
            .map(|b| crate::base::key_of(&[&b]).to_vec())
            .unwrap_or_default()
    };
    // The case's fields but not where its files are: a moved run directory resumes.
    let fields = crate::base::json_bytes(&CaseSpec {
        input: PathBuf::new(),
        object: spec.object.as_ref().map(|_| PathBuf::new()),
        truth: spec.truth.as_ref().map(|_| PathBuf::new()),
        reference_grasps: spec.reference_grasps.as_ref().map(|_| PathBuf::new()),
        ..spec.clone()
    });
    let (input, object, truth) = (
        bytes(&Some(spec.input.clone())),
        bytes(&spec.object),
        bytes(&spec.truth),
    );
    let reference = bytes(&spec.reference_grasps);
    let run = crate::base::json_bytes(params);
    let mut parts: Vec<&[u8]> = vec![
        b"tosc-batch-case-1",
        env!("CARGO_PKG_VERSION").as_bytes(),
        &fields,
        &input,
        &object,
        &truth,
        &run,
    ];
    // Only where there are reference grasps: other cases keep the keys they had.
    if spec.reference_grasps.is_some() {
        parts.push(&reference);
    }
    let k = crate::base::key_of(&parts);
    crate::base::hex(&k)
}

/// A batch worker's state kept between its cases: the offscreen renderer, made on first
/// use.
#[derive(Default)]
pub struct Worker {
    offscreen: Renderer,
}

/// The worker's renderer.
#[derive(Default)]
enum Renderer {
    /// Not needed yet.
    #[default]
    Untried,
    /// Ready.
    Ready(Box<Offscreen>),
    /// It could not start (logged once); no thumbnails.
    Unavailable,
}

/// What the pipeline part of a case left.
struct Ran {
    pipeline: Option<Pipeline>,
    stages: Vec<StageTime>,
    status: Status,
    error: Option<CaseError>,
}

impl Worker {
    /// Runs `spec` into `cases/ID/` of `run_dir`. Never fails: what goes wrong is in the
    /// report.
    pub fn run(
        &mut self,
        spec: &CaseSpec,
        key: &str,
        params: &BatchParams,
        models: &Models,
        run_dir: &Path,
        cancel: &AtomicBool,
    ) -> CaseReport {
        let t0 = Instant::now();
        let dir = case_dir(run_dir, &spec.id);
        let mut files = Vec::new();
        let mut figures = Figures::default();
        let ran = match std::fs::create_dir_all(&dir) {
            Ok(()) => Self::run_pipeline(spec, params, models, &dir, cancel, &mut files),
            Err(e) => Ran {
                pipeline: None,
                stages: Vec::new(),
                status: Status::Failed,
                error: Some(CaseError {
                    stage: None,
                    message: format!("{}: {e}", dir.display()),
                }),
            },
        };
        let mut error = ran.error;
        if let Some(p) = &ran.pipeline {
            figures = pipeline_figures(p, spec);
            match truth_figures(p, spec, params.scale) {
                Ok(t) => figures.truth = t,
                Err(message) if error.is_none() => {
                    error = Some(CaseError {
                        stage: None,
                        message,
                    });
                }
                Err(message) => tracing::warn!("{}: {message}", spec.id),
            }
            if let Some(g) = p.grasp_output() {
                match g.write_json(&dir.join("grasps.json")) {
                    Ok(()) => files.push("grasps.json".into()),
                    Err(e) => tracing::warn!("{}: {e}", spec.id),
                }
            }
            if let Some(path) = &spec.reference_grasps {
                match reference_figures(p, spec, path, params) {
                    Ok(r) => figures.reference = Some(r),
                    // Not a failure of the case: ours stand; the comparison says why not.
                    Err(note) => {
                        tracing::warn!("{}: reference grasps: {note}", spec.id);
                        figures.reference_note = Some(note);
                    }
                }
            }
            if params.thumbnails {
                files.extend(self.thumbnails(p, &figures, &dir));
            }
        }
        let status = if ran.status == Status::Ok && error.is_some() {
            Status::Failed
        } else {
            ran.status
        };
        CaseReport {
            id: spec.id.clone(),
            key: key.to_owned(),
            spec: spec.clone(),
            status,
            error,
            seconds: t0.elapsed().as_secs_f64(),
            time_limit_s: params.time_limit_s,
            stages: ran.stages,
            figures,
            flags: Vec::new(),
            files,
        }
    }

    #[allow(clippy::too_many_lines)] // read, configure, run under the limit, record, save
    fn run_pipeline(
        spec: &CaseSpec,
        params: &BatchParams,
        models: &Models,
        dir: &Path,
        cancel: &AtomicBool,
        files: &mut Vec<String>,
    ) -> Ran {
        let fail = |stage: Option<&str>, message: String| Ran {
            pipeline: None,
            stages: Vec::new(),
            status: Status::Failed,
            error: Some(CaseError {
                stage: stage.map(str::to_owned),
                message,
            }),
        };
        let Some(category) = spec.category.clone().or_else(|| params.category.clone()) else {
            return fail(
                None,
                format!(
                    "{}: no category (give one in a sidecar, the manifest or --category)",
                    spec.input.display()
                ),
            );
        };
        let category: CategoryPrompt = match category.parse() {
            Ok(c) => c,
            Err(e) => return fail(None, format!("{}: {e}", spec.input.display())),
        };
        let mut p = params.pipeline.clone();
        let cloud = match read_geometry(&spec.input) {
            Ok(mut g) => {
                if (params.scale - 1.0).abs() > f32::EPSILON {
                    g.scale(params.scale);
                }
                match g {
                    Geometry::Cloud(c) => c,
                    Geometry::Mesh(m) => {
                        match crate::geom::sampling::sample_mesh(&m, p.input.points.max(1), p.seed)
                        {
                            Ok(c) => c,
                            Err(e) => {
                                return fail(
                                    None,
                                    format!("cannot sample the mesh {}: {e}", spec.input.display()),
                                );
                            }
                        }
                    }
                }
            }
            Err(e) => return fail(None, e.to_string()),
        };
        if let (Some(s), GeneratorSpec::Prior(prior)) = (spec.sensor, &mut p.generate.generator) {
            prior.sensor = Some(s.map(|v| v * params.scale));
        }
        let until = if params.grasps > 0 {
            p.grasp.k = params.grasps;
            Stage::Grasp
        } else {
            Stage::Restore
        };
        let mut pipeline = Pipeline::new(p, models.shape.clone());
        pipeline.set_input(PipelineInput {
            cloud,
            category,
            task: if spec.task.is_empty() {
                params.task.clone().unwrap_or_default()
            } else {
                spec.task.clone()
            },
        });
        if params.grasps > 0 {
            pipeline.set_grasp_model(models.grasp.clone());
            if let Some(path) = &spec.object {
                let object = read_geometry(path)
                    .map_err(|e| e.to_string())
                    .and_then(|g| match g {
                        Geometry::Mesh(mut m) => {
                            if (params.scale - 1.0).abs() > f32::EPSILON {
                                m.scale(params.scale);
                            }
                            GraspObject::new(m, path.display().to_string())
                                .map_err(|e| format!("object {}: {e}", path.display()))
                        }
                        Geometry::Cloud(_) => Err(format!(
                            "object {}: holds points but no triangles",
                            path.display()
                        )),
                    });
                match object {
                    Ok(o) => pipeline.set_object(Some(Arc::new(o))),
                    Err(message) => return fail(None, message),
                }
            }
        }
        let rec = match params.rrd {
            RrdMode::PerCase => match Recorder::new(APP_ID, &Sink::file(dir.join("case.rrd"))) {
                Ok(r) => r,
                Err(e) => {
                    tracing::warn!("{}: no recording: {e}", spec.id);
                    Recorder::disabled()
                }
            },
            RrdMode::None => Recorder::disabled(),
        };
        let stop = AtomicBool::new(false);
        let timed_out = AtomicBool::new(false);
        let mut stages = Vec::new();
        let mut logger = StageLogger::new();
        let (done_tx, done_rx) = std::sync::mpsc::channel::<()>();
        let result = std::thread::scope(|scope| {
            // The watchdog: the batch's cancel and the case's time limit both stop the
            // pipeline at its next check.
            let limit = params.time_limit_s.map(Duration::from_secs_f64);
            let (stop, timed_out) = (&stop, &timed_out);
            scope.spawn(move || {
                let start = Instant::now();
                loop {
                    match done_rx.recv_timeout(Duration::from_millis(50)) {
                        Ok(()) | Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => return,
                        Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
                    }
                    if cancel.load(Ordering::Relaxed) {
                        stop.store(true, Ordering::Relaxed);
                    }
                    if limit.is_some_and(|l| start.elapsed() >= l) {
                        timed_out.store(true, Ordering::Relaxed);
                        stop.store(true, Ordering::Relaxed);
                        return;
                    }
                }
            });
            let r = pipeline.run(until, stop, &mut |e| {
                if let Event::Finished {
                    stage,
                    seconds,
                    result,
                    ..
                } = e
                {
                    if let Err(err) = logger.log(&rec, &result) {
                        tracing::warn!("recording stage {stage}: {err}");
                    }
                    stages.push(StageTime {
                        stage: stage.name().to_owned(),
                        seconds,
                    });
                }
            });
            let _ = done_tx.send(()); // the watchdog may have returned already
            r
        });
        let (status, error) = match result {
            Ok(()) => (Status::Ok, None),
            Err(e) => {
                let status = if timed_out.load(Ordering::Relaxed) && e.source.is_cancelled() {
                    Status::TimedOut
                } else {
                    Status::Failed
                };
                let message = if status == Status::TimedOut {
                    format!(
                        "{}: time limit of {:.0} s reached at stage {}",
                        spec.input.display(),
                        params.time_limit_s.unwrap_or(0.0),
                        e.stage
                    )
                } else {
                    format!("{}: {e}", spec.input.display())
                };
                (
                    status,
                    Some(CaseError {
                        stage: Some(e.stage.name().to_owned()),
                        message,
                    }),
                )
            }
        };
        if rec.is_enabled() {
            if status == Status::Ok {
                let s = rec.finish();
                match s.file_error {
                    None => files.push("case.rrd".into()),
                    Some(e) => tracing::warn!("{}: recording: {e}", spec.id),
                }
            } else if let Some(part) = rec.abandon() {
                tracing::debug!(
                    "{}: the failed case's recording stays at {}",
                    spec.id,
                    part.display()
                );
            }
        }
        let session_path = dir.join("session.json");
        let recorded = Session::record(
            &pipeline,
            &spec.input,
            if params.grasps > 0 {
                spec.object.as_deref()
            } else {
                None
            },
            params.scale,
            until,
            &session_path,
        )
        .and_then(|s| s.save(&session_path));
        match recorded {
            Ok(()) => files.push("session.json".into()),
            Err(e) => tracing::warn!("{}: no session: {e}", spec.id),
        }
        Ran {
            pipeline: Some(pipeline),
            stages,
            status,
            error,
        }
    }

    /// `input.png`, `restored.png` (task regions coloured), `grasp_best.png`,
    /// `grasp_worst.png`: what exists of them. A renderer that cannot start is logged once
    /// and the batch goes on without thumbnails.
    fn thumbnails(&mut self, p: &Pipeline, figures: &Figures, dir: &Path) -> Vec<String> {
        if matches!(self.offscreen, Renderer::Untried) {
            // A batch renders without end: not on lavapipe, which keeps memory per frame.
            let gpu = crate::render::Gpu::headless_long_running();
            self.offscreen = match gpu.and_then(Offscreen::with_gpu) {
                Ok(o) => Renderer::Ready(Box::new(o)),
                Err(e) => {
                    tracing::warn!("no thumbnails: {e}");
                    Renderer::Unavailable
                }
            };
        }
        let Renderer::Ready(off) = &mut self.offscreen else {
            return Vec::new();
        };
        let mut out = Vec::new();
        let mut shoot =
            |name: &str, geometries: Vec<Geometry>, color_by: Option<ColorBy>| match render(
                off,
                &geometries,
                color_by,
                &dir.join(name),
            ) {
                Ok(()) => out.push(name.to_owned()),
                Err(e) => tracing::warn!("thumbnail {name}: {e}"),
            };
        let task = || Some(ColorBy::Attribute(crate::cloud::TASK.to_owned()));
        let regions = p.regions_output();
        if let Some(i) = p.input_output() {
            let c = view::input_cloud(i, regions);
            let by = c.mask(crate::cloud::TASK).is_some().then(task).flatten();
            shoot("input.png", vec![Geometry::Cloud(c)], by);
        }
        if let Some(r) = p.restore_output() {
            let c = r.restored.clone();
            let by = c.mask(crate::cloud::TASK).is_some().then(task).flatten();
            shoot("restored.png", vec![Geometry::Cloud(c)], by);
        }
        if let (Some(g), Some(gf)) = (p.grasp_output(), &figures.grasps) {
            for (name, pick) in [("grasp_best.png", gf.best), ("grasp_worst.png", gf.worst)] {
                let Some(gr) = pick.and_then(|i| g.grasps.get(i)) else {
                    continue;
                };
                match g.hand.posed_mesh(&gr.vector) {
                    Ok(hand) => shoot(
                        name,
                        vec![
                            Geometry::Cloud(PointCloud::from_positions(g.shape.positions.clone())),
                            Geometry::Mesh(hand),
                        ],
                        None,
                    ),
                    Err(e) => tracing::warn!("thumbnail {name}: {e}"),
                }
            }
        }
        out
    }
}

fn render(
    off: &mut Offscreen,
    geometries: &[Geometry],
    color_by: Option<ColorBy>,
    path: &Path,
) -> Result<(), String> {
    let options = SceneOptions {
        color_by,
        style: Style::default(),
        grid: false,
        axes: false,
    };
    let composed = compose(geometries, &options).map_err(|e| e.to_string())?;
    let bounds = composed.bounds.ok_or("nothing to draw")?;
    let camera = CameraSpec::Preset(Preset::Iso).resolve(&bounds, THUMB.0, THUMB.1);
    off.renderer.clear();
    for item in &composed.items {
        off.add(item);
    }
    let image = off
        .render(&View {
            camera,
            background: [255, 255, 255, 255],
            edl: Some(Edl::default()),
        })
        .map_err(|e| e.to_string())?;
    image.write_png(path).map_err(|e| e.to_string())
}

/// Figures that need no truth.
fn pipeline_figures(p: &Pipeline, spec: &CaseSpec) -> Figures {
    let fitted = p.generate_output().and_then(|g| g.prior.as_ref());
    let prior_up = fitted
        .filter(|f| {
            f.category
                .is_some_and(crate::shapes::Category::rests_upright)
        })
        .map(FittedPrior::up);
    let prior_up_angle_deg = prior_up.zip(spec.up).map(|(a, b)| {
        let dot = f64::from(a[0] * b[0] + a[1] * b[1] + a[2] * b[2]).clamp(-1.0, 1.0);
        dot.acos().to_degrees()
    });
    let scores = p.score_output();
    let grasps = p.grasp_output().map(|g| {
        let flow: Vec<(usize, &crate::grasp::GraspMetrics)> = g
            .grasps
            .iter()
            .enumerate()
            .filter(|(_, gr)| gr.origin == GraspOrigin::FlowGrasp)
            .map(|(i, gr)| (i, &gr.metrics))
            .collect();
        let best = flow
            .iter()
            .filter(|(_, m)| m.contact)
            .min_by(|a, b| {
                a.1.penetration_depth_cm
                    .total_cmp(&b.1.penetration_depth_cm)
            })
            .map(|(i, _)| *i);
        let worst = flow
            .iter()
            .max_by(|a, b| {
                // Out of contact is worst; then the deepest.
                (!a.1.contact, a.1.penetration_depth_cm)
                    .partial_cmp(&(!b.1.contact, b.1.penetration_depth_cm))
                    .unwrap_or(std::cmp::Ordering::Equal)
            })
            .map(|(i, _)| *i);
        GraspFigures {
            count: g.summary.grasps,
            against: match g.against {
                ObjectKind::Mesh => "mesh".into(),
                ObjectKind::Cloud => "restored".into(),
            },
            depth_cm: f64::from(g.summary.mean_penetration_depth_cm),
            volume_cm3: f64::from(g.summary.mean_penetration_volume_cm3),
            contact_percent: f64::from(g.summary.contact_ratio_percent),
            displacement_cm: g.summary.mean_displacement_cm.map(f64::from),
            success_percent: g.summary.six_direction_success_percent.map(f64::from),
            best,
            worst,
        }
    });
    Figures {
        input_points: p.input_output().map(|i| i.cloud.len()),
        prior: fitted.map(FittedPrior::describe),
        prior_up,
        prior_up_angle_deg,
        task_parts: p
            .regions_output()
            .map(|r| r.parts.clone())
            .unwrap_or_default(),
        plausibility: scores
            .map(|s| s.evaluations.iter().map(|e| e.plausibility).collect())
            .unwrap_or_default(),
        logits: scores
            .map(|s| s.kl_terms.iter().map(|t| t.iter().sum()).collect())
            .unwrap_or_default(),
        chosen: p.restore_output().map(|r| r.chosen),
        icp: p
            .align_output()
            .map(|a| {
                a.candidates
                    .iter()
                    .map(|c| IcpFigures {
                        scale: c.refine.transform.scale,
                        rmse_mm: c.refine.rmse * 1e3,
                        task_rmse_mm: c.refine.task_rmse.map(|t| t * 1e3),
                        iterations: c.refine.iterations,
                        converged: c.refine.converged
                            || c.refine.refinement.as_ref().is_some_and(|r| r.converged),
                    })
                    .collect()
            })
            .unwrap_or_default(),
        truth: None,
        grasps,
        reference: None,
        reference_note: None,
    }
}

/// Our `FlowGrasp` grasps and the case's reference grasps, measured the same way (the
/// grasp stage's metric parameters, no simulation) against the same object: the case's
/// mesh, else its ground truth. The reference's vectors are taken as physical, in the
/// frame of that object (as the reference's sampler writes them for its `complete.npy`).
fn reference_figures(
    p: &Pipeline,
    spec: &CaseSpec,
    path: &Path,
    params: &BatchParams,
) -> Result<ReferenceFigures, String> {
    let g = p
        .grasp_output()
        .ok_or("no grasps of ours to compare with (run the batch with --grasps K)")?;
    let (against, object_path) = match (&spec.object, &spec.truth) {
        (Some(o), _) => ("mesh", o),
        (None, Some(t)) => ("truth", t),
        (None, None) => {
            return Err("the case has neither an object mesh nor a ground truth to \
                        measure both sets on"
                .into());
        }
    };
    let mut geometry = read_geometry(object_path).map_err(|e| e.to_string())?;
    if (params.scale - 1.0).abs() > f32::EPSILON {
        geometry.scale(params.scale);
    }
    let object = match geometry {
        Geometry::Mesh(m) => ObjectShape::from_mesh(&m),
        Geometry::Cloud(c) => ObjectShape::from_cloud(&c),
    }
    .map_err(|e| format!("{}: {e}", object_path.display()))?;
    let hand_spec = params.reference_hand.as_deref().unwrap_or("shadow");
    let hand = load_hand(hand_spec).map_err(|e| e.to_string())?;
    let file = GraspFile::read(path).map_err(|e| e.to_string())?;
    let theirs = file.physical(hand.as_ref(), false).map_err(|e| {
        let hint = if hand_spec == "shadow" && file.vectors.first().is_some_and(|v| v.len() == 61) {
            " (61 values are the reference's MANO layout: give --reference-hand mano:FILE.npz, \
             docs/hands.md)"
        } else {
            ""
        };
        format!("{}: {e}{hint}", path.display())
    })?;
    let metric = &params.pipeline.grasp.metrics;
    let figures = |m: &[crate::grasp::GraspMetrics]| {
        let s = summarise(m);
        GraspSetFigures {
            count: m.len(),
            depth_cm: f64::from(s.mean_penetration_depth_cm),
            volume_cm3: f64::from(s.mean_penetration_volume_cm3),
            contact_percent: f64::from(s.contact_ratio_percent),
        }
    };
    // The grasp stage's own evaluation, so both sets are measured as ours were.
    let measure = |hand: &dyn crate::hand::HandModel, xs: &[Vec<f32>]| {
        evaluate_grasps(hand, &object, xs, GraspOrigin::FlowGrasp, metric, None)
            .map(|e| figures(&e.into_iter().map(|e| e.metrics).collect::<Vec<_>>()))
            .map_err(|e| e.to_string())
    };
    // Against the case's mesh the grasp stage has measured ours already, the same way.
    let ours = if against == "mesh" && g.against == ObjectKind::Mesh {
        figures(&g.flow_metrics())
    } else {
        let vectors: Vec<Vec<f32>> = g
            .grasps
            .iter()
            .filter(|gr| gr.origin == GraspOrigin::FlowGrasp)
            .map(|gr| gr.vector.clone())
            .collect();
        measure(g.hand.as_ref(), &vectors).map_err(|e| format!("our grasps: {e}"))?
    };
    Ok(ReferenceFigures {
        against: against.to_owned(),
        hand: hand.name().to_owned(),
        ours,
        reference: measure(hand.as_ref(), &theirs)
            .map_err(|e| format!("{}: {e}", path.display()))?,
    })
}

/// Figures against the truth (`spec.truth`, else the object mesh), in metres.
fn truth_figures(
    p: &Pipeline,
    spec: &CaseSpec,
    scale: f32,
) -> Result<Option<TruthFigures>, String> {
    let Some(path) = spec.truth.as_ref().or(spec.object.as_ref()) else {
        return Ok(None);
    };
    let Some(input) = p.input_output() else {
        return Ok(None);
    };
    let mut g = read_geometry(path).map_err(|e| format!("truth: {e}"))?;
    if (scale - 1.0).abs() > f32::EPSILON {
        g.scale(scale);
    }
    let truth = match g {
        Geometry::Cloud(c) => c.positions,
        Geometry::Mesh(m) => {
            crate::geom::sampling::sample_mesh(&m, TRUTH_POINTS, 0)
                .map_err(|e| format!("truth {}: {e}", path.display()))?
                .positions
        }
    };
    let params = MetricsParams {
        normalize: Normalize::None,
        ..MetricsParams::default()
    };
    let cd = |pred: &[[f32; 3]]| {
        completion_metrics(pred, &truth, &params)
            .map_err(|e| format!("truth {}: {e}", path.display()))
    };
    let candidates = p
        .fuse_output()
        .map(|f| {
            f.candidates
                .iter()
                .map(|c| cd(&c.positions).map(|m| m.cd_l2))
                .collect::<Result<Vec<_>, _>>()
        })
        .transpose()?
        .unwrap_or_default();
    let restored = p
        .restore_output()
        .map(|r| cd(&r.restored.positions))
        .transpose()?;
    Ok(Some(TruthFigures {
        truth_points: truth.len(),
        input_cd_l2: cd(&input.cloud.positions)?.cd_l2,
        restored_cd_l2: restored.as_ref().map(|m| m.cd_l2),
        restored_fscore: restored.as_ref().map(|m| m.fscore),
        closest: candidates
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1))
            .map(|(i, _)| i),
        candidates_cd_l2: candidates,
    }))
}
