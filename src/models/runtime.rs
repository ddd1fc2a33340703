//! The ONNX runtime behind every model: `ort`'s API served either by tract (`ort-tract`,
//! pure Rust, the default) or by ONNX Runtime loaded at run time from a
//! `libonnxruntime.so` (for example the one in the `PyPI` `onnxruntime` 1.31 wheel).
//!
//! `ort` holds one API table per process (`ort::set_api`), so a process runs one backend:
//! the first model loaded installs it, and a later request for the other one is a
//! [`ModelError::BackendConflict`]. ONNX Runtime is not linked: the library is opened with
//! `libloading`, `OrtGetApiBase()->GetApi(ORT_API_VERSION)` gives the API table, and the
//! library stays loaded for the life of the process (`ort` calls into it until exit).
//!
//! Contract checks read the model's protobuf (through tract-onnx's parser, whichever
//! backend runs it) so the checks and their messages are the same for both backends.

use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::{Mutex, OnceLock};

use ort::session::Session;
use tract_onnx::pb;
use tract_onnx::prelude::Framework;

use super::ModelError;

/// Which implementation of the ONNX operators runs the models.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum Backend {
    /// tract, pure Rust, compiled in (the default).
    #[default]
    Tract,
    /// ONNX Runtime from this shared library (`libonnxruntime.so`).
    OnnxRuntime(PathBuf),
}

impl fmt::Display for Backend {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Tract => f.write_str("tract"),
            Self::OnnxRuntime(p) => write!(f, "ort:{}", p.display()),
        }
    }
}

impl FromStr for Backend {
    type Err = ModelError;

    /// `tract`, or `ort:PATH` / `onnxruntime:PATH` with the path of `libonnxruntime.so`.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let s = s.trim();
        if s.eq_ignore_ascii_case("tract") {
            return Ok(Self::Tract);
        }
        for prefix in ["ort:", "onnxruntime:"] {
            if let Some(path) = s.strip_prefix(prefix)
                && !path.is_empty()
            {
                return Ok(Self::OnnxRuntime(PathBuf::from(path)));
            }
        }
        Err(ModelError::UnknownBackend(s.to_owned()))
    }
}

/// The backend installed in this process, with the library it keeps loaded.
struct Active {
    backend: Backend,
    environment: ort::environment::Environment,
    _library: Option<libloading::Library>,
}

static ACTIVE: OnceLock<Active> = OnceLock::new();
/// Serialises installation, so two threads loading models at once agree on one backend.
static INSTALL: Mutex<()> = Mutex::new(());

/// The backend this process runs, if a model was loaded already.
#[must_use]
pub fn active_backend() -> Option<Backend> {
    ACTIVE.get().map(|a| a.backend.clone())
}

/// Installs `backend` as this process's `ort` API (idempotent for the same backend).
///
/// # Errors
/// [`ModelError::BackendConflict`] when another backend is installed already;
/// [`ModelError::Library`] when the ONNX Runtime library cannot be opened or lacks the
/// API version `ort` needs.
pub fn install(backend: &Backend) -> Result<(), ModelError> {
    let conflict = |active: &Backend| ModelError::BackendConflict {
        active: active.to_string(),
        requested: backend.to_string(),
    };
    if let Some(a) = ACTIVE.get() {
        return if a.backend == *backend {
            Ok(())
        } else {
            Err(conflict(&a.backend))
        };
    }
    let _guard = INSTALL
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    if let Some(a) = ACTIVE.get() {
        return if a.backend == *backend {
            Ok(())
        } else {
            Err(conflict(&a.backend))
        };
    }
    let (api, library) = match backend {
        Backend::Tract => (ort_tract::api(), None),
        Backend::OnnxRuntime(path) => {
            let (api, lib) = load_onnxruntime(path)?;
            (api, Some(lib))
        }
    };
    if !ort::set_api(api) {
        // Someone called `ort::set_api` outside this module.
        return Err(ModelError::BackendConflict {
            active: "another (set outside tosc::models)".into(),
            requested: backend.to_string(),
        });
    }
    let environment = ort::init()
        .with_name("tosc")
        .build()
        .map_err(|e| ModelError::Runtime {
            what: "cannot create the ONNX environment",
            detail: e.to_string(),
        })?;
    let _ = ACTIVE.set(Active {
        backend: backend.clone(),
        environment,
        _library: library,
    });
    Ok(())
}

/// Opens `libonnxruntime.so` and takes its API table.
#[allow(
    unsafe_code,
    reason = "calling into a C library loaded at run time has no safe form"
)]
fn load_onnxruntime(path: &Path) -> Result<(ort::sys::OrtApi, libloading::Library), ModelError> {
    let err = |detail: String| ModelError::Library {
        path: path.to_owned(),
        detail,
    };
    if !path.is_file() {
        return Err(err("no such file".into()));
    }
    // SAFETY: loading runs the library's initialisers; libonnxruntime's are sound to run
    // once per process, and the library is never unloaded (kept in `ACTIVE`).
    let library = unsafe { libloading::Library::new(path) }.map_err(|e| err(e.to_string()))?;
    // SAFETY: `OrtGetApiBase` has this signature in every ONNX Runtime release
    // (onnxruntime_c_api.h: `const OrtApiBase* ORT_API_CALL OrtGetApiBase(void)`).
    let get_base: libloading::Symbol<
        '_,
        unsafe extern "system" fn() -> *const ort::sys::OrtApiBase,
    > = unsafe { library.get(b"OrtGetApiBase\0") }
        .map_err(|e| err(format!("no OrtGetApiBase symbol: {e}")))?;
    // SAFETY: the function takes no arguments and returns a pointer to a static table.
    let base = unsafe { get_base() };
    if base.is_null() {
        return Err(err("OrtGetApiBase returned null".into()));
    }
    // SAFETY: `base` is non-null and points to the library's static OrtApiBase.
    let api = unsafe { ((*base).GetApi)(ort::sys::ORT_API_VERSION) };
    if api.is_null() {
        // SAFETY: as above; the version string is a static NUL-terminated string.
        let version = unsafe { std::ffi::CStr::from_ptr(((*base).GetVersionString)()) }
            .to_string_lossy()
            .into_owned();
        return Err(err(format!(
            "ONNX Runtime {version} does not provide C API version {} (1.{} or newer is needed)",
            ort::sys::ORT_API_VERSION,
            ort::sys::ORT_API_VERSION
        )));
    }
    // SAFETY: `api` is non-null and points to the library's static OrtApi of the version
    // asked for, whose layout `ort-sys` mirrors; the table is copied, the library stays.
    let table = unsafe { (*api).clone() };
    Ok((table, library))
}

/// An element type of the ONNX contract.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dtype {
    /// 32-bit float (`tensor(float)`, ONNX elem type 1).
    F32,
    /// 64-bit signed integer (`tensor(int64)`, ONNX elem type 7): token ids.
    I64,
}

impl Dtype {
    fn onnx_code(self) -> i32 {
        match self {
            Self::F32 => 1,
            Self::I64 => 7,
        }
    }

    fn name(self) -> &'static str {
        match self {
            Self::F32 => "float32",
            Self::I64 => "int64",
        }
    }
}

/// One dimension of a contract shape.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dim {
    /// Any size (a symbolic dimension such as `batch`).
    Any,
    /// Exactly this size.
    Fixed(i64),
}

/// An input or output the contract requires.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TensorSpec {
    /// Its name in the graph.
    pub name: &'static str,
    /// Element type.
    pub dtype: Dtype,
    /// Shape.
    pub shape: Vec<Dim>,
}

/// The parsed model: its bytes and the parts of the protobuf the contract checks.
pub struct ModelFile {
    /// Where it came from.
    pub path: PathBuf,
    bytes: Vec<u8>,
    proto: pb::ModelProto,
}

fn describe_shape(dims: &[Option<pb::tensor_shape_proto::dimension::Value>]) -> String {
    let parts: Vec<String> = dims
        .iter()
        .map(|d| match d {
            Some(pb::tensor_shape_proto::dimension::Value::DimValue(v)) => v.to_string(),
            Some(pb::tensor_shape_proto::dimension::Value::DimParam(p)) => p.clone(),
            None => "?".into(),
        })
        .collect();
    format!("[{}]", parts.join(", "))
}

fn describe_spec(shape: &[Dim]) -> String {
    let parts: Vec<String> = shape
        .iter()
        .map(|d| match d {
            Dim::Any => "batch".into(),
            Dim::Fixed(v) => v.to_string(),
        })
        .collect();
    format!("[{}]", parts.join(", "))
}

impl ModelFile {
    /// Reads and parses an ONNX file.
    ///
    /// # Errors
    /// [`ModelError::Read`] or [`ModelError::Parse`].
    pub fn read(path: &Path) -> Result<Self, ModelError> {
        let bytes = std::fs::read(path).map_err(|source| ModelError::Read {
            path: path.to_owned(),
            source,
        })?;
        let proto = tract_onnx::onnx()
            .proto_model_for_read(&mut bytes.as_slice())
            .map_err(|e| ModelError::Parse {
                path: path.to_owned(),
                detail: e.to_string(),
            })?;
        if proto.graph.is_none() {
            return Err(ModelError::Parse {
                path: path.to_owned(),
                detail: "no graph".into(),
            });
        }
        Ok(Self {
            path: path.to_owned(),
            bytes,
            proto,
        })
    }

    /// The first 16 hex digits of the file's SHA-256: names the weights wherever the file
    /// lies.
    #[must_use]
    pub fn digest(&self) -> String {
        use sha2::{Digest, Sha256};
        use std::fmt::Write;
        Sha256::digest(&self.bytes)
            .iter()
            .take(8)
            .fold(String::with_capacity(16), |mut s, b| {
                let _ = write!(s, "{b:02x}"); // writing to a String cannot fail
                s
            })
    }

    /// A metadata value (`metadata_props`).
    #[must_use]
    pub fn metadata(&self, key: &str) -> Option<&str> {
        self.proto
            .metadata_props
            .iter()
            .find(|p| p.key == key)
            .map(|p| p.value.as_str())
    }

    /// A required metadata value.
    ///
    /// # Errors
    /// [`ModelError::MissingMetadata`].
    pub fn require(&self, key: &'static str) -> Result<&str, ModelError> {
        self.metadata(key)
            .ok_or_else(|| ModelError::MissingMetadata {
                path: self.path.clone(),
                key,
            })
    }

    /// A required metadata value that must parse as a positive integer.
    ///
    /// # Errors
    /// [`ModelError::MissingMetadata`] or [`ModelError::Metadata`].
    pub fn require_count(&self, key: &'static str) -> Result<usize, ModelError> {
        let v = self.require(key)?;
        v.trim()
            .parse::<usize>()
            .ok()
            .filter(|&n| n > 0)
            .ok_or_else(|| ModelError::Metadata {
                path: self.path.clone(),
                key,
                found: v.to_owned(),
                expected: "a positive integer".into(),
            })
    }

    /// Checks the graph's inputs and outputs against the contract: the same names in the
    /// same order, `f32`, and shapes that agree dimension by dimension.
    ///
    /// # Errors
    /// [`ModelError::Signature`] naming the first input or output that differs.
    pub fn check_signature(
        &self,
        inputs: &[TensorSpec],
        outputs: &[TensorSpec],
    ) -> Result<(), ModelError> {
        let Some(graph) = self.proto.graph.as_ref() else {
            return Err(ModelError::Parse {
                path: self.path.clone(),
                detail: "no graph".into(),
            });
        };
        // Initialisers may be listed as inputs by old exporters; they are not inputs.
        let inits: Vec<&str> = graph.initializer.iter().map(|t| t.name.as_str()).collect();
        let real_inputs: Vec<&pb::ValueInfoProto> = graph
            .input
            .iter()
            .filter(|i| !inits.contains(&i.name.as_str()))
            .collect();
        let real_outputs: Vec<&pb::ValueInfoProto> = graph.output.iter().collect();
        self.check_side("input", &real_inputs, inputs)?;
        self.check_side("output", &real_outputs, outputs)
    }

    fn check_side(
        &self,
        side: &str,
        found: &[&pb::ValueInfoProto],
        expected: &[TensorSpec],
    ) -> Result<(), ModelError> {
        let fail = |detail: String| ModelError::Signature {
            path: self.path.clone(),
            detail,
        };
        let names: Vec<&str> = found.iter().map(|v| v.name.as_str()).collect();
        let wanted: Vec<&str> = expected.iter().map(|s| s.name).collect();
        if names != wanted {
            return Err(fail(format!("{side}s are {names:?}, expected {wanted:?}")));
        }
        for (v, spec) in found.iter().zip(expected) {
            let Some(pb::type_proto::Value::TensorType(t)) =
                v.r#type.as_ref().and_then(|t| t.value.as_ref())
            else {
                return Err(fail(format!("{side} `{}` is not a tensor", spec.name)));
            };
            if t.elem_type != spec.dtype.onnx_code() {
                return Err(fail(format!(
                    "{side} `{}` has ONNX element type {}, expected {} ({})",
                    spec.name,
                    t.elem_type,
                    spec.dtype.onnx_code(),
                    spec.dtype.name()
                )));
            }
            let dims: Vec<Option<pb::tensor_shape_proto::dimension::Value>> = t
                .shape
                .as_ref()
                .map(|s| s.dim.iter().map(|d| d.value.clone()).collect())
                .unwrap_or_default();
            let ok = dims.len() == spec.shape.len()
                && dims.iter().zip(&spec.shape).all(|(d, s)| match (d, s) {
                    (_, Dim::Any) => true,
                    (
                        Some(pb::tensor_shape_proto::dimension::Value::DimValue(v)),
                        Dim::Fixed(w),
                    ) => v == w,
                    _ => false,
                });
            if !ok {
                return Err(fail(format!(
                    "{side} `{}` has shape {}, expected {}",
                    spec.name,
                    describe_shape(&dims),
                    describe_spec(&spec.shape)
                )));
            }
        }
        Ok(())
    }

    /// The same model with only the `outputs` named (in the file's order) and the nodes,
    /// initialisers and inputs they depend on: a cheaper graph for a caller that needs
    /// part of what the model computes (the DAE's scores without its decoder). `ort-tract`
    /// evaluates every output of a graph whatever a run asks for, so the cut has to be
    /// made in the file. A graph with subgraphs (`If`, `Loop`, `Scan` bodies read outer
    /// names implicitly) is returned whole.
    ///
    /// # Errors
    /// [`ModelError::Signature`] when an output named is not one of the model's.
    pub fn pruned(&self, outputs: &[&str]) -> Result<Self, ModelError> {
        use prost::Message;
        use std::collections::HashSet;
        let mut proto = self.proto.clone();
        let Some(graph) = proto.graph.as_mut() else {
            return Err(ModelError::Parse {
                path: self.path.clone(),
                detail: "no graph".into(),
            });
        };
        if let Some(missing) = outputs
            .iter()
            .find(|o| !graph.output.iter().any(|g| g.name == **o))
        {
            return Err(ModelError::Signature {
                path: self.path.clone(),
                detail: format!("it has no output `{missing}`"),
            });
        }
        let has_subgraphs = graph
            .node
            .iter()
            .flat_map(|n| &n.attribute)
            .any(|a| a.g.is_some() || !a.graphs.is_empty());
        if has_subgraphs {
            return Ok(self.clone_file());
        }
        graph.output.retain(|o| outputs.contains(&o.name.as_str()));
        // ONNX lists nodes in topological order, so one backward pass finds every node an
        // output depends on.
        let mut needed: HashSet<String> = outputs.iter().map(|&o| o.to_owned()).collect();
        let mut keep = vec![false; graph.node.len()];
        for (i, node) in graph.node.iter().enumerate().rev() {
            if node.output.iter().any(|o| needed.contains(o)) {
                keep[i] = true;
                needed.extend(node.input.iter().filter(|s| !s.is_empty()).cloned());
            }
        }
        let mut flags = keep.into_iter();
        graph.node.retain(|_| flags.next().unwrap_or(false));
        graph.initializer.retain(|t| needed.contains(&t.name));
        graph.input.retain(|v| needed.contains(&v.name));
        graph.value_info.retain(|v| needed.contains(&v.name));
        Ok(Self {
            path: self.path.clone(),
            bytes: proto.encode_to_vec(),
            proto,
        })
    }

    /// The same model with its batch dimension fixed to `batch`: every symbolic dimension
    /// that is the first of an input, wherever it appears in the graph's inputs, outputs
    /// and value infos, becomes `batch`. tract optimises a graph for the shapes it is
    /// given, and with concrete shapes it plans and packs its kernels ahead: a tract session
    /// that runs one cloud per call is 1.6–2× faster on the DAE so (`docs/performance.md`).
    #[must_use]
    pub fn with_batch(&self, batch: i64) -> Self {
        use pb::tensor_shape_proto::dimension::Value;
        use prost::Message;
        let mut proto = self.proto.clone();
        let Some(graph) = proto.graph.as_mut() else {
            return self.clone_file();
        };
        let first_dim = |v: &pb::ValueInfoProto| {
            let pb::type_proto::Value::TensorType(t) = v.r#type.as_ref()?.value.as_ref()?;
            match &t.shape.as_ref()?.dim.first()?.value {
                Some(Value::DimParam(p)) => Some(p.clone()),
                _ => None,
            }
        };
        let symbols: Vec<String> = graph.input.iter().filter_map(first_dim).collect();
        if symbols.is_empty() {
            return self.clone_file();
        }
        let infos = graph
            .input
            .iter_mut()
            .chain(graph.output.iter_mut())
            .chain(graph.value_info.iter_mut());
        for v in infos {
            if let Some(pb::type_proto::Value::TensorType(t)) =
                v.r#type.as_mut().and_then(|t| t.value.as_mut())
                && let Some(shape) = t.shape.as_mut()
            {
                for d in &mut shape.dim {
                    if matches!(&d.value, Some(Value::DimParam(p)) if symbols.contains(p)) {
                        d.value = Some(Value::DimValue(batch));
                    }
                }
            }
        }
        Self {
            path: self.path.clone(),
            bytes: proto.encode_to_vec(),
            proto,
        }
    }

    fn clone_file(&self) -> Self {
        Self {
            path: self.path.clone(),
            bytes: self.bytes.clone(),
            proto: self.proto.clone(),
        }
    }

    /// Names of the graph's inputs (initialisers listed as inputs left out).
    #[must_use]
    pub fn input_names(&self) -> Vec<&str> {
        self.proto.graph.as_ref().map_or_else(Vec::new, |g| {
            g.input
                .iter()
                .filter(|i| !g.initializer.iter().any(|t| t.name == i.name))
                .map(|i| i.name.as_str())
                .collect()
        })
    }

    /// Builds a session on the installed backend (the backend's default graph
    /// optimisations: none on tract).
    ///
    /// # Errors
    /// [`ModelError::Runtime`] when the backend rejects the model.
    pub fn session(&self) -> Result<Session, ModelError> {
        self.build_session(None)
    }

    /// Builds a session with every graph optimisation on: on tract `into_optimized` (fused
    /// ops, pre-packed weights; without it `ort-tract` runs the plain typed graph), on ONNX
    /// Runtime `ORT_ENABLE_ALL`. `FlowGrasp` uses it: its velocity net runs ten times per
    /// sample and was ≈ 3× faster so on tract.
    ///
    /// # Errors
    /// [`ModelError::Runtime`] when the backend rejects the model.
    pub fn session_optimised(&self) -> Result<Session, ModelError> {
        self.build_session(Some(ort::session::builder::GraphOptimizationLevel::All))
    }

    /// [`Self::session_optimised`], or the plain graph when the backend's optimiser refuses
    /// it (tract's declutter pass fails on some exported graphs; logged at debug level).
    ///
    /// # Errors
    /// [`ModelError::Runtime`] when the backend rejects the plain graph too.
    pub fn session_best(&self) -> Result<Session, ModelError> {
        self.session_optimised().or_else(|e| {
            tracing::debug!(path = %self.path.display(), "graph optimisation failed ({e}); running the plain graph");
            self.session()
        })
    }

    fn build_session(
        &self,
        level: Option<ort::session::builder::GraphOptimizationLevel>,
    ) -> Result<Session, ModelError> {
        let rt = |what: &'static str| {
            move |e: ort::Error| ModelError::Runtime {
                what,
                detail: e.to_string(),
            }
        };
        let Some(active) = ACTIVE.get() else {
            return Err(ModelError::Runtime {
                what: "cannot create an ONNX session",
                detail: "no backend installed (call runtime::install first)".into(),
            });
        };
        let mut builder = Session::builder(&active.environment)
            .map_err(rt("cannot create an ONNX session builder"))?;
        if let Some(level) = level {
            builder = builder
                .with_optimization_level(level)
                .map_err(|e| ModelError::Runtime {
                    what: "cannot set the graph optimisation level",
                    detail: e.to_string(),
                })?;
        }
        builder
            .commit_from_memory(&self.bytes)
            .map_err(rt("the backend cannot load the model"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backend_strings_parse() {
        assert_eq!("tract".parse::<Backend>().unwrap(), Backend::Tract);
        assert_eq!(
            "ort:/x/libonnxruntime.so".parse::<Backend>().unwrap(),
            Backend::OnnxRuntime(PathBuf::from("/x/libonnxruntime.so"))
        );
        assert!(matches!(
            "cuda".parse::<Backend>(),
            Err(ModelError::UnknownBackend(_))
        ));
        assert_eq!(
            Backend::OnnxRuntime("/l.so".into()).to_string(),
            "ort:/l.so"
        );
    }

    fn shipped_dae() -> ModelFile {
        ModelFile::read(&Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/models/dae.onnx"))
            .unwrap()
    }

    fn first_dims(file: &ModelFile) -> Vec<Option<pb::tensor_shape_proto::dimension::Value>> {
        let g = file.proto.graph.as_ref().unwrap();
        g.input
            .iter()
            .chain(&g.output)
            .map(|v| {
                let Some(pb::type_proto::Value::TensorType(t)) =
                    v.r#type.as_ref().and_then(|t| t.value.as_ref())
                else {
                    panic!("a tensor")
                };
                t.shape.as_ref().unwrap().dim[0].value.clone()
            })
            .collect()
    }

    #[test]
    fn pruning_keeps_what_the_outputs_need() {
        let full = shipped_dae();
        let scoring = full.pruned(&["mu", "sigma"]).unwrap();
        let g = scoring.proto.graph.as_ref().unwrap();
        let names: Vec<&str> = g.output.iter().map(|o| o.name.as_str()).collect();
        assert_eq!(names, ["mu", "sigma"]);
        // The shipped model's posterior reads the patches only: no decoder, no point head.
        assert_eq!(scoring.input_names(), ["centres", "neighbourhoods"]);
        let all = full.proto.graph.as_ref().unwrap();
        assert!(
            g.node.len() < all.node.len() * 2 / 3,
            "{} of {}",
            g.node.len(),
            all.node.len()
        );
        assert!(g.initializer.len() < all.initializer.len());
        assert!(!g.node.iter().any(|n| n.name.starts_with("point_head")));
        // It parses back from its own bytes, unchanged.
        let bytes = scoring.bytes.clone();
        let back = tract_onnx::onnx()
            .proto_model_for_read(&mut bytes.as_slice())
            .unwrap();
        assert_eq!(back, scoring.proto);
        // With every output named, every node stays.
        let same = full.pruned(&["mu", "sigma", "restored"]).unwrap();
        assert_eq!(same.proto.graph.as_ref().unwrap().node, all.node);
        let Err(e) = full.pruned(&["mu", "logits"]) else {
            panic!("an output the model lacks")
        };
        let e = e.to_string();
        assert!(
            e.contains("no output `logits`") && e.contains("dae.onnx"),
            "{e}"
        );
    }

    #[test]
    fn a_fixed_batch_replaces_the_batch_symbol() {
        use pb::tensor_shape_proto::dimension::Value;
        let full = shipped_dae();
        assert!(
            first_dims(&full)
                .iter()
                .all(|d| matches!(d, Some(Value::DimParam(_))))
        );
        let one = full.with_batch(1);
        assert!(
            first_dims(&one)
                .iter()
                .all(|d| *d == Some(Value::DimValue(1)))
        );
        // Only the batch changed: the contract's other dimensions hold.
        assert_eq!(
            one.proto.graph.as_ref().unwrap().node,
            full.proto.graph.as_ref().unwrap().node
        );
        // Fixed already: nothing to do.
        assert_eq!(one.with_batch(1).proto, one.proto);
    }

    #[test]
    fn a_missing_library_is_named() {
        let e = load_onnxruntime(Path::new("/nonexistent/libonnxruntime.so")).unwrap_err();
        assert!(
            e.to_string().contains("/nonexistent/libonnxruntime.so"),
            "{e}"
        );
    }
}
