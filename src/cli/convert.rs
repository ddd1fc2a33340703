//! `tosc convert IN OUT [--scale K]`.

use std::path::PathBuf;

use clap::Args;
use serde::Serialize;

use super::GlobalArgs;
use super::common::{emit, load};
use crate::cloud::io::{self, Format, Geometry};

/// Arguments of `tosc convert`.
#[derive(Debug, Args)]
pub struct ConvertArgs {
    /// Input file (format by extension).
    pub input: PathBuf,
    /// Output file (format by extension; a mesh written to a point format keeps its vertices).
    pub output: PathBuf,
}

#[derive(Serialize)]
struct Converted<'a> {
    input: &'a PathBuf,
    output: &'a PathBuf,
    kind: &'static str,
    points: usize,
    faces: usize,
}

pub(super) fn run(g: &GlobalArgs, a: &ConvertArgs) -> anyhow::Result<()> {
    // What the output can be, before reading the input.
    let out_format = Format::of(&a.output)?;
    super::common::prepare_parent(&a.output)?;
    let geometry = load(g, &a.input)?;
    let (kind, points, faces) = match geometry {
        Geometry::Mesh(m) if out_format.holds_meshes() => {
            io::write_mesh(&a.output, &m)?;
            ("mesh", m.vertices.len(), m.faces.len())
        }
        other => {
            if matches!(other, Geometry::Mesh(_)) {
                tracing::warn!(
                    "{} holds points only: writing the mesh's vertices",
                    a.output.display()
                );
            }
            let cloud = other.into_cloud();
            io::write_cloud(&a.output, &cloud)?;
            ("cloud", cloud.len(), 0)
        }
    };
    let out = Converted {
        input: &a.input,
        output: &a.output,
        kind,
        points,
        faces,
    };
    emit(g, &out, || {
        format!(
            "wrote {} ({kind}, {points} points, {faces} faces)",
            a.output.display()
        )
    })
}
