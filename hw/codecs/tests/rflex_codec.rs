//! rFLEX packets against the shared vectors, escape handling, negative cases, the odometry
//! source, and round-trip properties.

use fuzzyloc_codecs::odometry::{Motion, OdometryEvent, OdometrySource};
use fuzzyloc_codecs::rflex::*;
use proptest::prelude::*;

fn hex(s: &str) -> Vec<u8> {
    s.split_whitespace()
        .map(|t| u8::from_str_radix(t, 16).unwrap())
        .collect()
}

const ODO_ON: &str = "1B 02 02 00 22 08 00 01 86 A0 00 00 00 03 0C 1B 03";
const BRAKE_RELEASE: &str = "1B 02 02 00 0C 00 0E 1B 03";
const SET_DEFAULTS: &str = "1B 02 02 00 0A 00 08 1B 03";
const REPORT_AXIS0: &str = "1B 02 02 05 21 19 00 00 00 00 00 01 23 45 00 00 \
                            01 62 BA 00 00 23 79 00 00 00 00 00 00 00 00 DB 1B 03";

fn host(m: &Message, id: u8) -> Vec<u8> {
    let mut v = Vec::new();
    encode_host(m, id, &mut v);
    v
}

fn events(bytes: &[u8]) -> Vec<PacketEvent> {
    let mut d = PacketDeframer::new();
    d.push(bytes);
    std::iter::from_fn(|| d.pop()).collect()
}

#[test]
fn host_vectors() {
    assert_eq!(
        host(
            &Message::MotSystemReportReq {
                period: 100_000,
                axis_mask: 3
            },
            0
        ),
        hex(ODO_ON)
    );
    assert_eq!(host(&Message::MotBrakeRelease, 0), hex(BRAKE_RELEASE));
    assert_eq!(host(&Message::MotSetDefaults, 0), hex(SET_DEFAULTS));
    for (h, m) in [
        (
            ODO_ON,
            Message::MotSystemReportReq {
                period: 100_000,
                axis_mask: 3,
            },
        ),
        (BRAKE_RELEASE, Message::MotBrakeRelease),
        (SET_DEFAULTS, Message::MotSetDefaults),
    ] {
        assert_eq!(
            Message::from_packet(&decode_packet(&hex(h)).unwrap()).unwrap(),
            m
        );
    }
}

#[test]
fn report_vector_decodes_to_one_metre() {
    let p = decode_packet(&hex(REPORT_AXIS0)).unwrap();
    assert_eq!((p.port, p.id, p.opcode, p.data.len()), (2, 5, 33, 25));
    let Message::MotSystemReport(r) = Message::from_packet(&p).unwrap() else {
        panic!()
    };
    assert_eq!(r.axis, 0);
    assert_eq!(r.position, 90_810);
    assert_eq!(r.velocity, 9_081);
    assert_eq!(r.timestamp, 0x12345);
    assert!((r.position as f64 / ATRVJR_TICKS_PER_M - 1.0).abs() < 1e-12);
    let mut out = Vec::new();
    encode_base(&Message::MotSystemReport(r), 5, &mut out);
    assert_eq!(out, hex(REPORT_AXIS0));
}

#[test]
fn escapes_checksum_and_truncation() {
    // A position containing 0x1B is stuffed as 1B 00 by the base and unstuffed by the reader.
    let r = MotReport {
        rv: 0,
        timestamp: 0x1B1B,
        axis: 1,
        position: 0x1B,
        velocity: -1,
        acceleration: 0,
        torque: 0,
    };
    let mut out = Vec::new();
    encode_base(&Message::MotSystemReport(r), 0x1B, &mut out);
    assert!(out.windows(2).filter(|w| w == &[0x1B, 0x00]).count() >= 4);
    let p = decode_packet(&out).unwrap();
    assert_eq!(
        Message::from_packet(&p).unwrap(),
        Message::MotSystemReport(r)
    );
    // 1B 01 inside a packet is dropped.
    let mut with_soh = hex(BRAKE_RELEASE);
    with_soh.splice(4..4, [0x1B, 0x01]);
    assert_eq!(
        decode_packet(&with_soh).unwrap(),
        decode_packet(&hex(BRAKE_RELEASE)).unwrap()
    );
    // Bad checksum.
    let mut bad = hex(BRAKE_RELEASE);
    bad[6] = 0x0F;
    assert_eq!(
        decode_packet(&bad),
        Err(PacketError::Checksum {
            computed: 0x0E,
            received: 0x0F
        })
    );
    // Truncated packet, then a good one: the good one survives.
    let mut s = hex(REPORT_AXIS0)[..12].to_vec();
    s.extend(hex(ODO_ON));
    let ev = events(&s);
    assert!(ev.contains(&PacketEvent::Rejected(PacketError::Truncated { got: 10 })));
    assert_eq!(
        ev.iter()
            .filter(|e| matches!(e, PacketEvent::Packet(_)))
            .count(),
        1
    );
    // Garbage including a lone ESC before a packet.
    let mut s = hex("00 1B 1B 55");
    s.extend(hex(SET_DEFAULTS));
    let ev = events(&s);
    assert!(matches!(ev.last(), Some(PacketEvent::Packet(p)) if p.opcode == OP_MOT_SET_DEFAULTS));
    // Length mismatch.
    assert_eq!(
        decode_packet(&hex("1B 02 02 00 0C 03 0F 1B 03")),
        Err(PacketError::LengthMismatch {
            len: 3,
            expected: 8,
            got: 5
        })
    );
    // Known opcode with the wrong data length is reported as such.
    let p = Packet {
        port: 2,
        id: 0,
        opcode: 33,
        data: vec![0; 24],
    };
    assert_eq!(
        Message::from_packet(&p),
        Err(PacketError::DataLength {
            port: 2,
            opcode: 33,
            expected: 25,
            got: 24
        })
    );
    assert_eq!(avoid_esc(0x0000_1B00), 0x0000_1C00);
    assert_eq!(avoid_esc(30_000), 30_000);
}

fn report(axis: u8, position: i32) -> Vec<u8> {
    let mut v = Vec::new();
    let r = MotReport {
        rv: 0,
        timestamp: 0,
        axis,
        position,
        velocity: 0,
        acceleration: 0,
        torque: 0,
    };
    encode_base(&Message::MotSystemReport(r), 0, &mut v);
    v
}

#[test]
fn source_requests_reports_and_integrates_both_axes_with_wrap() {
    let mut s = RflexSource::new(RflexConfig::default());
    s.start(0);
    assert_eq!(s.poll_write().unwrap(), hex(ODO_ON));
    let t = 100_000_000u64;
    let base = i32::MAX - 1000;
    s.handle_bytes(t, &report(0, base));
    s.handle_bytes(t, &report(1, 0));
    assert!(
        s.poll_sample().is_none(),
        "the first pair only sets the baseline"
    );
    // +0.1 m across the i32 wrap, +0.05 rad.
    s.handle_bytes(2 * t, &report(0, base.wrapping_add(9_081)));
    s.handle_bytes(2 * t, &report(1, 1_850));
    let smp = s.poll_sample().unwrap();
    assert_eq!(smp.stamp_ns, 2 * t);
    let Motion::TranslationRotation {
        translation_m,
        rotation_rad,
    } = smp.motion
    else {
        panic!()
    };
    assert!((translation_m - 0.1).abs() < 1e-12 && (rotation_rad - 0.05).abs() < 1e-12);
    // An absurd jump is dropped and reported.
    s.handle_bytes(3 * t, &report(0, base.wrapping_add(9_081 + 90_810 * 50)));
    s.handle_bytes(3 * t, &report(1, 1_850));
    assert!(s.poll_sample().is_none());
    let evs: Vec<_> = std::iter::from_fn(|| s.poll_event()).collect();
    assert!(
        evs.iter()
            .any(|e| matches!(e, OdometryEvent::ImplausibleJump { .. })),
        "{evs:?}"
    );
    // Silence: the request is re-sent.
    s.tick(3 * t + 1_100_000_000);
    assert_eq!(s.poll_write().unwrap(), hex(ODO_ON));
    assert_eq!(s.counters().timeouts, 1);
    // Shutdown turns reports off.
    let off = s.shutdown_bytes();
    assert_eq!(
        Message::from_packet(&decode_packet(&off).unwrap()).unwrap(),
        Message::MotSystemReportReq {
            period: 0,
            axis_mask: 0
        }
    );
}

fn arb_message() -> impl Strategy<Value = Message> {
    prop_oneof![
        (any::<u32>(), any::<u32>())
            .prop_map(|(period, axis_mask)| Message::MotSystemReportReq { period, axis_mask }),
        (
            any::<u32>(),
            any::<u32>(),
            0u8..2,
            any::<i32>(),
            any::<i32>(),
            any::<i32>(),
            any::<i32>()
        )
            .prop_map(
                |(rv, timestamp, axis, position, velocity, acceleration, torque)| {
                    Message::MotSystemReport(MotReport {
                        rv,
                        timestamp,
                        axis,
                        position,
                        velocity,
                        acceleration,
                        torque,
                    })
                }
            ),
        (
            any::<u8>(),
            any::<u32>(),
            any::<u32>(),
            any::<u32>(),
            0u8..2
        )
            .prop_map(|(axis, velocity, acceleration, torque, direction)| {
                Message::MotAxisSetDir {
                    axis,
                    velocity,
                    acceleration,
                    torque,
                    direction,
                }
            }),
        Just(Message::MotSetDefaults),
        Just(Message::MotBrakeSet),
        Just(Message::MotBrakeRelease),
        Just(Message::SysStatusRequest),
        (any::<u32>(), any::<u32>(), any::<u8>()).prop_map(|(timestamp, volts, brake)| {
            Message::SysStatus {
                timestamp,
                volts,
                brake,
            }
        }),
        (
            3u8..=6,
            any::<u8>(),
            any::<u8>(),
            proptest::collection::vec(any::<u8>(), 0..40)
        )
            .prop_map(|(port, id, opcode, data)| Message::Other(Packet {
                port,
                id,
                opcode,
                data
            })),
    ]
}

proptest! {
    #[test]
    fn every_message_round_trips_through_the_stuffed_stream(
        msgs in proptest::collection::vec((arb_message(), any::<u8>()), 1..8),
        garbage in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..6), 8),
        cut in any::<prop::sample::Index>(),
    ) {
        let mut stream = Vec::new();
        for (i, (m, id)) in msgs.iter().enumerate() {
            // Garbage without ESC between packets (an ESC in garbage could eat a packet start,
            // which is the protocol's ambiguity, not the decoder's).
            stream.extend(garbage[i].iter().filter(|&&b| b != ESC));
            encode_base(m, *id, &mut stream);
        }
        let split = cut.index(stream.len() + 1);
        let mut d = PacketDeframer::new();
        d.push(&stream[..split]);
        let mut got = Vec::new();
        while let Some(e) = d.pop() { got.push(e); }
        d.push(&stream[split..]);
        while let Some(e) = d.pop() { got.push(e); }
        let decoded: Vec<(Message, u8)> = got.into_iter().filter_map(|e| match e {
            PacketEvent::Packet(p) => Some((Message::from_packet(&p).unwrap(), p.id)),
            PacketEvent::Rejected(err) => panic!("rejected {err}"),
            PacketEvent::Skipped { .. } => None,
        }).collect();
        // `Other` packets carry their own id.
        let want: Vec<(Message, u8)> = msgs.iter().map(|(m, id)| match m {
            Message::Other(p) => (m.clone(), p.id),
            _ => (m.clone(), *id),
        }).collect();
        prop_assert_eq!(decoded, want);
    }

    #[test]
    fn host_encoding_is_plain_when_values_avoid_esc(v in any::<u32>(), a in any::<u32>()) {
        let m = Message::MotAxisSetDir {
            axis: 0, velocity: avoid_esc(v), acceleration: avoid_esc(a), torque: 30_000, direction: 1,
        };
        let bytes = host(&m, 0);
        // Only the framing contains 0x1B (data and checksum never do).
        prop_assert!(!bytes[2..bytes.len() - 2].contains(&ESC));
        prop_assert_eq!(Message::from_packet(&decode_packet(&bytes).unwrap()).unwrap(), m);
    }
}
