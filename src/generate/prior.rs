//! The built-in, offline generator: shape priors fitted to the observation.
//!
//! The paper's generator (`ControlNet` on the depth view, then `Hunyuan3D`) hallucinates a
//! complete object that agrees with what was seen; how strongly it agrees is the `ControlNet`
//! scale λ. This generator does the same with the procedural category models of
//! [`crate::shapes`] as the prior:
//!
//! 1. **Template fit.** The category prompt C picks the shape model. `templates` objects
//!    are drawn from it (seeds `seed, seed + 1, …`), each sampled on its outer surface
//!    (`template_points`) and aligned onto the partial input with the scale-aware ICP of
//!    Eq. 1 (`geom::icp`, multi-start, input → template pairs since the input is partial).
//!    Each fit is scored by `rmse(P_in → T)² + mean d²(T_vis → P_in)`, where `T_vis` are
//!    the template points visible (HPR) from the depth stage's camera: the first term asks
//!    that every observed point lie on the template, the second that the template not
//!    show surface where the camera saw none. The best-scoring template is the prior `Q`
//!    (in the input frame, with its part labels).
//!
//!    With the sensor's position known (`PriorParams::sensor`), `T_vis` is seen from there.
//!    Each template's fit is also tried turned upside down (180° about either of its
//!    horizontal axes through its centroid, then refined), and of the fits whose up axis
//!    stands above the horizon of gravity's up (`PriorParams::gravity_up`, the object
//!    frame's +y by default) the best score wins (the best of all when none stands). The
//!    depth view's camera is the paper's estimated HPR viewpoint, often close to the
//!    horizon; a vessel's open end and its bottom look alike from there, and the
//!    point-to-surface distances alone cannot tell them apart. On the README's mug every
//!    template fitted upside down and scored 1.2× better so than upright; seen from the
//!    sensor the upright fit scores 3.8× better (`the_sensor_turns_the_readme_mug_upright`);
//!    gravity makes the upside-down fit rare without a sensor too (`docs/evaluation.md`, the
//!    YCB headline).
//! 2. **Symmetry.** Mirror planes (the template's x, y, z planes) and rotations (about its
//!    x, y, z axes; continuous if three test angles agree, then 8 images 45° apart) are
//!    detected on the template itself: a transform is a symmetry when under 1.5 % of the
//!    transformed template points lie farther than four times the template's median
//!    spacing from it (a mug's handle, 4 % of its surface, breaks its rotations).
//!    Every detected symmetry, mapped into the input frame by the fit, maps `P_in` to new
//!    evidence `S`: the images that land within the support radius of `Q` (the symmetry
//!    holds there) and not on `P_in` already. Evidence `E = P_in ∪ S`.
//! 3. **One candidate per λ ∈ [0, 1].** Each prior point `q` with its nearest evidence
//!    point `e` at distance `d`: if `d ≤ r` (supported), it moves to
//!    `q + λ·exp(−(d/r)²)·(e − q)` — a large λ snaps the prior onto the observed details;
//!    otherwise (`q` lies in a hole of the observation) it is kept only when its own uniform
//!    draw `u_q ≥ λ` — a large λ reproduces the holes, a small one trusts the prior.
//!    λ = 0 returns the fitted template; λ = 1 the observation (plus its symmetric images)
//!    resampled on the template's support. The support radius is
//!    `r = max(3 × median spacing of P_in, 1.5 × fit rmse)` unless set.
//!
//! Every generated point keeps the `part` label of its template point and a `supported`
//! mask (whether evidence was within `r`). The candidates are in the input frame
//! ([`ShapeFrame::Input`]), so alignment only refines them.
//!
//! A prompt that names no family ([`crate::shapes::prompt`]), or any prompt with
//! `generic_only`, replaces step 1 and 2 by the category-agnostic prior of
//! [`super::generic`] (the evidence from symmetries detected on the observation, the prior
//! the evidence with its free-space-carved hull); step 3 is the same.

use std::sync::atomic::AtomicBool;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::{
    GenerateError, GenerateOutput, GenerateRequest, Generated, Generator, ShapeFrame, check_cancel,
    geom,
};
use crate::cloud::{Attribute, PART, PointCloud};
use crate::geom::camera::Camera;
use crate::geom::hpr::{HprRadius, hpr};
use crate::geom::icp::{IcpParams, IcpResult, Pairing, icp, icp_from};
use crate::geom::kdtree::KdTree;
use crate::geom::sampling::resample;
use crate::geom::spacing::median_spacing;
use crate::geom::umeyama::Similarity;
use crate::shapes::surface::sample_outer_surface;
use crate::shapes::{Category, generate};

use super::generic::{GenericParams, fit_generic};

/// Parameters of the prior generator; every field has a default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PriorParams {
    /// Templates drawn from the category model and fitted (default 6).
    pub templates: usize,
    /// Points sampled on each template for fitting (default 4096).
    pub template_points: usize,
    /// Complete the observation by the template's symmetries (default true).
    pub symmetry: bool,
    /// Support radius `r`, metres; `None` = `max(3 × spacing, 1.5 × fit rmse)` (default).
    pub support_radius: Option<f32>,
    /// ICP of the template fit (default: `geom::icp` defaults, multi-start,
    /// input → template pairs).
    pub icp: IcpParams,
    /// Where the sensor that took the partial cloud was, in the cloud's frame, when known
    /// (default `None`). The fit's visibility term then looks from there instead of from
    /// the depth view's camera, and each template is also tried upside down (see the module
    /// docs, step 1).
    pub sensor: Option<[f32; 3]>,
    /// Gravity's "up" in the cloud's frame (default +y, the object frame's convention:
    /// the scanner, the benchmarks and the grasp stage's default share it); `None`: unknown.
    /// A template whose +y is its top at rest ([`Category::rests_upright`]: all but the
    /// hammer) is never fitted with its up axis below this horizon unless every fit is: without it, a vessel seen from near the horizon fits
    /// upside down as well as upright (module docs, step 1).
    pub gravity_up: Option<[f32; 3]>,
    /// The category-agnostic prior, for prompts that name no family (see
    /// [`super::generic`]).
    pub generic: GenericParams,
    /// Serve every prompt by the category-agnostic prior, even one that names a family
    /// (default false).
    pub generic_only: bool,
    /// A family's fitted template is refuted by the scan, and the category-agnostic prior
    /// serves instead, when the root of its score (step 1: the scan's rms distance to the
    /// template and the visible template's to the scan) exceeds this share of the scan's
    /// bounding-box diagonal (default 0.2; 0 never refutes). See `docs/evaluation.md`,
    /// "A family template refuted by the scan". Like `refute_under`, written into a session
    /// only when it is not the default, so that sessions recorded before the field keep
    /// their stage keys and replay bit for bit.
    #[serde(skip_serializing_if = "is_default_refute")]
    pub refute: f64,
    /// Under gravity ([`PriorParams::gravity_up`]), a family's fitted template is also
    /// refuted when more than this share of it lies under the support: lower than the
    /// lowest observed point by a quarter of the observed height, or three spacings if more
    /// (default 0.1; 0 never refutes). A tall template whose top fits a short can seen from
    /// above hangs under the table, hidden from the camera.
    #[serde(skip_serializing_if = "is_default_refute_under")]
    pub refute_under: f64,
    /// A family's fitted template is also refuted when more than this share of it lies in
    /// the free space the camera saw through (in front of the observed surface, or on the
    /// background around it: [`super::generic`], step 1) — a cup template wider or taller
    /// than the cup the camera saw (default 0: never). 0.1 is the share the YCB train
    /// split's family objects gave; it helps their cups, and costs the test split's mug,
    /// hammer, bowl and spray bottle their templates (docs/evaluation.md, "A template in
    /// free space"). Written into a session only when it is not the default.
    #[serde(skip_serializing_if = "is_default_refute_free")]
    pub refute_free: f64,
    /// Re-fit the parts of a family's template one by one to the scan after the whole fit,
    /// with a single-view target (default true): a real spatula's blade bends up from its
    /// handle, which no procedural spatula does (docs/evaluation.md). Written into a
    /// session only when false.
    #[serde(skip_serializing_if = "is_true")]
    pub parts: bool,
}

#[allow(clippy::trivially_copy_pass_by_ref)] // serde's signature
fn is_true(b: &bool) -> bool {
    *b
}

/// [`PriorParams::refute`]'s default.
const REFUTE: f64 = 0.2;
/// [`PriorParams::refute_under`]'s default.
const REFUTE_UNDER: f64 = 0.1;
/// [`PriorParams::refute_free`]'s default (off).
const REFUTE_FREE: f64 = 0.0;

#[allow(clippy::trivially_copy_pass_by_ref, clippy::float_cmp)] // serde's signature; exact default
fn is_default_refute_free(v: &f64) -> bool {
    *v == REFUTE_FREE
}

#[allow(clippy::trivially_copy_pass_by_ref, clippy::float_cmp)] // serde's signature; exact default
fn is_default_refute(v: &f64) -> bool {
    *v == REFUTE
}

#[allow(clippy::trivially_copy_pass_by_ref, clippy::float_cmp)] // serde's signature; exact default
fn is_default_refute_under(v: &f64) -> bool {
    *v == REFUTE_UNDER
}

impl Default for PriorParams {
    fn default() -> Self {
        Self {
            templates: 6,
            template_points: 4096,
            symmetry: true,
            support_radius: None,
            icp: IcpParams::default(),
            sensor: None,
            gravity_up: Some([0.0, 1.0, 0.0]),
            generic: GenericParams::default(),
            generic_only: false,
            refute: REFUTE,
            refute_under: REFUTE_UNDER,
            refute_free: REFUTE_FREE,
            parts: true,
        }
    }
}

/// A symmetry of the fitted prior, in the input frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum Symmetry {
    /// Mirror about the plane through `point` with unit `normal`.
    Mirror {
        /// A point of the plane.
        point: [f32; 3],
        /// Unit normal.
        normal: [f32; 3],
    },
    /// Rotation by `angle_deg` about the axis through `point` along unit `axis`.
    Rotation {
        /// A point of the axis.
        point: [f32; 3],
        /// Unit axis.
        axis: [f32; 3],
        /// Angle, degrees.
        angle_deg: f32,
    },
}

impl Symmetry {
    /// Applies the symmetry to a point.
    #[must_use]
    pub fn apply(&self, p: [f32; 3]) -> [f32; 3] {
        let v = |a: [f32; 3]| glam::Vec3::from(a);
        match *self {
            Self::Mirror { point, normal } => {
                let (n, q) = (v(normal), v(p) - v(point));
                (v(p) - 2.0 * q.dot(n) * n).to_array()
            }
            Self::Rotation {
                point,
                axis,
                angle_deg,
            } => {
                let r = glam::Quat::from_axis_angle(v(axis), angle_deg.to_radians());
                (v(point) + r * (v(p) - v(point))).to_array()
            }
        }
    }
}

/// One template's fit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TemplateFit {
    /// The template's seed.
    pub seed: u64,
    /// Its score (lower is better; see the module docs).
    pub score: f64,
    /// ICP rmse of its fit, metres.
    pub rmse: f64,
}

/// The category prior fitted to an observation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FittedPrior {
    /// The category model used; `None` for the category-agnostic prior
    /// ([`super::generic`]: no template, `transform` the identity, `templates` empty).
    pub category: Option<Category>,
    /// Seed of the chosen template.
    pub template_seed: u64,
    /// The similarity taking template coordinates into the observation's frame.
    pub transform: Similarity,
    /// The template's surface sample in the observation's frame, with `part` labels.
    pub cloud: PointCloud,
    /// ICP rmse of the chosen fit, metres.
    pub rmse: f64,
    /// Every template tried, in seed order.
    pub templates: Vec<TemplateFit>,
    /// The template's symmetries, in the observation's frame.
    pub symmetries: Vec<Symmetry>,
    /// For the category-agnostic prior: the family the prompt named, whose fitted template
    /// the scan refuted ([`PriorParams::refute`]); `None` otherwise. Left out of the JSON
    /// when `None`, so sessions recorded before the field still replay bit for bit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub refuted: Option<Category>,
    /// The generic prior's rotation turned only rings of the scan (a lid's rim, not its
    /// handle): their share of it. Left out of the JSON when `None`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub revolved: Option<f32>,
}

impl FittedPrior {
    /// Which prior this is, for logs and the UI: "prior:mug template 3", or
    /// "prior:generic (2 mirrors, rotation)".
    #[must_use]
    pub fn describe(&self) -> String {
        if let Some(c) = self.category {
            return format!("prior:{c} template {}", self.template_seed);
        }
        let mirrors = self
            .symmetries
            .iter()
            .filter(|s| matches!(s, Symmetry::Mirror { .. }))
            .count();
        let rotation = self
            .symmetries
            .iter()
            .any(|s| matches!(s, Symmetry::Rotation { .. }));
        let mut what = Vec::new();
        if mirrors > 0 {
            what.push(format!(
                "{mirrors} mirror{}",
                if mirrors == 1 { "" } else { "s" }
            ));
        }
        match (rotation, self.revolved) {
            (true, Some(share)) => {
                what.push(format!("rotation of {:.0} % of the scan", 100.0 * share));
            }
            (true, None) => what.push("rotation".to_owned()),
            _ => {}
        }
        if what.is_empty() {
            what.push("no symmetry".to_owned());
        }
        if let Some(c) = self.refuted {
            what.insert(0, format!("the {c} template refuted by the scan"));
        }
        format!("prior:generic ({})", what.join(", "))
    }

    /// The template's up axis (+y, along which every category model stands) in the
    /// observation's frame: where the object's "up" is, for stages that need an upright
    /// object (the grasp model's [`crate::flowgrasp::UpFrame`]).
    #[must_use]
    pub fn up(&self) -> [f32; 3] {
        let r = &self.transform.rotation;
        #[allow(clippy::cast_possible_truncation)]
        [r[0][1] as f32, r[1][1] as f32, r[2][1] as f32]
    }
}

/// Fits the category's shape model to `target` (see the module docs, step 1). With a
/// `camera`, the target is a partial view from it (input → template pairs and the
/// visibility term); without, it is a complete shape (symmetric chamfer pairs and score).
///
/// # Errors
/// [`GenerateError::InvalidParameter`] for zero templates; ICP and HPR failures on every
/// template; [`GenerateError::Cancelled`].
pub fn fit_prior(
    category: Category,
    target: &[[f32; 3]],
    camera: Option<&Camera>,
    params: &PriorParams,
    seed: u64,
    cancel: &AtomicBool,
) -> Result<FittedPrior, GenerateError> {
    if params.templates == 0 || params.template_points < 16 {
        return Err(GenerateError::InvalidParameter {
            name: "prior.templates",
            detail: "need at least one template of at least 16 points".into(),
        });
    }
    let icp_params = IcpParams {
        pairing: if camera.is_some() {
            params.icp.pairing
        } else {
            Pairing::Symmetric
        },
        ..params.icp
    };
    let target_tree = KdTree::new(target);
    let view = TemplateView {
        target,
        target_tree: &target_tree,
        eye: params.sensor.or(camera.map(|c| c.pose.position)),
        icp: &icp_params,
        try_upside_down: params.sensor.is_some() || params.gravity_up.is_some(),
        // The hammer's model stands on its handle; at rest its +y is horizontal.
        gravity_up: params
            .gravity_up
            .filter(|_| category.rests_upright())
            .map(glam::Vec3::from),
        cancel,
    };
    let fits: Vec<Result<(TemplateFit, PointCloud, Similarity), GenerateError>> =
        (0..params.templates as u64)
            .into_par_iter()
            .map(|k| {
                check_cancel(cancel)?;
                let s = seed.wrapping_add(k);
                let object = generate(category, s);
                let template = sample_outer_surface(&object.mesh, params.template_points, s)
                    .map_err(geom(format!("sampling the {category} template {s}")))?;
                let (score, fit) = view
                    .fit(&template.positions)
                    .map_err(|e| e.named(&format!("the {category} template {s}")))?;
                Ok((
                    TemplateFit {
                        seed: s,
                        score,
                        rmse: fit.rmse,
                    },
                    template,
                    fit.transform,
                ))
            })
            .collect();
    check_cancel(cancel)?;
    let mut templates = Vec::new();
    let mut best: Option<(TemplateFit, PointCloud, Similarity)> = None;
    let mut last_err = None;
    for f in fits {
        match f {
            Ok(fit) => {
                templates.push(fit.0);
                if best.as_ref().is_none_or(|b| fit.0.score < b.0.score) {
                    best = Some(fit);
                }
            }
            Err(e) => {
                tracing::warn!("prior template skipped: {e}");
                last_err = Some(e);
            }
        }
    }
    let Some((chosen, template, transform)) = best else {
        return Err(last_err.unwrap_or(GenerateError::Cancelled));
    };
    let symmetries = if params.symmetry {
        detect_symmetries(&template.positions)
            .into_iter()
            .map(|s| map_symmetry(&s, &transform))
            .collect()
    } else {
        Vec::new()
    };
    let mut cloud = template;
    cloud.positions = transform.apply_all(&cloud.positions);
    let r = transform.rotation_matrix();
    for n in cloud.normals.iter_mut().flatten() {
        *n = rotate(&r, *n);
    }
    if let Some(eye) = view.eye.filter(|_| camera.is_some() && params.parts) {
        refit_parts(&mut cloud, target, eye);
    }
    Ok(FittedPrior {
        category: Some(category),
        template_seed: chosen.seed,
        transform,
        cloud,
        rmse: chosen.rmse,
        templates,
        symmetries,
        refuted: None,
        revolved: None,
    })
}

/// Parts of a fitted template re-fitted one by one to the scan seen from `eye`, each by a
/// rigid turn and shift of at most [`PART_TURN_DEG`] and [`PART_SHIFT`] of the template's
/// size per round, in two rounds.
///
/// A family's templates are straight where real objects bend: the YCB spatula's blade rises
/// from its handle at an angle no procedural spatula has, so the template fitted as a whole
/// matches the blade and floats its handle a centimetre or two above the scanned one. In
/// each round every scan point is given to the part of its nearest template point (within a
/// tenth of the template's size); a part that received at least 30 of them is aligned by
/// point-to-point ICP to the whole fit's two terms restricted to it: those scan points to
/// the part, and the part's points the eye sees (HPR, as the round began) to their nearest
/// scan points. The second term is what moves a floating handle: the scan's handle lies on
/// the template handle's hidden underside, so the first term alone is content. The move is
/// kept only when it lowers the root of that objective by a quarter or more and stays
/// within the bounds. A part the scan did not see (a mug's handle on the far side) receives
/// no points and stays where the whole fit put it.
fn refit_parts(cloud: &mut PointCloud, target: &[[f32; 3]], eye: [f32; 3]) {
    let Some(Attribute::Label { values, .. }) = cloud.attributes.get(PART) else {
        return;
    };
    let labels = values.clone();
    let parts: std::collections::BTreeSet<u32> = labels.iter().copied().collect();
    if parts.len() < 2 || target.is_empty() {
        return;
    }
    let Some(size) = crate::cloud::Bounds::of(&cloud.positions).map(|b| b.diagonal()) else {
        return;
    };
    let reach2 = (0.1 * size).powi(2);
    // Two rounds: the scan points change hands as the parts move.
    for _ in 0..2 {
        refit_parts_once(cloud, target, &labels, &parts, eye, (size, reach2));
    }
}

/// One round of [`refit_parts`]: the scan points given to their nearest parts, each part
/// re-fitted to its own.
fn refit_parts_once(
    cloud: &mut PointCloud,
    target: &[[f32; 3]],
    labels: &[u32],
    parts: &std::collections::BTreeSet<u32>,
    eye: [f32; 3],
    (size, reach2): (f32, f32),
) {
    let whole = KdTree::new(&cloud.positions);
    let mut visible = vec![false; cloud.positions.len()];
    if let Ok(v) = hpr(&cloud.positions, eye, HprRadius::default()) {
        for i in v {
            visible[i] = true;
        }
    }
    let owner: Vec<Option<u32>> = target
        .iter()
        .map(|q| {
            whole
                .nearest(q)
                .filter(|nb| nb.dist2 <= reach2)
                .map(|nb| labels[nb.index])
        })
        .collect();
    // Each part fitted twice, rigidly and with a scale: the scaled fits serve only when
    // every part agrees on the scale (the whole template was the wrong size: the YCB
    // spatula's blade and handle both want 0.77 on its first scan). One part's own scale
    // follows what of it the scan saw (a hammer's head seen end-on wants 0.81, its handle
    // 0.95) and shrinks it.
    let fits: Vec<PartFit> = parts
        .iter()
        .filter_map(|&part| {
            let idx: Vec<usize> = (0..labels.len()).filter(|&i| labels[i] == part).collect();
            let scan: Vec<[f32; 3]> = target
                .iter()
                .zip(&owner)
                .filter(|(_, o)| **o == Some(part))
                .map(|(q, _)| *q)
                .collect();
            (idx.len() >= 50 && scan.len() >= 30)
                .then(|| fit_part(cloud, part, idx, &scan, &visible, reach2))
        })
        .collect();
    #[allow(clippy::cast_precision_loss)]
    let mean = fits.iter().map(|f| f.scaled.1.scale).sum::<f64>() / fits.len().max(1) as f64;
    let agree = fits.len() >= 2
        && fits
            .iter()
            .all(|f| (f.scaled.1.scale - mean).abs() <= PART_SCALE_AGREE * mean);
    for f in fits {
        let (moved, total, after) = if agree { f.scaled } else { f.rigid };
        let Some(c0) = crate::cloud::Bounds::of(&f.original).map(|b| b.center()) else {
            continue;
        };
        let c1 = total.apply(c0);
        let shift = (0..3).map(|k| (c1[k] - c0[k]).powi(2)).sum::<f32>().sqrt();
        let turn = total.rotation_angle().to_degrees();
        let keep = after <= 0.75 * f.before
            && turn <= PART_TURN_DEG
            && shift <= PART_SHIFT * size
            && (1.0 / PART_SCALE..=PART_SCALE).contains(&total.scale);
        tracing::debug!(
            "prior: part {} of the template: {} scan points, rms {:.4} -> {:.4} m, turn {turn:.1}°, shift {shift:.4} m, scale {:.3}: {}",
            f.part,
            f.scan_points,
            f.before,
            after,
            total.scale,
            if keep { "re-fitted" } else { "kept" }
        );
        if keep {
            let r = total.rotation_matrix();
            for (&i, p) in f.idx.iter().zip(&moved) {
                cloud.positions[i] = *p;
                if let Some(n) = cloud.normals.as_mut().and_then(|ns| ns.get_mut(i)) {
                    *n = rotate(&r, *n);
                }
            }
        }
    }
}

/// One part's two re-fits ([`refit_parts_once`]).
struct PartFit {
    part: u32,
    /// The part's point indices in the cloud, and their positions before.
    idx: Vec<usize>,
    original: Vec<[f32; 3]>,
    scan_points: usize,
    /// The root of the objective before.
    before: f64,
    /// The moved points, the move and the root of the objective after: rigid, and scaled.
    rigid: (Vec<[f32; 3]>, Similarity, f64),
    scaled: (Vec<[f32; 3]>, Similarity, f64),
}

/// Fits `part` (points `idx` of `cloud`) to its `scan` points, rigidly and with a scale.
fn fit_part(
    cloud: &PointCloud,
    part: u32,
    idx: Vec<usize>,
    scan: &[[f32; 3]],
    visible: &[bool],
    reach2: f32,
) -> PartFit {
    let original: Vec<[f32; 3]> = idx.iter().map(|&i| cloud.positions[i]).collect();
    // The part's points the eye sees (as the whole cloud stood at the round's start).
    let seen: Vec<usize> = (0..idx.len()).filter(|&j| visible[idx[j]]).collect();
    let scan_tree = KdTree::new(scan);
    let pairs = |pts: &[[f32; 3]]| part_pairs(pts, scan, &scan_tree, &seen, reach2);
    let run = |with_scale: bool| {
        let mut moved = original.clone();
        let mut total = Similarity::default();
        for _ in 0..PART_ITERATIONS {
            let (src, dst, w, _) = pairs(&moved);
            let Ok(step) = crate::geom::umeyama::umeyama(&src, &dst, Some(&w), with_scale) else {
                break;
            };
            moved = step.apply_all(&moved);
            total = step.compose(&total);
        }
        let after = pairs(&moved).3.sqrt();
        (moved, total, after)
    };
    PartFit {
        part,
        before: pairs(&original).3.sqrt(),
        rigid: run(false),
        scaled: run(true),
        scan_points: scan.len(),
        idx,
        original,
    }
}

/// The pairs of a part's re-fit ([`refit_parts`]) at its points `pts`: each `scan` point to
/// its nearest part point, and each `seen` part point to its nearest scan point within
/// reach; (sources, destinations, weights making each set a mean, the objective: the sum
/// of the two sets' mean squared distances).
fn part_pairs(
    pts: &[[f32; 3]],
    scan: &[[f32; 3]],
    scan_tree: &KdTree,
    seen: &[usize],
    reach2: f32,
) -> PartPairs {
    let tree = KdTree::new(pts);
    let (mut src, mut dst, mut set) = (Vec::new(), Vec::new(), Vec::new());
    let mut sums = [0.0f64; 2];
    let mut counts = [0usize; 2];
    for q in scan {
        if let Some(nb) = tree.nearest(q) {
            src.push(pts[nb.index]);
            dst.push(*q);
            set.push(0);
            sums[0] += f64::from(nb.dist2);
            counts[0] += 1;
        }
    }
    for &j in seen {
        if let Some(nb) = scan_tree.nearest(&pts[j]).filter(|nb| nb.dist2 <= reach2) {
            src.push(pts[j]);
            dst.push(scan[nb.index]);
            set.push(1);
            sums[1] += f64::from(nb.dist2);
            counts[1] += 1;
        }
    }
    #[allow(clippy::cast_precision_loss)]
    let w = set
        .into_iter()
        .map(|k: usize| 1.0 / counts[k].max(1) as f32)
        .collect();
    #[allow(clippy::cast_precision_loss)]
    let f = (0..2)
        .map(|k| sums[k] / counts[k].max(1) as f64)
        .sum::<f64>();
    (src, dst, w, f)
}

/// What [`part_pairs`] returns.
type PartPairs = (Vec<[f32; 3]>, Vec<[f32; 3]>, Vec<f32>, f64);

/// `r` applied to the unit normal `n`.
fn rotate(r: &nalgebra::Matrix3<f64>, n: [f32; 3]) -> [f32; 3] {
    let v = r * nalgebra::Vector3::new(f64::from(n[0]), f64::from(n[1]), f64::from(n[2]));
    #[allow(clippy::cast_possible_truncation)]
    [v.x as f32, v.y as f32, v.z as f32]
}

/// ICP iterations of a part's re-fit ([`refit_parts`]).
const PART_ITERATIONS: usize = 15;
/// The largest scale change of the parts' re-fit (and its inverse, the smallest).
const PART_SCALE: f64 = 1.5;
/// How far each part's scale may lie from the parts' mean, as a share of it, for the scaled
/// fits to serve.
const PART_SCALE_AGREE: f64 = 0.05;
/// The largest turn of a part's re-fit, degrees.
const PART_TURN_DEG: f64 = 30.0;
/// The largest shift of a part's re-fit, as a share of the template's bounding-box diagonal.
const PART_SHIFT: f32 = 0.15;

/// What a template is fitted to and scored against (module docs, step 1).
struct TemplateView<'a> {
    target: &'a [[f32; 3]],
    target_tree: &'a KdTree,
    /// Where visibility is judged from (the sensor, else the depth camera; `None`: no
    /// visibility term, a complete target).
    eye: Option<[f32; 3]>,
    icp: &'a IcpParams,
    try_upside_down: bool,
    /// Fits with the template's up below this horizon lose to any upright fit.
    gravity_up: Option<glam::Vec3>,
    cancel: &'a AtomicBool,
}

/// A failed template fit, named by the caller.
enum FitError {
    Geom(&'static str, crate::geom::GeomError),
    Visibility(String),
    Cancelled(GenerateError),
}

impl FitError {
    fn named(self, template: &str) -> GenerateError {
        match self {
            Self::Geom(what, e) => geom(format!("{what} {template}"))(e),
            Self::Visibility(detail) => GenerateError::InvalidParameter {
                name: "prior.visibility",
                detail,
            },
            Self::Cancelled(e) => e,
        }
    }
}

impl TemplateView<'_> {
    /// `rmse(P_in → T)² + mean d²(T_vis → P_in)` of a fit.
    fn score(&self, fit: &IcpResult, template: &[[f32; 3]]) -> Result<f64, FitError> {
        let placed = fit.transform.apply_all(template);
        Ok(match self.eye {
            Some(eye) => {
                let visible = hpr(&placed, eye, HprRadius::default())
                    .map_err(|e| FitError::Visibility(e.to_string()))?;
                fit.rmse.powi(2) + mean_sq_to(self.target_tree, visible.iter().map(|&i| placed[i]))
            }
            None => fit.rmse.powi(2) + mean_sq_to(self.target_tree, placed.iter().copied()),
        })
    }

    /// The template's best fit and its score: the multi-start search, and with
    /// `try_upside_down` its two half-turns, refined; with `gravity_up`, the best of the
    /// upright fits (the best of all when none is).
    fn fit(&self, template: &[[f32; 3]]) -> Result<(f64, IcpResult), FitError> {
        let fit =
            icp(template, self.target, None, self.icp).map_err(|e| FitError::Geom("fitting", e))?;
        let search = fit.transform;
        let mut fits = vec![(self.score(&fit, template)?, fit)];
        if self.try_upside_down {
            for turn in upside_down(template) {
                check_cancel(self.cancel).map_err(FitError::Cancelled)?;
                let start = search.compose(&turn);
                let flipped = icp_from(template, self.target, None, &start, self.icp)
                    .map_err(|e| FitError::Geom("turning upside down and fitting", e))?;
                fits.push((self.score(&flipped, template)?, flipped));
            }
        }
        let upright = |f: &IcpResult| {
            self.gravity_up.is_none_or(|g| {
                let r = &f.transform.rotation;
                #[allow(clippy::cast_possible_truncation)]
                let up = glam::Vec3::new(r[0][1] as f32, r[1][1] as f32, r[2][1] as f32);
                up.dot(g) >= 0.0
            })
        };
        let any_upright = fits.iter().any(|(_, f)| upright(f));
        let best = fits
            .into_iter()
            .filter(|(_, f)| !any_upright || upright(f))
            .min_by(|a, b| a.0.total_cmp(&b.0));
        // `fits` holds the search's own fit, so there is a best (invariant).
        best.ok_or_else(|| FitError::Visibility("no template fit".into()))
    }
}

/// The two half-turns that put a template (standing along +y) upside down: 180° about its x
/// and about its z axis, through its centroid.
fn upside_down(template: &[[f32; 3]]) -> [Similarity; 2] {
    let n = template.len().max(1) as f64;
    let c = template.iter().fold([0.0f64; 3], |mut c, p| {
        for k in 0..3 {
            c[k] += f64::from(p[k]) / n;
        }
        c
    });
    // p ↦ R (p − c) + c with R = diag(1, −1, −1) (about x) or diag(−1, −1, 1) (about z).
    let half_turn = |d: [f64; 3]| Similarity {
        scale: 1.0,
        rotation: [[d[0], 0.0, 0.0], [0.0, d[1], 0.0], [0.0, 0.0, d[2]]],
        translation: [c[0] - d[0] * c[0], c[1] - d[1] * c[1], c[2] - d[2] * c[2]],
    };
    [half_turn([1.0, -1.0, -1.0]), half_turn([-1.0, -1.0, 1.0])]
}

/// Mean squared distance from `points` to the tree's points (0 for no points).
fn mean_sq_to(tree: &KdTree, points: impl Iterator<Item = [f32; 3]>) -> f64 {
    let (mut sum, mut n) = (0.0f64, 0usize);
    for p in points {
        if let Some(nb) = tree.nearest(&p) {
            sum += f64::from(nb.dist2);
            n += 1;
        }
    }
    if n == 0 { 0.0 } else { sum / n as f64 }
}

/// Symmetries of a template in its own (bounding-box-centred) frame.
fn detect_symmetries(points: &[[f32; 3]]) -> Vec<Symmetry> {
    let tree = KdTree::new(points);
    let spacing = median_spacing(points);
    // Two independent samplings of one surface leave ~5 % of points farther than twice the
    // median spacing from each other (Poisson), under 0.01 % beyond four times.
    let far2 = (4.0 * spacing).powi(2);
    let holds = |s: &Symmetry| {
        let far = points
            .iter()
            .filter(|&&p| tree.nearest(&s.apply(p)).is_none_or(|nb| nb.dist2 > far2))
            .count();
        (far as f64) < 0.015 * points.len() as f64
    };
    let axes = [[1.0f32, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let mut found = Vec::new();
    for axis in axes {
        let mirror = Symmetry::Mirror {
            point: [0.0; 3],
            normal: axis,
        };
        if holds(&mirror) {
            found.push(mirror);
        }
    }
    for axis in axes {
        let rot = |angle_deg| Symmetry::Rotation {
            point: [0.0; 3],
            axis,
            angle_deg,
        };
        if [37.0, 90.0, 161.0].iter().all(|&a| holds(&rot(a))) {
            found.extend((1..8).map(|k| rot(45.0 * k as f32)));
        } else if holds(&rot(180.0)) {
            found.push(rot(180.0));
        }
    }
    found
}

/// A template-frame symmetry `S` in the input frame: `T ∘ S ∘ T⁻¹`.
fn map_symmetry(s: &Symmetry, t: &Similarity) -> Symmetry {
    let r = t.rotation_matrix();
    let dir = |a: [f32; 3]| {
        let v = r * nalgebra::Vector3::new(f64::from(a[0]), f64::from(a[1]), f64::from(a[2]));
        let v = v.normalize();
        [v.x as f32, v.y as f32, v.z as f32]
    };
    match *s {
        Symmetry::Mirror { point, normal } => Symmetry::Mirror {
            point: t.apply(point),
            normal: dir(normal),
        },
        Symmetry::Rotation {
            point,
            axis,
            angle_deg,
        } => Symmetry::Rotation {
            point: t.apply(point),
            axis: dir(axis),
            angle_deg,
        },
    }
}

/// The built-in generator (see the module docs).
#[derive(Debug, Clone)]
pub struct PriorGenerator {
    params: PriorParams,
}

impl PriorGenerator {
    /// A generator with these parameters.
    #[must_use]
    pub fn new(params: PriorParams) -> Self {
        Self { params }
    }

    /// `r`: the set radius, else `max(3 × spacing, 1.5 × fit rmse)`.
    fn support_radius(&self, spacing: f32, rmse: f64) -> Result<f32, GenerateError> {
        #[allow(clippy::cast_possible_truncation)]
        let r = self
            .params
            .support_radius
            .unwrap_or_else(|| (3.0 * spacing).max(1.5 * rmse as f32));
        if r.is_finite() && r > 0.0 {
            Ok(r)
        } else {
            Err(GenerateError::InvalidParameter {
                name: "prior.support_radius",
                detail: format!("must be positive and finite, got {r}"),
            })
        }
    }
}

/// Why the scan refutes a family's fitted template ([`PriorParams::refute`],
/// [`PriorParams::refute_under`]).
#[derive(Debug, Clone, Copy, PartialEq)]
enum Refutation {
    /// Its visible surface disagrees with the scan by this share of the scan's size.
    Disagrees(f64),
    /// This share of it lies under the support.
    UnderSupport(f64),
    /// This share of it lies in free space.
    InFreeSpace(f64),
}

impl Refutation {
    fn what(self) -> &'static str {
        match self {
            Self::Disagrees(_) => {
                "its visible surface disagrees with the scan by a share of the scan's size"
            }
            Self::UnderSupport(_) => {
                "a share of it lies under the support, below the lowest observed point"
            }
            Self::InFreeSpace(_) => "a share of it lies where the camera saw through",
        }
    }
}

impl PriorGenerator {
    /// Why the scan refutes the fitted family prior, if it does: its visible surface
    /// disagrees with the scan by more than [`PriorParams::refute`] (the root of the chosen
    /// template's score, step 1 of the module docs, over the diagonal of the scan's bounding
    /// box), or, under gravity, more than [`PriorParams::refute_under`] of it lies under the
    /// support (the lowest observed point less a quarter of the observed height, or three
    /// spacings if more: the generic prior's floor), where a resting object cannot reach
    /// and where no camera above the table could have seen it.
    fn refuted(
        &self,
        prior: &FittedPrior,
        distinct: &[[f32; 3]],
        spacing: f32,
        in_free_space: f64,
    ) -> Option<Refutation> {
        let score = prior
            .templates
            .iter()
            .find(|t| t.seed == prior.template_seed)?
            .score;
        let diagonal = f64::from(crate::cloud::Bounds::of(distinct)?.diagonal());
        let disagreement = score.max(0.0).sqrt() / diagonal.max(1e-9);
        let under = self.params.gravity_up.map_or(0.0, |up| {
            let up = glam::Vec3::from(up).normalize_or(glam::Vec3::Y);
            let h = |p: &[f32; 3]| glam::Vec3::from(*p).dot(up);
            let (low, high) = distinct
                .iter()
                .map(h)
                .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), v| {
                    (a.min(v), b.max(v))
                });
            let floor = super::generic::support_floor(low, high, spacing);
            let placed = &prior.cloud.positions;
            placed.iter().filter(|p| h(p) < floor).count() as f64 / placed.len().max(1) as f64
        });
        tracing::debug!(
            "{}: disagrees with the scan by {:.1} % of its size; {:.1} % of it under the support",
            prior.describe(),
            100.0 * disagreement,
            100.0 * under
        );
        if self.params.refute > 0.0 && disagreement > self.params.refute {
            Some(Refutation::Disagrees(disagreement))
        } else if self.params.refute_under > 0.0 && under > self.params.refute_under {
            Some(Refutation::UnderSupport(under))
        } else if self.params.refute_free > 0.0 && in_free_space > self.params.refute_free {
            Some(Refutation::InFreeSpace(in_free_space))
        } else {
            None
        }
    }

    /// The category-agnostic prior of `distinct` (the input without stage 0's padding);
    /// `refuted` names the family whose template the scan refuted, if any.
    fn generic_prior(
        &self,
        req: &GenerateRequest<'_>,
        distinct: &[[f32; 3]],
        spacing: f32,
        refuted: Option<Category>,
    ) -> Result<(FittedPrior, Vec<[f32; 3]>, f32), GenerateError> {
        let eye = self.params.sensor.unwrap_or_else(|| {
            let camera = req.camera.pose.position;
            if self.params.generic.support {
                super::generic::stand_in_eye(camera, distinct)
            } else {
                camera
            }
        });
        let fit = fit_generic(distinct, eye, &self.params.generic, req.seed)?;
        tracing::info!(
            "generic prior for {:?}: {} symmetries, {} evidence points, {} hull points",
            req.category.text(),
            fit.symmetries.len(),
            fit.evidence.len(),
            fit.hull_points
        );
        let r = self.support_radius(spacing, 0.0)?;
        let prior = FittedPrior {
            category: None,
            template_seed: 0,
            transform: Similarity::default(),
            cloud: fit.cloud,
            rmse: 0.0,
            templates: Vec::new(),
            symmetries: fit.symmetries,
            refuted,
            revolved: fit.revolved,
        };
        Ok((prior, fit.evidence, r))
    }
}

impl Generator for PriorGenerator {
    fn name(&self) -> String {
        "prior".into()
    }

    #[allow(clippy::too_many_lines)] // fit (family or generic), then one candidate per λ
    fn generate(
        &self,
        req: &GenerateRequest<'_>,
        cancel: &AtomicBool,
    ) -> Result<GenerateOutput, GenerateError> {
        if let Some(bad) = req.scales.iter().find(|l| !(0.0..=1.0).contains(*l)) {
            return Err(GenerateError::InvalidParameter {
                name: "scales",
                detail: format!("the prior generator takes λ in [0, 1], got {bad}"),
            });
        }
        if req.points == 0 {
            return Err(GenerateError::InvalidParameter {
                name: "points",
                detail: "at least one generated point is needed".into(),
            });
        }
        let input = &req.input.positions;
        // Stage 0 pads a small scan with duplicates, whose spacing is 0.
        let distinct = distinct_points(input);
        let spacing = median_spacing(&distinct);
        let family = req.category.family().filter(|_| !self.params.generic_only);
        let (prior, evidence, r) = if let Some(category) = family {
            let prior = fit_prior(
                category,
                input,
                Some(req.camera),
                &self.params,
                req.seed,
                cancel,
            )?;
            let r = self.support_radius(spacing, prior.rmse)?;
            let eye = self.params.sensor.unwrap_or(req.camera.pose.position);
            let free = super::generic::FreeSpace::new(&distinct, eye, spacing);
            let placed = &prior.cloud.positions;
            let violation = placed.iter().filter(|&&p| free.is_free(p)).count() as f64
                / placed.len().max(1) as f64;
            let prior_tree = KdTree::new(placed);
            let r2 = r * r;
            let covered = distinct
                .iter()
                .filter(|p| prior_tree.nearest(p).is_some_and(|nb| nb.dist2 <= r2))
                .count() as f64
                / distinct.len().max(1) as f64;
            tracing::debug!(
                "{}: violation {violation:.3}, covered {covered:.3}, fit rmse {:.4} m over a {:.4} m spacing, score {:.3e}",
                prior.describe(),
                prior.rmse,
                spacing,
                prior
                    .templates
                    .iter()
                    .map(|t| t.score)
                    .fold(f64::INFINITY, f64::min)
            );
            if let Some(why) = self.refuted(&prior, &distinct, spacing, violation) {
                let (share, limit) = match why {
                    Refutation::Disagrees(d) => (d, self.params.refute),
                    Refutation::UnderSupport(u) => (u, self.params.refute_under),
                    Refutation::InFreeSpace(v) => (v, self.params.refute_free),
                };
                tracing::info!(
                    "{}: {} ({:.0} %, over {:.0} %): the category-agnostic prior serves instead",
                    prior.describe(),
                    why.what(),
                    100.0 * share,
                    100.0 * limit
                );
                self.generic_prior(req, &distinct, spacing, Some(category))?
            } else {
                let evidence = symmetric_evidence(input, &prior, r, spacing);
                (prior, evidence, r)
            }
        } else {
            self.generic_prior(req, &distinct, spacing, None)?
        };
        check_cancel(cancel)?;
        let evidence_tree = KdTree::new(&evidence);

        // The prior at N_gen points; every λ perturbs the same sample.
        let q = resample(&prior.cloud, req.points, req.seed)
            .map_err(geom("resampling the fitted prior"))?;
        let nearest: Vec<Option<([f32; 3], f32)>> = q
            .positions
            .par_iter()
            .map(|p| {
                evidence_tree
                    .nearest(p)
                    .map(|nb| (evidence[nb.index], nb.dist2.sqrt()))
            })
            .collect();
        let mut rng = ChaCha8Rng::seed_from_u64(req.seed ^ 0x7052_696f_7200);
        let draws: Vec<f32> = (0..q.len()).map(|_| rng.random::<f32>()).collect();

        let candidates = req
            .scales
            .iter()
            .map(|&lambda| {
                let mut keep = Vec::with_capacity(q.len());
                let mut moved = Vec::with_capacity(q.len());
                let mut supported = Vec::with_capacity(q.len());
                for (i, p) in q.positions.iter().enumerate() {
                    match nearest[i] {
                        Some((e, d)) if d <= r => {
                            let w = lambda * (-(d / r).powi(2)).exp();
                            keep.push(i);
                            moved.push(std::array::from_fn(|k| p[k] + w * (e[k] - p[k])));
                            supported.push(true);
                        }
                        _ if draws[i] >= lambda => {
                            keep.push(i);
                            moved.push(*p);
                            supported.push(false);
                        }
                        _ => {}
                    }
                }
                let mut cloud = q.select(&keep);
                cloud.positions = moved;
                cloud.normals = None;
                cloud
                    .attributes
                    .insert("supported".into(), Attribute::Mask(supported));
                Generated {
                    scale: lambda,
                    cloud,
                    mesh: None,
                    image: None,
                    frame: ShapeFrame::Input,
                    source: prior.describe(),
                }
            })
            .collect();
        Ok(GenerateOutput {
            candidates,
            prior: Some(prior),
        })
    }
}

/// The points without exact duplicates, in order.
pub(crate) fn distinct_points(points: &[[f32; 3]]) -> Vec<[f32; 3]> {
    let mut seen = std::collections::HashSet::with_capacity(points.len());
    points
        .iter()
        .copied()
        .filter(|p| seen.insert(p.map(f32::to_bits)))
        .collect()
}

/// `P_in` and its symmetric images that the prior confirms (within `r` of it) and that add
/// information (farther than the spacing from `P_in`).
fn symmetric_evidence(
    input: &[[f32; 3]],
    prior: &FittedPrior,
    r: f32,
    spacing: f32,
) -> Vec<[f32; 3]> {
    let mut evidence = input.to_vec();
    if prior.symmetries.is_empty() {
        return evidence;
    }
    let prior_tree = KdTree::new(&prior.cloud.positions);
    let input_tree = KdTree::new(input);
    let (r2, s2) = (r * r, spacing * spacing);
    for s in &prior.symmetries {
        evidence.extend(input.iter().map(|&p| s.apply(p)).filter(|p| {
            prior_tree.nearest(p).is_some_and(|nb| nb.dist2 <= r2)
                && input_tree.nearest(p).is_none_or(|nb| nb.dist2 > s2)
        }));
    }
    evidence
}
