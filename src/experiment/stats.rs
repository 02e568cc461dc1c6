//! Statistics across seeds: mean, sample standard deviation, range, and seeded percentile
//! bootstrap confidence intervals of a mean and of a ratio of two means.
//!
//! A seed is one observation: the bootstrap resamples the seeds of a group with replacement
//! (`resamples` times), takes the mean of each resample, and reads the 2.5% and 97.5%
//! quantiles of those means (linear interpolation between order statistics). Each interval has
//! its own random stream, named by its purpose, derived from the bootstrap seed, so an interval
//! does not change when another is added, and the whole summary is reproducible.

use rand::RngExt;
use serde::{Deserialize, Serialize};

use crate::seeding::{self, Rng};

/// Confidence level of every interval.
pub const LEVEL: f64 = 0.95;

/// The bootstrap's settings.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Bootstrap {
    /// Resamples per interval.
    pub resamples: usize,
    /// Master seed; each interval's stream is derived from it and the interval's purpose.
    pub seed: u64,
}

/// Mean, spread and confidence interval of one quantity across seeds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Spread {
    /// Seeds (observations).
    pub n: usize,
    /// Mean.
    pub mean: f64,
    /// Sample standard deviation (n - 1 in the denominator); `None` for one seed.
    pub std: Option<f64>,
    /// Smallest value.
    pub min: f64,
    /// Largest value.
    pub max: f64,
    /// 95% bootstrap confidence interval of the mean; `None` for one seed.
    pub ci: Option<[f64; 2]>,
}

/// Mean of `xs` (NaN when empty).
pub fn mean(xs: &[f64]) -> f64 {
    xs.iter().sum::<f64>() / xs.len() as f64
}

/// Sample standard deviation of `xs`; `None` with fewer than two values.
pub fn sample_std(xs: &[f64]) -> Option<f64> {
    if xs.len() < 2 {
        return None;
    }
    let m = mean(xs);
    let ss: f64 = xs.iter().map(|x| (x - m) * (x - m)).sum();
    Some((ss / (xs.len() - 1) as f64).sqrt())
}

/// Quantile `q` of sorted values (linear interpolation between order statistics).
pub fn quantile_sorted(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let h = (sorted.len() - 1) as f64 * q.clamp(0.0, 1.0);
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(sorted.len() - 1);
    sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
}

/// The median of `xs` (NaN when empty).
pub fn median(xs: &[f64]) -> f64 {
    let mut v = xs.to_vec();
    v.sort_unstable_by(f64::total_cmp);
    quantile_sorted(&v, 0.5)
}

impl Bootstrap {
    fn rng(&self, purpose: &str) -> Rng {
        seeding::stream(self.seed, &format!("bootstrap/{purpose}"))
    }

    /// The mean of one resample of `xs` (with replacement).
    fn resample_mean(rng: &mut Rng, xs: &[f64]) -> f64 {
        let n = xs.len();
        (0..n).map(|_| xs[rng.random_range(0..n)]).sum::<f64>() / n as f64
    }

    /// The `LEVEL` interval of the sorted statistics.
    fn interval(mut stats: Vec<f64>) -> Option<[f64; 2]> {
        stats.retain(|x| x.is_finite());
        if stats.is_empty() {
            return None;
        }
        stats.sort_unstable_by(f64::total_cmp);
        let a = (1.0 - LEVEL) / 2.0;
        Some([quantile_sorted(&stats, a), quantile_sorted(&stats, 1.0 - a)])
    }

    /// Percentile bootstrap interval of the mean of `xs`; `None` with fewer than two values
    /// or a non-finite one. `purpose` names the random stream.
    pub fn mean_ci(&self, xs: &[f64], purpose: &str) -> Option<[f64; 2]> {
        if xs.len() < 2 || xs.iter().any(|x| !x.is_finite()) {
            return None;
        }
        let mut rng = self.rng(purpose);
        let stats = (0..self.resamples)
            .map(|_| Self::resample_mean(&mut rng, xs))
            .collect();
        Self::interval(stats)
    }

    /// Percentile bootstrap interval of mean(num) / mean(den), resampling both groups
    /// independently; `None` if either has fewer than two values, or if more than half the
    /// resampled denominators are zero.
    pub fn ratio_ci(&self, num: &[f64], den: &[f64], purpose: &str) -> Option<[f64; 2]> {
        if num.len() < 2 || den.len() < 2 {
            return None;
        }
        let mut rng = self.rng(purpose);
        let stats: Vec<f64> = (0..self.resamples)
            .map(|_| {
                let a = Self::resample_mean(&mut rng, num);
                let b = Self::resample_mean(&mut rng, den);
                a / b
            })
            .collect();
        if stats.iter().filter(|x| x.is_finite()).count() * 2 < stats.len() {
            return None;
        }
        Self::interval(stats)
    }

    /// Mean, spread and interval of `xs`; `None` when `xs` is empty.
    pub fn spread(&self, xs: &[f64], purpose: &str) -> Option<Spread> {
        if xs.is_empty() {
            return None;
        }
        Some(Spread {
            n: xs.len(),
            mean: mean(xs),
            std: sample_std(xs),
            min: xs.iter().copied().fold(f64::INFINITY, f64::min),
            max: xs.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            ci: self.mean_ci(xs, purpose),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_distr::{Distribution, Normal};

    fn boot(seed: u64) -> Bootstrap {
        Bootstrap {
            resamples: 10_000,
            seed,
        }
    }

    fn sample(n: usize, seed: u64) -> Vec<f64> {
        let mut rng = seeding::stream(seed, "test-sample");
        let d = Normal::new(10.0, 2.0).unwrap();
        (0..n).map(|_| d.sample(&mut rng)).collect()
    }

    #[test]
    fn spread_of_known_values() {
        let s = boot(0).spread(&[1.0, 2.0, 3.0, 6.0], "x").unwrap();
        assert_eq!((s.n, s.mean, s.min, s.max), (4, 3.0, 1.0, 6.0));
        assert!((s.std.unwrap() - (14.0f64 / 3.0).sqrt()).abs() < 1e-12);
        let [lo, hi] = s.ci.unwrap();
        // A resampled mean lies between the smallest and the largest value.
        assert!(
            (1.0..=3.0).contains(&lo) && (3.0..=6.0).contains(&hi),
            "{lo} {hi}"
        );
        let one = boot(0).spread(&[5.0], "x").unwrap();
        assert_eq!((one.std, one.ci, one.mean), (None, None, 5.0));
        assert!(boot(0).spread(&[], "x").is_none());
        assert_eq!(quantile_sorted(&[0.0, 10.0], 0.25), 2.5);
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
    }

    #[test]
    fn interval_contains_the_mean() {
        for seed in 0..20 {
            let xs = sample(5, seed);
            let [lo, hi] = boot(seed).mean_ci(&xs, "m").unwrap();
            let m = mean(&xs);
            assert!(lo < m && m < hi, "seed {seed}: {lo} < {m} < {hi}");
        }
    }

    #[test]
    fn interval_narrows_with_more_seeds() {
        let width = |n: usize| {
            let xs = sample(n, 7);
            let [lo, hi] = boot(1).mean_ci(&xs, "m").unwrap();
            hi - lo
        };
        let (w5, w50, w500) = (width(5), width(50), width(500));
        assert!(w5 > w50 && w50 > w500, "{w5} {w50} {w500}");
        // The width of a mean's interval falls about as 1/sqrt(n): 2 * 1.96 * 2 / sqrt(500).
        assert!((w500 - 0.35).abs() < 0.05, "{w500}");
    }

    #[test]
    fn reproducible_from_its_seed() {
        let xs = sample(6, 3);
        let a = boot(42).mean_ci(&xs, "episodes/wac");
        assert_eq!(a, boot(42).mean_ci(&xs, "episodes/wac"));
        assert_ne!(a, boot(43).mean_ci(&xs, "episodes/wac"));
        assert_ne!(a, boot(42).mean_ci(&xs, "episodes/ddpg"));
        let (num, den) = (sample(5, 1), sample(5, 2));
        let r = boot(42).ratio_ci(&num, &den, "ratio");
        assert_eq!(r, boot(42).ratio_ci(&num, &den, "ratio"));
    }

    #[test]
    fn ratio_interval_contains_the_ratio_of_means() {
        let num = [400.0, 440.0, 420.0, 460.0, 430.0];
        let den = [540.0, 560.0, 555.0, 575.0, 530.0];
        let [lo, hi] = boot(0).ratio_ci(&num, &den, "r").unwrap();
        let r = mean(&num) / mean(&den);
        assert!(lo < r && r < hi && hi - lo < 0.1, "{lo} {r} {hi}");
        assert!(boot(0).ratio_ci(&num, &[0.0, 0.0, 0.0], "r").is_none());
        assert!(boot(0).ratio_ci(&num, &[1.0], "r").is_none());
    }
}
