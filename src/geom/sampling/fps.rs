//! Farthest point sampling, exact: each pick is the point farthest from all previous picks
//! (ties → lowest index), O(nN).
//!
//! Hand-written because the kernel is a tight loop whose speed is all in the layout: the
//! coordinates and the running minimum distances are kept as separate arrays (`SoA`), padded
//! to a multiple of [`LANES`], and each iteration fuses the min-distance update with a
//! per-lane arg-max, which the compiler turns into SIMD; above [`PAR_MIN_POINTS`] points
//! each iteration is split across rayon threads in fixed blocks, and the per-block winners
//! are reduced with the same (distance, lowest index) order, so the result does not
//! depend on the thread count.

use rayon::prelude::*;

use crate::geom::GeomError;

/// Points handled per SIMD step.
const LANES: usize = 8;
/// From this many points on, one iteration's update runs on several threads (below it,
/// rayon's per-iteration overhead exceeds the work).
const PAR_MIN_POINTS: usize = 32 * 1024;
/// Points per parallel block (a multiple of `LANES`).
const PAR_BLOCK: usize = 8 * 1024;

/// `n` indices into `points` chosen by farthest point sampling, starting at `start_index`
/// (which comes first). All indices are distinct, even when points coincide.
///
/// # Errors
/// [`GeomError::TooFewPoints`] when `n` exceeds the number of points;
/// [`GeomError::InvalidParameter`] when `start_index` is out of range (with `n > 0`).
///
/// # Performance
/// `n` passes over the N points; ≈ 25 ms for 2048 from 100k on 2 cores.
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
    let len = points.len().div_ceil(LANES) * LANES;
    let mut soa = Soa {
        x: vec![0.0; len],
        y: vec![0.0; len],
        z: vec![0.0; len],
    };
    for (i, p) in points.iter().enumerate() {
        soa.x[i] = p[0];
        soa.y[i] = p[1];
        soa.z[i] = p[2];
    }
    // Padding (and already picked points) hold -inf / -1: never the maximum, and min()
    // with any distance keeps them there.
    let mut dist = vec![f32::INFINITY; len];
    dist[points.len()..].fill(f32::NEG_INFINITY);
    let parallel = points.len() >= PAR_MIN_POINTS;
    let mut picks = Vec::with_capacity(n);
    let mut last = start_index;
    loop {
        picks.push(last);
        dist[last] = -1.0;
        if picks.len() == n {
            return Ok(picks);
        }
        let p = points[last];
        let (_, next) = if parallel {
            dist.par_chunks_mut(PAR_BLOCK)
                .enumerate()
                .map(|(b, d)| {
                    let s = b * PAR_BLOCK;
                    let e = s + d.len();
                    update(&soa.x[s..e], &soa.y[s..e], &soa.z[s..e], d, p, s)
                })
                .reduce(|| (f32::NEG_INFINITY, usize::MAX), better)
        } else {
            update(&soa.x, &soa.y, &soa.z, &mut dist, p, 0)
        };
        last = next;
    }
}

struct Soa {
    x: Vec<f32>,
    y: Vec<f32>,
    z: Vec<f32>,
}

/// The larger distance; on equal distances the lower index.
#[allow(
    clippy::float_cmp,
    reason = "exact ties decide by index, for determinism"
)]
fn better(a: (f32, usize), b: (f32, usize)) -> (f32, usize) {
    if b.0 > a.0 || (b.0 == a.0 && b.1 < a.1) {
        b
    } else {
        a
    }
}

/// Lowers `d` to the squared distance to `p` and returns the (distance, index) maximum,
/// lowest index on ties; `base` is the index of the slice's first point. Slice lengths are
/// multiples of `LANES`.
fn update(
    xs: &[f32],
    ys: &[f32],
    zs: &[f32],
    d: &mut [f32],
    p: [f32; 3],
    base: usize,
) -> (f32, usize) {
    let (xs, _) = xs.as_chunks::<LANES>();
    let (ys, _) = ys.as_chunks::<LANES>();
    let (zs, _) = zs.as_chunks::<LANES>();
    let (ds, _) = d.as_chunks_mut::<LANES>();
    let mut best = [f32::NEG_INFINITY; LANES];
    let mut at = [0u32; LANES];
    for (blk, (((x, y), z), d)) in xs.iter().zip(ys).zip(zs).zip(ds).enumerate() {
        let blk = blk as u32;
        for l in 0..LANES {
            let (dx, dy, dz) = (x[l] - p[0], y[l] - p[1], z[l] - p[2]);
            let dd = dx * dx + dy * dy + dz * dz;
            let m = if dd < d[l] { dd } else { d[l] };
            d[l] = m;
            // Strictly greater: within a lane the first block wins a tie.
            let gt = m > best[l];
            best[l] = if gt { m } else { best[l] };
            at[l] = if gt { blk } else { at[l] };
        }
    }
    (0..LANES)
        .map(|l| (best[l], base + at[l] as usize * LANES + l))
        .fold((f32::NEG_INFINITY, usize::MAX), better)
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
