//! What crosses the boundary between the loop and a plant: the sensor frame in,
//! the voltage out ([`PlantIo`]), the simulator's ground truth for logs, and the
//! ways the I/O can fail ([`IoError`], [`PlantFailure`]).
//!
//! The bottom layer: it imports nothing else of this crate, so the runtime, the
//! simulator and the UDP bridge all depend on it and never on each other for it.

use thiserror::Error;

/// One frame from the sensors (encoder and human-force sensor).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorFrame {
    /// Sequence number, increasing by one per plant period.
    pub seq: u64,
    /// Plant-side timestamp, ns.
    pub t_ns: u64,
    /// Measured link angle = grip position (lever arm 1), rad.
    pub q: f64,
    /// Measured human force at the grip (raw sensor), N.
    pub f_h: f64,
}

/// Ground truth a simulated plant can report for logs (never used by the pipeline).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Truth {
    /// Grip position, m (= rad).
    pub q: f64,
    /// Grip velocity, m/s.
    pub qd: f64,
    /// Human force on the grip, N.
    pub f_h: f64,
    /// Environment force on the grip, N (positive resists positive motion).
    pub f_e: f64,
    /// The human's intentional force u_n, N.
    pub u_n: f64,
    /// Voltage the motor actually received after the amplifier's saturation, V.
    pub u_motor: f64,
}

/// Errors of the I/O layer.
#[derive(Debug, Error)]
pub enum IoError {
    /// A socket operation failed.
    #[error("{op} failed: {source}")]
    Socket {
        /// What was being done, e.g. "send to 127.0.0.1:9000".
        op: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// The plant reported a fault or stopped answering (UDP bridge): the loop
    /// trips on it like on any I/O error.
    #[error(transparent)]
    Plant(#[from] PlantFailure),
}

/// The plant as the loop sees it: frames in, voltages out.
pub trait PlantIo {
    /// The newest sensor frame that arrived since the last call, or `None`.
    fn read(&mut self) -> Result<Option<SensorFrame>, IoError>;
    /// Writes the motor voltage `u` (V) computed for the frame `seq`.
    fn write(&mut self, u: f64, seq: u64) -> Result<(), IoError>;
    /// Simulation ground truth for the log, if the plant knows it.
    fn truth(&self) -> Option<Truth> {
        None
    }
}

/// Why the plant side failed while a run was on. Latched in the UDP client (`UdpIo`): every
/// later read returns it at once (no more waiting).
#[derive(Debug, Error, Clone, Copy, PartialEq, Eq)]
pub enum PlantFailure {
    /// An authenticated frame of this session had the status fault bit set.
    #[error("the plant reported a fault (status {status:#010x}) in frame {seq}")]
    StatusFault {
        /// Status bits.
        status: u32,
        /// Frame sequence number.
        seq: u64,
    },
    /// No valid frame for longer than the dead-plant bound.
    #[error("the plant sent no valid frame for {silent_ms} ms (bound {bound_ms} ms); it is taken as dead")]
    Silent {
        /// How long, ms.
        silent_ms: u64,
        /// The bound, ms.
        bound_ms: u64,
    },
}
