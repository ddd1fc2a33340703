//! Stage 6: fusion of the input and each aligned generated shape into a candidate
//! `P_can` of `N_can` points (the paper: 2048).
//!
//! Rule: every observed point is kept unmoved; a generated point is added only where
//! nothing was observed — farther than the fill distance (default 2 × the input's median
//! spacing) from every input point. The union is thinned to `N_can` by farthest point
//! sampling, starting from an observed point, so the density is even: otherwise a
//! 2048-point scan alone would fill the whole budget and the completion would vanish.
//! (When the union has fewer than `N_can` points it is padded with random duplicates.)
//! Each candidate carries `observed` (from `P_in`) and `task` masks (the input's mask on
//! observed points, the candidate's on generated ones).
//!
//! Carving ([`FuseParams::carve`], off by default; `tosc run --carve full`): a generated point in space the sensor saw
//! through — in front of the observed surface, or on a background ray
//! ([`crate::generate::generic::FreeSpace`], seen from the sensor when known, else the depth
//! view's camera) — cannot be on the object and is dropped, as the category-agnostic prior
//! carves its hull. A template whose blade is wider than the real one, or a fit turned the
//! wrong way, then adds nothing where the scan proves emptiness. Under gravity (the
//! prior's `gravity_up`, +y by default) the object rests on a support under its lowest
//! observed point ([`FuseParams::support`]): generated points more than the fill distance
//! below that plane are dropped too (a template fitted too low reaches under the table).

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::{AlignOutput, InputOutput, StageError};
use crate::cloud::{Attribute, PointCloud};
use crate::generate::Symmetry;
use crate::generate::generic::FreeSpace;
use crate::geom::kdtree::KdTree;
use crate::geom::sampling::{fps, resample_indices};
use crate::geom::spacing::median_spacing;
use crate::regions::Regions;

/// Parameters of stage 6.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct FuseParams {
    /// `N_can` (default 2048).
    pub points: usize,
    /// Fill distance, metres (`None` = 2 × the input's median spacing, default).
    pub fill_distance: Option<f32>,
    /// Which generated points in the observation's free space are dropped.
    pub carve: Carve,
    /// Under gravity, drop generated points below the support plane (default false).
    pub support: bool,
}

impl Default for FuseParams {
    fn default() -> Self {
        Self {
            points: 2048,
            fill_distance: None,
            carve: Carve::Off,
            support: false,
        }
    }
}

/// Free-space carving of the generated points ([`FuseParams::carve`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Carve {
    /// Keep every generated point (the default: carving helps out-of-family shapes and
    /// costs in-family ones, docs/evaluation.md).
    #[default]
    Off,
    /// Drop the points in front of the observed surface only: an occluder segmented away
    /// at the object's border reads as background, so this never drops a hidden part.
    Front,
    /// Also drop the points on background rays (the camera saw past the object there).
    Full,
}

/// Stage 6's result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FuseOutput {
    /// One fused candidate per aligned candidate, with `observed` and `task` masks.
    pub candidates: Vec<PointCloud>,
    /// The fill distance used, metres.
    pub fill_distance: f32,
    /// Per candidate: generated points dropped by carving (in free space or under the
    /// support).
    #[serde(default)]
    pub carved: Vec<usize>,
}

/// Where the observation was seen from, which way is up and the object's symmetries, for
/// carving.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Viewing<'a> {
    /// The sensor's position when known, else the depth view's camera.
    pub eye: [f32; 3],
    /// Gravity's up (unit), when known and the support is to be carved (the pipeline
    /// leaves it out for the category-agnostic prior, whose hull has its own support).
    pub up: Option<[f32; 3]>,
    /// The symmetries stage 3 accepted (input frame): their images of the observation are
    /// evidence too, so the support plane lies under them (a lemon's mirrored underside).
    pub symmetries: &'a [Symmetry],
}

/// What carving knows: the observation's free space and the support plane.
struct Carver {
    /// The free space, and whether background rays count.
    free: Option<(FreeSpace, bool)>,
    /// Up and the lowest height a generated point may have along it.
    floor: Option<(glam::Vec3, f32)>,
}

impl Carver {
    fn new(observed: &[[f32; 3]], params: &FuseParams, viewing: Viewing<'_>, fill: f32) -> Self {
        let background = params.carve == Carve::Full;
        let free = (params.carve != Carve::Off).then(|| {
            // Stage 0 pads a small scan with duplicates, whose spacing is 0.
            let distinct = crate::generate::prior::distinct_points(observed);
            FreeSpace::new(&distinct, viewing.eye, median_spacing(&distinct))
        });
        let free = free.map(|f| (f, background));
        // The support plane: the lowest height of the evidence (the observation and its
        // symmetric images) along up, less the fill distance.
        let floor = viewing
            .up
            .filter(|_| params.support)
            .map(glam::Vec3::from)
            .map(|up| {
                let height = |p: [f32; 3]| up.dot(glam::Vec3::from(p));
                let low = observed
                    .iter()
                    .map(|&p| height(p))
                    .chain(
                        viewing
                            .symmetries
                            .iter()
                            .filter(|s| turns_over(s, up))
                            .flat_map(|s| observed.iter().map(move |&p| height(s.apply(p)))),
                    )
                    .fold(f32::INFINITY, f32::min);
                (up, low - fill)
            });
        Self { free, floor }
    }

    /// Whether a generated point at `p` is dropped.
    fn drops(&self, p: [f32; 3]) -> bool {
        self.floor
            .is_some_and(|(up, h)| up.dot(glam::Vec3::from(p)) < h)
            || self
                .free
                .as_ref()
                .is_some_and(|(f, background)| f.seen_through(p, *background))
    }
}

/// Whether a symmetry turns up to within 60° of down (a horizontal mirror, a half turn
/// about a horizontal axis): only those can show an underside below the lowest observed
/// point. A tilted vertical mirror's images sink a little below the observation without
/// showing anything, and would lower the support under a thin lid's hull.
fn turns_over(s: &Symmetry, up: glam::Vec3) -> bool {
    let o = glam::Vec3::from(s.apply([0.0; 3]));
    let turned = glam::Vec3::from(s.apply(up.to_array())) - o;
    turned.dot(up) <= -0.5
}

/// Fuses every candidate.
///
/// # Errors
/// [`StageError::Invalid`] for `N_can` = 0 or a bad fill distance.
pub fn run(
    input: &InputOutput,
    regions: &Regions,
    aligned: &AlignOutput,
    params: &FuseParams,
    viewing: Viewing<'_>,
) -> Result<FuseOutput, StageError> {
    if params.points == 0 {
        return Err(StageError::Invalid("fuse.points must be positive".into()));
    }
    let observed = &input.cloud.positions;
    let fill = params
        .fill_distance
        .unwrap_or_else(|| 2.0 * median_spacing(observed));
    if !(fill.is_finite() && fill >= 0.0) {
        return Err(StageError::Invalid(format!(
            "fuse.fill_distance must be finite and non-negative, got {fill}"
        )));
    }
    let tree = KdTree::new(observed);
    let fill2 = fill * fill;
    let carver = Carver::new(observed, params, viewing, fill);
    let fused = aligned
        .candidates
        .par_iter()
        .map(|c| {
            let mut positions = observed.clone();
            let mut is_observed = vec![true; observed.len()];
            let mut task = regions.input.clone();
            let mut carved = 0;
            for (p, &t) in c.aligned.iter().zip(&c.task_mask) {
                if tree.nearest(p).is_none_or(|nb| nb.dist2 > fill2) {
                    if carver.drops(*p) {
                        carved += 1;
                        continue;
                    }
                    positions.push(*p);
                    is_observed.push(false);
                    task.push(t);
                }
            }
            let picks = if positions.len() >= params.points {
                fps(&positions, params.points, 0)?
            } else {
                resample_indices(positions.len(), params.points, 0)?
            };
            let mut cloud =
                PointCloud::from_positions(picks.iter().map(|&i| positions[i]).collect());
            cloud.attributes.insert(
                crate::cloud::OBSERVED.into(),
                Attribute::Mask(picks.iter().map(|&i| is_observed[i]).collect()),
            );
            cloud.attributes.insert(
                crate::cloud::TASK.into(),
                Attribute::Mask(picks.iter().map(|&i| task[i]).collect()),
            );
            Ok((cloud, carved))
        })
        .collect::<Result<Vec<_>, StageError>>()?;
    let (candidates, carved) = fused.into_iter().unzip();
    Ok(FuseOutput {
        candidates,
        fill_distance: fill,
        carved,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A box's top (y = 0.1) and front face (z = 0.1), x and z in ±0.1, seen from above
    /// and in front.
    fn scene() -> (Vec<[f32; 3]>, Viewing<'static>) {
        let mut pts = Vec::new();
        for i in 0..=40 {
            for j in 0..=40 {
                let (a, b) = (-0.1 + 0.005 * i as f32, -0.1 + 0.005 * j as f32);
                pts.push([a, 0.1, b]);
                if b >= 0.0 {
                    pts.push([a, b, 0.1]);
                }
            }
        }
        let viewing = Viewing {
            eye: [0.0, 0.5, 0.5],
            up: Some([0.0, 1.0, 0.0]),
            symmetries: &[],
        };
        (pts, viewing)
    }

    #[test]
    fn carving_drops_seen_through_and_underground_points_only() {
        let (observed, viewing) = scene();
        let params = FuseParams {
            carve: Carve::Full,
            support: true,
            ..FuseParams::default()
        };
        let carver = Carver::new(&observed, &params, viewing, 0.01);
        // Hidden inside the box, behind its faces: kept.
        assert!(!carver.drops([0.0, 0.05, 0.0]));
        assert!(!carver.drops([0.0, 0.05, -0.1]));
        // Above the top, where the camera saw the top through it.
        assert!(carver.drops([0.0, 0.15, 0.0]));
        // Beside the box, where the camera saw background.
        assert!(carver.drops([0.4, 0.05, 0.0]));
        // Under the support (the lowest observed point is at y = 0).
        assert!(carver.drops([0.0, -0.05, 0.0]));
        assert!(!carver.drops([0.0, -0.005, 0.0]));
        // Front only: the background ray's point stays (it may be an occluded part).
        let front = FuseParams {
            carve: Carve::Front,
            ..params
        };
        let carver = Carver::new(&observed, &front, viewing, 0.01);
        assert!(carver.drops([0.0, 0.15, 0.0]));
        assert!(!carver.drops([0.4, 0.05, 0.0]));
        // A mirror about y = 0 puts evidence under the lowest observed point: the support
        // plane moves down with it.
        let mirror = [Symmetry::Mirror {
            point: [0.0, 0.0, 0.0],
            normal: [0.0, 1.0, 0.0],
        }];
        let mirrored = Viewing {
            symmetries: &mirror,
            ..viewing
        };
        let carver = Carver::new(&observed, &params, mirrored, 0.01);
        assert!(!carver.drops([0.0, -0.05, 0.0]));
        assert!(carver.drops([0.0, -0.15, 0.0]));
        // A tilted vertical mirror shows no underside: the plane stays.
        let n = glam::Vec3::new(1.0, 0.3, 0.0).normalize().to_array();
        let tilted = [Symmetry::Mirror {
            point: [0.0; 3],
            normal: n,
        }];
        let carver = Carver::new(
            &observed,
            &params,
            Viewing {
                symmetries: &tilted,
                ..viewing
            },
            0.01,
        );
        assert!(carver.drops([0.0, -0.05, 0.0]));
        // Both off: nothing is dropped.
        let off = FuseParams {
            carve: Carve::Off,
            support: false,
            ..params
        };
        let keep = Carver::new(&observed, &off, viewing, 0.01);
        for p in [[0.0, 0.15, 0.0], [0.4, 0.05, 0.0], [0.0, -0.05, 0.0]] {
            assert!(!keep.drops(p));
        }
    }
}
