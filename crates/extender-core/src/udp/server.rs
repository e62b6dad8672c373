//! The plant side of the bridge: a simulated plant served lock-step over UDP: the
//! one-joint simulator ([`serve`]), or any [`ServedPlant`] of its own [`Shape`]
//! ([`serve_plant`]; the n-joint arm's is `arm_loop::udp_io::ServedArm`).

use super::protocol::*;
use super::socket::{sock_err, wait_readable};
use crate::io::IoError;
use crate::sim::{ExtenderSimConfig, SimError, Simulator, XorShift64};
use crate::timing::now_ns;
use std::collections::VecDeque;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use thiserror::Error;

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
    /// The cookie secret could not be drawn from the OS.
    #[error("cannot draw the plant's cookie secret from the OS: {0}")]
    Random(String),
    /// The served plant could not be reset or stepped.
    #[error("the served plant: {0}")]
    Plant(String),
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
    /// Challenges sent (answers to cookie-less hellos; no state kept).
    pub challenges: u64,
    /// Hellos dropped without any change: a cookie made for another address or
    /// session, expired, or of a session id already bound (a replayed hello).
    pub bad_cookie: u64,
    /// Datagrams of another version of this protocol (an older extender-rt).
    pub old_version: u64,
    /// Hellos of another shape (joint count) than the plant's: answered with a
    /// cookie-less challenge naming the plant's shape, never bound.
    pub shape_refused: u64,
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

/// A plant the server runs lock-step: a session starts it afresh, a command advances
/// it one period, a frame reports it.
pub trait ServedPlant {
    /// The shape of its frames and commands.
    fn shape(&self) -> Shape;
    /// Back to the initial state (a new session).
    fn reset(&mut self) -> Result<(), ServeError>;
    /// The current frame, as a sensor datagram of `session` with `status`.
    fn frame(&self, session: u64, status: u32) -> Packet;
    /// One period with the command `u` (one value per joint of the shape; with
    /// `enabled` false, zero: the output is off).
    fn step(&mut self, u: &[f64], enabled: bool) -> Result<(), ServeError>;
}

/// The one-joint simulator as a [`ServedPlant`].
struct SimPlant<'a> {
    cfg: &'a ExtenderSimConfig,
    sim: Simulator,
}

impl ServedPlant for SimPlant<'_> {
    fn shape(&self) -> Shape {
        Shape::ONE
    }

    fn reset(&mut self) -> Result<(), ServeError> {
        self.sim = Simulator::new(self.cfg.clone())?;
        Ok(())
    }

    fn frame(&self, session: u64, status: u32) -> Packet {
        Packet::Sensor {
            session,
            frame: self.sim.frame(),
            status,
        }
    }

    fn step(&mut self, u: &[f64], enabled: bool) -> Result<(), ServeError> {
        self.sim.step(if enabled { u[0] } else { 0.0 });
        Ok(())
    }
}

/// Serves the simulator `cfg` on `sock` until `stop` (or the first session's
/// end with `once`). Lock-step: every accepted command advances one period.
pub fn serve(
    sock: &UdpSocket,
    cfg: &ExtenderSimConfig,
    opts: &ServeOptions,
    stop: &AtomicBool,
) -> Result<ServeStats, ServeError> {
    let mut plant = SimPlant {
        cfg,
        sim: Simulator::new(cfg.clone())?,
    };
    serve_plant(sock, &mut plant, opts, stop)
}

/// Serves `plant` on `sock` until `stop` (or the first session's end with `once`).
/// Lock-step: every accepted command advances one period. A hello of another shape
/// is refused with a challenge naming the plant's (the host's error says both).
pub fn serve_plant(
    sock: &UdpSocket,
    plant: &mut dyn ServedPlant,
    opts: &ServeOptions,
    stop: &AtomicBool,
) -> Result<ServeStats, ServeError> {
    let mut server = Server::new(plant, opts)?;
    let mut buf = [0u8; 2 * MAX_PACKET_LEN];
    while !stop.load(Ordering::Relaxed) {
        let timeout = server.send_due(sock);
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
            if server.on_datagram(sock, &buf[..n], from)? == Flow::Done {
                return Ok(server.stats);
            }
        }
    }
    Ok(server.stats)
}

/// Whether the server goes on after a datagram.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Flow {
    Continue,
    /// The session ended with `once` set.
    Done,
}

/// The state of a server run: the simulator, the live session and the frames
/// waiting for their send time.
struct Server<'a> {
    plant: &'a mut dyn ServedPlant,
    opts: &'a ServeOptions,
    rng: XorShift64,
    session: Option<Session>,
    stats: ServeStats,
    /// (send at ns, datagram): preallocated for a second of frames in flight.
    queue: VecDeque<(u64, Datagram)>,
    cookies: CookieJar,
    /// The ids of the last sessions bound (a ring): a cookie lives up to 2 s, and
    /// within that time a recorded hello of an ended session must not bind again.
    bound: [u64; BOUND_RING],
    bound_next: usize,
}

/// Session ids remembered against replayed hellos (sessions bound within a cookie's life).
const BOUND_RING: usize = 32;

impl<'a> Server<'a> {
    fn new(plant: &'a mut dyn ServedPlant, opts: &'a ServeOptions) -> Result<Self, ServeError> {
        Ok(Server {
            plant,
            opts,
            rng: XorShift64::new(opts.seed),
            session: None,
            stats: ServeStats::default(),
            queue: VecDeque::with_capacity(1024),
            cookies: CookieJar::random().map_err(|e| ServeError::Random(e.to_string()))?,
            bound: [0; BOUND_RING],
            bound_next: 0,
        })
    }

    /// Sends the frames that are due; returns how long to wait for a datagram, ns
    /// (until the next frame is due, at most 1 ms).
    fn send_due(&mut self, sock: &UdpSocket) -> u64 {
        let now = now_ns();
        while let Some((at, _)) = self.queue.front() {
            if *at > now {
                break;
            }
            if let (Some((_, d)), Some(s)) = (self.queue.pop_front(), self.session) {
                if sock.send_to(&d, s.addr).is_ok() {
                    self.stats.sent += 1;
                }
            }
        }
        self.queue
            .front()
            .map_or(1_000_000, |(at, _)| at.saturating_sub(now).min(1_000_000))
    }

    /// Queues the current frame for session `s` (or drops it, by the drop rate).
    fn enqueue(&mut self, s: &Session) {
        let opts = self.opts;
        if opts.drop_prob > 0.0 && self.rng.uniform() < opts.drop_prob {
            self.stats.dropped += 1;
            return;
        }
        let faulted = opts.fault_after.is_some_and(|n| s.applied >= n);
        let p = self
            .plant
            .frame(s.id, if faulted { STATUS_FAULT } else { 0 });
        self.queue
            .push_back((now_ns() + opts.delay_ns, p.encode_any(&opts.auth)));
    }

    /// Is this datagram from the live session (same id, same address)?
    fn ours(&self, id: u64, from: SocketAddr) -> bool {
        self.session.is_some_and(|s| s.id == id && s.addr == from)
    }

    fn on_datagram(
        &mut self,
        sock: &UdpSocket,
        datagram: &[u8],
        from: SocketAddr,
    ) -> Result<Flow, ServeError> {
        let now = now_ns();
        let packet = match Packet::decode(datagram, &self.opts.auth) {
            Ok(p) => p,
            Err(DecodeError::BadTag) => {
                self.stats.bad_auth += 1;
                return Ok(Flow::Continue);
            }
            Err(e @ DecodeError::Version(_)) => {
                if self.stats.old_version == 0 {
                    eprintln!("extender-rt: plant-server: datagram from {from} refused: {e}");
                }
                self.stats.old_version += 1;
                return Ok(Flow::Continue);
            }
            Err(_) => {
                self.stats.bad += 1;
                return Ok(Flow::Continue);
            }
        };
        let shape = self.plant.shape();
        match packet {
            Packet::Hello {
                session: id,
                cookie: _,
                shape: theirs,
            } if theirs != shape => self.refuse_shape(sock, id, theirs, from),
            Packet::Hello {
                session: id,
                cookie,
                ..
            } => self.on_hello(sock, id, cookie, from, now)?,
            Packet::Command {
                session: id,
                u,
                cmd_seq,
                flags,
                ..
            } if self.ours(id, from) && shape == Shape::ONE => {
                self.on_command(&[u], cmd_seq, flags, now)?
            }
            Packet::ArmCommand {
                session: id,
                joints,
                tau,
                cmd_seq,
                flags,
                ..
            } if self.ours(id, from) && Shape::arm(joints as usize) == Some(shape) => {
                self.on_command(&tau[..joints as usize], cmd_seq, flags, now)?
            }
            Packet::Bye { session: id } if self.ours(id, from) => {
                self.session = None;
                self.queue.clear();
                if self.opts.once {
                    return Ok(Flow::Done);
                }
            }
            Packet::Command { session: id, .. } | Packet::ArmCommand { session: id, .. }
                if self.ours(id, from) =>
            {
                self.stats.bad += 1 // the session's id, another shape
            }
            Packet::Command { .. } | Packet::ArmCommand { .. } | Packet::Bye { .. } => {
                self.stats.wrong_session += 1
            }
            Packet::Sensor { .. } | Packet::ArmSensor { .. } | Packet::Challenge { .. } => {
                self.stats.bad += 1
            }
        }
        Ok(Flow::Continue)
    }

    /// A hello of another shape: a challenge without a cookie, naming the plant's shape
    /// (the same 88 bytes as the hello: no amplification), and never a session.
    fn refuse_shape(&mut self, sock: &UdpSocket, id: u64, theirs: Shape, from: SocketAddr) {
        if self.stats.shape_refused == 0 {
            eprintln!(
                "extender-rt: plant-server: hello from {from} refused: it carries {theirs}; this plant carries {}",
                self.plant.shape()
            );
        }
        self.stats.shape_refused += 1;
        let c = Packet::Challenge {
            session: id,
            cookie: [0; COOKIE_LEN],
            shape: self.plant.shape(),
        };
        let _ = sock.send_to(&c.encode(&self.opts.auth), from);
    }

    /// A hello: the live session's repeated one is answered with the current
    /// frame; a cookie-less one gets a challenge (no state); one with a valid,
    /// unused cookie binds a session if none is live; anything else is dropped.
    fn on_hello(
        &mut self,
        sock: &UdpSocket,
        id: u64,
        cookie: Cookie,
        from: SocketAddr,
        now: u64,
    ) -> Result<(), ServeError> {
        if self.ours(id, from) {
            // A retried hello (the answer was lost): answer again
            // while nothing has been applied; never reset a live run.
            let Some(s) = self.session else {
                return Ok(());
            };
            if s.applied == 0 {
                self.queue.clear();
                self.enqueue(&s);
            }
            return Ok(());
        }
        if cookie == [0; COOKIE_LEN] {
            let c = Packet::Challenge {
                session: id,
                cookie: self.cookies.make(now, from, id),
                shape: self.plant.shape(),
            };
            // Not counted as sent frames; a full send buffer just loses it (the host retries).
            if sock.send_to(&c.encode(&self.opts.auth), from).is_ok() {
                self.stats.challenges += 1;
            }
            return Ok(());
        }
        if !self.cookies.verify(now, from, id, &cookie) || self.bound.contains(&id) {
            self.stats.bad_cookie += 1;
            return Ok(());
        }
        let live = self
            .session
            .is_some_and(|s| now.saturating_sub(s.heard_ns) < self.opts.session_timeout_ns);
        if live {
            self.stats.hello_refused += 1;
            return Ok(());
        }
        self.plant.reset()?;
        let s = Session {
            id,
            addr: from,
            cmds: SeqWindow::new(self.opts.max_seq_jump),
            applied: 0,
            heard_ns: now,
        };
        self.session = Some(s);
        self.bound[self.bound_next] = id;
        self.bound_next = (self.bound_next + 1) % BOUND_RING;
        self.queue.clear();
        self.stats.sessions += 1;
        self.enqueue(&s);
        Ok(())
    }

    fn on_command(
        &mut self,
        u: &[f64],
        cmd_seq: u64,
        flags: u8,
        now: u64,
    ) -> Result<(), ServeError> {
        let Some(s) = self.session.as_mut() else {
            return Ok(());
        };
        let stats = &mut self.stats;
        if !s
            .cmds
            .check(cmd_seq)
            .admit(&mut stats.stale, &mut stats.out_of_window)
        {
            return Ok(());
        }
        s.heard_ns = now;
        if self.opts.silence_after.is_some_and(|n| s.applied >= n) {
            return Ok(());
        }
        s.applied += 1;
        let s = *s;
        self.plant.step(u, flags & 1 == 1)?;
        self.stats.commands += 1;
        self.enqueue(&s);
        Ok(())
    }
}
