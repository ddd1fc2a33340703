//! Stanford PLY through `ply-rs-bw`: ASCII, binary little and big endian.
//!
//! Vertex `x y z` → positions, `nx ny nz` → normals, `red green blue` (or `diffuse_*`;
//! uchar, or float 0..1) → colours; every other scalar vertex property becomes an attribute
//! (see [`super::attrs`]). Faces (`vertex_indices` or `vertex_index` lists, polygons fanned)
//! make a mesh, with a `part` or `label` face property as face parts. Elements are read one
//! at a time with the crate's per-element API so that nothing is kept per element beyond the
//! columns we build.

use std::io::{BufRead, Cursor, Write};
use std::path::Path;

use ply_rs_bw::parser::{Parser, Reader};
use ply_rs_bw::ply::{
    Addable, DefaultElement, ElementDef, Encoding, Header, Property, PropertyAccess,
    PropertyAccessResult, PropertyDef, PropertyType, ScalarType,
};
use ply_rs_bw::writer::Writer;

use super::attrs::{self, Columns, Hints};
use super::{Geometry, IoError, IoErrorKind};
use crate::cloud::{Attribute, PointCloud, TriMesh};

const FORMAT: &str = "PLY";

/// Columns the writer uses itself; attributes may not take these names.
const RESERVED: [&str; 9] = ["x", "y", "z", "nx", "ny", "nz", "red", "green", "blue"];

/// One element's values in header order. The parser sets properties in the order the header
/// declares them, so names need not be kept per element (`DefaultElement` would allocate a
/// map and a key per value).
struct Row(Vec<Property>);

impl PropertyAccess for Row {
    fn new() -> Self {
        Self(Vec::new())
    }

    fn set_property(&mut self, _name: &str, property: Property) -> PropertyAccessResult {
        self.0.push(property);
        PropertyAccessResult::Set
    }
}

/// Where a vertex property goes.
#[derive(Debug, Clone, Copy)]
enum Sink {
    Position(usize),
    Normal(usize),
    /// Colour channel; `true` when stored as a float in 0..1.
    Color(usize, bool),
    Float(usize),
    Int(usize),
    Skip,
}

fn scalar_f64(p: &Property) -> Option<f64> {
    Some(match *p {
        Property::Char(v) => f64::from(v),
        Property::UChar(v) => f64::from(v),
        Property::Short(v) => f64::from(v),
        Property::UShort(v) => f64::from(v),
        Property::Int(v) => f64::from(v),
        Property::UInt(v) => f64::from(v),
        Property::Float(v) => f64::from(v),
        Property::Double(v) => v,
        _ => return None,
    })
}

fn scalar_i64(p: &Property) -> Option<i64> {
    Some(match *p {
        Property::Char(v) => i64::from(v),
        Property::UChar(v) => i64::from(v),
        Property::Short(v) => i64::from(v),
        Property::UShort(v) => i64::from(v),
        Property::Int(v) => i64::from(v),
        Property::UInt(v) => i64::from(v),
        _ => return None,
    })
}

fn is_float(t: &ScalarType) -> bool {
    matches!(t, ScalarType::Float | ScalarType::Double)
}

/// Smallest number of bytes one element can take: binary, the scalars and list counts; ASCII,
/// one character and one separator per property.
fn min_element_bytes(def: &ElementDef, encoding: Encoding) -> u64 {
    let size = |t: &ScalarType| match t {
        ScalarType::Char | ScalarType::UChar => 1,
        ScalarType::Short | ScalarType::UShort => 2,
        ScalarType::Int | ScalarType::UInt | ScalarType::Float => 4,
        ScalarType::Double => 8,
    };
    match encoding {
        Encoding::Ascii => (2 * def.properties.len() as u64).saturating_sub(1),
        Encoding::BinaryBigEndian | Encoding::BinaryLittleEndian => def
            .properties
            .values()
            .map(|p| match &p.data_type {
                PropertyType::Scalar(t) | PropertyType::List(t, _) => size(t),
            })
            .sum(),
    }
}

/// The vertex columns being filled.
struct Vertices {
    sinks: Vec<Sink>,
    cols: Columns,
}

impl Vertices {
    fn new(path: &Path, def: &ElementDef) -> Result<Self, IoError> {
        let scalar = |name: &str| {
            def.properties
                .get_index_of(name)
                .and_then(|i| match &def.properties[i].data_type {
                    PropertyType::Scalar(t) => Some((i, t.clone())),
                    PropertyType::List(..) => None,
                })
        };
        let triple = |names: [&str; 3]| match names.map(scalar) {
            [Some(a), Some(b), Some(c)] => Some([a, b, c]),
            _ => None,
        };
        let Some(xyz) = triple(["x", "y", "z"]) else {
            return Err(IoError::malformed(
                path,
                FORMAT,
                "the vertex element has no scalar x, y and z properties",
            ));
        };
        let normals = triple(["nx", "ny", "nz"]);
        let colors = triple(["red", "green", "blue"])
            .or_else(|| triple(["diffuse_red", "diffuse_green", "diffuse_blue"]));

        let mut sinks = vec![Sink::Skip; def.properties.len()];
        for (k, (i, _)) in xyz.iter().enumerate() {
            sinks[*i] = Sink::Position(k);
        }
        for (k, (i, _)) in normals.iter().flatten().enumerate() {
            sinks[*i] = Sink::Normal(k);
        }
        for (k, (i, t)) in colors.iter().flatten().enumerate() {
            sinks[*i] = Sink::Color(k, is_float(t));
        }
        let mut cols = Columns::with_capacity(def.count, normals.is_some(), colors.is_some());
        for (i, (name, p)) in def.properties.iter().enumerate() {
            if !matches!(sinks[i], Sink::Skip) {
                continue;
            }
            match &p.data_type {
                PropertyType::Scalar(t) if is_float(t) => {
                    sinks[i] = Sink::Float(cols.add_float(name));
                }
                PropertyType::Scalar(_) => sinks[i] = Sink::Int(cols.add_int(name)),
                PropertyType::List(..) => {
                    tracing::debug!("vertex list property {name:?} ignored: {}", path.display());
                }
            }
        }
        Ok(Self { sinks, cols })
    }

    fn push(&mut self, row: &Row) {
        let mut p = [0.0f32; 3];
        let mut n = [0.0f32; 3];
        let mut c = [0u8; 3];
        for (sink, value) in self.sinks.iter().zip(&row.0) {
            let v = scalar_f64(value).unwrap_or(f64::NAN);
            match *sink {
                Sink::Position(k) => p[k] = v as f32,
                Sink::Normal(k) => n[k] = v as f32,
                Sink::Color(k, true) => c[k] = (v * 255.0).round().clamp(0.0, 255.0) as u8,
                Sink::Color(k, false) => c[k] = v.clamp(0.0, 255.0) as u8,
                Sink::Float(k) => self.cols.floats[k].1.push(v as f32),
                Sink::Int(k) => self.cols.ints[k].1.push(scalar_i64(value).unwrap_or(0)),
                Sink::Skip => {}
            }
        }
        self.cols.push_point(p, n, c);
    }
}

/// The face columns being filled.
struct Faces {
    indices: usize,
    part: Option<usize>,
    triangles: Vec<[u32; 3]>,
    parts: Vec<u32>,
    skipped: usize,
}

impl Faces {
    fn new(path: &Path, def: &ElementDef) -> Result<Self, IoError> {
        let indices = ["vertex_indices", "vertex_index"]
            .iter()
            .find_map(|n| def.properties.get_index_of(*n))
            .filter(|&i| matches!(def.properties[i].data_type, PropertyType::List(..)));
        let Some(indices) = indices else {
            return Err(IoError::malformed(
                path,
                FORMAT,
                "the face element has no vertex_indices list",
            ));
        };
        let part = ["part", "label"]
            .iter()
            .find_map(|n| def.properties.get_index_of(*n))
            .filter(|&i| {
                matches!(&def.properties[i].data_type, PropertyType::Scalar(t) if !is_float(t))
            });
        Ok(Self {
            indices,
            part,
            triangles: Vec::new(),
            parts: Vec::new(),
            skipped: 0,
        })
    }

    fn push(&mut self, path: &Path, index: usize, row: &Row) -> Result<(), IoError> {
        let list = row
            .0
            .get(self.indices)
            .and_then(Property::to_u32_list)
            .ok_or_else(|| {
                IoError::malformed(
                    path,
                    FORMAT,
                    format!("face {index}: vertex indices are not a list of non-negative integers"),
                )
            })?;
        if list.len() < 3 {
            self.skipped += 1;
            return Ok(());
        }
        let part = self
            .part
            .and_then(|i| row.0.get(i))
            .and_then(scalar_i64)
            .map_or(0, |p| u32::try_from(p).unwrap_or(0));
        // Fan triangulation: exact for the convex polygons PLY writers produce.
        for k in 1..list.len() - 1 {
            self.triangles.push([list[0], list[k], list[k + 1]]);
            self.parts.push(part);
        }
        Ok(())
    }
}

pub(super) fn read(path: &Path, bytes: &[u8]) -> Result<Geometry, IoError> {
    let parser = Parser::<Row>::new();
    let mut reader = Reader::new(Cursor::new(bytes));
    let header = parser
        .read_header(&mut reader)
        .map_err(|e| IoError::malformed(path, FORMAT, format!("bad header: {e}")))?;
    let cursor = reader.into_inner();
    let body_start = usize::try_from(cursor.position()).unwrap_or(usize::MAX);
    check_sizes(path, &header, bytes.len().saturating_sub(body_start))?;

    let mut hints = Hints::default();
    for c in &header.comments {
        hints.parse_comment(c);
    }
    let Some(vertex_def) = header.elements.get("vertex") else {
        return Err(IoError::malformed(path, FORMAT, "no vertex element"));
    };
    let mut vertices = Vertices::new(path, vertex_def)?;
    let mut faces = match header.elements.get("face") {
        Some(def) if def.count > 0 => Some(Faces::new(path, def)?),
        _ => None,
    };
    let mut body = Body {
        path,
        parser,
        encoding: header.encoding,
        cursor,
        line: String::new(),
        // The header is a few hundred bytes: counting them plainly is fine.
        #[allow(clippy::naive_bytecount)]
        line_no: bytes[..body_start.min(bytes.len())]
            .iter()
            .filter(|&&b| b == b'\n')
            .count(),
    };
    for (name, def) in &header.elements {
        for i in 0..def.count {
            let row = body.next(name, def, i)?;
            if name == "vertex" {
                vertices.push(&row);
            } else if name == "face"
                && let Some(f) = &mut faces
            {
                f.push(path, i, &row)?;
            }
        }
    }
    Ok(finish(path, vertices, faces, &hints))
}

/// Refuses a header whose elements cannot fit in the bytes that follow it, before any is read.
fn check_sizes(path: &Path, header: &Header, available: usize) -> Result<(), IoError> {
    let mut need: u64 = 0;
    for (name, def) in &header.elements {
        if def.count > 0 && def.properties.is_empty() {
            return Err(IoError::malformed(
                path,
                FORMAT,
                format!(
                    "element {name:?} declares {} items but no property",
                    def.count
                ),
            ));
        }
        let each = min_element_bytes(def, header.encoding);
        need = (def.count as u64)
            .checked_mul(each)
            .and_then(|b| b.checked_add(need))
            .unwrap_or(u64::MAX);
    }
    if need > available as u64 {
        let total = header
            .elements
            .values()
            .fold(0u64, |a, d| a.saturating_add(d.count as u64));
        return Err(IoError::malformed(
            path,
            FORMAT,
            format!(
                "the header declares {total} elements needing at least {need} bytes, but only {available} bytes follow it (truncated file?)"
            ),
        ));
    }
    Ok(())
}

/// The payload, read one element at a time.
struct Body<'a> {
    path: &'a Path,
    parser: Parser<Row>,
    encoding: Encoding,
    cursor: Cursor<&'a [u8]>,
    line: String,
    line_no: usize,
}

impl Body<'_> {
    fn next(&mut self, name: &str, def: &ElementDef, i: usize) -> Result<Row, IoError> {
        let path = self.path;
        match self.encoding {
            Encoding::Ascii => loop {
                self.line.clear();
                let n = self.cursor.read_line(&mut self.line).map_err(|e| {
                    IoError::malformed(path, FORMAT, format!("line {}: {e}", self.line_no + 1))
                })?;
                if n == 0 {
                    return Err(IoError::malformed(
                        path,
                        FORMAT,
                        format!(
                            "the file ends after {i} of the {} {name} elements",
                            def.count
                        ),
                    ));
                }
                self.line_no += 1;
                if self.line.trim().is_empty() {
                    continue;
                }
                let line_no = self.line_no;
                break self
                    .parser
                    .read_ascii_element(&self.line, def)
                    .map_err(|e| IoError::malformed(path, FORMAT, format!("line {line_no}: {e}")));
            },
            Encoding::BinaryLittleEndian => self
                .parser
                .read_little_endian_element(&mut self.cursor, def)
                .map_err(|e| element_error(path, name, i, def.count, &e)),
            Encoding::BinaryBigEndian => self
                .parser
                .read_big_endian_element(&mut self.cursor, def)
                .map_err(|e| element_error(path, name, i, def.count, &e)),
        }
    }
}

/// A mesh when there are triangles, else the cloud of vertices.
fn finish(path: &Path, vertices: Vertices, faces: Option<Faces>, hints: &Hints) -> Geometry {
    let vertices = vertices.cols;
    if let Some(f) = faces {
        if f.skipped > 0 {
            tracing::warn!(
                skipped = f.skipped,
                "faces with fewer than 3 vertices skipped: {}",
                path.display()
            );
        }
        if !f.triangles.is_empty() {
            if !vertices.floats.is_empty() || !vertices.ints.is_empty() || vertices.colors.is_some()
            {
                tracing::debug!(
                    "mesh read: vertex colours and attributes are not kept: {}",
                    path.display()
                );
            }
            let has_parts = f.part.is_some();
            return Geometry::Mesh(TriMesh {
                vertices: vertices.positions,
                faces: f.triangles,
                normals: vertices.normals,
                face_parts: has_parts.then_some(f.parts),
                part_names: if has_parts {
                    hints.parts.clone().unwrap_or_default()
                } else {
                    Vec::new()
                },
            });
        }
    }
    Geometry::Cloud(vertices.into_cloud(hints))
}

fn element_error(
    path: &Path,
    name: &str,
    i: usize,
    count: usize,
    e: &ply_rs_bw::parser::ParseError,
) -> IoError {
    IoError::malformed(path, FORMAT, format!("{name} element {i} of {count}: {e}"))
}

/// Refuses what the writer could not write or read back.
pub(super) fn check_cloud(path: &Path, cloud: &PointCloud, ascii: bool) -> Result<(), IoError> {
    attrs::check_attribute_names(path, FORMAT, &cloud.attributes, &RESERVED)?;
    if ascii {
        let finite = cloud.positions.iter().flatten().all(|v| v.is_finite())
            && cloud
                .normals
                .iter()
                .flatten()
                .flatten()
                .all(|v| v.is_finite())
            && cloud.attributes.values().all(|a| match a {
                Attribute::Scalar(v) => v.iter().all(|x| x.is_finite()),
                _ => true,
            });
        if !finite {
            return Err(non_finite_ascii(path));
        }
    }
    Ok(())
}

/// Refuses a mesh the writer could not write in ASCII.
pub(super) fn check_mesh(path: &Path, mesh: &TriMesh, ascii: bool) -> Result<(), IoError> {
    if ascii
        && !(mesh.vertices.iter().flatten().all(|v| v.is_finite())
            && mesh
                .normals
                .iter()
                .flatten()
                .flatten()
                .all(|v| v.is_finite()))
    {
        return Err(non_finite_ascii(path));
    }
    Ok(())
}

fn non_finite_ascii(path: &Path) -> IoError {
    IoError::new(
        path,
        IoErrorKind::Unsupported {
            format: "ASCII PLY",
            what: "NaN or infinite values (write binary PLY instead)",
        },
    )
}

fn scalar(name: &str, t: ScalarType) -> PropertyDef {
    PropertyDef::new(name.to_owned(), PropertyType::Scalar(t))
}

fn header(ascii: bool, comments: Vec<String>) -> Header {
    let mut header = Header::new();
    header.encoding = if ascii {
        Encoding::Ascii
    } else {
        Encoding::BinaryLittleEndian
    };
    header.comments.push("written by tosc".to_owned());
    header.comments.extend(comments);
    header
}

fn vertex_def(count: usize, normals: bool) -> ElementDef {
    let mut def = ElementDef::new("vertex".to_owned());
    def.count = count;
    for n in ["x", "y", "z"] {
        def.properties.add(scalar(n, ScalarType::Float));
    }
    if normals {
        for n in ["nx", "ny", "nz"] {
            def.properties.add(scalar(n, ScalarType::Float));
        }
    }
    def
}

/// Writes elements one at a time, reusing one map so no key is allocated per value.
struct ElementWriter<'d> {
    writer: Writer<DefaultElement>,
    def: &'d ElementDef,
    encoding: Encoding,
    row: DefaultElement,
}

impl<'d> ElementWriter<'d> {
    fn new(def: &'d ElementDef, encoding: Encoding) -> Self {
        let row = def
            .properties
            .keys()
            .map(|k| (k.clone(), Property::UChar(0)))
            .collect();
        Self {
            writer: Writer::new(),
            def,
            encoding,
            row,
        }
    }

    fn write(
        &mut self,
        w: &mut dyn Write,
        values: impl IntoIterator<Item = Property>,
    ) -> std::io::Result<()> {
        for (slot, v) in self.row.values_mut().zip(values) {
            *slot = v;
        }
        let mut w = w;
        match self.encoding {
            Encoding::Ascii => self.writer.write_ascii_element(&mut w, &self.row, self.def),
            Encoding::BinaryLittleEndian => self
                .writer
                .write_little_endian_element(&mut w, &self.row, self.def),
            Encoding::BinaryBigEndian => self
                .writer
                .write_big_endian_element(&mut w, &self.row, self.def),
        }?;
        Ok(())
    }
}

pub(super) fn write_cloud(
    w: &mut dyn Write,
    cloud: &PointCloud,
    ascii: bool,
) -> std::io::Result<()> {
    let mut header = header(ascii, attrs::attribute_comments(&cloud.attributes));
    let mut def = vertex_def(cloud.len(), cloud.normals.is_some());
    if cloud.colors.is_some() {
        for n in ["red", "green", "blue"] {
            def.properties.add(scalar(n, ScalarType::UChar));
        }
    }
    for (name, a) in &cloud.attributes {
        let t = match a {
            Attribute::Scalar(_) => ScalarType::Float,
            Attribute::Label { .. } => ScalarType::UInt,
            Attribute::Mask(_) => ScalarType::UChar,
        };
        def.properties.add(scalar(name, t));
    }
    header.elements.add(def.clone());
    let mut out = w;
    Writer::<DefaultElement>::new().write_header(&mut out, &header)?;
    let mut ew = ElementWriter::new(&def, header.encoding);
    let mut values = Vec::with_capacity(def.properties.len());
    for i in 0..cloud.len() {
        values.clear();
        values.extend(cloud.positions[i].map(Property::Float));
        if let Some(n) = &cloud.normals {
            values.extend(n[i].map(Property::Float));
        }
        if let Some(c) = &cloud.colors {
            values.extend(c[i].map(Property::UChar));
        }
        for a in cloud.attributes.values() {
            values.push(match a {
                Attribute::Scalar(v) => Property::Float(v[i]),
                Attribute::Label { values, .. } => Property::UInt(values[i]),
                Attribute::Mask(v) => Property::UChar(u8::from(v[i])),
            });
        }
        ew.write(out, values.drain(..))?;
    }
    Ok(())
}

pub(super) fn write_mesh(w: &mut dyn Write, mesh: &TriMesh, ascii: bool) -> std::io::Result<()> {
    let comments = if mesh.face_parts.is_some() {
        vec![attrs::parts_comment(&mesh.part_names)]
    } else {
        Vec::new()
    };
    let mut header = header(ascii, comments);
    let vdef = vertex_def(mesh.vertices.len(), mesh.normals.is_some());
    let mut fdef = ElementDef::new("face".to_owned());
    fdef.count = mesh.faces.len();
    fdef.properties.add(PropertyDef::new(
        "vertex_indices".to_owned(),
        PropertyType::List(ScalarType::UChar, ScalarType::UInt),
    ));
    if mesh.face_parts.is_some() {
        fdef.properties.add(scalar("part", ScalarType::UInt));
    }
    header.elements.add(vdef.clone());
    header.elements.add(fdef.clone());
    let mut out = w;
    Writer::<DefaultElement>::new().write_header(&mut out, &header)?;
    let mut ew = ElementWriter::new(&vdef, header.encoding);
    for (i, v) in mesh.vertices.iter().enumerate() {
        let n = mesh.normals.as_ref().map(|n| n[i].map(Property::Float));
        ew.write(
            out,
            v.map(Property::Float)
                .into_iter()
                .chain(n.into_iter().flatten()),
        )?;
    }
    let mut ew = ElementWriter::new(&fdef, header.encoding);
    for (i, f) in mesh.faces.iter().enumerate() {
        let part = mesh.face_parts.as_ref().map(|p| Property::UInt(p[i]));
        ew.write(
            out,
            std::iter::once(Property::ListUInt(f.to_vec())).chain(part),
        )?;
    }
    Ok(())
}
