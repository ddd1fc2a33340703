//! `NumPy` `.npy` arrays and `.npz` archives through `npyz` (and the `zip` crate it re-exports).
//!
//! NPY: a float32/float64 N×D array (D ≥ 3, either byte order, C or Fortran order): xyz, and
//! columns 3.. as scalar attributes `col3`, …. A 1-D array of 3N values is refused, since
//! nothing says it holds points.
//!
//! NPZ (see the [`super`] docs for the keys): every array is parsed as an NPY.
//!
//! Each array header is scanned here before `npyz` sees it: `npyz` allocates the declared
//! header length up front and multiplies the declared shape unchecked (an overflow panic),
//! so the header must be known to be plain `NumPy` output, with a shape whose data is present.

use std::io::{Cursor, Read, Write};
use std::path::Path;

use npyz::{DType, NpyFile, WriterBuilder};

use super::attrs::{self, Hints};
use super::{Geometry, IoError, IoErrorKind};
use crate::cloud::{Attribute, PointCloud, TriMesh};

/// Keys that may hold the positions, in the order they are looked for.
const POSITION_KEYS: [&str; 4] = ["points", "positions", "xyz", "pc"];
/// Keys the NPZ writer and reader give a meaning of their own.
const RESERVED: [&str; 8] = [
    "points",
    "positions",
    "xyz",
    "pc",
    "normals",
    "colors",
    "faces",
    "face_parts",
];
/// Suffix of the string array holding an attribute's label names.
const NAMES_SUFFIX: &str = "__names";

/// Deflate, the usual NPZ compression, expands at most ~1032×; allow that, plus slack for
/// small archives. Beyond that an entry is a decompression bomb.
const MAX_INFLATION: u64 = 1100;
const INFLATION_SLACK: u64 = 64 << 20;

/// An array's values in C (row-major) order.
#[derive(Debug)]
enum Values {
    Float(Vec<f64>),
    Int(Vec<i64>),
    Bool(Vec<bool>),
    Str(Vec<String>),
}

impl Values {
    fn len(&self) -> usize {
        match self {
            Self::Float(v) => v.len(),
            Self::Int(v) => v.len(),
            Self::Bool(v) => v.len(),
            Self::Str(v) => v.len(),
        }
    }

    fn kind(&self) -> &'static str {
        match self {
            Self::Float(_) => "float",
            Self::Int(_) => "integer",
            Self::Bool(_) => "bool",
            Self::Str(_) => "string",
        }
    }
}

#[derive(Debug)]
struct Array {
    shape: Vec<usize>,
    values: Values,
}

impl Array {
    /// Rows and columns of a 2-D array.
    fn matrix(&self) -> Option<(usize, usize)> {
        match self.shape[..] {
            [n, d] => Some((n, d)),
            _ => None,
        }
    }

    /// Length of a 1-D array.
    fn vector(&self) -> Option<usize> {
        match self.shape[..] {
            [n] => Some(n),
            _ => None,
        }
    }
}

/// Element types we read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Elem {
    F4,
    F8,
    I(u8),
    U(u8),
    Bool,
    Str,
}

/// A header scanned by [`scan_header`].
struct Header {
    elem: Elem,
    fortran: bool,
    shape: Vec<u64>,
}

/// The Python literal subset `NumPy` writes in headers: `{'key': value, ...}` with string,
/// `True`/`False` and integer-tuple values.
struct Scanner<'a> {
    s: &'a [u8],
    i: usize,
}

enum Literal {
    Str(String),
    Bool(bool),
    Ints(Vec<u64>),
}

impl Scanner<'_> {
    fn ws(&mut self) {
        while self.s.get(self.i).is_some_and(u8::is_ascii_whitespace) {
            self.i += 1;
        }
    }

    fn eat(&mut self, c: u8) -> bool {
        self.ws();
        if self.s.get(self.i) == Some(&c) {
            self.i += 1;
            true
        } else {
            false
        }
    }

    fn string(&mut self) -> Option<String> {
        self.ws();
        let quote = *self.s.get(self.i).filter(|&&c| c == b'\'' || c == b'"')?;
        self.i += 1;
        let mut out = Vec::new();
        loop {
            let c = *self.s.get(self.i)?;
            self.i += 1;
            match c {
                b'\\' => {
                    let e = *self.s.get(self.i)?;
                    self.i += 1;
                    if !matches!(e, b'\\' | b'\'' | b'"') {
                        return None;
                    }
                    out.push(e);
                }
                c if c == quote => break,
                c => out.push(c),
            }
        }
        String::from_utf8(out).ok()
    }

    fn word(&mut self, w: &str) -> bool {
        self.ws();
        if self.s[self.i..].starts_with(w.as_bytes()) {
            self.i += w.len();
            true
        } else {
            false
        }
    }

    fn ints(&mut self) -> Option<Vec<u64>> {
        let close = if self.eat(b'(') {
            b')'
        } else if self.eat(b'[') {
            b']'
        } else {
            return None;
        };
        let mut out = Vec::new();
        loop {
            if self.eat(close) {
                return Some(out);
            }
            self.ws();
            let start = self.i;
            while self.s.get(self.i).is_some_and(u8::is_ascii_digit) {
                self.i += 1;
            }
            let digits = std::str::from_utf8(&self.s[start..self.i]).ok()?;
            out.push(digits.parse().ok()?);
            // Python 2 wrote long integers with an `L` suffix.
            if self.s.get(self.i) == Some(&b'L') {
                self.i += 1;
            }
            if !self.eat(b',') {
                return self.eat(close).then_some(out);
            }
        }
    }

    fn literal(&mut self) -> Option<Literal> {
        self.ws();
        match self.s.get(self.i)? {
            b'\'' | b'"' => self.string().map(Literal::Str),
            b'(' | b'[' => self.ints().map(Literal::Ints),
            _ if self.word("True") => Some(Literal::Bool(true)),
            _ if self.word("False") => Some(Literal::Bool(false)),
            _ => None,
        }
    }

    /// The `descr`, `fortran_order` and `shape` entries; `None` for anything else `NumPy`
    /// would not write.
    fn dict(&mut self) -> Option<(String, bool, Vec<u64>)> {
        let (mut descr, mut fortran, mut shape) = (None, None, None);
        if !self.eat(b'{') {
            return None;
        }
        loop {
            if self.eat(b'}') {
                break;
            }
            let key = self.string()?;
            if !self.eat(b':') {
                return None;
            }
            let value = self.literal()?;
            let slot_taken = match (key.as_str(), value) {
                ("descr", Literal::Str(s)) => descr.replace(s).is_some(),
                ("fortran_order", Literal::Bool(b)) => fortran.replace(b).is_some(),
                ("shape", Literal::Ints(v)) => shape.replace(v).is_some(),
                ("descr" | "fortran_order" | "shape", _) => return None,
                _ => false,
            };
            if slot_taken {
                return None;
            }
            if !self.eat(b',') {
                if self.eat(b'}') {
                    break;
                }
                return None;
            }
        }
        self.ws();
        if self.i != self.s.len() {
            return None;
        }
        Some((descr?, fortran?, shape?))
    }
}

/// `(element type, item size)` of a plain `NumPy` type string such as `<f4`, `|b1`, `<U7`.
fn parse_descr(descr: &str) -> Option<(Elem, u64)> {
    let body = descr.strip_prefix(['<', '>', '|', '=']).unwrap_or(descr);
    let mut chars = body.chars();
    let kind = chars.next()?;
    let size: u64 = chars.as_str().parse().ok()?;
    Some(match (kind, size) {
        ('f', 4) => (Elem::F4, 4),
        ('f', 8) => (Elem::F8, 8),
        ('i', 1 | 2 | 4 | 8) => (Elem::I(size as u8), size),
        ('u', 1 | 2 | 4 | 8) => (Elem::U(size as u8), size),
        ('b', 1) => (Elem::Bool, 1),
        ('U', n) => (Elem::Str, n.checked_mul(4)?),
        ('S' | 'a', n) => (Elem::Str, n),
        _ => return None,
    })
}

fn scan_header(path: &Path, bytes: &[u8], what: &str) -> Result<(Header, usize), IoError> {
    let bad = |detail: String| IoError::malformed(path, "NPY", format!("{what}{detail}"));
    if !bytes.starts_with(b"\x93NUMPY") || bytes.len() < 10 {
        return Err(bad("not an NPY array (no \\x93NUMPY magic)".into()));
    }
    let (len, start) = match bytes[6] {
        1 => (u64::from(u16::from_le_bytes([bytes[8], bytes[9]])), 10),
        2 | 3 => match bytes.get(8..12) {
            Some(&[a, b, c, d]) => (u64::from(u32::from_le_bytes([a, b, c, d])), 12),
            _ => return Err(bad("the file ends inside the header".into())),
        },
        v => return Err(bad(format!("unsupported NPY version {v}"))),
    };
    let end = usize::try_from(len)
        .ok()
        .and_then(|l| l.checked_add(start))
        .filter(|&e| e <= bytes.len())
        .ok_or_else(|| {
            bad(format!(
                "the header claims {len} bytes but the file has {}",
                bytes.len()
            ))
        })?;
    let (descr, fortran, shape) = Scanner {
        s: &bytes[start..end],
        i: 0,
    }
    .dict()
    .ok_or_else(|| {
        bad("the header is not a plain NumPy dict of descr, fortran_order and shape".into())
    })?;
    let (elem, item_size) = parse_descr(&descr).ok_or_else(|| {
        bad(format!(
            "unsupported dtype {descr:?} (need float, int, bool or string)"
        ))
    })?;
    let count = shape
        .iter()
        .try_fold(1u64, |a, &d| a.checked_mul(d))
        .and_then(|c| c.checked_mul(item_size));
    let available = (bytes.len() - end) as u64;
    match count {
        Some(need) if need <= available => {}
        _ => {
            return Err(bad(format!(
                "the header declares shape {shape:?} of {descr}, more than the {available} data bytes hold"
            )));
        }
    }
    Ok((
        Header {
            elem,
            fortran,
            shape,
        },
        end,
    ))
}

fn parse_array(path: &Path, bytes: &[u8], what: &str) -> Result<Array, IoError> {
    let (header, _) = scan_header(path, bytes, what)?;
    let bad = |e: std::io::Error| IoError::malformed(path, "NPY", format!("{what}{e}"));
    let npy = NpyFile::new(bytes).map_err(bad)?;
    if npy.shape() != header.shape.as_slice() {
        return Err(IoError::malformed(
            path,
            "NPY",
            format!("{what}the header's shape is ambiguous"),
        ));
    }
    let ints = |v: Vec<i64>| Values::Int(v);
    let mut values = match header.elem {
        Elem::F4 => Values::Float(
            npy.into_vec::<f32>()
                .map_err(bad)?
                .into_iter()
                .map(f64::from)
                .collect(),
        ),
        Elem::F8 => Values::Float(npy.into_vec::<f64>().map_err(bad)?),
        Elem::I(1) => ints(
            npy.into_vec::<i8>()
                .map_err(bad)?
                .into_iter()
                .map(i64::from)
                .collect(),
        ),
        Elem::I(2) => ints(
            npy.into_vec::<i16>()
                .map_err(bad)?
                .into_iter()
                .map(i64::from)
                .collect(),
        ),
        Elem::I(4) => ints(
            npy.into_vec::<i32>()
                .map_err(bad)?
                .into_iter()
                .map(i64::from)
                .collect(),
        ),
        Elem::I(_) => ints(npy.into_vec::<i64>().map_err(bad)?),
        Elem::U(1) => ints(
            npy.into_vec::<u8>()
                .map_err(bad)?
                .into_iter()
                .map(i64::from)
                .collect(),
        ),
        Elem::U(2) => ints(
            npy.into_vec::<u16>()
                .map_err(bad)?
                .into_iter()
                .map(i64::from)
                .collect(),
        ),
        Elem::U(4) => ints(
            npy.into_vec::<u32>()
                .map_err(bad)?
                .into_iter()
                .map(i64::from)
                .collect(),
        ),
        Elem::U(_) => ints(
            npy.into_vec::<u64>()
                .map_err(bad)?
                .into_iter()
                // Past i64::MAX is no label nor index; -1 makes every use refuse it.
                .map(|v| i64::try_from(v).unwrap_or(-1))
                .collect(),
        ),
        Elem::Bool => Values::Bool(npy.into_vec::<bool>().map_err(bad)?),
        Elem::Str => Values::Str(npy.into_vec::<String>().map_err(bad)?),
    };
    let shape: Vec<usize> = header.shape.iter().map(|&d| d as usize).collect();
    let expected: usize = shape.iter().product();
    if values.len() != expected {
        return Err(IoError::malformed(
            path,
            "NPY",
            format!("{what}{} values read for shape {shape:?}", values.len()),
        ));
    }
    if header.fortran
        && let [n, d] = shape[..]
    {
        values = match values {
            Values::Float(v) => Values::Float(transpose(&v, n, d)),
            Values::Int(v) => Values::Int(transpose(&v, n, d)),
            Values::Bool(v) => Values::Bool(transpose(&v, n, d)),
            Values::Str(v) => Values::Str(transpose(&v, n, d)),
        };
    } else if header.fortran && shape.len() > 2 {
        return Err(IoError::malformed(
            path,
            "NPY",
            format!("{what}Fortran-ordered arrays of more than 2 dimensions are not supported"),
        ));
    }
    Ok(Array { shape, values })
}

/// Column-major n×d (as stored with `fortran_order`) to row-major.
fn transpose<T: Clone>(v: &[T], n: usize, d: usize) -> Vec<T> {
    let mut out = Vec::with_capacity(v.len());
    for i in 0..n {
        for j in 0..d {
            out.push(v[j * n + i].clone());
        }
    }
    out
}

/// Named float columns.
type Columns = Vec<(String, Vec<f32>)>;

/// Positions and the extra columns (`col3`, …) of an N×D float array.
fn positions(
    path: &Path,
    format: &'static str,
    name: &str,
    a: &Array,
) -> Result<(Vec<[f32; 3]>, Columns), IoError> {
    let invalid = |detail: String| IoError::new(path, IoErrorKind::Invalid(detail));
    let Some((n, d)) = a.matrix().filter(|&(_, d)| d >= 3) else {
        let hint = if a.shape.len() == 1 {
            " (a flat array of 3N values says nothing about its layout: reshape it to N×3)"
        } else {
            ""
        };
        return Err(invalid(format!(
            "{format} positions {name:?} have shape {:?}, need N×3 or N×D with D ≥ 3{hint}",
            a.shape
        )));
    };
    if d > super::MAX_COLUMNS {
        return Err(invalid(format!(
            "{format} positions {name:?} have {d} columns, at most {} are supported",
            super::MAX_COLUMNS
        )));
    }
    let Values::Float(v) = &a.values else {
        return Err(invalid(format!(
            "{format} positions {name:?} are {}, need float32 or float64",
            a.values.kind()
        )));
    };
    let positions = v
        .chunks_exact(d)
        .map(|r| [r[0] as f32, r[1] as f32, r[2] as f32])
        .collect();
    let extra = (3..d)
        .map(|j| {
            let col = (0..n).map(|i| v[i * d + j] as f32).collect();
            (format!("col{j}"), col)
        })
        .collect();
    Ok((positions, extra))
}

pub(super) fn read_npy(path: &Path, bytes: &[u8]) -> Result<PointCloud, IoError> {
    let array = parse_array(path, bytes, "")?;
    let (positions, extra) = positions(path, "NPY", "array", &array)?;
    let mut cloud = PointCloud::from_positions(positions);
    for (name, col) in extra {
        cloud.attributes.insert(name, Attribute::Scalar(col));
    }
    Ok(cloud)
}

/// Reads every `.npy` entry of the archive, within the decompression budget.
fn read_entries(path: &Path, bytes: &[u8]) -> Result<Vec<(String, Array)>, IoError> {
    let bad = |detail: String| IoError::malformed(path, "NPZ", detail);
    let mut zip = npyz::zip::ZipArchive::new(Cursor::new(bytes))
        .map_err(|e| bad(format!("not a zip archive: {e}")))?;
    let mut budget = (bytes.len() as u64)
        .saturating_mul(MAX_INFLATION)
        .saturating_add(INFLATION_SLACK);
    let mut arrays = Vec::new();
    for i in 0..zip.len() {
        let mut file = zip
            .by_index(i)
            .map_err(|e| bad(format!("entry {i}: {e}")))?;
        if file.is_dir() {
            continue;
        }
        let Some(name) = npyz::npz::array_name_from_file_name(file.name()).map(str::to_owned)
        else {
            tracing::debug!("NPZ entry {:?} is not an array: skipped", file.name());
            continue;
        };
        let mut data = Vec::new();
        (&mut file)
            .take(budget.saturating_add(1))
            .read_to_end(&mut data)
            .map_err(|e| bad(format!("entry {name:?}: {e}")))?;
        let used = data.len() as u64;
        if used > budget {
            return Err(bad(format!(
                "entry {name:?} decompresses to more than {MAX_INFLATION}× the archive size"
            )));
        }
        budget -= used;
        let array = parse_array(path, &data, &format!("array {name:?}: "))?;
        arrays.push((name, array));
    }
    Ok(arrays)
}

pub(super) fn read_npz(path: &Path, bytes: &[u8]) -> Result<Geometry, IoError> {
    let arrays = read_entries(path, bytes)?;
    let get = |key: &str| arrays.iter().find(|(n, _)| n == key).map(|(_, a)| a);
    let invalid = |detail: String| IoError::new(path, IoErrorKind::Invalid(detail));

    let pos_key = POSITION_KEYS
        .iter()
        .find(|k| get(k).is_some())
        .map(|k| (*k).to_owned())
        .or_else(|| {
            arrays
                .iter()
                .find(|(_, a)| {
                    a.matrix().is_some_and(|(_, d)| d >= 3) && matches!(a.values, Values::Float(_))
                })
                .map(|(n, _)| n.clone())
        });
    let Some(pos_key) = pos_key else {
        return Err(if arrays.is_empty() {
            IoError::new(path, IoErrorKind::Empty)
        } else {
            invalid(format!(
                "no positions: no array named {} and no float N×3 array",
                POSITION_KEYS.join(", ")
            ))
        });
    };
    let pos_array = get(&pos_key).ok_or_else(|| invalid("positions vanished".into()))?;
    let (positions, extra) = positions(path, "NPZ", &pos_key, pos_array)?;
    let n = positions.len();

    let mut hints = Hints::default();
    for (name, a) in &arrays {
        if let (Some(attr), Values::Str(names)) = (name.strip_suffix(NAMES_SUFFIX), &a.values) {
            hints.labels.insert(attr.to_owned(), names.clone());
        }
    }

    let normals = match get("normals") {
        Some(a) => Some(triples(a, n).ok_or_else(|| {
            invalid(format!(
                "normals have shape {:?} ({}), need {n}×3 float",
                a.shape,
                a.values.kind()
            ))
        })?),
        None => None,
    };

    if let Some(faces_array) = get("faces") {
        return mesh(
            path,
            faces_array,
            get("face_parts"),
            &hints,
            positions,
            normals,
        );
    }

    let mut cloud = PointCloud::from_positions(positions);
    cloud.normals = normals.map(|v| v.into_iter().map(to_f32x3).collect());
    if let Some(a) = get("colors") {
        cloud.colors = Some(colors(a, n).ok_or_else(|| {
            invalid(format!(
                "colors have shape {:?} ({}), need {n}×3 uint8 or float 0..1",
                a.shape,
                a.values.kind()
            ))
        })?);
    }
    for (name, col) in extra {
        cloud.attributes.insert(name, Attribute::Scalar(col));
    }
    for (name, a) in &arrays {
        if *name == pos_key
            || RESERVED.contains(&name.as_str())
            || name.ends_with(NAMES_SUFFIX)
            || a.vector() != Some(n)
        {
            continue;
        }
        let attribute = match &a.values {
            Values::Bool(v) => Attribute::Mask(v.clone()),
            Values::Int(v) => hints.int_attribute(name, v),
            Values::Float(v) => Attribute::Scalar(v.iter().map(|&x| x as f32).collect()),
            Values::Str(_) => continue,
        };
        cloud.attributes.insert(name.clone(), attribute);
    }
    Ok(Geometry::Cloud(cloud))
}

/// An NPZ mesh: `faces` (M×3) and optional `face_parts` (M) over the points.
fn mesh(
    path: &Path,
    faces_array: &Array,
    parts_array: Option<&Array>,
    hints: &Hints,
    positions: Vec<[f32; 3]>,
    normals: Option<Vec<[f64; 3]>>,
) -> Result<Geometry, IoError> {
    let invalid = |detail: String| IoError::new(path, IoErrorKind::Invalid(detail));
    let faces = index_triples(faces_array).ok_or_else(|| {
        invalid(format!(
            "faces have shape {:?} ({}), need M×3 non-negative integers",
            faces_array.shape,
            faces_array.values.kind()
        ))
    })?;
    let m = faces.len();
    let face_parts = match parts_array {
        Some(a) => Some(labels(a, m).ok_or_else(|| {
            invalid(format!(
                "face_parts have shape {:?} ({}), need {m} non-negative integers",
                a.shape,
                a.values.kind()
            ))
        })?),
        None => None,
    };
    let part_names = if face_parts.is_some() {
        hints.labels.get("face_parts").cloned().unwrap_or_default()
    } else {
        Vec::new()
    };
    Ok(Geometry::Mesh(TriMesh {
        vertices: positions,
        faces,
        normals: normals.map(|v| v.into_iter().map(to_f32x3).collect()),
        face_parts,
        part_names,
    }))
}

fn to_f32x3(v: [f64; 3]) -> [f32; 3] {
    v.map(|x| x as f32)
}

/// Rows of an n×3 float array.
fn triples(a: &Array, n: usize) -> Option<Vec<[f64; 3]>> {
    let Values::Float(v) = &a.values else {
        return None;
    };
    (a.matrix()? == (n, 3)).then(|| v.chunks_exact(3).map(|r| [r[0], r[1], r[2]]).collect())
}

/// Rows of an M×3 integer array of vertex indices.
fn index_triples(a: &Array) -> Option<Vec<[u32; 3]>> {
    let Values::Int(v) = &a.values else {
        return None;
    };
    if a.matrix()?.1 != 3 {
        return None;
    }
    v.chunks_exact(3)
        .map(|r| {
            Some([
                u32::try_from(r[0]).ok()?,
                u32::try_from(r[1]).ok()?,
                u32::try_from(r[2]).ok()?,
            ])
        })
        .collect()
}

/// A 1-D array of m non-negative integers.
fn labels(a: &Array, m: usize) -> Option<Vec<u32>> {
    let Values::Int(v) = &a.values else {
        return None;
    };
    if a.vector()? != m {
        return None;
    }
    v.iter().map(|&x| u32::try_from(x).ok()).collect()
}

/// Colours from an n×3 integer (0..255) or float (0..1) array.
fn colors(a: &Array, n: usize) -> Option<Vec<[u8; 3]>> {
    if a.matrix()? != (n, 3) {
        return None;
    }
    match &a.values {
        Values::Int(v) => Some(
            v.chunks_exact(3)
                .map(|r| [0, 1, 2].map(|k| r[k].clamp(0, 255) as u8))
                .collect(),
        ),
        Values::Float(v) => Some(
            v.chunks_exact(3)
                .map(|r| [0, 1, 2].map(|k| (r[k] * 255.0).round().clamp(0.0, 255.0) as u8))
                .collect(),
        ),
        Values::Bool(_) | Values::Str(_) => None,
    }
}

/// Refuses attribute names NPZ cannot hold apart from our own keys.
pub(super) fn check_cloud(path: &Path, cloud: &PointCloud) -> Result<(), IoError> {
    attrs::check_attribute_names(path, "NPZ", &cloud.attributes, &RESERVED)?;
    if let Some(name) = cloud.attributes.keys().find(|k| k.ends_with(NAMES_SUFFIX)) {
        return Err(IoError::new(
            path,
            IoErrorKind::Invalid(format!(
                "attribute name {name:?} ends with {NAMES_SUFFIX:?}, which NPZ uses for label names"
            )),
        ));
    }
    Ok(())
}

pub(super) fn write_npy(w: &mut dyn Write, cloud: &PointCloud) -> std::io::Result<()> {
    let mut buf = Vec::new();
    let mut writer = npyz::WriteOptions::new()
        .default_dtype()
        .shape(&[cloud.len() as u64, 3])
        .writer(&mut buf)
        .begin_nd()?;
    writer.extend(cloud.positions.iter().flatten().copied())?;
    writer.finish()?;
    w.write_all(&buf)
}

type Npz = npyz::npz::NpzWriter<Cursor<Vec<u8>>>;

fn options() -> npyz::zip::write::FileOptions {
    npyz::zip::write::FileOptions::default()
}

fn put<T: npyz::AutoSerialize + Copy>(
    npz: &mut Npz,
    name: &str,
    shape: &[u64],
    values: impl IntoIterator<Item = T>,
) -> std::io::Result<()> {
    let mut writer = npz
        .array::<T>(name, options())?
        .default_dtype()
        .shape(shape)
        .begin_nd()?;
    writer.extend(values)?;
    writer.finish()
}

fn put_names(npz: &mut Npz, name: &str, names: &[String]) -> std::io::Result<()> {
    let width = names
        .iter()
        .map(|s| s.chars().count())
        .max()
        .unwrap_or(0)
        .max(1);
    let dtype = DType::Plain(
        format!("<U{width}")
            .parse()
            .map_err(std::io::Error::other)?,
    );
    let mut writer = npz
        .array::<String>(&format!("{name}{NAMES_SUFFIX}"), options())?
        .dtype(dtype)
        .shape(&[names.len() as u64])
        .begin_nd()?;
    for s in names {
        writer.push(s)?;
    }
    writer.finish()
}

fn finish(npz: &mut Npz, w: &mut dyn Write) -> std::io::Result<()> {
    let cursor = npz.zip_writer().finish()?;
    w.write_all(cursor.get_ref())
}

pub(super) fn write_npz_cloud(w: &mut dyn Write, cloud: &PointCloud) -> std::io::Result<()> {
    let n = cloud.len() as u64;
    let mut npz = Npz::new(Cursor::new(Vec::new()));
    put(
        &mut npz,
        "points",
        &[n, 3],
        cloud.positions.iter().flatten().copied(),
    )?;
    if let Some(normals) = &cloud.normals {
        put(
            &mut npz,
            "normals",
            &[n, 3],
            normals.iter().flatten().copied(),
        )?;
    }
    if let Some(colors) = &cloud.colors {
        put(
            &mut npz,
            "colors",
            &[n, 3],
            colors.iter().flatten().copied(),
        )?;
    }
    for (name, a) in &cloud.attributes {
        match a {
            Attribute::Scalar(v) => put(&mut npz, name, &[n], v.iter().copied())?,
            Attribute::Label { values, names } => {
                put(&mut npz, name, &[n], values.iter().copied())?;
                put_names(&mut npz, name, names)?;
            }
            Attribute::Mask(v) => put(&mut npz, name, &[n], v.iter().copied())?,
        }
    }
    finish(&mut npz, w)
}

pub(super) fn write_npz_mesh(w: &mut dyn Write, mesh: &TriMesh) -> std::io::Result<()> {
    let n = mesh.vertices.len() as u64;
    let m = mesh.faces.len() as u64;
    let mut npz = Npz::new(Cursor::new(Vec::new()));
    put(
        &mut npz,
        "points",
        &[n, 3],
        mesh.vertices.iter().flatten().copied(),
    )?;
    if let Some(normals) = &mesh.normals {
        put(
            &mut npz,
            "normals",
            &[n, 3],
            normals.iter().flatten().copied(),
        )?;
    }
    put(
        &mut npz,
        "faces",
        &[m, 3],
        mesh.faces.iter().flatten().copied(),
    )?;
    if let Some(parts) = &mesh.face_parts {
        put(&mut npz, "face_parts", &[m], parts.iter().copied())?;
        put_names(&mut npz, "face_parts", &mesh.part_names)?;
    }
    finish(&mut npz, w)
}
