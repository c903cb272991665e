//! A global allocator that counts allocations while [`REGION`] is set, for the allocation-free
//! tests (each test binary installs it with `#[global_allocator]`).

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

/// Allocations (and reallocations) counted so far.
pub static ALLOCS: AtomicU64 = AtomicU64::new(0);
/// Allocations are counted, on every thread, while this is set.
pub static REGION: AtomicBool = AtomicBool::new(false);

/// Forwards to [`System`], counting while [`REGION`] is set.
pub struct Counting;

fn count() {
    if REGION.load(Ordering::Relaxed) {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
    }
}

// SAFETY: forwards every call unchanged to `System`; the counter neither allocates nor panics.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        count();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        count();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc_zeroed(l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        count();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(p, l, n) }
    }
}

/// Runs `f` inside a two-thread rayon pool whose workers have all started.
///
/// A rayon worker allocates as it starts. Work that touches rayon outside a pool (even
/// `rayon::current_num_threads`) spawns the global pool lazily, and on a loaded machine its
/// workers may start only once [`REGION`] is set: allocations that belong to no step.
#[allow(dead_code)] // not every test binary that counts runs in a pool
pub fn in_started_pool<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .expect("a two-thread rayon pool");
    pool.broadcast(|_| ());
    pool.install(f)
}
