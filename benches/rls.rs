//! Criterion: one Potter square-root RLS update at n = 4 (the link's hot path,
//! target ≤ 50 ns), beside the conventional RLS update and the run-time-sized
//! Potter on the same data, so the fixed-size choice is backed by a same-run ratio.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use extender_core::rls::{ConventionalRls, DynPotterRls, PotterRls};
use extender_core::testing::Lcg;
use nalgebra::SVector;

fn rows() -> Vec<SVector<f64, 4>> {
    let mut rng = Lcg::new(0x9e37_79b9_7f4a_7c15);
    (0..1024)
        .map(|_| {
            SVector::<f64, 4>::new(
                rng.centered(),
                rng.centered(),
                rng.centered(),
                rng.centered(),
            )
        })
        .collect()
}

fn bench_update(c: &mut Criterion) {
    let data = rows();
    let y: Vec<f64> = data
        .iter()
        .map(|a| a.dot(&SVector::<f64, 4>::new(4.48, 23.2, 35.01, 14.54)))
        .collect();
    let mut g = c.benchmark_group("rls_update_n4");
    // λ < 1 exercises the forgetting scaling too (the slower path).
    let mut potter = PotterRls::<4>::new(0.999, 1e6, 1.0).unwrap();
    let mut k = 0usize;
    g.bench_function("potter_fixed", |b| {
        b.iter(|| {
            k = (k + 1) & 1023;
            black_box(potter.update(black_box(&data[k]), black_box(y[k])))
        })
    });
    let mut conv = ConventionalRls::<4>::new(0.999, 1e6, 1.0).unwrap();
    g.bench_function("conventional_fixed", |b| {
        b.iter(|| {
            k = (k + 1) & 1023;
            black_box(conv.update(black_box(&data[k]), black_box(y[k])))
        })
    });
    let mut dynm = DynPotterRls::new(4, 0.999, 1e6, 1.0).unwrap();
    let flat: Vec<[f64; 4]> = data.iter().map(|a| [a[0], a[1], a[2], a[3]]).collect();
    g.bench_function("potter_dynamic", |b| {
        b.iter(|| {
            k = (k + 1) & 1023;
            black_box(dynm.update(black_box(&flat[k]), black_box(y[k])).unwrap())
        })
    });
    g.finish();
}

criterion_group!(benches, bench_update);
criterion_main!(benches);
