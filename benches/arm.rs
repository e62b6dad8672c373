//! Criterion: the arm's simulator step (examples/arm3.urdf, one RK4 step of 1 ms: four
//! forward dynamics, each an RNEA, a CRBA and a 3 × 3 Cholesky) and its parts, on the
//! planar path the model takes for arm3 and on the general 3-D path
//! (`ArmModel::set_planar(false)`, the code before the planar path) as the baseline,
//! beside a mass matrix built from n RNEA calls with unit accelerations (the naive way,
//! O(n²) RNEAs), in the same run; the planar/general ratios are printed at the end.
//! Target (issue 25): a step < 2 µs.

use criterion::{black_box, criterion_group, Criterion};
use extender_core::arm::{ArmModel, ArmSim};
use std::path::Path;
use std::time::Instant;

const Q: [f64; 3] = [0.3, -0.6, 0.3];
const DQ: [f64; 3] = [0.2, -0.1, 0.4];
const TAU: [f64; 3] = [1.0, -2.0, 0.3];

/// arm3 on the planar path (`planar` true, as loaded) or the general one.
fn arm_on(planar: bool) -> ArmModel {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/arm3.urdf");
    let mut m = ArmModel::from_urdf(&path).expect("examples/arm3.urdf loads");
    assert_eq!(m.set_planar(planar), planar, "arm3 is planar");
    m
}

fn arm() -> ArmModel {
    arm_on(true)
}

fn bench_arm(c: &mut Criterion) {
    let mut group = c.benchmark_group("arm3");
    let (q, dq, tau) = (Q, DQ, TAU);
    for (name, planar) in [("", true), ("_general_path", false)] {
        let mut sim = ArmSim::new(arm_on(planar), &q).unwrap();
        group.bench_function(format!("sim_step_rk4_1ms{name}"), |b| {
            b.iter(|| sim.step(black_box(&tau), 1e-3).unwrap())
        });
        let mut m = arm_on(planar);
        let mut out3 = [0.0; 3];
        group.bench_function(format!("forward_dynamics{name}"), |b| {
            b.iter(|| {
                m.forward_dynamics(black_box(&q), &dq, &tau, &mut out3)
                    .unwrap()
            })
        });
    }
    let mut m = arm();
    let mut out3 = [0.0; 3];
    let mut out9 = [0.0; 9];
    group.bench_function("mass_matrix_crba", |b| {
        b.iter(|| m.mass_matrix(black_box(&q), &mut out9).unwrap())
    });
    group.bench_function("mass_matrix_by_n_rnea_baseline", |b| {
        // column k of M is rnea(q, 0, e_k) − g(q)
        b.iter(|| {
            let mut g = [0.0; 3];
            m.gravity(black_box(&q), &mut g).unwrap();
            for k in 0..3 {
                let mut e = [0.0; 3];
                e[k] = 1.0;
                m.rnea(&q, &[0.0; 3], &e, &mut out3).unwrap();
                for r in 0..3 {
                    out9[3 * r + k] = out3[r] - g[r];
                }
            }
        })
    });
    group.bench_function("bias_rnea", |b| {
        b.iter(|| m.bias(black_box(&q), &dq, &mut out3).unwrap())
    });
    group.finish();
}

/// Mean ns per call of `f` over 10 000 calls.
fn timed(f: &mut dyn FnMut()) -> f64 {
    let t = Instant::now();
    for _ in 0..10_000 {
        f();
    }
    t.elapsed().as_nanos() as f64 / 10_000.0
}

/// The planar path against the general one: the step and the forward dynamics, in
/// the same run, interleaved in blocks so the machine's load hits both alike.
fn ratios() {
    let mut sims = [true, false].map(|p| ArmSim::new(arm_on(p), &Q).unwrap());
    let mut models = [true, false].map(arm_on);
    let (mut step, mut fd) = ([0.0; 2], [0.0; 2]);
    let mut out = [0.0; 3];
    for _ in 0..30 {
        for k in 0..2 {
            step[k] += timed(&mut || sims[k].step(black_box(&TAU), 1e-3).unwrap());
            let m = &mut models[k];
            fd[k] += timed(&mut || {
                m.forward_dynamics(black_box(&Q), &DQ, &TAU, &mut out)
                    .unwrap()
            });
        }
    }
    let us = |x: f64| x / 30.0 / 1e3;
    println!(
        "arm3 RK4 step: planar {:.3} µs, general {:.3} µs, ratio {:.3}; forward dynamics: planar {:.3} µs, general {:.3} µs, ratio {:.3} (same run, interleaved; absolute times carry the machine's load)",
        us(step[0]), us(step[1]), step[0] / step[1], us(fd[0]), us(fd[1]), fd[0] / fd[1]
    );
}

criterion_group!(benches, bench_arm);

fn main() {
    benches();
    ratios();
    Criterion::default().configure_from_args().final_summary();
}
