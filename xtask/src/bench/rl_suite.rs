//! Suite `rl`: one full SAC update (critic + actor + temperature + target EMA) of the victim's
//! architecture (obs 39, action 4, 3×256 ReLU networks) at batch 512 and 1024, its dense-layer
//! GFLOP/s, timed in alternation with the same update's matrix products alone (its GEMM floor),
//! heap allocations per steady-state update, and batch-1 acting.

use super::{Record, Sampling, median_ms, paired_median_ms, with_threads};
use crate::alloc_counter::allocations;
use anyhow::{Result, anyhow};
use autodiff::MlpConfig;
use autodiff::kernels::gemm;
use faer::MatRef;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rl_core::{ActMode, Policy, ReplayBatch, ReplayBuffer, SacAgent, SacConfig};

const SUITE: &str = "rl";
const OBS: usize = 39;
const ACT: usize = 4;

/// An agent and a fixed minibatch drawn from a buffer of random transitions.
fn setup(batch_size: usize) -> Result<(SacAgent, ReplayBatch)> {
    setup_with(SacConfig {
        batch_size,
        ..SacConfig::victim()
    })
}

/// The median wall time (ms) of one full update of an agent of `config` (obs 39, action 4) on
/// a fixed minibatch of its batch size: the floor other suites compare their loops with.
pub(super) fn sac_update_ms(config: SacConfig, s: Sampling) -> Result<f64> {
    let (mut agent, b) = setup_with(config)?;
    let (mut step, mut err) = (0u64, None);
    let ms = median_ms(s, 1, || {
        if let Err(e) = agent.update(&b, step) {
            err.get_or_insert(e);
        }
        step += 2;
    });
    match err {
        Some(e) => Err(anyhow!("SAC update: {e}")),
        None => Ok(ms),
    }
}

fn setup_with(config: SacConfig) -> Result<(SacAgent, ReplayBatch)> {
    let batch_size = config.batch_size;
    let agent = SacAgent::new(OBS, ACT, config, 0).map_err(|e| anyhow!("{e}"))?;
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut buf = ReplayBuffer::new(4096, OBS, ACT).map_err(|e| anyhow!("{e}"))?;
    for k in 0..4096 {
        let o = autodiff::Tensor::<f32>::randn(&[OBS], &mut rng);
        let a = autodiff::Tensor::<f32>::uniform(&[ACT], -1.0, 1.0, &mut rng);
        let n = autodiff::Tensor::<f32>::randn(&[OBS], &mut rng);
        buf.add(
            o.data(),
            a.data(),
            (k % 10) as f32 * 0.1,
            n.data(),
            false,
            k % 500 == 499,
        )
        .map_err(|e| anyhow!("{e}"))?;
    }
    let mut batch = ReplayBatch::new(batch_size, OBS, ACT);
    buf.sample_into(&mut rng, &mut batch)
        .map_err(|e| anyhow!("{e}"))?;
    Ok((agent, batch))
}

/// Multiply–accumulates of one (out, in) layer list per sample: all layers, or all but the first.
fn macs(c: &MlpConfig, skip_first: bool) -> usize {
    let s = c.layer_shapes();
    s.iter()
        .skip(usize::from(skip_first))
        .map(|(o, i)| o * i)
        .sum()
}

/// Dense-layer FLOPs of the update graph as run (docs/perf-anchors.md §6 counting): the target's actor
/// and two target-Q forwards; per Q net a forward, dW and dX (no dX into the data layer); the
/// actor forward, two frozen Q forwards with input gradients only (all layers, down to ∂Q/∂a),
/// and the actor's dW and dX (none into the observation layer).
fn update_flop(agent: &SacAgent, batch: usize) -> f64 {
    let (a, q) = (agent.actor().net().config(), agent.critic()[0].config());
    let (af, qf) = (macs(a, false), macs(q, false));
    let target = af + 2 * qf;
    let critic = 2 * (qf + qf + macs(q, true));
    let actor = af + 2 * (qf + qf) + af + macs(a, true);
    2.0 * (target + critic + actor) as f64 * batch as f64
}

/// One network's layers as preallocated buffers for the GEMM-only replay.
struct Net {
    shapes: Vec<(usize, usize)>,
    weights: Vec<Vec<f32>>,
    dweights: Vec<Vec<f32>>,
    /// `acts[j]`: input of layer j, `[batch, in_j]`; `acts[n]`: the output.
    acts: Vec<Vec<f32>>,
    /// `grads[j]`: ∂/∂(output of layer j), `[batch, out_j]`; dx: ∂/∂input, `[batch, in_0]`.
    grads: Vec<Vec<f32>>,
    dx: Vec<f32>,
}

fn rm(d: &[f32], r: usize, c: usize) -> MatRef<'_, f32> {
    MatRef::from_row_major_slice(d, r, c)
}

impl Net {
    fn new(c: &MlpConfig, b: usize) -> Net {
        let shapes = c.layer_shapes();
        let mut acts = vec![vec![0.1f32; b * shapes[0].1]];
        acts.extend(shapes.iter().map(|&(o, _)| vec![0.1f32; b * o]));
        Net {
            weights: shapes.iter().map(|&(o, i)| vec![0.01f32; o * i]).collect(),
            dweights: shapes.iter().map(|&(o, i)| vec![0.0f32; o * i]).collect(),
            grads: shapes.iter().map(|&(o, _)| vec![0.01f32; b * o]).collect(),
            dx: vec![0.0f32; b * shapes[0].1],
            acts,
            shapes,
        }
    }

    /// Y_j = X_j·W_jᵀ for every layer.
    fn forward(&mut self, b: usize) {
        for (j, &(o, i)) in self.shapes.iter().enumerate() {
            let (lo, hi) = self.acts.split_at_mut(j + 1);
            gemm(
                &mut hi[0],
                b,
                o,
                false,
                rm(&lo[j], b, i),
                rm(&self.weights[j], o, i).transpose(),
            );
        }
    }

    /// Backward from the output: dW_j if `dw`, dX_j for every layer (`input_grad`: also into
    /// the input, as ∂Q/∂a needs).
    fn backward(&mut self, b: usize, dw: bool, input_grad: bool) {
        for j in (0..self.shapes.len()).rev() {
            let (o, i) = self.shapes[j];
            let (lo, hi) = self.grads.split_at_mut(j);
            let g = rm(&hi[0], b, o);
            if dw {
                gemm(
                    &mut self.dweights[j],
                    o,
                    i,
                    false,
                    g.transpose(),
                    rm(&self.acts[j], b, i),
                );
            }
            if j > 0 {
                gemm(&mut lo[j - 1], b, i, false, g, rm(&self.weights[j], o, i));
            } else if input_grad {
                gemm(&mut self.dx, b, i, false, g, rm(&self.weights[0], o, i));
            }
        }
    }
}

/// The update's matrix products alone, in the order [`update_flop`] counts them, each through
/// autodiff's GEMM routine (split by rows over the pool's threads when large), run back to back.
struct GemmFloor {
    b: usize,
    actor: Net,
    q: [Net; 2],
    q_target: [Net; 2],
}

impl GemmFloor {
    fn new(agent: &SacAgent, b: usize) -> GemmFloor {
        let (a, q) = (agent.actor().net().config(), agent.critic()[0].config());
        GemmFloor {
            b,
            actor: Net::new(a, b),
            q: [Net::new(q, b), Net::new(q, b)],
            q_target: [Net::new(q, b), Net::new(q, b)],
        }
    }

    fn run(&mut self) {
        let b = self.b;
        // Target: a' ~ π(s'), Q̄1, Q̄2.
        self.actor.forward(b);
        self.q_target.iter_mut().for_each(|n| n.forward(b));
        // Critic: forward, dW and dX (not into the data) per Q network.
        for n in &mut self.q {
            n.forward(b);
            n.backward(b, true, false);
        }
        // Actor: forward, frozen Q forwards with input gradients only, actor dW and dX.
        self.actor.forward(b);
        for n in &mut self.q {
            n.forward(b);
            n.backward(b, false, true);
        }
        self.actor.backward(b, true, false);
    }
}

pub fn run(threads: &[usize], s: Sampling) -> Result<Vec<Record>> {
    let mut out = Vec::new();
    for &t in threads {
        for batch in [512, 1024] {
            let (ms, floor_ms, ratio, flop) =
                with_threads(t, || -> Result<(f64, f64, f64, f64)> {
                    let (mut agent, b) = setup(batch)?;
                    let flop = update_flop(&agent, batch);
                    let mut floor = GemmFloor::new(&agent, batch);
                    let mut step = 0u64;
                    let mut err = None;
                    // Alternate update and floor sample by sample, so machine noise hits both alike.
                    let paired = Sampling {
                        warmup: s.warmup,
                        samples: s.samples * 2,
                    };
                    let (ms, floor_ms, ratio) = paired_median_ms(
                        paired,
                        || {
                            // Even steps: the actor step and the target EMA run every time.
                            if let Err(e) = agent.update(&b, step) {
                                err.get_or_insert(e);
                            }
                            step += 2;
                        },
                        || floor.run(),
                    );
                    match err {
                        Some(e) => Err(anyhow!("SAC update: {e}")),
                        None => Ok((ms, floor_ms, ratio, flop)),
                    }
                })??;
            let name = format!("sac_update_b{batch}");
            out.push(Record::timing(SUITE, &name, t, ms, Some(flop)));
            out.push(Record::timing(
                SUITE,
                &format!("gemm_floor_{name}"),
                t,
                floor_ms,
                Some(flop),
            ));
            out.push(Record::value(
                SUITE,
                &format!("{name}_over_gemm_floor"),
                t,
                ratio,
                "ratio",
            ));
        }
        let allocs = with_threads(t, || -> Result<f64> {
            let (mut agent, b) = setup(1024)?;
            // faer's packing buffers are thread-local: create them on every pool thread first.
            rayon::broadcast(|_| {
                let mut rng = ChaCha8Rng::seed_from_u64(3);
                let mlp = autodiff::Mlp::<f32>::new("m", MlpConfig::relu(64, 64, 1, 64), &mut rng);
                std::hint::black_box(mlp.predict(&autodiff::Tensor::ones(&[64, 64])));
            });
            for step in 0..3 {
                agent.update(&b, step).map_err(|e| anyhow!("{e}"))?;
            }
            let n = 10;
            let before = allocations();
            for step in 3..3 + n {
                agent.update(&b, step).map_err(|e| anyhow!("{e}"))?;
            }
            Ok((allocations() - before) as f64 / n as f64)
        })??;
        out.push(Record::value(
            SUITE,
            "allocs_per_sac_update",
            t,
            allocs,
            "allocs",
        ));
        let act_ms = with_threads(t, || -> Result<f64> {
            let (mut agent, b) = setup(1)?;
            let mut rng = ChaCha8Rng::seed_from_u64(2);
            let mut action = [0f32; ACT];
            Ok(median_ms(s, 200, || {
                agent.act(
                    std::hint::black_box(&b.obs),
                    ActMode::Sample,
                    &mut rng,
                    &mut action,
                );
                std::hint::black_box(&action);
            }))
        })??;
        out.push(Record::timing(SUITE, "sac_act_sample_b1", t, act_ms, None));
    }
    Ok(out)
}
