//! Criterion: one full iteration of the 1 kHz loop (`extender-rt run --plant sim`):
//! read the simulated sensors, the link estimator (Eqs. 4-8), the Fs/Ef filters, an
//! order-12 controller, the safety layer, and the simulator's step (link + human +
//! spring, RK4 with 4 substeps). Beside it, in the same run, its parts (controller
//! step alone, simulator step alone, pipeline without the plant), and at the end the
//! real-time factor against the 1 ms period (target ≥ 1000×, goal 5000×).

use criterion::{black_box, criterion_group, BenchmarkId, Criterion};
use extender_core::estimator::{DeadZone, EstimatorConfig};
use extender_core::format::{Matrix, StateSpaceMatrices};
use extender_core::io::{PlantIo, SensorFrame};
use extender_core::plant::LinkParams;
use extender_core::runtime::{LinkEstimator, Pipeline, PipelineConfig};
use extender_core::sim::{ExtenderSimConfig, SimIo, Simulator};
use extender_core::testing::{spring_sine, stable_scale, Lcg, CONTROLLER_SEED};
use extender_core::Controller;
use std::time::Instant;

/// An order-n controller with dense, stable A (spectral radius < 0.9) and a small
/// output gain, so the closed loop stays well-behaved for as long as the bench runs
/// (a diverging loop would trip the safety layer and skip the controller).
fn controller(n: usize) -> Controller {
    let mut rng = Lcg::new(CONTROLLER_SEED);
    let ss = StateSpaceMatrices {
        a: rng.matrix(n, n, stable_scale(n)),
        b: rng.matrix(n, 1, 1.0),
        c: rng.matrix(1, n, 1e-3),
        d: Matrix {
            rows: 1,
            cols: 1,
            data: vec![0.01],
        },
    };
    Controller::new(&ss, 1e-3, &[(Some(-10.0), Some(10.0))])
}

fn plant() -> ExtenderSimConfig {
    ExtenderSimConfig {
        substeps: 4,
        ..spring_sine(20.0, 0.2)
    }
}

fn pipeline() -> Pipeline<LinkEstimator> {
    let est = LinkEstimator::new(
        &EstimatorConfig::default(),
        &LinkParams::table1(),
        DeadZone::Continuous,
    )
    .unwrap();
    Pipeline::new(PipelineConfig::default(), controller(12), est).unwrap()
}

/// One loop iteration exactly as `run_loop` does it (without the clock and the log).
#[inline]
fn iteration(io: &mut SimIo, p: &mut Pipeline<LinkEstimator>) -> f64 {
    let f = io.read().unwrap();
    let s = p.step(f, 0);
    io.write(s.u, 0).unwrap();
    s.u
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("runtime");
    // Long runs drift the sine's phase but stay bounded; re-create the state per
    // batch anyway so every measurement sees the same kind of sample.
    g.bench_function(
        BenchmarkId::new("loop_iteration", "order12_substeps4"),
        |b| {
            let mut io = SimIo::new(Simulator::new(plant()).unwrap());
            let mut p = pipeline();
            b.iter(|| black_box(iteration(&mut io, &mut p)))
        },
    );
    g.bench_function("controller_step_order12", |b| {
        let mut k = controller(12);
        b.iter(|| black_box(k.step(black_box(&[0.1])).unwrap()[0]))
    });
    g.bench_function("simulator_step_substeps4", |b| {
        let mut sim = Simulator::new(plant()).unwrap();
        b.iter(|| {
            sim.step(black_box(0.01));
            black_box(sim.frame().q)
        })
    });
    g.bench_function("pipeline_step_no_plant", |b| {
        let mut p = pipeline();
        let mut k = 0u64;
        b.iter(|| {
            k += 1;
            let f = SensorFrame {
                seq: k,
                t_ns: 0,
                q: 1e-3 * ((k % 1000) as f64 * 6e-3).sin(),
                f_h: 5.0,
            };
            black_box(p.step(Some(f), 0).u)
        })
    });
    g.finish();
}

/// CPU time of the calling thread, ns: unlike wall time it does not count the time
/// other processes hold the CPU (the development VM is shared).
fn thread_cpu_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: valid timespec; CLOCK_THREAD_CPUTIME_ID exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Same-run ratios: a simulated 60 s (60 000 iterations), timed in wall and thread
/// CPU time, against the 1 ms period and against the controller step alone.
fn ratios() {
    let n = 60_000u64;
    let mut io = SimIo::new(Simulator::new(plant()).unwrap());
    let mut p = pipeline();
    let (t0, c0) = (Instant::now(), thread_cpu_ns());
    let mut acc = 0.0;
    for _ in 0..n {
        acc += iteration(&mut io, &mut p);
    }
    let loop_wall = t0.elapsed().as_nanos() as f64 / n as f64;
    let loop_cpu = (thread_cpu_ns() - c0) as f64 / n as f64;
    let mut k = controller(12);
    let (t0, c0) = (Instant::now(), thread_cpu_ns());
    for i in 0..n {
        acc += k.step(&[black_box(i as f64 * 1e-6)]).unwrap()[0];
    }
    let ctrl_wall = t0.elapsed().as_nanos() as f64 / n as f64;
    let ctrl_cpu = (thread_cpu_ns() - c0) as f64 / n as f64;
    black_box(acc);
    println!(
        "runtime ratios (60 000 iterations): loop iteration {loop_wall:.0} ns wall = {:.0}x real time, \
         {loop_cpu:.0} ns CPU = {:.0}x real time (target >= 1000x, goal 5000x); controller step \
         alone {ctrl_wall:.1} ns wall, {ctrl_cpu:.1} ns CPU (loop / controller = {:.1}x); latched fault: {:?}",
        1e6 / loop_wall,
        1e6 / loop_cpu,
        loop_cpu / ctrl_cpu,
        p.safety().latched()
    );
}

criterion_group!(benches, bench);

fn main() {
    benches();
    Criterion::default().configure_from_args().final_summary();
    ratios();
}
