//! `tosc hand [--hand shadow|mano:FILE] [--grasp VEC] [--pose rest|random --seed S] -o OUT`:
//! writes a posed hand mesh (PLY, OBJ, STL, glTF, … by extension).
//! `tosc hand --kinematics OUT.json`: the Shadow hand's kinematics for the Python trainer
//! (`hand::export`, format in `docs/hands.md`).

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::{Args, ValueEnum};
use serde::Serialize;

use super::GlobalArgs;
use super::common::emit;
use crate::cloud::io::{atomic_write, write_mesh};
use crate::hand::export::kinematics;
use crate::hand::shadow::ShadowHand;
use crate::hand::{load_hand, random_vector};

/// Which pose when no `--grasp` is given.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum PoseArg {
    /// At the origin, identity rotation, joints at 0 (or their nearest limit).
    Rest,
    /// Joints uniform within their limits (base at the origin).
    Random,
}

/// Arguments of `tosc hand`.
#[derive(Debug, Args)]
pub struct HandArgs {
    /// `shadow` (bundled) or `mano:FILE.npz` (see `scripts/convert_mano.py`).
    #[arg(long, default_value = "shadow")]
    pub hand: String,
    /// Grasp vectors (JSON or NPY/NPZ, see `tosc grasp-metrics`); the one at `--index` is posed.
    #[arg(long, value_name = "VEC")]
    pub grasp: Option<PathBuf>,
    /// Which vector of `--grasp`.
    #[arg(long, default_value_t = 0)]
    pub index: usize,
    /// The vectors are normalised to [-1, 1] (else physical units: metres, radians).
    #[arg(long)]
    pub normalised: bool,
    /// Pose without `--grasp`.
    #[arg(long, value_enum, default_value_t = PoseArg::Rest)]
    pub pose: PoseArg,
    /// Seed of `--pose random`.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output mesh (extension picks the format).
    #[arg(short, long, required_unless_present = "kinematics")]
    pub output: Option<PathBuf>,
    /// Also (or only) write the Shadow hand's kinematics as JSON (for the Python trainer).
    #[arg(long, value_name = "OUT.json")]
    pub kinematics: Option<PathBuf>,
}

#[derive(Serialize)]
struct HandReport<'a> {
    output: &'a Path,
    hand: &'a str,
    vertices: usize,
    faces: usize,
    parts: &'a [String],
    vector: &'a [f32],
    names: &'a [String],
}

fn write_kinematics(g: &GlobalArgs, a: &HandArgs, path: &Path) -> anyhow::Result<()> {
    if a.hand != "shadow" {
        bail!(
            "--kinematics exports the Shadow hand only (got --hand {})",
            a.hand
        );
    }
    let hand = ShadowHand::load_default()?;
    let k = kinematics(&hand);
    atomic_write(path, |w| {
        serde_json::to_writer(&mut *w, &k).map_err(std::io::Error::other)?;
        w.write_all(b"\n")
    })?;
    if a.output.is_none() {
        #[derive(Serialize)]
        struct KinematicsReport<'a> {
            kinematics: &'a Path,
            links: usize,
            joints: usize,
        }
        let report = KinematicsReport {
            kinematics: path,
            links: k.links.len(),
            joints: k.joints.len(),
        };
        emit(g, &report, || {
            format!(
                "{}: shadow hand kinematics, {} links, {} joints",
                path.display(),
                report.links,
                report.joints
            )
        })?;
    }
    Ok(())
}

pub(super) fn run(g: &GlobalArgs, a: &HandArgs) -> anyhow::Result<()> {
    if let Some(path) = &a.kinematics {
        write_kinematics(g, a, path)?;
    }
    let Some(output) = &a.output else {
        return Ok(());
    };
    let hand = load_hand(&a.hand)?;
    let x = if let Some(path) = &a.grasp {
        let grasps = crate::hand::GraspFile::read(path)?.physical(hand.as_ref(), a.normalised)?;
        let n = grasps.len();
        grasps
            .into_iter()
            .nth(a.index)
            .with_context(|| format!("{}: has {n} grasps, no index {}", path.display(), a.index))?
    } else {
        match a.pose {
            PoseArg::Rest => hand.rest_vector(),
            PoseArg::Random => random_vector(hand.as_ref(), a.seed),
        }
    };
    let mesh = hand.posed_mesh(&x)?;
    write_mesh(output, &mesh)?;
    let report = HandReport {
        output,
        hand: hand.name(),
        vertices: mesh.vertices.len(),
        faces: mesh.faces.len(),
        parts: &mesh.part_names,
        vector: &x,
        names: &hand.layout().names,
    };
    emit(g, &report, || {
        format!(
            "{}: {} hand, {} vertices, {} faces, {} parts",
            output.display(),
            hand.name(),
            report.vertices,
            report.faces,
            report.parts.len()
        )
    })
}
