//! Steady-state training steps: no heap allocation after warm-up, bit-identical results for the
//! same seed, and the same numbers on one thread as on two.

use autodiff::{Adam, AdamConfig, Mlp, MlpConfig, Tape, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::alloc::{GlobalAlloc, Layout, System};

static ALLOCS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// Counts every allocation, on any thread, while `REGION` is set.
struct Counting;
static REGION: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if REGION.load(std::sync::atomic::Ordering::Relaxed) {
            ALLOCS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        }
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        if REGION.load(std::sync::atomic::Ordering::Relaxed) {
            ALLOCS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        }
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

struct Trainer {
    mlp: Mlp<f32>,
    adam: Adam<f32>,
    tape: Tape<f32>,
    x: Tensor<f32>,
    y: Tensor<f32>,
}

impl Trainer {
    fn new(seed: u64, batch: usize) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mlp = Mlp::new("trunk", MlpConfig::relu(39, 256, 3, 8), &mut rng);
        let adam = Adam::new(mlp.params(), AdamConfig::with_lr(1e-3));
        Trainer {
            mlp,
            adam,
            tape: Tape::new(),
            x: Tensor::randn(&[batch, 39], &mut rng),
            y: Tensor::randn(&[batch, 8], &mut rng),
        }
    }

    fn step(&mut self) -> f32 {
        self.tape.reset();
        let t = &self.tape;
        let pred = self.mlp.forward(t, t.constant(&self.x));
        let loss = (pred - t.constant(&self.y)).square().mean();
        loss.backward();
        let l = loss.item();
        t.write_param_grads(self.mlp.params_mut());
        self.adam.step(self.mlp.params_mut()).unwrap();
        l
    }

    fn snapshot(&self) -> Vec<f32> {
        self.mlp
            .params()
            .iter()
            .flat_map(|p| p.value.data().to_vec())
            .collect()
    }
}

/// The tests of this file run one at a time, so the allocation count sees only its own test.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Runs `f` in a pool of `threads` whose workers have all started (a worker allocates as it
/// starts; on a loaded machine that may otherwise fall inside the counted region).
fn in_pool<R: Send>(threads: usize, f: impl FnOnce() -> R + Send) -> R {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.broadcast(|_| ());
    pool.install(f)
}

#[test]
fn training_steps_allocate_nothing_after_warmup() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    for threads in [1, 2] {
        let n = in_pool(threads, || {
            let mut tr = Trainer::new(0, 1024);
            for _ in 0..3 {
                tr.step();
            }
            let before = ALLOCS.load(std::sync::atomic::Ordering::Relaxed);
            REGION.store(true, std::sync::atomic::Ordering::Relaxed);
            for _ in 0..5 {
                tr.step();
            }
            REGION.store(false, std::sync::atomic::Ordering::Relaxed);
            ALLOCS.load(std::sync::atomic::Ordering::Relaxed) - before
        });
        assert_eq!(
            n, 0,
            "{threads} thread(s): {n} allocations in 5 steady-state steps"
        );
    }
}

#[test]
fn same_seed_same_numbers_on_one_and_two_threads() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let run = |threads: usize, seed: u64| {
        in_pool(threads, || {
            let mut tr = Trainer::new(seed, 512);
            let losses: Vec<f32> = (0..5).map(|_| tr.step()).collect();
            (losses, tr.snapshot())
        })
    };
    let a = run(1, 7);
    let b = run(1, 7);
    assert_eq!(a, b, "same seed, same thread count");
    let c = run(2, 7);
    assert_eq!(a, c, "one thread and two threads");
    let d = run(1, 8);
    assert_ne!(a.0, d.0, "another seed gives other numbers");
}

#[test]
fn reset_tape_replays_identically() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut tr = Trainer::new(3, 64);
    let mut tape = Tape::<f32>::new();
    let mut outs = Vec::new();
    for _ in 0..3 {
        tape.reset();
        let y = tr.mlp.forward(&tape, tape.constant(&tr.x)).value();
        outs.push(y);
    }
    assert_eq!(outs[0], outs[1]);
    assert_eq!(outs[1], outs[2]);
    let _ = tr.step();
}
