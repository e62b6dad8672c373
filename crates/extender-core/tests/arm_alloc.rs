//! The arm's hot path allocates nothing: a counting global allocator around 1 000
//! simulator steps and the model's calls (on the planar path arm3 loads with and on the
//! general 3-D path), and 1 000 steps of the loop's world (arm, person, spring, 4 RK4
//! substeps, each warmed up as the real-time loop does), after construction.

use extender_core::arm::kinematics::PlanarKinematics;
use extender_core::arm::{ArmModel, ArmSim};
use extender_core::arm_loop::{ArmEnvironment, ArmWorld, ArmWorldConfig, Person};
use extender_core::sim::HumanProfile;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;

static ALLOCS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    // Only the test's own thread counts: the test harness's threads allocate when they
    // please (its output, its timers), which once failed this test spuriously.
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

// SAFETY: forwards to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.try_with(Cell::get).unwrap_or(false) {
            ALLOCS.fetch_add(1, Ordering::SeqCst);
        }
        // SAFETY: the caller's layout contract is passed on unchanged.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: ptr was allocated by System with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn arm_steps_allocate_nothing() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/arm3.urdf");
    let model = ArmModel::from_urdf(&path).unwrap();
    let mut general = model.clone();
    assert!(model.is_planar() && !general.set_planar(false));
    let q0 = [0.3, -0.6, 0.3];
    let kin = PlanarKinematics::new(model.description(), "arm3.urdf").unwrap();
    let person = Person::arm3(
        HumanProfile::Sine {
            amp: 20.0,
            omega: 1.0,
        },
        [1.0, 0.0],
    );
    let env = ArmEnvironment::Spring {
        k: 12_500.0,
        normal: None,
    };
    let cfg = ArmWorldConfig::new(person, env);
    let mut world = ArmWorld::new(model.clone(), kin, &q0, cfg).unwrap();
    let mut sims = [model.clone(), general.clone()].map(|m| ArmSim::new(m, &q0).unwrap());
    let mut models = [model, general];
    let (mut out3, mut out9) = ([0.0; 3], [0.0; 9]);
    COUNTING.with(|c| c.set(true));
    let before = ALLOCS.load(Ordering::SeqCst);
    for k in 0..1000 {
        let t = 0.001 * k as f64;
        for (sim, m) in sims.iter_mut().zip(&mut models) {
            sim.step(&[t.sin(), -2.0, 0.3], 1e-3).unwrap();
            m.forward_dynamics(sim.q(), sim.dq(), &[1.0, 0.0, 0.0], &mut out3)
                .unwrap();
            m.mass_matrix(sim.q(), &mut out9).unwrap();
            m.bias(sim.q(), sim.dq(), &mut out3).unwrap();
        }
        world.warm(); // the real-time loop's warm-up before each deadline
        world.step(&[0.1 * t.sin(), 0.0, 0.0], 1e-3).unwrap();
    }
    let after = ALLOCS.load(Ordering::SeqCst);
    COUNTING.with(|c| c.set(false));
    assert_eq!(after - before, 0, "allocations in the hot path");
    assert!(sims.iter().all(|s| s.q().iter().all(|v| v.is_finite())));
    assert!(world.q().iter().all(|v| v.is_finite()));
}
