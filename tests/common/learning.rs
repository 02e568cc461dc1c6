//! A learner of the built-in configuration with a filled replay buffer, for the tests and the
//! benchmark that measure the update training runs (`Learner::learn`: sample a minibatch, TD
//! target, critic step, actor step, soft update, WAC's behaviour-cloning term).
//! Shared by `tests/nn_alloc.rs` and `benches/nn.rs` (`#[path]`), so both build it the same way.

use rand::RngExt;
use wac::config::ConfigBuilder;
use wac::nn::Real;
use wac::rl::learner::Learner;
use wac::rl::make_learner;
use wac::rl::replay::{Replay, Transition};
use wac::seeding::{self, Rng};

/// Transitions put in the buffer before learning (more than any batch, a few episodes' worth).
pub const FILL: usize = 4096;

/// The learner of `algo` (`qac`, `ddpg`, `wac`) with the built-in configuration at batch size
/// `batch`, a replay buffer of [`FILL`] random transitions (observations as wide as the
/// configured layout's; WAC's blend weight 0.5 on every one, so its behaviour-cloning term has
/// work), and the learning random stream.
#[allow(dead_code)] // the update bench uses learner_with only
pub fn learner(algo: &str, batch: usize) -> (Box<dyn Learner>, Replay<Real>, Rng) {
    learner_with(algo, batch, &[])
}

/// [`learner`] with these `--set` overrides on top.
#[allow(dead_code)] // not every user of this module needs it
pub fn learner_with(
    algo: &str,
    batch: usize,
    extra: &[&str],
) -> (Box<dyn Learner>, Replay<Real>, Rng) {
    let mut b = ConfigBuilder::new();
    b.set(&format!("train.algo={algo}")).expect("algo");
    b.set(&format!("train.batch_size={batch}")).expect("batch");
    for s in extra {
        b.set(s).expect("override");
    }
    let config = b.build().expect("valid config");
    let mut rng = seeding::stream(1, "bench");
    let learner = make_learner(&config, &mut rng).expect("learner");
    let mut replay = Replay::new(FILL);
    let mut u = |scale: f64| scale * (2.0 * rng.random::<f64>() - 1.0);
    let dim = wac::observation::layout_dim(config.observation.layout);
    for i in 0..FILL {
        let s: Vec<f64> = (0..dim).map(|_| u(2.0)).collect();
        let s2: Vec<f64> = (0..dim).map(|_| u(2.0)).collect();
        let a: [f64; 4] = std::array::from_fn(|_| u(1.0));
        let a_w: [f64; 4] = std::array::from_fn(|_| u(1.0));
        replay.push(&Transition {
            s: &s,
            a: &a,
            r: u(0.1),
            s2: &s2,
            terminated: i % 50 == 0,
            truncated: false,
            lambda: 0.5,
            a_w: &a_w,
            integ: [0.0; 3],
        });
    }
    (learner, replay, seeding::stream(1, "learn"))
}
