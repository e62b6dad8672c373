//! The arm over the UDP bridge (protocol version 4, [`Shape::arm`]): the host's
//! [`UdpIo`] as an [`ArmIo`] (`extender-rt run --plant arm:MODEL.json --io udp:…`),
//! and the simulated arm as a [`ServedPlant`] (`extender-rt plant-server --plant
//! arm:MODEL.json`), so the loop drives the served arm as it drives the in-process one.

use super::world::{ArmSimIo, ArmWorld};
use super::{ArmFrame, ArmIo, MAX_JOINTS};
use crate::io::IoError;
use crate::udp::{ArmWireFrame, Packet, ServeError, ServedPlant, Shape, UdpIo};

impl ArmIo for UdpIo {
    fn read(&mut self) -> Result<Option<ArmFrame>, IoError> {
        Ok(self.read_arm()?.map(|f| ArmFrame {
            seq: f.seq,
            q: f.q,
            f_h: f.f_h,
        }))
    }

    fn write(&mut self, tau: &[f64], seq: u64) -> Result<(), IoError> {
        self.write_arm(tau, seq)
    }
}

/// The simulated arm served lock-step: a session starts from the world as built.
#[derive(Debug)]
pub struct ServedArm {
    initial: ArmWorld,
    io: ArmSimIo,
    /// The sensors' frame now (read after each reset and step).
    frame: ArmFrame,
    dt: f64,
    shape: Shape,
}

fn sense(io: &mut ArmSimIo) -> Result<ArmFrame, ServeError> {
    io.read()
        .map_err(|e| ServeError::Plant(e.to_string()))?
        .ok_or_else(|| ServeError::Plant("the simulated arm gave no frame".into()))
}

impl ServedArm {
    /// Serves `world` sampled every `dt` s; `None` if its joints are more than a
    /// datagram carries ([`crate::udp::MAX_JOINTS`]).
    pub fn new(world: ArmWorld, dt: f64) -> Option<Self> {
        let shape = Shape::arm(world.q().len())?;
        let mut io = ArmSimIo::new(world.clone(), dt);
        let frame = sense(&mut io).ok()?;
        Some(ServedArm {
            io,
            frame,
            initial: world,
            dt,
            shape,
        })
    }
}

// The wire's joint arrays and the loop's are one size, so frames copy as they are.
const _: () = assert!(MAX_JOINTS == crate::udp::MAX_JOINTS);

impl ServedPlant for ServedArm {
    fn shape(&self) -> Shape {
        self.shape
    }

    fn reset(&mut self) -> Result<(), ServeError> {
        self.io = ArmSimIo::new(self.initial.clone(), self.dt);
        self.frame = sense(&mut self.io)?;
        Ok(())
    }

    fn frame(&self, session: u64, status: u32) -> Packet {
        let f = &self.frame;
        Packet::ArmSensor {
            session,
            frame: ArmWireFrame {
                joints: self.shape.joints,
                seq: f.seq,
                t_ns: (f.seq as f64 * self.dt * 1e9) as u64,
                q: f.q,
                f_h: f.f_h,
            },
            status,
        }
    }

    fn step(&mut self, u: &[f64], enabled: bool) -> Result<(), ServeError> {
        let zero = [0.0; MAX_JOINTS];
        let tau = if enabled { u } else { &zero[..u.len()] };
        self.io
            .write(tau, self.frame.seq)
            .map_err(|e| ServeError::Plant(e.to_string()))?;
        self.frame = sense(&mut self.io)?;
        Ok(())
    }
}
