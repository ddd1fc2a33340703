//! Conventions shared by the formats that carry per-point attributes (PLY, PCD, NPZ): which
//! integer columns are masks, and how label, mask and part names travel in header comments.
//!
//! Comment lines (PLY `comment …`, PCD `# …`), one per attribute:
//! - `tosc-labels <attribute> <name0>,<name1>,…`: the attribute is a label, with these names;
//! - `tosc-mask <attribute>`: the attribute is a mask whatever its name;
//! - `tosc-parts <name0>,<name1>,…`: names of the mesh face parts.
//!
//! Names are percent-escaped (`%`, `,`, whitespace and control characters) so that any string
//! survives a single header line; a list whose last name is empty gets a trailing comma, so
//! `[]`, `[""]` and `["a", ""]` all stay distinct.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::Path;

use super::{IoError, IoErrorKind};
use crate::cloud::{Attribute, PointCloud, TriMesh};

/// Whether an integer column called `name` reads as a mask rather than a label.
pub(super) fn is_mask_name(name: &str) -> bool {
    name == "mask" || name == "selected" || name.ends_with("_mask")
}

/// What header comments said about the columns.
#[derive(Debug, Default)]
pub(super) struct Hints {
    /// Label attributes and their names.
    pub labels: BTreeMap<String, Vec<String>>,
    /// Attributes that are masks whatever their name.
    pub masks: BTreeSet<String>,
    /// Names of the face parts.
    pub parts: Option<Vec<String>>,
}

impl Hints {
    /// Takes in one comment's text (without the `comment ` or `# ` lead); others are ignored.
    pub fn parse_comment(&mut self, text: &str) {
        let mut it = text.split_whitespace();
        match it.next() {
            Some("tosc-labels") => {
                if let Some(attr) = it.next() {
                    let names = it.next().map(decode_names).unwrap_or_default();
                    self.labels.insert(attr.to_owned(), names);
                }
            }
            Some("tosc-mask") => {
                if let Some(attr) = it.next() {
                    self.masks.insert(attr.to_owned());
                }
            }
            Some("tosc-parts") => {
                self.parts = Some(it.next().map(decode_names).unwrap_or_default());
            }
            _ => {}
        }
    }

    /// The attribute an integer column becomes: a mask when the comments or its name say so
    /// (nonzero = true), otherwise a label; a column with values outside `u32` (negative
    /// "unlabelled" markers) cannot be a label and stays a scalar.
    pub fn int_attribute(&self, name: &str, values: &[i64]) -> Attribute {
        let label = self.labels.get(name);
        if label.is_none() && (self.masks.contains(name) || is_mask_name(name)) {
            return Attribute::Mask(values.iter().map(|&v| v != 0).collect());
        }
        if values.iter().all(|&v| u32::try_from(v).is_ok()) {
            return Attribute::Label {
                values: values.iter().map(|&v| v as u32).collect(),
                names: label.cloned().unwrap_or_default(),
            };
        }
        tracing::warn!("integer column {name:?} has values outside 0..2^32: kept as a scalar");
        Attribute::Scalar(values.iter().map(|&v| v as f32).collect())
    }
}

/// The header comments that let [`Hints`] restore `attributes` exactly.
pub(super) fn attribute_comments(attributes: &BTreeMap<String, Attribute>) -> Vec<String> {
    let mut out = Vec::new();
    for (name, a) in attributes {
        match a {
            // Every label is declared, even without names, so that a label called `*_mask`
            // does not come back as a mask.
            Attribute::Label { names, .. } => {
                let mut line = format!("tosc-labels {name}");
                if !names.is_empty() {
                    line.push(' ');
                    line.push_str(&encode_names(names));
                }
                out.push(line);
            }
            Attribute::Mask(_) => out.push(format!("tosc-mask {name}")),
            Attribute::Scalar(_) => {}
        }
    }
    out
}

/// The header comment naming the face parts.
pub(super) fn parts_comment(names: &[String]) -> String {
    if names.is_empty() {
        "tosc-parts".to_owned()
    } else {
        format!("tosc-parts {}", encode_names(names))
    }
}

fn encode_names(names: &[String]) -> String {
    let mut s = String::new();
    for (i, name) in names.iter().enumerate() {
        if i > 0 {
            s.push(',');
        }
        for c in name.chars() {
            if c == '%' || c == ',' || c.is_whitespace() || c.is_control() {
                let mut buf = [0u8; 4];
                for b in c.encode_utf8(&mut buf).bytes() {
                    // Writing to a String cannot fail.
                    let _ = write!(s, "%{b:02X}");
                }
            } else {
                s.push(c);
            }
        }
    }
    if names.last().is_some_and(String::is_empty) {
        s.push(',');
    }
    s
}

fn decode_names(s: &str) -> Vec<String> {
    let body = s.strip_suffix(',').unwrap_or(s);
    if s.is_empty() {
        return Vec::new();
    }
    body.split(',').map(unescape).collect()
}

fn unescape(s: &str) -> String {
    let bytes = s.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        let hex = bytes
            .get(i + 1..i + 3)
            .and_then(|h| std::str::from_utf8(h).ok())
            .and_then(|h| u8::from_str_radix(h, 16).ok());
        match (bytes[i], hex) {
            (b'%', Some(b)) => {
                out.push(b);
                i += 3;
            }
            (b, _) => {
                out.push(b);
                i += 1;
            }
        }
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// The index of part `name` in `names`, registering it if new.
pub(super) fn part_index(names: &mut Vec<String>, name: &str) -> u32 {
    if let Some(i) = names.iter().position(|n| n == name) {
        i as u32
    } else {
        names.push(name.to_owned());
        (names.len() - 1) as u32
    }
}

/// Gives every part label used by a face a name (`part<k>` where the file named none), so
/// that `part_names[label]` never misses. Labels far beyond the names and faces (a file may
/// label faces 0 and 4 000 000 000) are renumbered densely in increasing order, keeping their
/// names, rather than padding the names with billions of entries.
pub(super) fn complete_part_names(mesh: &mut TriMesh) {
    let Some(parts) = &mut mesh.face_parts else {
        return;
    };
    let needed = parts.iter().map(|&p| p as usize + 1).max().unwrap_or(0);
    if needed > mesh.part_names.len() + parts.len() {
        let mut used: Vec<u32> = parts.clone();
        used.sort_unstable();
        used.dedup();
        for p in parts.iter_mut() {
            // `used` holds every label of `parts`, so the search finds it.
            *p = used.binary_search(p).unwrap_or(0) as u32;
        }
        mesh.part_names = used
            .iter()
            .map(|&old| {
                mesh.part_names
                    .get(old as usize)
                    .cloned()
                    .unwrap_or_else(|| format!("part{old}"))
            })
            .collect();
        return;
    }
    while mesh.part_names.len() < needed {
        let k = mesh.part_names.len();
        mesh.part_names.push(format!("part{k}"));
    }
}

/// Refuses attribute names that cannot be a column name in `format` (empty, whitespace,
/// characters outside `[A-Za-z0-9_-]`, a leading digit or dash) or that collide with the
/// columns the format uses itself.
pub(super) fn check_attribute_names(
    path: &Path,
    format: &'static str,
    attributes: &BTreeMap<String, Attribute>,
    reserved: &[&str],
) -> Result<(), IoError> {
    for name in attributes.keys() {
        let mut chars = name.chars();
        let first_ok = chars
            .next()
            .is_some_and(|c| c.is_ascii_alphabetic() || c == '_');
        let rest_ok = chars.all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
        if !first_ok || !rest_ok {
            return Err(IoError::new(
                path,
                IoErrorKind::Invalid(format!(
                    "attribute name {name:?} cannot be a {format} column name (use letters, digits, _ and -, not starting with a digit)"
                )),
            ));
        }
        if reserved.contains(&name.as_str()) {
            return Err(IoError::new(
                path,
                IoErrorKind::Invalid(format!(
                    "attribute name {name:?} collides with a column {format} uses itself"
                )),
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn round_trip(names: &[&str]) {
        let names: Vec<String> = names.iter().map(|s| (*s).to_owned()).collect();
        let mut attrs = BTreeMap::new();
        attrs.insert(
            "part".to_owned(),
            Attribute::Label {
                values: vec![0],
                names: names.clone(),
            },
        );
        let mut hints = Hints::default();
        for c in attribute_comments(&attrs) {
            hints.parse_comment(&c);
        }
        assert_eq!(hints.labels.get("part"), Some(&names));
        let mut hints = Hints::default();
        hints.parse_comment(&parts_comment(&names));
        assert_eq!(hints.parts, Some(names));
    }

    #[test]
    fn names_survive_commas_spaces_percent_and_empties() {
        round_trip(&[]);
        round_trip(&[""]);
        round_trip(&["a", ""]);
        round_trip(&["", "b"]);
        round_trip(&[
            "handle",
            "body, top",
            "50% off",
            "tab\there",
            "new\nline",
            "ünï",
        ]);
    }

    #[test]
    fn far_part_labels_are_renumbered_not_padded() {
        let mut mesh = TriMesh {
            face_parts: Some(vec![4_000_000_000, 1, 1, 7]),
            part_names: vec!["a".into(), "b".into()],
            ..TriMesh::default()
        };
        complete_part_names(&mut mesh);
        assert_eq!(mesh.face_parts, Some(vec![2, 0, 0, 1]));
        assert_eq!(mesh.part_names, vec!["b", "part7", "part4000000000"]);
        let mut mesh = TriMesh {
            face_parts: Some(vec![0, 2]),
            part_names: vec!["a".into()],
            ..TriMesh::default()
        };
        complete_part_names(&mut mesh);
        assert_eq!(mesh.face_parts, Some(vec![0, 2]));
        assert_eq!(mesh.part_names, vec!["a", "part1", "part2"]);
    }

    #[test]
    fn masks_by_name_or_comment_labels_override() {
        let mut hints = Hints::default();
        assert!(matches!(
            hints.int_attribute("grasp_mask", &[0, 2]),
            Attribute::Mask(m) if m == vec![false, true]
        ));
        assert!(matches!(
            hints.int_attribute("part", &[0, 2]),
            Attribute::Label { .. }
        ));
        assert!(matches!(
            hints.int_attribute("part", &[-1, 2]),
            Attribute::Scalar(_)
        ));
        hints.parse_comment("tosc-labels grasp_mask");
        hints.parse_comment("tosc-mask chosen");
        assert!(matches!(
            hints.int_attribute("grasp_mask", &[0, 2]),
            Attribute::Label { .. }
        ));
        assert!(matches!(
            hints.int_attribute("chosen", &[0, 2]),
            Attribute::Mask(_)
        ));
    }
}

/// The per-point columns a PLY or PCD reader fills, in file order: the geometry and one
/// column per extra scalar property, floats and integers apart (integers become labels or
/// masks by the header's hints).
#[derive(Debug, Default)]
pub(super) struct Columns {
    pub positions: Vec<[f32; 3]>,
    pub normals: Option<Vec<[f32; 3]>>,
    pub colors: Option<Vec<[u8; 3]>>,
    pub floats: Vec<(String, Vec<f32>)>,
    pub ints: Vec<(String, Vec<i64>)>,
}

impl Columns {
    /// Room for `count` points, with normal and colour columns when the file has them.
    pub fn with_capacity(count: usize, normals: bool, colors: bool) -> Self {
        Self {
            positions: Vec::with_capacity(count),
            normals: normals.then(|| Vec::with_capacity(count)),
            colors: colors.then(|| Vec::with_capacity(count)),
            floats: Vec::new(),
            ints: Vec::new(),
        }
    }

    /// Adds a float column; returns its index for [`Columns::floats`].
    pub fn add_float(&mut self, name: &str) -> usize {
        let cap = self.positions.capacity();
        self.floats.push((name.to_owned(), Vec::with_capacity(cap)));
        self.floats.len() - 1
    }

    /// Adds an integer column; returns its index for [`Columns::ints`].
    pub fn add_int(&mut self, name: &str) -> usize {
        let cap = self.positions.capacity();
        self.ints.push((name.to_owned(), Vec::with_capacity(cap)));
        self.ints.len() - 1
    }

    /// Ends a record: its position, and normal and colour where those columns exist.
    pub fn push_point(&mut self, position: [f32; 3], normal: [f32; 3], color: [u8; 3]) {
        self.positions.push(position);
        if let Some(v) = &mut self.normals {
            v.push(normal);
        }
        if let Some(v) = &mut self.colors {
            v.push(color);
        }
    }

    /// The cloud, with floats as scalars and integers as labels or masks.
    pub fn into_cloud(self, hints: &Hints) -> PointCloud {
        let mut cloud = PointCloud {
            positions: self.positions,
            normals: self.normals,
            colors: self.colors,
            ..PointCloud::default()
        };
        for (name, values) in self.floats {
            cloud.attributes.insert(name, Attribute::Scalar(values));
        }
        for (name, values) in self.ints {
            let a = hints.int_attribute(&name, &values);
            cloud.attributes.insert(name, a);
        }
        cloud
    }
}
