//! Allocation counts, with a counting global allocator (this test binary only).
//!
//! * Single-sample inference allocates nothing.
//! * A steady-state learning step of each learner (`Learner::learn`, what training runs:
//!   minibatch sampling, TD target, critic and actor steps, WAC's behaviour-cloning term, soft
//!   updates, TD3's smoothing noise and second critic) allocates nothing at all: the GEMMs are
//!   `nn::gemm`'s, which need no heap (until 2026-12-24 matrixmultiply allocated one packing
//!   buffer in each of the 36 GEMM calls of a step, 50 for TD3).

use wac::nn::{ActorInference, Mlp, MlpInference, MlpSpec, OutputInit};
use wac::seeding;

#[path = "common/learning.rs"]
mod learning;

#[path = "common/counting.rs"]
mod counting;
use counting::count;

fn learn_allocations(algo: &str) {
    let (mut learner, replay, mut rng) = learning::learner(algo, 64);
    for k in 0..3 {
        learner.learn(&replay, k, &mut rng);
    }
    let (a1, live1, _) = count(|| learner.learn(&replay, 3, &mut rng));
    let (a2, live2, _) = count(|| learner.learn(&replay, 4, &mut rng));
    assert_eq!(
        (a1, a2),
        (0, 0),
        "{algo}: allocations in two learning steps"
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
    assert_eq!(
        (a3, live3),
        (0, 0),
        "{algo}: critic_action_grad allocations"
    );
}

#[test]
fn inference_and_learning_steps_allocate_nothing() {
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
