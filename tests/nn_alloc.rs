//! Allocation counts, with a counting global allocator (this test binary only).
//!
//! * Single-sample inference allocates nothing.
//! * A steady-state update allocates nothing in `wac`'s own code. The GEMM engine,
//!   matrixmultiply, allocates and frees one packing buffer inside every call; that is the only
//!   allocation left, so an update makes at most one allocation per GEMM call (36 in the DDPG
//!   update), the same number every time, and keeps none of them.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use wac::nn::{
    ActorInference, AdamConfig, Critic, CriticSpec, Float, Mlp, MlpInference, MlpSpec, OutputInit,
};
use wac::rl::ac::{ActorCritic, BcTerm, Minibatch};
use wac::seeding;

struct Counting;

thread_local! {
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
    static LIVE: Cell<isize> = const { Cell::new(0) };
}

// SAFETY: forwards to the system allocator; the counters are plain thread-local cells.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.with(|c| c.set(c.get() + 1));
        LIVE.with(|c| c.set(c.get() + layout.size() as isize));
        // SAFETY: same contract as ours.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        LIVE.with(|c| c.set(c.get() - layout.size() as isize));
        // SAFETY: same contract as ours.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// (allocations, bytes still live) made by `f` on this thread.
fn count<R>(f: impl FnOnce() -> R) -> (usize, isize, R) {
    let (a0, l0) = (ALLOCS.with(Cell::get), LIVE.with(Cell::get));
    let r = f();
    (ALLOCS.with(Cell::get) - a0, LIVE.with(Cell::get) - l0, r)
}

/// GEMM calls in one DDPG update: target (4 actor + 4 critic), critic step (4 forward + 6
/// backward), actor step (4 + 4 forward, 3 critic backward to da, 7 actor backward).
const GEMMS_PER_UPDATE: usize = 36;

fn learner<T: Float>(n: usize) -> (ActorCritic<T>, Minibatch<T>) {
    let mut rng = seeding::stream(9, "alloc");
    let a = Mlp::init(MlpSpec::actor(16, 4), OutputInit::Uniform(3e-3), &mut rng);
    let c = Critic::init(
        CriticSpec::method(16, 4),
        OutputInit::Uniform(3e-3),
        &mut rng,
    )
    .expect("valid");
    let ac = ActorCritic::new(
        a,
        c,
        true,
        AdamConfig::with_lr(2e-4),
        AdamConfig::with_lr(1e-3),
        n,
    );
    let mut b = Minibatch::new(16, 4, n);
    for (i, v) in
        b.s.iter_mut()
            .chain(b.s2.iter_mut())
            .chain(b.a.iter_mut())
            .enumerate()
    {
        *v = T::of_f64((i as f64 * 0.37).sin());
    }
    b.lambda.fill(T::of_f64(0.5));
    (ac, b)
}

fn update_allocations<T: Float>() {
    let (mut ac, batch) = learner::<T>(64);
    let bc = Some(BcTerm { weight: 0.1 });
    for _ in 0..3 {
        ac.update(&batch, 0.99, 0.001, bc);
    }
    let (a1, live1, _) = count(|| ac.update(&batch, 0.99, 0.001, bc));
    let (a2, live2, _) = count(|| ac.update(&batch, 0.99, 0.001, bc));
    eprintln!(
        "{}: {a1} allocations per update (matrixmultiply packing buffers)",
        T::NAME
    );
    assert_eq!(a1, a2, "steady state: the same allocations every update");
    assert!(
        a1 <= GEMMS_PER_UPDATE,
        "{a1} allocations: more than one per GEMM call"
    );
    assert_eq!((live1, live2), (0, 0), "an update keeps no memory");
    let (a3, live3, _) = count(|| ac.critic_action_grad(&batch.s, &batch.a).0);
    assert!(
        a3 <= 7 && live3 == 0,
        "critic_action_grad: {a3} allocations"
    );
}

#[test]
fn inference_allocates_nothing_and_updates_only_inside_gemm() {
    let mut rng = seeding::stream(1, "alloc");
    let actor: Mlp<f32> = Mlp::init(MlpSpec::actor(16, 4), OutputInit::Uniform(3e-3), &mut rng);
    let mut inf = ActorInference::new(&actor).expect("actor");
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

    update_allocations::<f32>();
    update_allocations::<f64>();
}
