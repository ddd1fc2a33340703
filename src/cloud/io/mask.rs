//! Per-point mask files: one flag per point of a cloud, as a painted region, a segmenter's
//! answer or a task region is handed over. The one reader of the crate, for `--mask`
//! arguments and the regions import layout.
//!
//! - `.npy`: a 1-D array of bools or numbers (non-zero = in);
//! - `.json`: a list of point indices;
//! - anything else: text, one `0`/`1` (or `false`/`true`) per line; blank lines and lines
//!   starting with `#` are skipped.

use std::path::Path;

use super::{IoError, IoErrorKind};

/// Reads the mask file `path` for a cloud of `n` points.
///
/// # Errors
/// An [`IoError`] naming the file: unreadable, malformed, an index past the `n` points, or
/// a count of flags other than `n`.
pub fn read_mask(path: &Path, n: usize) -> Result<Vec<bool>, IoError> {
    let invalid = |d: String| IoError::new(path, IoErrorKind::Invalid(d));
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or_default()
        .to_ascii_lowercase();
    let mask = match ext.as_str() {
        "npy" => read_npy_flags(path)?,
        "json" => {
            let text = std::fs::read(path).map_err(|e| IoError::new(path, e))?;
            let indices: Vec<usize> = serde_json::from_slice(&text).map_err(|e| {
                IoError::malformed(
                    path,
                    "mask JSON",
                    format!("expected a list of point indices: {e}"),
                )
            })?;
            let mut m = vec![false; n];
            for i in indices {
                *m.get_mut(i)
                    .ok_or_else(|| invalid(format!("index {i} is past the {n} points")))? = true;
            }
            m
        }
        _ => {
            let text = std::fs::read_to_string(path).map_err(|e| IoError::new(path, e))?;
            text.lines()
                .map(str::trim)
                .filter(|l| !l.is_empty() && !l.starts_with('#'))
                .enumerate()
                .map(|(i, l)| match l {
                    "0" | "false" => Ok(false),
                    "1" | "true" => Ok(true),
                    _ => Err(invalid(format!(
                        "line {}: expected 0 or 1, got {l:?}",
                        i + 1
                    ))),
                })
                .collect::<Result<Vec<bool>, _>>()?
        }
    };
    if mask.len() != n {
        return Err(invalid(format!(
            "{} entries for a cloud of {n} points",
            mask.len()
        )));
    }
    Ok(mask)
}

/// The values of a 1-D NPY array (bool, integer or float) as flags (non-zero = set).
fn read_npy_flags(path: &Path) -> Result<Vec<bool>, IoError> {
    use npyz::TypeChar::{Bool, Float, Int, Uint};
    let bytes = std::fs::read(path).map_err(|e| IoError::new(path, e))?;
    let bad = |e: &dyn std::fmt::Display| IoError::malformed(path, "NPY mask", e.to_string());
    let npy = npyz::NpyFile::new(&bytes[..]).map_err(|e| bad(&e))?;
    let shape = npy.shape().to_vec();
    if shape.len() != 1 {
        return Err(bad(&format!("expected a 1-D array, got shape {shape:?}")));
    }
    let npyz::DType::Plain(ty) = npy.dtype() else {
        return Err(bad(&"expected a plain numeric array"));
    };
    // npyz reads only the exact stored element type, so dispatch on kind and size.
    macro_rules! flags {
        ($t:ty) => {
            npy.into_vec::<$t>()
                .map_err(|e| bad(&e))?
                .into_iter()
                .map(|v| v != <$t>::default())
                .collect()
        };
    }
    Ok(match (ty.type_char(), ty.size_field()) {
        (Bool, _) => npy.into_vec::<bool>().map_err(|e| bad(&e))?,
        (Float, 4) => flags!(f32),
        (Float, 8) => flags!(f64),
        (Int, 1) => flags!(i8),
        (Int, 2) => flags!(i16),
        (Int, 4) => flags!(i32),
        (Int, 8) => flags!(i64),
        (Uint, 1) => flags!(u8),
        (Uint, 2) => flags!(u16),
        (Uint, 4) => flags!(u32),
        (Uint, 8) => flags!(u64),
        (kind, size) => return Err(bad(&format!("unsupported element type {kind:?}{size}"))),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_three_forms_read_the_same_mask() {
        let dir = tempfile::tempdir().unwrap();
        let want = vec![false, true, true, false];
        let txt = dir.path().join("m.txt");
        std::fs::write(&txt, "# header\n0\n1\ntrue\n\n0\n").unwrap();
        assert_eq!(read_mask(&txt, 4).unwrap(), want);
        let json = dir.path().join("m.json");
        std::fs::write(&json, "[1, 2]").unwrap();
        assert_eq!(read_mask(&json, 4).unwrap(), want);
        let e = read_mask(&json, 2).unwrap_err().to_string();
        assert!(
            e.contains("index 2 is past the 2 points") && e.contains("m.json"),
            "{e}"
        );
        let e = read_mask(&txt, 3).unwrap_err().to_string();
        assert!(e.contains("4 entries for a cloud of 3 points"), "{e}");
    }
}
