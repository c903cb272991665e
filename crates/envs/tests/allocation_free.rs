//! Checks that `reset` and `step` of every registered task, bare and wrapped, never touch the heap
//! once the caller's buffers exist: a counting global allocator sees no allocation in the loop.
//!
//! Exception: the rapier-backed Meta-World tasks. rapier 0.36's pipeline allocates a few
//! short-lived scratch buffers in every physics step (its modified-bodies list after any body
//! mutation, a broad-phase update list, the island solver's cursors: about 4 per step), which no
//! public API avoids; our code adds none. Those tasks get a budget of
//! [`RAPIER_ALLOCATIONS_PER_PHYSICS_STEP`] per physics step instead of zero. The locomotion
//! tasks simulate a rapier multibody, whose dynamics allocate more nalgebra temporaries (the
//! generalised force vectors and the energy guard's copies of them, every physics step): they
//! get [`MULTIBODY_ALLOCATIONS_PER_PHYSICS_STEP`].

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use envs::metaworld::world::FRAME_SKIP;
use envs::{
    Env, EnvOptions, Info, NormalizeConfig, NormalizeObservation, RescaleAction, Robot, Task, make,
    task_names,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The system allocator, counting allocations per thread (tests run on parallel threads).
struct CountingAllocator;

thread_local! {
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

fn count() {
    // `try_with`: the counter may already be gone while a thread shuts down.
    let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
}

// SAFETY: forwards every call unchanged to `System`; the counter neither allocates nor panics.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

fn allocations() -> u64 {
    ALLOCATIONS.with(Cell::get)
}

/// Allocation budget per rapier physics step of the Meta-World tasks (measured: 3.8).
const RAPIER_ALLOCATIONS_PER_PHYSICS_STEP: u64 = 5;

/// Allocation budget per rapier physics step of the locomotion tasks (measured: 20.3 for
/// half-cheetah, resets included).
const MULTIBODY_ALLOCATIONS_PER_PHYSICS_STEP: u64 = 24;

/// Steps of the allocation check.
const STEPS: u64 = 5_000;

/// Allowed allocations of `STEPS` steps of task `name`.
fn budget(name: &str) -> u64 {
    if Task::from_name(name).is_some() {
        STEPS * FRAME_SKIP as u64 * RAPIER_ALLOCATIONS_PER_PHYSICS_STEP
    } else if let Some(robot) = Robot::from_name(name) {
        STEPS * robot.model().frame_skip as u64 * MULTIBODY_ALLOCATIONS_PER_PHYSICS_STEP
    } else {
        0
    }
}

/// Allocations made by 5 000 random steps with auto-reset, after one warm-up step.
fn allocations_while_stepping(env: &mut dyn Env) -> u64 {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut obs = vec![0.0; env.observation_dim()];
    let mut action = vec![0.0; env.action_dim()];
    let mut info = Info::new();
    let space = env.action_space().clone();
    env.reset(Some(0), &mut obs, &mut info).unwrap();
    // The first step may grow `info` to its working size.
    env.step(&action, &mut obs, &mut info).unwrap();
    let before = allocations();
    for _ in 0..STEPS {
        space.sample(&mut rng, &mut action).unwrap();
        let step = env.step(&action, &mut obs, &mut info).unwrap();
        if step.done() {
            env.reset(None, &mut obs, &mut info).unwrap();
        }
    }
    allocations() - before
}

#[test]
fn counter_sees_allocations() {
    let before = allocations();
    let v: Vec<u8> = Vec::with_capacity(std::hint::black_box(16));
    drop(std::hint::black_box(v));
    assert!(
        allocations() > before,
        "the counting allocator is not installed"
    );
}

#[test]
fn registered_tasks_step_without_allocating() {
    for name in task_names() {
        let mut env = make(name, &EnvOptions::default()).unwrap();
        let n = allocations_while_stepping(env.as_mut());
        println!("{name}: {n} allocations");
        assert!(n <= budget(name), "{name}: {n} allocations");
    }
}

#[test]
fn wrapped_tasks_step_without_allocating() {
    for name in task_names() {
        let env = make(name, &EnvOptions::default()).unwrap();
        let env = RescaleAction::new(env).unwrap();
        let mut env = NormalizeObservation::new(env, NormalizeConfig::default()).unwrap();
        let n = allocations_while_stepping(&mut env);
        assert!(n <= budget(name), "{name}: {n} allocations");
    }
}
