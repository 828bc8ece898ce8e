//! Criterion: the matrix products of a STORM update at the reference sizes (256 envs × 80
//! steps, 64-wide tanh networks), each through `autodiff::thin` (or whatever
//! `gemm_or_general` picks) and through matrixmultiply's `general_mat_mul`, one thread each
//! (`RAYON_NUM_THREADS=1 MATMUL_NUM_THREADS=1` for per-core figures). The two give the same
//! bits; the figures of docs/performance.md's kernel table come from the same shapes.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use ndarray::{linalg::general_mat_mul, Array2};
use rpgc::autodiff::thin;

/// One product: a label, `m × k · k × n`, and whether `a` and `b` are transposed views.
struct Shape {
    label: &'static str,
    m: usize,
    k: usize,
    n: usize,
    ta: bool,
    tb: bool,
}

/// Rollout steps (256 rows), the losses over a whole group (20 480 rows) and their VJPs.
const SHAPES: [Shape; 8] = [
    Shape { label: "rollout_x_w_256x64x64", m: 256, k: 64, n: 64, ta: false, tb: false },
    Shape { label: "rollout_head_256x64x5", m: 256, k: 64, n: 5, ta: false, tb: false },
    Shape { label: "loss_x_w_20480x64x64", m: 20480, k: 64, n: 64, ta: false, tb: false },
    Shape { label: "loss_head_20480x64x5", m: 20480, k: 64, n: 5, ta: false, tb: false },
    Shape { label: "vjp_gz_wt_20480x64x64", m: 20480, k: 64, n: 64, ta: false, tb: true },
    Shape { label: "vjp_g_wht_20480x5x64", m: 20480, k: 5, n: 64, ta: false, tb: true },
    Shape { label: "vjp_xt_gz_64x20480x64", m: 64, k: 20480, n: 64, ta: true, tb: false },
    Shape { label: "vjp_ht_g_64x20480x5", m: 64, k: 20480, n: 5, ta: true, tb: false },
];

fn fill(r: usize, c: usize, seed: u32) -> Array2<f32> {
    Array2::from_shape_fn((r, c), |(i, j)| {
        let x = (i as u32).wrapping_mul(2654435761) ^ (j as u32).wrapping_mul(40503) ^ seed;
        ((x % 2001) as f32 - 1000.0) * 1.37e-3
    })
}

fn products(c: &mut Criterion) {
    for s in &SHAPES {
        let a = if s.ta { fill(s.k, s.m, 1) } else { fill(s.m, s.k, 1) };
        let b = if s.tb { fill(s.n, s.k, 2) } else { fill(s.k, s.n, 2) };
        let av = if s.ta { a.t() } else { a.view() };
        let bv = if s.tb { b.t() } else { b.view() };
        let mut out = Array2::<f32>::zeros((s.m, s.n));
        let mut group = c.benchmark_group(format!("products/{}", s.label));
        group.throughput(Throughput::Elements((2 * s.m * s.k * s.n) as u64));
        group.bench_function("engine", |bench| {
            bench.iter(|| thin::gemm_or_general(av, bv, false, &mut out.view_mut()))
        });
        group.bench_function("matrixmultiply", |bench| {
            bench.iter(|| general_mat_mul(1.0, &av, &bv, 0.0, &mut out))
        });
        group.finish();
    }
}

criterion_group!(benches, products);
criterion_main!(benches);
