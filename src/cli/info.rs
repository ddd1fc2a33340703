//! `tosc info FILE`.

use std::path::PathBuf;

use std::fmt::Write as _;

use clap::Args;
use serde::Serialize;

use super::GlobalArgs;
use super::common::load;
use crate::cloud::io::Geometry;
use crate::cloud::{Attribute, Bounds};

/// Arguments of `tosc info`.
#[derive(Debug, Args)]
pub struct InfoArgs {
    /// A cloud or mesh file.
    pub file: PathBuf,
}

#[derive(Serialize)]
struct AttributeInfo {
    name: String,
    kind: &'static str,
    /// Label names, or for a mask how many points are set.
    detail: serde_json::Value,
}

#[derive(Serialize)]
struct Info {
    file: PathBuf,
    kind: &'static str,
    points: usize,
    faces: usize,
    bounds: Bounds,
    extent: [f32; 3],
    normals: bool,
    colors: bool,
    attributes: Vec<AttributeInfo>,
    parts: Vec<String>,
    surface_area_m2: Option<f64>,
}

pub(super) fn run(g: &GlobalArgs, a: &InfoArgs) -> anyhow::Result<()> {
    let geometry = load(g, &a.file)?;
    let bounds = geometry
        .bounds()
        .ok_or_else(|| anyhow::anyhow!("no point: {}", a.file.display()))?;
    let info = match &geometry {
        Geometry::Cloud(c) => Info {
            file: a.file.clone(),
            kind: "cloud",
            points: c.len(),
            faces: 0,
            bounds,
            extent: bounds.extent(),
            normals: c.normals.is_some(),
            colors: c.colors.is_some(),
            attributes: c
                .attributes
                .iter()
                .map(|(name, attr)| match attr {
                    Attribute::Scalar(v) => {
                        let (lo, hi) = v
                            .iter()
                            .fold((f32::INFINITY, f32::NEG_INFINITY), |(l, h), &x| {
                                (l.min(x), h.max(x))
                            });
                        AttributeInfo {
                            name: name.clone(),
                            kind: "scalar",
                            detail: serde_json::json!({"min": lo, "max": hi}),
                        }
                    }
                    Attribute::Label { values, names } => {
                        let mut classes: Vec<u32> = values.clone();
                        classes.sort_unstable();
                        classes.dedup();
                        AttributeInfo {
                            name: name.clone(),
                            kind: "label",
                            detail: serde_json::json!({"classes": classes, "names": names}),
                        }
                    }
                    Attribute::Mask(m) => AttributeInfo {
                        name: name.clone(),
                        kind: "mask",
                        detail: serde_json::json!({"selected": m.iter().filter(|&&b| b).count()}),
                    },
                })
                .collect(),
            parts: Vec::new(),
            surface_area_m2: None,
        },
        Geometry::Mesh(m) => Info {
            file: a.file.clone(),
            kind: "mesh",
            points: m.vertices.len(),
            faces: m.faces.len(),
            bounds,
            extent: bounds.extent(),
            normals: m.normals.is_some(),
            colors: false,
            attributes: Vec::new(),
            parts: m.part_names.clone(),
            surface_area_m2: Some(m.area()),
        },
    };
    super::common::emit(g, &info, || {
        let e = info.extent;
        let mut s = format!(
            "{}: {} with {} points{}\nextent {:.4} x {:.4} x {:.4} m (diagonal {:.4} m)",
            info.file.display(),
            info.kind,
            info.points,
            if info.faces > 0 {
                format!(", {} faces", info.faces)
            } else {
                String::new()
            },
            e[0],
            e[1],
            e[2],
            info.bounds.diagonal(),
        );
        if let Some(area) = info.surface_area_m2 {
            let _ = write!(s, "\nsurface area {:.2} cm²", area * 1e4);
        }
        if !info.parts.is_empty() {
            let _ = write!(s, "\nparts: {}", info.parts.join(", "));
        }
        for attr in &info.attributes {
            let _ = write!(
                s,
                "\nattribute {} ({}): {}",
                attr.name, attr.kind, attr.detail
            );
        }
        s
    })
}
