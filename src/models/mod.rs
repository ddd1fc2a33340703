//! ONNX models of the pipeline (stages 7–8, and later `FlowGrasp`), run through `ort`.
//!
//! - [`runtime`]: the backend choice — tract (pure Rust, the default) or ONNX Runtime from
//!   a `libonnxruntime.so` chosen at run time — and ONNX contract checks at load time;
//! - [`patch`]: FPS + KNN patches, computed in Rust once per cloud;
//! - [`dae`]: the 3D discriminative autoencoder: plausibility (Eq. 7) and restoration.
//!
//! The contracts (input and output names, shapes, dtypes, normalisation, metadata keys)
//! are in `docs/models.md`.

pub mod dae;
pub mod patch;
pub mod runtime;

use std::path::PathBuf;

pub use dae::{Dae, DaeOutput};
pub use patch::{Patches, patchify};
pub use runtime::Backend;

/// Why a model could not be loaded or run. Contract errors name the model file and what
/// differs from `docs/models.md`.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The model file could not be read.
    #[error("cannot read model {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The file is not an ONNX model.
    #[error("{path} is not an ONNX model: {detail}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's message.
        detail: String,
    },
    /// A metadata key the contract requires is absent.
    #[error("{path}: metadata key `{key}` is missing (docs/models.md lists the keys)")]
    MissingMetadata {
        /// The file.
        path: PathBuf,
        /// The key.
        key: &'static str,
    },
    /// A metadata value is not what this program can run.
    #[error("{path}: metadata `{key}` is `{found}`, expected {expected}")]
    Metadata {
        /// The file.
        path: PathBuf,
        /// The key.
        key: &'static str,
        /// The value in the file.
        found: String,
        /// What is accepted.
        expected: String,
    },
    /// An input or output differs from the contract (name, dtype or shape).
    #[error("{path}: {detail}")]
    Signature {
        /// The file.
        path: PathBuf,
        /// What differs, naming the input or output.
        detail: String,
    },
    /// The ONNX Runtime library could not be loaded or is too old.
    #[error("cannot use ONNX Runtime from {path}: {detail}")]
    Library {
        /// The library file.
        path: PathBuf,
        /// Why.
        detail: String,
    },
    /// The process already runs another backend (`ort` holds one API per process).
    #[error(
        "this process already uses the {active} backend; {requested} cannot be loaded beside it"
    )]
    BackendConflict {
        /// The backend in use.
        active: String,
        /// The backend asked for.
        requested: String,
    },
    /// A backend-specific string that does not parse (`tract`, `ort:/path/libonnxruntime.so`).
    #[error("unknown backend `{0}` (expected `tract` or `ort:/path/to/libonnxruntime.so`)")]
    UnknownBackend(String),
    /// The runtime failed to build a session or run the model.
    #[error("{what}: {detail}")]
    Runtime {
        /// What was being done.
        what: &'static str,
        /// The runtime's message.
        detail: String,
    },
    /// The cloud handed to a model cannot be used.
    #[error("invalid input cloud: {0}")]
    Input(String),
}
