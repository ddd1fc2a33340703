//! Plain-text points (`.xyz`, `.txt`, `.pts`), one per line. Hand-written: the format is a
//! convention, not a specification, and no crate reads its variants.
//!
//! Numbers are separated by whitespace or commas. Blank lines and lines starting with `#` or
//! `//` are skipped, and so is a first non-comment line that is not all numbers (a column
//! header) or that is a single integer (the point count of Leica PTS files). The first data
//! row fixes the column count: 3 = xyz, 6 = xyz + normals, any other count ≥ 3 = xyz + scalar
//! attributes `col3`, `col4`, … (0-based column numbers). Every later row must match.

use std::io::Write;
use std::path::Path;

use super::{IoError, MAX_COLUMNS};
use crate::cloud::{Attribute, PointCloud};

const FORMAT: &str = "XYZ";

fn split(line: &str) -> impl Iterator<Item = &str> {
    line.split(|c: char| c.is_whitespace() || c == ',')
        .filter(|t| !t.is_empty())
}

pub(super) fn read(path: &Path, bytes: &[u8]) -> Result<PointCloud, IoError> {
    let text = std::str::from_utf8(bytes).map_err(|e| {
        IoError::malformed(
            path,
            FORMAT,
            format!("not UTF-8 text (byte {})", e.valid_up_to()),
        )
    })?;
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut columns: Option<usize> = None;
    let mut first_content = true;
    let mut positions = Vec::new();
    let mut normals = Vec::new();
    let mut extra: Vec<Vec<f32>> = Vec::new();
    let mut row = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line_no = i + 1;
        let t = line.trim();
        if t.is_empty() || t.starts_with('#') || t.starts_with("//") {
            continue;
        }
        let header_candidate = std::mem::replace(&mut first_content, false);
        row.clear();
        let mut bad = None;
        for token in split(t) {
            if let Ok(v) = token.parse::<f32>() {
                row.push(v);
            } else {
                bad = Some(token);
                break;
            }
        }
        if header_candidate {
            let single_int = bad.is_none() && row.len() == 1 && t.parse::<u64>().is_ok();
            if bad.is_some() || single_int {
                continue;
            }
        }
        if let Some(token) = bad {
            return Err(IoError::malformed(
                path,
                FORMAT,
                format!("line {line_no}: {token:?} is not a number"),
            ));
        }
        let d = *columns.get_or_insert(row.len());
        if row.len() != d {
            return Err(IoError::malformed(
                path,
                FORMAT,
                format!(
                    "line {line_no}: {} numbers, but the first row has {d}",
                    row.len()
                ),
            ));
        }
        if d > MAX_COLUMNS {
            return Err(IoError::malformed(
                path,
                FORMAT,
                format!("line {line_no}: {d} numbers, at most {MAX_COLUMNS} columns are supported"),
            ));
        }
        if d < 3 {
            return Err(IoError::malformed(
                path,
                FORMAT,
                format!("line {line_no}: {d} numbers, need at least x y z"),
            ));
        }
        positions.push([row[0], row[1], row[2]]);
        if d == 6 {
            normals.push([row[3], row[4], row[5]]);
        } else {
            extra.resize_with(d - 3, Vec::new);
            for (col, v) in extra.iter_mut().zip(&row[3..]) {
                col.push(*v);
            }
        }
    }
    let mut cloud = PointCloud::from_positions(positions);
    if columns == Some(6) {
        cloud.normals = Some(normals);
    }
    for (k, values) in extra.into_iter().enumerate() {
        cloud
            .attributes
            .insert(format!("col{}", k + 3), Attribute::Scalar(values));
    }
    Ok(cloud)
}

pub(super) fn write(w: &mut dyn Write, cloud: &PointCloud) -> std::io::Result<()> {
    // `{}` prints the shortest text that parses back to the same f32, so the round trip is exact.
    if let Some(normals) = &cloud.normals {
        writeln!(w, "# x y z nx ny nz")?;
        for (p, n) in cloud.positions.iter().zip(normals) {
            writeln!(w, "{} {} {} {} {} {}", p[0], p[1], p[2], n[0], n[1], n[2])?;
        }
    } else {
        writeln!(w, "# x y z")?;
        for p in &cloud.positions {
            writeln!(w, "{} {} {}", p[0], p[1], p[2])?;
        }
    }
    Ok(())
}
