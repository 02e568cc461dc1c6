//! Allocation counts, with a counting global allocator (this test binary only).
//!
//! * Single-sample inference allocates nothing.
//! * A steady-state learning step of each learner (`Learner::learn`, what training runs:
//!   minibatch sampling, TD target, critic and actor steps, WAC's behaviour-cloning term, soft
//!   updates, TD3's smoothing noise and second critic) allocates nothing in `wac`'s own code. The GEMM engine, matrixmultiply, allocates
//!   and frees one packing buffer inside every call; that is the only allocation left, so a
//!   step makes at most one allocation per GEMM call (36; TD3: 50), the same number every
//!   time, and keeps none of them.

use wac::nn::{ActorInference, Mlp, MlpInference, MlpSpec, OutputInit};
use wac::seeding;

#[path = "common/learning.rs"]
mod learning;

#[path = "common/counting.rs"]
mod counting;
use counting::count;

/// GEMM calls in one learning step: target (4 actor + 4 critic), critic step (4 forward + 6
/// backward), actor step (4 + 4 forward, 3 critic backward to da, 7 actor backward). The same
/// for QAC (online networks in the target), DDPG and WAC (the behaviour-cloning term adds none).
const GEMMS_PER_UPDATE: u64 = 36;
/// TD3's (with the actor at every update, the default actor_every = 1): a second target critic
/// in the target (+4) and a second critic step (+10).
const GEMMS_PER_TD3_UPDATE: u64 = GEMMS_PER_UPDATE + 14;

fn learn_allocations(algo: &str) {
    let gemms = if algo == "td3" {
        GEMMS_PER_TD3_UPDATE
    } else {
        GEMMS_PER_UPDATE
    };
    let (mut learner, replay, mut rng) = learning::learner(algo, 64);
    for k in 0..3 {
        learner.learn(&replay, k, &mut rng);
    }
    let (a1, live1, _) = count(|| learner.learn(&replay, 3, &mut rng));
    let (a2, live2, _) = count(|| learner.learn(&replay, 4, &mut rng));
    eprintln!("{algo}: {a1} allocations per learning step (matrixmultiply packing buffers)");
    assert_eq!(a1, a2, "{algo}: the same allocations every step");
    assert!(
        a1 <= gemms,
        "{algo}: {a1} allocations: more than one per GEMM call"
    );
    assert_eq!(
        (live1, live2),
        (0, 0),
        "{algo}: a learning step keeps no memory"
    );
    // The watcher's fine-tuning asks the critic for dQ/da on a batch.
    let sh = learner.shared_mut();
    let (s, a) = (sh.batch.s.clone(), sh.batch.a.clone());
    let (a3, live3, _) = count(|| sh.ac.critic_action_grad(&s, &a).0);
    assert!(
        a3 <= 7 && live3 == 0,
        "critic_action_grad: {a3} allocations"
    );
}

#[test]
fn inference_allocates_nothing_and_updates_only_inside_gemm() {
    let mut rng = seeding::stream(1, "alloc");
    let actor: Mlp<f32> = Mlp::init(MlpSpec::actor(16, 4), OutputInit::Uniform(3e-3), &mut rng);
    let mut inf = ActorInference::new(&actor, 16).expect("actor");
    let gain: Mlp<f64> = Mlp::init(MlpSpec::gain_net(16, 7), OutputInit::FanIn, &mut rng);
    let mut ginf = MlpInference::new(&gain);
    let mut obs = [0.1; 16];
    let mut out = [0.0; 7];
    inf.forward(&obs);
    let (allocs, live, sum) = count(|| {
        let mut sum = 0.0;
        for k in 0..100 {
            obs[k % 16] += 0.01;
            sum += inf.forward(&obs)[0];
            ginf.forward_into(&obs, &mut out);
            sum += out[6];
        }
        sum
    });
    assert!(sum.is_finite());
    assert_eq!(
        (allocs, live),
        (0, 0),
        "single-sample inference allocates nothing"
    );

    for algo in ["qac", "ddpg", "wac", "td3"] {
        learn_allocations(algo);
    }
}
