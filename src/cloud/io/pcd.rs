//! Point Cloud Library PCD through `pcd-rs` (its `DynReader`/`DynWriter` take any schema):
//! ASCII, binary and `binary_compressed`.
//!
//! `x y z` → positions, `normal_x normal_y normal_z` → normals, `rgb`/`rgba` (PCL's packed
//! `0x00RRGGBB` stored in a float or an integer) → colours; every other single-value field
//! becomes an attribute (float → scalar, integer → label or mask, see [`super::attrs`]);
//! fields with several values per point (histograms) are skipped with a warning.
//!
//! The header is checked against the data before `pcd-rs` reads it: the crate allocates a
//! `binary_compressed` block and per-field vectors from header values unchecked.

use std::io::{Cursor, Write};
use std::path::Path;

use pcd_rs::{
    DataKind, DynReader, DynRecord, DynWriter, Field, PcdMeta, Schema, ValueKind, WriterInit,
};

use super::attrs::{self, Columns, Hints};
use super::{IoError, ensure_fits};
use crate::cloud::{Attribute, PointCloud};

const FORMAT: &str = "PCD";

/// Fields the writer uses itself; attributes may not take these names.
const RESERVED: [&str; 9] = [
    "x", "y", "z", "normal_x", "normal_y", "normal_z", "rgb", "rgba", "_",
];

/// LZF's best case: a 3-byte back reference expands to 264 bytes.
const LZF_MAX_RATIO: u64 = 88;

/// Where a field goes.
#[derive(Debug, Clone, Copy)]
enum Sink {
    Position(usize),
    Normal(usize),
    Color,
    Float(usize),
    Int(usize),
    Skip,
}

fn first_f64(f: &Field) -> Option<f64> {
    Some(match f {
        Field::I8(v) => f64::from(*v.first()?),
        Field::I16(v) => f64::from(*v.first()?),
        Field::I32(v) => f64::from(*v.first()?),
        Field::I64(v) => *v.first()? as f64,
        Field::U8(v) => f64::from(*v.first()?),
        Field::U16(v) => f64::from(*v.first()?),
        Field::U32(v) => f64::from(*v.first()?),
        Field::U64(v) => *v.first()? as f64,
        Field::F32(v) => f64::from(*v.first()?),
        Field::F64(v) => *v.first()?,
    })
}

fn first_i64(f: &Field) -> Option<i64> {
    Some(match f {
        Field::I8(v) => i64::from(*v.first()?),
        Field::I16(v) => i64::from(*v.first()?),
        Field::I32(v) => i64::from(*v.first()?),
        Field::I64(v) => *v.first()?,
        Field::U8(v) => i64::from(*v.first()?),
        Field::U16(v) => i64::from(*v.first()?),
        Field::U32(v) => i64::from(*v.first()?),
        // Values past i64::MAX are not labels; `Hints::int_attribute` makes them scalars.
        Field::U64(v) => i64::try_from(*v.first()?).unwrap_or(-1),
        Field::F32(_) | Field::F64(_) => return None,
    })
}

/// The packed colour bits of an `rgb`/`rgba` field.
fn packed_rgb(f: &Field) -> Option<u32> {
    match f {
        Field::F32(v) => v.first().map(|x| x.to_bits()),
        Field::U32(v) => v.first().copied(),
        Field::I32(v) => v.first().map(|&x| x as u32),
        _ => None,
    }
}

pub(super) fn read(path: &Path, bytes: &[u8]) -> Result<PointCloud, IoError> {
    let mut cursor = Cursor::new(bytes);
    let meta = PcdMeta::from_reader(&mut cursor)
        .map_err(|e| IoError::malformed(path, FORMAT, format!("bad header: {e}")))?;
    let data_start = usize::try_from(cursor.position()).unwrap_or(usize::MAX);
    check_sizes(path, &meta, bytes, data_start)?;
    let header_text = String::from_utf8_lossy(&bytes[..data_start.min(bytes.len())]);
    let header_lines = header_text.lines().count();
    let mut hints = Hints::default();
    for line in header_text.lines() {
        if let Some(c) = line.trim_start().strip_prefix('#') {
            hints.parse_comment(c.trim_start());
        }
    }

    let count = usize::try_from(meta.num_points).unwrap_or(usize::MAX);
    let mut columns = Records::new(path, &meta, count)?;
    let reader = DynReader::from_bytes(bytes)
        .map_err(|e| IoError::malformed(path, FORMAT, format!("bad header: {e}")))?;
    for (i, record) in reader.enumerate() {
        let DynRecord(values) = record.map_err(|e| {
            let at = if meta.data == DataKind::Ascii {
                format!("line {}", header_lines + i + 1)
            } else {
                format!("point {i}")
            };
            IoError::malformed(path, FORMAT, format!("{at}: {e}"))
        })?;
        columns.push(&values);
    }
    if columns.cols.positions.len() != count {
        return Err(IoError::malformed(
            path,
            FORMAT,
            format!(
                "the header declares {count} points but {} were read",
                columns.cols.positions.len()
            ),
        ));
    }
    Ok(columns.cols.into_cloud(&hints))
}

/// Refuses a header whose points cannot fit in the data that follows, before any is read.
fn check_sizes(
    path: &Path,
    meta: &PcdMeta,
    bytes: &[u8],
    data_start: usize,
) -> Result<(), IoError> {
    let available = bytes.len().saturating_sub(data_start);
    let n = meta.num_points;
    if n == 0 {
        return Err(IoError::new(path, super::IoErrorKind::Empty));
    }
    let mut record_bytes: u64 = 0;
    let mut tokens: u64 = 0;
    for f in &meta.field_defs {
        record_bytes = (f.kind.byte_size() as u64)
            .checked_mul(f.count)
            .and_then(|b| b.checked_add(record_bytes))
            .unwrap_or(u64::MAX);
        tokens = tokens.saturating_add(f.count);
    }
    match meta.data {
        DataKind::Binary => ensure_fits(path, FORMAT, "points", n, record_bytes, available),
        DataKind::Ascii => ensure_fits(
            path,
            FORMAT,
            "points",
            n,
            tokens.saturating_mul(2).saturating_sub(1),
            available,
        ),
        DataKind::BinaryCompressed => check_compressed(path, bytes, data_start, n, record_bytes),
    }
}

/// The columns being filled, and where each field of a record goes.
struct Records {
    sinks: Vec<Sink>,
    cols: Columns,
}

impl Records {
    fn new(path: &Path, meta: &PcdMeta, count: usize) -> Result<Self, IoError> {
        // `DynRecord` leaves padding fields (`_`) out, so sinks follow the other fields.
        let fields: Vec<_> = meta.field_defs.iter().filter(|f| !f.is_padding()).collect();
        let index = |name: &str| fields.iter().position(|f| f.name == name && f.count == 1);
        let triple = |names: [&str; 3]| match names.map(index) {
            [Some(a), Some(b), Some(c)] => Some([a, b, c]),
            _ => None,
        };
        let Some(xyz) = triple(["x", "y", "z"]) else {
            return Err(IoError::malformed(
                path,
                FORMAT,
                "no single-valued x, y and z fields",
            ));
        };
        let normals = triple(["normal_x", "normal_y", "normal_z"]);
        let rgb = index("rgb").or_else(|| index("rgba")).filter(|&i| {
            matches!(
                fields[i].kind,
                ValueKind::F32 | ValueKind::U32 | ValueKind::I32
            )
        });
        let mut sinks = vec![Sink::Skip; fields.len()];
        for (k, &i) in xyz.iter().enumerate() {
            sinks[i] = Sink::Position(k);
        }
        for (k, &i) in normals.iter().flatten().enumerate() {
            sinks[i] = Sink::Normal(k);
        }
        if let Some(i) = rgb {
            sinks[i] = Sink::Color;
        }
        let mut cols = Columns::with_capacity(count, normals.is_some(), rgb.is_some());
        for (i, f) in fields.iter().enumerate() {
            if !matches!(sinks[i], Sink::Skip) {
                continue;
            }
            if f.count != 1 {
                tracing::warn!(
                    "PCD field {:?} holds {} values per point: skipped: {}",
                    f.name,
                    f.count,
                    path.display()
                );
            } else if matches!(f.kind, ValueKind::F32 | ValueKind::F64) {
                sinks[i] = Sink::Float(cols.add_float(&f.name));
            } else {
                sinks[i] = Sink::Int(cols.add_int(&f.name));
            }
        }
        Ok(Self { sinks, cols })
    }

    fn push(&mut self, values: &[Field]) {
        let mut p = [0.0f32; 3];
        let mut nrm = [0.0f32; 3];
        let mut c = [0u8; 3];
        for (sink, field) in self.sinks.iter().zip(values) {
            match *sink {
                Sink::Position(k) => p[k] = first_f64(field).unwrap_or(f64::NAN) as f32,
                Sink::Normal(k) => nrm[k] = first_f64(field).unwrap_or(f64::NAN) as f32,
                Sink::Color => {
                    let bits = packed_rgb(field).unwrap_or(0);
                    c = [(bits >> 16) as u8, (bits >> 8) as u8, bits as u8];
                }
                Sink::Float(k) => self.cols.floats[k]
                    .1
                    .push(first_f64(field).unwrap_or(f64::NAN) as f32),
                Sink::Int(k) => self.cols.ints[k].1.push(first_i64(field).unwrap_or(0)),
                Sink::Skip => {}
            }
        }
        self.cols.push_point(p, nrm, c);
    }
}

/// `binary_compressed`: two little-endian u32 sizes, then LZF data. The sizes must agree with
/// the header and with the bytes present before `pcd-rs` allocates them.
fn check_compressed(
    path: &Path,
    bytes: &[u8],
    data_start: usize,
    points: u64,
    record_bytes: u64,
) -> Result<(), IoError> {
    let word = |at: usize| {
        bytes
            .get(at..at + 4)
            .and_then(|b| b.try_into().ok())
            .map(|b: [u8; 4]| u64::from(u32::from_le_bytes(b)))
    };
    let (Some(compressed), Some(uncompressed)) = (word(data_start), word(data_start + 4)) else {
        return Err(IoError::malformed(
            path,
            FORMAT,
            "binary_compressed data ends before its sizes",
        ));
    };
    let available = bytes.len().saturating_sub(data_start + 8) as u64;
    let expected = points.checked_mul(record_bytes);
    if expected != Some(uncompressed) {
        return Err(IoError::malformed(
            path,
            FORMAT,
            format!(
                "binary_compressed block decompresses to {uncompressed} bytes, but {points} points need {}",
                expected.map_or_else(|| "more than 2^64".to_owned(), |e| e.to_string())
            ),
        ));
    }
    if compressed > available {
        return Err(IoError::malformed(
            path,
            FORMAT,
            format!("binary_compressed block of {compressed} bytes, but only {available} follow"),
        ));
    }
    if uncompressed > compressed.saturating_mul(LZF_MAX_RATIO) {
        return Err(IoError::malformed(
            path,
            FORMAT,
            format!(
                "binary_compressed block of {compressed} bytes cannot decompress to {uncompressed}"
            ),
        ));
    }
    Ok(())
}

/// Refuses attribute names PCD cannot hold.
pub(super) fn check(path: &Path, cloud: &PointCloud) -> Result<(), IoError> {
    attrs::check_attribute_names(path, FORMAT, &cloud.attributes, &RESERVED)
}

fn to_io(e: pcd_rs::Error) -> std::io::Error {
    std::io::Error::other(e)
}

pub(super) fn write(w: &mut dyn Write, cloud: &PointCloud, ascii: bool) -> std::io::Result<()> {
    let mut schema: Vec<(String, ValueKind, u64)> = ["x", "y", "z"]
        .iter()
        .map(|n| ((*n).to_owned(), ValueKind::F32, 1))
        .collect();
    if cloud.normals.is_some() {
        for n in ["normal_x", "normal_y", "normal_z"] {
            schema.push((n.to_owned(), ValueKind::F32, 1));
        }
    }
    if cloud.colors.is_some() {
        // PCL's convention: the packed colour bits stored in a float.
        schema.push(("rgb".to_owned(), ValueKind::F32, 1));
    }
    for (name, a) in &cloud.attributes {
        let kind = match a {
            Attribute::Scalar(_) => ValueKind::F32,
            Attribute::Label { .. } => ValueKind::U32,
            Attribute::Mask(_) => ValueKind::U8,
        };
        schema.push((name.clone(), kind, 1));
    }
    let mut buf = Cursor::new(Vec::new());
    let mut writer: DynWriter<_> = WriterInit {
        width: cloud.len() as u64,
        height: 1,
        viewpoint: pcd_rs::ViewPoint::default(),
        data_kind: if ascii {
            DataKind::Ascii
        } else {
            DataKind::Binary
        },
        schema: Some(Schema::from_iter(schema)),
        version: None,
    }
    .build_from_writer(&mut buf)
    .map_err(to_io)?;
    let mut pushed = Ok(());
    for i in 0..cloud.len() {
        let mut fields: Vec<Field> = cloud.positions[i]
            .iter()
            .map(|&v| Field::F32(vec![v]))
            .collect();
        if let Some(n) = &cloud.normals {
            fields.extend(n[i].iter().map(|&v| Field::F32(vec![v])));
        }
        if let Some(c) = &cloud.colors {
            let [r, g, b] = c[i];
            fields.push(Field::F32(vec![pcd_rs::rgb_to_float(r, g, b)]));
        }
        for a in cloud.attributes.values() {
            fields.push(match a {
                Attribute::Scalar(v) => Field::F32(vec![v[i]]),
                Attribute::Label { values, .. } => Field::U32(vec![values[i]]),
                Attribute::Mask(v) => Field::U8(vec![u8::from(v[i])]),
            });
        }
        pushed = writer.push(&DynRecord(fields));
        if pushed.is_err() {
            break;
        }
    }
    // The writer panics if dropped unfinished, so finish before reporting a push error.
    let finished = writer.finish();
    pushed.map_err(to_io)?;
    finished.map_err(to_io)?;

    // Our comments go after pcd-rs's first (comment) line; PCD readers skip `#` lines.
    let bytes = buf.into_inner();
    let split = bytes.iter().position(|&b| b == b'\n').map_or(0, |i| i + 1);
    w.write_all(&bytes[..split])?;
    for c in attrs::attribute_comments(&cloud.attributes) {
        writeln!(w, "# {c}")?;
    }
    w.write_all(&bytes[split..])
}
