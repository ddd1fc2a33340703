//! `FlowGrasp` training data (`tosc dataset grasps`): procedural objects with a task, and the
//! best synthesiser grasps ([`crate::grasp::synth`]) touching the task region.
//!
//! Object `i` of a set with seed S: category `Category::ALL[i mod 11]`, object seed
//! [`object_seed`]`(S, i)` (always below [`OBJECT_SEED_BASE`]: the held-out evaluation
//! objects start there), intent drawn from the object seed. Its complete outer surface is
//! 2048 area samples ([`sample_outer_surface`]) centred at the mesh's bounding-box centre
//! (metres, not scaled); the task mask marks the samples on the lexicon's parts for the
//! intent ([`intent_parts`]); the sentence is [`task_sentence`] and its embedding
//! [`crate::flowgrasp::text::embed`]. The synthesiser runs in the object frame on the task
//! samples; grasps deeper than `max_penetration` or with a contact point farther than
//! `max_contact_distance` from the task region are dropped (a second batch of starts runs
//! when too few survive, up to `max_rounds`), and the `grasps_per_object` lowest-energy
//! survivors are kept, moved into the centred frame (translation minus the
//! centre; the rotation is unchanged).
//!
//! A [`GraspStream`] with real meshes ([`RealMeshes`], the YCB train split only) makes
//! `real_share` of its objects from them, drawn per index: the mesh upright with a random
//! heading and a tilt of at most [`crate::dataset::dae::REAL_TILT_DEG`] (as the DAE's data
//! poses them), its task region the YCB benchmark's height rule for the intent
//! ([`ycb::task_mask`]) and its sentence the intent's on the object's name
//! ([`ycb::object_name`], [`intent_sentence`]). The other indices are the procedural
//! objects of the same index, so a share of 0 is the procedural set exactly.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::cloud::{PointCloud, TriMesh};
use crate::dataset::dae::{RealMeshes, mix, posed_real};
use crate::eval::ycb;
use crate::flowgrasp::text::{TEXT_DIM, embed};
use crate::grasp::GraspError;
use crate::grasp::metrics::{GraspMetrics, MetricParams, evaluate};
use crate::grasp::object::ObjectShape;
use crate::grasp::synth::{SynthGrasp, SynthParams, synthesise};
use crate::hand::shadow::ShadowHand;
use crate::shapes::OBJECT_SEED_BASE;
use crate::shapes::lexicon::{Intent, intent_parts};
use crate::shapes::lexicon::{intent_sentence, task_sentence};
use crate::shapes::surface::sample_outer_surface;
use crate::shapes::{Category, generate};

/// Points per object (the paper's `N_can`).
pub const N_POINTS: usize = 2048;

/// Parameters of the data set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GraspDataParams {
    /// Grasps kept per object (fewer when fewer pass the filter).
    pub grasps_per_object: usize,
    /// Grasps deeper inside the object are dropped, metres. Default 0.01.
    pub max_penetration: f32,
    /// Grasps with a contact point farther from the task region are dropped, metres.
    /// Default 0.01.
    pub max_contact_distance: f32,
    /// The synthesiser ([`dataset_synth_params`] by default; its seed is replaced by the
    /// object seed, plus the round).
    pub synth: SynthParams,
    /// Batches of `synth.starts` starts run while fewer than `grasps_per_object` grasps
    /// pass the filter (small task regions such as a mug's handle need more). Default 2.
    pub max_rounds: usize,
}

impl Default for GraspDataParams {
    fn default() -> Self {
        Self {
            grasps_per_object: 12,
            max_penetration: 0.01,
            max_contact_distance: 0.01,
            synth: dataset_synth_params(),
            max_rounds: 2,
        }
    }
}

/// The synthesiser settings of the data set: fewer starts and iterations than
/// [`SynthParams::default`], so ~300 objects fit in 20 minutes on 2 cores.
#[must_use]
pub fn dataset_synth_params() -> SynthParams {
    SynthParams {
        starts: 24,
        iterations: 200,
        ..SynthParams::default()
    }
}

/// Where an object of the data set comes from.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum GraspSource {
    /// A procedural object.
    Procedural {
        /// Its category.
        category: Category,
        /// Its object seed ([`generate`]).
        seed: u64,
    },
    /// A real mesh of [`RealMeshes`] (a YCB train object).
    Real {
        /// Its id.
        id: String,
    },
}

/// The objects a data set draws: procedural ones, and optionally real meshes serving
/// `real_share` of the indices (module docs).
#[derive(Debug, Clone, Copy)]
pub struct GraspStream<'a> {
    /// The set seed.
    pub seed: u64,
    /// Real meshes, if any (the YCB train split only).
    pub real: Option<&'a RealMeshes>,
    /// Share of the objects made from a real mesh (0–1).
    pub real_share: f32,
}

impl GraspStream<'_> {
    /// The procedural set `seed` (what [`grasp_object`] draws from).
    #[must_use]
    pub fn procedural(seed: u64) -> Self {
        GraspStream {
            seed,
            real: None,
            real_share: 0.0,
        }
    }
}

/// One object of the data set.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GraspObject {
    /// What it is.
    pub source: GraspSource,
    /// The task intent.
    pub intent: Intent,
    /// The task sentence.
    pub sentence: String,
    /// Its embedding.
    pub text: Vec<f32>,
    /// The mesh's bounding-box centre in the object frame (subtracted from everything).
    pub centre: [f32; 3],
    /// Complete surface, centred, metres.
    pub points: Vec<[f32; 3]>,
    /// Outward unit normal per point (the guidance of FlowGrasp's training needs oriented
    /// points).
    pub normals: Vec<[f32; 3]>,
    /// Task mask per point.
    pub mask: Vec<bool>,
    /// The kept grasps, lowest energy first, vectors in physical units in the centred frame.
    pub grasps: Vec<SynthGrasp>,
    /// Grasps synthesised before the filter.
    pub synthesised: usize,
    /// Each kept grasp measured against the object's mesh by the benchmark's metrics
    /// ([`evaluate`], default [`MetricParams`]), independently of the synthesiser's own
    /// energies: the data's quality.
    pub metrics: Vec<GraspMetrics>,
}

/// The seed of object `index` of set `seed`: a `SplitMix64` mix of the set seed, stepped by
/// a stride coprime with [`OBJECT_SEED_BASE`] per index, modulo that base: below it (the
/// held-out objects start there) and distinct for the first 7,000,000 indices of a set.
#[must_use]
pub fn object_seed(seed: u64, index: u64) -> u64 {
    /// A prime, so coprime with 7,000,000 = 2⁶·5⁶·7.
    const STRIDE: u128 = 1_000_003;
    let mut z = seed.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    let base = u128::from(OBJECT_SEED_BASE);
    ((u128::from(z) + u128::from(index) * STRIDE) % base) as u64
}

/// Object `index` of the procedural set `seed`, with its grasps.
///
/// # Errors
/// The object cannot be sampled or built as a solid, or the synthesiser fails.
pub fn grasp_object(
    hand: &ShadowHand,
    seed: u64,
    index: u64,
    params: &GraspDataParams,
) -> Result<GraspObject, GraspError> {
    grasp_object_from(hand, &GraspStream::procedural(seed), index, params)
}

/// Object `index` of `stream` (its object seed `oseed`): a posed real mesh where the
/// stream's share draws one, else the procedural object of the index.
fn draw(stream: &GraspStream<'_>, index: u64, oseed: u64) -> (GraspSource, TriMesh) {
    let seed = stream.seed;
    let real = stream
        .real
        .filter(|_| {
            #[allow(clippy::cast_precision_loss)]
            let u = (mix(seed ^ 0x6A5B_5A4E, index) >> 40) as f32 / (1u64 << 24) as f32;
            u < stream.real_share
        })
        .and_then(|r| posed_real(r, seed ^ 0x6A5B_0B1E, index));
    if let Some((id, mesh)) = real {
        return (GraspSource::Real { id }, mesh);
    }
    let categories = Category::ALL;
    let category = categories[(index % categories.len() as u64) as usize];
    (
        GraspSource::Procedural {
            category,
            seed: oseed,
        },
        generate(category, oseed).mesh,
    )
}

/// The task mask of `cloud` and the sentence for `intent` on `source`: the lexicon's parts
/// of a procedural object, the benchmark's height rule on a real one (it has no parts).
fn task_of(
    source: &GraspSource,
    mesh: &TriMesh,
    cloud: &PointCloud,
    intent: Intent,
) -> (Vec<bool>, String) {
    match source {
        GraspSource::Procedural { category, .. } => (
            crate::shapes::lexicon::part_mask(cloud, intent_parts(*category, intent)),
            task_sentence(*category, intent),
        ),
        GraspSource::Real { id } => {
            let (lo, hi) = crate::cloud::Bounds::of(&mesh.vertices)
                .map_or((0.0, 0.0), |b| (b.min[1], b.max[1]));
            (
                ycb::task_mask(&cloud.positions, (lo, hi), intent),
                intent_sentence(&ycb::object_name(id), intent),
            )
        }
    }
}

/// Object `index` of `stream`, with its grasps (module docs).
///
/// # Errors
/// The object cannot be sampled or built as a solid, or the synthesiser fails.
pub fn grasp_object_from(
    hand: &ShadowHand,
    stream: &GraspStream<'_>,
    index: u64,
    params: &GraspDataParams,
) -> Result<GraspObject, GraspError> {
    let oseed = object_seed(stream.seed, index);
    let mut rng = ChaCha8Rng::seed_from_u64(oseed);
    let intent = Intent::ALL[rng.random_range(0..Intent::ALL.len())];
    let (source, mesh) = draw(stream, index, oseed);
    let mesh = &mesh;
    let cloud = sample_outer_surface(mesh, N_POINTS, rng.random())
        .map_err(|e| GraspError::Mesh(e.to_string()))?;
    let normals = cloud
        .normals
        .clone()
        .filter(|n| n.len() == cloud.len())
        .ok_or_else(|| GraspError::Mesh("the surface samples have no normals".into()))?;
    let (mask, sentence) = task_of(&source, mesh, &cloud, intent);
    let task: Vec<[f32; 3]> = cloud
        .positions
        .iter()
        .zip(&mask)
        .filter(|(_, m)| **m)
        .map(|(p, _)| *p)
        .collect();
    let shape = ObjectShape::from_mesh(mesh)?;
    let aabb = shape.aabb();
    let centre = ((aabb.mins + aabb.maxs) * 0.5).to_array();
    let mut kept = Vec::new();
    let mut synthesised = 0;
    for round in 0..params.max_rounds.max(1) {
        let synth = SynthParams {
            seed: oseed.wrapping_add(round as u64),
            ..params.synth.clone()
        };
        let all = synthesise(hand, &shape, &task, &synth)?;
        synthesised += all.len();
        kept.extend(all.into_iter().filter(|g| {
            g.penetration_depth <= params.max_penetration
                && g.max_contact_distance <= params.max_contact_distance
        }));
        if kept.len() >= params.grasps_per_object {
            break;
        }
    }
    kept.sort_by(|a, b| a.energy.total_cmp(&b.energy));
    kept.truncate(params.grasps_per_object);
    let metrics = kept
        .iter()
        .map(|g| evaluate(&shape, hand, &g.vector, &MetricParams::default()).map(|(m, _)| m))
        .collect::<Result<Vec<_>, _>>()?;
    let grasps = kept
        .into_iter()
        .map(|mut g| {
            for (v, c) in g.vector.iter_mut().zip(centre) {
                *v -= c;
            }
            g
        })
        .collect();
    let text: [f32; TEXT_DIM] = embed(&sentence);
    Ok(GraspObject {
        source,
        intent,
        text: text.to_vec(),
        sentence,
        centre,
        points: cloud
            .positions
            .iter()
            .map(|p| [p[0] - centre[0], p[1] - centre[1], p[2] - centre[2]])
            .collect(),
        normals,
        mask,
        grasps,
        synthesised,
        metrics,
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::hand::HandModel;

    #[test]
    fn object_seeds_stay_below_the_held_out_range_and_differ() {
        let seeds: Vec<u64> = (0..1000).map(|i| object_seed(0, i)).collect();
        assert!(seeds.iter().all(|&s| s < OBJECT_SEED_BASE));
        let mut sorted = seeds.clone();
        sorted.sort_unstable();
        sorted.dedup();
        assert_eq!(sorted.len(), seeds.len());
        assert_ne!(object_seed(1, 0), object_seed(0, 0));
    }

    #[test]
    fn a_cup_gets_centred_points_a_task_mask_and_grasps_on_it() {
        let hand = ShadowHand::load_default().unwrap();
        let params = GraspDataParams {
            grasps_per_object: 4,
            synth: SynthParams {
                starts: 12,
                ..dataset_synth_params()
            },
            ..GraspDataParams::default()
        };
        let o = grasp_object(&hand, 0, 1, &params).unwrap(); // index 1: a cup
        let GraspSource::Procedural { category, seed } = o.source else {
            panic!("a procedural stream made {:?}", o.source);
        };
        assert_eq!(category, Category::Cup);
        assert_eq!(o.points.len(), N_POINTS);
        assert!(o.mask.iter().any(|&m| m));
        assert_eq!(o.text.len(), TEXT_DIM);
        let (lo, hi) = o.points.iter().fold(
            ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]),
            |(lo, hi), p| {
                (
                    [0, 1, 2].map(|a| lo[a].min(p[a])),
                    [0, 1, 2].map(|a| hi[a].max(p[a])),
                )
            },
        );
        for a in 0..3 {
            assert!((lo[a] + hi[a]).abs() < 0.01, "axis {a}: {lo:?} {hi:?}");
        }
        assert!(!o.grasps.is_empty(), "no grasp passed the filter");
        // In the centred frame the grasps touch the centred object.
        let mesh = generate(category, seed).mesh;
        let centred = crate::cloud::TriMesh {
            vertices: mesh
                .vertices
                .iter()
                .map(|p| [0, 1, 2].map(|a| p[a] - o.centre[a]))
                .collect(),
            ..mesh
        };
        let shape = ObjectShape::from_mesh(&centred).unwrap();
        for g in &o.grasps {
            assert!(g.penetration_depth <= 0.01 && g.max_contact_distance <= 0.01);
            let (m, _) = evaluate(&shape, &hand, &g.vector, &MetricParams::default()).unwrap();
            assert!(m.contact && m.penetration_depth_cm <= 1.0 + 1e-3, "{m:?}");
            let n = hand.layout().normalise(&g.vector);
            assert!(n.iter().all(|v| v.is_finite()));
        }
    }

    /// Quality of the data set's grasps over one object per category (prints; run with
    /// `--ignored --nocapture`).
    #[test]
    #[ignore = "study: prints the metrics of the data set's grasps"]
    fn study_dataset_quality() {
        let hand = ShadowHand::load_default().unwrap();
        let params = GraspDataParams::default();
        let mut all = Vec::new();
        for i in 0..11 {
            let t0 = std::time::Instant::now();
            let o = grasp_object(&hand, 0, i, &params).unwrap();
            let dt = t0.elapsed().as_secs_f32();
            let GraspSource::Procedural { category, seed } = o.source else {
                panic!("a procedural stream made {:?}", o.source);
            };
            let mesh = generate(category, seed).mesh;
            let centred = crate::cloud::TriMesh {
                vertices: mesh
                    .vertices
                    .iter()
                    .map(|p| [0, 1, 2].map(|a| p[a] - o.centre[a]))
                    .collect(),
                ..mesh
            };
            let shape = ObjectShape::from_mesh(&centred).unwrap();
            let m: Vec<_> = o
                .grasps
                .iter()
                .map(|g| {
                    evaluate(&shape, &hand, &g.vector, &MetricParams::default())
                        .unwrap()
                        .0
                })
                .collect();
            let s = crate::grasp::metrics::summarise(&m);
            let within5 = o
                .grasps
                .iter()
                .filter(|g| g.max_contact_distance <= 0.005)
                .count();
            eprintln!(
                "{:16} {:9} {dt:5.1}s kept {:2}/{:2} contact {:5.1}% depth {:.2} cm vol {:.2} cm3 contacts<=5mm {within5}",
                category.name(),
                o.intent.name(),
                o.grasps.len(),
                o.synthesised,
                s.contact_ratio_percent,
                s.mean_penetration_depth_cm,
                s.mean_penetration_volume_cm3
            );
            all.extend(m);
        }
        eprintln!("all: {:?}", crate::grasp::metrics::summarise(&all));
    }
}
