use super::*;
use crate::io::{PlantIo, SensorFrame};
use crate::sim::Simulator;
use crate::testing::spring_sine;
use hmac::{Hmac, Mac};
use sha2::Sha256;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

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
    assert_eq!(&b[..8], b"EXT4\x01\x00\x01\x01");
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
    let doc = "45 58 54 34 01 00 01 01  ef cd ab 89 67 45 23 01 \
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

/// Lock-step over loopback reproduces the in-process simulator bit for bit,
/// with and without a key.
#[test]
fn loopback_lockstep_matches_in_process() {
    for auth in [
        Auth::none(),
        Auth::with_key(b"0123456789abcdef0123456789abcdef").unwrap(),
    ] {
        let cfg = spring_sine(10.0, 0.5);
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

/// A cookie holds for its address, session id and 1-2 cookie periods only.
#[test]
fn cookies_are_bound_to_address_session_and_time() {
    let jar = CookieJar::with_secret(&[9; 32]);
    let a: std::net::SocketAddr = "127.0.0.1:4000".parse().unwrap();
    let b: std::net::SocketAddr = "127.0.0.1:4001".parse().unwrap();
    let c6: std::net::SocketAddr = "[::1]:4000".parse().unwrap();
    let p = COOKIE_PERIOD_NS;
    let t = 5 * p;
    let c = jar.make(t, a, 7);
    assert_ne!(c, [0; COOKIE_LEN]);
    assert!(jar.verify(t, a, 7, &c));
    assert!(jar.verify(t + 2 * p - 1, a, 7, &c), "the next period too");
    assert!(!jar.verify(t + 2 * p, a, 7, &c), "expired");
    assert!(!jar.verify(t - 1, a, 7, &c), "not before it was made");
    assert!(!jar.verify(t, b, 7, &c), "another port");
    assert!(!jar.verify(t, c6, 7, &c), "another address");
    assert!(!jar.verify(t, a, 8, &c), "another session");
    assert!(!jar.verify(t, a, 7, &[0; COOKIE_LEN]), "no cookie");
    assert!(
        !CookieJar::with_secret(&[8; 32]).verify(t, a, 7, &c),
        "another secret"
    );
    let h = Packet::Hello {
        session: 7,
        cookie: c,
        shape: Shape::ONE,
    };
    assert_eq!(
        Packet::decode(&h.encode(&Auth::none()), &Auth::none()).unwrap(),
        h
    );
}

/// A version-2 (or -1) datagram is refused as another version, with a message
/// that says so; foreign magic stays a magic error.
#[test]
fn older_protocol_versions_are_refused_by_name() {
    let mut b = Packet::Bye { session: 1 }.encode(&Auth::none());
    b[3] = b'2';
    let e = Packet::decode(&b, &Auth::none()).unwrap_err();
    assert_eq!(e, DecodeError::Version(2));
    assert!(
        e.to_string()
            .contains("protocol version 2; this side speaks version 4"),
        "{e}"
    );
    b[..4].copy_from_slice(b"XYZ3");
    assert!(matches!(
        Packet::decode(&b, &Auth::none()),
        Err(DecodeError::Magic(_))
    ));
}

/// Protocol 4's arm frames: sized by the shape (3 joints, 3 forces: 120 bytes), the
/// fields where docs/udp-protocol.md puts them, and a datagram whose length or shape
/// does not match refused before its tag is read.
#[test]
fn arm_frames_are_sized_by_their_shape_and_checked() {
    let auth = Auth::with_key(b"0123456789abcdef0123456789abcdef").unwrap();
    let s3 = Shape::arm(3).unwrap();
    assert_eq!(
        (s3.packet_len(), Shape::ONE.packet_len()),
        (120, PACKET_LEN)
    );
    let frame = ArmWireFrame {
        joints: 3,
        seq: 9,
        t_ns: 9_000_000,
        q: [0.3, -0.6, 0.3, 0.0, 0.0, 0.0],
        f_h: [1.5, -2.5, 0.25],
    };
    let p = Packet::ArmSensor {
        session: 5,
        frame,
        status: 1,
    };
    let b = p.encode_any(&auth);
    assert_eq!(b.len(), 120);
    assert_eq!(&b[..8], b"EXT4\x01\x00\x03\x03");
    let f64_at = |at: usize| f64::from_le_bytes(b[at..at + 8].try_into().unwrap());
    assert_eq!(
        [32, 40, 48, 56, 64, 72].map(f64_at),
        [0.3, -0.6, 0.3, 1.5, -2.5, 0.25]
    );
    assert_eq!(&b[80..84], &1u32.to_le_bytes());
    assert_eq!(Packet::decode(&b, &auth).unwrap(), p);
    let c = Packet::ArmCommand {
        session: 5,
        joints: 3,
        seq: 9,
        t_ns: 1,
        tau: [1.0, 2.0, 3.0, 0.0, 0.0, 0.0],
        cmd_seq: 4,
        flags: 1,
    };
    let cb = c.encode_any(&auth);
    assert_eq!((cb.len(), &cb[56..64]), (120, &4u64.to_le_bytes()[..]));
    assert_eq!(Packet::decode(&cb, &auth).unwrap(), c);
    // truncated to the one-joint length, or padded: refused by length
    assert_eq!(
        Packet::decode(&b[..88], &auth),
        Err(DecodeError::Length(88))
    );
    let mut long = b.to_vec();
    long.extend_from_slice(&[0; 8]);
    assert_eq!(Packet::decode(&long, &auth), Err(DecodeError::Length(128)));
    // a shape this side cannot carry: 7 joints, or 2 force channels
    for (j, f) in [(7u8, 3u8), (0, 3), (3, 2)] {
        let mut x = b.to_vec();
        x[6] = j;
        x[7] = f;
        assert_eq!(Packet::decode(&x, &auth), Err(DecodeError::Shape(j, f)));
    }
    assert!(DecodeError::Shape(7, 3)
        .to_string()
        .starts_with("datagram shape is 7 joint(s), 3 force channel(s); expected 1..=6 joints"));
    assert_eq!(Shape::arm(7), None);
    assert_eq!(Shape::arm(0), None);
}
