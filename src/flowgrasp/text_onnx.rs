//! A user's task-text encoder as ONNX (`--text-encoder FILE.onnx --tokenizer FILE.json`),
//! in place of the built-in `builtin-hash-v1` (contract: `docs/models.md`, "Text encoder").
//!
//! The tokenizer is a JSON word → id vocabulary: the sentence is split into words as the
//! built-in encoder does ([`super::text::words`]: lowercase, split on anything that is not a
//! letter or digit), each word looked up (`unk_id` when absent), cut to `max_length` ids
//! and, when `pad_id` is given, padded to `max_length`. The model maps `input_ids` i64
//! [1, L] to `embedding` f32 [1, text_dim]; its `tosc.text_encoder` names it, and a
//! `FlowGrasp` model must have been trained on that name.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use ort::session::Session;
use ort::value::TensorRef;
use serde::Deserialize;

use super::FlowGraspError;
use super::text::words;
use crate::models::ModelError;
use crate::models::runtime::{self, Backend, Dim, Dtype, ModelFile, TensorSpec};

/// The tokenizer file's layout.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Tokenizer {
    /// Word → id (words as [`words`] yields them: lowercase).
    pub vocab: BTreeMap<String, i64>,
    /// The id of a word not in the vocabulary.
    pub unk_id: i64,
    /// Pads every sentence to `max_length` ids when given.
    #[serde(default)]
    pub pad_id: Option<i64>,
    /// At most this many ids per sentence (≥ 1).
    pub max_length: usize,
}

impl Tokenizer {
    /// Reads a tokenizer JSON file.
    ///
    /// # Errors
    /// [`FlowGraspError::Tokenizer`] naming the file and what is wrong.
    pub fn read(path: &Path) -> Result<Self, FlowGraspError> {
        let bad = |detail: String| FlowGraspError::Tokenizer {
            path: path.to_owned(),
            detail,
        };
        let text = std::fs::read_to_string(path).map_err(|e| bad(e.to_string()))?;
        let t: Self = serde_json::from_str(&text).map_err(|e| {
            bad(format!(
                "{e} (expected {{\"vocab\": {{word: id}}, \"unk_id\": id, \"max_length\": n, \"pad_id\": id?}})"
            ))
        })?;
        if t.max_length == 0 {
            return Err(bad("max_length must be at least 1".into()));
        }
        Ok(t)
    }

    /// The ids of a sentence.
    #[must_use]
    pub fn ids(&self, sentence: &str) -> Vec<i64> {
        let mut ids: Vec<i64> = words(sentence)
            .iter()
            .map(|w| self.vocab.get(w).copied().unwrap_or(self.unk_id))
            .take(self.max_length)
            .collect();
        if let Some(pad) = self.pad_id {
            ids.resize(self.max_length, pad);
        }
        if ids.is_empty() {
            // An empty sentence still needs one token for a [1, L] input.
            ids.push(self.pad_id.unwrap_or(self.unk_id));
        }
        ids
    }
}

/// A loaded user text encoder.
pub struct TextEncoder {
    session: Mutex<Session>,
    tokenizer: Tokenizer,
    name: String,
    text_dim: usize,
    path: PathBuf,
}

impl std::fmt::Debug for TextEncoder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TextEncoder")
            .field("path", &self.path)
            .field("name", &self.name)
            .field("text_dim", &self.text_dim)
            .finish_non_exhaustive()
    }
}

impl TextEncoder {
    /// Loads an encoder and its tokenizer, checking the contract: metadata
    /// `tosc.model = text_encoder`, `tosc.version = 1`, `tosc.text_encoder` (its name),
    /// `tosc.text_dim`; input `input_ids` int64 [1, L], output `embedding` float32
    /// [1, text_dim].
    ///
    /// # Errors
    /// [`FlowGraspError::Model`] naming the file and what differs;
    /// [`FlowGraspError::Tokenizer`].
    pub fn load(model: &Path, tokenizer: &Path, backend: &Backend) -> Result<Self, FlowGraspError> {
        let file = ModelFile::read(model)?;
        for (key, want) in [("tosc.model", "text_encoder"), ("tosc.version", "1")] {
            let v = file.require(key)?;
            if v != want {
                return Err(ModelError::Metadata {
                    path: model.to_owned(),
                    key,
                    found: v.to_owned(),
                    expected: format!("`{want}`"),
                }
                .into());
            }
        }
        let name = file.require("tosc.text_encoder")?.trim().to_owned();
        if name.is_empty() || name == super::text::BUILTIN_ENCODER {
            return Err(ModelError::Metadata {
                path: model.to_owned(),
                key: "tosc.text_encoder",
                found: name,
                expected: format!(
                    "a name of its own (not empty, not {})",
                    super::text::BUILTIN_ENCODER
                ),
            }
            .into());
        }
        let text_dim = file.require_count("tosc.text_dim")?;
        file.check_signature(
            &[TensorSpec {
                name: "input_ids",
                dtype: Dtype::I64,
                shape: vec![Dim::Any, Dim::Any],
            }],
            &[TensorSpec {
                name: "embedding",
                dtype: Dtype::F32,
                shape: vec![
                    Dim::Any,
                    Dim::Fixed(i64::try_from(text_dim).unwrap_or(i64::MAX)),
                ],
            }],
        )?;
        let tokenizer = Tokenizer::read(tokenizer)?;
        runtime::install(backend)?;
        let session = file.session()?;
        Ok(Self {
            session: Mutex::new(session),
            tokenizer,
            name,
            text_dim,
            path: model.to_owned(),
        })
    }

    /// Its name (`tosc.text_encoder`).
    #[must_use]
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Embedding length.
    #[must_use]
    pub fn text_dim(&self) -> usize {
        self.text_dim
    }

    /// The embedding of a sentence.
    ///
    /// # Errors
    /// [`FlowGraspError::Model`] when the model fails or returns the wrong size.
    pub fn embed(&self, sentence: &str) -> Result<Vec<f32>, FlowGraspError> {
        let rt = |what: &'static str| {
            move |e: ort::Error| ModelError::Runtime {
                what,
                detail: e.to_string(),
            }
        };
        let ids = self.tokenizer.ids(sentence);
        let ids_t = TensorRef::from_array_view(([1, ids.len()], ids.as_slice()))
            .map_err(rt("cannot make the input_ids tensor"))?;
        let mut session = self
            .session
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let outputs = session
            .run(ort::inputs!["input_ids" => ids_t])
            .map_err(rt("the text encoder failed to run"))?;
        let (_, data) = outputs["embedding"]
            .try_extract_tensor::<f32>()
            .map_err(rt("cannot read the text embedding"))?;
        if data.len() != self.text_dim {
            return Err(ModelError::Runtime {
                what: "the text encoder returned a wrong-sized output",
                detail: format!(
                    "`embedding` has {} values, expected {}",
                    data.len(),
                    self.text_dim
                ),
            }
            .into());
        }
        Ok(data.to_vec())
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn tokenizer_maps_words_pads_and_cuts() {
        let t = Tokenizer {
            vocab: BTreeMap::from([("pour".into(), 2), ("mug".into(), 3)]),
            unk_id: 1,
            pad_id: Some(0),
            max_length: 4,
        };
        assert_eq!(t.ids("Pour, the MUG"), vec![2, 1, 3, 0]);
        assert_eq!(t.ids("pour pour pour pour pour"), vec![2, 2, 2, 2]);
        let unpadded = Tokenizer { pad_id: None, ..t };
        assert_eq!(unpadded.ids("mug"), vec![3]);
        assert_eq!(unpadded.ids(""), vec![1]);
    }
}
