//! Spread: the mean of a column with a 95 % percentile-bootstrap interval, and paired
//! differences between two methods on the same samples (does the interval of the mean
//! difference exclude zero?).

use rand::RngExt as _;
use rand::SeedableRng as _;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

/// Resamples of every bootstrap.
pub const RESAMPLES: usize = 2000;

/// A mean with its 95 % bootstrap interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Interval {
    /// The mean over the samples.
    pub mean: f64,
    /// 2.5th percentile of the resampled means.
    pub lo: f64,
    /// 97.5th percentile of the resampled means.
    pub hi: f64,
    /// How many samples.
    pub n: usize,
}

impl Interval {
    /// The empty column: NaN figures, no samples.
    pub const EMPTY: Self = Self {
        mean: f64::NAN,
        lo: f64::NAN,
        hi: f64::NAN,
        n: 0,
    };

    /// Every figure times `k` (units for a table).
    #[must_use]
    pub fn scaled(self, k: f64) -> Self {
        Self {
            mean: self.mean * k,
            lo: self.lo * k,
            hi: self.hi * k,
            n: self.n,
        }
    }
}

/// The mean of `values` with a 95 % percentile-bootstrap interval over [`RESAMPLES`]
/// resamples drawn from `seed` (the same seed gives the same interval).
#[must_use]
pub fn bootstrap_mean(values: &[f64], seed: u64) -> Interval {
    let n = values.len();
    if n == 0 {
        return Interval::EMPTY;
    }
    let mean = values.iter().sum::<f64>() / n as f64;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut means: Vec<f64> = (0..RESAMPLES)
        .map(|_| (0..n).map(|_| values[rng.random_range(0..n)]).sum::<f64>() / n as f64)
        .collect();
    means.sort_by(f64::total_cmp);
    let at = |q: f64| means[((q * (RESAMPLES - 1) as f64).round() as usize).min(RESAMPLES - 1)];
    Interval {
        mean,
        lo: at(0.025),
        hi: at(0.975),
        n,
    }
}

/// What a paired comparison says.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// The interval of the mean difference lies on the full method's better side.
    FullBetter,
    /// It lies on its worse side.
    FullWorse,
    /// It contains zero: the two are not told apart by this many samples.
    NotSeparated,
}

/// The mean of `gain` (positive where the full method is better) with its interval, and
/// the verdict.
#[must_use]
pub fn paired(gain: &[f64], seed: u64) -> (Interval, Verdict) {
    let i = bootstrap_mean(gain, seed);
    let v = if i.lo > 0.0 {
        Verdict::FullBetter
    } else if i.hi < 0.0 {
        Verdict::FullWorse
    } else {
        Verdict::NotSeparated
    };
    (i, v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_interval_holds_the_mean_and_narrows_with_more_samples() {
        let few: Vec<f64> = (0..10).map(|i| f64::from(i % 5)).collect();
        let many: Vec<f64> = (0..1000).map(|i| f64::from(i % 5)).collect();
        let a = bootstrap_mean(&few, 1);
        let b = bootstrap_mean(&many, 1);
        assert!((a.mean - 2.0).abs() < 1e-12 && (b.mean - 2.0).abs() < 1e-12);
        assert!(a.lo < a.mean && a.mean < a.hi);
        assert!(b.hi - b.lo < 0.25 * (a.hi - a.lo), "{a:?} {b:?}");
        assert_eq!(bootstrap_mean(&few, 1), a, "seeded");
        assert_eq!(bootstrap_mean(&[], 1).n, 0);
    }

    #[test]
    fn a_consistent_gain_separates_and_noise_does_not() {
        let gain: Vec<f64> = (0..30).map(|i| 1.0 + 0.1 * f64::from(i % 3)).collect();
        assert_eq!(paired(&gain, 0).1, Verdict::FullBetter);
        let loss: Vec<f64> = gain.iter().map(|g| -g).collect();
        assert_eq!(paired(&loss, 0).1, Verdict::FullWorse);
        let noise: Vec<f64> = (0..30)
            .map(|i| if i % 2 == 0 { 1.0 } else { -1.0 })
            .collect();
        assert_eq!(paired(&noise, 0).1, Verdict::NotSeparated);
    }
}
