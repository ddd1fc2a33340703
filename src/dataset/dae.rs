//! Training and test samples for the 3D discriminative autoencoder (paper §TOSC Selection
//! and Restoration, "Training data generation"), made from the procedural library.
//!
//! A sample is a candidate cloud of [`N_POINTS`] points, whether it is plausible, the clean
//! complete shape it should be restored to, and a mask of its task-relevant points.
//!
//! - **Plausible** candidates have every part a task needs: either a generated shape
//!   alone — the complete surface slightly misplaced and noisy ([`SampleKind::Complete`]) —
//!   or a realistic fused candidate
//!   ([`SampleKind::Fused`]): one virtual scan's observed points (depth noise, occluder)
//!   plus the unobserved rest of the surface as a generator would supply it — slightly
//!   misplaced (small similarity transform) and noisy, the imperfection stage 6 hands on.
//! - **Implausible** candidates ([`SampleKind::Sabotaged`]) sabotage one of those as the
//!   paper does: the task-relevant segment of a random intent (parts from
//!   [`intent_parts`]) is removed — for a category whose task segment is (nearly) the whole
//!   object, a contiguous chunk of it — then, each with probability ½, noise is added and
//!   local patches are perturbed (displaced or scattered).
//!
//! The restore target of every sample is the clean complete surface
//! ([`sample_outer_surface`], another sampling seed than the candidate's), so restoration
//! learns to denoise and fill. Everything is a function of `(seed, index)` and the stream's
//! [`DaeStream`] (which real meshes, what share of the pairs they serve).
//!
//! **Real meshes** ([`RealMeshes`], the YCB train split only: issue 18 keeps every other
//! package's meshes out of training sets) serve a share of the (plausible, sabotaged) pairs
//! through the same recipe. A real mesh has no canonical heading and no parts: it stands
//! upright in the project's y-up object frame ([`crate::eval::ycb::load`]), turned by a
//! random heading about y and tilted by at most [`REAL_TILT_DEG`] (the slack between a
//! found frame and gravity), and its task segment is the YCB benchmark's height rule
//! ([`crate::eval::ycb::task_mask`]: `hold` the 30–70 % band, other intents the top
//! quarter).

use rand::seq::SliceRandom;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::cloud::TriMesh;
use crate::eval::ycb;
use crate::geom::kdtree::KdTree;
use crate::shapes::lexicon::intent_parts;
use crate::shapes::surface::sample_outer_surface;
use crate::shapes::{Category, Intent, ScanParams, Viewpoints, generate, scan};

/// Points per candidate and per target (the paper's `N_can` = 2048).
pub const N_POINTS: usize = 2048;
/// Points of the pool every candidate is drawn from: 4 × [`N_POINTS`], so that a
/// sabotaged candidate, which keeps at least a quarter of its pool, is still drawn without
/// padding (no duplicate points in either class).
const POOL: usize = 4 * N_POINTS;

/// How a sample was made.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SampleKind {
    /// The complete surface, slightly misplaced and noisy as a generated shape (plausible).
    Complete,
    /// Observed scan points plus the imperfect rest of the surface (plausible).
    Fused,
    /// A complete or fused candidate with its task segment removed, noise and perturbed
    /// patches (implausible).
    Sabotaged,
}

impl SampleKind {
    /// A small integer code (0 complete, 1 fused, 2 sabotaged) for array files.
    #[must_use]
    pub fn code(self) -> u8 {
        match self {
            Self::Complete => 0,
            Self::Fused => 1,
            Self::Sabotaged => 2,
        }
    }
}

/// The largest tilt (degrees, about a random horizontal axis) of a real mesh's pose.
pub const REAL_TILT_DEG: f32 = 8.0;

/// What object a sample was made from.
#[derive(Debug, Clone, PartialEq)]
pub enum DaeObject {
    /// A procedural object.
    Procedural {
        /// Its category.
        category: Category,
        /// Seed of its shape parameters.
        shape_seed: u64,
    },
    /// A real mesh of [`RealMeshes`].
    Real {
        /// Its id (a YCB object id).
        id: String,
    },
}

/// Real meshes a DAE stream draws from, in the y-up object frame.
#[derive(Debug, Clone, Default)]
pub struct RealMeshes {
    /// Object ids, in the order of `meshes`.
    pub ids: Vec<String>,
    /// The meshes.
    pub meshes: Vec<TriMesh>,
}

impl RealMeshes {
    /// The YCB train split found in `dir` (never a test object: [`ycb::Split::Train`]).
    ///
    /// # Errors
    /// [`ycb::YcbError`] when the folder cannot be listed or a mesh read.
    pub fn ycb_train(dir: &std::path::Path) -> Result<Self, ycb::YcbError> {
        Self::ycb(dir, ycb::Split::Train)
    }

    /// The YCB meshes of `split` found in `dir`. Only [`ycb::Split::Train`] may feed a
    /// training set; the test split makes held-out sets of the same recipe.
    ///
    /// # Errors
    /// [`ycb::YcbError`] when the folder cannot be listed or a mesh read.
    pub fn ycb(dir: &std::path::Path, split: ycb::Split) -> Result<Self, ycb::YcbError> {
        let ids = ycb::ids(dir, split)?;
        let meshes = ids
            .iter()
            .map(|id| ycb::load(dir, id))
            .collect::<Result<_, _>>()?;
        Ok(Self { ids, meshes })
    }
}

/// A stream of DAE samples: its seed and, optionally, the real meshes that serve
/// `real_share` of its pairs.
#[derive(Debug, Clone, Copy)]
pub struct DaeStream<'a> {
    /// The stream seed.
    pub seed: u64,
    /// Real meshes, if any.
    pub real: Option<&'a RealMeshes>,
    /// The share of (plausible, sabotaged) pairs made from a real mesh (0–1).
    pub real_share: f32,
}

impl DaeStream<'_> {
    /// A procedural stream (what [`dae_sample`] draws from).
    #[must_use]
    pub fn procedural(seed: u64) -> Self {
        DaeStream {
            seed,
            real: None,
            real_share: 0.0,
        }
    }
}

/// One DAE sample, metres, object frame.
#[derive(Debug, Clone, PartialEq)]
pub struct DaeSample {
    /// The object it was made from.
    pub object: DaeObject,
    /// How it was made.
    pub kind: SampleKind,
    /// The candidate, [`N_POINTS`] points.
    pub input: Vec<[f32; 3]>,
    /// Per input point: in the task-relevant segment (of the intent drawn for the sample;
    /// token masking spares these patches on plausible samples).
    pub task: Vec<bool>,
    /// The clean complete shape, [`N_POINTS`] points.
    pub target: Vec<[f32; 3]>,
    /// A denser sample of the same clean surface (as many points as asked for; empty when
    /// none were).
    pub dense: Vec<[f32; 3]>,
}

impl DaeSample {
    /// Plausible (complete or fused) rather than sabotaged.
    #[must_use]
    pub fn plausible(&self) -> bool {
        self.kind != SampleKind::Sabotaged
    }
}

/// Why a sample could not be made.
#[derive(Debug, thiserror::Error)]
pub enum DaeDataError {
    /// Sampling or scanning failed (a degenerate mesh or view).
    #[error("sample {index}: {detail}")]
    Sample {
        /// The sample index.
        index: u64,
        /// What failed.
        detail: String,
    },
}

/// Mixes a seed and an index into one stream seed (`SplitMix64` finaliser), so nearby
/// indices get unrelated streams.
pub(crate) fn mix(seed: u64, index: u64) -> u64 {
    let mut z = seed ^ index.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

fn gaussian(rng: &mut ChaCha8Rng) -> f32 {
    StandardNormal.sample(rng)
}

/// Bounding-box centre and radius (largest distance from that centre).
fn frame(points: &[[f32; 3]]) -> ([f32; 3], f32) {
    let (c, r) = crate::cloud::Bounds::centre_radius(points).unwrap_or(([0.0; 3], 0.0));
    (c, r.max(1e-6))
}

fn jitter(points: &mut [[f32; 3]], sigma: f32, rng: &mut ChaCha8Rng) {
    for p in points {
        for v in p.iter_mut() {
            *v += sigma * gaussian(rng);
        }
    }
}

/// Exactly `n` of `(point, task)` pairs, drawn alike for every class: a subset weighted
/// by a random smooth density (a gradient along a random direction, of random strength,
/// so spacing varies within each class as it does between a scan's observed points and a
/// generator's), or, for a pool smaller than `n` (never from [`dae_sample`]), all plus
/// random duplicates.
fn resize(
    points: &[[f32; 3]],
    task: &[bool],
    n: usize,
    rng: &mut ChaCha8Rng,
) -> (Vec<[f32; 3]>, Vec<bool>) {
    let len = points.len();
    let mut idx: Vec<usize> = (0..len).collect();
    if len >= n {
        // Weighted sampling without replacement (Efraimidis–Spirakis keys).
        let (c, r) = frame(points);
        let dir = glam::Vec3::new(gaussian(rng), gaussian(rng), gaussian(rng))
            .normalize_or(glam::Vec3::Y);
        let strength = rng.random_range(0.0f32..1.5);
        let mut keyed: Vec<(f32, usize)> = idx
            .iter()
            .map(|&i| {
                let t = dir.dot(glam::Vec3::from(points[i]) - glam::Vec3::from(c)) / r;
                let w = (strength * t).exp();
                let u: f32 = rng.random_range(f32::EPSILON..1.0);
                (u.ln() / w, i)
            })
            .collect();
        keyed.sort_by(|a, b| b.0.total_cmp(&a.0));
        idx = keyed.into_iter().take(n).map(|(_, i)| i).collect();
    } else {
        idx.shuffle(rng);
        idx.extend((len..n).map(|_| rng.random_range(0..len)));
    }
    (
        idx.iter().map(|&i| points[i]).collect(),
        idx.iter().map(|&i| task[i]).collect(),
    )
}

/// The DAE sample `index` of the procedural stream `seed` (no dense target).
/// Categories cycle through [`Category::ALL`]; half the samples (odd indices) are
/// sabotaged; of the plausible ones one in four is complete, the rest fused.
///
/// # Errors
/// [`DaeDataError::Sample`] when sampling or scanning the object fails.
pub fn dae_sample(seed: u64, index: u64) -> Result<DaeSample, DaeDataError> {
    dae_sample_from(&DaeStream::procedural(seed), index, 0)
}

/// A real mesh posed for pair `pair` of `stream`: upright, a random heading, a tilt of at
/// most [`REAL_TILT_DEG`].
/// One of `real`'s meshes, drawn and posed by `(seed, pair)`: upright in the y-up frame, a
/// random heading about y and a tilt of at most [`REAL_TILT_DEG`].
pub(crate) fn posed_real(real: &RealMeshes, seed: u64, pair: u64) -> Option<(String, TriMesh)> {
    let n = real.meshes.len() as u64;
    if n == 0 {
        return None;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(mix(seed ^ 0x4EA1_0B1E, pair));
    let j = rng.random_range(0..n) as usize;
    let heading = rng.random_range(0.0f32..std::f32::consts::TAU);
    let tilt_axis = rng.random_range(0.0f32..std::f32::consts::TAU);
    let tilt = rng.random_range(0.0f32..REAL_TILT_DEG).to_radians();
    let rot =
        glam::Quat::from_axis_angle(glam::Vec3::new(tilt_axis.cos(), 0.0, tilt_axis.sin()), tilt)
            * glam::Quat::from_rotation_y(heading);
    let mut mesh = real.meshes[j].clone();
    for v in &mut mesh.vertices {
        *v = (rot * glam::Vec3::from(*v)).to_array();
    }
    Some((real.ids[j].clone(), mesh))
}

/// The DAE sample `index` of `stream`, with a `dense`-point sample of the clean surface
/// (0: none). Pairs (`index / 2`) drawn for a real mesh ([`DaeStream::real_share`]) use one
/// of [`DaeStream::real`]; the others are procedural, categories cycling through
/// [`Category::ALL`] by pair. Odd indices are sabotaged; of the plausible samples one in
/// four is complete, the rest fused.
///
/// # Errors
/// [`DaeDataError::Sample`] when sampling or scanning the object fails.
pub fn dae_sample_from(
    stream: &DaeStream<'_>,
    index: u64,
    dense: usize,
) -> Result<DaeSample, DaeDataError> {
    let seed = stream.seed;
    let fail = |detail: String| DaeDataError::Sample { index, detail };
    let pair = index / 2;
    let real = stream
        .real
        .filter(|_| {
            let u = (mix(seed ^ 0x4EA1_5A4E, pair) >> 40) as f32 / (1u64 << 24) as f32;
            u < stream.real_share
        })
        .and_then(|r| posed_real(r, seed, pair));
    let mut rng = ChaCha8Rng::seed_from_u64(mix(seed, index));
    let (object, mesh, task_labels) = if let Some((id, mesh)) = real {
        (DaeObject::Real { id }, mesh, None)
    } else {
        let category = Category::ALL[(pair % Category::ALL.len() as u64) as usize];
        let shape_seed = mix(seed ^ 0x5EED, pair);
        let mesh = generate(category, shape_seed).mesh;
        (
            DaeObject::Procedural {
                category,
                shape_seed,
            },
            mesh,
            Some(category),
        )
    };
    let mesh = &mesh;

    let intent = Intent::ALL[rng.random_range(0..Intent::ALL.len())];
    let wanted = task_labels.map_or(&[][..], |c| intent_parts(c, intent));
    let task_labels: Vec<u32> = mesh
        .part_names
        .iter()
        .enumerate()
        .filter(|(_, n)| wanted.contains(&n.as_str()))
        .map(|(i, _)| i as u32)
        .collect();

    let target = sample_outer_surface(mesh, N_POINTS, rng.random())
        .map_err(|e| fail(e.to_string()))?
        .positions;
    let (_, radius) = frame(&target);

    let sabotage = index % 2 == 1;
    let fused = rng.random::<f32>() >= 0.25;
    let (points, labels) = if fused {
        fused_candidate(mesh, radius, &mut rng).map_err(fail)?
    } else {
        let cloud =
            sample_outer_surface(mesh, POOL, rng.random()).map_err(|e| fail(e.to_string()))?;
        let labels = cloud
            .labels(crate::cloud::PART)
            .map_or_else(|| vec![0; cloud.len()], |(v, _)| v.to_vec());
        let mut pts = cloud.positions;
        let imperfection = Imperfection::draw(radius, &mut rng);
        for p in &mut pts {
            *p = imperfection.apply(*p, &mut rng);
        }
        (pts, labels)
    };
    let task: Vec<bool> = if matches!(object, DaeObject::Real { .. }) {
        // No parts: the benchmark's height rule on the mesh's own height.
        let (lo, hi) =
            crate::cloud::Bounds::of(&mesh.vertices).map_or((0.0, 0.0), |b| (b.min[1], b.max[1]));
        ycb::task_mask(&points, (lo, hi), intent)
    } else {
        labels.iter().map(|l| task_labels.contains(l)).collect()
    };

    let (input, task, kind) = if sabotage {
        let (p, t) = sabotaged(points, task, radius, &mut rng);
        (p, t, SampleKind::Sabotaged)
    } else {
        let (p, t) = resize(&points, &task, N_POINTS, &mut rng);
        let kind = if fused {
            SampleKind::Fused
        } else {
            SampleKind::Complete
        };
        (p, t, kind)
    };
    let dense = if dense > 0 {
        // Its own sampling seed: neither the target's nor the tests' (7).
        sample_outer_surface(mesh, dense, 0xDE05E ^ index)
            .map_err(|e| fail(format!("dense target: {e}")))?
            .positions
    } else {
        Vec::new()
    };
    Ok(DaeSample {
        object,
        kind,
        input,
        task,
        target,
        dense,
    })
}

/// How a generated shape differs from the true one: slightly misplaced (rotation ≤ 3°,
/// scale ±3 %, shift ≈ 1 % of the radius) and noisy (σ 0.3–1.5 % of the radius).
struct Imperfection {
    rot: glam::Quat,
    scale: f32,
    shift: glam::Vec3,
    sigma: f32,
}

impl Imperfection {
    fn draw(radius: f32, rng: &mut ChaCha8Rng) -> Self {
        let angle = rng.random_range(-3.0f32..3.0).to_radians();
        let axis = glam::Vec3::new(gaussian(rng), gaussian(rng), gaussian(rng))
            .normalize_or(glam::Vec3::Y);
        Self {
            rot: glam::Quat::from_axis_angle(axis, angle),
            scale: rng.random_range(0.97f32..1.03),
            shift: glam::Vec3::new(gaussian(rng), gaussian(rng), gaussian(rng)) * 0.01 * radius,
            sigma: radius * rng.random_range(0.003..0.015),
        }
    }

    fn apply(&self, p: [f32; 3], rng: &mut ChaCha8Rng) -> [f32; 3] {
        let q = self.rot * glam::Vec3::from(p) * self.scale + self.shift;
        (q + glam::Vec3::new(gaussian(rng), gaussian(rng), gaussian(rng)) * self.sigma).to_array()
    }
}

/// Observed points of one scan plus the unobserved rest of the surface, misplaced and noisy
/// as a generated shape would be. Returns points and part labels (not yet resized).
fn fused_candidate(
    mesh: &crate::cloud::TriMesh,
    radius: f32,
    rng: &mut ChaCha8Rng,
) -> Result<(Vec<[f32; 3]>, Vec<u32>), String> {
    let params = ScanParams {
        views: 1,
        seed: rng.random(),
        viewpoints: Viewpoints::Sphere,
        distance: 0.5,
        noise_std: rng.random_range(0.0005..0.002),
        occlusion: rng.random_range(0.0..0.3),
        n_points: N_POINTS,
        complete_points: POOL,
        ..ScanParams::default()
    };
    let scans = scan(mesh, &params).map_err(|e| e.to_string())?;
    let Some(view) = scans.into_iter().next() else {
        return Err("the scan returned no view".into());
    };
    let labels_of = |c: &crate::cloud::PointCloud| {
        c.labels(crate::cloud::PART)
            .map_or_else(|| vec![0; c.len()], |(v, _)| v.to_vec())
    };
    // The scanner pads a view with fewer pixels than points with duplicates: drop them, so
    // no class carries duplicate points.
    let mut seen = std::collections::HashSet::new();
    let (observed, observed_labels): (Vec<[f32; 3]>, Vec<u32>) = view
        .partial
        .positions
        .iter()
        .zip(labels_of(&view.partial))
        .filter(|(p, _)| seen.insert(p.map(f32::to_bits)))
        .map(|(p, l)| (*p, l))
        .unzip();
    let complete = &view.complete;
    let imperfection = Imperfection::draw(radius, rng);
    let tree = KdTree::new(&observed);
    // A generated point is kept only where the scan saw nothing within 4 % of the radius.
    let gap2 = (0.04 * radius).powi(2);
    let mut points = observed;
    let mut labels = observed_labels;
    for (p, l) in complete.positions.iter().zip(labels_of(complete)) {
        if tree.nearest(p).is_some_and(|n| n.dist2 < gap2) {
            continue;
        }
        points.push(imperfection.apply(*p, rng));
        labels.push(l);
    }
    Ok((points, labels))
}

/// Removes the task segment (or a contiguous chunk of it when it is nearly everything),
/// then adds noise and perturbs local patches, each with probability ½; resized to
/// [`N_POINTS`].
fn sabotaged(
    points: Vec<[f32; 3]>,
    task: Vec<bool>,
    radius: f32,
    rng: &mut ChaCha8Rng,
) -> (Vec<[f32; 3]>, Vec<bool>) {
    let n = points.len();
    let n_task = task.iter().filter(|&&t| t).count();
    let mut remove = vec![false; n];
    // Removing the segment must leave the points of a candidate (no padding).
    if n_task > 0 && n - n_task >= (n / 4).max(N_POINTS) {
        remove.clone_from(&task);
    } else {
        // The segment is (nearly) the whole object, or absent: cut a ball of 30–50 % of
        // the points around a random point (of the segment when there is one).
        let candidates: Vec<usize> = (0..n).filter(|&i| n_task == 0 || task[i]).collect();
        let centre = points[candidates[rng.random_range(0..candidates.len())]];
        let tree = KdTree::new(&points);
        // At most what leaves a candidate's points (a thin object's fused pool is small).
        let k = ((n as f32 * rng.random_range(0.3..0.5)) as usize).min(n.saturating_sub(N_POINTS));
        for nb in tree.knn(&centre, k) {
            remove[nb.index] = true;
        }
    }
    let (mut kept, kept_task): (Vec<[f32; 3]>, Vec<bool>) = points
        .into_iter()
        .zip(task)
        .zip(&remove)
        .filter(|(_, r)| !**r)
        .map(|(pt, _)| pt)
        .unzip();
    // Where little could be cut, the noise and the perturbed patches always come.
    let weak_cut = remove.iter().filter(|&&r| r).count() < n / 10;
    if weak_cut || rng.random::<f32>() < 0.5 {
        let sigma = radius * rng.random_range(0.01..0.03);
        jitter(&mut kept, sigma, rng);
    }
    if (weak_cut || rng.random::<f32>() < 0.5) && kept.len() > 64 {
        let tree = KdTree::new(&kept);
        for _ in 0..rng.random_range(1..=3) {
            let centre = kept[rng.random_range(0..kept.len())];
            let k = rng.random_range(48..160).min(kept.len());
            let patch = tree.knn(&centre, k);
            if rng.random::<f32>() < 0.5 {
                // Displace the patch as a whole.
                let d = glam::Vec3::new(gaussian(rng), gaussian(rng), gaussian(rng))
                    .normalize_or(glam::Vec3::X)
                    * radius
                    * rng.random_range(0.08..0.2);
                for nb in patch {
                    kept[nb.index] = (glam::Vec3::from(kept[nb.index]) + d).to_array();
                }
            } else {
                // Scatter it.
                let s = radius * rng.random_range(0.04..0.1);
                for nb in patch {
                    for v in &mut kept[nb.index] {
                        *v += s * gaussian(rng);
                    }
                }
            }
        }
    }
    resize(&kept, &kept_task, N_POINTS, rng)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_are_deterministic_and_sized() {
        for index in 0..4 {
            let a = dae_sample(3, index).unwrap();
            let b = dae_sample(3, index).unwrap();
            assert_eq!(a, b);
            assert_eq!(a.input.len(), N_POINTS);
            assert_eq!(a.target.len(), N_POINTS);
            assert_eq!(a.task.len(), N_POINTS);
            assert_eq!(a.plausible(), index % 2 == 0);
        }
    }

    #[test]
    fn sabotage_removes_the_task_segment() {
        // Index 1: a sabotaged mug.
        let s = dae_sample(11, 1).unwrap();
        assert_eq!(s.kind, SampleKind::Sabotaged);
        // The sabotaged candidate lost points: its nearest-to-target coverage is worse.
        let tree = KdTree::new(&s.input);
        let (_, r) = frame(&s.target);
        let far = s
            .target
            .iter()
            .filter(|p| {
                tree.nearest(p)
                    .is_some_and(|n| n.dist2 > (0.08 * r).powi(2))
            })
            .count();
        assert!(
            far > N_POINTS / 50,
            "only {far} target points are far from the input"
        );
    }
}
