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
use crate::cloud::io::{atomic_write, read_arrays, write_mesh};
use crate::hand::export::kinematics;
use crate::hand::shadow::ShadowHand;
use crate::hand::{HandModel, load_hand, random_vector};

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

/// Grasp vectors of a file: JSON (`[[…], …]`, `[…]`, or `{"grasps": [[…]], "normalised":
/// bool}`) or NPY/NPZ (a K×D or D array; in an NPZ the key `grasps`, else `sample_qpos`,
/// else the first array). Returns the vectors and whether the file says they are normalised.
pub(super) fn read_grasps(path: &Path) -> anyhow::Result<(Vec<Vec<f32>>, Option<bool>)> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default();
    if ext == "json" {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        let v: serde_json::Value =
            serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))?;
        let (list, normalised) = match &v {
            serde_json::Value::Object(o) => (
                o.get("grasps").cloned().unwrap_or(serde_json::Value::Null),
                o.get("normalised").and_then(serde_json::Value::as_bool),
            ),
            other => (other.clone(), None),
        };
        let grasps: Vec<Vec<f32>> = match serde_json::from_value::<Vec<Vec<f32>>>(list.clone()) {
            Ok(g) => g,
            Err(_) => vec![serde_json::from_value::<Vec<f32>>(list).with_context(|| {
                format!("{}: expected a list of grasp vectors", path.display())
            })?],
        };
        return Ok((grasps, normalised));
    }
    let arrays = read_arrays(path)?;
    let a = ["grasps", "sample_qpos"]
        .iter()
        .find_map(|k| arrays.iter().find(|a| a.name == *k))
        .or_else(|| arrays.first())
        .with_context(|| format!("{}: no numeric array", path.display()))?;
    let d = match a.shape.as_slice() {
        [d] | [_, d] => *d,
        s => bail!("{}: grasp array must be K×D or D, is {s:?}", path.display()),
    };
    if d == 0 {
        bail!("{}: empty grasp array", path.display());
    }
    Ok((
        a.values
            .chunks_exact(d)
            .map(|c| c.iter().map(|&v| v as f32).collect())
            .collect(),
        None,
    ))
}

/// De-normalises when asked and checks the length against the hand's layout.
pub(super) fn physical(
    hand: &dyn HandModel,
    x: Vec<f32>,
    normalised: bool,
) -> anyhow::Result<Vec<f32>> {
    let dims = hand.layout().dims();
    if x.len() != dims {
        bail!(
            "grasp vector has {} values, the {} hand takes {dims}",
            x.len(),
            hand.name()
        );
    }
    Ok(if normalised {
        hand.layout().denormalise(&x)
    } else {
        x
    })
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
        let (grasps, file_norm) = read_grasps(path)?;
        let n = grasps.len();
        let x = grasps
            .into_iter()
            .nth(a.index)
            .with_context(|| format!("{}: has {n} grasps, no index {}", path.display(), a.index))?;
        physical(hand.as_ref(), x, file_norm.unwrap_or(a.normalised))?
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
