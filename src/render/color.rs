//! Colour by attribute: part labels (a fixed categorical palette), masks (selected vs
//! not), scalars through a colour map (viridis, turbo), file colours, normals, or one solid
//! colour; and the legend that explains the mapping.
//!
//! Colours are sRGB bytes throughout; the shaders decode them to linear for lighting.

use std::str::FromStr;

use serde::{Deserialize, Serialize};

use super::RenderError;
use crate::cloud::{Attribute, PointCloud, TriMesh};

/// A continuous colour map (from `colorous`, d3-scale-chromatic's tables).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ColorMap {
    /// Perceptually uniform, colour-blind safe (matplotlib's default).
    #[default]
    Viridis,
    /// Google's improved rainbow: more contrast, less uniform.
    Turbo,
}

impl ColorMap {
    /// The sRGB colour at `t` ∈ [0, 1] (clamped).
    #[must_use]
    pub fn eval(self, t: f32) -> [u8; 3] {
        let g = match self {
            Self::Viridis => colorous::VIRIDIS,
            Self::Turbo => colorous::TURBO,
        };
        let c = g.eval_continuous(f64::from(t.clamp(0.0, 1.0)));
        [c.r, c.g, c.b]
    }

    /// 256 samples, for mapping millions of values without re-evaluating the spline.
    #[must_use]
    pub fn lut(self) -> [[u8; 3]; 256] {
        std::array::from_fn(|i| self.eval(i as f32 / 255.0))
    }
}

impl FromStr for ColorMap {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "viridis" => Ok(Self::Viridis),
            "turbo" => Ok(Self::Turbo),
            _ => Err(format!(
                "unknown colour map {s:?} (expected viridis or turbo)"
            )),
        }
    }
}

/// The categorical palette of part labels and of files in a multi-file render: Tableau 10,
/// repeated for labels past 9 (chosen for being distinct in print and for most colour
/// vision deficiencies).
#[must_use]
pub fn label_color(label: u32) -> [u8; 3] {
    let c = colorous::TABLEAU10[label as usize % colorous::TABLEAU10.len()];
    [c.r, c.g, c.b]
}

/// Colour of masked-in (selected) points: a saturated orange that no colour map ends in.
pub const MASK_SELECTED: [u8; 3] = [255, 127, 14];
/// Colour of masked-out points: a neutral grey.
pub const MASK_OTHER: [u8; 3] = [160, 160, 160];
/// Colour of invalid scalars (NaN, infinite).
pub const INVALID: [u8; 3] = [255, 0, 255];
/// Default colour of an uncoloured mesh: a light warm grey, which shades well.
pub const MESH_DEFAULT: [u8; 3] = [200, 196, 188];
/// Default colour of an uncoloured cloud.
pub const POINTS_DEFAULT: [u8; 3] = [70, 130, 180];

/// What decides the colour of each point (or mesh vertex or face).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ColorBy {
    /// One colour for everything.
    Solid([u8; 3]),
    /// The file's own per-point colours (solid where there are none).
    Rgb,
    /// Unit normals mapped to RGB (`(n + 1) / 2`).
    Normal,
    /// A coordinate (0 = x, 1 = y, 2 = z) as a scalar.
    Axis(u8),
    /// A named attribute; its kind (label, mask, scalar) picks the colouring. On a mesh the
    /// name `part` means the per-face part labels.
    Attribute(String),
}

impl FromStr for ColorBy {
    type Err = String;

    /// `rgb`, `normal`, `x`/`y`/`z`, `none`, `#rrggbb`, or an attribute name.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let t = s.trim();
        Ok(match t {
            "" => return Err("empty --color-by".to_owned()),
            "rgb" | "color" | "colour" => Self::Rgb,
            "normal" | "normals" => Self::Normal,
            "x" => Self::Axis(0),
            "y" | "height" => Self::Axis(1),
            "z" => Self::Axis(2),
            "none" | "solid" => Self::Solid(POINTS_DEFAULT),
            _ if t.starts_with('#') => Self::Solid(parse_hex(t)?),
            _ => Self::Attribute(t.to_owned()),
        })
    }
}

/// `#rrggbb` → bytes.
///
/// # Errors
/// A message naming the string when it is not six hex digits after `#`.
pub fn parse_hex(s: &str) -> Result<[u8; 3], String> {
    let h = s.trim().trim_start_matches('#');
    let bad = || format!("expected a colour as #rrggbb, got {s:?}");
    if h.len() != 6 || !h.is_ascii() {
        return Err(bad());
    }
    let byte = |i: usize| u8::from_str_radix(&h[i..i + 2], 16).map_err(|_| bad());
    Ok([byte(0)?, byte(2)?, byte(4)?])
}

/// The values one colouring reads, one per element (point, vertex or face).
#[derive(Debug, Clone, PartialEq)]
pub enum Channel {
    /// Nothing to read: the solid colour.
    Solid([u8; 3]),
    /// sRGB colours.
    Rgb(Vec<[u8; 3]>),
    /// Unit normals.
    Normal(Vec<[f32; 3]>),
    /// Class labels and their names.
    Label {
        /// One per element.
        values: Vec<u32>,
        /// `names[v]` names class `v`, where known.
        names: Vec<String>,
    },
    /// Selection.
    Mask(Vec<bool>),
    /// Real values.
    Scalar(Vec<f32>),
}

/// Which elements of a mesh a [`Channel`] colours.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MeshElement {
    /// One value per vertex.
    Vertex,
    /// One value per face.
    Face,
}

fn from_attribute(name: &str, a: &Attribute) -> Channel {
    match a {
        Attribute::Scalar(v) => Channel::Scalar(v.clone()),
        Attribute::Label { values, names } => Channel::Label {
            values: values.clone(),
            names: names.clone(),
        },
        Attribute::Mask(m) => {
            tracing::debug!("colouring by mask {name}");
            Channel::Mask(m.clone())
        }
    }
}

impl Channel {
    /// What `by` reads on `cloud`.
    ///
    /// # Errors
    /// [`RenderError::Attribute`] when the cloud has no attribute of that name, or its
    /// length differs from the point count.
    pub fn of_points(cloud: &PointCloud, by: &ColorBy) -> Result<Self, RenderError> {
        let ch = match by {
            ColorBy::Solid(c) => Self::Solid(*c),
            ColorBy::Rgb => match &cloud.colors {
                Some(c) => Self::Rgb(c.clone()),
                None => Self::Solid(POINTS_DEFAULT),
            },
            ColorBy::Normal => match &cloud.normals {
                Some(n) => Self::Normal(n.clone()),
                None => {
                    return Err(RenderError::Attribute {
                        name: "normal".to_owned(),
                        detail: "the cloud has no normals".to_owned(),
                    });
                }
            },
            ColorBy::Axis(k) => {
                let k = usize::from((*k).min(2));
                Self::Scalar(cloud.positions.iter().map(|p| p[k]).collect())
            }
            ColorBy::Attribute(name) => match cloud.attributes.get(name) {
                Some(a) => from_attribute(name, a),
                None => return Err(missing(name, cloud.attributes.keys())),
            },
        };
        ch.check_len(by, cloud.len())?;
        Ok(ch)
    }

    /// What `by` reads on `mesh`, and whether per vertex or per face. `part` (or an
    /// attribute name matching nothing else) reads the per-face part labels.
    ///
    /// # Errors
    /// [`RenderError::Attribute`] when the mesh lacks what `by` asks for.
    pub fn of_mesh(mesh: &TriMesh, by: &ColorBy) -> Result<(Self, MeshElement), RenderError> {
        let ch = match by {
            ColorBy::Solid(c) => (Self::Solid(*c), MeshElement::Vertex),
            ColorBy::Rgb => (Self::Solid(MESH_DEFAULT), MeshElement::Vertex),
            ColorBy::Normal => (Self::Normal(mesh.vertex_normals()), MeshElement::Vertex),
            ColorBy::Axis(k) => {
                let k = usize::from((*k).min(2));
                (
                    Self::Scalar(mesh.vertices.iter().map(|p| p[k]).collect()),
                    MeshElement::Vertex,
                )
            }
            ColorBy::Attribute(name) => match &mesh.face_parts {
                Some(parts) if name == "part" || name == "parts" || name == "label" => (
                    Self::Label {
                        values: parts.clone(),
                        names: mesh.part_names.clone(),
                    },
                    MeshElement::Face,
                ),
                _ => {
                    return Err(RenderError::Attribute {
                        name: name.clone(),
                        detail: if mesh.face_parts.is_some() {
                            "a mesh can be coloured by `part` (its face labels), rgb, normal \
                             or x/y/z"
                                .to_owned()
                        } else {
                            "the mesh has no part labels; colour it by normal or x/y/z".to_owned()
                        },
                    });
                }
            },
        };
        let n = match ch.1 {
            MeshElement::Vertex => mesh.vertices.len(),
            MeshElement::Face => mesh.faces.len(),
        };
        ch.0.check_len(by, n)?;
        Ok(ch)
    }

    fn len(&self) -> Option<usize> {
        match self {
            Self::Solid(_) => None,
            Self::Rgb(v) => Some(v.len()),
            Self::Normal(v) => Some(v.len()),
            Self::Label { values, .. } => Some(values.len()),
            Self::Mask(v) => Some(v.len()),
            Self::Scalar(v) => Some(v.len()),
        }
    }

    fn check_len(&self, by: &ColorBy, n: usize) -> Result<(), RenderError> {
        match self.len() {
            Some(len) if len != n => Err(RenderError::Attribute {
                name: format!("{by:?}"),
                detail: format!("holds {len} values for {n} elements"),
            }),
            _ => Ok(()),
        }
    }

    /// Smallest and largest finite scalar, `None` for other channels or no finite value.
    #[must_use]
    pub fn scalar_range(&self) -> Option<(f32, f32)> {
        let Self::Scalar(v) = self else { return None };
        let mut it = v.iter().copied().filter(|x| x.is_finite());
        let first = it.next()?;
        Some(it.fold((first, first), |(lo, hi), x| (lo.min(x), hi.max(x))))
    }

    /// One sRGBA colour per element (alpha 255); `range` maps scalars (min → 0, max → 1).
    #[must_use]
    pub fn colors(&self, n: usize, map: ColorMap, range: (f32, f32)) -> Vec<[u8; 4]> {
        let rgba = |c: [u8; 3]| [c[0], c[1], c[2], 255];
        match self {
            Self::Solid(c) => vec![rgba(*c); n],
            Self::Rgb(v) => v.iter().map(|&c| rgba(c)).collect(),
            Self::Normal(v) => v
                .iter()
                .map(|n| {
                    let f = |x: f32| ((x.clamp(-1.0, 1.0) * 0.5 + 0.5) * 255.0).round() as u8;
                    [f(n[0]), f(n[1]), f(n[2]), 255]
                })
                .collect(),
            Self::Label { values, .. } => values.iter().map(|&l| rgba(label_color(l))).collect(),
            Self::Mask(v) => v
                .iter()
                .map(|&m| rgba(if m { MASK_SELECTED } else { MASK_OTHER }))
                .collect(),
            Self::Scalar(v) => {
                let lut = map.lut();
                let (lo, hi) = range;
                let scale = if hi > lo { 255.0 / (hi - lo) } else { 0.0 };
                v.iter()
                    .map(|&x| {
                        if x.is_finite() {
                            let i = ((x - lo) * scale).round().clamp(0.0, 255.0) as usize;
                            rgba(lut[i])
                        } else {
                            rgba(INVALID)
                        }
                    })
                    .collect()
            }
        }
    }

    /// The legend explaining this channel's colours.
    #[must_use]
    pub fn legend(&self, map: ColorMap, range: (f32, f32)) -> Option<Legend> {
        match self {
            Self::Scalar(_) => Some(Legend::Scalar {
                map,
                min: range.0,
                max: range.1,
            }),
            Self::Label { values, names } => {
                let mut used: Vec<u32> = values.clone();
                used.sort_unstable();
                used.dedup();
                Some(Legend::Labels(
                    used.into_iter()
                        .map(|v| LegendEntry {
                            value: v,
                            name: names.get(v as usize).cloned().unwrap_or_default(),
                            color: label_color(v),
                        })
                        .collect(),
                ))
            }
            Self::Mask(_) => Some(Legend::Mask),
            _ => None,
        }
    }
}

fn missing<'a>(name: &str, have: impl Iterator<Item = &'a String>) -> RenderError {
    let have: Vec<&str> = have.map(String::as_str).collect();
    RenderError::Attribute {
        name: name.to_owned(),
        detail: if have.is_empty() {
            "the cloud has no attributes (try rgb, normal, x, y or z)".to_owned()
        } else {
            format!(
                "the cloud has {} (or rgb, normal, x, y, z)",
                have.join(", ")
            )
        },
    }
}

/// One class of a label legend.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LegendEntry {
    /// The label value.
    pub value: u32,
    /// Its name, empty when unknown.
    pub name: String,
    /// Its colour.
    pub color: [u8; 3],
}

/// What the colours of a render mean.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Legend {
    /// A colour map from `min` to `max`.
    Scalar {
        /// The map.
        map: ColorMap,
        /// Value at the bottom of the bar.
        min: f32,
        /// Value at the top.
        max: f32,
    },
    /// Classes present, sorted by value.
    Labels(Vec<LegendEntry>),
    /// Selected ([`MASK_SELECTED`]) vs not ([`MASK_OTHER`]).
    Mask,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn maps_and_palette() {
        // viridis runs dark purple → yellow, turbo dark blue → dark red.
        let v0 = ColorMap::Viridis.eval(0.0);
        let v1 = ColorMap::Viridis.eval(1.0);
        assert!(v0[2] > v0[1] && v1[0] > 200 && v1[1] > 200 && v1[2] < 80);
        let t1 = ColorMap::Turbo.eval(1.0);
        assert!(t1[0] > t1[1] && t1[0] > t1[2]);
        let lut = ColorMap::Viridis.lut();
        assert_eq!(lut[0], v0);
        assert_eq!(lut[255], v1);
        // Ten distinct label colours, then they repeat.
        let mut seen: Vec<[u8; 3]> = (0..10).map(label_color).collect();
        seen.dedup();
        assert_eq!(seen.len(), 10);
        assert_eq!(label_color(3), label_color(13));
    }

    #[test]
    fn channels_from_clouds() {
        let mut cloud = PointCloud::from_positions(vec![[0.0, 0.0, 0.0], [0.0, 1.0, 0.0]]);
        cloud
            .attributes
            .insert("sel".into(), Attribute::Mask(vec![true, false]));
        let m = Channel::of_points(&cloud, &"sel".parse().unwrap()).unwrap();
        assert_eq!(
            m.colors(2, ColorMap::Viridis, (0.0, 1.0)),
            vec![[255, 127, 14, 255], [160, 160, 160, 255]]
        );
        let h = Channel::of_points(&cloud, &ColorBy::Axis(1)).unwrap();
        assert_eq!(h.scalar_range(), Some((0.0, 1.0)));
        let c = h.colors(2, ColorMap::Viridis, (0.0, 1.0));
        assert_eq!(c[1][..3], ColorMap::Viridis.eval(1.0));
        let err = Channel::of_points(&cloud, &"curv".parse().unwrap()).unwrap_err();
        assert!(err.to_string().contains("sel"), "{err}");
        assert_eq!(parse_hex("#ff8000"), Ok([255, 128, 0]));
        assert!(parse_hex("#ff80").is_err());
    }
}
