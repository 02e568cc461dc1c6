//! The monotonic microsecond clock of the flight loop and the simulated vehicle, and the
//! loop-latency histogram.
//!
//! [`Clock`] counts microseconds from its creation on `std::time::Instant` (monotonic) and
//! remembers the wall-clock time of that instant, so that MCAP log times are real dates while
//! every interval is measured on the monotonic clock. Threads in one process (tests, `wac
//! demo`) can share one `Clock`, so their timestamps compare directly.
//!
//! [`LatencyHistogram`] records durations in 1 us bins without allocating after creation.

use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use serde::Serialize;

/// A monotonic clock in microseconds from a fixed instant.
#[derive(Clone, Copy, Debug)]
pub struct Clock {
    base: Instant,
    /// Wall-clock time of `base`, ns since the Unix epoch (0 if the system clock is before it).
    unix_base_ns: u64,
}

impl Default for Clock {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock {
    /// A clock starting now.
    pub fn new() -> Clock {
        let unix_base_ns = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX));
        Clock {
            base: Instant::now(),
            unix_base_ns,
        }
    }

    /// Microseconds since the clock started.
    #[inline]
    pub fn now_us(&self) -> u64 {
        u64::try_from(self.base.elapsed().as_micros()).unwrap_or(u64::MAX)
    }

    /// The instant `us` microseconds after the clock started.
    pub fn instant_at(&self, us: u64) -> Instant {
        self.base + Duration::from_micros(us)
    }

    /// The wall-clock time of clock reading `us`, ns since the Unix epoch (for log times).
    #[inline]
    pub fn unix_ns(&self, us: u64) -> u64 {
        self.unix_base_ns.saturating_add(us.saturating_mul(1000))
    }
}

/// Percentiles of recorded durations, us.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct LatencySummary {
    /// Durations recorded.
    pub count: u64,
    /// Median, us.
    pub p50_us: f64,
    /// 99th percentile, us.
    pub p99_us: f64,
    /// Largest, us.
    pub max_us: f64,
    /// Mean, us.
    pub mean_us: f64,
}

impl LatencySummary {
    /// "p50 X us, p99 Y us, max Z us", or "none recorded" when nothing was (no NaN printed).
    pub fn text(&self) -> String {
        if self.count == 0 {
            "none recorded".to_string()
        } else {
            format!(
                "p50 {} us, p99 {} us, max {} us",
                self.p50_us, self.p99_us, self.max_us
            )
        }
    }
}

/// Durations in 1 us bins up to [`LatencyHistogram::MAX_US`] (longer ones share the last
/// bin, and the largest is kept exactly). Allocates once, at creation.
#[derive(Clone, Debug)]
pub struct LatencyHistogram {
    bins: Box<[u32]>,
    count: u64,
    sum_us: u64,
    max_us: u64,
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self::new()
    }
}

impl LatencyHistogram {
    /// Durations above this share the last bin, us.
    pub const MAX_US: usize = 50_000;

    /// An empty histogram.
    pub fn new() -> LatencyHistogram {
        LatencyHistogram {
            bins: vec![0u32; Self::MAX_US + 1].into_boxed_slice(),
            count: 0,
            sum_us: 0,
            max_us: 0,
        }
    }

    /// Record one duration, us. Never allocates.
    #[inline]
    pub fn record(&mut self, us: u64) {
        let i = usize::try_from(us).unwrap_or(usize::MAX).min(Self::MAX_US);
        if let Some(b) = self.bins.get_mut(i) {
            *b = b.saturating_add(1);
        }
        self.count += 1;
        self.sum_us = self.sum_us.saturating_add(us);
        self.max_us = self.max_us.max(us);
    }

    /// The smallest duration d such that at least a fraction `q` of the recorded ones are
    /// at most d, us (NaN when empty).
    pub fn quantile(&self, q: f64) -> f64 {
        if self.count == 0 {
            return f64::NAN;
        }
        let need = ((q.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0u64;
        for (i, &n) in self.bins.iter().enumerate() {
            seen += u64::from(n);
            if seen >= need {
                return if i == Self::MAX_US {
                    self.max_us as f64
                } else {
                    i as f64
                };
            }
        }
        self.max_us as f64
    }

    /// Count, p50, p99, max and mean.
    pub fn summary(&self) -> LatencySummary {
        LatencySummary {
            count: self.count,
            p50_us: self.quantile(0.5),
            p99_us: self.quantile(0.99),
            max_us: if self.count == 0 {
                f64::NAN
            } else {
                self.max_us as f64
            },
            mean_us: if self.count == 0 {
                f64::NAN
            } else {
                self.sum_us as f64 / self.count as f64
            },
        }
    }

    /// Forget everything recorded.
    pub fn clear(&mut self) {
        self.bins.iter_mut().for_each(|b| *b = 0);
        self.count = 0;
        self.sum_us = 0;
        self.max_us = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clock_is_monotonic_and_maps_to_wall_time() {
        let c = Clock::new();
        let a = c.now_us();
        let b = c.now_us();
        assert!(b >= a);
        assert_eq!(c.unix_ns(1) - c.unix_ns(0), 1000);
        assert!(c.instant_at(5) > c.instant_at(4));
    }

    #[test]
    fn histogram_quantiles() {
        let mut h = LatencyHistogram::new();
        assert!(h.quantile(0.5).is_nan());
        for us in 1..=100 {
            h.record(us);
        }
        let s = h.summary();
        assert_eq!(
            (s.count, s.p50_us, s.p99_us, s.max_us),
            (100, 50.0, 99.0, 100.0)
        );
        assert!((s.mean_us - 50.5).abs() < 1e-12);
        h.record(1_000_000);
        assert_eq!(h.summary().max_us, 1_000_000.0);
        assert_eq!(h.quantile(1.0), 1_000_000.0);
        h.clear();
        assert_eq!(h.summary().count, 0);
    }

    #[test]
    fn a_latency_summary_with_no_cycles_prints_no_nan() {
        let mut h = LatencyHistogram::new();
        assert_eq!(h.summary().text(), "none recorded");
        h.record(120);
        let t = h.summary().text();
        assert!(t.starts_with("p50 120 us") && !t.contains("NaN"), "{t}");
    }
}
