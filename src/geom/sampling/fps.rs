//! Farthest point sampling, exact: each pick is the point farthest from all previous picks
//! (ties → lowest index), the same picks as the textbook O(nN) loop.
//!
//! Hand-written for speed, with spatial pruning in the manner of bucket-based FPS
//! (`QuickFPS`, Han et al. 2023): the points are split by a kd-tree into buckets of at most
//! `BUCKET` (128) points, each with its bounding box and the largest of its points' current
//! distances to the picks. A new pick can only lower the distance of a point closer to it
//! than that point's current distance, so a bucket whose box is farther from the pick than
//! its largest distance is skipped whole. After the first picks most buckets are skipped,
//! and the cost falls from n·N distance updates to about N·log n. Inside a bucket the
//! coordinates and distances are separate arrays (`SoA`) padded to a multiple of
//! `LANES` (8), so the update loop is SIMD; when many buckets need updating (the first
//! picks of a large cloud) they are updated in parallel.

use rayon::prelude::*;

use crate::geom::GeomError;

/// Points handled per SIMD step.
const LANES: usize = 8;
/// Most points per bucket: small enough to prune finely, large enough that the per-bucket
/// box test is cheap next to the update.
const BUCKET: usize = 128;
/// Points to update in one pick above which the buckets are updated in parallel.
const PAR_MIN_POINTS: usize = 32 * 1024;

/// `n` indices into `points` chosen by farthest point sampling, starting at `start_index`
/// (which comes first). All indices are distinct, even when points coincide.
///
/// # Errors
/// [`GeomError::TooFewPoints`] when `n` exceeds the number of points;
/// [`GeomError::InvalidParameter`] when `start_index` is out of range (with `n > 0`).
///
/// # Performance
/// A kd-tree split (O(N log N)), then per pick only the buckets the pick can affect:
/// ≈ 30 ms for 2048 from 100k, ≈ 0.2 ms for 512 from 2048 on 2 cores
/// (`benches/sampling_hpr_depth.rs`; `Open3D`'s single-threaded O(nN)
/// `farthest_point_down_sample` on the same inputs: ≈ 260 ms and ≈ 1.1 ms).
pub fn fps(points: &[[f32; 3]], n: usize, start_index: usize) -> Result<Vec<usize>, GeomError> {
    if n == 0 {
        return Ok(Vec::new());
    }
    if n > points.len() {
        return Err(GeomError::TooFewPoints {
            what: "farthest point sampling",
            needed: n,
            got: points.len(),
        });
    }
    if start_index >= points.len() {
        return Err(GeomError::InvalidParameter {
            name: "start_index",
            detail: format!("{start_index} is out of range for {} points", points.len()),
        });
    }
    if points.len() > u32::MAX as usize {
        return Err(GeomError::InvalidParameter {
            name: "points",
            detail: "more than 2^32 points".into(),
        });
    }
    let mut b = Buckets::new(points);
    let cap = b.cap;
    let mut picks = Vec::with_capacity(n);
    let mut last = start_index;
    let mut todo = vec![false; b.len()];
    loop {
        picks.push(last);
        let slot = b.slot_of[last] as usize;
        b.dist[slot] = -1.0;
        if picks.len() == n {
            return Ok(picks);
        }
        let p = points[last];
        // A bucket needs updating only if some distance in it can drop: its largest exceeds
        // the pick's distance to its box (a 1e-5 margin keeps rounding of the two distance
        // formulas from skipping one that the plain loop would update). The bucket holding
        // the pick always updates: its maximum may have been the pick.
        let mut count = 0;
        for (k, t) in todo.iter_mut().enumerate() {
            *t = k == slot / cap || b.state[k].0 > b.box_dist2(k, p) * (1.0 - 1e-5);
            count += usize::from(*t);
        }
        if count * cap < PAR_MIN_POINTS {
            for k in (0..b.len()).filter(|&k| todo[k]) {
                b.update(k, p);
            }
        } else {
            let Buckets {
                x,
                y,
                z,
                dist,
                orig,
                state,
                ..
            } = &mut b;
            dist.par_chunks_mut(cap)
                .zip(state.par_iter_mut())
                .enumerate()
                .filter(|(k, _)| todo[*k])
                .for_each(|(k, (d, st))| {
                    let r = k * cap..(k + 1) * cap;
                    *st = update(&x[r.clone()], &y[r.clone()], &z[r.clone()], d, &orig[r], p);
                });
        }
        let best = b
            .state
            .iter()
            .copied()
            .fold((f32::NEG_INFINITY, u32::MAX), better);
        last = best.1 as usize;
    }
}

/// The points in kd-tree buckets, each bucket `cap` slots (padded), `SoA`.
struct Buckets {
    cap: usize,
    x: Vec<f32>,
    y: Vec<f32>,
    z: Vec<f32>,
    /// Current squared distance to the nearest pick; -1 for picks, -inf for padding.
    dist: Vec<f32>,
    /// Original index per slot (`u32::MAX` for padding).
    orig: Vec<u32>,
    /// Slot of each original point.
    slot_of: Vec<u32>,
    /// Per bucket: box min and max.
    boxes: Vec<([f32; 3], [f32; 3])>,
    /// Per bucket: the largest distance and its point (lowest original index on ties);
    /// +inf until the first update.
    state: Vec<(f32, u32)>,
}

impl Buckets {
    fn new(points: &[[f32; 3]]) -> Self {
        // Halve exactly until buckets hold at most BUCKET points, so all leaves have
        // ⌊N/2^d⌋ or ⌈N/2^d⌉ points and one padded capacity fits all.
        let mut depth = 0;
        while points.len().div_ceil(1 << depth) > BUCKET {
            depth += 1;
        }
        let cap = points.len().div_ceil(1 << depth).div_ceil(LANES) * LANES;
        let mut perm: Vec<u32> = (0..points.len() as u32).collect();
        split(points, &mut perm, depth);
        let leaves = 1usize << depth;
        let total = leaves * cap;
        let mut b = Self {
            cap,
            x: vec![0.0; total],
            y: vec![0.0; total],
            z: vec![0.0; total],
            dist: vec![f32::NEG_INFINITY; total],
            orig: vec![u32::MAX; total],
            slot_of: vec![0; points.len()],
            boxes: Vec::with_capacity(leaves),
            state: vec![(f32::INFINITY, u32::MAX); leaves],
        };
        let mut ranges = Vec::with_capacity(leaves);
        leaf_ranges(0, points.len(), depth, &mut ranges);
        for (k, &(start, end)) in ranges.iter().enumerate() {
            // Within a bucket, slots in index order: the first slot holding the maximum is
            // then the lowest index holding it.
            perm[start..end].sort_unstable();
            let mut lo = [f32::INFINITY; 3];
            let mut hi = [f32::NEG_INFINITY; 3];
            for (j, &i) in perm[start..end].iter().enumerate() {
                let s = k * cap + j;
                let q = points[i as usize];
                (b.x[s], b.y[s], b.z[s]) = (q[0], q[1], q[2]);
                b.dist[s] = f32::INFINITY;
                b.orig[s] = i;
                b.slot_of[i as usize] = s as u32;
                for c in 0..3 {
                    lo[c] = lo[c].min(q[c]);
                    hi[c] = hi[c].max(q[c]);
                }
            }
            b.boxes.push((lo, hi));
        }
        b
    }

    fn len(&self) -> usize {
        self.boxes.len()
    }

    /// Updates bucket `k` for a pick at `p`.
    fn update(&mut self, k: usize, p: [f32; 3]) {
        let r = k * self.cap..(k + 1) * self.cap;
        self.state[k] = update(
            &self.x[r.clone()],
            &self.y[r.clone()],
            &self.z[r.clone()],
            &mut self.dist[r.clone()],
            &self.orig[r],
            p,
        );
    }

    /// Squared distance from `p` to bucket `k`'s box.
    fn box_dist2(&self, k: usize, p: [f32; 3]) -> f32 {
        let (lo, hi) = self.boxes[k];
        let mut d2 = 0.0;
        for c in 0..3 {
            let e = (lo[c] - p[c]).max(p[c] - hi[c]).max(0.0);
            d2 += e * e;
        }
        d2
    }
}

/// The leaves of [`split`]'s exact halving of `lo..hi`, in order.
fn leaf_ranges(lo: usize, hi: usize, depth: u32, out: &mut Vec<(usize, usize)>) {
    if depth == 0 {
        out.push((lo, hi));
    } else {
        let mid = lo + (hi - lo) / 2;
        leaf_ranges(lo, mid, depth - 1, out);
        leaf_ranges(mid, hi, depth - 1, out);
    }
}

/// Median split along the widest axis, `depth` levels, in place (deterministic:
/// coordinate ties ordered by index).
fn split(points: &[[f32; 3]], perm: &mut [u32], depth: u32) {
    if depth == 0 || perm.len() < 2 {
        return;
    }
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for &i in perm.iter() {
        let q = points[i as usize];
        for c in 0..3 {
            lo[c] = lo[c].min(q[c]);
            hi[c] = hi[c].max(q[c]);
        }
    }
    let axis = (0..3)
        .max_by(|&a, &b| (hi[a] - lo[a]).total_cmp(&(hi[b] - lo[b])))
        .unwrap_or(0);
    let mid = perm.len() / 2;
    perm.select_nth_unstable_by(mid, |&a, &b| {
        points[a as usize][axis]
            .total_cmp(&points[b as usize][axis])
            .then(a.cmp(&b))
    });
    let (left, right) = perm.split_at_mut(mid);
    if left.len() + right.len() >= 4096 {
        rayon::join(
            || split(points, left, depth - 1),
            || split(points, right, depth - 1),
        );
    } else {
        split(points, left, depth - 1);
        split(points, right, depth - 1);
    }
}

/// The larger distance; on equal distances the lower index.
#[allow(
    clippy::float_cmp,
    reason = "exact ties decide by index, for determinism"
)]
fn better(a: (f32, u32), b: (f32, u32)) -> (f32, u32) {
    if b.0 > a.0 || (b.0 == a.0 && b.1 < a.1) {
        b
    } else {
        a
    }
}

/// Lowers the bucket's distances `d` to the squared distance to `p` and returns its new
/// (largest distance, lowest original index among the points that have it): slots are in
/// index order, so that is the first slot holding the maximum.
#[allow(
    clippy::float_cmp,
    reason = "exact ties decide by index, for determinism"
)]
fn update(
    xs: &[f32],
    ys: &[f32],
    zs: &[f32],
    d: &mut [f32],
    orig: &[u32],
    p: [f32; 3],
) -> (f32, u32) {
    let (xs, _) = xs.as_chunks::<LANES>();
    let (ys, _) = ys.as_chunks::<LANES>();
    let (zs, _) = zs.as_chunks::<LANES>();
    let (ds, _) = d.as_chunks_mut::<LANES>();
    let mut best = [f32::NEG_INFINITY; LANES];
    let mut at = [0u32; LANES];
    for (blk, (((x, y), z), d)) in xs.iter().zip(ys).zip(zs).zip(ds.iter_mut()).enumerate() {
        // Whole-array reads and writes: written lane by lane in place, LLVM keeps this
        // loop scalar; through local arrays it emits packed min/mul/max (checked in the
        // asm).
        let mut m = [0.0f32; LANES];
        for l in 0..LANES {
            let (dx, dy, dz) = (x[l] - p[0], y[l] - p[1], z[l] - p[2]);
            let dd = dx * dx + dy * dy + dz * dz;
            m[l] = if dd < d[l] { dd } else { d[l] };
        }
        *d = m;
        let blk = blk as u32;
        let mut nb = best;
        let mut na = at;
        for l in 0..LANES {
            // Strictly greater: within a lane the first block keeps a tie.
            let gt = m[l] > best[l];
            nb[l] = if gt { m[l] } else { best[l] };
            na[l] = if gt { blk } else { at[l] };
        }
        best = nb;
        at = na;
    }
    let (mut max, mut slot) = (f32::NEG_INFINITY, usize::MAX);
    for l in 0..LANES {
        let s = at[l] as usize * LANES + l;
        if best[l] > max || (best[l] == max && s < slot) {
            (max, slot) = (best[l], s);
        }
    }
    (max, orig.get(slot).copied().unwrap_or(u32::MAX))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Straightforward O(nN) reference.
    fn naive(points: &[[f32; 3]], n: usize, start: usize) -> Vec<usize> {
        let d2 = |a: &[f32; 3], b: &[f32; 3]| (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f32>();
        let mut dist = vec![f32::INFINITY; points.len()];
        let mut picks = vec![start];
        while picks.len() < n {
            let last = points[*picks.last().unwrap()];
            for (i, p) in points.iter().enumerate() {
                dist[i] = dist[i].min(d2(p, &last));
            }
            for &q in &picks {
                dist[q] = -1.0;
            }
            let mut best = 0;
            for i in 0..points.len() {
                if dist[i] > dist[best] {
                    best = i;
                }
            }
            picks.push(best);
        }
        picks
    }

    fn spiral(n: usize) -> Vec<[f32; 3]> {
        (0..n)
            .map(|i| {
                let t = i as f32 * 0.173;
                [
                    t.sin() * (1.0 + 0.1 * t.cos()),
                    (t * 0.37).cos(),
                    (t * 0.05).sin(),
                ]
            })
            .collect()
    }

    #[test]
    fn matches_naive_serial_and_parallel() {
        for (n_pts, n) in [(1001, 64), (PAR_MIN_POINTS + 77, 40)] {
            let pts = spiral(n_pts);
            assert_eq!(fps(&pts, n, 5).unwrap(), naive(&pts, n, 5));
        }
    }

    #[test]
    fn matches_naive_on_a_grid_full_of_ties() {
        // Equal distances everywhere: the pruned search must break ties like the plain loop.
        let pts: Vec<[f32; 3]> = (0..2000)
            .map(|i| [(i % 20) as f32, ((i / 20) % 20) as f32, (i / 400) as f32])
            .collect();
        assert_eq!(fps(&pts, 2000, 777).unwrap(), naive(&pts, 2000, 777));
    }

    #[test]
    fn duplicates_and_errors() {
        // Three distinct positions, each twice: all six indices come out, once each.
        let pts = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 0.0, 0.0],
            [0.0, 2.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 2.0, 0.0],
        ];
        let mut p = fps(&pts, 6, 0).unwrap();
        assert_eq!(&p[..3], &[0, 3, 1]);
        p.sort_unstable();
        assert_eq!(p, vec![0, 1, 2, 3, 4, 5]);
        assert!(matches!(
            fps(&pts, 7, 0),
            Err(GeomError::TooFewPoints { .. })
        ));
        assert!(matches!(
            fps(&pts, 2, 6),
            Err(GeomError::InvalidParameter { .. })
        ));
        assert!(fps(&[], 0, 0).unwrap().is_empty());
    }
}
