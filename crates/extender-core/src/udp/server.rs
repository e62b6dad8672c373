//! The plant side of the bridge: the simulator served lock-step over UDP.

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
