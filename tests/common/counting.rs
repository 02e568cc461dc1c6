//! A counting global allocator for the allocation tests (`tests/nn_alloc.rs`,
//! `tests/fly_alloc.rs`, `tests/fly_px4_alloc.rs`; each includes this file with `#[path]`, so
//! each test binary has it as its global allocator).
//!
//! Every call is forwarded unchanged to the system allocator. Per thread, it counts the
//! allocations (`alloc`, `alloc_zeroed`, `realloc`: each one allocation) and the bytes still
//! live, in const-initialised thread-locals without destructors (`try_with`, so a thread that
//! is being torn down is simply not counted). [`count`] measures a closure on the calling
//! thread only: other threads (a log writer, a DDS thread) are not counted.
#![allow(dead_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

thread_local! {
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
    static LIVE: Cell<i64> = const { Cell::new(0) };
}

/// Count one allocation of `grown` more live bytes (negative: fewer) on this thread.
fn note(allocations: u64, grown: i64) {
    let _ = ALLOCS.try_with(|c| c.set(c.get() + allocations));
    let _ = LIVE.try_with(|c| c.set(c.get() + grown));
}

/// The counting allocator.
pub struct Counting;

// SAFETY: every call is forwarded unchanged to the system allocator; the counters touch only
// const-initialised thread-locals without destructors.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note(1, layout.size() as i64);
        // SAFETY: same contract as ours.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note(1, layout.size() as i64);
        // SAFETY: same contract as ours.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note(1, new_size as i64 - layout.size() as i64);
        // SAFETY: same contract as ours.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        note(0, -(layout.size() as i64));
        // SAFETY: same contract as ours.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// What `f` allocated on this thread: (allocations, bytes still live afterwards, its result).
pub fn count<R>(f: impl FnOnce() -> R) -> (u64, i64, R) {
    let (a0, l0) = (ALLOCS.with(Cell::get), LIVE.with(Cell::get));
    let r = f();
    (ALLOCS.with(Cell::get) - a0, LIVE.with(Cell::get) - l0, r)
}

/// `f`'s result and the allocations it made on this thread.
pub fn allocations<R>(f: impl FnOnce() -> R) -> (R, u64) {
    let (n, _, r) = count(f);
    (r, n)
}

/// The counter sees an allocation when there is one, and its bytes until they are freed (in
/// every test binary that includes this file, so a zero elsewhere in it means something).
#[test]
fn the_counter_sees_allocations_and_frees() {
    let (n, live, v) = count(|| std::hint::black_box(Vec::<u8>::with_capacity(8)));
    assert_eq!((n, live), (1, 8));
    let (n, live, ()) = count(|| drop(v));
    assert_eq!((n, live), (0, -8));
    let (v, n) = allocations(|| std::hint::black_box(vec![0u8; 16]));
    assert_eq!((n, v.len()), (1, 16));
}
