//! How far apart the two cores are: the round trip of one cache line between two threads
//! (each spins until the other has written it), in ns. On this machine's hypervisor it is
//! ~100 ns when the two virtual CPUs share a last-level cache and ~400 ns when they do not;
//! a two-thread update gains much less in the second case (BENCHMARKS.md, issue 13). Run it
//! beside a thread benchmark to tell the two apart: `cargo bench --bench pingpong [rounds]`.
//! The two threads are pinned to CPUs 0 and 1 (Linux); unpinned, they may share one.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

/// Pin the calling thread to CPU `cpu` (best effort: an error leaves it where it is).
fn pin(cpu: usize) {
    // SAFETY: a zeroed cpu_set_t is valid; the calls get a pointer to it and its size.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
    }
}

fn main() {
    let rounds: u64 = std::env::args()
        .skip(1)
        .find(|a| a != "--bench")
        .map_or(200_000, |s| s.parse().expect("rounds: a number"));
    let line = Arc::new(AtomicU64::new(0));
    let other = {
        let line = Arc::clone(&line);
        std::thread::spawn(move || {
            pin(1);
            for i in 0..rounds {
                // Plain loads, no `pause` (see nn::pool: under a hypervisor pause loops give
                // the virtual CPU away).
                while line.load(Ordering::Acquire) != 2 * i + 1 {}
                line.store(2 * i + 2, Ordering::Release);
            }
        })
    };
    pin(0);
    // Let the other thread start and settle on its core.
    std::thread::sleep(std::time::Duration::from_millis(20));
    let t0 = Instant::now();
    for i in 0..rounds {
        line.store(2 * i + 1, Ordering::Release);
        while line.load(Ordering::Acquire) != 2 * i + 2 {}
    }
    let ns = t0.elapsed().as_secs_f64() * 1e9 / rounds as f64;
    other.join().expect("the other thread");
    println!("round_trip_ns {ns:.0}");
}
