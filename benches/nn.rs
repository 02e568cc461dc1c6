//! Criterion benchmarks of the networks: one whole DDPG update (TD target through the targets,
//! critic step, actor step through the updated critic, soft updates) with the method.md shapes
//! (actor 16-64-64-64-4 tanh; critic s->64, a->64, joint 64, out 1, tanh) at batch 64 and 256,
//! in f32 and f64; and single-sample actor inference. Targets on one core: >= 3,000 updates/s
//! at batch 64, >= 1,000 at batch 256, an actor forward under 3 us.
//!
//! Run: `cargo bench --bench nn -- --warm-up-time 1 --measurement-time 3`.
//!
//! The machine is shared with other builds, so on Linux the times are the benchmark thread's
//! CPU time (`CLOCK_THREAD_CPUTIME_ID`), which time-sharing with other processes does not
//! inflate; set `WAC_BENCH_WALL=1` for wall-clock time instead.

use criterion::measurement::{Measurement, ValueFormatter, WallTime};
use criterion::{BenchmarkId, Criterion, Throughput};
use rand::RngExt;
use std::hint::black_box;
use std::time::Duration;
use wac::nn::{ActorInference, AdamConfig, Critic, CriticSpec, Float, Mlp, MlpSpec, OutputInit};
use wac::rl::ac::{ActorCritic, Minibatch};
use wac::seeding;

/// CPU time of the calling thread.
struct ThreadCpuTime;

static WALL: WallTime = WallTime;

fn thread_cpu_now() -> Duration {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid timespec to write into.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    assert_eq!(rc, 0, "clock_gettime(CLOCK_THREAD_CPUTIME_ID) failed");
    Duration::new(ts.tv_sec as u64, ts.tv_nsec as u32)
}

impl Measurement for ThreadCpuTime {
    type Intermediate = Duration;
    type Value = Duration;
    fn start(&self) -> Duration {
        thread_cpu_now()
    }
    fn end(&self, i: Duration) -> Duration {
        thread_cpu_now().saturating_sub(i)
    }
    fn add(&self, a: &Duration, b: &Duration) -> Duration {
        *a + *b
    }
    fn zero(&self) -> Duration {
        Duration::ZERO
    }
    fn to_f64(&self, v: &Duration) -> f64 {
        v.as_nanos() as f64
    }
    fn formatter(&self) -> &dyn ValueFormatter {
        WALL.formatter()
    }
}

fn learner<T: Float>(n: usize) -> (ActorCritic<T>, Minibatch<T>) {
    let mut rng = seeding::stream(1, "bench");
    let actor = Mlp::init(MlpSpec::actor(16, 4), OutputInit::Uniform(3e-3), &mut rng);
    let critic = Critic::init(
        CriticSpec::method(16, 4),
        OutputInit::Uniform(3e-3),
        &mut rng,
    )
    .expect("valid");
    let ac = ActorCritic::new(
        actor,
        critic,
        true,
        AdamConfig::with_lr(2e-4),
        AdamConfig::with_lr(1e-3),
        n,
    );
    let mut b = Minibatch::new(16, 4, n);
    let mut u = |scale: f64| T::of_f64(scale * (2.0 * rng.random::<f64>() - 1.0));
    for v in b.s.iter_mut().chain(b.s2.iter_mut()) {
        *v = u(2.0);
    }
    for v in b.a.iter_mut() {
        *v = u(1.0);
    }
    for v in b.r.iter_mut() {
        *v = u(0.1);
    }
    for (i, v) in b.terminated.iter_mut().enumerate() {
        *v = T::of_f64(if i % 50 == 0 { 1.0 } else { 0.0 });
    }
    (ac, b)
}

fn bench_update<T: Float, M: Measurement + 'static>(c: &mut Criterion<M>) {
    let mut g = c.benchmark_group(format!("ddpg_update_{}", T::NAME));
    for n in [64usize, 256] {
        let (mut ac, batch) = learner::<T>(n);
        g.throughput(Throughput::Elements(1));
        g.bench_with_input(BenchmarkId::from_parameter(n), &n, |bch, _| {
            bch.iter(|| black_box(ac.update(black_box(&batch), 0.99, 0.001, None)))
        });
    }
    g.finish();
}

fn bench_inference<T: Float, M: Measurement + 'static>(c: &mut Criterion<M>) {
    let mut rng = seeding::stream(2, "bench");
    let actor: Mlp<T> = Mlp::init(MlpSpec::actor(16, 4), OutputInit::Uniform(3e-3), &mut rng);
    let mut inf = ActorInference::new(&actor).expect("16 -> 4");
    let obs: [f64; 16] = std::array::from_fn(|i| (i as f64 * 0.37).sin());
    c.bench_function(&format!("actor_forward_{}", T::NAME), |b| {
        b.iter(|| black_box(inf.forward(black_box(&obs))))
    });
}

fn run<M: Measurement + 'static>(mut c: Criterion<M>) {
    bench_update::<f32, M>(&mut c);
    bench_update::<f64, M>(&mut c);
    bench_inference::<f32, M>(&mut c);
    bench_inference::<f64, M>(&mut c);
    c.final_summary();
}

fn main() {
    if std::env::var_os("WAC_BENCH_WALL").is_some() {
        run(Criterion::default().configure_from_args());
    } else {
        run(Criterion::default()
            .with_measurement(ThreadCpuTime)
            .configure_from_args());
    }
}
