//! The `FlowGrasp` model: an encoder (shape patches, task mask, task text → condition) and
//! a velocity net (x, t, condition → dx/dt), two ONNX files checked against the contract of
//! `docs/models.md` ("`FlowGrasp`") when loaded, run on the DAE's backends
//! ([`crate::models::runtime`]: tract by default, ONNX Runtime when asked for).
//!
//! Before the encoder (here, in Rust): the shape resampled to `tosc.n_points`
//! (`resample_indices`, seed 0, like the DAE), centred at its bounding-box centre `c`
//! (`tosc.normalisation = bbox_centre`: metres, **not** scaled, since the hand's size is
//! absolute), split by [`patchify`]; the task mask follows each neighbourhood point.
//! After the velocity net: the last state de-normalised by the hand's layout, `c` added to
//! the translation ([`super::sampler::to_physical`]).

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use ort::session::Session;
use ort::value::TensorRef;
use serde::Serialize;

use super::FlowGraspError;
use super::frame::UpFrame;
use super::sampler::{Flow, SampleParams, VelocityField, integrate, noise};
use super::text::{BUILTIN_ENCODER, embed};
use super::text_onnx::TextEncoder;
use crate::geom::sampling::resample_indices;
use crate::hand::{HandModel, VectorLayout};
use crate::models::ModelError;
use crate::models::patch::patchify;
use crate::models::runtime::{self, Backend, Dim, Dtype, ModelFile, TensorSpec};

/// The contract version this code runs (`tosc.version`).
pub const FLOWGRASP_VERSION: &str = "1";
/// The normalisation this code applies (`tosc.normalisation`).
pub const FLOWGRASP_NORMALISATION: &str = "bbox_centre";
/// The encoder's file name in a model folder.
pub const ENCODER_FILE: &str = "flowgrasp_encoder.onnx";
/// The velocity net's file name in a model folder.
pub const VELOCITY_FILE: &str = "flowgrasp_velocity.onnx";
/// Where the shipped model lives, below `assets/` ([`crate::hand::assets::find`]).
pub const DEFAULT_MODEL_DIR: &str = "models";

/// What a loaded model declares (its metadata, checked).
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct FlowGraspInfo {
    /// The encoder file.
    pub encoder: PathBuf,
    /// The velocity file.
    pub velocity: PathBuf,
    /// The first 16 hex digits of the encoder's SHA-256 and of the velocity net's, joined
    /// by `+`: names the weights wherever the files lie.
    pub digest: String,
    /// The hand it was trained for (`tosc.hand`).
    pub hand: String,
    /// Grasp-vector dimensions (`tosc.dims`).
    pub dims: usize,
    /// Points per shape (`tosc.n_points`).
    pub n_points: usize,
    /// Patches (`tosc.n_groups`).
    pub n_groups: usize,
    /// Points per patch (`tosc.group_size`).
    pub group_size: usize,
    /// Condition length (`tosc.cond_dim`).
    pub cond_dim: usize,
    /// Text-embedding length (`tosc.text_dim`).
    pub text_dim: usize,
    /// The text encoder it was trained on (`tosc.text_encoder`).
    pub text_encoder: String,
    /// Whether it was trained with classifier-free guidance dropout (`tosc.guidance`,
    /// informational).
    pub guidance: bool,
}

/// A shape encoded for sampling: the condition and the frame of the grasps.
#[derive(Debug, Clone, PartialEq)]
pub struct Condition {
    /// The encoder's output, `cond_dim` values.
    pub cond: Vec<f32>,
    /// The shape's bounding-box centre (metres); translations are relative to it.
    pub centre: [f32; 3],
}

/// A loaded `FlowGrasp` model.
pub struct FlowGrasp {
    encoder: Mutex<Session>,
    velocity: Mutex<Session>,
    info: FlowGraspInfo,
    layout: VectorLayout,
}

// Shared between threads like the DAE.
const _: () = {
    const fn assert_send_sync<T: Send + Sync>() {}
    assert_send_sync::<FlowGrasp>();
};

impl std::fmt::Debug for FlowGrasp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FlowGrasp")
            .field("info", &self.info)
            .finish_non_exhaustive()
    }
}

fn metadata_err(file: &ModelFile, key: &'static str, found: &str, expected: String) -> ModelError {
    ModelError::Metadata {
        path: file.path.clone(),
        key,
        found: found.to_owned(),
        expected,
    }
}

/// Requires `key` to be exactly `want`.
fn require_eq(file: &ModelFile, key: &'static str, want: &str) -> Result<(), ModelError> {
    let v = file.require(key)?;
    if v == want {
        Ok(())
    } else {
        Err(metadata_err(file, key, v, format!("`{want}`")))
    }
}

/// The metadata both files carry, checked on its own (kind, version, hand, sizes).
fn read_info(
    file: &ModelFile,
    kind: &str,
    hand: &dyn HandModel,
) -> Result<FlowGraspInfo, ModelError> {
    require_eq(file, "tosc.model", kind)?;
    require_eq(file, "tosc.version", FLOWGRASP_VERSION)?;
    require_eq(file, "tosc.normalisation", FLOWGRASP_NORMALISATION)?;
    require_eq(file, "tosc.hand", hand.name())?;
    let dims = file.require_count("tosc.dims")?;
    if dims != hand.layout().dims() {
        return Err(metadata_err(
            file,
            "tosc.dims",
            &dims.to_string(),
            format!(
                "{} (the {} hand's layout)",
                hand.layout().dims(),
                hand.name()
            ),
        ));
    }
    let n_points = file.require_count("tosc.n_points")?;
    let n_groups = file.require_count("tosc.n_groups")?;
    let group_size = file.require_count("tosc.group_size")?;
    if n_groups.max(group_size) > n_points {
        return Err(metadata_err(
            file,
            "tosc.n_points",
            &n_points.to_string(),
            format!("at least n_groups ({n_groups}) and group_size ({group_size})"),
        ));
    }
    let cond_dim = file.require_count("tosc.cond_dim")?;
    let text_dim = file.require_count("tosc.text_dim")?;
    let text_encoder = file.require("tosc.text_encoder")?.trim().to_owned();
    if text_encoder.is_empty() {
        return Err(metadata_err(file, "tosc.text_encoder", "", "a name".into()));
    }
    if text_encoder == BUILTIN_ENCODER && text_dim != super::text::TEXT_DIM {
        return Err(metadata_err(
            file,
            "tosc.text_dim",
            &text_dim.to_string(),
            format!(
                "{} (the length of {BUILTIN_ENCODER})",
                super::text::TEXT_DIM
            ),
        ));
    }
    let guidance = match file.require("tosc.guidance")? {
        "on" => true,
        "off" => false,
        other => {
            return Err(metadata_err(
                file,
                "tosc.guidance",
                other,
                "`on` or `off`".into(),
            ));
        }
    };
    Ok(FlowGraspInfo {
        encoder: PathBuf::new(),
        velocity: PathBuf::new(),
        digest: String::new(),
        hand: hand.name().to_owned(),
        dims,
        n_points,
        n_groups,
        group_size,
        cond_dim,
        text_dim,
        text_encoder,
        guidance,
    })
}

fn to_i64(n: usize) -> i64 {
    i64::try_from(n).unwrap_or(i64::MAX)
}

fn rt(what: &'static str) -> impl Fn(ort::Error) -> ModelError {
    move |e| ModelError::Runtime {
        what,
        detail: e.to_string(),
    }
}

impl FlowGrasp {
    /// The two files of a model named by `path`: a folder holding [`ENCODER_FILE`] and
    /// [`VELOCITY_FILE`], or the encoder file itself, whose velocity file is beside it with
    /// `encoder` in the name replaced by `velocity` (`x_encoder.onnx` → `x_velocity.onnx`).
    ///
    /// # Errors
    /// [`ModelError::Read`] when a file is not there, or the encoder's name has no
    /// `encoder` to replace.
    pub fn resolve(path: &Path) -> Result<(PathBuf, PathBuf), ModelError> {
        let missing = |p: &Path, why: &str| ModelError::Read {
            path: p.to_owned(),
            source: std::io::Error::new(std::io::ErrorKind::NotFound, why.to_owned()),
        };
        let (enc, vel) = if path.is_dir() {
            (path.join(ENCODER_FILE), path.join(VELOCITY_FILE))
        } else {
            let name = path
                .file_name()
                .and_then(|n| n.to_str())
                .unwrap_or_default();
            if !name.contains("encoder") {
                return Err(missing(
                    path,
                    "a FlowGrasp model is a folder with flowgrasp_encoder.onnx and \
                     flowgrasp_velocity.onnx, or the encoder file (its name containing `encoder`)",
                ));
            }
            let vel_name = name.replacen("encoder", "velocity", 1);
            (path.to_owned(), path.with_file_name(vel_name))
        };
        for p in [&enc, &vel] {
            if !p.is_file() {
                return Err(missing(
                    p,
                    "no such file (FlowGrasp needs the encoder and the velocity net)",
                ));
            }
        }
        Ok((enc, vel))
    }

    /// The shipped model's folder (`assets/models/`, looked up like the other assets).
    ///
    /// # Errors
    /// [`ModelError::Read`] when no asset folder holds the encoder.
    pub fn default_path() -> Result<PathBuf, ModelError> {
        crate::hand::assets::find(&format!("{DEFAULT_MODEL_DIR}/{ENCODER_FILE}")).map_err(|e| {
            ModelError::Read {
                path: PathBuf::from(format!("assets/{DEFAULT_MODEL_DIR}/{ENCODER_FILE}")),
                source: std::io::Error::new(std::io::ErrorKind::NotFound, e.to_string()),
            }
        })
    }

    /// Loads a model (see [`Self::resolve`]) on `backend` for `hand`, checking both files'
    /// metadata and signatures and that they agree with each other and with the hand.
    ///
    /// # Errors
    /// [`ModelError`] naming the file and what differs.
    pub fn load(path: &Path, backend: &Backend, hand: &dyn HandModel) -> Result<Self, ModelError> {
        let (enc_path, vel_path) = Self::resolve(path)?;
        let enc = ModelFile::read(&enc_path)?;
        let vel = ModelFile::read(&vel_path)?;
        let mut info = read_info(&enc, "flowgrasp_encoder", hand)?;
        let vinfo = read_info(&vel, "flowgrasp_velocity", hand)?;
        // The pair must describe one model: the velocity's sizes against the encoder's.
        let pairs: [(&'static str, String, String); 6] = [
            (
                "tosc.cond_dim",
                vinfo.cond_dim.to_string(),
                info.cond_dim.to_string(),
            ),
            ("tosc.dims", vinfo.dims.to_string(), info.dims.to_string()),
            (
                "tosc.text_dim",
                vinfo.text_dim.to_string(),
                info.text_dim.to_string(),
            ),
            (
                "tosc.text_encoder",
                vinfo.text_encoder.clone(),
                info.text_encoder.clone(),
            ),
            (
                "tosc.n_groups",
                vinfo.n_groups.to_string(),
                info.n_groups.to_string(),
            ),
            (
                "tosc.group_size",
                vinfo.group_size.to_string(),
                info.group_size.to_string(),
            ),
        ];
        for (key, found, want) in pairs {
            if found != want {
                return Err(metadata_err(
                    &vel,
                    key,
                    &found,
                    format!("`{want}` as in the encoder {}", enc_path.display()),
                ));
            }
        }
        let (g, k, c, t, d) = (
            to_i64(info.n_groups),
            to_i64(info.group_size),
            to_i64(info.cond_dim),
            to_i64(info.text_dim),
            to_i64(info.dims),
        );
        let f32s = |name, shape| TensorSpec {
            name,
            dtype: Dtype::F32,
            shape,
        };
        enc.check_signature(
            &[
                f32s("centres", vec![Dim::Any, Dim::Fixed(g), Dim::Fixed(3)]),
                f32s(
                    "neighbourhoods",
                    vec![Dim::Any, Dim::Fixed(g), Dim::Fixed(k), Dim::Fixed(3)],
                ),
                f32s("mask", vec![Dim::Any, Dim::Fixed(g), Dim::Fixed(k)]),
                f32s("text", vec![Dim::Any, Dim::Fixed(t)]),
            ],
            &[f32s("cond", vec![Dim::Any, Dim::Fixed(c)])],
        )?;
        vel.check_signature(
            &[
                f32s("x", vec![Dim::Any, Dim::Fixed(d)]),
                f32s("t", vec![Dim::Any, Dim::Fixed(1)]),
                f32s("cond", vec![Dim::Any, Dim::Fixed(c)]),
            ],
            &[f32s("v", vec![Dim::Any, Dim::Fixed(d)])],
        )?;
        runtime::install(backend)?;
        let encoder = ModelFile::session_best(&enc)?;
        let velocity = ModelFile::session_best(&vel)?;
        info.encoder = enc_path;
        info.velocity = vel_path;
        info.digest = format!("{}+{}", enc.digest(), vel.digest());
        tracing::debug!(encoder = %info.encoder.display(), %backend, cond_dim = info.cond_dim, "FlowGrasp loaded");
        Ok(Self {
            encoder: Mutex::new(encoder),
            velocity: Mutex::new(velocity),
            info,
            layout: hand.layout().clone(),
        })
    }

    /// The shipped model on tract.
    ///
    /// # Errors
    /// As [`Self::load`] and [`Self::default_path`].
    pub fn load_default(hand: &dyn HandModel) -> Result<Self, ModelError> {
        Self::load(&Self::default_path()?, &Backend::Tract, hand)
    }

    /// What the model declares.
    #[must_use]
    pub fn info(&self) -> &FlowGraspInfo {
        &self.info
    }

    /// The hand layout its vectors are normalised by.
    #[must_use]
    pub fn layout(&self) -> &VectorLayout {
        &self.layout
    }

    /// The task text's embedding: the built-in encoder, or `encoder` (a user ONNX text
    /// encoder) — whichever the model was trained on (`tosc.text_encoder`).
    ///
    /// # Errors
    /// [`FlowGraspError::TextEncoder`] when the encoder is not the one the model was trained
    /// on; a failing user encoder.
    pub fn embed_text(
        &self,
        sentence: &str,
        encoder: Option<&TextEncoder>,
    ) -> Result<Vec<f32>, FlowGraspError> {
        let trained = &self.info.text_encoder;
        let given = encoder.map_or(BUILTIN_ENCODER, TextEncoder::name);
        if given != trained {
            return Err(FlowGraspError::TextEncoder {
                model: self.info.encoder.clone(),
                trained: trained.clone(),
                given: given.to_owned(),
            });
        }
        let v = match encoder {
            None => embed(sentence).to_vec(),
            Some(e) => e.embed(sentence)?,
        };
        if v.len() != self.info.text_dim {
            return Err(FlowGraspError::Input(format!(
                "the text embedding has {} values, the model takes {}",
                v.len(),
                self.info.text_dim
            )));
        }
        Ok(v)
    }

    /// [`FlowGrasp::encode`] of a shape whose up axis is `frame`'s: the shape is turned into
    /// the model's frame first (the flow's grasps come back through
    /// [`Flow::in_frame`] with the same frame).
    ///
    /// # Errors
    /// As [`FlowGrasp::encode`].
    pub fn encode_in(
        &self,
        frame: UpFrame,
        shape: &[[f32; 3]],
        mask: &[bool],
        text: &[f32],
    ) -> Result<Condition, FlowGraspError> {
        if frame.is_identity() {
            self.encode(shape, mask, text)
        } else {
            self.encode(&frame.to_model(shape), mask, text)
        }
    }

    /// Encodes a shape (metres, object frame; any count, resampled), its task mask (one
    /// flag per point) and the task text's embedding (`text_dim` values).
    ///
    /// # Errors
    /// [`FlowGraspError::Input`] for an empty or non-finite shape, a mask or text of the
    /// wrong length; [`FlowGraspError::Model`] when the encoder fails.
    pub fn encode(
        &self,
        shape: &[[f32; 3]],
        mask: &[bool],
        text: &[f32],
    ) -> Result<Condition, FlowGraspError> {
        let info = &self.info;
        if shape.is_empty() {
            return Err(FlowGraspError::Input("the shape has no points".into()));
        }
        if shape.iter().flatten().any(|v| !v.is_finite()) {
            return Err(FlowGraspError::Input(
                "the shape has non-finite coordinates".into(),
            ));
        }
        if mask.len() != shape.len() {
            return Err(FlowGraspError::Input(format!(
                "the task mask has {} flags for {} points",
                mask.len(),
                shape.len()
            )));
        }
        if text.len() != info.text_dim {
            return Err(FlowGraspError::Input(format!(
                "the text embedding has {} values, the model takes {}",
                text.len(),
                info.text_dim
            )));
        }
        let idx: Vec<usize> = if shape.len() == info.n_points {
            (0..shape.len()).collect()
        } else {
            resample_indices(shape.len(), info.n_points, 0)
                .map_err(|e| FlowGraspError::Input(e.to_string()))?
        };
        let pts: Vec<[f32; 3]> = idx.iter().map(|&i| shape[i]).collect();
        let msk: Vec<bool> = idx.iter().map(|&i| mask[i]).collect();
        let c = crate::cloud::Bounds::centre_radius(&pts).map_or([0.0; 3], |(c, _)| c);
        let centred: Vec<[f32; 3]> = pts
            .iter()
            .map(|p| [p[0] - c[0], p[1] - c[1], p[2] - c[2]])
            .collect();
        let patches = patchify(&centred, info.n_groups, info.group_size)
            .map_err(|e| FlowGraspError::Input(e.to_string()))?;
        let centres: Vec<f32> = patches.centres.iter().flatten().copied().collect();
        let neigh: Vec<f32> = patches.neighbourhoods.iter().flatten().copied().collect();
        let mask_f: Vec<f32> = patches
            .indices
            .iter()
            .map(|&i| {
                if msk.get(i).copied().unwrap_or(false) {
                    1.0
                } else {
                    0.0
                }
            })
            .collect();
        let (g, k) = (info.n_groups, info.group_size);
        let centres_t = TensorRef::from_array_view(([1, g, 3], centres.as_slice()))
            .map_err(rt("cannot make the centres tensor"))?;
        let neigh_t = TensorRef::from_array_view(([1, g, k, 3], neigh.as_slice()))
            .map_err(rt("cannot make the neighbourhoods tensor"))?;
        let mask_t = TensorRef::from_array_view(([1, g, k], mask_f.as_slice()))
            .map_err(rt("cannot make the mask tensor"))?;
        let text_t = TensorRef::from_array_view(([1, info.text_dim], text))
            .map_err(rt("cannot make the text tensor"))?;
        let mut session = self
            .encoder
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let outputs = session
            .run(ort::inputs![
                "centres" => centres_t,
                "neighbourhoods" => neigh_t,
                "mask" => mask_t,
                "text" => text_t
            ])
            .map_err(rt("the FlowGrasp encoder failed to run"))?;
        let (_, data) = outputs["cond"]
            .try_extract_tensor::<f32>()
            .map_err(rt("cannot read the encoder's output"))?;
        if data.len() != info.cond_dim {
            return Err(ModelError::Runtime {
                what: "the FlowGrasp encoder returned a wrong-sized output",
                detail: format!(
                    "`cond` has {} values, expected {}",
                    data.len(),
                    info.cond_dim
                ),
            }
            .into());
        }
        Ok(Condition {
            cond: data.to_vec(),
            centre: c,
        })
    }

    /// Draws `params.k` grasps: noise `x_0` (seeded), integrated by `params.solver` in
    /// `params.steps` steps, all K in one batch per velocity call, every state kept.
    ///
    /// # Errors
    /// [`FlowGraspError::Input`] for a condition of the wrong length or K = 0;
    /// [`FlowGraspError::Model`] when the velocity net fails.
    pub fn sample(&self, cond: &Condition, params: &SampleParams) -> Result<Flow, FlowGraspError> {
        let (dims, cd) = (self.info.dims, self.info.cond_dim);
        if cond.cond.len() != cd {
            return Err(FlowGraspError::Input(format!(
                "the condition has {} values, the model takes {cd}",
                cond.cond.len()
            )));
        }
        if params.k == 0 {
            return Err(FlowGraspError::Input("k must be at least 1".into()));
        }
        let mut session = self
            .velocity
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let mut field = OnnxField {
            session: &mut session,
            cond: cond.cond.repeat(params.k),
            k: params.k,
            dims,
            cond_dim: cd,
        };
        let x0 = noise(params.k, dims, params.seed);
        let flat = integrate(&mut field, x0, params.steps, params.solver)?;
        Ok(Flow::new(
            &flat,
            dims,
            cond.centre,
            *params,
            self.layout.clone(),
        ))
    }
}

/// The velocity net as a [`VelocityField`] over a batch of K grasps with one condition.
struct OnnxField<'a> {
    session: &'a mut Session,
    cond: Vec<f32>,
    k: usize,
    dims: usize,
    cond_dim: usize,
}

impl VelocityField for OnnxField<'_> {
    type Error = FlowGraspError;

    fn velocity(&mut self, x: &[f32], t: f32) -> Result<Vec<f32>, FlowGraspError> {
        let ts = vec![t; self.k];
        let x_t = TensorRef::from_array_view(([self.k, self.dims], x))
            .map_err(rt("cannot make the x tensor"))?;
        let t_t = TensorRef::from_array_view(([self.k, 1], ts.as_slice()))
            .map_err(rt("cannot make the t tensor"))?;
        let c_t = TensorRef::from_array_view(([self.k, self.cond_dim], self.cond.as_slice()))
            .map_err(rt("cannot make the cond tensor"))?;
        let outputs = self
            .session
            .run(ort::inputs!["x" => x_t, "t" => t_t, "cond" => c_t])
            .map_err(rt("the FlowGrasp velocity net failed to run"))?;
        let (_, v) = outputs["v"]
            .try_extract_tensor::<f32>()
            .map_err(rt("cannot read the velocity"))?;
        if v.len() != x.len() {
            return Err(ModelError::Runtime {
                what: "the FlowGrasp velocity net returned a wrong-sized output",
                detail: format!("`v` has {} values, expected {}", v.len(), x.len()),
            }
            .into());
        }
        if v.iter().any(|a| !a.is_finite()) {
            return Err(FlowGraspError::Input(format!(
                "the velocity net returned non-finite values at t = {t}"
            )));
        }
        Ok(v.to_vec())
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::flowgrasp::Solver;
    use crate::hand::shadow::ShadowHand;
    use crate::models::Backend;

    fn fixture(rel: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/data/flowgrasp")
            .join(rel)
    }

    fn hand() -> ShadowHand {
        ShadowHand::load_default().expect("the bundled Shadow hand loads")
    }

    /// A procedural mug's outer surface (1500 points: resampled to 2048) with its handle as
    /// the task region.
    fn mug() -> (Vec<[f32; 3]>, Vec<bool>) {
        let obj = crate::shapes::generate(crate::shapes::Category::Mug, 3);
        let cloud = crate::geom::sampling::sample_mesh(&obj.mesh, 1500, 0).unwrap();
        let (values, names) = cloud.labels("part").unwrap();
        let handle = u32::try_from(names.iter().position(|n| n == "handle").unwrap()).unwrap();
        let mask = values.iter().map(|&v| v == handle).collect();
        // Off the origin, so the centre matters.
        let pts = cloud
            .positions
            .iter()
            .map(|p| [p[0] + 0.3, p[1], p[2] + 0.1])
            .collect();
        (pts, mask)
    }

    #[test]
    fn the_fixture_pair_loads_and_samples() {
        let h = hand();
        let m = FlowGrasp::load(&fixture(""), &Backend::Tract, &h).unwrap();
        let info = m.info();
        assert_eq!((info.dims, info.cond_dim, info.text_dim), (31, 32, 64));
        assert_eq!(info.text_encoder, BUILTIN_ENCODER);
        assert!(!info.guidance);
        // Named by the encoder file too.
        let by_file = FlowGrasp::load(&fixture(ENCODER_FILE), &Backend::Tract, &h).unwrap();
        assert_eq!(by_file.info().velocity, info.velocity);

        let (pts, mask) = mug();
        let text = m.embed_text("pour water from the mug", None).unwrap();
        let cond = m.encode(&pts, &mask, &text).unwrap();
        assert_eq!(cond.cond.len(), 32);
        let b = crate::cloud::Bounds::centre_radius(&pts).unwrap().0;
        assert_eq!(cond.centre, b);
        // The mask and the text reach the condition.
        let none = m.encode(&pts, &vec![false; pts.len()], &text).unwrap();
        assert_ne!(none.cond, cond.cond);
        let other = m
            .encode(&pts, &mask, &m.embed_text("hold the mug", None).unwrap())
            .unwrap();
        assert_ne!(other.cond, cond.cond);

        let params = SampleParams {
            k: 5,
            steps: 4,
            ..SampleParams::default()
        };
        let flow = m.sample(&cond, &params).unwrap();
        assert_eq!(flow.states.len(), 5);
        assert_eq!(flow.states[0].len(), 5);
        assert_eq!(flow.grasps.len(), 5);
        assert_eq!(flow.grasps[0].len(), 31);
        // Step 0 is the seeded noise, grasp after grasp.
        let x0: Vec<f32> = flow.states[0].iter().flatten().copied().collect();
        assert_eq!(x0, noise(5, 31, 0));
        // Deterministic per seed, different across seeds.
        let again = m.sample(&cond, &params).unwrap();
        assert_eq!(again.states, flow.states);
        let other = m
            .sample(&cond, &SampleParams { seed: 1, ..params })
            .unwrap();
        assert_ne!(other.states[4], flow.states[4]);
        // One grasp alone follows the same path as in the batch (rows are independent).
        let one = m.sample(&cond, &SampleParams { k: 1, ..params }).unwrap();
        for (a, b) in one.states[4][0].iter().zip(&flow.states[4][0]) {
            approx::assert_relative_eq!(a, b, epsilon = 1e-5);
        }
        // The grasps are the last state, physical, translated by the centre, and pose.
        assert_eq!(flow.grasps, flow.physical_at(4).unwrap());
        assert!(h.posed_mesh(&flow.grasps[0]).is_ok());
        for solver in [Solver::Midpoint, Solver::Rk4] {
            let f = m.sample(&cond, &SampleParams { solver, ..params }).unwrap();
            assert_eq!(f.states.len(), 5);
            assert_ne!(f.states[4], flow.states[4]);
        }
    }

    #[test]
    fn contract_errors_name_the_file_and_what_differs() {
        let h = hand();
        let err = |rel: &str| {
            FlowGrasp::load(&fixture(rel), &Backend::Tract, &h)
                .unwrap_err()
                .to_string()
        };
        let e = err("bad_hand");
        assert!(
            e.contains("bad_hand/flowgrasp_velocity.onnx")
                && e.contains("tosc.hand")
                && e.contains("mano"),
            "{e}"
        );
        let e = err("bad_shape");
        assert!(
            e.contains("bad_shape/flowgrasp_velocity.onnx")
                && e.contains("input `x` has shape [batch, 30], expected [batch, 31]"),
            "{e}"
        );
        let e = err("bad_cond");
        assert!(
            e.contains("bad_cond/flowgrasp_velocity.onnx")
                && e.contains("tosc.cond_dim")
                && e.contains("48"),
            "{e}"
        );
        let e = err("nowhere");
        assert!(e.contains("nowhere"), "{e}");
        // A DAE is not a FlowGrasp encoder.
        let dir = tempfile::tempdir().unwrap();
        let dae = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/models/dae.onnx");
        std::fs::copy(&dae, dir.path().join(ENCODER_FILE)).unwrap();
        std::fs::copy(fixture(VELOCITY_FILE), dir.path().join(VELOCITY_FILE)).unwrap();
        let e = FlowGrasp::load(dir.path(), &Backend::Tract, &h)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(ENCODER_FILE) && e.contains("tosc.model") && e.contains("`dae`"),
            "{e}"
        );
        // An encoder file whose name has no `encoder`.
        let e = FlowGrasp::load(&dae, &Backend::Tract, &h)
            .unwrap_err()
            .to_string();
        assert!(e.contains("dae.onnx") && e.contains("encoder"), "{e}");
    }

    #[test]
    fn a_wrong_metadata_value_is_named() {
        // The fixture's velocity file with `tosc.version` = `2` (patched in the protobuf
        // bytes: the key, then the value field of one byte).
        let h = hand();
        let dir = tempfile::tempdir().unwrap();
        std::fs::copy(fixture(ENCODER_FILE), dir.path().join(ENCODER_FILE)).unwrap();
        let mut bytes = std::fs::read(fixture(VELOCITY_FILE)).unwrap();
        let key = b"tosc.version\x12\x011";
        let at = bytes
            .windows(key.len())
            .position(|w| w == key)
            .expect("tosc.version is stored");
        bytes[at + key.len() - 1] = b'2';
        std::fs::write(dir.path().join(VELOCITY_FILE), bytes).unwrap();
        let e = FlowGrasp::load(dir.path(), &Backend::Tract, &h)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(VELOCITY_FILE) && e.contains("tosc.version") && e.contains("`2`"),
            "{e}"
        );
    }

    #[test]
    fn a_user_text_encoder_must_be_the_trained_one() {
        let h = hand();
        let te = TextEncoder::load(
            &fixture("text_encoder.onnx"),
            &fixture("tokenizer.json"),
            &Backend::Tract,
        )
        .unwrap();
        assert_eq!(te.name(), "fixture-words-v1");
        let v = te.embed("pour water from the mug").unwrap();
        assert_eq!(v.len(), 64);
        assert_ne!(v, te.embed("hold the cup by the handle").unwrap());
        let builtin = FlowGrasp::load(&fixture(""), &Backend::Tract, &h).unwrap();
        let e = builtin
            .embed_text("pour", Some(&te))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("builtin-hash-v1") && e.contains("fixture-words-v1"),
            "{e}"
        );
        let user = FlowGrasp::load(&fixture("text_user"), &Backend::Tract, &h).unwrap();
        assert!(user.embed_text("pour", None).is_err());
        assert_eq!(
            user.embed_text("pour water from the mug", Some(&te))
                .unwrap(),
            v
        );
        // The tokenizer's file is named when it is wrong.
        let dir = tempfile::tempdir().unwrap();
        let bad = dir.path().join("tok.json");
        std::fs::write(&bad, r#"{"vocab": {}, "max_length": 4}"#).unwrap();
        let e = TextEncoder::load(&fixture("text_encoder.onnx"), &bad, &Backend::Tract)
            .unwrap_err()
            .to_string();
        assert!(e.contains("tok.json") && e.contains("unk_id"), "{e}");
    }

    #[test]
    fn bad_inputs_are_refused() {
        let h = hand();
        let m = FlowGrasp::load(&fixture(""), &Backend::Tract, &h).unwrap();
        let text = embed("pour").to_vec();
        let (pts, mask) = mug();
        assert!(m.encode(&[], &[], &text).is_err());
        assert!(m.encode(&pts, &mask[1..], &text).is_err());
        assert!(m.encode(&pts, &mask, &text[1..]).is_err());
        let cond = m.encode(&pts, &mask, &text).unwrap();
        assert!(
            m.sample(
                &cond,
                &SampleParams {
                    k: 0,
                    ..SampleParams::default()
                }
            )
            .is_err()
        );
        let short = Condition {
            cond: vec![0.0; 3],
            centre: [0.0; 3],
        };
        assert!(m.sample(&short, &SampleParams::default()).is_err());
    }
}
