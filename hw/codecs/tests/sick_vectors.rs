//! SICK LMS 2xx codec against protocol vectors (bytes carried here as literals), plus negative
//! and resync cases.

use fuzzyloc_codecs::sick::protocol::*;

fn hex(s: &str) -> Vec<u8> {
    s.split_whitespace()
        .map(|t| u8::from_str_radix(t, 16).expect("hex literal"))
        .collect()
}

fn enc(cmd: &Command) -> Vec<u8> {
    let mut v = Vec::new();
    encode(cmd, &mut v);
    v
}

const D_B0_181_MM: &str = "\
    02 80 6E 01 B0 B5 40 E8 03 E9 03 EA 03 EB 03 EC 03 ED 03 EE 03 EF 03 F0 \
    03 F1 03 F2 03 F3 03 F4 03 F5 03 F6 03 F7 03 F8 03 F9 03 FA 03 FB 03 FC \
    03 FD 03 FE 03 FF 03 00 04 01 04 02 04 03 04 04 04 05 04 06 04 07 04 08 \
    04 09 04 0A 04 0B 04 0C 04 0D 04 0E 04 0F 04 10 04 11 04 12 04 13 04 14 \
    04 15 04 16 04 17 04 18 04 19 04 1A 04 1B 04 1C 04 1D 04 1E 04 1F 04 20 \
    04 21 04 22 04 23 04 24 04 25 04 26 04 27 04 28 04 29 04 2A 04 2B 04 2C \
    04 2D 04 2E 04 2F 04 30 04 31 04 32 04 33 04 34 04 35 04 36 04 37 04 38 \
    04 39 04 3A 04 3B 04 3C 04 3D 04 3E 04 3F 04 40 04 41 04 42 04 43 04 44 \
    04 45 04 46 04 47 04 48 04 49 04 4A 04 4B 04 4C 04 4D 04 4E 04 4F 04 50 \
    04 51 04 52 04 53 04 54 04 55 04 56 04 57 04 58 04 59 04 5A 04 5B 04 5C \
    04 5D 04 5E 04 5F 04 60 04 61 04 62 04 63 04 64 04 65 04 66 04 67 04 68 \
    04 69 04 6A 04 6B 04 6C 04 6D 04 6E 04 6F 04 70 04 71 04 72 04 73 04 74 \
    04 75 04 76 04 77 04 78 04 79 04 7A 04 7B 04 7C 04 7D 04 7E 04 7F 04 80 \
    04 81 04 82 04 83 04 84 04 85 04 86 04 87 04 88 04 89 04 8A 04 8B 04 8C \
    04 8D 04 8E 04 8F 04 90 04 91 04 92 04 93 04 94 04 95 04 96 04 97 04 98 \
    04 99 04 9A 04 9B 04 9C 04 10 B3 BE ";

const A0_OK: &str = "02 80 03 00 A0 00 10 16 0A";
const A0_BAD_PASSWORD: &str = "02 80 03 00 A0 01 10 14 0B";
const BB_OK_180_050: &str = "02 80 07 00 BB 01 B4 00 32 00 10 03 9D";
const POWER_ON_90: &str = "02 80 17 00 90 4C 4D 53 32 30 30 3B 33 30 31 30 \
                           36 33 3B 56 30 32 2E 31 30 20 10 63 5E";

#[test]
fn every_host_command_matches_its_vector() {
    use OperatingMode as M;
    let cases: Vec<(Command, &str)> = vec![
        (
            Command::SwitchMode(M::Continuous),
            "02 00 02 00 20 24 34 08",
        ),
        (
            Command::SwitchMode(M::Installation {
                password: DEFAULT_PASSWORD,
            }),
            "02 00 0A 00 20 00 53 49 43 4B 5F 4C 4D 53 BE C5",
        ),
        (Command::RequestStatus, "02 00 01 00 31 15 12"),
        (
            Command::SwitchMode(M::RequestOnly),
            "02 00 02 00 20 25 35 08",
        ),
        (
            Command::SwitchMode(M::Baud(Baud::B9600)),
            "02 00 02 00 20 42 52 08",
        ),
        (
            Command::SwitchMode(M::Baud(Baud::B19200)),
            "02 00 02 00 20 41 51 08",
        ),
        (
            Command::SwitchMode(M::Baud(Baud::B38400)),
            "02 00 02 00 20 40 50 08",
        ),
        (
            Command::SwitchMode(M::Baud(Baud::B500000)),
            "02 00 02 00 20 48 58 08",
        ),
        (
            Command::SetVariant(Variant::A180_R100),
            "02 00 05 00 3B B4 00 64 00 97 49",
        ),
        (
            Command::SetVariant(Variant::A180_R50),
            "02 00 05 00 3B B4 00 32 00 3B 1F",
        ),
        (
            Command::SetVariant(Variant::A100_R100),
            "02 00 05 00 3B 64 00 64 00 1D 0F",
        ),
        (
            Command::SetVariant(Variant::A100_R50),
            "02 00 05 00 3B 64 00 32 00 B1 59",
        ),
        (
            Command::SetVariant(Variant::A100_R25),
            "02 00 05 00 3B 64 00 19 00 E7 72",
        ),
        (Command::RequestScan, "02 00 02 00 30 01 31 18"),
        (Command::Reset, "02 00 01 00 10 34 12"),
        (Command::ReadConfig, "02 00 01 00 74 50 12"),
    ];
    for (cmd, want) in &cases {
        let want = hex(want);
        assert_eq!(enc(cmd), want, "encoding {cmd:?}");
        // The emulator decodes the same bytes back to the command.
        assert_eq!(&decode_command(&want).unwrap(), cmd, "decoding {want:02X?}");
    }
    // 0x32 and 0x3A have no public vector: check their structure and CRC instead.
    let e = enc(&Command::RequestErrors);
    assert_eq!(&e[..5], &[0x02, 0x00, 0x01, 0x00, 0x32]);
    assert_eq!(u16::from_le_bytes([e[5], e[6]]), crc16(&e[..5]));
    assert_eq!(enc(&Command::RequestType)[4], 0x3A);
}

#[test]
fn public_vector_with_wrong_crc_is_rejected() {
    // One public file pairs 20 48 with the 38400 CRC 50 08; an LMS would reject it.
    let bad = hex("02 00 02 00 20 48 50 08");
    assert_eq!(
        decode_command(&bad),
        Err(CommandError::Frame(FrameError::Crc {
            computed: 0x0858,
            received: 0x0850
        }))
    );
}

#[test]
fn b0_vector_decodes_to_exact_ranges_units_and_status() {
    let frame = hex(D_B0_181_MM);
    assert_eq!(frame.len(), 372);
    let t = decode_reply(&frame).unwrap();
    assert_eq!(t.addr, ADDR_FROM_LMS);
    assert_eq!(t.status, StatusByte(0x10));
    assert_eq!(t.status.severity(), 0);
    assert!(!t.status.pollution() && !t.status.implausible());
    let Reply::Scan(s) = &t.reply else {
        panic!("expected a scan, got {:?}", t.reply)
    };
    assert_eq!(
        s.info,
        ScanInfo {
            n_values: 181,
            partial_index: 0,
            partial: false,
            bit10: false,
            units: Units::Millimetres
        }
    );
    assert_eq!(s.info.word(), 0x40B5);
    assert_eq!(s.realtime_index, None);
    let want: Vec<u16> = (1000..=1180).collect();
    assert_eq!(s.values, want);
    let mut r = Vec::new();
    let reserved = values_to_ranges_m(&s.values, s.info.units, MeasuringMode::DEFAULT, &mut r);
    assert_eq!(reserved, 0);
    for (i, m) in r.iter().enumerate() {
        assert!((m - (1.0 + i as f32 * 0.001)).abs() < 1e-6, "beam {i}: {m}");
    }
    // And the emulator's encoder reproduces the vector byte for byte.
    let mut out = Vec::new();
    encode_reply(&t.reply, t.status, &mut out);
    assert_eq!(out, frame);
}

#[test]
fn lms_reply_vectors_decode_and_reencode() {
    let cases: Vec<(&str, Reply)> = vec![
        (A0_OK, Reply::ModeSwitch(ModeSwitchResult::Ok)),
        (
            A0_BAD_PASSWORD,
            Reply::ModeSwitch(ModeSwitchResult::WrongPassword),
        ),
        (
            BB_OK_180_050,
            Reply::Variant {
                accepted: true,
                variant: Variant::A180_R50,
            },
        ),
        (
            POWER_ON_90,
            Reply::PowerOn {
                text: b"LMS200;301063;V02.10 ".to_vec(),
            },
        ),
    ];
    for (h, want) in cases {
        let frame = hex(h);
        let t = decode_reply(&frame).unwrap();
        assert_eq!(t.reply, want);
        assert_eq!(t.status, StatusByte::OK);
        let mut out = Vec::new();
        encode_reply(&want, StatusByte::OK, &mut out);
        assert_eq!(out, frame, "{}", want.kind());
    }
    // The §7.3 annotation: status 0x11 gives CRC 17 0A.
    let mut out = Vec::new();
    encode_reply(
        &Reply::ModeSwitch(ModeSwitchResult::Ok),
        StatusByte(0x11),
        &mut out,
    );
    assert_eq!(&out[7..], &[0x17, 0x0A]);
}

#[test]
fn b0_with_reserved_codes_flags_and_cm_units() {
    let values = vec![0x1FFF, 0x1FFE | 0x2000, 8182, 8183, 123 | 0x8000, 0x1FFB];
    let reply = Reply::Scan(ScanTelegram {
        info: ScanInfo {
            n_values: 6,
            partial_index: 2,
            partial: true,
            bit10: false,
            units: Units::Centimetres,
        },
        values: values.clone(),
        realtime_index: Some(7),
    });
    let mut f = Vec::new();
    encode_reply(&reply, StatusByte(0x13), &mut f);
    let t = decode_reply(&f).unwrap();
    assert_eq!(t.reply, reply);
    assert!(t.status.is_error());
    let Reply::Scan(s) = t.reply else {
        unreachable!()
    };
    assert_eq!(s.info.word(), 6 | (2 << 11) | (1 << 13));
    let mut r = Vec::new();
    let n = values_to_ranges_m(
        &s.values,
        Units::Centimetres,
        MeasuringMode::DEFAULT,
        &mut r,
    );
    assert_eq!(n, 4);
    assert!(r[0].is_nan() && r[1].is_nan() && r[3].is_nan() && r[5].is_nan());
    assert!((r[2] - 81.82).abs() < 1e-4);
    assert!(
        (r[4] - 1.23).abs() < 1e-6,
        "dazzle flag bit 15 is not part of the range"
    );
    assert_eq!(
        classify_value(values[1], MeasuringMode::DEFAULT),
        Measurement::Reserved {
            code: ReservedCode::Dazzle,
            flags: 1
        }
    );
    assert_eq!(
        classify_value(values[5], MeasuringMode::DEFAULT),
        Measurement::Reserved {
            code: ReservedCode::SignalToNoise,
            flags: 0
        }
    );
    // 15-bit mode: 0x7FF7 is "above maximum", 0x7FF6 a range of 32.758 m in mm.
    let mut r = Vec::new();
    assert_eq!(
        values_to_ranges_m(
            &[0x7FF7, 0x7FF6],
            Units::Millimetres,
            MeasuringMode(5),
            &mut r
        ),
        1
    );
    assert!(r[0].is_nan() && (r[1] - 32.758).abs() < 1e-3);
}

#[test]
fn status_config_errors_and_type_round_trip() {
    let st = LmsStatus::synthetic(
        0x25,
        Variant::A180_R50,
        Units::Millimetres,
        MeasuringMode::DEFAULT,
        Baud::B38400,
    );
    let mut f = Vec::new();
    encode_reply(&Reply::Status(Box::new(st.clone())), StatusByte::OK, &mut f);
    assert_eq!(f.len(), 160, "0xB1 is 160 bytes on the wire");
    assert_eq!(u16::from_le_bytes([f[2], f[3]]), 154);
    let Reply::Status(back) = decode_reply(&f).unwrap().reply else {
        panic!()
    };
    assert_eq!(back.variant(), Variant::A180_R50);
    assert_eq!(back.units(), Some(Units::Millimetres));
    assert_eq!(back.baud(), Some(Baud::B38400));
    assert_eq!(back.operating_mode(), 0x25);
    assert_eq!(back.measuring_mode(), MeasuringMode::DEFAULT);

    let cfg = LmsConfig::factory(34, Units::Centimetres).with_units(Units::Millimetres);
    assert_eq!(cfg.units(), Some(Units::Millimetres));
    for reply in [
        Reply::Config(cfg.clone()),
        Reply::ConfigWritten {
            accepted: true,
            config: cfg.clone(),
        },
        Reply::Errors(vec![(1, 2), (3, 4)]),
        Reply::Type {
            text: b"LMS200;30106".to_vec(),
        },
        Reply::ResetAck,
        Reply::NotAcknowledged { data: vec![] },
    ] {
        let mut f = Vec::new();
        encode_reply(&reply, StatusByte::OK, &mut f);
        assert_eq!(decode_reply(&f).unwrap().reply, reply);
    }
    // F7 of a 34-byte config is 43 bytes on the wire, like the public opendlv capture.
    let mut f = Vec::new();
    encode_reply(
        &Reply::ConfigWritten {
            accepted: true,
            config: cfg.clone(),
        },
        StatusByte::OK,
        &mut f,
    );
    assert_eq!(f.len(), 43);
    assert_eq!(
        decode_command(&enc(&Command::WriteConfig(cfg.clone()))),
        Ok(Command::WriteConfig(cfg))
    );
}

#[test]
fn decode_errors_name_what_is_wrong() {
    let mut f = hex(D_B0_181_MM);
    let last = f.len() - 1;
    f[last] ^= 0xFF;
    assert_eq!(
        decode_reply(&f),
        Err(ReplyError::Frame(FrameError::Crc {
            computed: 0xBEB3,
            received: 0x41B3
        }))
    );
    let f = hex(D_B0_181_MM);
    assert!(matches!(
        decode_reply(&f[..100]),
        Err(ReplyError::Frame(FrameError::LengthMismatch {
            len: 366,
            expected: 372,
            actual: 100
        }))
    ));
    assert!(matches!(
        decode_reply(&hex("02 80 FF 7F A0 00 10 16 0A")),
        Err(ReplyError::Frame(FrameError::BadLength { len: 0x7FFF }))
    ));
    // Count word announcing more values than LEN holds.
    let mut body = vec![0xB0, 0x05, 0x40, 0xE8, 0x03, 0x10];
    let mut f = Vec::new();
    encode_frame(ADDR_FROM_LMS, &body, &mut f);
    assert_eq!(
        decode_reply(&f),
        Err(ReplyError::ScanCount { n: 5, room: 2 })
    );
    // Units bits 10 are not defined.
    body[2] = 0x80;
    body[1] = 0x01;
    let mut f = Vec::new();
    encode_frame(ADDR_FROM_LMS, &body, &mut f);
    assert_eq!(decode_reply(&f), Err(ReplyError::UnknownUnits { bits: 2 }));
    let msg = decode_reply(&hex("02 80 03 00 A0 00 10 16 0B"))
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("CRC mismatch") && msg.contains("0x0a16"),
        "{msg}"
    );
}

fn frames_of(d: &mut Deframer, bytes: &[u8]) -> (Vec<Vec<u8>>, Vec<DeframeEvent>) {
    d.push(bytes);
    let mut frames = Vec::new();
    let mut events = Vec::new();
    let mut f = Vec::new();
    while let Some(e) = d.pop(&mut f) {
        if let DeframeEvent::Frame { .. } = e {
            frames.push(f.clone());
        }
        events.push(e);
    }
    (frames, events)
}

#[test]
fn deframer_rejects_b0_with_corrupted_crc() {
    let mut f = hex(D_B0_181_MM);
    let last = f.len() - 1;
    f[last] ^= 0x01;
    let mut d = Deframer::default();
    let (frames, events) = frames_of(&mut d, &f);
    assert!(frames.is_empty());
    assert!(events.contains(&DeframeEvent::BadCrc {
        len: 366,
        computed: 0xBEB3,
        received: 0xBFB3
    }));
    assert_eq!(d.stats().crc_errors, 1);
    assert_eq!(d.stats().resyncs, 1);
}

#[test]
fn deframer_garbage_false_start_ack_then_a0_and_b0() {
    let mut s = hex("55 AA 02 00 07 13 02 00 FF");
    s.push(ACK);
    s.extend(hex(A0_OK));
    s.extend(hex(D_B0_181_MM));
    let mut d = Deframer::default();
    let (frames, events) = frames_of(&mut d, &s);
    assert_eq!(frames, vec![hex(A0_OK), hex(D_B0_181_MM)]);
    assert_eq!(
        events.iter().filter(|e| **e == DeframeEvent::Ack).count(),
        1
    );
    // The same stream through a deframer that accepts any address (worst case for false starts).
    let mut d = Deframer::new(DeframerConfig {
        address: None,
        ack_nak_tokens: true,
    });
    let (frames, _) = frames_of(&mut d, &s);
    assert_eq!(frames, vec![hex(A0_OK), hex(D_B0_181_MM)]);
}

#[test]
fn deframer_truncated_b0_then_complete_b0_yields_one() {
    let b0 = hex(D_B0_181_MM);
    let mut s = b0[..40].to_vec();
    s.extend(&b0);
    let mut d = Deframer::default();
    let (frames, events) = frames_of(&mut d, &s);
    assert_eq!(frames, vec![b0]);
    assert!(events
        .iter()
        .any(|e| matches!(e, DeframeEvent::BadCrc { .. })));
    assert_eq!(d.buffered(), 0);
}

#[test]
fn deframer_bogus_length_then_a0_yields_one() {
    let mut s = hex("02 80 FF 7F");
    s.extend(hex(A0_OK));
    let mut d = Deframer::default();
    let (frames, events) = frames_of(&mut d, &s);
    assert_eq!(frames, vec![hex(A0_OK)]);
    assert_eq!(events[0], DeframeEvent::BadLength { len: 0x7FFF });
    // LEN 813 is just over the cap; LEN 806 (401 values) is allowed.
    let mut s = hex("02 80 2D 03");
    s.extend(hex(A0_OK));
    let (frames, events) = frames_of(&mut Deframer::default(), &s);
    assert_eq!(
        (frames.len(), events[0]),
        (1, DeframeEvent::BadLength { len: 813 })
    );
}

#[test]
fn deframer_ack_nak_between_and_byte_by_byte() {
    let mut s = vec![ACK];
    s.extend(hex(A0_OK));
    s.push(NAK);
    s.extend(hex(BB_OK_180_050));
    s.push(ACK);
    let mut d = Deframer::default();
    let mut events = Vec::new();
    let mut frames = Vec::new();
    let mut f = Vec::new();
    for b in &s {
        d.push(std::slice::from_ref(b));
        while let Some(e) = d.pop(&mut f) {
            if let DeframeEvent::Frame { .. } = e {
                frames.push(f.clone());
            }
            events.push(e);
        }
    }
    assert_eq!(
        events,
        vec![
            DeframeEvent::Ack,
            DeframeEvent::Frame { len: 9 },
            DeframeEvent::Nak,
            DeframeEvent::Frame { len: 13 },
            DeframeEvent::Ack
        ]
    );
    assert_eq!(frames, vec![hex(A0_OK), hex(BB_OK_180_050)]);
    assert_eq!((d.stats().acks, d.stats().naks), (2, 1));
}

#[test]
fn deframer_host_side_for_the_emulator() {
    // The emulator reads host commands: address 0x00, and 0x06 is ordinary data there.
    let mut s = vec![0x06];
    s.extend(enc(&Command::SwitchMode(OperatingMode::Baud(
        Baud::B500000,
    ))));
    s.extend(hex(A0_OK)); // an echo of LMS traffic is not a command
    s.extend(enc(&Command::SetVariant(Variant::A100_R25)));
    let mut d = Deframer::new(DeframerConfig::TO_LMS);
    let (frames, events) = frames_of(&mut d, &s);
    assert!(!events.contains(&DeframeEvent::Ack));
    let cmds: Vec<Command> = frames.iter().map(|f| decode_command(f).unwrap()).collect();
    assert_eq!(
        cmds,
        vec![
            Command::SwitchMode(OperatingMode::Baud(Baud::B500000)),
            Command::SetVariant(Variant::A100_R25)
        ]
    );
}
