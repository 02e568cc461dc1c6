//! The worker pool that splits one training update across cores (`--threads N`).
//!
//! A [`Pool`] is `threads - 1` persistent std threads plus the caller. [`Pool::run`] runs one
//! job `f(i)` for every part `i` in `0..threads` (part 0 on the caller) and returns when all
//! parts are done. Workers wait for the next job by spinning for [`SPIN_FOR`] (an update is six
//! jobs of tens to hundreds of microseconds each, see below; too short for a sleep and wake-up
//! between them), then yielding until [`YIELD_FOR`] has passed, then sleeping on a condition
//! variable, so an idle pool costs nothing. The waits are measured in time, not in iterations:
//! what one `pause` or one `sched_yield` costs differs tenfold between machines, and a worker
//! whose budget ran out between two jobs of one update sleeps through the next ones (see
//! [`Pool::stats`]). The spin reads the job counter without the `pause` instruction: under a
//! hypervisor, pause loops make the virtual CPU give up its core (pause-loop exiting), which
//! here made the worker miss nearly every job. Each part is claimed once per job; after its own
//! part the caller claims and runs every part no worker has started, so on an oversubscribed
//! machine (a worker not scheduled) a job costs what it costs on one thread instead of waiting
//! for the worker.
//!
//! The network kernels (`nn::kernels`) split their work so that every output element is
//! computed by the same instructions in the same order whatever the split: the GEMMs of the
//! forward pass and of the input gradient by batch columns, the weight gradients by output rows
//! (each still sums over the whole batch in order), the element-wise loops by ranges. Those
//! entry points give the same bits for every thread count.
//!
//! A training update (`rl::ac`) does not hand off every kernel: it runs six coarse jobs, each
//! part taking a whole chain of kernels on its own batch columns or parameter rows: the TD
//! target (both target networks forward and y, by columns); the critic's forward pass, dL/dQ,
//! column-wise backward pass and the weight gradients of those columns into the part's own
//! buffer (by columns); the sum of the parts' gradients and Adam (by each layer's output rows);
//! the same two for the actor step (with the critic forward and dL/da and the behaviour-cloning
//! term in the column job); the soft updates (by the rows of the Adam job). A part thus reads
//! almost only what its own core wrote: summing the weight gradients by output rows instead
//! made each core read every column of the activations, half of them written by the other
//! core, and under a hypervisor that places the two virtual CPUs far apart that traffic cost
//! what the second thread saved (BENCHMARKS.md, 2026-12-24). The price: the weight gradients
//! are summed as per-part sums added in part order, so **the update's bits depend on the
//! thread count** (one thread gives the bits of the per-kernel update; every count gives the
//! same bits run to run).
//!
//! The process has one pool ([`global`]), sized by [`set_threads`] before training starts (the
//! default is one thread: the library alone never starts threads); [`with_threads`] gives one
//! thread's jobs a pool of their own size (the tests, which run side by side). A job that comes
//! while another caller holds the pool runs on the caller alone, in part order, so concurrent
//! users are safe and get the numbers of their thread count.

use std::cell::UnsafeCell;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::atomic::{AtomicBool, AtomicPtr, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, OnceLock, TryLockError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How long a waiting thread spins before it starts yielding.
pub const SPIN_FOR: Duration = Duration::from_micros(100);
/// How long a waiting worker waits (spinning, then yielding) before it sleeps: longer than a
/// whole update on one thread plus an environment step, so a worker stays awake between the
/// jobs of a training run and sleeps only in its pauses (evaluations, checkpoints).
pub const YIELD_FOR: Duration = Duration::from_millis(3);

/// How a waiting thread waits, by the time it has waited so far.
#[derive(Debug)]
struct Waiting {
    since: Instant,
    polls: u32,
}

#[derive(Debug, PartialEq, Eq)]
enum Wait {
    Spin,
    Yield,
    Sleep,
}

impl Waiting {
    fn new() -> Self {
        Waiting {
            since: Instant::now(),
            polls: 0,
        }
    }

    /// What to do before the next poll (the clock is read every 64 polls).
    fn next(&mut self) -> Wait {
        self.polls = self.polls.wrapping_add(1);
        if !self.polls.is_multiple_of(64) {
            return Wait::Spin;
        }
        let waited = self.since.elapsed();
        if waited < SPIN_FOR {
            Wait::Spin
        } else if waited < YIELD_FOR {
            std::thread::yield_now();
            Wait::Yield
        } else {
            Wait::Sleep
        }
    }
}

/// One job: `f(part)` for every part. The pointer is valid while the job runs (see `run`).
type Job = *const (dyn Fn(usize) + Sync);

struct Inner {
    /// Incremented once per job; workers run the job whose number they have not run yet.
    generation: AtomicU64,
    /// The current job (written by the caller before `generation` moves, read by workers after
    /// they claimed a part of it).
    job: UnsafeCell<Option<Job>>,
    /// Per part, the last generation whose part was claimed (by its worker or by the caller).
    claims: Vec<AtomicU64>,
    /// Parts of the current job finished (part 0 not counted).
    finished: AtomicUsize,
    /// A worker's part panicked.
    panicked: AtomicBool,
    /// Workers asleep (or about to be) on `wake`.
    sleepers: AtomicUsize,
    /// Jobs run on more than one thread, and their worker parts the caller ran itself.
    jobs: AtomicU64,
    stolen: AtomicU64,
    lock: Mutex<()>,
    wake: Condvar,
    stop: AtomicBool,
}

impl Inner {
    /// Claim part `p` of job `g`; true if this caller now owns it.
    fn claim(&self, p: usize, g: u64) -> bool {
        let c = self.claims[p].load(Ordering::Acquire);
        c < g
            && self.claims[p]
                .compare_exchange(c, g, Ordering::AcqRel, Ordering::Acquire)
                .is_ok()
    }
}

// SAFETY: `job` is written only by the thread that holds `Pool::busy`, while no part of the
// previous job is unfinished; a worker reads it only after claiming a part of the current job,
// which cannot finish before that part does. Everything else is atomics, a mutex and a condvar.
unsafe impl Sync for Inner {}
unsafe impl Send for Inner {}

/// What [`Pool::stats`] counts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PoolStats {
    pub jobs: u64,
    pub parts_run_by_caller: u64,
}

impl PoolStats {
    /// The share of the worker parts (`threads - 1` per job) the caller ran itself: 0 with one
    /// thread or no job.
    pub fn share_run_by_caller(&self, threads: usize) -> f64 {
        let parts = self.jobs as f64 * threads.saturating_sub(1) as f64;
        self.parts_run_by_caller as f64 / parts.max(1.0)
    }
}

/// A pool of `threads` parts: the caller plus `threads - 1` workers.
pub struct Pool {
    threads: usize,
    inner: Arc<Inner>,
    busy: Mutex<()>,
    workers: Vec<JoinHandle<()>>,
}

impl std::fmt::Debug for Pool {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Pool({} threads)", self.threads)
    }
}

impl Pool {
    /// A pool of `threads` parts (at least 1; 1 starts no thread).
    pub fn new(threads: usize) -> Pool {
        let threads = threads.max(1);
        let inner = Arc::new(Inner {
            generation: AtomicU64::new(0),
            job: UnsafeCell::new(None),
            claims: (0..threads).map(|_| AtomicU64::new(0)).collect(),
            finished: AtomicUsize::new(0),
            panicked: AtomicBool::new(false),
            sleepers: AtomicUsize::new(0),
            jobs: AtomicU64::new(0),
            stolen: AtomicU64::new(0),
            lock: Mutex::new(()),
            wake: Condvar::new(),
            stop: AtomicBool::new(false),
        });
        let workers = (1..threads)
            .map(|part| {
                let inner = Arc::clone(&inner);
                std::thread::Builder::new()
                    .name(format!("wac-pool-{part}"))
                    .spawn(move || worker(&inner, part))
                    .expect("cannot start a worker thread")
            })
            .collect();
        Pool {
            threads,
            inner,
            busy: Mutex::new(()),
            workers,
        }
    }

    /// Number of parts a job is split into.
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// Jobs run so far with more than one part, and how many of their worker parts the caller
    /// ran itself because no worker had started them (a worker not scheduled, or asleep). A
    /// share of stolen parts near 1 means the extra threads did not help.
    pub fn stats(&self) -> PoolStats {
        PoolStats {
            jobs: self.inner.jobs.load(Ordering::Relaxed),
            parts_run_by_caller: self.inner.stolen.load(Ordering::Relaxed),
        }
    }

    /// Run `f(part)` for every part in `0..threads()` and return when all are done; part 0 runs
    /// on the caller. If another thread is using the pool, every part runs here, in order. A
    /// panic in any part is raised here after all parts have finished.
    pub fn run(&self, f: &(dyn Fn(usize) + Sync)) {
        if self.threads == 1 {
            f(0);
            return;
        }
        let _guard = match self.busy.try_lock() {
            Ok(g) => g,
            Err(TryLockError::Poisoned(p)) => p.into_inner(),
            Err(TryLockError::WouldBlock) => {
                (0..self.threads).for_each(f);
                return;
            }
        };
        let inner = &*self.inner;
        // SAFETY: the lifetime is erased only for the duration of this call: `run` returns only
        // when every part has finished (also when `f` panics here, below), and a worker reads
        // the pointer only after claiming a part of this job.
        let job: Job = unsafe { std::mem::transmute::<&(dyn Fn(usize) + Sync), Job>(f) };
        // SAFETY: no part of the previous job is unfinished, so no worker reads `job` now.
        unsafe { *inner.job.get() = Some(job) };
        inner.finished.store(0, Ordering::Relaxed);
        let g = inner.generation.fetch_add(1, Ordering::SeqCst) + 1;
        if inner.sleepers.load(Ordering::SeqCst) > 0 {
            let _l = inner.lock.lock().unwrap_or_else(|p| p.into_inner());
            inner.wake.notify_all();
        }
        let mut mine = catch_unwind(AssertUnwindSafe(|| f(0)));
        // Parts no worker has claimed yet (a busy machine: the worker is not running) are done
        // here: the result is the same whoever runs a part.
        inner.jobs.fetch_add(1, Ordering::Relaxed);
        for p in 1..self.threads {
            if inner.claim(p, g) {
                inner.stolen.fetch_add(1, Ordering::Relaxed);
                let r = catch_unwind(AssertUnwindSafe(|| f(p)));
                if mine.is_ok() {
                    mine = r;
                }
                inner.finished.fetch_add(1, Ordering::Release);
            }
        }
        let want = self.threads - 1;
        let mut waiting = Waiting::new();
        while inner.finished.load(Ordering::Acquire) < want {
            // A worker is running its part: spin, then yield (never sleep: it will finish).
            if waiting.next() == Wait::Sleep {
                std::thread::yield_now();
            }
        }
        if let Err(e) = mine {
            std::panic::resume_unwind(e);
        }
        if inner.panicked.swap(false, Ordering::Relaxed) {
            panic!("a worker of the thread pool panicked");
        }
    }

    /// Split `0..n` into `threads()` contiguous ranges (the first ones one longer when `n` does
    /// not divide) and run `f(range)` on each in parallel; runs `f(0..n)` alone when `n` is below
    /// `min_per_part` per part.
    pub fn split(
        &self,
        n: usize,
        min_per_part: usize,
        f: &(dyn Fn(std::ops::Range<usize>) + Sync),
    ) {
        let parts = self.threads.min(n / min_per_part.max(1)).max(1);
        if parts == 1 {
            f(0..n);
            return;
        }
        self.run(&|part| {
            if part < parts {
                f(part_range(n, parts, part));
            }
        });
    }
}

/// The `part`-th of `parts` contiguous ranges covering `0..n`.
pub fn part_range(n: usize, parts: usize, part: usize) -> std::ops::Range<usize> {
    let (q, r) = (n / parts, n % parts);
    let start = part * q + part.min(r);
    start..start + q + usize::from(part < r)
}

impl Drop for Pool {
    fn drop(&mut self) {
        self.inner.stop.store(true, Ordering::SeqCst);
        self.inner.generation.fetch_add(1, Ordering::SeqCst);
        {
            let _l = self.inner.lock.lock().unwrap_or_else(|p| p.into_inner());
            self.inner.wake.notify_all();
        }
        for w in self.workers.drain(..) {
            let _ = w.join();
        }
    }
}

fn worker(inner: &Inner, part: usize) {
    let mut seen = 0u64;
    loop {
        // Wait for a new job: spin, then yield, then sleep.
        let mut waiting = Waiting::new();
        loop {
            let g = inner.generation.load(Ordering::Acquire);
            if g != seen {
                seen = g;
                break;
            }
            if waiting.next() == Wait::Sleep {
                let l = inner.lock.lock().unwrap_or_else(|p| p.into_inner());
                inner.sleepers.fetch_add(1, Ordering::SeqCst);
                let l = if inner.generation.load(Ordering::SeqCst) == seen {
                    inner.wake.wait(l).unwrap_or_else(|p| p.into_inner())
                } else {
                    l
                };
                inner.sleepers.fetch_sub(1, Ordering::SeqCst);
                drop(l);
                waiting = Waiting::new();
            }
        }
        if inner.stop.load(Ordering::SeqCst) {
            return;
        }
        if !inner.claim(part, seen) {
            continue; // the caller ran this part already (or a newer job is out)
        }
        // SAFETY: the job of generation `seen` was published before the generation moved, and
        // it stays valid until this claimed part reports finished.
        if let Some(job) = unsafe { *inner.job.get() } {
            // SAFETY: see `Pool::run`: the closure outlives every claimed part.
            let f = unsafe { &*job };
            if catch_unwind(AssertUnwindSafe(|| f(part))).is_err() {
                inner.panicked.store(true, Ordering::Relaxed);
            }
        }
        inner.finished.fetch_add(1, Ordering::Release);
    }
}

static GLOBAL: AtomicPtr<Pool> = AtomicPtr::new(std::ptr::null_mut());

thread_local! {
    /// This thread's pool while [`with_threads`] runs, else `None`.
    static LOCAL: std::cell::Cell<Option<&'static Pool>> = const { std::cell::Cell::new(None) };
}

/// The pool of `threads` threads: made once, then kept (asleep when unused) for the process.
fn pool_of(threads: usize) -> &'static Pool {
    static MADE: Mutex<Vec<&'static Pool>> = Mutex::new(Vec::new());
    let threads = threads.max(1);
    if threads == 1 {
        return serial();
    }
    let mut made = MADE.lock().unwrap_or_else(|p| p.into_inner());
    match made.iter().find(|p| p.threads() == threads) {
        Some(p) => p,
        None => {
            let p: &'static Pool = Box::leak(Box::new(Pool::new(threads)));
            made.push(p);
            p
        }
    }
}

/// Size the process's pool (`--threads`) and return its number of threads. Call it before
/// training starts; a later call with another count switches to a pool of that size (made
/// once; pools live as long as the process, asleep when unused).
pub fn set_threads(threads: usize) -> usize {
    let pool = pool_of(threads);
    GLOBAL.store(std::ptr::from_ref(pool).cast_mut(), Ordering::Release);
    pool.threads()
}

/// `f()` with the jobs this thread starts on a pool of `threads` threads instead of the
/// process's, so that concurrent users (the tests) each get the count they ask for: the
/// update's bits depend on it.
pub fn with_threads<R>(threads: usize, f: impl FnOnce() -> R) -> R {
    struct Restore(Option<&'static Pool>);
    impl Drop for Restore {
        fn drop(&mut self) {
            LOCAL.with(|l| l.set(self.0));
        }
    }
    let _restore = Restore(LOCAL.with(|l| l.replace(Some(pool_of(threads)))));
    f()
}

/// The pool of this thread's jobs: the process's (one thread unless [`set_threads`] said
/// otherwise), or [`with_threads`]'s while it runs.
pub fn global() -> &'static Pool {
    if let Some(p) = LOCAL.with(|l| l.get()) {
        return p;
    }
    let p = GLOBAL.load(Ordering::Acquire);
    if p.is_null() {
        serial()
    } else {
        // SAFETY: only leaked (never freed) pools are stored.
        unsafe { &*p }
    }
}

/// The one-thread pool.
fn serial() -> &'static Pool {
    static SERIAL: OnceLock<Pool> = OnceLock::new();
    SERIAL.get_or_init(|| Pool::new(1))
}

/// The machine's available parallelism (1 if unknown): the default of `--threads`.
pub fn available() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// A raw pointer that may cross to the pool's threads; each part makes its own disjoint slice.
#[derive(Debug)]
pub(crate) struct SendPtr<T>(pub *mut T);
impl<T> Clone for SendPtr<T> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<T> Copy for SendPtr<T> {}
// SAFETY: used only to hand disjoint sub-slices of one `&mut` slice to the parts of one job.
unsafe impl<T: Send> Send for SendPtr<T> {}
unsafe impl<T: Send> Sync for SendPtr<T> {}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicU32;

    #[test]
    fn every_part_runs_once_per_job() {
        for threads in [1, 2, 3] {
            let pool = Pool::new(threads);
            let counts: Vec<AtomicU32> = (0..threads).map(|_| AtomicU32::new(0)).collect();
            for _ in 0..500 {
                pool.run(&|p| {
                    counts[p].fetch_add(1, Ordering::Relaxed);
                });
            }
            assert!(counts.iter().all(|c| c.load(Ordering::Relaxed) == 500));
        }
    }

    #[test]
    fn split_covers_the_range_once() {
        let pool = Pool::new(2);
        for n in [0, 1, 7, 64, 257] {
            let hits: Vec<AtomicU32> = (0..n).map(|_| AtomicU32::new(0)).collect();
            pool.split(n, 4, &|r| {
                for i in r {
                    hits[i].fetch_add(1, Ordering::Relaxed);
                }
            });
            assert!(
                hits.iter().all(|h| h.load(Ordering::Relaxed) == 1),
                "n = {n}"
            );
        }
        assert_eq!(part_range(10, 3, 0), 0..4);
        assert_eq!(part_range(10, 3, 1), 4..7);
        assert_eq!(part_range(10, 3, 2), 7..10);
    }

    #[test]
    fn waiting_spins_then_yields_then_sleeps_by_the_clock() {
        let mut w = Waiting::new();
        let first: Vec<Wait> = (0..64).map(|_| w.next()).collect();
        assert!(
            first.iter().all(|x| *x == Wait::Spin),
            "the first polls spin"
        );
        std::thread::sleep(SPIN_FOR);
        let mid: Vec<Wait> = (0..64).map(|_| w.next()).collect();
        assert_eq!(mid.iter().filter(|x| **x == Wait::Yield).count(), 1);
        std::thread::sleep(YIELD_FOR);
        let late: Vec<Wait> = (0..64).map(|_| w.next()).collect();
        assert_eq!(late.iter().filter(|x| **x == Wait::Sleep).count(), 1);
    }

    #[test]
    fn stats_count_jobs_and_the_parts_the_caller_ran() {
        let pool = Pool::new(2);
        for _ in 0..100 {
            pool.run(&|_| {});
        }
        let s = pool.stats();
        assert_eq!(s.jobs, 100);
        assert!(s.parts_run_by_caller <= 100);
        assert!((0.0..=1.0).contains(&s.share_run_by_caller(2)));
        assert_eq!(
            Pool::new(1).stats(),
            PoolStats::default(),
            "one thread: no jobs split"
        );
    }

    #[test]
    fn a_sleeping_pool_wakes_up() {
        let pool = Pool::new(2);
        let n = AtomicU32::new(0);
        pool.run(&|_| {
            n.fetch_add(1, Ordering::Relaxed);
        });
        std::thread::sleep(std::time::Duration::from_millis(50));
        pool.run(&|_| {
            n.fetch_add(1, Ordering::Relaxed);
        });
        assert_eq!(n.load(Ordering::Relaxed), 4);
    }

    #[test]
    fn a_panicking_part_is_raised_on_the_caller() {
        let pool = Pool::new(2);
        let r = catch_unwind(AssertUnwindSafe(|| {
            pool.run(&|p| assert!(p != 1, "part 1 fails"));
        }));
        assert!(r.is_err());
        // The pool still works afterwards.
        let n = AtomicU32::new(0);
        pool.run(&|_| {
            n.fetch_add(1, Ordering::Relaxed);
        });
        assert_eq!(n.load(Ordering::Relaxed), 2);
    }
}
