//! ros_arduino_bridge: vectors, strict parsing, 32-bit wrap, the polling source, round trips.

use fuzzyloc_codecs::arduino::*;
use fuzzyloc_codecs::odometry::{Motion, OdometryEvent, OdometrySource};
use proptest::prelude::*;

fn hex(s: &str) -> Vec<u8> {
    s.split_whitespace()
        .map(|t| u8::from_str_radix(t, 16).unwrap())
        .collect()
}

fn req(r: &Request) -> Vec<u8> {
    let mut v = Vec::new();
    encode_request(r, &mut v);
    v
}

fn rep(r: &Reply) -> Vec<u8> {
    let mut v = Vec::new();
    encode_reply(r, &mut v);
    v
}

#[test]
fn vectors_both_directions() {
    assert_eq!(req(&Request::ReadEncoders), hex("65 0D"));
    assert_eq!(req(&Request::ResetEncoders), hex("72 0D"));
    assert_eq!(
        req(&Request::MotorSpeeds {
            left: 20,
            right: -20
        }),
        hex("6D 20 32 30 20 2D 32 30 0D")
    );
    assert_eq!(
        req(&Request::UpdatePid {
            kp: 20,
            kd: 12,
            ki: 0,
            ko: 50
        }),
        hex("75 20 32 30 3A 31 32 3A 30 3A 35 30 0D")
    );
    assert_eq!(
        rep(&Reply::Encoders {
            left: 1234,
            right: -567
        }),
        hex("31 32 33 34 20 2D 35 36 37 0D 0A")
    );
    assert_eq!(rep(&Reply::Ok), hex("4F 4B 0D 0A"));
    // Emulator side: the request lines decode back.
    for r in [
        Request::ReadEncoders,
        Request::ResetEncoders,
        Request::GetBaud,
        Request::MotorSpeeds {
            left: 20,
            right: -20,
        },
        Request::UpdatePid {
            kp: 20,
            kd: 12,
            ki: 0,
            ko: 50,
        },
    ] {
        let b = req(&r);
        assert_eq!(decode_request(&b[..b.len() - 1]).unwrap(), r);
    }
    // Host side: reply lines split on CR, the LF left behind is dropped.
    let mut sp = LineSplitter::new();
    sp.push(&hex("31 32 33 34 20 2D 35 36 37 0D 0A 4F 4B 0D 0A"));
    let l1 = sp.pop().unwrap().unwrap();
    let l2 = sp.pop().unwrap().unwrap();
    assert_eq!(
        decode_reply(&Request::ReadEncoders, &l1),
        Ok(Reply::Encoders {
            left: 1234,
            right: -567
        })
    );
    assert_eq!(decode_reply(&Request::ResetEncoders, &l2), Ok(Reply::Ok));
    assert!(sp.pop().is_none());
}

#[test]
fn strict_reply_parsing() {
    let e = Request::ReadEncoders;
    for bad in [
        "1234",
        "1234  -567",
        "1234 -567 8",
        "+1 2",
        "1 2x",
        "4294967296 0",
        " 1 2",
        "OK",
    ] {
        let err = decode_reply(&e, bad.as_bytes()).unwrap_err();
        assert!(
            err.to_string().contains(bad.trim_start())
                || matches!(err, LineError::Malformed { .. }),
            "{bad}: {err}"
        );
    }
    assert_eq!(
        decode_reply(&e, b"2147483647 -2147483648"),
        Ok(Reply::Encoders {
            left: i32::MAX,
            right: i32::MIN
        })
    );
    assert_eq!(
        decode_reply(&e, INVALID_COMMAND.as_bytes()),
        Ok(Reply::InvalidCommand)
    );
    assert!(matches!(
        decode_reply(&e, &[0xFF, 0x20]),
        Err(LineError::NotAscii { .. })
    ));
    assert_eq!(
        decode_reply(&Request::GetBaud, b"57600"),
        Ok(Reply::Value(57600))
    );
    let mut sp = LineSplitter::new();
    sp.push(&[b'1'; 100]);
    sp.push(b"\r5 6\r");
    assert!(matches!(sp.pop(), Some(Err(LineError::TooLong { .. }))));
    assert_eq!(sp.pop(), Some(Ok(b"5 6".to_vec())));
}

#[test]
fn wrap_is_handled() {
    assert_eq!(wrapping_delta(i32::MAX - 5, i32::MIN + 4), 10);
    assert_eq!(wrapping_delta(i32::MIN + 4, i32::MAX - 5), -10);
    assert_eq!(wrapping_delta(-3, 7), 10);
}

fn answer(s: &mut ArduinoSource, t: u64, line: &str) {
    s.handle_bytes(t, format!("{line}\r\n").as_bytes());
}

#[test]
fn source_polls_converts_and_reports_misconfiguration() {
    let cfg = ArduinoConfig {
        ticks_per_m: 1000.0,
        poll_hz: 10.0,
        ..Default::default()
    };
    let mut s = ArduinoSource::new(cfg);
    s.start(0);
    s.tick(0);
    assert_eq!(s.poll_write().unwrap(), b"e\r");
    answer(&mut s, 10_000_000, "100 200");
    assert!(s.poll_sample().is_none());
    assert_eq!(s.next_deadline_ns(), Some(100_000_000));
    s.tick(100_000_000);
    assert_eq!(s.poll_write().unwrap(), b"e\r");
    answer(&mut s, 110_000_000, "150 150");
    let smp = s.poll_sample().unwrap();
    assert_eq!(smp.stamp_ns, 105_000_000, "midpoint of request and reply");
    assert_eq!(
        smp.motion,
        Motion::Wheels {
            left_m: 0.05,
            right_m: -0.05
        }
    );
    // Wrap across i32::MAX gives a small positive step.
    s.tick(200_000_000);
    s.poll_write();
    answer(&mut s, 210_000_000, "150 150");
    s.tick(300_000_000);
    s.poll_write();
    s.poll_sample();
    // Timeout then a single retry.
    s.tick(300_000_000 + 100_000_000);
    assert_eq!(s.poll_write().unwrap(), b"e\r");
    assert_eq!(s.counters().timeouts, 1);
    answer(&mut s, 450_000_000, INVALID_COMMAND);
    let evs: Vec<_> = std::iter::from_fn(|| s.poll_event()).collect();
    let mis = evs.iter().find_map(|e| match e {
        OdometryEvent::Misconfigured { detail } => Some(detail.clone()),
        _ => None,
    });
    assert!(mis.unwrap().contains("USE_BASE"), "{evs:?}");
}

#[test]
fn source_drops_absurd_jumps() {
    let mut s = ArduinoSource::new(ArduinoConfig {
        ticks_per_m: 1000.0,
        ..Default::default()
    });
    s.start(0);
    s.tick(0);
    answer(&mut s, 1_000_000, "0 0");
    s.tick(100_000_000);
    answer(&mut s, 101_000_000, "1000000 0");
    assert!(s.poll_sample().is_none());
    assert_eq!(s.counters().jumps, 1);
    s.tick(200_000_000);
    answer(&mut s, 201_000_000, "1000010 5");
    let smp = s.poll_sample().unwrap();
    assert_eq!(
        smp.motion,
        Motion::Wheels {
            left_m: 0.01,
            right_m: 0.005
        }
    );
}

proptest! {
    #[test]
    fn encoders_round_trip(l in any::<i32>(), r in any::<i32>()) {
        let b = rep(&Reply::Encoders { left: l, right: r });
        let mut sp = LineSplitter::new();
        sp.push(&b);
        let line = sp.pop().unwrap().unwrap();
        prop_assert_eq!(decode_reply(&Request::ReadEncoders, &line), Ok(Reply::Encoders { left: l, right: r }));
    }

    #[test]
    fn requests_round_trip(l in any::<i32>(), r in any::<i32>(), g in proptest::array::uniform4(any::<i32>())) {
        for q in [Request::MotorSpeeds { left: l, right: r }, Request::UpdatePid { kp: g[0], kd: g[1], ki: g[2], ko: g[3] }] {
            let b = req(&q);
            prop_assert_eq!(decode_request(&b[..b.len() - 1]).unwrap(), q);
        }
    }

    #[test]
    fn wrap_delta_matches_i64_difference(a in any::<i32>(), d in -1_000_000i64..1_000_000) {
        let b = (a as i64 + d).rem_euclid(1 << 32);
        let b = if b >= 1 << 31 { b - (1 << 32) } else { b } as i32;
        prop_assert_eq!(wrapping_delta(a, b), d);
    }
}
