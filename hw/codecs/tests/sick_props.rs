//! Property tests: every LMS telegram kind round-trips through encode → decode, and the deframer
//! recovers every intact frame exactly once from a garbled, arbitrarily split stream.

use fuzzyloc_codecs::sick::protocol::*;
use proptest::prelude::*;

fn arb_units() -> impl Strategy<Value = Units> {
    prop_oneof![Just(Units::Centimetres), Just(Units::Millimetres)]
}

fn arb_variant() -> impl Strategy<Value = Variant> {
    (any::<u16>(), any::<u16>()).prop_map(|(angle_deg, resolution_cdeg)| Variant {
        angle_deg,
        resolution_cdeg,
    })
}

fn arb_config() -> impl Strategy<Value = LmsConfig> {
    proptest::collection::vec(any::<u8>(), LmsConfig::MIN_LEN..=35)
        .prop_map(|b| LmsConfig::from_bytes(&b).unwrap())
}

fn arb_scan() -> impl Strategy<Value = ScanTelegram> {
    (
        proptest::collection::vec(any::<u16>(), 0..=401),
        0u8..4,
        any::<bool>(),
        any::<bool>(),
        arb_units(),
        proptest::option::of(any::<u8>()),
    )
        .prop_map(
            |(values, partial_index, partial, bit10, units, realtime_index)| ScanTelegram {
                info: ScanInfo {
                    n_values: values.len() as u16,
                    partial_index,
                    partial,
                    bit10,
                    units,
                },
                values,
                realtime_index,
            },
        )
}

fn arb_reply() -> impl Strategy<Value = Reply> {
    let text = proptest::collection::vec(any::<u8>(), 0..40);
    prop_oneof![
        text.clone().prop_map(|text| Reply::PowerOn { text }),
        Just(Reply::ResetAck),
        text.clone()
            .prop_map(|data| Reply::NotAcknowledged { data }),
        any::<u8>().prop_map(|b| Reply::ModeSwitch(ModeSwitchResult::from_byte(b))),
        arb_scan().prop_map(Reply::Scan),
        proptest::collection::vec(any::<u8>(), LmsStatus::LEN).prop_map(|v| {
            let mut raw = [0u8; LmsStatus::LEN];
            raw.copy_from_slice(&v);
            Reply::Status(Box::new(LmsStatus { raw }))
        }),
        proptest::collection::vec((any::<u8>(), any::<u8>()), 0..10).prop_map(Reply::Errors),
        text.clone().prop_map(|text| Reply::Type { text }),
        (any::<bool>(), arb_variant())
            .prop_map(|(accepted, variant)| Reply::Variant { accepted, variant }),
        arb_config().prop_map(Reply::Config),
        (any::<bool>(), arb_config())
            .prop_map(|(accepted, config)| Reply::ConfigWritten { accepted, config }),
        // Codes without a typed variant.
        (
            prop_oneof![Just(0xB2u8 ^ 0x40), Just(0xB6), Just(0xFA)],
            text
        )
            .prop_map(|(code, data)| Reply::Other { code, data }),
    ]
}

fn arb_command() -> impl Strategy<Value = Command> {
    use OperatingMode as M;
    let baud = prop_oneof![
        Just(Baud::B9600),
        Just(Baud::B19200),
        Just(Baud::B38400),
        Just(Baud::B500000)
    ];
    prop_oneof![
        Just(Command::Reset),
        any::<[u8; 8]>().prop_map(|password| Command::SwitchMode(M::Installation { password })),
        Just(Command::SwitchMode(M::Diagnostic)),
        Just(Command::SwitchMode(M::Continuous)),
        Just(Command::SwitchMode(M::RequestOnly)),
        baud.prop_map(|b| Command::SwitchMode(M::Baud(b))),
        (0x26u8..=0x2E, proptest::collection::vec(any::<u8>(), 0..6))
            .prop_map(|(mode, params)| Command::SwitchMode(M::Other { mode, params })),
        Just(Command::RequestScan),
        Just(Command::RequestStatus),
        Just(Command::RequestErrors),
        Just(Command::RequestType),
        arb_variant().prop_map(Command::SetVariant),
        Just(Command::ReadConfig),
        arb_config().prop_map(Command::WriteConfig),
        (
            prop_oneof![Just(0x36u8), Just(0x40), Just(0x66)],
            proptest::collection::vec(any::<u8>(), 0..10)
        )
            .prop_map(|(code, data)| Command::Other { code, data }),
    ]
}

/// A stream element: a valid frame or garbage.
#[derive(Debug, Clone)]
enum Piece {
    Frame(Reply, u8),
    Garbage(Vec<u8>),
}

fn arb_piece() -> impl Strategy<Value = Piece> {
    prop_oneof![
        3 => (arb_reply(), any::<u8>()).prop_map(|(r, s)| Piece::Frame(r, s)),
        // Garbage biased towards the bytes that matter: STX, the LMS address, ACK, NAK.
        2 => proptest::collection::vec(
            prop_oneof![Just(STX), Just(ADDR_FROM_LMS), Just(ACK), Just(NAK), any::<u8>()],
            0..30
        ).prop_map(Piece::Garbage),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 192, ..ProptestConfig::default() })]

    #[test]
    fn every_reply_kind_round_trips(reply in arb_reply(), status in any::<u8>()) {
        let mut f = Vec::new();
        encode_reply(&reply, StatusByte(status), &mut f);
        let t = decode_reply(&f).unwrap();
        prop_assert_eq!(t.status, StatusByte(status));
        prop_assert_eq!(t.addr, ADDR_FROM_LMS);
        prop_assert_eq!(&t.reply, &reply);
        let mut again = Vec::new();
        encode_reply(&t.reply, t.status, &mut again);
        prop_assert_eq!(again, f);
    }

    #[test]
    fn sliced_crc_equals_the_listing_routine(bytes in proptest::collection::vec(any::<u8>(), 0..900)) {
        prop_assert_eq!(crc16(&bytes), crc16_bytewise(&bytes));
    }

    #[test]
    fn every_command_round_trips(cmd in arb_command()) {
        let mut f = Vec::new();
        encode(&cmd, &mut f);
        prop_assert_eq!(f[1], ADDR_TO_LMS);
        prop_assert_eq!(decode_command(&f).unwrap(), cmd);
    }

    #[test]
    fn any_single_byte_corruption_is_detected_or_harmless(reply in arb_reply(), pos in any::<prop::sample::Index>(), flip in 1u8..=255) {
        let mut f = Vec::new();
        encode_reply(&reply, StatusByte::OK, &mut f);
        let i = pos.index(f.len());
        f[i] ^= flip;
        // The LMS CRC is weak (one shift per byte) but catches every single-byte change.
        prop_assert!(decode_reply(&f).is_err(), "undetected change at {} of {}", i, f.len());
    }

    #[test]
    fn deframer_yields_every_intact_frame_once_and_never_a_corrupt_one(
        pieces in proptest::collection::vec(arb_piece(), 1..10),
        cuts in proptest::collection::vec(any::<prop::sample::Index>(), 0..12),
    ) {
        let mut stream = Vec::new();
        let mut sent = Vec::new();
        for p in &pieces {
            match p {
                Piece::Frame(r, s) => {
                    let mut f = Vec::new();
                    encode_reply(r, StatusByte(*s), &mut f);
                    stream.extend_from_slice(&f);
                    sent.push(f);
                }
                Piece::Garbage(g) => stream.extend_from_slice(g),
            }
        }
        let mut points: Vec<usize> = cuts.iter().map(|c| c.index(stream.len() + 1)).collect();
        points.push(0);
        points.push(stream.len());
        points.sort_unstable();
        let mut d = Deframer::default();
        let mut got = Vec::new();
        let mut f = Vec::new();
        for w in points.windows(2) {
            d.push(&stream[w[0]..w[1]]);
            while let Some(e) = d.pop(&mut f) {
                if let DeframeEvent::Frame { len } = e {
                    prop_assert_eq!(len, f.len());
                    // Never a corrupt one: every output decodes with a valid CRC.
                    prop_assert!(decode_reply(&f).is_ok());
                    got.push(f.clone());
                }
            }
        }
        // The line goes quiet: truncated candidates are released and rescanned.
        d.flush();
        while let Some(e) = d.pop(&mut f) {
            if let DeframeEvent::Frame { .. } = e {
                prop_assert!(decode_reply(&f).is_ok());
                got.push(f.clone());
            }
        }
        prop_assert_eq!(d.buffered(), 0);
        // Every intact frame exactly once, in order. Garbage may (rarely) itself form a valid
        // telegram; such extras are allowed only if they are CRC-valid, so compare the sent
        // frames as a subsequence of what came out.
        let mut it = got.iter();
        for s in &sent {
            prop_assert!(it.any(|g| g == s), "frame {:02X?}… lost", &s[..s.len().min(8)]);
        }
        prop_assert!(got.len() <= sent.len() + pieces.len(), "too many frames");
    }
}
