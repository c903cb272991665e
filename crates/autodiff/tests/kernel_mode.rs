//! The portable kernel mode (`BATTLE_KERNELS=portable`): the same products as the native mode
//! to rounding, bit-identical from run to run and over thread counts, and — on a CPU with
//! AVX-512 — the AVX2 kernels rather than the AVX-512 ones (the mode is process-wide, so this
//! file holds one test).

use autodiff::kernels::{KernelMode, gemm, gemv_rows, set_kernel_mode, simd_level};
use faer::MatRef;
use rand::{RngExt, SeedableRng};

fn random(n: usize, rng: &mut rand_chacha::ChaCha8Rng) -> Vec<f32> {
    (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect()
}

/// C = A·B for row-major A (m×k), B (k×n), and y = W·x, in the current mode.
fn products(m: usize, n: usize, k: usize, seed: u64) -> (Vec<f32>, Vec<f32>) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let (a, b) = (random(m * k, &mut rng), random(k * n, &mut rng));
    let mut c = vec![0.0f32; m * n];
    gemm(
        &mut c,
        m,
        n,
        false,
        MatRef::from_row_major_slice(&a, m, k),
        MatRef::from_row_major_slice(&b, k, n),
    );
    let x = random(k, &mut rng);
    let mut y = vec![0.0f32; n];
    gemv_rows(&b_t(&b, k, n), &x, &mut y);
    (c, y)
}

/// The transpose of a row-major k×n matrix (row-major n×k).
fn b_t(b: &[f32], k: usize, n: usize) -> Vec<f32> {
    (0..n)
        .flat_map(|j| (0..k).map(move |i| (i, j)))
        .map(|(i, j)| b[i * n + j])
        .collect()
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn portable_products_match_native_ones_to_rounding_and_repeat_bit_for_bit() {
    let shapes = [
        (1, 256, 256),
        (7, 5, 3),
        (64, 256, 43),
        (512, 256, 256),
        (256, 4, 1024),
        (33, 300, 129),
    ];
    set_kernel_mode(KernelMode::Native);
    let native_level = simd_level();
    let native: Vec<_> = shapes
        .iter()
        .map(|&(m, n, k)| products(m, n, k, 1))
        .collect();
    set_kernel_mode(KernelMode::Portable);
    let avx2 =
        std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma");
    assert_eq!(simd_level(), if avx2 { "avx2" } else { "generic" });
    let mut differs = false;
    for (&(m, n, k), (c_native, y_native)) in shapes.iter().zip(&native) {
        let (c, y) = products(m, n, k, 1);
        for (got, want) in c.iter().zip(c_native).chain(y.iter().zip(y_native)) {
            let tol = 1e-5 * (k as f32).sqrt() * want.abs().max(1.0);
            assert!((got - want).abs() <= tol, "{m}×{n}×{k}: {got} vs {want}");
        }
        differs |= bits(&c) != bits(c_native) || bits(&y) != bits(y_native);
        // The same product again, and on two threads: the same bits.
        let again = products(m, n, k, 1);
        assert!(bits(&again.0) == bits(&c) && bits(&again.1) == bits(&y));
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        let two = pool.install(|| products(m, n, k, 1));
        assert!(bits(&two.0) == bits(&c), "{m}×{n}×{k} on two threads");
    }
    if native_level == "avx512" {
        // Where the CPU has AVX-512 the native mode uses it, so the portable one must differ
        // somewhere: the AVX2 kernels sum in another order.
        assert!(differs, "portable mode ran the native kernels");
    } else {
        // On an AVX2-only CPU both modes are the same kernels.
        assert!(
            !differs,
            "portable mode differs from native on a CPU without AVX-512"
        );
    }
}
