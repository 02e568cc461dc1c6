//! A fixed workload for comparing code versions of the update (issue 13): `N` learning steps
//! (`Learner::learn`, as training runs them) of one learner at one batch size on `T` threads,
//! with the wall time per update printed. Small enough to run under
//! `valgrind --tool=callgrind` (instruction counts are repeatable on a loaded machine).
//!
//! Run: `cargo bench --bench update -- [algo] [batch] [updates] [threads] [tanh]`
//! (defaults `ddpg 256 2000 1 exact`; `tanh` is `network.tanh`); the last output line is
//! `algo batch updates threads us_per_update checksum`.

use std::hint::black_box;
use std::time::Instant;
use wac::nn::Network;

#[path = "../tests/common/learning.rs"]
mod learning;

fn main() {
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| a != "--bench")
        .collect();
    let algo = args.first().map_or("ddpg", String::as_str);
    let num = |i: usize, d: usize| -> usize {
        args.get(i)
            .map(|s| {
                s.parse()
                    .unwrap_or_else(|_| panic!("argument {i}: {s} is not a number"))
            })
            .unwrap_or(d)
    };
    let (batch, updates, threads) = (num(1, 256), num(2, 2000), num(3, 1));
    wac::nn::pool::set_threads(threads);
    let tanh = args.get(4).map_or("exact", String::as_str);
    let (mut learner, replay, mut rng) =
        learning::learner_with(algo, batch, &[&format!("network.tanh={tanh}")]);
    // Warm up (sizes the workspaces, wakes the pool).
    for k in 0..5 {
        black_box(learner.learn(&replay, k, &mut rng));
    }
    let t0 = Instant::now();
    for k in 0..updates as u64 {
        black_box(learner.learn(&replay, 5 + k, &mut rng));
    }
    let us = t0.elapsed().as_secs_f64() * 1e6 / updates.max(1) as f64;
    // A checksum of the actor's weights: equal bits give equal sums.
    let sum: f64 = learner
        .shared()
        .ac
        .actor
        .params()
        .iter()
        .map(|x| f64::from(*x))
        .sum();
    println!("{algo} {batch} {updates} {threads} {us:.1} {sum:.17e}");
}
