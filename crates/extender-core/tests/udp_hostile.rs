//! Hostile clients against the UDP bridge, on 127.0.0.1 only, bounded to seconds.
//!
//! The oracle for "the plant is never driven by the attacker" is the lock-step
//! property: every frame the legitimate host receives must equal, bit for bit,
//! an in-process simulator driven by the legitimate commands alone. One applied
//! attacker command (+10 V) would shift every later frame.

use extender_core::format::{Matrix, StateSpaceMatrices};
use extender_core::runtime::{
    run_loop, IoError, LoopConfig, NoEstimator, Pipeline, PipelineConfig, PlantIo, RunStats,
    SensorFrame,
};
use extender_core::safety::Fault;
use extender_core::sim::Simulator;
use extender_core::testing::spring_sine;
use extender_core::udp::{
    bind_server, serve, Auth, ConnectError, Cookie, Packet, PlantFailure, ServeOptions, ServeStats,
    Shape, UdpConfig, UdpIo, COOKIE_LEN, PACKET_LEN, STATUS_FAULT,
};
use extender_core::Controller;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

const KEY: &[u8] = b"0123456789abcdef0123456789abcdef";

fn start_server(opts: ServeOptions) -> (SocketAddr, Arc<AtomicBool>, JoinHandle<ServeStats>) {
    let (sock, addr) = bind_server("127.0.0.1:0".parse().unwrap(), false).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let s2 = stop.clone();
    let h = std::thread::spawn(move || serve(&sock, &spring_sine(10.0, 0.5), &opts, &s2).unwrap());
    (addr, stop, h)
}

fn socket(to: SocketAddr) -> UdpSocket {
    let s = UdpSocket::bind("127.0.0.1:0").unwrap();
    s.connect(to).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
    s
}

fn recv_frame(s: &UdpSocket, auth: &Auth) -> (u64, SensorFrame, u32) {
    let mut b = [0u8; 128];
    let n = s.recv(&mut b).expect("a frame within 2 s");
    match Packet::decode(&b[..n], auth).unwrap() {
        Packet::Sensor {
            session,
            frame,
            status,
        } => (session, frame, status),
        p => panic!("expected a sensor frame, got {p:?}"),
    }
}

/// The cookie of the plant's answer to a cookie-less hello.
fn recv_challenge(s: &UdpSocket, auth: &Auth, session: u64) -> Cookie {
    let mut b = [0u8; 128];
    let n = s.recv(&mut b).expect("a challenge within 2 s");
    match Packet::decode(&b[..n], auth).unwrap() {
        Packet::Challenge {
            session: id,
            cookie,
            ..
        } if id == session => cookie,
        p => panic!("expected a challenge for session {session}, got {p:?}"),
    }
}

fn challenge(session: u64, cookie: Cookie) -> Packet {
    Packet::Challenge {
        session,
        cookie,
        shape: Shape::ONE,
    }
}

/// A hello's session id and cookie (a panic for anything else).
fn hello_parts(p: Packet) -> (u64, Cookie) {
    match p {
        Packet::Hello {
            session, cookie, ..
        } => (session, cookie),
        p => panic!("expected a hello, got {p:?}"),
    }
}

fn hello(session: u64, cookie: Cookie) -> Packet {
    Packet::Hello {
        session,
        cookie,
        shape: Shape::ONE,
    }
}

/// The two-step hello by hand: asks for a cookie, answers the challenge;
/// returns the second hello as sent (to replay it) and frame 0.
fn handshake(s: &UdpSocket, auth: &Auth, session: u64) -> ([u8; PACKET_LEN], SensorFrame) {
    s.send(&hello(session, [0; COOKIE_LEN]).encode(auth))
        .unwrap();
    let cookie = recv_challenge(s, auth, session);
    let second = hello(session, cookie).encode(auth);
    s.send(&second).unwrap();
    let (id, f, status) = recv_frame(s, auth);
    assert_eq!((id, f.seq, status), (session, 0, 0));
    (second, f)
}

fn command(session: u64, cmd_seq: u64, u: f64) -> Packet {
    Packet::Command {
        session,
        seq: cmd_seq,
        t_ns: 0,
        u,
        cmd_seq,
        flags: 1,
    }
}

/// Protocol 4's shape: a 3-joint command of the live session (sealed right, from the
/// host's address) must not drive a one-joint plant; a shape byte forged to 7 joints
/// is refused before the tag; a hello of 3 joints gets a cookie-less challenge naming
/// the plant's shape.
fn attack_with_shapes(host: &UdpSocket, attacker: &UdpSocket, auth: &Auth, session: u64, k: u64) {
    let arm = Packet::ArmCommand {
        session,
        joints: 3,
        seq: k,
        t_ns: 0,
        tau: [10.0; 6],
        cmd_seq: k + 1,
        flags: 1,
    };
    host.send(&arm.encode_any(auth)).unwrap();
    let mut seven = command(session, k + 1, 10.0).encode(auth);
    seven[6] = 7;
    host.send(&seven).unwrap();
    let arm_hello = Packet::Hello {
        session: 77,
        cookie: [0; COOKIE_LEN],
        shape: Shape::arm(3).unwrap(),
    };
    attacker.send(&arm_hello.encode(auth)).unwrap();
    let mut b = [0u8; 256];
    let n = attacker.recv(&mut b).expect("the shape refusal within 2 s");
    let refusal = Packet::decode(&b[..n], auth).unwrap();
    assert_eq!(refusal, challenge(77, [0; COOKIE_LEN]));
}

/// A legitimate host (by hand, to replay its own datagrams) runs 200 lock-step
/// samples while an attacker tries every trick; the frames match the
/// legitimate-only reference bit for bit and each attack is counted.
fn attack_the_server(keyed: bool) {
    let auth = if keyed {
        Auth::with_key(KEY).unwrap()
    } else {
        Auth::none()
    };
    let wrong = Auth::with_key(b"another key, another key, another").unwrap();
    let (addr, _stop, server) = start_server(ServeOptions {
        once: true,
        auth: auth.clone(),
        ..Default::default()
    });
    let host = socket(addr);
    let attacker = socket(addr);
    // With a key the attacker cannot seal; without one it seals like anyone can.
    let attacker_auth = if keyed { wrong.clone() } else { Auth::none() };
    let session = 0x5eed_0000_0000_0001u64;
    let (host_hello, mut f) = handshake(&host, &auth, session);
    let mut reference = Simulator::new(spring_sine(10.0, 0.5)).unwrap();
    let mut sent = Vec::new();
    for k in 0..200u64 {
        assert_eq!(f, reference.frame(), "sample {k}");
        let u = 0.5 * (k as f64 * 0.05).sin();
        let d = command(session, k, u).encode(&auth);
        host.send(&d).unwrap();
        sent.push(d);
        reference.step(u);
        if k == 50 {
            // A second hello from another port: must not take the live session.
            // Without a key the attacker completes the handshake (it can read
            // and seal); with one it cannot even get a challenge.
            attacker
                .send(&hello(99, [0; COOKIE_LEN]).encode(&attacker_auth))
                .unwrap();
            if !keyed {
                let cookie = recv_challenge(&attacker, &auth, 99);
                attacker.send(&hello(99, cookie).encode(&auth)).unwrap();
            }
            // The host's own second hello, replayed from another address: its
            // cookie is bound to the host's address.
            attacker.send(&host_hello).unwrap();
            // The right session id from the wrong address, and a wrong id.
            attacker
                .send(&command(session, 1000, 10.0).encode(&attacker_auth))
                .unwrap();
            attacker
                .send(&command(99, 1000, 10.0).encode(&attacker_auth))
                .unwrap();
            // From the host's own address (as a spoofed source would be): a
            // replayed command, a jump to 2^64−1, a forged tag, garbage.
            host.send(&sent[10]).unwrap();
            host.send(&command(session, u64::MAX, 10.0).encode(&auth))
                .unwrap();
            let mut forged = command(session, k + 1, 10.0).encode(&auth);
            forged[PACKET_LEN - 1] ^= 0x55;
            host.send(&forged).unwrap();
            host.send(b"garbage").unwrap();
            let mut magic = [0u8; PACKET_LEN];
            magic[..4].copy_from_slice(b"EXT1");
            host.send(&magic).unwrap();
            attack_with_shapes(&host, &attacker, &auth, session, k);
        }
        let (s, frame, status) = recv_frame(&host, &auth);
        assert_eq!((s, status), (session, 0));
        f = frame;
    }
    host.send(&Packet::Bye { session }.encode(&auth)).unwrap();
    let st = server.join().unwrap();
    assert_eq!((st.sessions, st.commands), (1, 200), "{st:?}");
    // Garbage is bad; the version-1 datagram is refused as another version.
    // bad: the garbage, the 3-joint command and the 7-joint shape byte
    assert_eq!(
        (
            st.stale,
            st.out_of_window,
            st.bad,
            st.old_version,
            st.shape_refused
        ),
        (1, 1, 3, 1, 1),
        "{st:?}"
    );
    assert_eq!(st.bad_cookie, 1, "{st:?}");
    assert_eq!(st.challenges, if keyed { 1 } else { 2 }, "{st:?}");
    if keyed {
        // Everything the attacker sealed with the wrong key fails the tag.
        assert_eq!(
            (st.bad_auth, st.hello_refused, st.wrong_session),
            (4, 0, 0),
            "{st:?}"
        );
    } else {
        assert_eq!(
            (st.bad_auth, st.hello_refused, st.wrong_session),
            (1, 1, 2),
            "{st:?}"
        );
    }
}

#[test]
fn server_is_never_driven_by_an_attacker_unkeyed() {
    attack_the_server(false);
}

#[test]
fn server_is_never_driven_by_an_attacker_keyed() {
    attack_the_server(true);
}

#[test]
fn new_hello_takes_over_only_after_the_session_timed_out() {
    let (addr, _stop, server) = start_server(ServeOptions {
        once: true,
        session_timeout_ns: 150_000_000,
        ..Default::default()
    });
    let auth = Auth::none();
    let (a, b) = (socket(addr), socket(addr));
    handshake(&a, &auth, 1);
    a.send(&command(1, 0, 0.0).encode(&auth)).unwrap();
    recv_frame(&a, &auth);
    b.send(&hello(2, [0; COOKIE_LEN]).encode(&auth)).unwrap();
    let cookie = recv_challenge(&b, &auth, 2);
    b.send(&hello(2, cookie).encode(&auth)).unwrap();
    b.set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    let mut buf = [0u8; 128];
    assert!(
        b.recv(&mut buf).is_err(),
        "refused while A's session is live"
    );
    std::thread::sleep(Duration::from_millis(200));
    // The same cookie, retried (it lives 1-2 s): now it binds.
    b.send(&hello(2, cookie).encode(&auth)).unwrap();
    b.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
    let (s, f, _) = recv_frame(&b, &auth);
    assert_eq!((s, f.seq), (2, 0), "a fresh simulator for the new session");
    // A's session is over: its commands no longer drive anything.
    a.send(&command(1, 1, 10.0).encode(&auth)).unwrap();
    b.send(&Packet::Bye { session: 2 }.encode(&auth)).unwrap();
    let st = server.join().unwrap();
    assert_eq!(
        (st.sessions, st.commands, st.hello_refused, st.wrong_session),
        (2, 1, 1, 1),
        "{st:?}"
    );
}

/// The test is the plant: it drops the first hello (the host retries), then
/// sends forged frames from the plant's own address before the genuine one.
fn forge_frames_to_the_host(keyed: bool) {
    let auth = if keyed {
        Auth::with_key(KEY).unwrap()
    } else {
        Auth::none()
    };
    let plant = UdpSocket::bind("127.0.0.1:0").unwrap();
    plant
        .set_read_timeout(Some(Duration::from_secs(2)))
        .unwrap();
    let addr = plant.local_addr().unwrap();
    let pa = auth.clone();
    let fake = std::thread::spawn(move || {
        let mut b = [0u8; 128];
        let (_, _) = plant.recv_from(&mut b).unwrap(); // first hello: "lost"
        let (n, host) = plant.recv_from(&mut b).unwrap();
        let (session, cookie) = hello_parts(Packet::decode(&b[..n], &pa).unwrap());
        assert_eq!(cookie, [0; COOKIE_LEN], "the first hello asks for a cookie");
        let cookie = [7; COOKIE_LEN];
        plant
            .send_to(&challenge(session, cookie).encode(&pa), host)
            .unwrap();
        let (n, _) = plant.recv_from(&mut b).unwrap();
        assert_eq!(
            Packet::decode(&b[..n], &pa).unwrap(),
            hello(session, cookie),
            "the second hello carries the cookie"
        );
        let frame = |seq: u64, f_h: f64| SensorFrame {
            seq,
            t_ns: 0,
            q: 0.0,
            f_h,
        };
        let sensor = |session: u64, seq: u64, f_h: f64, status: u32, a: &Auth| {
            Packet::Sensor {
                session,
                frame: frame(seq, f_h),
                status,
            }
            .encode(a)
        };
        let f0 = sensor(session, 0, 0.0, 0, &pa);
        plant.send_to(&f0, host).unwrap();
        plant.recv_from(&mut b).unwrap(); // command 0
        let mut bad_tag = sensor(session, 1, 300.0, 0, &pa);
        bad_tag[60] ^= 1;
        for d in [
            sensor(session ^ 1, 1, 300.0, 0, &pa), // another session
            bad_tag,
            sensor(session, u64::MAX, 300.0, 0, &pa), // seq 2^64−1
            f0,                                       // replay
            hello(session, cookie).encode(&pa),       // not a sensor frame
            challenge(session, cookie).encode(&pa),   // not now
        ] {
            plant.send_to(&d, host).unwrap();
        }
        plant.send_to(b"garbage!!", host).unwrap();
        plant
            .send_to(&sensor(session, 1, 1.0, 0, &pa), host)
            .unwrap();
        plant.recv_from(&mut b).unwrap(); // command 1
        plant
            .send_to(&sensor(session, 2, 1.0, STATUS_FAULT, &pa), host)
            .unwrap();
    });
    let cfg = UdpConfig {
        wait: Duration::from_secs(2),
        auth,
        hello_interval: Duration::from_millis(50),
        ..Default::default()
    };
    let mut io = UdpIo::connect(addr, cfg).unwrap();
    let f = io.read().unwrap().expect("frame 0");
    assert_eq!((f.seq, f.f_h), (0, 0.0));
    io.write(0.0, 0).unwrap();
    let f = io.read().unwrap().expect("frame 1");
    assert_eq!(
        (f.seq, f.f_h),
        (1, 1.0),
        "the forged 300 N never reaches the loop"
    );
    io.write(0.0, 1).unwrap();
    let e = loop {
        match io.read() {
            Ok(None) => continue,
            Ok(Some(f)) => panic!("a faulted frame was delivered: {f:?}"),
            Err(e) => break e,
        }
    };
    assert!(
        matches!(
            e,
            IoError::Plant(PlantFailure::StatusFault {
                status: STATUS_FAULT,
                seq: 2
            })
        ),
        "{e}"
    );
    assert!(io.read().is_err(), "the failure is latched");
    let s = *io.stats();
    fake.join().unwrap();
    assert_eq!(
        (
            s.hellos,
            s.wrong_session,
            s.bad_auth,
            s.out_of_window,
            s.stale,
            s.bad_datagrams
        ),
        (2, 1, 1, 1, 1, 3),
        "{s:?}"
    );
    assert_eq!((s.frames, s.plant_fault_frames), (3, 1));
}

#[test]
fn host_rejects_forged_frames_unkeyed() {
    forge_frames_to_the_host(false);
}

#[test]
fn host_rejects_forged_frames_keyed() {
    forge_frames_to_the_host(true);
}

#[test]
fn a_dead_plant_fails_the_hello_in_bounded_time() {
    let mute = UdpSocket::bind("127.0.0.1:0").unwrap();
    let t0 = Instant::now();
    let cfg = UdpConfig {
        hello_interval: Duration::from_millis(20),
        hello_attempts: 5,
        ..Default::default()
    };
    let e = UdpIo::connect(mute.local_addr().unwrap(), cfg).unwrap_err();
    let took = t0.elapsed();
    assert!(
        matches!(e, ConnectError::NoAnswer { attempts: 5, .. }),
        "{e}"
    );
    assert!(e.to_string().contains("did not answer 5 hello(s)"), "{e}");
    assert!(
        took >= Duration::from_millis(100) && took < Duration::from_secs(2),
        "{took:?}"
    );
    // All five hellos reached the (mute) plant, then a bye for the abandoned session.
    mute.set_nonblocking(true).unwrap();
    let mut b = [0u8; 128];
    let mut kinds = Vec::new();
    while let Ok(n) = mute.recv(&mut b) {
        kinds.push(match Packet::decode(&b[..n], &Auth::none()).unwrap() {
            Packet::Hello { .. } => 'h',
            Packet::Bye { .. } => 'b',
            p => panic!("{p:?}"),
        });
    }
    assert_eq!(kinds.iter().collect::<String>(), "hhhhhb");
}

fn gain_pipeline() -> Pipeline<NoEstimator> {
    let m = |rows, cols, data| Matrix { rows, cols, data };
    let ss = StateSpaceMatrices {
        a: m(0, 0, vec![]),
        b: m(0, 1, vec![]),
        c: m(1, 0, vec![]),
        d: m(1, 1, vec![0.01]),
    };
    let cfg = PipelineConfig {
        alpha: 0.1, // the one α rule: 0 < α ≤ 1 (NoEstimator gives f̂_e = 0 anyway)
        ..Default::default()
    };
    Pipeline::new(
        cfg,
        Controller::new(&ss, 1e-3, &[]),
        NoEstimator::new(50.0, 1e-3),
    )
    .unwrap()
}

/// The gain pipeline run as fast as the plant answers for `samples` samples.
fn run_gain_loop(io: &mut UdpIo, samples: u64) -> RunStats {
    let cfg = LoopConfig {
        samples,
        realtime: false,
        spin_ns: 0,
        period_ns: 1_000_000,
    };
    run_loop(
        io,
        &mut gain_pipeline(),
        &cfg,
        None,
        &AtomicBool::new(false),
    )
}

/// Ends the session (bye), stops the server and waits for it.
fn shut_down(io: UdpIo, stop: &AtomicBool, server: JoinHandle<ServeStats>) -> ServeStats {
    drop(io);
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    server.join().unwrap()
}

/// Lock-step against a plant that goes silent: 20 ms waits over 2000 samples
/// would take 40 s; the dead-plant bound (0.2 s, shorter than the watchdog's
/// 20 samples × 20 ms here) ends the waiting and trips the loop.
#[test]
fn a_plant_dying_mid_run_ends_the_run_in_bounded_time() {
    let (addr, stop, server) = start_server(ServeOptions {
        silence_after: Some(50),
        ..Default::default()
    });
    let cfg = UdpConfig {
        wait: Duration::from_millis(20),
        dead_after: Duration::from_millis(200),
        ..Default::default()
    };
    let mut io = UdpIo::connect(addr, cfg).unwrap();
    let t0 = Instant::now();
    let st = run_gain_loop(&mut io, 2000);
    let took = t0.elapsed();
    assert_eq!(st.samples, 2000);
    assert!(took < Duration::from_secs(3), "{took:?}");
    assert_eq!(st.latched.map(|(f, _)| f), Some(Fault::Io));
    assert!(
        st.faults.io > 1900,
        "every read after the bound fails at once"
    );
    assert!(matches!(
        io.failure(),
        Some(PlantFailure::Silent { bound_ms: 200, .. })
    ));
    shut_down(io, &stop, server);
}

#[test]
fn the_plant_status_fault_bit_trips_the_runtime() {
    let (addr, stop, server) = start_server(ServeOptions {
        fault_after: Some(100),
        ..Default::default()
    });
    let cfg = UdpConfig {
        wait: Duration::from_secs(2),
        ..Default::default()
    };
    let mut io = UdpIo::connect(addr, cfg).unwrap();
    let st = run_gain_loop(&mut io, 300);
    // Frame 100 (after 100 commands) carries the bit; it is read in sample 100.
    assert_eq!(st.latched, Some((Fault::Io, 100)), "{:?}", st.latched);
    assert!(matches!(
        io.failure(),
        Some(PlantFailure::StatusFault { seq: 100, .. })
    ));
    shut_down(io, &stop, server);
}

/// A host that crashed (no bye) and restarts at once: its hellos are refused
/// while the old session is live, the retries outlast the timeout, and the new
/// session starts from a fresh simulator.
#[test]
fn a_restarted_host_gets_back_in_by_retrying_the_hello() {
    let (addr, stop, server) = start_server(ServeOptions {
        session_timeout_ns: 300_000_000,
        ..Default::default()
    });
    let cfg = || UdpConfig {
        wait: Duration::from_secs(2),
        hello_interval: Duration::from_millis(50),
        ..Default::default()
    };
    let mut old = UdpIo::connect(addr, cfg()).unwrap();
    for k in 0..10 {
        let f = old.read().unwrap().expect("frame");
        old.write(0.1, f.seq).unwrap();
        assert_eq!(f.seq, k);
    }
    std::mem::forget(old); // crashed: no bye
    let t0 = Instant::now();
    let mut new = UdpIo::connect(addr, cfg()).unwrap();
    let took = t0.elapsed();
    let f = new.read().unwrap().expect("frame 0 of the new session");
    assert_eq!(f, Simulator::new(spring_sine(10.0, 0.5)).unwrap().frame());
    let hellos = new.stats().hellos;
    assert!((4..=20).contains(&hellos), "{hellos} hellos");
    assert!(
        took >= Duration::from_millis(150) && took < Duration::from_secs(2),
        "{took:?}"
    );
    let st = shut_down(new, &stop, server);
    assert_eq!(st.sessions, 2);
    assert_eq!(st.hello_refused, hellos - 1);
}

/// Every datagram `s` receives within `for_ms`, decoded (sensor frames are the
/// ones that would mean a bound session).
fn drain_for(s: &UdpSocket, auth: &Auth, for_ms: u64) -> Vec<Packet> {
    s.set_read_timeout(Some(Duration::from_millis(20))).unwrap();
    let t0 = Instant::now();
    let mut got = Vec::new();
    let mut b = [0u8; 128];
    while t0.elapsed() < Duration::from_millis(for_ms) {
        if let Ok(n) = s.recv(&mut b) {
            got.push(Packet::decode(&b[..n], auth).unwrap());
        }
    }
    got
}

/// A session by hand (handshake, five commands, bye); returns both recorded hellos.
fn record_a_session(s: &UdpSocket, auth: &Auth, session: u64) -> [[u8; PACKET_LEN]; 2] {
    let first = hello(session, [0; COOKIE_LEN]).encode(auth);
    let (second, _) = handshake(s, auth, session);
    for k in 0..5 {
        s.send(&command(session, k, 0.1).encode(auth)).unwrap();
        recv_frame(s, auth);
    }
    s.send(&Packet::Bye { session }.encode(auth)).unwrap();
    [first, second]
}

/// The hellos of an ended session, replayed from a third address and from the
/// session's own (a spoofed source): nothing binds (no reset), no frame is sent.
fn replayed_hellos_bind_nothing(keyed: bool) {
    let auth = if keyed {
        Auth::with_key(KEY).unwrap()
    } else {
        Auth::none()
    };
    let (addr, stop, server) = start_server(ServeOptions {
        auth: auth.clone(),
        ..Default::default()
    });
    let host = socket(addr);
    let [first, second] = record_a_session(&host, &auth, 0x5eed_0000_0000_0002);
    let attacker = socket(addr);
    attacker.send(&second).unwrap(); // cookie bound to the host's address
    attacker.send(&first).unwrap(); // asks for a cookie: gets a challenge, for its own address
    host.send(&second).unwrap(); // the right address, but the session id is spent
    let to_attacker = drain_for(&attacker, &auth, 300);
    let to_host = drain_for(&host, &auth, 50);
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let st = server.join().unwrap();
    assert!(to_host.is_empty(), "{to_host:?}");
    // Only the challenge: with a key the attacker cannot seal the second hello.
    assert!(
        matches!(to_attacker[..], [Packet::Challenge { .. }]),
        "{to_attacker:?}"
    );
    assert_eq!(
        (st.sessions, st.bad_cookie, st.challenges, st.commands),
        (1, 2, 2, 5),
        "{st:?}"
    );
}

#[test]
fn a_replayed_hello_binds_nothing_and_gets_no_frames_keyed() {
    replayed_hellos_bind_nothing(true);
}

#[test]
fn a_replayed_hello_binds_nothing_and_gets_no_frames_unkeyed() {
    replayed_hellos_bind_nothing(false);
}

/// An ended session's hellos replayed at 1 kHz from a third address and from
/// the old address, plus unauthenticated hellos, while a keyed host connects
/// to a plant with a 3 s session timeout: the host's first hello gets it in,
/// and its run is the legitimate-only lock-step run.
#[test]
fn a_hello_replay_flood_never_locks_out_a_keyed_host() {
    let auth = Auth::with_key(KEY).unwrap();
    let wrong = Auth::with_key(b"another key, another key, another").unwrap();
    let (addr, stop, server) = start_server(ServeOptions {
        auth: auth.clone(),
        session_timeout_ns: 3_000_000_000,
        ..Default::default()
    });
    let old = socket(addr);
    let [first, second] = record_a_session(&old, &auth, 0x5eed_0000_0000_0003);
    let flooding = Arc::new(AtomicBool::new(true));
    let f2 = flooding.clone();
    // rounds sent so far: the flood is stopped only after 100 of them, whatever the load
    let sent_so_far = Arc::new(std::sync::atomic::AtomicU64::new(0));
    let s2 = sent_so_far.clone();
    let flood = std::thread::spawn(move || {
        let attacker = socket(addr);
        let mut sent = 0u64;
        while f2.load(std::sync::atomic::Ordering::Relaxed) {
            let _ = attacker.send(&first);
            let _ = attacker.send(&second);
            let _ = old.send(&second);
            let _ = attacker.send(&hello(sent + 1, [1; COOKIE_LEN]).encode(&wrong));
            sent += 1;
            s2.store(sent, std::sync::atomic::Ordering::Relaxed);
            std::thread::sleep(Duration::from_millis(1));
        }
        sent
    });
    std::thread::sleep(Duration::from_millis(100));
    let cfg = UdpConfig {
        wait: Duration::from_secs(2),
        auth,
        ..Default::default()
    };
    let mut io = UdpIo::connect(addr, cfg).expect("the keyed host gets in");
    let mut reference = Simulator::new(spring_sine(10.0, 0.5)).unwrap();
    for k in 0..200 {
        let f = io.read().unwrap().expect("frame");
        assert_eq!(f, reference.frame(), "sample {k}");
        io.write(0.2, f.seq).unwrap();
        reference.step(0.2);
    }
    // the flood ran through the session: at least 100 rounds before it stops (a count,
    // not a time, so that a loaded machine cannot fail the test)
    while sent_so_far.load(std::sync::atomic::Ordering::Relaxed) < 100 {
        std::thread::sleep(Duration::from_millis(5));
    }
    flooding.store(false, std::sync::atomic::Ordering::Relaxed);
    let rounds = flood.join().unwrap();
    // One attempt normally; a second only if a loaded machine delayed the first by 100 ms.
    let hellos = io.stats().hellos;
    assert!(hellos <= 2, "{hellos} hellos");
    let st = shut_down(io, &stop, server);
    assert!(rounds > 100, "{rounds} flood rounds");
    assert_eq!((st.sessions, st.hello_refused), (2, 0), "{st:?}");
    // Every replayed second hello dropped without a change; every forged one fails the tag.
    assert!(st.bad_cookie >= 2 * rounds - 2, "{st:?}");
    assert!(st.bad_auth >= rounds - 1, "{st:?}");
}
