//! The pose-scheduled controller bank: the design's gain-scheduled family (one
//! controller per pose, `extender design-arm`'s `schedule`) run as one controller.
//!
//! # Which controller is active
//! The rule is the model file's `"nearest"`: the active controller is the one whose
//! design pose is nearest the measured q (Euclidean in joint space, rad), with
//! hysteresis: the bank leaves the active pose only when another pose is nearer by more
//! than `margin` rad, so q hovering half-way between two poses (sensor noise, a slow
//! drift) does not chatter between them. The first active pose is the nearest one to
//! the start pose (no margin).
//!
//! # Bumpless switching: the incoming state continues the outgoing output
//! At a switch the incoming controller's state is set so that its output at that
//! sample equals the outgoing controller's: C_new x = u_old − D_new y, solved in the
//! least-squares, minimum-norm sense, x = C_new⁺ (u_old − D_new y) (C_new⁺ the
//! pseudo-inverse, nalgebra's SVD, computed once per member at construction). With
//! C_new of full row rank (m ≤ n: the design's 12-14-state controllers, 3 outputs) the
//! output continues exactly (to rounding); the state's part C_new cannot see is zero.
//! Only the active controller runs, so a bank costs one controller's step plus the
//! nearest-pose search per sample, and a switch one n × m product.
//!
//! Why not the alternative, a parallel bank (every member fed the same y, all states
//! updated, only the active output applied): an inactive member runs open loop, and
//! μ controllers often have poles outside the unit circle (the design's pose 1-3
//! controllers: spectral radius 1.004, 1.008, 1.047), which diverge open loop
//! (pose 3's output reaches 1e59 N m within 3 s on a logged run's y), so the state
//! switched in would be garbage, or non-finite.
//!
//! Anti-windup: the active controller is conditioned on the torque the joints
//! received, as a single controller is, so a bank that never switches gives the
//! single controller's numbers bit for bit.
//!
//! Nothing is allocated per sample: the members, the poses and the switch log are
//! made at construction ([`SWITCH_LOG`] entries; later switches are counted only).

use super::error::ArmPipelineError;
use super::MAX_JOINTS;
use crate::controller::ControllerError;
use crate::Controller;

/// Switches kept in the log (the count goes on past it).
pub const SWITCH_LOG: usize = 1024;

/// The default hysteresis margin, rad: another pose must be nearer by this much.
/// 0.02 rad is 1.1°, well above the encoders' quantisation and the estimator's
/// noise, and a tenth of the spacing of `examples/arm3.toml`'s poses (≥ 0.2 rad).
pub const DEFAULT_MARGIN: f64 = 0.02;

/// One controller of the bank and its design pose.
#[derive(Debug, Clone)]
struct Member {
    controller: Controller,
    /// C⁺, the pseudo-inverse of the controller's C: n × m, row-major.
    c_pinv: Vec<f64>,
    pose: [f64; MAX_JOINTS],
    /// The pose's angles as given (checked against the model's joints).
    len: usize,
    file: String,
}

/// One switch of the active controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Switch {
    /// The sample whose output is the new controller's first.
    pub sample: u64,
    /// The pose index switched from.
    pub from: usize,
    /// The pose index switched to.
    pub to: usize,
    /// The measured joint angles at the switch, rad (the first n used).
    pub q: [f64; MAX_JOINTS],
}

/// A bank of controllers with the same channels, scheduled by the nearest pose.
#[derive(Debug, Clone)]
pub struct ControllerBank {
    members: Vec<Member>,
    scheduled: bool,
    margin: f64,
    active: usize,
    switches: Vec<Switch>,
    switch_count: u64,
    active_samples: Vec<u64>,
    /// Scratch for a switch (u_old − D_new y), preallocated.
    resid: [f64; MAX_JOINTS],
    /// Scratch for the incoming state, preallocated to the largest order.
    x_new: Vec<f64>,
}

/// C⁺ of a controller (n × m, row-major), from its output rows [C D]: the
/// minimum-norm least-squares solve of C x = r (nalgebra's SVD; tolerance 1e-12 relative
/// to the largest singular value, below which a direction counts as unobservable).
fn c_pinv(c: &Controller) -> Vec<f64> {
    let (n, p, m) = (c.order(), c.inputs(), c.outputs());
    if n == 0 {
        return Vec::new();
    }
    let rows = c.output_rows();
    let cm = nalgebra::DMatrix::from_fn(m, n, |i, j| rows[i * (n + p) + j]);
    let smax = cm.norm();
    let pinv = cm
        .pseudo_inverse(1e-12 * smax.max(f64::MIN_POSITIVE))
        .unwrap_or_else(|_| nalgebra::DMatrix::zeros(n, m));
    (0..n * m).map(|k| pinv[(k / m, k % m)]).collect()
}

fn pose_distance(a: &[f64; MAX_JOINTS], q: &[f64]) -> f64 {
    a.iter()
        .zip(q)
        .map(|(p, x)| (p - x) * (p - x))
        .sum::<f64>()
        .sqrt()
}

impl ControllerBank {
    /// One controller, never switched (the bank of `--controller K.json`); `file` names it.
    pub fn single(controller: Controller, file: &str) -> Self {
        ControllerBank {
            members: vec![Member {
                c_pinv: Vec::new(),
                controller,
                pose: [0.0; MAX_JOINTS],
                len: 0,
                file: file.to_owned(),
            }],
            scheduled: false,
            margin: 0.0,
            active: 0,
            switches: Vec::new(),
            switch_count: 0,
            active_samples: vec![0],
            resid: [0.0; MAX_JOINTS],
            x_new: Vec::new(),
        }
    }

    /// The scheduled family: `(controller, pose (rad), file)` per pose, switching with
    /// hysteresis `margin` (rad, finite and ≥ 0). The poses' joint count is checked
    /// against the model's by [`ArmPipeline::scheduled`](super::ArmPipeline::scheduled).
    pub fn scheduled(
        members: Vec<(Controller, Vec<f64>, String)>,
        margin: f64,
    ) -> Result<Self, ArmPipelineError> {
        let invalid = |field, value: String, expected: &str| ArmPipelineError::Invalid {
            field,
            value,
            expected: expected.to_owned(),
        };
        if !(margin >= 0.0 && margin.is_finite()) {
            return Err(invalid(
                "schedule margin",
                margin.to_string(),
                "a hysteresis margin >= 0 rad, finite",
            ));
        }
        if members.is_empty() {
            return Err(invalid(
                "schedule",
                "no controllers".into(),
                "one controller per pose, at least one",
            ));
        }
        let members = members
            .into_iter()
            .map(|(controller, q, file)| {
                if q.len() > MAX_JOINTS {
                    return Err(invalid(
                        "schedule pose",
                        format!("{q:?} ({file})"),
                        "at most 6 joint angles",
                    ));
                }
                let mut pose = [0.0; MAX_JOINTS];
                pose[..q.len()].copy_from_slice(&q);
                Ok(Member {
                    c_pinv: c_pinv(&controller),
                    controller,
                    pose,
                    len: q.len(),
                    file,
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        let k = members.len();
        let order = members
            .iter()
            .map(|m| m.controller.order())
            .max()
            .unwrap_or(0);
        Ok(ControllerBank {
            resid: [0.0; MAX_JOINTS],
            x_new: vec![0.0; order],
            members,
            scheduled: true,
            margin,
            active: 0,
            switches: Vec::with_capacity(SWITCH_LOG),
            switch_count: 0,
            active_samples: vec![0; k],
        })
    }

    /// Checks every member against the model's `joints` and the loop's period `dt`
    /// (s), each error naming the member's file.
    pub(super) fn check(&self, joints: usize, dt: f64) -> Result<(), ArmPipelineError> {
        for m in &self.members {
            let len = m.len;
            let c = &m.controller;
            if c.inputs() != joints || c.outputs() != joints {
                return Err(ArmPipelineError::Joints {
                    file: m.file.clone(),
                    inputs: c.inputs(),
                    outputs: c.outputs(),
                    joints,
                });
            }
            if self.scheduled && len != joints {
                return Err(ArmPipelineError::Invalid {
                    field: "schedule pose",
                    value: format!("{:?} ({len} angles, for {})", &m.pose[..len], m.file),
                    expected: format!("{joints} joint angles, one per joint of the model"),
                });
            }
            if !(dt > 0.0 && dt.is_finite()) || (c.dt() - dt).abs() > 1e-9 * dt {
                return Err(ArmPipelineError::Invalid {
                    field: "dt",
                    value: format!("{} s ({})", c.dt(), m.file),
                    expected: format!("the loop's period, {dt} s (the controller file's dt)"),
                });
            }
        }
        Ok(())
    }

    /// Whether the bank switches (a schedule) or holds one controller.
    pub fn is_scheduled(&self) -> bool {
        self.scheduled
    }

    /// The controllers in the bank.
    pub fn len(&self) -> usize {
        self.members.len()
    }

    /// Never: a bank has at least one controller.
    pub fn is_empty(&self) -> bool {
        self.members.is_empty()
    }

    /// The active pose's index.
    pub fn active(&self) -> usize {
        self.active
    }

    /// The hysteresis margin, rad.
    pub fn margin(&self) -> f64 {
        self.margin
    }

    /// Switches so far (also those past the log's [`SWITCH_LOG`] entries).
    pub fn switch_count(&self) -> u64 {
        self.switch_count
    }

    /// The first [`SWITCH_LOG`] switches.
    pub fn switches(&self) -> &[Switch] {
        &self.switches
    }

    /// Samples each pose was active.
    pub fn active_samples(&self) -> &[u64] {
        &self.active_samples
    }

    /// The member files, in pose order.
    pub fn files(&self) -> impl Iterator<Item = &str> {
        self.members.iter().map(|m| m.file.as_str())
    }

    /// The design pose of member `i`, rad (`n` angles).
    pub fn pose(&self, i: usize, n: usize) -> &[f64] {
        &self.members[i].pose[..n]
    }

    /// The start: the pose nearest `q0` is active (no hysteresis yet).
    pub(super) fn start(&mut self, q0: &[f64]) {
        if self.scheduled {
            self.active = self.nearest(q0).0;
        }
    }

    fn nearest(&self, q: &[f64]) -> (usize, f64) {
        let mut best = (0, f64::INFINITY);
        for (i, m) in self.members.iter().enumerate() {
            let d = pose_distance(&m.pose, q);
            if d < best.1 {
                best = (i, d);
            }
        }
        best
    }

    /// Sample `k` at the measured `q` (rad), before the controller's step on `y`:
    /// switches to the nearest pose if it is nearer than the active one by more than
    /// the margin, the incoming state set to continue the outgoing output (module doc).
    pub(super) fn select(&mut self, q: &[f64], y: &[f64], k: u64) {
        if self.scheduled {
            let (best, d_best) = self.nearest(q);
            let d_active = pose_distance(&self.members[self.active].pose, q);
            if best != self.active && d_active - d_best > self.margin {
                self.hand_over(self.active, best, y);
                if self.switches.len() < SWITCH_LOG {
                    let mut qs = [0.0; MAX_JOINTS];
                    qs[..q.len()].copy_from_slice(q);
                    self.switches.push(Switch {
                        sample: k,
                        from: self.active,
                        to: best,
                        q: qs,
                    });
                }
                self.switch_count += 1;
                self.active = best;
            }
        }
        self.active_samples[self.active] += 1;
    }

    /// x_to = C_to⁺ (u_from − D_to y): u_from = C_from x_from + D_from y, the output
    /// the outgoing controller would give this sample (before its file's limits).
    fn hand_over(&mut self, from: usize, to: usize, y: &[f64]) {
        let out = &self.members[from].controller;
        let (n, p, m) = (out.order(), out.inputs(), out.outputs());
        let (rows, x) = (out.output_rows(), out.state());
        for i in 0..m {
            let r = &rows[i * (n + p)..(i + 1) * (n + p)];
            let cx: f64 = r[..n].iter().zip(x).map(|(a, b)| a * b).sum();
            let dy: f64 = r[n..].iter().zip(y).map(|(a, b)| a * b).sum();
            self.resid[i] = cx + dy;
        }
        let inc = &self.members[to];
        let n2 = inc.controller.order();
        let rows = inc.controller.output_rows();
        for i in 0..m {
            let r = &rows[i * (n2 + p)..(i + 1) * (n2 + p)];
            self.resid[i] -= r[n2..].iter().zip(y).map(|(a, b)| a * b).sum::<f64>();
        }
        let x_new = &mut self.x_new[..n2];
        for (j, xj) in x_new.iter_mut().enumerate() {
            *xj = (0..m).map(|i| inc.c_pinv[j * m + i] * self.resid[i]).sum();
        }
        // A non-finite y or outgoing state leaves the incoming state as it was (zero,
        // or where it was left): the step then faults on the same y, and the loop trips.
        let _ = self.members[to].controller.set_state(&self.x_new[..n2]);
    }

    /// Reads the pose search and the active controller's matrices (pipeline's `warm`).
    pub(super) fn warm(&self, q: &[f64]) {
        std::hint::black_box(self.nearest(q));
        std::hint::black_box(self.members[self.active].controller.touch());
    }

    /// Faults of all members (a change trips the loop).
    pub(super) fn faults(&self) -> u64 {
        self.members.iter().map(|m| m.controller.faults()).sum()
    }

    /// Steps the active controller on `y`; returns its output.
    pub(super) fn step(&mut self, y: &[f64]) -> Result<&[f64], ControllerError> {
        self.members[self.active].controller.step(y)
    }

    /// Anti-windup: the active controller conditioned on the torque the joints received
    /// (`u_applied`, N m).
    pub(super) fn condition(&mut self, u_applied: &[f64]) {
        let _ = self.members[self.active].controller.condition(u_applied);
    }
}
