//! `tosc synth --category C --seed S -o DIR` and `tosc scan MESH --views V --seed S -o DIR`:
//! procedural objects with part labels, and virtual partial scans (OakInk-PartialPC recipe).

use std::path::{Path, PathBuf};

use anyhow::Context;
use std::fmt::Write as _;

use clap::Args;
use serde::Serialize;

use super::GlobalArgs;
use super::common::{RecordArgs, emit, finish_recording, load_mesh, progress};
use crate::cloud::Attribute;
use crate::cloud::io::{self, atomic_write};
use crate::geom::depth::write_depth;
use crate::geom::sampling::sample_mesh;
use crate::record::{color_by_parts, paths};
use crate::render::color::{ColorBy, MESH_DEFAULT};
use crate::shapes::{self, Category, ScanParams, TaskParts, task_parts};

/// Arguments of `tosc synth`.
#[derive(Debug, Args)]
pub struct SynthArgs {
    /// Object category (`tosc synth --list` names them).
    #[arg(long, required_unless_present = "list")]
    pub category: Option<Category>,
    /// Seed of the shape parameters (the same seed gives the same mesh).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// A task sentence: adds a `task` mask of the parts the category's lexicon picks.
    #[arg(long)]
    pub task: Option<String>,
    /// Points of the sampled complete cloud.
    #[arg(short, default_value_t = 16384)]
    pub n: usize,
    /// List the categories with their parts, and exit.
    #[arg(long)]
    pub list: bool,
    /// Output folder: mesh.obj (parts as groups), mesh.ply, complete.ply, object.json.
    #[arg(short, long, required_unless_present = "list")]
    pub output: Option<PathBuf>,
}

#[derive(Serialize)]
struct SynthOut<'a> {
    category: Category,
    seed: u64,
    output: &'a Path,
    vertices: usize,
    faces: usize,
    parts: &'a [String],
    extent: [f32; 3],
    task: Option<TaskParts>,
}

pub(super) fn run_synth(g: &GlobalArgs, a: &SynthArgs) -> anyhow::Result<()> {
    if a.list {
        let list: Vec<(&str, &[&str])> = Category::ALL
            .iter()
            .map(|c| (c.name(), c.parts()))
            .collect();
        return emit(g, &list, || {
            list.iter()
                .map(|(c, p)| format!("{c}: {}", p.join(", ")))
                .collect::<Vec<_>>()
                .join("\n")
        });
    }
    let (Some(category), Some(dir)) = (a.category, a.output.as_deref()) else {
        anyhow::bail!("--category and --output are required");
    };
    let object = shapes::generate(category, a.seed);
    let mut mesh = object.mesh.clone();
    if (g.scale - 1.0).abs() > f32::EPSILON {
        mesh.scale(g.scale);
    }
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    io::write_mesh(&dir.join("mesh.obj"), &mesh)?;
    io::write_mesh(&dir.join("mesh.ply"), &mesh)?;
    let mut cloud = sample_mesh(&mesh, a.n, a.seed)?;
    let task = a.task.as_deref().map(|t| task_parts(category, t));
    if let (Some(task), Some((values, names))) = (&task, cloud.labels(crate::cloud::PART)) {
        let wanted: Vec<u32> = names
            .iter()
            .enumerate()
            .filter(|(_, n)| task.parts.contains(n))
            .map(|(i, _)| i as u32)
            .collect();
        let mask = values.iter().map(|v| wanted.contains(v)).collect();
        cloud
            .attributes
            .insert(crate::cloud::TASK.into(), Attribute::Mask(mask));
    }
    io::write_cloud(&dir.join("complete.ply"), &cloud)?;
    let json = dir.join("object.json");
    atomic_write(&json, |w| {
        serde_json::to_writer_pretty(&mut *w, &object.params).map_err(std::io::Error::other)?;
        w.write_all(b"\n")
    })?;
    let extent = mesh.bounds().map_or([0.0; 3], |b| b.extent());
    let out = SynthOut {
        category,
        seed: a.seed,
        output: dir,
        vertices: mesh.vertices.len(),
        faces: mesh.faces.len(),
        parts: &mesh.part_names,
        extent,
        task,
    };
    emit(g, &out, || {
        let mut s = format!(
            "{} (seed {}): {} faces, parts {}, {:.3} x {:.3} x {:.3} m -> {}",
            category,
            a.seed,
            out.faces,
            out.parts.join(", "),
            extent[0],
            extent[1],
            extent[2],
            dir.display()
        );
        if let Some(t) = &out.task {
            let _ = write!(
                s,
                "\ntask: intent {}, parts {}{}",
                t.intent.name(),
                t.parts.join(", "),
                if t.fallback {
                    " (no lexicon word matched: the category's default)"
                } else {
                    ""
                }
            );
        }
        s
    })
}

/// Arguments of `tosc scan`.
#[derive(Debug, Args)]
pub struct ScanArgs {
    /// The mesh to scan (procedural or loaded).
    pub mesh: PathBuf,
    /// Number of viewpoints, uniform on the sphere.
    #[arg(long, default_value_t = 8)]
    pub views: usize,
    /// Seed of every random draw (viewpoints, noise, occluder, resampling).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Depth noise standard deviation, metres.
    #[arg(long, default_value_t = 0.001)]
    pub noise: f32,
    /// Fraction of the visible pixels hidden by a foreground occluder (0 = none).
    #[arg(long, default_value_t = 0.1)]
    pub occlusion: f32,
    /// Probability that a visible pixel is lost.
    #[arg(long, default_value_t = 0.0)]
    pub dropout: f32,
    /// Camera distance from the object's centre, metres.
    #[arg(long, default_value_t = 0.5)]
    pub distance: f32,
    /// Points per partial cloud.
    #[arg(short, default_value_t = 2048)]
    pub n: usize,
    /// Output folder: one `view_NNN/` per view.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Rerun recording.
    #[command(flatten)]
    pub record: RecordArgs,
}

#[derive(Serialize)]
struct ScanView {
    view: usize,
    dir: PathBuf,
    camera: [f32; 3],
    partial_points: usize,
    stats: shapes::ScanStats,
}

pub(super) fn run_scan(g: &GlobalArgs, a: &ScanArgs) -> anyhow::Result<()> {
    let mesh = load_mesh(g, &a.mesh)?;
    let params = ScanParams {
        views: a.views,
        seed: a.seed,
        distance: a.distance,
        noise_std: a.noise,
        dropout: a.dropout,
        occlusion: a.occlusion,
        n_points: a.n,
        ..ScanParams::default()
    };
    let bar = progress(g, a.views as u64, "scanning");
    let scans = shapes::scan(&mesh, &params)
        .with_context(|| format!("cannot scan {}", a.mesh.display()))?;
    let rec = a.record.recorder()?;
    rec.set_stage(0, "input")?;
    rec.log_mesh(
        paths::TRUTH,
        &mesh,
        &if mesh.face_parts.is_some() {
            ColorBy::Attribute(crate::cloud::PART.to_owned())
        } else {
            ColorBy::Solid(MESH_DEFAULT)
        },
    )?;
    let mut views = Vec::with_capacity(scans.len());
    for s in &scans {
        let dir = a.output.join(format!("view_{:03}", s.view_index));
        shapes::write_scan(&dir, s)?;
        write_depth(&dir.join("depth.png"), &s.depth, &s.camera)?;
        rec.log_cloud(
            &paths::scan_points(s.view_index),
            &s.partial,
            &color_by_parts(&s.partial),
        )?;
        rec.log_camera(&paths::scan_camera(s.view_index), &s.camera)?;
        rec.log_depth(&paths::scan_depth(s.view_index), &s.depth)?;
        views.push(ScanView {
            view: s.view_index,
            camera: s.camera.pose.position,
            partial_points: s.partial.len(),
            stats: s.stats,
            dir,
        });
        bar.inc(1);
    }
    bar.finish_and_clear();
    finish_recording(rec)?;
    emit(g, &views, || {
        views
            .iter()
            .map(|v| {
                format!(
                    "view {}: camera [{:.3}, {:.3}, {:.3}], {} visible px ({} occluded, {} dropped) -> {} points in {}",
                    v.view,
                    v.camera[0],
                    v.camera[1],
                    v.camera[2],
                    v.stats.visible,
                    v.stats.occluded,
                    v.stats.dropped,
                    v.partial_points,
                    v.dir.display()
                )
            })
            .collect::<Vec<_>>()
            .join("\n")
    })
}
