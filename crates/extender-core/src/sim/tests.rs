use super::simulator::Gravity;
use super::*;
use crate::io::PlantIo;

fn linear(env: Environment, profile: HumanProfile) -> ExtenderSimConfig {
    ExtenderSimConfig {
        env,
        profile,
        substeps: 8,
        ..Default::default()
    }
    .linear()
}

/// Energy balance with u = 0, u_n = 0: E(t) + ∫ dissipation = E(0) (trapezoid
/// rule on 0.1 ms samples). Tolerance, relative to E(0): 1e-5 for the smooth
/// spring (quadrature error ~(ω dt)²/12 ≈ 2e-6); 1e-4 for the unilateral
/// models, whose force and dissipation jump at each engage/release, where both
/// the trapezoid rule and RK4 drop to first order (O(dt) per switch).
#[test]
fn passive_energy_balance() {
    for env in [
        Environment::Spring {
            k: 4000.0,
            c: 20.0,
            x0: 0.0,
        },
        Environment::Wire {
            k: 8000.0,
            c: 30.0,
            x0: 0.01,
        },
        Environment::Contact {
            k: 12500.0,
            c: 0.0,
            x0: -0.01,
        },
    ] {
        let mut cfg = linear(env, HumanProfile::Zero);
        // Fine samples: the unilateral models switch, and the trapezoid rule
        // over a switch is only first-order accurate.
        cfg.dt = 1e-4;
        cfg.substeps = 2;
        let mut sim = Simulator::new(cfg).unwrap();
        // Initial kinetic energy: a push from the previous sample.
        sim.x[1] = 0.3;
        sim.x[0] = 0.002;
        let e0 = sim.energy();
        let mut dissipated = 0.0;
        let mut p_prev = sim.dissipation();
        for _ in 0..30_000 {
            sim.step(0.0);
            let p = sim.dissipation();
            assert!(p >= -1e-9, "dissipation {p} < 0 for {env:?}");
            dissipated += 0.5 * (p + p_prev) * 1e-4;
            p_prev = p;
        }
        let balance = sim.energy() + dissipated;
        let tol = if matches!(env, Environment::Spring { .. }) {
            1e-5
        } else {
            1e-4
        };
        assert!(
            (balance - e0).abs() < tol * e0,
            "{env:?}: E0 {e0} vs {balance}"
        );
        assert!(sim.energy() < 0.2 * e0, "energy decays");
    }
}

/// The gravity series against `sin` (1e-15 relative to Mg, |δ| < 0.05 rad).
#[test]
fn gravity_series_matches_sin() {
    for &q0 in &[-2.0, -0.3, 0.0, 0.7, 3.0] {
        let g = Gravity::around(35.01, q0);
        for i in -100..=100 {
            let q = q0 + 0.06 * i as f64 / 100.0;
            let err = (g.torque(q) - 35.01 * f64::sin(q)).abs();
            assert!(err < 1e-15 * 35.01 * 4.0, "q0 {q0} q {q}: {err:e}");
        }
    }
}

/// Gravity stores Mg (1 − cos q): a swing with the human and a spring keeps
/// E + ∫ dissipation constant (same quadrature as the passive test, 1e-5).
#[test]
fn energy_balance_with_gravity() {
    let mut cfg = linear(
        Environment::Spring {
            k: 500.0,
            c: 0.0,
            x0: 0.0,
        },
        HumanProfile::Zero,
    );
    cfg.link.mg = 35.01;
    cfg.dt = 1e-4;
    cfg.substeps = 2;
    cfg.q0 = 0.8;
    let mut sim = Simulator::new(cfg).unwrap();
    let e0 = sim.energy();
    let (mut dissipated, mut p_prev) = (0.0, sim.dissipation());
    for _ in 0..30_000 {
        sim.step(0.0);
        let p = sim.dissipation();
        dissipated += 0.5 * (p + p_prev) * 1e-4;
        p_prev = p;
    }
    let balance = sim.energy() + dissipated;
    assert!((balance - e0).abs() < 1e-5 * e0, "E0 {e0} vs {balance}");
    assert!(sim.state()[0].abs() < 0.8, "it swung down");
}

/// Static equilibrium under a constant intention: the washout removes the
/// human spring at DC, so u_n = k_e x in a spring (closed form, 1e-6 N).
#[test]
fn static_equilibrium_in_a_spring() {
    let cfg = linear(
        Environment::Spring {
            k: 5000.0,
            c: 0.0,
            x0: 0.0,
        },
        HumanProfile::Step { amp: 20.0, t0: 0.0 },
    );
    let mut sim = Simulator::new(cfg).unwrap();
    for _ in 0..80_000 {
        sim.step(0.0);
    }
    let t = sim.truth();
    assert!((t.q - 20.0 / 5000.0).abs() < 1e-9, "{}", t.q);
    assert!((t.f_e - 20.0).abs() < 1e-5 && (t.f_h - 20.0).abs() < 1e-5);
}

#[test]
fn unilateral_models_never_pull_or_push_the_wrong_way() {
    let w = Environment::Wire {
        k: 1000.0,
        c: 50.0,
        x0: 0.1,
    };
    assert_eq!(w.force(0.05, 1.0), 0.0);
    assert_eq!(
        w.force(0.11, -10.0),
        0.0,
        "fast release: slack, never pushes"
    );
    assert!((w.force(0.2, 0.0) - 100.0).abs() < 1e-12);
    let c = Environment::Contact {
        k: 1000.0,
        c: 0.0,
        x0: -0.1,
    };
    assert!((c.force(-0.2, 0.0) + 100.0).abs() < 1e-12);
    assert_eq!(c.force(0.0, 0.0), 0.0);
}

#[test]
fn profiles() {
    let r = HumanProfile::Reach {
        amp: 10.0,
        t0: 1.0,
        duration: 2.0,
    };
    assert_eq!(r.at(0.5), 0.0);
    assert!(
        (r.at(2.0) - 5.0).abs() < 1e-12,
        "min-jerk is symmetric: half way at mid-time"
    );
    assert_eq!(r.at(4.0), 10.0);
    let t = HumanProfile::Table {
        t: vec![0.0, 1.0, 3.0],
        u: vec![0.0, 2.0, -2.0],
    };
    assert_eq!(
        (t.at(-1.0), t.at(0.5), t.at(2.0), t.at(9.0)),
        (0.0, 1.0, 0.0, -2.0)
    );
    assert!(HumanProfile::Table {
        t: vec![0.0, 0.0],
        u: vec![1.0, 2.0]
    }
    .validate()
    .is_err());
}

#[test]
fn parsing_errors_name_the_option() {
    assert_eq!(
        Environment::parse("spring:4000").unwrap(),
        Environment::Spring {
            k: 4000.0,
            c: 0.0,
            x0: 0.0
        }
    );
    assert_eq!(
        Environment::parse("contact:1e4:0.02:5").unwrap(),
        Environment::Contact {
            k: 1e4,
            c: 5.0,
            x0: 0.02
        }
    );
    let e = Environment::parse("sprung:4000").unwrap_err().to_string();
    assert!(
        e.starts_with("--env is `sprung:4000`; expected free |"),
        "{e}"
    );
    assert!(Environment::parse("spring:-1")
        .unwrap_err()
        .to_string()
        .contains("env.k is -1"));
    assert_eq!(
        HumanProfile::parse("sine:10:6.5").unwrap(),
        HumanProfile::Sine {
            amp: 10.0,
            omega: 6.5
        }
    );
    assert!(HumanProfile::parse("sine:10")
        .unwrap_err()
        .to_string()
        .contains("--human"));
}

#[test]
fn human_parameters_must_lie_in_their_ranges() {
    let mut h = HumanParams::NOMINAL;
    h.hm = 3.0;
    assert!(h.validate().is_ok());
    h.hm = 3.1;
    assert!(h
        .validate()
        .unwrap_err()
        .to_string()
        .starts_with("hm is 3.1; expected a value in [2, 3]"));
}

#[test]
fn noise_is_seeded_and_normal() {
    let mut a = XorShift64::new(3);
    let mut b = XorShift64::new(3);
    let xs: Vec<f64> = (0..200_000).map(|_| a.normal()).collect();
    assert!(xs
        .iter()
        .zip((0..).map(|_| b.normal()))
        .all(|(x, y)| *x == y));
    let mean = xs.iter().sum::<f64>() / xs.len() as f64;
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / xs.len() as f64;
    // Standard errors: 1/sqrt(N) = 0.0022 for the mean, sqrt(2/N) = 0.0032 for the variance; 5 sigma.
    assert!(
        mean.abs() < 0.011 && (var - 1.0).abs() < 0.016,
        "{mean} {var}"
    );
}

/// The linear simulator in free space, unpushed, behind `inj`.
fn free_io(inj: Injection) -> SimIo {
    let sim = Simulator::new(linear(Environment::Free, HumanProfile::Zero)).unwrap();
    SimIo::with_injection(sim, inj)
}

#[test]
fn injection_delays_and_drops() {
    let mut io = free_io(Injection {
        delay: 2,
        ..Default::default()
    });
    assert_eq!(io.read().unwrap(), None);
    io.write(0.0, 0).unwrap();
    assert_eq!(io.read().unwrap(), None);
    io.write(0.0, 1).unwrap();
    assert_eq!(io.read().unwrap().map(|f| f.seq), Some(0));
    let mut io = free_io(Injection {
        drop_prob: 0.05,
        ..Default::default()
    });
    let mut lost = 0;
    for k in 0..20_000 {
        lost += io.read().unwrap().is_none() as u32;
        io.write(0.0, k).unwrap();
    }
    // Binomial(20000, 0.05): mean 1000, sd 31; 5 sd.
    assert!((845..1155).contains(&lost), "{lost}");
}
