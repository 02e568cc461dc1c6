//! Training curves of several seeds on one axis: the mean and the spread across seeds.
//!
//! Seeds of one algorithm finish different numbers of episodes in the same steps, so curves
//! are aligned in one of two ways:
//!
//! * **by index** (per-episode curves: return, length): the i-th episode of every seed; a point
//!   is drawn while at least `min_runs` seeds have an i-th episode;
//! * **by step** (cumulative curves: episodes finished, wall time; timing rows): each seed's
//!   curve is read at the same global steps, as a step function (a count changes at an episode
//!   end) or by linear interpolation (wall time), and not beyond the seed's last step; or, for
//!   rows logged at fixed steps, matched on the exact step.

use super::stats;

/// One point of an aligned curve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AlignedPoint {
    /// Position on the x axis (episode number, or global step).
    pub x: f64,
    /// Mean across the seeds that have a value here.
    pub mean: f64,
    /// Their sample standard deviation (0 for one seed).
    pub std: f64,
    /// How many seeds have a value here.
    pub n: usize,
}

/// How a seed's curve is read between its points.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Interp {
    /// The value of the last point at or before x (counts).
    Step,
    /// Linear between the points around x (times).
    Linear,
}

fn point(x: f64, values: &[f64]) -> AlignedPoint {
    AlignedPoint {
        x,
        mean: stats::mean(values),
        std: stats::sample_std(values).unwrap_or(0.0),
        n: values.len(),
    }
}

/// Align per-episode values by episode number: `runs[r][i]` is seed r's value of episode
/// i + 1; the point of episode i + 1 is drawn while at least `min_runs` seeds have it.
pub fn align_by_index(runs: &[Vec<f64>], min_runs: usize) -> Vec<AlignedPoint> {
    let longest = runs.iter().map(Vec::len).max().unwrap_or(0);
    let mut out = Vec::with_capacity(longest);
    for i in 0..longest {
        let v: Vec<f64> = runs.iter().filter_map(|r| r.get(i).copied()).collect();
        if v.len() < min_runs.max(1) {
            break;
        }
        out.push(point((i + 1) as f64, &v));
    }
    out
}

/// Align rows logged at fixed steps (`(step, value)`, ascending) on the exact step: a point
/// for every step at which at least `min_runs` seeds have a row.
pub fn align_by_key(runs: &[Vec<(u64, f64)>], min_runs: usize) -> Vec<AlignedPoint> {
    let mut keys: Vec<u64> = runs.iter().flatten().map(|(k, _)| *k).collect();
    keys.sort_unstable();
    keys.dedup();
    keys.into_iter()
        .filter_map(|k| {
            let v: Vec<f64> = runs
                .iter()
                .filter_map(|r| r.iter().find(|(s, _)| *s == k).map(|(_, y)| *y))
                .collect();
            (v.len() >= min_runs.max(1)).then(|| point(k as f64, &v))
        })
        .collect()
}

/// The value of a curve (points ascending in x) at `x`; `None` before its first point or
/// after its last.
pub fn value_at(points: &[(f64, f64)], x: f64, interp: Interp) -> Option<f64> {
    let first = points.first()?;
    let last = points.last()?;
    if x < first.0 || x > last.0 {
        return None;
    }
    // The first point beyond x.
    let i = points.partition_point(|p| p.0 <= x);
    let (x0, y0) = points[i - 1];
    match (interp, points.get(i)) {
        (Interp::Linear, Some(&(x1, y1))) if x1 > x0 => Some(y0 + (x - x0) / (x1 - x0) * (y1 - y0)),
        _ => Some(y0),
    }
}

/// `n + 1` evenly spaced points from 0 to `max`.
pub fn grid(max: f64, n: usize) -> Vec<f64> {
    let n = n.max(1);
    (0..=n).map(|i| max * i as f64 / n as f64).collect()
}

/// Align curves (points ascending in x) on `xs`: each seed read with `interp`; a point where
/// at least `min_runs` seeds have a value.
pub fn align_on_grid(
    runs: &[Vec<(f64, f64)>],
    xs: &[f64],
    interp: Interp,
    min_runs: usize,
) -> Vec<AlignedPoint> {
    xs.iter()
        .filter_map(|&x| {
            let v: Vec<f64> = runs.iter().filter_map(|r| value_at(r, x, interp)).collect();
            (v.len() >= min_runs.max(1)).then(|| point(x, &v))
        })
        .collect()
}

/// At least half the seeds (rounded up), at least one.
pub fn half(n: usize) -> usize {
    n.div_ceil(2).max(1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn by_index_stops_when_too_few_seeds_remain() {
        let runs = vec![
            vec![1.0, 2.0, 3.0, 4.0],
            vec![3.0, 4.0],
            vec![5.0, 6.0, 7.0],
        ];
        let a = align_by_index(&runs, half(3));
        assert_eq!(a.len(), 3, "episode 4 has only one of three seeds");
        assert_eq!((a[0].x, a[0].mean, a[0].n), (1.0, 3.0, 3));
        assert_eq!(a[0].std, 2.0);
        assert_eq!((a[2].x, a[2].mean, a[2].n), (3.0, 5.0, 2));
        assert_eq!(align_by_index(&runs, 1).len(), 4);
        assert!(align_by_index(&[], 1).is_empty());
    }

    #[test]
    fn by_key_matches_exact_steps() {
        let runs = vec![
            vec![(10_000, 2.0), (20_000, 4.0)],
            vec![(10_000, 4.0), (20_000, 6.0), (30_000, 9.0)],
        ];
        let a = align_by_key(&runs, 2);
        assert_eq!(a.len(), 2);
        assert_eq!((a[1].x, a[1].mean), (20_000.0, 5.0));
        assert_eq!(align_by_key(&runs, 1).last().unwrap().mean, 9.0);
    }

    #[test]
    fn step_and_linear_reading() {
        // Episodes finished against steps: ends at 100, 250, 300; the run stopped at 400.
        let ep = [
            (0.0, 0.0),
            (100.0, 1.0),
            (250.0, 2.0),
            (300.0, 3.0),
            (400.0, 3.0),
        ];
        assert_eq!(value_at(&ep, 99.0, Interp::Step), Some(0.0));
        assert_eq!(value_at(&ep, 100.0, Interp::Step), Some(1.0));
        assert_eq!(value_at(&ep, 260.0, Interp::Step), Some(2.0));
        assert_eq!(value_at(&ep, 400.0, Interp::Step), Some(3.0));
        assert_eq!(value_at(&ep, 401.0, Interp::Step), None);
        assert_eq!(value_at(&ep, -1.0, Interp::Step), None);
        let wall = [(0.0, 0.0), (100.0, 1.0), (300.0, 5.0)];
        assert_eq!(value_at(&wall, 200.0, Interp::Linear), Some(3.0));
        assert_eq!(value_at(&wall, 300.0, Interp::Linear), Some(5.0));
        assert_eq!(value_at(&[], 0.0, Interp::Linear), None);
    }

    #[test]
    fn on_a_grid_across_seeds() {
        let a = vec![(0.0, 0.0), (100.0, 2.0), (200.0, 2.0)];
        let b = vec![(0.0, 0.0), (50.0, 2.0), (150.0, 4.0)];
        let g = grid(200.0, 4);
        assert_eq!(g, [0.0, 50.0, 100.0, 150.0, 200.0]);
        let c = align_on_grid(&[a.clone(), b.clone()], &g, Interp::Step, 1);
        let means: Vec<f64> = c.iter().map(|p| p.mean).collect();
        assert_eq!(means, [0.0, 1.0, 2.0, 3.0, 2.0]);
        assert_eq!(c[4].n, 1, "seed b ends at step 150");
        let c = align_on_grid(&[a, b], &g, Interp::Linear, 2);
        assert_eq!(c.len(), 4);
        assert_eq!(c[1].mean, (1.0 + 2.0) / 2.0);
    }
}
