//! Grasp vectors in files: what `tosc grasp-metrics --grasps` and a batch case's reference
//! grasps read.
//!
//! JSON (`[[…], …]`, `[…]`, or `{"grasps": [[…]], "normalised": bool}`) or NPY/NPZ (a K×D
//! or D array; in an NPZ the key `grasps`, else `sample_qpos` — the reference's sampler
//! output, converted by `scripts/convert_reference_grasps.py` — else the first array).

use std::path::Path;

use super::{HandError, HandModel};
use crate::cloud::io::{IoError, read_arrays};

/// Grasp vectors read from a file, as stored.
#[derive(Debug, Clone, PartialEq)]
pub struct GraspFile {
    /// One vector per grasp.
    pub vectors: Vec<Vec<f32>>,
    /// What the file says of normalisation (JSON's `normalised`); `None` when it is silent.
    pub normalised: Option<bool>,
}

impl GraspFile {
    /// Reads `path` (format by extension: `.json`, else NPY/NPZ).
    ///
    /// # Errors
    /// [`HandError::Io`] when the file cannot be read; [`HandError::Invalid`] naming the file
    /// when it holds no grasp vectors.
    pub fn read(path: &Path) -> Result<Self, HandError> {
        let invalid = |detail: String| HandError::Invalid {
            path: path.to_path_buf(),
            detail,
        };
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .unwrap_or_default();
        let file = if ext == "json" {
            let text = std::fs::read_to_string(path).map_err(|e| IoError::new(path, e))?;
            let v: serde_json::Value =
                serde_json::from_str(&text).map_err(|e| invalid(format!("not JSON: {e}")))?;
            let (list, normalised) = match &v {
                serde_json::Value::Object(o) => (
                    o.get("grasps").cloned().unwrap_or(serde_json::Value::Null),
                    o.get("normalised").and_then(serde_json::Value::as_bool),
                ),
                other => (other.clone(), None),
            };
            let vectors = match serde_json::from_value::<Vec<Vec<f32>>>(list.clone()) {
                Ok(g) => g,
                Err(_) => vec![
                    serde_json::from_value::<Vec<f32>>(list)
                        .map_err(|_| invalid("expected a list of grasp vectors".into()))?,
                ],
            };
            Self {
                vectors,
                normalised,
            }
        } else {
            let arrays = read_arrays(path)?;
            let a = ["grasps", "sample_qpos"]
                .iter()
                .find_map(|k| arrays.iter().find(|a| a.name == *k))
                .or_else(|| arrays.first())
                .ok_or_else(|| invalid("no numeric array".into()))?;
            let d = match a.shape.as_slice() {
                [d] | [_, d] => *d,
                s => return Err(invalid(format!("grasp array must be K×D or D, is {s:?}"))),
            };
            if d == 0 {
                return Err(invalid("empty grasp array".into()));
            }
            Self {
                vectors: a
                    .values
                    .chunks_exact(d)
                    .map(|c| c.iter().map(|&v| v as f32).collect())
                    .collect(),
                normalised: None,
            }
        };
        if file.vectors.is_empty() || file.vectors.iter().any(Vec::is_empty) {
            return Err(invalid("no grasp vectors".into()));
        }
        Ok(file)
    }

    /// The vectors in physical units for `hand`: de-normalised when the file says so (else
    /// when `normalised`), each checked against the hand's layout.
    ///
    /// # Errors
    /// [`HandError::VectorLength`] for a vector of another length than the hand's layout.
    pub fn physical(
        &self,
        hand: &dyn HandModel,
        normalised: bool,
    ) -> Result<Vec<Vec<f32>>, HandError> {
        let dims = hand.layout().dims();
        let normalised = self.normalised.unwrap_or(normalised);
        self.vectors
            .iter()
            .map(|x| {
                if x.len() == dims {
                    Ok(if normalised {
                        hand.layout().denormalise(x)
                    } else {
                        x.clone()
                    })
                } else {
                    Err(HandError::VectorLength {
                        hand: hand.name().to_owned(),
                        expected: dims,
                        got: x.len(),
                    })
                }
            })
            .collect()
    }
}
