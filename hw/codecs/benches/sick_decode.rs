//! Decoding a 361-value 0xB0 telegram (180°/0.5°, the densest 180° scan): target ≤ 5 µs median.
//!
//! * `b0_361_decode`: CRC check + count word + 361 values + metres (reused buffers: the hot path).
//! * `b0_361_deframe_decode`: the same through the streaming deframer (bytes in → frame out).
//! * `b0_361_session`: the full session path (deframe, decode, stamp, scan action, recycle).
//! * `crc16_732`: the CRC alone over the 732-byte telegram.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use fuzzyloc_codecs::sick::protocol::*;

fn b0_361() -> Vec<u8> {
    let values: Vec<u16> = (0..361).map(|i| 500 + (i * 13 % 7000) as u16).collect();
    let reply = Reply::Scan(ScanTelegram {
        info: ScanInfo {
            n_values: 361,
            partial_index: 0,
            partial: false,
            bit10: false,
            units: Units::Millimetres,
        },
        values,
        realtime_index: None,
    });
    let mut f = Vec::new();
    encode_reply(&reply, StatusByte::OK, &mut f);
    assert_eq!(f.len(), 732);
    f
}

fn bench(c: &mut Criterion) {
    let frame = b0_361();
    let mut values = Vec::with_capacity(401);
    let mut ranges = Vec::with_capacity(401);
    c.bench_function("b0_361_decode", |b| {
        b.iter(|| {
            let (_, data, status, _) = reply_parts(black_box(&frame)).unwrap();
            let (info, _) = decode_scan_values(data, &mut values).unwrap();
            let n = values_to_ranges_m(&values, info.units, MeasuringMode::DEFAULT, &mut ranges);
            black_box((status, n, ranges[180]))
        })
    });
    let mut d = Deframer::default();
    let mut out = Vec::with_capacity(900);
    c.bench_function("b0_361_deframe_decode", |b| {
        b.iter(|| {
            d.push(black_box(&frame));
            let Some(DeframeEvent::Frame { len }) = d.pop(&mut out) else {
                unreachable!()
            };
            let (_, data, _, _) = reply_parts(&out[..len]).unwrap();
            let (info, _) = decode_scan_values(data, &mut values).unwrap();
            values_to_ranges_m(&values, info.units, MeasuringMode::DEFAULT, &mut ranges);
            black_box(ranges[0])
        })
    });
    c.bench_function("b0_361_session", |b| {
        use fuzzyloc_codecs::sick::session::{Action, Session, SessionConfig};
        // Bring a session into the streaming state with scripted replies.
        let mut s = Session::new(SessionConfig {
            bauds: vec![Baud::B500000],
            target_baud: Baud::B500000,
            query_type: false,
            variant: Variant::A180_R50,
            ..SessionConfig::default()
        });
        s.start(0);
        let st = LmsStatus::synthetic(
            0x25,
            Variant::A180_R50,
            Units::Millimetres,
            MeasuringMode::DEFAULT,
            Baud::B500000,
        );
        let cfg = LmsConfig::factory(34, Units::Millimetres);
        for r in [
            Reply::ModeSwitch(ModeSwitchResult::Ok),
            Reply::Status(Box::new(st)),
            Reply::Config(cfg),
            Reply::ModeSwitch(ModeSwitchResult::Ok),
        ] {
            let mut f = Vec::new();
            encode_reply(&r, StatusByte::OK, &mut f);
            s.handle_bytes(1, &f);
        }
        while s.poll_action().is_some() {}
        let mut t = 10u64;
        b.iter(|| {
            t += 1_000_000;
            s.handle_bytes(t, black_box(&frame));
            while let Some(a) = s.poll_action() {
                if let Action::Scan(sc) = a {
                    black_box(sc.ranges_m[0]);
                    s.recycle(sc);
                }
            }
        });
        assert!(s.counters().scans > 0, "the session must be streaming");
    });
    c.bench_function("crc16_732", |b| b.iter(|| crc16(black_box(&frame[..730]))));
}

criterion_group!(benches, bench);
criterion_main!(benches);
