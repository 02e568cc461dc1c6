//! Criterion benchmarks of the networks: one learning step of the DDPG and WAC learners as
//! training runs it (`Learner::learn`: sample a minibatch from replay, TD target through the
//! targets, critic step, actor step through the updated critic, WAC's behaviour-cloning term,
//! soft updates) with the built-in shapes (actor 16-64-64-64-4 tanh; critic s->64, a->64,
//! joint 64, out 1, tanh) in the training float type at batch 64 and 256; and single-sample
//! actor inference in f32 and f64. Targets on one core: >= 3,000 updates/s at batch 64,
//! >= 1,000 at batch 256, an actor forward under 3 us.
//!
//! Run: `cargo bench --bench nn -- --warm-up-time 1 --measurement-time 3`.
//!
//! The machine is shared with other builds, so on Linux the times are the benchmark thread's
//! CPU time (`CLOCK_THREAD_CPUTIME_ID`), which time-sharing with other processes does not
//! inflate; set `WAC_BENCH_WALL=1` for wall-clock time instead.

use criterion::measurement::{Measurement, ValueFormatter, WallTime};
use criterion::{BenchmarkId, Criterion, Throughput};
use std::hint::black_box;
use std::time::Duration;
use wac::nn::{ActorInference, Float, Mlp, MlpSpec, OutputInit};
use wac::seeding;

#[path = "../tests/common/learning.rs"]
mod learning;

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

fn bench_learn<M: Measurement + 'static>(c: &mut Criterion<M>) {
    for algo in ["ddpg", "wac"] {
        let mut g = c.benchmark_group(format!("learn_{algo}_{}", wac::nn::Real::NAME));
        for n in [64usize, 256] {
            let (mut learner, replay, mut rng) = learning::learner(algo, n);
            g.throughput(Throughput::Elements(1));
            g.bench_with_input(BenchmarkId::from_parameter(n), &n, |bch, _| {
                // WAC: the stored blend weights (0.5) give its behaviour-cloning term work.
                bch.iter(|| black_box(learner.learn(black_box(&replay), 0, &mut rng)))
            });
        }
        g.finish();
    }
}

fn bench_inference<T: Float, M: Measurement + 'static>(c: &mut Criterion<M>) {
    let mut rng = seeding::stream(2, "bench");
    let actor: Mlp<T> = Mlp::init(MlpSpec::actor(16, 4), OutputInit::Uniform(3e-3), &mut rng);
    let mut inf = ActorInference::new(&actor, 16).expect("16 -> 4");
    let obs: [f64; 16] = std::array::from_fn(|i| (i as f64 * 0.37).sin());
    c.bench_function(&format!("actor_forward_{}", T::NAME), |b| {
        b.iter(|| black_box(inf.forward(black_box(&obs))))
    });
}

fn run<M: Measurement + 'static>(mut c: Criterion<M>) {
    bench_learn(&mut c);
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
