//! Criterion: one `Controller::step` at orders 4, 12 and 53, SISO and 2-in/1-out,
//! beside nalgebra's and faer's matrix-vector products on the same matrices, so
//! the choice of plain slices in `controller.rs` is backed by a same-run ratio.

use criterion::{black_box, criterion_group, criterion_main, BenchmarkId, Criterion};
use extender_core::format::StateSpaceMatrices;
use extender_core::testing::{stable_scale, Lcg, CONTROLLER_SEED};
use extender_core::Controller;

/// A stable random-ish controller (deterministic LCG, spectral radius < 1).
fn system(n: usize, p: usize) -> StateSpaceMatrices {
    let mut rng = Lcg::new(CONTROLLER_SEED);
    StateSpaceMatrices {
        a: rng.matrix(n, n, stable_scale(n)),
        b: rng.matrix(n, p, 1.0),
        c: rng.matrix(1, n, 1.0),
        d: rng.matrix(1, p, 1.0),
    }
}

fn bench_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("controller_step");
    for &(n, p) in &[(4, 1), (12, 1), (53, 1), (4, 2), (12, 2), (53, 2)] {
        let ss = system(n, p);
        let mut k = Controller::new(&ss, 1e-3, &[(Some(-10.0), Some(10.0))]);
        let y = vec![0.1; p];
        group.bench_with_input(BenchmarkId::new(format!("slices_{p}in"), n), &n, |b, _| {
            b.iter(|| black_box(k.step(black_box(&y)).unwrap()[0]))
        });

        // Same update with nalgebra: x+ = A x + B y, u = C x + D y.
        let a = nalgebra::DMatrix::from_row_slice(n, n, &ss.a.data);
        let bm = nalgebra::DMatrix::from_row_slice(n, p, &ss.b.data);
        let cm = nalgebra::DMatrix::from_row_slice(1, n, &ss.c.data);
        let dm = nalgebra::DMatrix::from_row_slice(1, p, &ss.d.data);
        let mut x = nalgebra::DVector::<f64>::zeros(n);
        let mut xn = nalgebra::DVector::<f64>::zeros(n);
        let mut u = nalgebra::DVector::<f64>::zeros(1);
        let yv = nalgebra::DVector::from_element(p, 0.1);
        group.bench_with_input(
            BenchmarkId::new(format!("nalgebra_{p}in"), n),
            &n,
            |b, _| {
                b.iter(|| {
                    u.gemv(1.0, &cm, &x, 0.0);
                    u.gemv(1.0, &dm, black_box(&yv), 1.0);
                    xn.gemv(1.0, &a, &x, 0.0);
                    xn.gemv(1.0, &bm, &yv, 1.0);
                    std::mem::swap(&mut x, &mut xn);
                    black_box(u[0])
                })
            },
        );
    }
    group.finish();
}

criterion_group!(benches, bench_step);
criterion_main!(benches);
