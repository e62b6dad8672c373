//! The datagrams of protocol version 4 (little-endian), their HMAC-SHA256 seal, the
//! plant's stateless hello cookies and the sequence window that rejects replays
//! (`docs/udp-protocol.md`). Pure data: no sockets here.
//!
//! Version 4 carries n joints: every datagram names its [`Shape`] (joints and
//! handle-force channels, bytes 6 and 7), the hello the host's and the challenge the
//! plant's, so a host and a plant of different joint counts refuse each other with a
//! clear error at the handshake. Sensor frames and commands are sized by the shape
//! ([`Shape::packet_len`]); hello, challenge and bye are 88 bytes whatever the shape.
//! The one-joint extender's shape (1 joint, 1 force) keeps version 3's 88-byte layout
//! field for field (only the magic and bytes 6-7 differ).

use crate::bounded_read::{read_capped, ReadError};
use crate::io::SensorFrame;
use hmac::{Hmac, Mac};
use sha2::Sha256;
use std::net::SocketAddr;
use std::path::Path;
use thiserror::Error;

/// Size of a hello, challenge and bye, and of the one-joint shape's frames and
/// commands, bytes (the largest datagram: [`MAX_PACKET_LEN`]).
pub const PACKET_LEN: usize = 88;
/// Bytes covered by the tag in an 88-byte datagram (everything before it).
pub const SEALED_LEN: usize = 56;
/// The most joints a datagram carries.
pub const MAX_JOINTS: usize = 6;
/// The most handle-force channels a datagram carries (f_x, f_z, m_θ).
pub const MAX_FORCES: usize = 3;
/// The largest datagram, bytes ([`MAX_JOINTS`] joints, [`MAX_FORCES`] forces).
pub const MAX_PACKET_LEN: usize = 72 + 8 * (MAX_JOINTS + MAX_FORCES);

/// What the frames of a session carry: `joints` angles in and torques (or the
/// one-joint voltage) out, `forces` handle-force channels in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shape {
    /// Joints, 1..=[`MAX_JOINTS`].
    pub joints: u8,
    /// Handle-force channels, 1..=[`MAX_FORCES`].
    pub forces: u8,
}

impl Shape {
    /// The one-joint extender: one link angle, one grip force, one voltage.
    pub const ONE: Shape = Shape {
        joints: 1,
        forces: 1,
    };

    /// An n-joint arm: n angles, the handle's (f_x, f_z, m_θ), n joint torques.
    pub fn arm(joints: usize) -> Option<Shape> {
        let s = Shape {
            joints: u8::try_from(joints).ok()?,
            forces: 3,
        };
        s.is_valid().then_some(s)
    }

    /// Whether the counts are within 1..=[`MAX_JOINTS`] and 1..=[`MAX_FORCES`].
    pub fn is_valid(self) -> bool {
        (1..=MAX_JOINTS as u8).contains(&self.joints)
            && (1..=MAX_FORCES as u8).contains(&self.forces)
    }

    /// The bytes a sensor frame or command of this shape covers with its tag:
    /// a 32-byte header, joints + forces reals, an 8-byte trailer.
    pub fn sealed_len(self) -> usize {
        32 + 8 * (self.joints as usize + self.forces as usize) + 8
    }

    /// The length of a sensor frame or command of this shape, bytes (88 for [`Shape::ONE`]).
    pub fn packet_len(self) -> usize {
        self.sealed_len() + TAG_LEN
    }
}

impl std::fmt::Display for Shape {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} joint(s), {} force channel(s)",
            self.joints, self.forces
        )
    }
}
/// HMAC-SHA256 tag length, bytes.
pub const TAG_LEN: usize = 32;
/// Magic at offset 0 of every datagram: `EXT` and the protocol version.
pub const MAGIC: [u8; 4] = *b"EXT4";
/// Protocol version (the last byte of [`MAGIC`]).
pub const PROTOCOL_VERSION: u8 = 4;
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
/// Length of a hello cookie, bytes (offsets 16..32 of a hello or challenge).
pub const COOKIE_LEN: usize = 16;
/// A hello cookie; all zeros in the host's first hello of an attempt.
pub type Cookie = [u8; COOKIE_LEN];
/// The plant's cookie secret rotates every this many ns; a cookie is accepted in
/// the period it was made and the next one (so it lives 1 to 2 s).
pub const COOKIE_PERIOD_NS: u64 = 1_000_000_000;

/// Datagram kinds (byte 4).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Kind {
    /// Plant → host: a sensor frame.
    Sensor = 1,
    /// Host → plant: a voltage command.
    Command = 2,
    /// Host → plant: ask for a cookie (cookie zero), or start a session with the
    /// cookie the plant gave (the server resets and sends frame 0).
    Hello = 3,
    /// Host → plant: end of session (the server outputs 0 V).
    Bye = 4,
    /// Plant → host: the answer to a cookie-less hello, with the cookie.
    Challenge = 5,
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
    /// An n-joint arm's sensor frame ([`Shape::arm`]); `status` as in [`Packet::Sensor`].
    ArmSensor {
        /// Session id.
        session: u64,
        /// The frame.
        frame: ArmWireFrame,
        /// Plant status bits.
        status: u32,
    },
    /// An n-joint arm's command: joint torques `tau` (N m, the first `joints` used).
    ArmCommand {
        /// Session id.
        session: u64,
        /// Joints (the shape's).
        joints: u8,
        /// Sequence number of the frame this command answers.
        seq: u64,
        /// Host clock at send, ns.
        t_ns: u64,
        /// Joint torques, N m.
        tau: [f64; MAX_JOINTS],
        /// Host command counter (strictly increasing within a session).
        cmd_seq: u64,
        /// Bit 0: output enabled (0 → the plant applies no torque beyond its own).
        flags: u8,
    },
    /// Session start: without a cookie (all zeros) it asks for a [`Packet::Challenge`];
    /// with the challenge's cookie it starts the session.
    Hello {
        /// Session id chosen by the host.
        session: u64,
        /// The plant's cookie for this session id and the host's address, or zeros.
        cookie: Cookie,
        /// The host's shape (the plant refuses another).
        shape: Shape,
    },
    /// The plant's answer to a cookie-less hello (it keeps no state for it).
    Challenge {
        /// The session id of the hello.
        session: u64,
        /// MAC of the host's address, the session id and the time period under
        /// the plant's secret (see [`CookieJar`]); all zeros when the plant refuses
        /// the hello's shape.
        cookie: Cookie,
        /// The plant's shape.
        shape: Shape,
    },
    /// Session end.
    Bye {
        /// Session id.
        session: u64,
    },
}

/// An n-joint arm's sensor frame on the wire.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmWireFrame {
    /// Joints (the shape's).
    pub joints: u8,
    /// Sequence number, increasing by one per plant period.
    pub seq: u64,
    /// Plant-side timestamp, ns.
    pub t_ns: u64,
    /// Joint angles, rad (the first `joints` used).
    pub q: [f64; MAX_JOINTS],
    /// The handle force (f_x, f_z, m_θ): N, N, N m.
    pub f_h: [f64; MAX_FORCES],
}

/// Why a datagram was rejected.
#[derive(Debug, Error, PartialEq)]
pub enum DecodeError {
    /// Wrong size.
    #[error("datagram is {0} bytes; expected {PACKET_LEN} (or its shape's frame length)")]
    Length(usize),
    /// Bytes 6-7 name no shape this side can carry.
    #[error("datagram shape is {0} joint(s), {1} force channel(s); expected 1..=6 joints and 1 (the one-joint extender) or 3 (an arm's handle) force channels")]
    Shape(u8, u8),
    /// Wrong magic (another protocol).
    #[error("datagram magic is {0:?}; expected {MAGIC:?} (protocol version {PROTOCOL_VERSION})")]
    Magic([u8; 4]),
    /// `EXT` and another version: a peer of an older (or newer) extender-rt.
    #[error("the peer speaks extender-rt UDP protocol version {0}; this side speaks version {PROTOCOL_VERSION} (run the same extender-rt on both sides)")]
    Version(u8),
    /// The tag does not verify (wrong key, tampered or forged datagram).
    #[error("datagram authentication tag does not verify (wrong key or forged datagram)")]
    BadTag,
    /// Unknown kind.
    #[error("datagram kind is {0}; expected 1 (sensor), 2 (command), 3 (hello), 4 (bye) or 5 (challenge)")]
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

    /// Seals `b` (a whole datagram): the tag over everything before its last 32 bytes.
    fn seal(&self, b: &mut [u8]) {
        let sealed = b.len() - TAG_LEN;
        match &self.mac {
            Some(mac) => {
                let tag = mac.clone().chain_update(&b[..sealed]).finalize();
                b[sealed..].copy_from_slice(&tag.into_bytes());
            }
            None => b[sealed..].fill(0),
        }
    }

    fn verify(&self, b: &[u8]) -> Result<(), DecodeError> {
        let sealed = b.len() - TAG_LEN;
        match &self.mac {
            // verify_slice compares in constant time (subtle).
            Some(mac) => mac
                .clone()
                .chain_update(&b[..sealed])
                .verify_slice(&b[sealed..])
                .map_err(|_| DecodeError::BadTag),
            None if b[sealed..].iter().all(|x| *x == 0) => Ok(()),
            None => Err(DecodeError::BadTag),
        }
    }
}

fn put_u64(b: &mut [u8], at: usize, v: u64) {
    b[at..at + 8].copy_from_slice(&v.to_le_bytes());
}
fn put_f64(b: &mut [u8], at: usize, v: f64) {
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
fn get_cookie(b: &[u8]) -> Cookie {
    let mut c = [0u8; COOKIE_LEN];
    c.copy_from_slice(&b[16..16 + COOKIE_LEN]);
    c
}

/// The plant's hello cookies: stateless, like DTLS's HelloVerifyRequest. A
/// cookie is HMAC-SHA256 (truncated to [`COOKIE_LEN`] bytes) under a random
/// secret drawn at start, over the time period, the host's address and the
/// session id. It proves that the hello's sender receives datagrams at its
/// address and asked within the last 1-2 s, so a recorded hello is worthless
/// from another address and, after 2 s, from any. The plant keeps no state
/// per cookie-less hello: a hello flood costs it one MAC per datagram.
pub struct CookieJar {
    mac: Hmac<Sha256>,
}

impl std::fmt::Debug for CookieJar {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("CookieJar")
    }
}

impl CookieJar {
    /// A jar with a fresh secret from the OS CSPRNG.
    pub fn random() -> Result<Self, getrandom::Error> {
        let mut secret = [0u8; 32];
        getrandom::fill(&mut secret)?;
        Ok(Self::with_secret(&secret))
    }

    /// A jar with a given secret (tests).
    pub fn with_secret(secret: &[u8; 32]) -> Self {
        // HMAC takes keys of any length: the error branch cannot happen.
        let mac = Hmac::<Sha256>::new_from_slice(secret).unwrap_or_else(|_| unreachable!());
        CookieJar { mac }
    }

    fn make_in(&self, period: u64, from: SocketAddr, session: u64) -> Cookie {
        let mut m = self.mac.clone();
        m.update(&period.to_le_bytes());
        match from {
            SocketAddr::V4(a) => m.update(&a.ip().octets()),
            SocketAddr::V6(a) => m.update(&a.ip().octets()),
        }
        m.update(&from.port().to_le_bytes());
        m.update(&session.to_le_bytes());
        let tag = m.finalize().into_bytes();
        let mut c = [0u8; COOKIE_LEN];
        c.copy_from_slice(&tag[..COOKIE_LEN]);
        c
    }

    /// The cookie for a hello of `session` from `from` at time `now_ns`.
    pub fn make(&self, now_ns: u64, from: SocketAddr, session: u64) -> Cookie {
        self.make_in(now_ns / COOKIE_PERIOD_NS, from, session)
    }

    /// Whether `cookie` was made for `session` and `from` in this period or the
    /// previous one (compared in constant time).
    pub fn verify(&self, now_ns: u64, from: SocketAddr, session: u64, cookie: &Cookie) -> bool {
        if *cookie == [0; COOKIE_LEN] {
            return false;
        }
        let p = now_ns / COOKIE_PERIOD_NS;
        // Constant time: every byte of both candidates is compared.
        let differs = |q: u64| {
            let want = self.make_in(q, from, session);
            want.iter()
                .zip(cookie)
                .fold(0u8, |acc, (a, b)| acc | (a ^ b))
                != 0
        };
        let (now, before) = (differs(p), differs(p.saturating_sub(1)));
        !(now & before)
    }
}

/// A datagram as encoded: up to [`MAX_PACKET_LEN`] bytes, on the stack (no allocation).
#[derive(Clone, Copy)]
pub struct Datagram {
    buf: [u8; MAX_PACKET_LEN],
    len: usize,
}

impl std::fmt::Debug for Datagram {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Datagram({} bytes)", self.len)
    }
}

impl std::ops::Deref for Datagram {
    type Target = [u8];
    fn deref(&self) -> &[u8] {
        &self.buf[..self.len]
    }
}

/// An arm's shape for `joints`, or the largest (a frame built with a count out of
/// range is still encoded whole; its receiver refuses what it did not agree to).
fn arm_shape(joints: u8) -> Shape {
    Shape::arm(joints as usize).unwrap_or(Shape {
        joints: MAX_JOINTS as u8,
        forces: MAX_FORCES as u8,
    })
}

fn encode_header(b: &mut [u8], kind: Kind, s: Shape, session: u64, seq: u64, t_ns: u64) {
    b[4] = kind as u8;
    b[6] = s.joints;
    b[7] = s.forces;
    put_u64(b, 8, session);
    put_u64(b, 16, seq);
    put_u64(b, 24, t_ns);
}

/// An arm's sensor frame into `b`; returns its length.
fn encode_arm_sensor(b: &mut [u8], session: u64, f: &ArmWireFrame, status: u32) -> usize {
    let s = arm_shape(f.joints);
    let n = s.joints as usize;
    encode_header(b, Kind::Sensor, s, session, f.seq, f.t_ns);
    for (i, q) in f.q[..n].iter().enumerate() {
        put_f64(b, 32 + 8 * i, *q);
    }
    for (i, v) in f.f_h.iter().enumerate() {
        put_f64(b, 32 + 8 * (n + i), *v);
    }
    let at = 32 + 8 * (n + MAX_FORCES);
    b[at..at + 4].copy_from_slice(&status.to_le_bytes());
    s.packet_len()
}

/// An arm's command into `b` (`seq`, `t_ns`, `cmd_seq`); returns its length.
fn encode_arm_command(
    b: &mut [u8],
    session: u64,
    joints: u8,
    [seq, t_ns, cmd_seq]: [u64; 3],
    tau: &[f64; MAX_JOINTS],
) -> usize {
    let s = arm_shape(joints);
    let n = s.joints as usize;
    encode_header(b, Kind::Command, s, session, seq, t_ns);
    for (i, t) in tau[..n].iter().enumerate() {
        put_f64(b, 32 + 8 * i, *t);
    }
    put_u64(b, 32 + 8 * n, cmd_seq);
    s.packet_len()
}

impl Packet {
    /// Encodes and seals a datagram of [`PACKET_LEN`] bytes (a one-joint frame or
    /// command, a hello, challenge or bye; f64 bit patterns are sent as is, so NaN
    /// travels and is caught by the safety layer on the host). An arm's frame or
    /// command is longer: use [`encode_any`](Self::encode_any).
    pub fn encode(&self, auth: &Auth) -> [u8; PACKET_LEN] {
        let d = self.encode_any(auth);
        let mut b = [0u8; PACKET_LEN];
        let n = d.len().min(PACKET_LEN);
        b[..n].copy_from_slice(&d[..n]);
        b
    }

    /// Encodes and seals any datagram, sized by its shape.
    pub fn encode_any(&self, auth: &Auth) -> Datagram {
        let mut b = [0u8; MAX_PACKET_LEN];
        b[..4].copy_from_slice(&MAGIC);
        let shape = |b: &mut [u8; MAX_PACKET_LEN], s: Shape| {
            b[6] = s.joints;
            b[7] = s.forces;
        };
        let len = match *self {
            Packet::Sensor {
                session,
                frame,
                status,
            } => {
                b[4] = Kind::Sensor as u8;
                shape(&mut b, Shape::ONE);
                put_u64(&mut b, 8, session);
                put_u64(&mut b, 16, frame.seq);
                put_u64(&mut b, 24, frame.t_ns);
                put_f64(&mut b, 32, frame.q);
                put_f64(&mut b, 40, frame.f_h);
                b[48..52].copy_from_slice(&status.to_le_bytes());
                PACKET_LEN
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
                shape(&mut b, Shape::ONE);
                put_u64(&mut b, 8, session);
                put_u64(&mut b, 16, seq);
                put_u64(&mut b, 24, t_ns);
                put_f64(&mut b, 32, u);
                put_u64(&mut b, 40, cmd_seq);
                PACKET_LEN
            }
            Packet::ArmSensor {
                session,
                frame,
                status,
            } => encode_arm_sensor(&mut b, session, &frame, status),
            Packet::ArmCommand {
                session,
                joints,
                seq,
                t_ns,
                tau,
                cmd_seq,
                flags,
            } => {
                b[5] = flags;
                encode_arm_command(&mut b, session, joints, [seq, t_ns, cmd_seq], &tau)
            }
            Packet::Hello {
                session,
                cookie,
                shape: s,
            } => {
                b[4] = Kind::Hello as u8;
                shape(&mut b, s);
                put_u64(&mut b, 8, session);
                b[16..16 + COOKIE_LEN].copy_from_slice(&cookie);
                PACKET_LEN
            }
            Packet::Challenge {
                session,
                cookie,
                shape: s,
            } => {
                b[4] = Kind::Challenge as u8;
                shape(&mut b, s);
                put_u64(&mut b, 8, session);
                b[16..16 + COOKIE_LEN].copy_from_slice(&cookie);
                PACKET_LEN
            }
            Packet::Bye { session } => {
                b[4] = Kind::Bye as u8;
                put_u64(&mut b, 8, session);
                PACKET_LEN
            }
        };
        auth.seal(&mut b[..len]);
        Datagram { buf: b, len }
    }

    /// Verifies and decodes a datagram (its length checked against the shape it
    /// names, the tag before any field is read).
    pub fn decode(b: &[u8], auth: &Auth) -> Result<Packet, DecodeError> {
        if b.len() < PACKET_LEN || b.len() > MAX_PACKET_LEN {
            return Err(DecodeError::Length(b.len()));
        }
        let magic = [b[0], b[1], b[2], b[3]];
        if magic[..3] == MAGIC[..3] && magic[3] != MAGIC[3] {
            // "EXT1", "EXT2", "EXT3": our own protocol, another version (the version
            // byte is ASCII: '3' is version 3).
            return Err(DecodeError::Version(magic[3].wrapping_sub(b'0')));
        }
        if magic != MAGIC {
            return Err(DecodeError::Magic(magic));
        }
        let kind = b[4];
        let shape = Shape {
            joints: b[6],
            forces: b[7],
        };
        let framed = kind == Kind::Sensor as u8 || kind == Kind::Command as u8;
        let one = shape == Shape::ONE;
        let arm = shape.is_valid() && shape.forces == 3;
        // frames and commands are sized by their shape; the rest is 88 bytes
        let want = if framed {
            shape.packet_len()
        } else {
            PACKET_LEN
        };
        if framed && !(one || arm) {
            return Err(DecodeError::Shape(shape.joints, shape.forces));
        }
        if b.len() != want {
            return Err(DecodeError::Length(b.len()));
        }
        auth.verify(b)?;
        let session = get_u64(b, 8);
        let n = shape.joints as usize;
        Ok(match kind {
            1 if one => Packet::Sensor {
                session,
                frame: SensorFrame {
                    seq: get_u64(b, 16),
                    t_ns: get_u64(b, 24),
                    q: get_f64(b, 32),
                    f_h: get_f64(b, 40),
                },
                status: u32::from_le_bytes([b[48], b[49], b[50], b[51]]),
            },
            1 => {
                let mut q = [0.0; MAX_JOINTS];
                for (i, v) in q[..n].iter_mut().enumerate() {
                    *v = get_f64(b, 32 + 8 * i);
                }
                let mut f_h = [0.0; MAX_FORCES];
                for (i, v) in f_h.iter_mut().enumerate() {
                    *v = get_f64(b, 32 + 8 * (n + i));
                }
                let at = 32 + 8 * (n + 3);
                Packet::ArmSensor {
                    session,
                    frame: ArmWireFrame {
                        joints: shape.joints,
                        seq: get_u64(b, 16),
                        t_ns: get_u64(b, 24),
                        q,
                        f_h,
                    },
                    status: u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]]),
                }
            }
            2 if one => Packet::Command {
                session,
                seq: get_u64(b, 16),
                t_ns: get_u64(b, 24),
                u: get_f64(b, 32),
                cmd_seq: get_u64(b, 40),
                flags: b[5],
            },
            2 => {
                let mut tau = [0.0; MAX_JOINTS];
                for (i, v) in tau[..n].iter_mut().enumerate() {
                    *v = get_f64(b, 32 + 8 * i);
                }
                Packet::ArmCommand {
                    session,
                    joints: shape.joints,
                    seq: get_u64(b, 16),
                    t_ns: get_u64(b, 24),
                    tau,
                    cmd_seq: get_u64(b, 32 + 8 * n),
                    flags: b[5],
                }
            }
            3 => Packet::Hello {
                session,
                cookie: get_cookie(b),
                shape,
            },
            4 => Packet::Bye { session },
            5 => Packet::Challenge {
                session,
                cookie: get_cookie(b),
                shape,
            },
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

impl SeqVerdict {
    /// Whether the datagram is taken (fresh or a resync); a refused one is counted
    /// in `stale` or `out_of_window`, as both sides of the bridge report them.
    pub fn admit(self, stale: &mut u64, out_of_window: &mut u64) -> bool {
        match self {
            SeqVerdict::Stale => *stale += 1,
            SeqVerdict::OutOfWindow => *out_of_window += 1,
            SeqVerdict::Fresh | SeqVerdict::Resync => return true,
        }
        false
    }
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
