//! Bounded fuzzing of the UDP protocol: the decoder, the sequence window, and
//! a plant server under a random stream of attacker datagrams (127.0.0.1 only).
//! Case counts keep the file to about a second.

use extender_core::io::SensorFrame;
use extender_core::sim::Simulator;
use extender_core::testing::spring_sine;
use extender_core::udp::{
    bind_server, serve, ArmWireFrame, Auth, Packet, SeqVerdict, SeqWindow, ServeOptions, Shape,
    PACKET_LEN,
};
use proptest::prelude::*;
use std::net::UdpSocket;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

const KEY: &[u8] = b"fuzzing key fuzzing key fuzzing key!";

fn arb_packet() -> impl Strategy<Value = Packet> {
    let frame = (any::<u64>(), any::<u64>(), any::<f64>(), any::<f64>())
        .prop_map(|(seq, t_ns, q, f_h)| SensorFrame { seq, t_ns, q, f_h });
    prop_oneof![
        (any::<u64>(), frame, any::<u32>()).prop_map(|(session, frame, status)| Packet::Sensor {
            session,
            frame,
            status
        }),
        (any::<[u64; 4]>(), any::<f64>(), any::<u8>()).prop_map(
            |([session, seq, t_ns, cmd_seq], u, flags)| {
                Packet::Command {
                    session,
                    seq,
                    t_ns,
                    u,
                    cmd_seq,
                    flags,
                }
            }
        ),
        (any::<u64>(), any::<[u8; 16]>(), arb_shape()).prop_map(|(session, cookie, shape)| {
            Packet::Hello {
                session,
                cookie,
                shape,
            }
        }),
        (any::<u64>(), any::<[u8; 16]>(), arb_shape()).prop_map(|(session, cookie, shape)| {
            Packet::Challenge {
                session,
                cookie,
                shape,
            }
        }),
        any::<u64>().prop_map(|session| Packet::Bye { session }),
        // an arm's frame and command: 1..=6 joints, the unused slots zero (as decoded)
        (
            1u8..=6,
            any::<[u64; 3]>(),
            any::<[f64; 6]>(),
            any::<[f64; 3]>(),
            any::<u32>()
        )
            .prop_map(|(joints, [session, seq, t_ns], mut q, f_h, status)| {
                q[joints as usize..].fill(0.0);
                Packet::ArmSensor {
                    session,
                    frame: ArmWireFrame {
                        joints,
                        seq,
                        t_ns,
                        q,
                        f_h,
                    },
                    status,
                }
            }),
        (1u8..=6, any::<[u64; 4]>(), any::<[f64; 6]>(), any::<u8>()).prop_map(
            |(joints, [session, seq, t_ns, cmd_seq], mut tau, flags)| {
                tau[joints as usize..].fill(0.0);
                Packet::ArmCommand {
                    session,
                    joints,
                    seq,
                    t_ns,
                    tau,
                    cmd_seq,
                    flags,
                }
            }
        ),
    ]
}

fn arb_shape() -> impl Strategy<Value = Shape> {
    (any::<u8>(), any::<u8>()).prop_map(|(joints, forces)| Shape { joints, forces })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(500))]

    #[test]
    fn random_bytes_never_decode_under_a_key(bytes in prop::collection::vec(any::<u8>(), 0..300)) {
        let _ = Packet::decode(&bytes, &Auth::none()); // no panic
        prop_assert!(Packet::decode(&bytes, &Auth::with_key(KEY).unwrap()).is_err());
    }

    #[test]
    fn a_sealed_packet_round_trips_and_any_change_fails(
        p in arb_packet(),
        flips in prop::collection::vec((0..PACKET_LEN, 1u8..=255), 1..4),
    ) {
        let auth = Auth::with_key(KEY).unwrap();
        let b = p.encode_any(&auth).to_vec();
        let back = Packet::decode(&b, &auth).unwrap();
        // Bit-exact (f64 compared through their bits: NaN travels as sent).
        prop_assert_eq!(back.encode_any(&auth).to_vec(), b.clone());
        let mut x = b.clone();
        for (at, m) in flips {
            x[at % b.len()] ^= m;
        }
        if x != b {
            prop_assert!(Packet::decode(&x, &auth).is_err());
        }
    }

    /// Accepted numbers strictly increase; a single number far outside never
    /// blocks the next in-window one; a forward run of three resyncs.
    #[test]
    fn seq_window_invariants(start in 0u64..1_000_000, steps in prop::collection::vec(
        prop_oneof![
            (1u64..=1000).prop_map(|d| (d, false)),      // in-window advance
            any::<u64>().prop_map(|x| (x, true)),         // arbitrary absolute number
        ], 1..100)) {
        let mut w = SeqWindow::new(1000);
        prop_assert_eq!(w.check(start), SeqVerdict::Fresh);
        for (x, absolute) in steps {
            let last = w.last().unwrap();
            if absolute {
                let v = w.check(x);
                if matches!(v, SeqVerdict::Fresh | SeqVerdict::Resync) {
                    prop_assert!(x > last);
                    prop_assert!(v == SeqVerdict::Resync || x - last <= 1000);
                } else {
                    prop_assert_eq!(w.last(), Some(last));
                }
            } else if let Some(next) = last.checked_add(x) {
                prop_assert_eq!(w.check(next), SeqVerdict::Fresh, "locked out after {}", last);
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(12))]

    /// Random attacker datagrams (any kind, session, numbers; sealed without the
    /// key, or unsealed against an unkeyed server; sent from another port)
    /// between the legitimate host's lock-step commands: the frames match the
    /// reference driven by the legitimate commands alone.
    #[test]
    fn random_attack_streams_never_drive_the_plant(
        keyed in any::<bool>(),
        attacks in prop::collection::vec((0u64..40, arb_packet()), 0..60),
    ) {
        let auth = if keyed { Auth::with_key(KEY).unwrap() } else { Auth::none() };
        let (sock, addr) = bind_server("127.0.0.1:0".parse().unwrap(), false).unwrap();
        let stop = Arc::new(AtomicBool::new(false));
        let (s2, a2) = (stop.clone(), auth.clone());
        let server = std::thread::spawn(move || {
            serve(&sock, &spring_sine(10.0, 0.5), &ServeOptions { once: true, auth: a2, ..Default::default() }, &s2)
                .unwrap()
        });
        let host = UdpSocket::bind("127.0.0.1:0").unwrap();
        host.connect(addr).unwrap();
        host.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
        let attacker = UdpSocket::bind("127.0.0.1:0").unwrap();
        attacker.connect(addr).unwrap();
        let attacker_auth = if keyed { Auth::with_key(b"not the key, not the key, not it!").unwrap() } else { Auth::none() };
        let session = 0xabad_1dea_u64;
        let mut buf = [0u8; 128];
        host.send(&Packet::Hello { session, cookie: [0; 16], shape: Shape::ONE }.encode(&auth)).unwrap();
        let n = host.recv(&mut buf).unwrap();
        let Packet::Challenge { cookie, .. } = Packet::decode(&buf[..n], &auth).unwrap() else {
            panic!("expected a challenge")
        };
        let mut recv = || {
            let n = host.recv(&mut buf).unwrap();
            match Packet::decode(&buf[..n], &auth).unwrap() {
                Packet::Sensor { frame, .. } => frame,
                p => panic!("{p:?}"),
            }
        };
        host.send(&Packet::Hello { session, cookie, shape: Shape::ONE }.encode(&auth)).unwrap();
        let mut f = recv();
        let mut reference = Simulator::new(spring_sine(10.0, 0.5)).unwrap();
        for k in 0..40u64 {
            prop_assert_eq!(f, reference.frame(), "sample {}", k);
            for (_, p) in attacks.iter().filter(|(at, _)| *at == k) {
                attacker.send(&p.encode(&attacker_auth)).unwrap();
            }
            let u = 0.3 * (k as f64 * 0.1).cos();
            let c = Packet::Command { session, seq: f.seq, t_ns: 0, u, cmd_seq: k, flags: 1 };
            host.send(&c.encode(&auth)).unwrap();
            reference.step(u);
            f = recv();
        }
        host.send(&Packet::Bye { session }.encode(&auth)).unwrap();
        let st = server.join().unwrap();
        prop_assert_eq!((st.sessions, st.commands), (1, 40));
    }
}
