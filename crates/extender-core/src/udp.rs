//! The UDP bridge between the runtime and the plant (hardware I/O or the
//! simulator served by `extender-rt plant-server`), protocol version 2.
//! Frame layout and session rules: `docs/udp-protocol.md`. All fields
//! little-endian, fixed 88-byte datagrams, each sealed with HMAC-SHA256.
//!
//! What keeps a hostile or broken peer from driving the plant:
//! - a **session**: the host's hello carries a random 64-bit id (OS CSPRNG); the
//!   plant accepts commands only with that id and from that address, and a new
//!   hello takes over only after the session has been silent for the timeout;
//! - **authentication**: HMAC-SHA256 with a pre-shared key over every datagram,
//!   verified in constant time (required off loopback);
//! - **replay protection**: sequence numbers must increase, within a bounded
//!   jump ([`SeqWindow`]), so a replayed datagram is stale and one forged frame
//!   with seq 2^64−1 cannot lock out the frames after it;
//! - **bounded waits**: the hello is retried a bounded number of times, and a
//!   plant silent for longer than `dead_after` fails every later read at once
//!   (the runtime trips), so lock-step against a dead plant ends quickly;
//! - the plant's **status fault bit** fails the read (the runtime trips).
//!
//! The host side ([`UdpIo`]) never blocks in real-time mode: each sample it
//! drains the socket and keeps the newest valid frame. In as-fast-as-possible
//! mode it waits up to a timeout for the next frame, so a lock-step plant server
//! reproduces the in-process simulation exactly. Nothing is allocated per sample.
//!
//! The plant server ([`serve`]) is lock-step: each accepted command advances
//! the simulator by one period and answers with the next frame, optionally
//! dropping a fraction of frames and delaying the rest (for robustness tests).

use crate::bounded_read::{read_capped, ReadError};
use crate::runtime::{IoError, PlantIo, SensorFrame};
use crate::sim::{ExtenderSimConfig, SimError, Simulator, XorShift64};
use crate::timing::now_ns;
use hmac::{Hmac, Mac};
use sha2::Sha256;
use std::collections::VecDeque;
use std::net::{SocketAddr, UdpSocket};
use std::os::fd::AsRawFd;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;
use thiserror::Error;

/// Size of every datagram, bytes.
pub const PACKET_LEN: usize = 88;
/// Bytes covered by the tag (everything before it).
pub const SEALED_LEN: usize = 56;
/// HMAC-SHA256 tag length, bytes.
pub const TAG_LEN: usize = 32;
/// Magic at offset 0 of every datagram: `EXT` and the protocol version.
pub const MAGIC: [u8; 4] = *b"EXT2";
/// Protocol version (the last byte of [`MAGIC`]).
pub const PROTOCOL_VERSION: u8 = 2;
/// Status bit 0 of a sensor frame: the plant reports a fault.
pub const STATUS_FAULT: u32 = 1;
/// Shortest accepted key, bytes (256 bits: HMAC-SHA256's full strength).
pub const MIN_KEY_BYTES: usize = 32;
/// Longest accepted key file, bytes.
pub const MAX_KEY_BYTES: u64 = 4096;
/// Largest forward jump of a sequence number accepted at once (1 s of frames at 1 kHz).
pub const MAX_SEQ_JUMP: u64 = 1000;
/// Consecutive in-order datagrams beyond the window after which the receiver resyncs.
pub const RESYNC_RUN: u32 = 3;

/// Datagram kinds (byte 4).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Kind {
    /// Plant → host: a sensor frame.
    Sensor = 1,
    /// Host → plant: a voltage command.
    Command = 2,
    /// Host → plant: start a session (the server resets and sends frame 0).
    Hello = 3,
    /// Host → plant: end of session (the server outputs 0 V).
    Bye = 4,
}

/// A decoded datagram. `session` is the host's random session id.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Packet {
    /// Sensor frame; `status` bit 0 ([`STATUS_FAULT`]) = plant-side fault.
    Sensor {
        /// Session id.
        session: u64,
        /// The frame.
        frame: SensorFrame,
        /// Plant status bits.
        status: u32,
    },
    /// Command: voltage `u` (V) for sensor frame `seq`, host sample `cmd_seq`, host time `t_ns`.
    Command {
        /// Session id.
        session: u64,
        /// Sequence number of the frame this command answers.
        seq: u64,
        /// Host clock at send, ns.
        t_ns: u64,
        /// Voltage, V.
        u: f64,
        /// Host command counter (strictly increasing within a session).
        cmd_seq: u64,
        /// Bit 0: output enabled (0 → the plant outputs 0 V).
        flags: u8,
    },
    /// Session start.
    Hello {
        /// Session id chosen by the host.
        session: u64,
    },
    /// Session end.
    Bye {
        /// Session id.
        session: u64,
    },
}

/// Why a datagram was rejected.
#[derive(Debug, Error, PartialEq)]
pub enum DecodeError {
    /// Wrong size.
    #[error("datagram is {0} bytes; expected {PACKET_LEN}")]
    Length(usize),
    /// Wrong magic (another protocol, or another version of this one).
    #[error("datagram magic is {0:?}; expected {MAGIC:?} (protocol version {PROTOCOL_VERSION})")]
    Magic([u8; 4]),
    /// The tag does not verify (wrong key, tampered or forged datagram).
    #[error("datagram authentication tag does not verify (wrong key or forged datagram)")]
    BadTag,
    /// Unknown kind.
    #[error("datagram kind is {0}; expected 1 (sensor), 2 (command), 3 (hello) or 4 (bye)")]
    Kind(u8),
}

/// Authentication of datagrams: HMAC-SHA256 with a pre-shared key, or none.
///
/// Without a key the tag field must be all zeros: a keyed peer talking to an
/// unkeyed one is then rejected (counted) instead of half-working.
#[derive(Clone)]
pub struct Auth {
    // The keyed state, computed once; cloned per datagram (a stack copy, no
    // allocation) so the hot path never re-hashes the key.
    mac: Option<Hmac<Sha256>>,
}

impl std::fmt::Debug for Auth {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // Never print key material.
        f.write_str(if self.mac.is_some() {
            "Auth(HMAC-SHA256)"
        } else {
            "Auth(none)"
        })
    }
}

/// Why a key could not be loaded.
#[derive(Debug, Error)]
pub enum KeyError {
    /// The key file could not be read (missing, not a regular file, too large).
    #[error("--key: {0}")]
    Read(#[from] ReadError),
    /// Too short to be a real key.
    #[error("--key `{path}` holds {len} bytes after trimming whitespace; expected at least {MIN_KEY_BYTES} (e.g. `head -c 32 /dev/urandom | xxd -p -c 64 > {path}`)")]
    Short {
        /// The path given.
        path: String,
        /// Key length found, bytes.
        len: usize,
    },
}

impl Auth {
    /// No authentication (loopback only).
    pub fn none() -> Self {
        Auth { mac: None }
    }

    /// HMAC-SHA256 with `key` (at least [`MIN_KEY_BYTES`] bytes).
    pub fn with_key(key: &[u8]) -> Result<Self, KeyError> {
        if key.len() < MIN_KEY_BYTES {
            return Err(KeyError::Short {
                path: "(in memory)".into(),
                len: key.len(),
            });
        }
        // HMAC takes keys of any length; the error branch cannot happen.
        let mac = Hmac::<Sha256>::new_from_slice(key).map_err(|_| KeyError::Short {
            path: "(in memory)".into(),
            len: key.len(),
        })?;
        Ok(Auth { mac: Some(mac) })
    }

    /// The key in file `path`: its bytes, surrounding ASCII whitespace trimmed
    /// (a hex line written by `xxd -p` works as is).
    pub fn from_file(path: &Path) -> Result<Self, KeyError> {
        let bytes = read_capped(path, MAX_KEY_BYTES)?;
        if let Ok(m) = std::fs::metadata(path) {
            use std::os::unix::fs::PermissionsExt as _;
            if m.permissions().mode() & 0o077 != 0 {
                // Not refused (a CI secret may arrive with loose modes), but said.
                eprintln!(
                    "extender-rt: warning: --key `{}` is readable by other users (mode {:o}); expected chmod 600",
                    path.display(),
                    m.permissions().mode() & 0o777
                );
            }
        }
        let key = bytes.trim_ascii();
        if key.len() < MIN_KEY_BYTES {
            return Err(KeyError::Short {
                path: path.display().to_string(),
                len: key.len(),
            });
        }
        Self::with_key(key)
    }

    /// Whether datagrams are authenticated.
    pub fn is_keyed(&self) -> bool {
        self.mac.is_some()
    }

    fn seal(&self, b: &mut [u8; PACKET_LEN]) {
        match &self.mac {
            Some(mac) => {
                let tag = mac.clone().chain_update(&b[..SEALED_LEN]).finalize();
                b[SEALED_LEN..].copy_from_slice(&tag.into_bytes());
            }
            None => b[SEALED_LEN..].fill(0),
        }
    }

    fn verify(&self, b: &[u8]) -> Result<(), DecodeError> {
        match &self.mac {
            // verify_slice compares in constant time (subtle).
            Some(mac) => mac
                .clone()
                .chain_update(&b[..SEALED_LEN])
                .verify_slice(&b[SEALED_LEN..PACKET_LEN])
                .map_err(|_| DecodeError::BadTag),
            None if b[SEALED_LEN..PACKET_LEN].iter().all(|x| *x == 0) => Ok(()),
            None => Err(DecodeError::BadTag),
        }
    }
}

fn put_u64(b: &mut [u8; PACKET_LEN], at: usize, v: u64) {
    b[at..at + 8].copy_from_slice(&v.to_le_bytes());
}
fn put_f64(b: &mut [u8; PACKET_LEN], at: usize, v: f64) {
    b[at..at + 8].copy_from_slice(&v.to_le_bytes());
}
fn get_u64(b: &[u8], at: usize) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[at..at + 8]);
    u64::from_le_bytes(a)
}
fn get_f64(b: &[u8], at: usize) -> f64 {
    f64::from_bits(get_u64(b, at))
}

impl Packet {
    /// Encodes and seals into an 88-byte datagram (f64 bit patterns are sent as
    /// is, so NaN travels and is caught by the safety layer on the host).
    pub fn encode(&self, auth: &Auth) -> [u8; PACKET_LEN] {
        let mut b = [0u8; PACKET_LEN];
        b[..4].copy_from_slice(&MAGIC);
        match *self {
            Packet::Sensor {
                session,
                frame,
                status,
            } => {
                b[4] = Kind::Sensor as u8;
                put_u64(&mut b, 8, session);
                put_u64(&mut b, 16, frame.seq);
                put_u64(&mut b, 24, frame.t_ns);
                put_f64(&mut b, 32, frame.q);
                put_f64(&mut b, 40, frame.f_h);
                b[48..52].copy_from_slice(&status.to_le_bytes());
            }
            Packet::Command {
                session,
                seq,
                t_ns,
                u,
                cmd_seq,
                flags,
            } => {
                b[4] = Kind::Command as u8;
                b[5] = flags;
                put_u64(&mut b, 8, session);
                put_u64(&mut b, 16, seq);
                put_u64(&mut b, 24, t_ns);
                put_f64(&mut b, 32, u);
                put_u64(&mut b, 40, cmd_seq);
            }
            Packet::Hello { session } => {
                b[4] = Kind::Hello as u8;
                put_u64(&mut b, 8, session);
            }
            Packet::Bye { session } => {
                b[4] = Kind::Bye as u8;
                put_u64(&mut b, 8, session);
            }
        }
        auth.seal(&mut b);
        b
    }

    /// Verifies and decodes a datagram (the tag is checked before any field is read).
    pub fn decode(b: &[u8], auth: &Auth) -> Result<Packet, DecodeError> {
        if b.len() != PACKET_LEN {
            return Err(DecodeError::Length(b.len()));
        }
        let magic = [b[0], b[1], b[2], b[3]];
        if magic != MAGIC {
            return Err(DecodeError::Magic(magic));
        }
        auth.verify(b)?;
        let session = get_u64(b, 8);
        Ok(match b[4] {
            1 => Packet::Sensor {
                session,
                frame: SensorFrame {
                    seq: get_u64(b, 16),
                    t_ns: get_u64(b, 24),
                    q: get_f64(b, 32),
                    f_h: get_f64(b, 40),
                },
                status: u32::from_le_bytes([b[48], b[49], b[50], b[51]]),
            },
            2 => Packet::Command {
                session,
                seq: get_u64(b, 16),
                t_ns: get_u64(b, 24),
                u: get_f64(b, 32),
                cmd_seq: get_u64(b, 40),
                flags: b[5],
            },
            3 => Packet::Hello { session },
            4 => Packet::Bye { session },
            k => return Err(DecodeError::Kind(k)),
        })
    }
}

/// What a [`SeqWindow`] says about one sequence number.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeqVerdict {
    /// Newer than the last accepted, within the window: accept.
    Fresh,
    /// Not newer than the last accepted (duplicate, reordered or replayed): ignore.
    Stale,
    /// Beyond the allowed jump: ignore (a forged or corrupted number).
    OutOfWindow,
    /// The [`RESYNC_RUN`]-th consecutive in-order number beyond the window: accept
    /// and continue from it (the sender really did jump, e.g. after a long outage).
    Resync,
}

/// Replay protection for one direction of a session: sequence numbers must
/// increase by at most `max_jump` at a time. A run of [`RESYNC_RUN`]
/// consecutive numbers beyond the window resyncs, so one bad number (seq
/// 2^64−1) never locks the receiver out. Only forward: a backward resync would
/// let a recorded run of old datagrams be replayed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SeqWindow {
    last: Option<u64>,
    max_jump: u64,
    run: Option<(u64, u32)>,
}

impl SeqWindow {
    /// A window accepting jumps of at most `max_jump` (≥ 1).
    pub fn new(max_jump: u64) -> Self {
        SeqWindow {
            last: None,
            max_jump: max_jump.max(1),
            run: None,
        }
    }

    /// The last accepted number.
    pub fn last(&self) -> Option<u64> {
        self.last
    }

    /// Whether `seq` would be accepted, without changing the window.
    pub fn peek(&self, seq: u64) -> SeqVerdict {
        match self.last {
            None => SeqVerdict::Fresh,
            Some(l) if seq <= l => SeqVerdict::Stale,
            Some(l) if seq - l <= self.max_jump => SeqVerdict::Fresh,
            Some(_) => match self.run {
                Some((prev, n)) if seq == prev.wrapping_add(1) && n + 1 >= RESYNC_RUN => {
                    SeqVerdict::Resync
                }
                _ => SeqVerdict::OutOfWindow,
            },
        }
    }

    /// Classifies `seq` and updates the window (accepting Fresh and Resync).
    pub fn check(&mut self, seq: u64) -> SeqVerdict {
        let v = self.peek(seq);
        match v {
            SeqVerdict::Fresh | SeqVerdict::Resync => {
                self.last = Some(seq);
                self.run = None;
            }
            SeqVerdict::OutOfWindow => {
                self.run = match self.run {
                    Some((prev, n)) if seq == prev.wrapping_add(1) => Some((seq, n + 1)),
                    _ => Some((seq, 1)),
                };
            }
            SeqVerdict::Stale => {}
        }
        v
    }
}

/// Why the plant side failed while a run was on. Latched in [`UdpIo`]: every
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

/// Why the host could not start a session.
#[derive(Debug, Error)]
pub enum ConnectError {
    /// Off loopback without a key.
    #[error("--plant is {0}, not a loopback address; expected --key FILE (HMAC-SHA256 authentication is required off loopback)")]
    Unauthenticated(SocketAddr),
    /// No answer to the hellos.
    #[error("the plant at {peer} did not answer {attempts} hello(s) within {waited_ms} ms ({bad} datagrams rejected; check the address, that plant-server runs, and that both sides use the same --key)")]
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
    /// The session id could not be drawn from the OS.
    #[error("cannot draw a random session id from the OS: {0}")]
    Random(String),
    /// A socket operation failed.
    #[error(transparent)]
    Io(#[from] IoError),
}

fn sock_err(op: impl Into<String>) -> impl FnOnce(std::io::Error) -> IoError {
    let op = op.into();
    move |source| IoError::Socket { op, source }
}

/// Waits until `sock` is readable or `timeout_ns` passes; true if readable.
fn wait_readable(sock: &UdpSocket, timeout_ns: u64) -> bool {
    let mut pfd = libc::pollfd {
        fd: sock.as_raw_fd(),
        events: libc::POLLIN,
        revents: 0,
    };
    let ms = timeout_ns.div_ceil(1_000_000).min(i32::MAX as u64) as libc::c_int;
    // SAFETY: one valid pollfd for the duration of the call.
    let rc = unsafe { libc::poll(&mut pfd, 1, ms) };
    rc > 0 && (pfd.revents & libc::POLLIN) != 0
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
    /// Hellos sent (1 + retries).
    pub hellos: u64,
    /// Frames with the status fault bit.
    pub plant_fault_frames: u64,
    /// Valid frames accepted.
    pub frames: u64,
}

/// The host side: the runtime's [`PlantIo`] over UDP.
#[derive(Debug)]
pub struct UdpIo {
    sock: UdpSocket,
    peer: SocketAddr,
    cfg: UdpConfig,
    session: u64,
    window: SeqWindow,
    cmd_seq: u64,
    pending: Option<SensorFrame>,
    last_frame_ns: u64,
    failure: Option<PlantFailure>,
    stats: UdpStats,
}

impl UdpIo {
    /// Connects to the plant at `peer`, draws a session id and says hello,
    /// retrying up to `cfg.hello_attempts` times; returns once the plant's
    /// first frame of this session has arrived (the first [`PlantIo::read`]
    /// returns it). Off loopback a key is required.
    pub fn connect(peer: SocketAddr, cfg: UdpConfig) -> Result<Self, ConnectError> {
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
            session: random_session_id()?,
            cmd_seq: 0,
            pending: None,
            last_frame_ns: 0,
            failure: None,
            stats: UdpStats::default(),
        };
        io.handshake()?;
        Ok(io)
    }

    fn handshake(&mut self) -> Result<(), ConnectError> {
        let t0 = now_ns();
        let interval = self.cfg.hello_interval.as_nanos().max(1) as u64;
        for _ in 0..self.cfg.hello_attempts.max(1) {
            self.send(&Packet::Hello {
                session: self.session,
            })?;
            self.stats.hellos += 1;
            let deadline = now_ns() + interval;
            loop {
                if let Some(f) = self.drain()? {
                    self.pending = Some(f);
                    return Ok(());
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

    fn send(&self, p: &Packet) -> Result<(), IoError> {
        match self.sock.send(&p.encode(&self.cfg.auth)) {
            Ok(_) => Ok(()),
            // Nothing listening yet (ICMP port unreachable) is not fatal on UDP:
            // the hello retries and the watchdog notice missing frames.
            Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => Ok(()),
            Err(e) => Err(sock_err(format!("send to {}", self.peer))(e)),
        }
    }

    /// Drains the socket; returns the newest accepted frame, if any.
    fn drain(&mut self) -> Result<Option<SensorFrame>, IoError> {
        let mut buf = [0u8; 128];
        let mut newest: Option<SensorFrame> = None;
        loop {
            let n = match self.sock.recv(&mut buf) {
                Ok(n) => n,
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => break,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(sock_err(format!("receive from {}", self.peer))(e)),
            };
            match Packet::decode(&buf[..n], &self.cfg.auth) {
                Ok(Packet::Sensor {
                    session,
                    frame,
                    status,
                }) => {
                    if session != self.session {
                        self.stats.wrong_session += 1;
                        continue;
                    }
                    match self.window.check(frame.seq) {
                        SeqVerdict::Stale => {
                            self.stats.stale += 1;
                            continue;
                        }
                        SeqVerdict::OutOfWindow => {
                            self.stats.out_of_window += 1;
                            continue;
                        }
                        SeqVerdict::Resync => self.stats.resyncs += 1,
                        SeqVerdict::Fresh => {}
                    }
                    self.stats.frames += 1;
                    self.last_frame_ns = now_ns();
                    if status & STATUS_FAULT != 0 {
                        self.stats.plant_fault_frames += 1;
                        if self.failure.is_none() {
                            self.failure = Some(PlantFailure::StatusFault {
                                status,
                                seq: frame.seq,
                            });
                        }
                    }
                    // The window only accepts increasing numbers: the last accepted is the newest.
                    newest = Some(frame);
                }
                Err(DecodeError::BadTag) => self.stats.bad_auth += 1,
                _ => self.stats.bad_datagrams += 1,
            }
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

impl PlantIo for UdpIo {
    fn read(&mut self) -> Result<Option<SensorFrame>, IoError> {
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

/// Impairments and settings of the plant server.
#[derive(Debug, Clone)]
pub struct ServeOptions {
    /// Probability that a frame is not sent.
    pub drop_prob: f64,
    /// Delay of every frame, ns.
    pub delay_ns: u64,
    /// Seed of the drop decisions.
    pub seed: u64,
    /// Stop answering after this many commands in a session (watchdog tests).
    pub silence_after: Option<u64>,
    /// Set the status fault bit in frames after this many commands (fault tests).
    pub fault_after: Option<u64>,
    /// Exit after the first session ends (Bye).
    pub once: bool,
    /// Authentication (required off loopback).
    pub auth: Auth,
    /// A session with no accepted command (or hello) for this long may be taken
    /// over by a new hello, ns.
    pub session_timeout_ns: u64,
    /// Largest accepted forward jump of the command counter.
    pub max_seq_jump: u64,
}

impl Default for ServeOptions {
    fn default() -> Self {
        ServeOptions {
            drop_prob: 0.0,
            delay_ns: 0,
            seed: 11,
            silence_after: None,
            fault_after: None,
            once: false,
            auth: Auth::none(),
            session_timeout_ns: 1_000_000_000,
            max_seq_jump: MAX_SEQ_JUMP,
        }
    }
}

/// Why the server could not run.
#[derive(Debug, Error)]
pub enum ServeError {
    /// Off loopback without a key.
    #[error("--listen is {0}, not a loopback address (127.0.0.0/8 or ::1); expected a loopback address, or --key FILE to serve off loopback with HMAC-SHA256 authentication")]
    NotLoopback(SocketAddr),
    /// The simulator settings were rejected.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// A socket operation failed.
    #[error(transparent)]
    Io(#[from] IoError),
}

/// What a server run did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ServeStats {
    /// Sessions started (accepted hellos).
    pub sessions: u64,
    /// Commands applied.
    pub commands: u64,
    /// Frames sent.
    pub sent: u64,
    /// Frames dropped on purpose.
    pub dropped: u64,
    /// Datagrams that failed to decode (length, magic, kind, or a sensor frame).
    pub bad: u64,
    /// Datagrams whose authentication tag did not verify.
    pub bad_auth: u64,
    /// Hellos refused because another session is live.
    pub hello_refused: u64,
    /// Commands or byes with another session id or from another address.
    pub wrong_session: u64,
    /// Duplicate or old commands (ignored).
    pub stale: u64,
    /// Commands whose counter jumped beyond the window (ignored).
    pub out_of_window: u64,
}

/// Binds the server socket; returns it with its actual address. Off loopback
/// only with authentication (`keyed`).
pub fn bind_server(listen: SocketAddr, keyed: bool) -> Result<(UdpSocket, SocketAddr), ServeError> {
    if !listen.ip().is_loopback() && !keyed {
        return Err(ServeError::NotLoopback(listen));
    }
    let sock = UdpSocket::bind(listen).map_err(sock_err(format!("bind {listen}")))?;
    let local = sock.local_addr().map_err(sock_err("local address"))?;
    sock.set_nonblocking(true)
        .map_err(sock_err("set non-blocking"))?;
    Ok((sock, local))
}

/// The live session of the server.
#[derive(Debug, Clone, Copy)]
struct Session {
    id: u64,
    addr: SocketAddr,
    cmds: SeqWindow,
    applied: u64,
    heard_ns: u64,
}

/// Serves the simulator `cfg` on `sock` until `stop` (or the first session's
/// end with `once`). Lock-step: every accepted command advances one period.
pub fn serve(
    sock: &UdpSocket,
    cfg: &ExtenderSimConfig,
    opts: &ServeOptions,
    stop: &AtomicBool,
) -> Result<ServeStats, ServeError> {
    let mut sim = Simulator::new(cfg.clone())?;
    let mut rng = XorShift64::new(opts.seed);
    let mut session: Option<Session> = None;
    let mut stats = ServeStats::default();
    // (send at ns, datagram): preallocated for a second of frames in flight.
    let mut queue: VecDeque<(u64, [u8; PACKET_LEN])> = VecDeque::with_capacity(1024);
    let mut buf = [0u8; 128];
    let mut enqueue = |sim: &Simulator,
                       s: &Session,
                       queue: &mut VecDeque<(u64, [u8; PACKET_LEN])>,
                       stats: &mut ServeStats| {
        if opts.drop_prob > 0.0 && rng.uniform() < opts.drop_prob {
            stats.dropped += 1;
            return;
        }
        let faulted = opts.fault_after.is_some_and(|n| s.applied >= n);
        let p = Packet::Sensor {
            session: s.id,
            frame: sim.frame(),
            status: if faulted { STATUS_FAULT } else { 0 },
        };
        queue.push_back((now_ns() + opts.delay_ns, p.encode(&opts.auth)));
    };
    while !stop.load(Ordering::Relaxed) {
        // Send what is due.
        let now = now_ns();
        while let Some((at, _)) = queue.front() {
            if *at > now {
                break;
            }
            if let (Some((_, d)), Some(s)) = (queue.pop_front(), session) {
                if sock.send_to(&d, s.addr).is_ok() {
                    stats.sent += 1;
                }
            }
        }
        let timeout = queue
            .front()
            .map_or(1_000_000, |(at, _)| at.saturating_sub(now).min(1_000_000));
        if !wait_readable(sock, timeout.max(1)) {
            continue;
        }
        loop {
            let (n, from) = match sock.recv_from(&mut buf) {
                Ok(x) => x,
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => break,
                Err(e) => return Err(sock_err("receive")(e).into()),
            };
            let now = now_ns();
            let packet = match Packet::decode(&buf[..n], &opts.auth) {
                Ok(p) => p,
                Err(DecodeError::BadTag) => {
                    stats.bad_auth += 1;
                    continue;
                }
                Err(_) => {
                    stats.bad += 1;
                    continue;
                }
            };
            // Is this datagram from the live session (same id, same address)?
            let ours = |id: u64| session.is_some_and(|s| s.id == id && s.addr == from);
            match packet {
                Packet::Hello { session: id } => {
                    if ours(id) {
                        // A retried hello (the answer was lost): answer again
                        // while nothing has been applied; never reset a live run.
                        let Some(s) = session else { continue };
                        if s.applied == 0 {
                            queue.clear();
                            enqueue(&sim, &s, &mut queue, &mut stats);
                        }
                        continue;
                    }
                    let live = session
                        .is_some_and(|s| now.saturating_sub(s.heard_ns) < opts.session_timeout_ns);
                    if live {
                        stats.hello_refused += 1;
                        continue;
                    }
                    sim = Simulator::new(cfg.clone())?;
                    let s = Session {
                        id,
                        addr: from,
                        cmds: SeqWindow::new(opts.max_seq_jump),
                        applied: 0,
                        heard_ns: now,
                    };
                    session = Some(s);
                    queue.clear();
                    stats.sessions += 1;
                    enqueue(&sim, &s, &mut queue, &mut stats);
                }
                Packet::Command {
                    session: id,
                    u,
                    cmd_seq,
                    flags,
                    ..
                } if ours(id) => {
                    let Some(s) = session.as_mut() else { continue };
                    match s.cmds.check(cmd_seq) {
                        SeqVerdict::Stale => {
                            stats.stale += 1;
                            continue;
                        }
                        SeqVerdict::OutOfWindow => {
                            stats.out_of_window += 1;
                            continue;
                        }
                        SeqVerdict::Fresh | SeqVerdict::Resync => {}
                    }
                    s.heard_ns = now;
                    if opts.silence_after.is_some_and(|n| s.applied >= n) {
                        continue;
                    }
                    sim.step(if flags & 1 == 1 { u } else { 0.0 });
                    s.applied += 1;
                    stats.commands += 1;
                    let s = *s;
                    enqueue(&sim, &s, &mut queue, &mut stats);
                }
                Packet::Bye { session: id } if ours(id) => {
                    session = None;
                    queue.clear();
                    if opts.once {
                        return Ok(stats);
                    }
                }
                Packet::Command { .. } | Packet::Bye { .. } => stats.wrong_session += 1,
                Packet::Sensor { .. } => stats.bad += 1,
            }
        }
    }
    Ok(stats)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::{Environment, HumanProfile};

    #[test]
    fn packets_round_trip_bit_exactly() {
        let auth = Auth::none();
        let f = SensorFrame {
            seq: 0x0102_0304_0506_0708,
            t_ns: 42,
            q: -0.125,
            f_h: f64::NAN,
        };
        let b = Packet::Sensor {
            session: 7,
            frame: f,
            status: 3,
        }
        .encode(&auth);
        // Little-endian: the low byte of seq comes first, at offset 16.
        assert_eq!(&b[..5], b"EXT2\x01");
        assert_eq!(b[16], 0x08);
        assert_eq!(&b[32..40], &(-0.125f64).to_le_bytes());
        match Packet::decode(&b, &auth).unwrap() {
            Packet::Sensor {
                session,
                frame,
                status,
            } => {
                assert_eq!(
                    (session, frame.seq, frame.t_ns, frame.q, status),
                    (7, f.seq, 42, -0.125, 3)
                );
                assert!(frame.f_h.is_nan());
            }
            p => panic!("{p:?}"),
        }
        let c = Packet::Command {
            session: 9,
            seq: 9,
            t_ns: 1,
            u: 2.5,
            cmd_seq: 10,
            flags: 1,
        };
        assert_eq!(Packet::decode(&c.encode(&auth), &auth).unwrap(), c);
        assert_eq!(
            Packet::decode(&b[..40], &auth).unwrap_err(),
            DecodeError::Length(40)
        );
        let mut bad = b;
        bad[4] = 9;
        assert_eq!(
            Packet::decode(&bad, &auth).unwrap_err(),
            DecodeError::Kind(9)
        );
    }

    /// The tag is RFC 2104 HMAC-SHA256 over bytes 0..56, checked against an
    /// independent reference: RFC 4231 test case 2 through the same `Auth`
    /// primitive, then a one-bit change anywhere in the datagram fails it.
    #[test]
    fn tag_is_hmac_sha256_and_any_bit_flip_fails() {
        // RFC 4231 case 2 with a 32-byte key would not be the RFC's vector, so
        // check the primitive itself on the RFC's key and data first.
        let mut mac = Hmac::<Sha256>::new_from_slice(b"Jefe").unwrap();
        mac.update(b"what do ya want for nothing?");
        let want = "5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843";
        let got: String = mac
            .finalize()
            .into_bytes()
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect();
        assert_eq!(got, want);

        let auth = Auth::with_key(&[0x42; 32]).unwrap();
        let p = Packet::Command {
            session: 5,
            seq: 1,
            t_ns: 2,
            u: 3.0,
            cmd_seq: 4,
            flags: 1,
        };
        let b = p.encode(&auth);
        let mut m = Hmac::<Sha256>::new_from_slice(&[0x42; 32]).unwrap();
        m.update(&b[..SEALED_LEN]);
        assert_eq!(&b[SEALED_LEN..], &m.finalize().into_bytes()[..]);
        assert_eq!(Packet::decode(&b, &auth).unwrap(), p);
        for bit in 0..PACKET_LEN * 8 {
            let mut x = b;
            x[bit / 8] ^= 1 << (bit % 8);
            assert!(Packet::decode(&x, &auth).is_err(), "bit {bit}");
        }
        // An unkeyed receiver refuses a keyed datagram, and the other way round.
        assert_eq!(
            Packet::decode(&b, &Auth::none()).unwrap_err(),
            DecodeError::BadTag
        );
        assert_eq!(
            Packet::decode(&p.encode(&Auth::none()), &auth).unwrap_err(),
            DecodeError::BadTag
        );
        assert!(Auth::with_key(&[1; 31]).is_err());
    }

    #[test]
    fn seq_window_bounds_jumps_and_resyncs_forward_only() {
        let mut w = SeqWindow::new(1000);
        assert_eq!(w.check(5), SeqVerdict::Fresh);
        assert_eq!(w.check(5), SeqVerdict::Stale);
        assert_eq!(w.check(4), SeqVerdict::Stale);
        assert_eq!(w.check(u64::MAX), SeqVerdict::OutOfWindow);
        assert_eq!(
            w.check(6),
            SeqVerdict::Fresh,
            "one bad number locks nothing out"
        );
        assert_eq!(w.check(1006), SeqVerdict::Fresh);
        assert_eq!(w.check(2007), SeqVerdict::OutOfWindow);
        // A real jump: three in-order numbers beyond the window resync.
        assert_eq!(w.check(50_000), SeqVerdict::OutOfWindow);
        assert_eq!(w.check(50_001), SeqVerdict::OutOfWindow);
        assert_eq!(w.check(50_002), SeqVerdict::Resync);
        assert_eq!(w.last(), Some(50_002));
        assert_eq!(w.check(50_003), SeqVerdict::Fresh);
        // An interleaved good frame restarts the run.
        let mut w = SeqWindow::new(10);
        w.check(0);
        assert_eq!(w.check(100), SeqVerdict::OutOfWindow);
        assert_eq!(w.check(1), SeqVerdict::Fresh);
        assert_eq!(w.check(101), SeqVerdict::OutOfWindow);
        assert_eq!(w.check(102), SeqVerdict::OutOfWindow);
        assert_eq!(w.check(103), SeqVerdict::Resync);
    }

    /// The example datagram of docs/udp-protocol.md, byte for byte.
    #[test]
    fn documented_example() {
        let f = SensorFrame {
            seq: 1,
            t_ns: 1_000_000,
            q: 0.5,
            f_h: -2.0,
        };
        let doc = "45 58 54 32 01 00 00 00  ef cd ab 89 67 45 23 01 \
                   01 00 00 00 00 00 00 00  40 42 0f 00 00 00 00 00 \
                   00 00 00 00 00 00 e0 3f  00 00 00 00 00 00 00 c0 \
                   00 00 00 00 00 00 00 00";
        let want: Vec<u8> = doc
            .split_whitespace()
            .map(|h| u8::from_str_radix(h, 16).unwrap())
            .collect();
        let b = Packet::Sensor {
            session: 0x0123_4567_89ab_cdef,
            frame: f,
            status: 0,
        }
        .encode(&Auth::none());
        assert_eq!(b[..SEALED_LEN].to_vec(), want);
        assert!(b[SEALED_LEN..].iter().all(|x| *x == 0));
    }

    #[test]
    fn non_loopback_needs_a_key() {
        let e = bind_server("0.0.0.0:0".parse().unwrap(), false).unwrap_err();
        assert!(e
            .to_string()
            .starts_with("--listen is 0.0.0.0:0, not a loopback address"));
        let e = UdpIo::connect("192.0.2.1:9".parse().unwrap(), UdpConfig::default()).unwrap_err();
        assert!(matches!(e, ConnectError::Unauthenticated(_)), "{e}");
    }

    fn spring_cfg() -> ExtenderSimConfig {
        ExtenderSimConfig {
            env: Environment::Spring {
                k: 4000.0,
                c: 0.0,
                x0: 0.0,
            },
            profile: HumanProfile::Sine {
                amp: 10.0,
                omega: 6.0,
            },
            noise_std: 0.5,
            ..Default::default()
        }
    }

    /// Lock-step over loopback reproduces the in-process simulator bit for bit,
    /// with and without a key.
    #[test]
    fn loopback_lockstep_matches_in_process() {
        for auth in [
            Auth::none(),
            Auth::with_key(b"0123456789abcdef0123456789abcdef").unwrap(),
        ] {
            let cfg = spring_cfg();
            let (sock, addr) = bind_server("127.0.0.1:0".parse().unwrap(), false).unwrap();
            let stop = std::sync::Arc::new(AtomicBool::new(false));
            let (c2, s2, a2) = (cfg.clone(), stop.clone(), auth.clone());
            let server = std::thread::spawn(move || {
                let opts = ServeOptions {
                    once: true,
                    auth: a2,
                    ..Default::default()
                };
                serve(&sock, &c2, &opts, &s2).unwrap()
            });
            let ucfg = UdpConfig {
                wait: Duration::from_millis(500),
                auth,
                ..Default::default()
            };
            let mut io = UdpIo::connect(addr, ucfg).unwrap();
            let mut sim = Simulator::new(cfg).unwrap();
            for k in 0..300 {
                let f = io.read().unwrap().expect("frame");
                assert_eq!(f, sim.frame(), "sample {k}");
                let u = 0.5 * (k as f64 * 0.05).sin();
                io.write(u, f.seq).unwrap();
                sim.step(u);
            }
            assert_eq!(io.stats().frames, 300);
            drop(io);
            let stats = server.join().unwrap();
            assert_eq!((stats.sessions, stats.commands), (1, 300));
        }
    }
}
