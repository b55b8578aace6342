//! Stable-toolchain fuzzer for the protocol decoders (cargo-fuzz needs nightly): mutates valid
//! seed telegrams (bit flips, byte insertions/deletions, splices, truncations, random chunking)
//! for a bounded time per target and asserts invariants; any violation panics with the seed and
//! iteration so it can be replayed.
//!
//! Usage: `cargo run --release -p fuzzyloc-hw --example fuzz_decoders -- [TARGET|all] [SECONDS] [SEED]`
//! Targets: lms (deframer + reply/command decoders), session (LMS session state machine),
//! rflex, arduino. `scripts/fuzz-decoders.sh` runs all of them.

use std::time::{Duration, Instant};

use fuzzyloc_codecs::arduino::{self, LineSplitter, MAX_LINE};
use fuzzyloc_codecs::odometry::OdometrySource;
use fuzzyloc_codecs::rflex::{self, Message, PacketDeframer, PacketEvent};
use fuzzyloc_codecs::sick::protocol::*;
use fuzzyloc_codecs::sick::session::{Action, Session, SessionConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn lms_seeds() -> Vec<Vec<u8>> {
    let mut seeds = Vec::new();
    let mut push = |r: Reply| {
        let mut f = vec![ACK];
        encode_reply(&r, StatusByte::OK, &mut f);
        seeds.push(f);
    };
    push(Reply::ModeSwitch(ModeSwitchResult::Ok));
    push(Reply::PowerOn {
        text: b"LMS200;301063;V02.10 ".to_vec(),
    });
    push(Reply::Variant {
        accepted: true,
        variant: Variant::A180_R50,
    });
    push(Reply::Config(LmsConfig::factory(34, Units::Millimetres)));
    push(Reply::Status(Box::new(LmsStatus::synthetic(
        0x24,
        Variant::A180_R50,
        Units::Millimetres,
        MeasuringMode::DEFAULT,
        Baud::B38400,
    ))));
    for n in [181usize, 361, 401] {
        push(Reply::Scan(ScanTelegram {
            info: ScanInfo {
                n_values: n as u16,
                partial_index: 0,
                partial: false,
                bit10: false,
                units: Units::Millimetres,
            },
            values: (0..n).map(|i| (i * 37 % 8192) as u16).collect(),
            realtime_index: None,
        }));
    }
    for c in [
        Command::SwitchMode(OperatingMode::Continuous),
        Command::SetVariant(Variant::A100_R25),
        Command::WriteConfig(LmsConfig::factory(35, Units::Centimetres)),
    ] {
        let mut f = Vec::new();
        encode(&c, &mut f);
        seeds.push(f);
    }
    seeds
}

fn mutate(rng: &mut ChaCha8Rng, seeds: &[Vec<u8>]) -> Vec<u8> {
    let mut s: Vec<u8> = Vec::new();
    for _ in 0..rng.gen_range(1..6) {
        s.extend_from_slice(&seeds[rng.gen_range(0..seeds.len())]);
    }
    for _ in 0..rng.gen_range(0..8) {
        if s.is_empty() {
            break;
        }
        let i = rng.gen_range(0..s.len());
        match rng.gen_range(0..6) {
            0 => s[i] ^= 1 << rng.gen_range(0..8),
            1 => s[i] = rng.gen(),
            2 => s.insert(i, rng.gen()),
            3 => {
                s.remove(i);
            }
            4 => s.truncate(i),
            _ => {
                let j = rng.gen_range(0..s.len());
                let (a, b) = (i.min(j), i.max(j));
                let chunk = s[a..b].to_vec();
                s.splice(i..i, chunk);
            }
        }
    }
    s
}

fn chunks<'a>(rng: &mut ChaCha8Rng, s: &'a [u8]) -> Vec<&'a [u8]> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < s.len() {
        let n = rng.gen_range(1..=64).min(s.len() - i);
        out.push(&s[i..i + n]);
        i += n;
    }
    out
}

fn fuzz_lms(rng: &mut ChaCha8Rng, seeds: &[Vec<u8>]) {
    let s = mutate(rng, seeds);
    let cfg = if rng.gen() {
        DeframerConfig::FROM_LMS
    } else {
        DeframerConfig {
            address: None,
            ack_nak_tokens: true,
        }
    };
    let mut d = Deframer::new(cfg);
    let mut f = Vec::new();
    let mut accounted = 0usize;
    let mut check = |ev: DeframeEvent, f: &Vec<u8>| {
        accounted += match ev {
            DeframeEvent::Frame { len } => {
                assert_eq!(len, f.len());
                assert!(
                    len <= MAX_LEN + FRAME_OVERHEAD,
                    "frame of {len} bytes over the cap"
                );
                parse_frame(f).expect("a frame out of the deframer has a valid CRC and length");
                if f[1] == ADDR_FROM_LMS {
                    if let Ok(t) = decode_reply(f) {
                        // Idempotent: decode(encode(decode(x))) == decode(x).
                        let mut e = Vec::new();
                        encode_reply(&t.reply, t.status, &mut e);
                        assert_eq!(decode_reply(&e).expect("re-encoded reply decodes"), t);
                        if let Reply::Scan(sc) = &t.reply {
                            let mut r = Vec::new();
                            values_to_ranges_m(
                                &sc.values,
                                sc.info.units,
                                MeasuringMode::DEFAULT,
                                &mut r,
                            );
                            let max = max_range_m(sc.info.units, MeasuringMode::DEFAULT);
                            assert!(r.iter().all(|x| x.is_nan() || (*x >= 0.0 && *x <= max)));
                        }
                    }
                } else if let Ok(c) = decode_command(f) {
                    let mut e = Vec::new();
                    encode(&c, &mut e);
                    assert_eq!(decode_command(&e).expect("re-encoded command decodes"), c);
                }
                len
            }
            DeframeEvent::Skipped { bytes } => bytes,
            _ => 1,
        };
    };
    for c in chunks(rng, &s) {
        d.push(c);
        while let Some(ev) = d.pop(&mut f) {
            check(ev, &f);
        }
    }
    d.flush();
    while let Some(ev) = d.pop(&mut f) {
        check(ev, &f);
    }
    assert_eq!(d.buffered(), 0, "flush must drain everything");
    assert_eq!(
        accounted,
        s.len(),
        "every byte is accounted for exactly once"
    );
    // Direct decoders on arbitrary slices never panic.
    let _ = decode_reply(&s);
    let _ = decode_command(&s);
}

fn fuzz_session(rng: &mut ChaCha8Rng, seeds: &[Vec<u8>]) {
    let mut s = Session::new(SessionConfig {
        bauds: vec![Baud::B9600, Baud::B38400],
        target_baud: Baud::B38400,
        ..SessionConfig::default()
    });
    let mut now = 1_000_000_000u64;
    s.start(now);
    let mut last_seq = None;
    for _ in 0..rng.gen_range(1..30) {
        now += rng.gen_range(0..400_000_000);
        if rng.gen_bool(0.8) {
            let m = mutate(rng, seeds);
            for c in chunks(rng, &m) {
                s.handle_bytes(now, c);
            }
        } else {
            s.tick(now);
        }
        while let Some(a) = s.poll_action() {
            if let Action::Scan(sc) = a {
                assert_eq!(sc.ranges_m.len(), sc.raw.len());
                assert!(sc.stamp_ns <= now, "scan stamped in the future");
                if let Some(p) = last_seq {
                    assert!(sc.seq > p, "seq must increase");
                }
                last_seq = Some(sc.seq);
                s.recycle(sc);
            }
        }
        if let Some(d) = s.next_deadline_ns() {
            assert!(
                d >= now.saturating_sub(60_000_000_000),
                "deadline far in the past"
            );
        }
    }
}

fn rflex_seeds() -> Vec<Vec<u8>> {
    let r = rflex::MotReport {
        rv: 1,
        timestamp: 0x1B1B_0001,
        axis: 1,
        position: 0x1B00_1B1B,
        velocity: -7,
        acceleration: 3,
        torque: 9,
    };
    let mut seeds = Vec::new();
    for m in [
        Message::MotSystemReport(r),
        Message::MotSystemReportReq {
            period: 100_000,
            axis_mask: 3,
        },
        Message::SysStatus {
            timestamp: 5,
            volts: 2600,
            brake: 1,
        },
        Message::MotBrakeRelease,
    ] {
        let mut b = Vec::new();
        rflex::encode_base(&m, 0x1B, &mut b);
        seeds.push(b);
    }
    seeds
}

fn fuzz_rflex(rng: &mut ChaCha8Rng, seeds: &[Vec<u8>]) {
    let s = mutate(rng, seeds);
    let mut d = PacketDeframer::new();
    for c in chunks(rng, &s) {
        d.push(c);
        while let Some(ev) = d.pop() {
            if let PacketEvent::Packet(p) = ev {
                assert_eq!(rflex::checksum(p.port, p.id, p.opcode, &p.data), {
                    let mut b = Vec::new();
                    rflex::encode_packet(&p, rflex::Escaping::Verbatim, &mut b);
                    b[b.len() - 3]
                });
                if let Ok(m) = Message::from_packet(&p) {
                    assert_eq!(m.to_packet(p.id), p, "typed message round trip");
                }
            }
        }
    }
}

fn fuzz_arduino(rng: &mut ChaCha8Rng) {
    let seeds: Vec<Vec<u8>> = vec![
        b"1234 -567\r\n".to_vec(),
        b"OK\r\n".to_vec(),
        b"Invalid Command\r\n".to_vec(),
        b"-2147483648 2147483647\r\n".to_vec(),
        b"m 20 -20\r".to_vec(),
        b"u 20:12:0:50\r".to_vec(),
    ];
    let s = mutate(rng, &seeds);
    let mut sp = LineSplitter::new();
    for c in chunks(rng, &s) {
        sp.push(c);
        while let Some(l) = sp.pop() {
            let Ok(line) = l else { continue };
            assert!(line.len() <= MAX_LINE && !line.contains(&b'\r'));
            if let Ok(arduino::Reply::Encoders { left, right }) =
                arduino::decode_reply(&arduino::Request::ReadEncoders, &line)
            {
                let mut b = Vec::new();
                arduino::encode_reply(&arduino::Reply::Encoders { left, right }, &mut b);
                assert_eq!(
                    &b[..b.len() - 2],
                    &line[..],
                    "strict parse: canonical text only"
                );
            }
            if let Ok(r) = arduino::decode_request(&line) {
                let mut b = Vec::new();
                arduino::encode_request(&r, &mut b);
                assert_eq!(arduino::decode_request(&b[..b.len() - 1]).unwrap(), r);
            }
        }
    }
    // The source never panics on garbage either.
    let mut src = arduino::ArduinoSource::new(arduino::ArduinoConfig::default());
    src.start(0);
    src.tick(0);
    src.handle_bytes(1_000_000, &s);
    while src.poll_sample().is_some() {}
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let target = args.get(1).map(String::as_str).unwrap_or("all");
    let secs: f64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(5.0);
    let seed: u64 = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(0x5EED);
    let targets: Vec<&str> = if target == "all" {
        vec!["lms", "session", "rflex", "arduino"]
    } else {
        vec![target]
    };
    let lms = lms_seeds();
    let rf = rflex_seeds();
    for t in targets {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let end = Instant::now() + Duration::from_secs_f64(secs);
        let mut n = 0u64;
        while Instant::now() < end {
            for _ in 0..64 {
                match t {
                    "lms" => fuzz_lms(&mut rng, &lms),
                    "session" => fuzz_session(&mut rng, &lms),
                    "rflex" => fuzz_rflex(&mut rng, &rf),
                    "arduino" => fuzz_arduino(&mut rng),
                    other => {
                        eprintln!(
                            "unknown target {other:?}: use lms, session, rflex, arduino or all"
                        );
                        std::process::exit(2);
                    }
                }
                n += 1;
            }
        }
        println!("{t}: {n} cases in {secs} s, seed {seed}, all invariants held");
    }
}
