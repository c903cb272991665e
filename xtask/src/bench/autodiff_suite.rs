//! Suite `autodiff`: one MLP training step against its GEMM floor, batch-1 inference, heap
//! allocations per steady-state step, and one Adam step over a SAC update's 430 000 parameters with
//! ordinary and with tiny gradients (whose squared moments are subnormal in f32: the
//! `adam_step_430k_tiny_over_normal` ratio is ≈ 1 with subnormals flushed, ≈ 8 without).
//!
//! The network is 39 → 256 → 256 → 256 → 8 with ReLU (the SAC actor's shape), batch 1024, an MSE
//! loss and one Adam step.

use super::{Record, Sampling, median_ms, paired_median_ms, with_threads};
use crate::alloc_counter::allocations;
use anyhow::Result;
use autodiff::kernels::gemm;
use autodiff::nn::mlp::{Mlp, MlpConfig, MlpScratch};
use autodiff::nn::optim::{Adam, AdamConfig};
use autodiff::{ParamStore, Tape, Tensor};
use faer::MatRef;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

const SUITE: &str = "autodiff";
const BATCH: usize = 1024;
const IN: usize = 39;
const HIDDEN: usize = 256;
const DEPTH: usize = 3;
const OUT: usize = 8;

fn config() -> MlpConfig {
    MlpConfig::relu(IN, HIDDEN, DEPTH, OUT)
}

/// A training harness whose `step` is the benchmarked unit.
struct TrainStep {
    mlp: Mlp<f32>,
    adam: Adam<f32>,
    tape: Tape<f32>,
    x: Tensor<f32>,
    y: Tensor<f32>,
}

impl TrainStep {
    fn new() -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mlp = Mlp::new("trunk", config(), &mut rng);
        let adam = Adam::new(mlp.params(), AdamConfig::with_lr(1e-4));
        TrainStep {
            mlp,
            adam,
            tape: Tape::new(),
            x: Tensor::randn(&[BATCH, IN], &mut rng),
            y: Tensor::randn(&[BATCH, OUT], &mut rng),
        }
    }

    fn step(&mut self) -> f32 {
        self.tape.reset();
        let tape = &self.tape;
        let x = tape.constant(&self.x);
        let pred = self.mlp.forward(tape, x);
        let loss = (pred - tape.constant(&self.y)).square().mean();
        loss.backward();
        let l = loss.item();
        tape.write_param_grads(self.mlp.params_mut());
        self.adam
            .step(self.mlp.params_mut())
            .expect("optimiser layout");
        l
    }
}

/// FLOPs of the training step's products: forward, then dW for every layer and dX for all but
/// the first (its input is data).
fn train_step_flop() -> f64 {
    let shapes = config().layer_shapes();
    let fwd: usize = shapes.iter().map(|(o, i)| 2 * BATCH * o * i).sum();
    let dw = fwd;
    let dx: usize = shapes.iter().skip(1).map(|(o, i)| 2 * BATCH * o * i).sum();
    (fwd + dw + dx) as f64
}

/// The same step's matrix products alone, back to back on preallocated buffers, through the same
/// GEMM routine (`autodiff::kernels::gemm`): the floor for any faer-based implementation.
struct GemmFloor {
    acts: Vec<Vec<f32>>,  // x, h1, h2, h3, out
    grads: Vec<Vec<f32>>, // ∂loss/∂ each layer's output
    weights: Vec<Vec<f32>>,
    dweights: Vec<Vec<f32>>,
    shapes: Vec<(usize, usize)>,
}

fn rm(d: &[f32], r: usize, c: usize) -> MatRef<'_, f32> {
    MatRef::from_row_major_slice(d, r, c)
}

impl GemmFloor {
    fn new() -> Self {
        let shapes = config().layer_shapes();
        let mut acts = vec![vec![0.1f32; BATCH * IN]];
        acts.extend(shapes.iter().map(|&(o, _)| vec![0.1f32; BATCH * o]));
        let grads = shapes
            .iter()
            .map(|&(o, _)| vec![0.01f32; BATCH * o])
            .collect();
        let weights = shapes.iter().map(|&(o, i)| vec![0.01f32; o * i]).collect();
        let dweights = shapes.iter().map(|&(o, i)| vec![0.0f32; o * i]).collect();
        GemmFloor {
            acts,
            grads,
            weights,
            dweights,
            shapes,
        }
    }

    fn run(&mut self) {
        let n = self.shapes.len();
        for (j, &(o, i)) in self.shapes.iter().enumerate() {
            let (lo, hi) = self.acts.split_at_mut(j + 1);
            gemm(
                &mut hi[0],
                BATCH,
                o,
                false,
                rm(&lo[j], BATCH, i),
                rm(&self.weights[j], o, i).transpose(),
            );
        }
        for j in (0..n).rev() {
            let (o, i) = self.shapes[j];
            // grads[j] is ∂loss/∂(output of layer j), [BATCH, o].
            let (lo, hi) = self.grads.split_at_mut(j);
            let g = rm(&hi[0], BATCH, o);
            gemm(
                &mut self.dweights[j],
                o,
                i,
                false,
                g.transpose(),
                rm(&self.acts[j], BATCH, i),
            );
            if j > 0 {
                gemm(
                    &mut lo[j - 1],
                    BATCH,
                    i,
                    false,
                    g,
                    rm(&self.weights[j], o, i),
                );
            }
        }
    }
}

pub fn run(threads: &[usize], s: Sampling) -> Result<Vec<Record>> {
    let mut out = Vec::new();
    let flop = train_step_flop();
    for &t in threads {
        let (step_ms, floor_ms, ratio) = with_threads(t, || {
            let mut ts = TrainStep::new();
            let mut floor = GemmFloor::new();
            // Alternate the two, sample by sample, so machine noise hits both alike.
            let paired = Sampling {
                warmup: s.warmup,
                samples: s.samples * 3,
            };
            paired_median_ms(
                paired,
                || {
                    ts.step();
                },
                || floor.run(),
            )
        })?;
        out.push(Record::timing(
            SUITE,
            "mlp_train_step_b1024",
            t,
            step_ms,
            Some(flop),
        ));
        out.push(Record::timing(
            SUITE,
            "gemm_floor_mlp_train_step_b1024",
            t,
            floor_ms,
            Some(flop),
        ));
        out.push(Record::value(
            SUITE,
            "mlp_train_step_over_gemm_floor",
            t,
            ratio,
            "ratio",
        ));

        let fwd_ms = with_threads(t, || {
            let mut rng = ChaCha8Rng::seed_from_u64(1);
            let mlp = Mlp::<f32>::new("trunk", config(), &mut rng);
            let x: Vec<f32> = Tensor::<f32>::randn(&[IN], &mut rng).into_vec();
            let mut y = vec![0f32; OUT];
            let mut scratch = MlpScratch::default();
            median_ms(s, 200, || {
                mlp.predict_into(std::hint::black_box(&x), 1, &mut y, &mut scratch);
                std::hint::black_box(&y);
            })
        })?;
        let fwd_flop = 2.0 * config().macs_per_sample() as f64;
        out.push(Record::timing(
            SUITE,
            "policy_forward_b1",
            t,
            fwd_ms,
            Some(fwd_flop),
        ));

        let allocs = with_threads(t, || {
            let mut ts = TrainStep::new();
            for _ in 0..3 {
                ts.step();
            }
            let steps = 20;
            let before = allocations();
            for _ in 0..steps {
                ts.step();
            }
            (allocations() - before) as f64 / steps as f64
        })?;
        out.push(Record::value(
            SUITE,
            "allocs_per_train_step",
            t,
            allocs,
            "allocs",
        ));

        let (normal_ms, tiny_ms, ratio) = with_threads(t, || {
            let mut normal = AdamStep::new(1e-2);
            let mut tiny = AdamStep::new(1e-20);
            paired_median_ms(s, || normal.step(), || tiny.step())
        })?;
        out.push(Record::timing(SUITE, "adam_step_430k", t, normal_ms, None));
        out.push(Record::timing(
            SUITE,
            "adam_step_430k_tiny_grads",
            t,
            tiny_ms,
            None,
        ));
        out.push(Record::value(
            SUITE,
            "adam_step_430k_tiny_over_normal",
            t,
            ratio,
            "ratio",
        ));
    }
    Ok(out)
}

/// Adam over the parameters of one SAC update (actor 39→256→256→256→8 and two critics
/// 43→256→256→256→1: 430 000 values), with a fixed gradient of magnitude `scale`.
struct AdamStep {
    store: ParamStore<f32>,
    adam: Adam<f32>,
}

impl AdamStep {
    fn new(scale: f32) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let mut store = ParamStore::new();
        for (name, cfg) in [
            ("actor", MlpConfig::relu(IN, HIDDEN, DEPTH, OUT)),
            ("q1", MlpConfig::relu(IN + 4, HIDDEN, DEPTH, 1)),
            ("q2", MlpConfig::relu(IN + 4, HIDDEN, DEPTH, 1)),
        ] {
            let net = Mlp::<f32>::new(name, cfg, &mut rng);
            store.extend_prefixed(name, net.params().clone());
        }
        for p in store.iter_mut() {
            let g = p.grad.data_mut();
            for (i, v) in g.iter_mut().enumerate() {
                *v = scale * ((i % 17) as f32 - 8.0) / 8.0;
            }
        }
        let adam = Adam::new(&store, AdamConfig::with_lr(3e-4));
        AdamStep { store, adam }
    }

    fn step(&mut self) {
        self.adam
            .step(&mut self.store)
            .expect("the layout it was built for");
    }
}
