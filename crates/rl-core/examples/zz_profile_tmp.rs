use rand::SeedableRng;
use rl_core::*;
use std::time::Instant;
fn main() {
    if std::env::var("INSTALL").is_ok() {
        let t: usize = std::env::var("THREADS").unwrap().parse().unwrap();
        rayon::ThreadPoolBuilder::new().num_threads(t).build().unwrap().install(main2);
    } else { main2() }
}
fn main2() {
    let b: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse().unwrap())
        .unwrap_or(1024);
    let n: usize = std::env::args()
        .nth(2)
        .map(|s| s.parse().unwrap())
        .unwrap_or(100);
    let config = SacConfig {
        batch_size: b,
        ..SacConfig::victim()
    };
    let mut agent = SacAgent::new(39, 4, config, 0).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let mut buf = ReplayBuffer::new(4096, 39, 4).unwrap();
    for _ in 0..4096 {
        let o = autodiff::Tensor::<f32>::randn(&[39], &mut rng);
        let a = autodiff::Tensor::<f32>::uniform(&[4], -1.0, 1.0, &mut rng);
        buf.add(o.data(), a.data(), 0.1, o.data(), false, false)
            .unwrap();
    }
    let mut batch = ReplayBatch::new(b, 39, 4);
    buf.sample_into(&mut rng, &mut batch).unwrap();
    for s in 0..5 {
        agent.update(&batch, 2 * s).unwrap();
    }
    let mut times = [0f64; 4];
    let mut all = vec![];
    for s in 0..n {
        let t0 = Instant::now();
        agent.update_critic(&batch).unwrap();
        let t1 = Instant::now();
        agent.update_actor_and_temp(&batch).unwrap();
        let t2 = Instant::now();
        agent.soft_update_targets();
        let t3 = Instant::now();
        times[0] += (t1 - t0).as_secs_f64();
        times[1] += (t2 - t1).as_secs_f64();
        times[2] += (t3 - t2).as_secs_f64();
        all.push((t3 - t0).as_secs_f64() * 1e3);
        let _ = s;
    }
    {
        let b2 = b;
        let mut eps = vec![0f32; b2 * 4];
        fill_standard_normal(&mut rng, &mut eps);
        let mut out = vec![0f32; b2 * 8];
        let mut scratch = autodiff::MlpScratch::default();
        let mut act = vec![0f32; b2 * 4];
        let t = Instant::now();
        for _ in 0..n {
            agent
                .actor()
                .predict_into(&batch.next_obs, b2, &mut out, &mut scratch);
        }
        let t_pred = t.elapsed().as_secs_f64() * 1e3 / n as f64;
        let t = Instant::now();
        let mut lp = 0f32;
        let mut lps = vec![0f32; b2];
        for _ in 0..n {
            tanh_normal_sample(&out, &eps, [-5.0, 2.0], &mut act, &mut lps);
            lp += lps[0];
        }
        let t_samp = t.elapsed().as_secs_f64() * 1e3 / n as f64;
        let maxabs = out.iter().fold(0f32, |m, v| m.max(v.abs()));
        let t = Instant::now();
        let mut z = 0f32;
        for _ in 0..n {
            for v in act.iter_mut() {
                *v = v.tanh();
                z += *v;
            }
        }
        let t_tanh = t.elapsed().as_secs_f64() * 1e3 / n as f64;
        let t = Instant::now();
        for _ in 0..n {
            for (v, &o) in act.iter_mut().zip(&out) {
                *v = (-(2.0 * o).abs()).exp().ln_1p();
                z += *v;
            }
        }
        let t_sp = t.elapsed().as_secs_f64() * 1e3 / n as f64;
        unsafe {
            std::arch::x86_64::_mm256_zeroupper();
        }
        let t = Instant::now();
        for _ in 0..n {
            for (v, &o) in act.iter_mut().zip(&out) {
                *v = (-(2.0 * o).abs()).exp().ln_1p();
                z += *v;
            }
        }
        let t_sp2 = t.elapsed().as_secs_f64() * 1e3 / n as f64;
        println!("after vzeroupper: softplus pass {t_sp2:.3} ms");
        println!("max |out| {maxabs}, tanh pass {t_tanh:.3} ms, softplus pass {t_sp:.3} ms {z}");
        let t = Instant::now();
        for _ in 0..n {
            fill_standard_normal(&mut rng, &mut eps);
        }
        let t_eps = t.elapsed().as_secs_f64() * 1e3 / n as f64;
        let sa = vec![0.1f32; b2 * 43];
        let mut q = vec![0f32; b2];
        let t = Instant::now();
        for _ in 0..n {
            agent.critic()[0].predict_into(&sa, b2, &mut q, &mut scratch);
        }
        let t_q = t.elapsed().as_secs_f64() * 1e3 / n as f64;
        println!(
            "actor predict {t_pred:.3} ms, sample loop {t_samp:.3} ms, eps {t_eps:.3} ms, q predict {t_q:.3} ms ({lp})"
        );
    }
    all.sort_by(|a, b| a.total_cmp(b));
    println!(
        "threads {} b {b}: critic {:.2} ms actor {:.2} ms target {:.2} ms; median total {:.2} ms",
        rayon::current_num_threads(),
        times[0] * 1e3 / n as f64,
        times[1] * 1e3 / n as f64,
        times[2] * 1e3 / n as f64,
        all[n / 2]
    );
}
#[allow(dead_code)]
fn pieces() {}
