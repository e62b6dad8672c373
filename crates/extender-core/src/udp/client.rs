//! The host side of the bridge: [`UdpIo`], the runtime's [`PlantIo`] over UDP.

use super::protocol::*;
use super::socket::{sock_err, wait_readable};
use crate::io::{IoError, PlantFailure, PlantIo, SensorFrame};
use crate::timing::now_ns;
use std::net::{SocketAddr, UdpSocket};
use std::time::Duration;
use thiserror::Error;

/// Why the host could not start a session.
#[derive(Debug, Error)]
pub enum ConnectError {
    /// Off loopback without a key.
    #[error("--plant is {0}, not a loopback address; expected --key FILE (HMAC-SHA256 authentication is required off loopback)")]
    Unauthenticated(SocketAddr),
    /// No answer to the hellos.
    #[error("the plant at {peer} did not answer {attempts} hello(s) within {waited_ms} ms ({bad} datagrams rejected; check the address, that plant-server runs, that both sides use the same --key, and the same extender-rt: UDP protocol version {PROTOCOL_VERSION})")]
    NoAnswer {
        /// The plant address.
        peer: SocketAddr,
        /// Hellos sent.
        attempts: u32,
        /// Total wait, ms.
        waited_ms: u64,
        /// Datagrams rejected meanwhile.
        bad: u64,
    },
    /// The plant carries another number of joints (or force channels) than this run.
    #[error("the plant at {peer} carries {plant}; this run carries {host} (serve the same plant: `plant-server --plant arm:MODEL.json` for the arm, the default for the one-joint extender)")]
    Shape {
        /// The plant address.
        peer: SocketAddr,
        /// The plant's shape (its challenge's).
        plant: Shape,
        /// This side's.
        host: Shape,
    },
    /// The session id could not be drawn from the OS.
    #[error("cannot draw a random session id from the OS: {0}")]
    Random(String),
    /// A socket operation failed.
    #[error(transparent)]
    Io(#[from] IoError),
}

/// A random non-zero session id from the OS CSPRNG.
pub fn random_session_id() -> Result<u64, ConnectError> {
    loop {
        let id = getrandom::u64().map_err(|e| ConnectError::Random(e.to_string()))?;
        if id != 0 {
            return Ok(id);
        }
    }
}

/// Settings of the host side.
#[derive(Debug, Clone)]
pub struct UdpConfig {
    /// How long [`PlantIo::read`] waits for a new frame (zero: never wait; use
    /// that in real-time mode).
    pub wait: Duration,
    /// Authentication (required when the plant is not on loopback).
    pub auth: Auth,
    /// Interval between hello retries.
    pub hello_interval: Duration,
    /// Hellos sent before giving up.
    pub hello_attempts: u32,
    /// A plant silent for this long is dead: reads fail at once from then on.
    pub dead_after: Duration,
    /// Largest accepted forward jump of the frame sequence number.
    pub max_seq_jump: u64,
}

impl Default for UdpConfig {
    fn default() -> Self {
        UdpConfig {
            wait: Duration::ZERO,
            auth: Auth::none(),
            hello_interval: Duration::from_millis(100),
            // 2 s of retries: longer than the server's default 1 s session
            // timeout, so a host restarted after a crash (no bye) gets back in.
            hello_attempts: 20,
            dead_after: Duration::from_secs(1),
            max_seq_jump: MAX_SEQ_JUMP,
        }
    }
}

/// What the host side saw (reported in `extender-rt`'s summary).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct UdpStats {
    /// Datagrams that failed to decode (length, magic, kind) or were not sensor frames.
    pub bad_datagrams: u64,
    /// Datagrams whose authentication tag did not verify.
    pub bad_auth: u64,
    /// Authentic frames of another session.
    pub wrong_session: u64,
    /// Frames not newer than the last accepted (duplicates, reordering, replays).
    pub stale: u64,
    /// Frames whose sequence number jumped beyond the window (ignored).
    pub out_of_window: u64,
    /// Resyncs after a run of frames beyond the window.
    pub resyncs: u64,
    /// Hello attempts (1 + retries); each sends a cookie-less hello and answers
    /// the plant's challenge with a second hello carrying the cookie.
    pub hellos: u64,
    /// Challenges received and answered during the handshake.
    pub challenges: u64,
    /// Frames with the status fault bit.
    pub plant_fault_frames: u64,
    /// Valid frames accepted.
    pub frames: u64,
}

/// A frame as received: the one-joint extender's or an arm's.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Incoming {
    One(SensorFrame),
    Arm(ArmWireFrame),
}

impl Incoming {
    fn seq(&self) -> u64 {
        match self {
            Incoming::One(f) => f.seq,
            Incoming::Arm(f) => f.seq,
        }
    }
}

/// The host side: the runtime's [`PlantIo`] over UDP (the one-joint shape), or an
/// arm's I/O ([`UdpIo::connect_shape`] with [`Shape::arm`]; `arm_loop::udp_io`).
#[derive(Debug)]
pub struct UdpIo {
    sock: UdpSocket,
    peer: SocketAddr,
    cfg: UdpConfig,
    shape: Shape,
    session: u64,
    window: SeqWindow,
    cmd_seq: u64,
    pending: Option<Incoming>,
    /// The plant's shape, when its challenge named another.
    refused: Option<Shape>,
    last_frame_ns: u64,
    failure: Option<PlantFailure>,
    stats: UdpStats,
    /// During the handshake: the cookie of the last challenge, to be answered.
    cookie: Option<Cookie>,
    handshaking: bool,
}

impl UdpIo {
    /// Connects to the plant at `peer`, draws a session id and says hello,
    /// retrying up to `cfg.hello_attempts` times; returns once the plant's
    /// first frame of this session has arrived (the first [`PlantIo::read`]
    /// returns it). Off loopback a key is required.
    pub fn connect(peer: SocketAddr, cfg: UdpConfig) -> Result<Self, ConnectError> {
        Self::connect_shape(peer, cfg, Shape::ONE)
    }

    /// As [`connect`](Self::connect), for frames of `shape` (an arm's: [`Shape::arm`]);
    /// a plant of another shape is refused ([`ConnectError::Shape`]).
    pub fn connect_shape(
        peer: SocketAddr,
        cfg: UdpConfig,
        shape: Shape,
    ) -> Result<Self, ConnectError> {
        if !peer.ip().is_loopback() && !cfg.auth.is_keyed() {
            return Err(ConnectError::Unauthenticated(peer));
        }
        let bind: SocketAddr = if peer.is_ipv4() {
            SocketAddr::from(([0, 0, 0, 0], 0))
        } else {
            SocketAddr::from(([0u16; 8], 0))
        };
        let sock = UdpSocket::bind(bind).map_err(sock_err("bind UDP socket"))?;
        // connect(): the kernel drops datagrams from any other source address.
        sock.connect(peer)
            .map_err(sock_err(format!("connect to {peer}")))?;
        sock.set_nonblocking(true)
            .map_err(sock_err("set non-blocking"))?;
        let mut io = UdpIo {
            sock,
            peer,
            window: SeqWindow::new(cfg.max_seq_jump),
            cfg,
            shape,
            session: random_session_id()?,
            cmd_seq: 0,
            pending: None,
            refused: None,
            last_frame_ns: 0,
            failure: None,
            stats: UdpStats::default(),
            cookie: None,
            handshaking: true,
        };
        io.handshake()?;
        io.handshaking = false;
        Ok(io)
    }

    fn handshake(&mut self) -> Result<(), ConnectError> {
        let t0 = now_ns();
        let interval = self.cfg.hello_interval.as_nanos().max(1) as u64;
        for _ in 0..self.cfg.hello_attempts.max(1) {
            self.send(&Packet::Hello {
                session: self.session,
                cookie: [0; COOKIE_LEN],
                shape: self.shape,
            })?;
            self.stats.hellos += 1;
            let deadline = now_ns() + interval;
            loop {
                if let Some(f) = self.drain()? {
                    self.pending = Some(f);
                    return Ok(());
                }
                if let Some(plant) = self.refused {
                    return Err(ConnectError::Shape {
                        peer: self.peer,
                        plant,
                        host: self.shape,
                    });
                }
                if let Some(cookie) = self.cookie.take() {
                    // The plant's challenge: prove we receive at our address.
                    self.send(&Packet::Hello {
                        session: self.session,
                        cookie,
                        shape: self.shape,
                    })?;
                }
                let now = now_ns();
                if now >= deadline || !wait_readable(&self.sock, deadline - now) {
                    break;
                }
            }
        }
        let s = &self.stats;
        Err(ConnectError::NoAnswer {
            peer: self.peer,
            attempts: self.cfg.hello_attempts.max(1),
            waited_ms: (now_ns() - t0) / 1_000_000,
            bad: s.bad_datagrams + s.bad_auth + s.wrong_session,
        })
    }

    /// The session id of this connection.
    pub fn session(&self) -> u64 {
        self.session
    }

    /// Counters so far.
    pub fn stats(&self) -> &UdpStats {
        &self.stats
    }

    /// The latched plant failure, if any.
    pub fn failure(&self) -> Option<PlantFailure> {
        self.failure
    }

    /// The shape of this session's frames.
    pub fn shape(&self) -> Shape {
        self.shape
    }

    fn send(&self, p: &Packet) -> Result<(), IoError> {
        match self.sock.send(&p.encode_any(&self.cfg.auth)) {
            Ok(_) => Ok(()),
            // Nothing listening yet (ICMP port unreachable) is not fatal on UDP:
            // the hello retries and the watchdog notice missing frames.
            Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => Ok(()),
            Err(e) => Err(sock_err(format!("send to {}", self.peer))(e)),
        }
    }

    /// Drains the socket; returns the newest accepted frame, if any.
    fn drain(&mut self) -> Result<Option<Incoming>, IoError> {
        let mut buf = [0u8; 2 * MAX_PACKET_LEN];
        let mut newest: Option<Incoming> = None;
        loop {
            let n = match self.sock.recv(&mut buf) {
                Ok(n) => n,
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => break,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(sock_err(format!("receive from {}", self.peer))(e)),
            };
            let (session, frame, status) = match Packet::decode(&buf[..n], &self.cfg.auth) {
                Ok(Packet::Sensor {
                    session,
                    frame,
                    status,
                }) if self.shape == Shape::ONE => (session, Incoming::One(frame), status),
                Ok(Packet::ArmSensor {
                    session,
                    frame,
                    status,
                }) if Shape::arm(frame.joints as usize) == Some(self.shape) => {
                    (session, Incoming::Arm(frame), status)
                }
                Ok(Packet::Challenge {
                    session,
                    cookie,
                    shape,
                }) if self.handshaking => {
                    if session != self.session {
                        self.stats.wrong_session += 1;
                    } else if shape != self.shape {
                        self.refused = Some(shape);
                    } else {
                        self.stats.challenges += 1;
                        self.cookie = Some(cookie);
                    }
                    continue;
                }
                Err(DecodeError::BadTag) => {
                    self.stats.bad_auth += 1;
                    continue;
                }
                _ => {
                    self.stats.bad_datagrams += 1;
                    continue;
                }
            };
            if session != self.session {
                self.stats.wrong_session += 1;
                continue;
            }
            let seq = frame.seq();
            let verdict = self.window.check(seq);
            let stats = &mut self.stats;
            if !verdict.admit(&mut stats.stale, &mut stats.out_of_window) {
                continue;
            }
            if verdict == SeqVerdict::Resync {
                stats.resyncs += 1;
            }
            self.stats.frames += 1;
            self.last_frame_ns = now_ns();
            if status & STATUS_FAULT != 0 {
                self.stats.plant_fault_frames += 1;
                if self.failure.is_none() {
                    self.failure = Some(PlantFailure::StatusFault { status, seq });
                }
            }
            // The window only accepts increasing numbers: the last accepted is the newest.
            newest = Some(frame);
        }
        Ok(newest)
    }

    fn check_alive(&mut self) -> Result<(), IoError> {
        if self.failure.is_none() {
            let silent = now_ns().saturating_sub(self.last_frame_ns);
            let bound = self.cfg.dead_after.as_nanos().min(u64::MAX as u128) as u64;
            if silent > bound {
                self.failure = Some(PlantFailure::Silent {
                    silent_ms: silent / 1_000_000,
                    bound_ms: bound / 1_000_000,
                });
            }
        }
        match self.failure {
            Some(f) => Err(IoError::Plant(f)),
            None => Ok(()),
        }
    }
}

impl UdpIo {
    /// The newest frame since the last call (waiting up to `cfg.wait` for one).
    fn read_any(&mut self) -> Result<Option<Incoming>, IoError> {
        if let Some(f) = self.failure {
            return Err(IoError::Plant(f));
        }
        // The handshake's frame, unless newer ones arrived since (the window only
        // accepts increasing numbers, so a drained frame is always the newer).
        let drained = self.drain()?;
        let mut f = drained.or(self.pending.take());
        self.pending = None;
        let wait_ns = self.cfg.wait.as_nanos().min(u64::MAX as u128) as u64;
        if f.is_none() && wait_ns > 0 {
            let deadline = now_ns() + wait_ns;
            while f.is_none() && self.failure.is_none() {
                let now = now_ns();
                if now >= deadline || !wait_readable(&self.sock, deadline - now) {
                    break;
                }
                f = self.drain()?;
            }
        }
        self.check_alive()?;
        Ok(f)
    }

    /// An arm's newest frame (a session of [`Shape::arm`]); `None` if nothing new.
    pub fn read_arm(&mut self) -> Result<Option<ArmWireFrame>, IoError> {
        Ok(match self.read_any()? {
            Some(Incoming::Arm(f)) => Some(f),
            _ => None,
        })
    }

    /// Sends an arm's joint torques `tau` (N m, one per joint of the shape) for frame `seq`.
    pub fn write_arm(&mut self, tau: &[f64], seq: u64) -> Result<(), IoError> {
        let mut t = [0.0; MAX_JOINTS];
        let n = tau.len().min(MAX_JOINTS);
        t[..n].copy_from_slice(&tau[..n]);
        let p = Packet::ArmCommand {
            session: self.session,
            joints: self.shape.joints,
            seq,
            t_ns: now_ns(),
            tau: t,
            cmd_seq: self.cmd_seq,
            flags: 1,
        };
        self.cmd_seq += 1;
        self.send(&p)
    }
}

impl PlantIo for UdpIo {
    fn read(&mut self) -> Result<Option<SensorFrame>, IoError> {
        Ok(match self.read_any()? {
            Some(Incoming::One(f)) => Some(f),
            _ => None,
        })
    }

    fn write(&mut self, u: f64, seq: u64) -> Result<(), IoError> {
        let p = Packet::Command {
            session: self.session,
            seq,
            t_ns: now_ns(),
            u,
            cmd_seq: self.cmd_seq,
            flags: 1,
        };
        self.cmd_seq += 1;
        self.send(&p)
    }
}

impl Drop for UdpIo {
    fn drop(&mut self) {
        let _ = self.send(&Packet::Bye {
            session: self.session,
        });
    }
}
