//! The emulated LMS against the real driver state machine (`sick::session::Session`), in
//! virtual time: no pty, no clock, fully deterministic. Covers initialisation from power-up
//! through baud detection and switching into continuous mode, exact scan delivery, CRC
//! corruption, a power cycle, and the scan rates (wire time, mirror) computed from the pacing
//! model.

use fuzzyloc_codecs::sick::protocol::{
    decode_reply, encode, Baud, Command, DeframeEvent, Deframer, DeframerConfig, ModeSwitchResult,
    OperatingMode, Reply, Units, Variant,
};
use fuzzyloc_codecs::sick::session::{
    Action, LmsScan, Session, SessionConfig, SessionEvent, SessionState,
};
use fuzzyloc_core::map;
use fuzzyloc_emu::faults::FaultConfig;
use fuzzyloc_emu::lms::{LmsEmuConfig, LmsEmulator, LmsEvent, LmsMode, SentScan};
use fuzzyloc_sim::{EncoderConfig, LaserConfig, PathConfig, SimConfig, Simulation, World};

const MS: u64 = 1_000_000;

fn office_sim(seed: u64) -> Simulation {
    let world = World::new(map::builtin("office").expect("built-in office map"));
    let path = PathConfig {
        start: [1.0, 4.0, 0.0],
        waypoints: vec![
            [7.95, 4.0],
            [7.95, 2.5],
            [5.0, 2.5],
            [7.95, 2.5],
            [7.95, 4.0],
            [1.0, 4.0],
        ],
        speed_m_s: 0.4,
        turn_rate_deg_s: 30.0,
        looped: true,
    };
    Simulation::new(
        world,
        SimConfig {
            seed,
            step_ns: MS,
            path,
            encoders: EncoderConfig::default(),
            laser: LaserConfig::default(),
        },
    )
}

/// Host session + emulated LMS, stepped together in virtual time.
struct Bench {
    sim: Simulation,
    lms: LmsEmulator,
    session: Session,
    host_baud: u32,
    now: u64,
    step: u64,
    scans: Vec<LmsScan>,
    events: Vec<SessionEvent>,
    sent: Vec<SentScan>,
    power_ons: Vec<u64>,
}

impl Bench {
    fn new(lms_cfg: LmsEmuConfig, session_cfg: SessionConfig) -> Self {
        let mut lms = LmsEmulator::new(lms_cfg, 0);
        lms.record_events(true);
        let mut session = Session::new(session_cfg);
        session.start(0);
        Self {
            sim: office_sim(7),
            lms,
            session,
            host_baud: 9600,
            now: 0,
            step: MS,
            scans: Vec::new(),
            events: Vec::new(),
            sent: Vec::new(),
            power_ons: Vec::new(),
        }
    }

    fn run_until(&mut self, t_end: u64) {
        let mut out = Vec::new();
        while self.now < t_end {
            while let Some(a) = self.session.poll_action() {
                match a {
                    Action::Write(b) => self.lms.on_host_bytes(self.now, &b, Some(self.host_baud)),
                    Action::SetBaud(b) => self.host_baud = b,
                    Action::FlushInput => {}
                    Action::Scan(s) => self.scans.push(s),
                    Action::Event(e) => self.events.push(e),
                }
            }
            self.sim.advance_to(self.now);
            out.clear();
            self.lms
                .poll(self.now, &self.sim, Some(self.host_baud), &mut out);
            if !out.is_empty() {
                self.session.handle_bytes(self.now, &out);
            }
            self.session.tick(self.now);
            for e in self.lms.take_events() {
                match e {
                    LmsEvent::Scan(s) => self.sent.push(*s),
                    LmsEvent::PoweredOn { at_ns } => self.power_ons.push(at_ns),
                    _ => {}
                }
            }
            self.now += self.step;
        }
    }

    fn streaming(&self) -> bool {
        self.session.state() == SessionState::Streaming
    }
}

fn session_cfg(target: Baud, variant: Variant) -> SessionConfig {
    SessionConfig {
        target_baud: target,
        variant,
        units: Units::Millimetres,
        power_up_wait_ms: 3000,
        ..SessionConfig::default()
    }
}

/// Every delivered scan equals a sent, uncorrupted scan (same words), in order; returns how
/// many sent scans were matched.
fn assert_delivered_exactly(sent: &[SentScan], got: &[LmsScan]) -> usize {
    let mut i = 0;
    for (k, s) in got.iter().enumerate() {
        while i < sent.len() && (sent[i].crc_corrupted || sent[i].values != s.raw) {
            i += 1;
        }
        assert!(
            i < sent.len(),
            "delivered scan {k} (seq {}) matches no sent scan",
            s.seq
        );
        // The decoded ranges are the words times the unit, NaN for reserved codes.
        for (r, &w) in s.ranges_m.iter().zip(&sent[i].values) {
            if w > 8182 {
                assert!(r.is_nan());
            } else {
                assert!((*r - w as f32 * 0.001).abs() < 1e-6, "{r} vs {w}");
            }
        }
        i += 1;
    }
    i
}

#[test]
fn initialises_from_power_up_through_baud_switch_to_500000_and_streams_exact_scans() {
    let lms = LmsEmuConfig {
        variant: Variant::A180_R100,
        ..LmsEmuConfig::default()
    };
    let mut b = Bench::new(lms, session_cfg(Baud::B500000, Variant::A180_R50));
    b.run_until(6_000 * MS);
    assert!(b.streaming(), "events: {:?}", b.events);
    assert!(
        b.events
            .iter()
            .any(|e| matches!(e, SessionEvent::PowerOn { text } if text.starts_with("LMS200"))),
        "{:?}",
        b.events
    );
    assert!(b.events.iter().any(|e| matches!(
        e,
        SessionEvent::VariantSet {
            accepted: true,
            resolution_cdeg: 50,
            ..
        }
    )));
    assert!(b
        .events
        .iter()
        .any(|e| matches!(e, SessionEvent::BaudSwitched { baud: 500_000 })));
    assert_eq!(b.lms.baud(), 500_000);
    assert_eq!(b.lms.mode(), LmsMode::Continuous);
    assert_eq!(b.lms.variant(), Variant::A180_R50);
    assert_eq!(b.power_ons.len(), 1);
    assert!(b.scans.len() > 50, "{} scans", b.scans.len());
    assert_eq!(b.scans[0].raw.len(), 361);
    // Every sent scan arrives (no faults), word for word, ranges = words × 1 mm.
    let matched = assert_delivered_exactly(&b.sent, &b.scans);
    assert!(
        b.sent.len() - matched <= 1,
        "sent {} delivered {}",
        b.sent.len(),
        b.scans.len()
    );
    assert_eq!(b.session.counters().crc_errors, 0);
}

#[test]
fn detects_an_lms_left_at_38400_by_a_previous_host() {
    let lms = LmsEmuConfig {
        start_baud: 38400,
        ..LmsEmuConfig::default()
    };
    let mut cfg = session_cfg(Baud::B38400, Variant::A180_R100);
    cfg.power_up_wait_ms = 0;
    let mut b = Bench::new(lms, cfg);
    b.run_until(5_000 * MS);
    assert!(b.streaming(), "{:?}", b.events);
    assert!(
        b.events
            .iter()
            .any(|e| matches!(e, SessionEvent::NoAnswer { baud: 9600 })),
        "9600 probed in vain: {:?}",
        b.events
    );
    assert!(b
        .events
        .iter()
        .any(|e| matches!(e, SessionEvent::BaudDetected { baud: 38400 })));
    assert!(
        b.power_ons.is_empty(),
        "an LMS already running sends no 0x90"
    );
    assert!(
        b.lms.stats().host_bytes_garbled > 0,
        "the 9600 probe reached it garbled"
    );
    assert_delivered_exactly(&b.sent, &b.scans);
}

#[test]
fn at_one_percent_crc_corruption_bad_scans_are_dropped_and_counted_and_good_ones_delivered() {
    let faults = FaultConfig {
        crc_corruption_rate: 0.01,
        ..FaultConfig::default()
    };
    let lms = LmsEmuConfig {
        faults,
        seed: 11,
        ..LmsEmuConfig::default()
    };
    let mut b = Bench::new(lms, session_cfg(Baud::B500000, Variant::A180_R100));
    b.run_until(25_000 * MS);
    assert!(b.streaming());
    let corrupted = b.sent.iter().filter(|s| s.crc_corrupted).count() as u64;
    assert!(
        corrupted >= 5,
        "≈1 % of {} scans corrupted: {corrupted}",
        b.sent.len()
    );
    assert_eq!(
        b.session.counters().crc_errors,
        corrupted,
        "each corrupted telegram counted once"
    );
    let good = b.sent.len() - corrupted as usize;
    // All good scans but possibly the one still on the wire at the end.
    assert!(
        b.scans.len() + 1 >= good && b.scans.len() <= good,
        "good {good}, delivered {}",
        b.scans.len()
    );
    assert_delivered_exactly(&b.sent, &b.scans);
    assert_eq!(
        b.session.counters().reinits,
        0,
        "corruption alone never re-initialises"
    );
}

#[test]
fn a_power_cycle_is_detected_and_the_session_reinitialised() {
    let mut b = Bench::new(
        LmsEmuConfig::default(),
        session_cfg(Baud::B500000, Variant::A180_R100),
    );
    b.run_until(4_000 * MS);
    assert!(b.streaming());
    let before = b.scans.len();
    let now = b.now;
    b.lms.power_cycle(now, 200 * MS);
    b.run_until(now + 10_000 * MS);
    assert_eq!(b.power_ons.len(), 2, "a second 0x90 after the cycle");
    assert!(
        b.session.counters().reinits >= 1,
        "{:?}",
        b.session.counters()
    );
    assert!(
        b.streaming(),
        "{:?}",
        &b.events[b.events.len().saturating_sub(12)..]
    );
    assert_eq!(b.lms.baud(), 500_000, "back at the target rate");
    assert!(
        b.scans.len() > before + 50,
        "streaming resumed: {} → {}",
        before,
        b.scans.len()
    );
    assert_delivered_exactly(&b.sent, &b.scans);
}

/// Scan rate in continuous mode, from virtual time: scans queued per second by the emulator
/// while a session streams at `baud`.
fn streamed_rate_hz(baud: Baud, variant: Variant) -> (f64, usize) {
    let lms = LmsEmuConfig {
        variant,
        ..LmsEmuConfig::default()
    };
    let mut b = Bench::new(lms, session_cfg(baud, variant));
    b.run_until(6_000 * MS);
    assert!(b.streaming(), "{baud:?} {variant:?}: {:?}", b.events);
    let t0 = b.now;
    let n0 = b.sent.len();
    let got0 = b.scans.len();
    b.run_until(t0 + 8_000 * MS);
    let window: Vec<_> = b.sent[n0..].iter().map(|s| s.queued_ns).collect();
    let hz = (window.len() - 1) as f64 / ((window[window.len() - 1] - window[0]) as f64 * 1e-9);
    (hz, b.scans.len() - got0)
}

#[test]
fn scan_rates_match_the_wire_time_and_the_mirror_within_5_percent() {
    // At 10 bits a byte: 181 values (372 B) → ≤10.3 Hz at 38400, 75 Hz (mirror) at 500000;
    // 361 values (732 B) → ≤5.2 Hz at 38400, 37.5 Hz (two interlaced sweeps) at 500000.
    for (baud, variant, table_hz) in [
        (Baud::B38400, Variant::A180_R100, 10.3),
        (Baud::B500000, Variant::A180_R100, 75.0),
        (Baud::B38400, Variant::A180_R50, 5.2),
        (Baud::B500000, Variant::A180_R50, 37.5),
    ] {
        let (hz, delivered) = streamed_rate_hz(baud, variant);
        eprintln!(
            "{:?} {} values: emulated {hz:.2} Hz, delivered {:.2} Hz, expected {table_hz} Hz",
            baud,
            variant.n_values(),
            delivered as f64 / 8.0
        );
        assert!(
            (hz / table_hz - 1.0).abs() < 0.05,
            "{baud:?} {}: {hz:.2} Hz vs {table_hz}",
            variant.n_values()
        );
        // And the host receives them all at that rate.
        let delivered_hz = delivered as f64 / 8.0;
        assert!(
            (delivered_hz / table_hz - 1.0).abs() < 0.05,
            "{baud:?}: delivered {delivered_hz:.2} Hz"
        );
    }
}

/// Commands straight at the emulator, replies decoded with the codec.
fn exchange(
    lms: &mut LmsEmulator,
    sim: &Simulation,
    now: &mut u64,
    host_baud: u32,
    cmd: &Command,
) -> (Vec<u8>, Vec<Reply>) {
    let mut bytes = Vec::new();
    encode(cmd, &mut bytes);
    lms.on_host_bytes(*now, &bytes, Some(host_baud));
    let mut out = Vec::new();
    for _ in 0..300 {
        *now += MS;
        lms.poll(*now, sim, Some(host_baud), &mut out);
    }
    let mut d = Deframer::new(DeframerConfig::FROM_LMS);
    d.push(&out);
    let mut frame = Vec::new();
    let mut replies = Vec::new();
    while let Some(ev) = d.pop(&mut frame) {
        if let DeframeEvent::Frame { .. } = ev {
            replies.push(decode_reply(&frame).unwrap().reply);
        }
    }
    (out, replies)
}

#[test]
fn answers_wrong_password_unsupported_variant_and_baud_change_like_the_device() {
    let sim = office_sim(1);
    let mut lms = LmsEmulator::new(
        LmsEmuConfig {
            power_up_delay_ns: 10 * MS,
            ..LmsEmuConfig::default()
        },
        0,
    );
    let mut now = 0;
    let mut out = Vec::new();
    for _ in 0..200 {
        now += MS;
        lms.poll(now, &sim, Some(9600), &mut out);
    }
    let mut d = Deframer::new(DeframerConfig::FROM_LMS);
    d.push(&out);
    let mut frame = Vec::new();
    assert!(matches!(
        d.pop(&mut frame),
        Some(DeframeEvent::Frame { .. })
    ));
    assert!(
        matches!(decode_reply(&frame).unwrap().reply, Reply::PowerOn { text } if text == b"LMS200;301063;V02.10 ")
    );

    let (raw, r) = exchange(
        &mut lms,
        &sim,
        &mut now,
        9600,
        &Command::SwitchMode(OperatingMode::Installation {
            password: *b"SICK_PLS",
        }),
    );
    assert_eq!(raw[0], 0x06, "ACK first");
    assert_eq!(r, vec![Reply::ModeSwitch(ModeSwitchResult::WrongPassword)]);
    let (_, r) = exchange(
        &mut lms,
        &sim,
        &mut now,
        9600,
        &Command::SetVariant(Variant {
            angle_deg: 180,
            resolution_cdeg: 25,
        }),
    );
    assert_eq!(
        r,
        vec![Reply::Variant {
            accepted: false,
            variant: Variant::A180_R100
        }]
    );
    // A config write outside installation mode is refused.
    let (_, r) = exchange(&mut lms, &sim, &mut now, 9600, &Command::ReadConfig);
    let Reply::Config(cfg) = &r[0] else {
        panic!("{r:?}")
    };
    let cm = cfg.clone().with_units(Units::Centimetres);
    let (_, r) = exchange(
        &mut lms,
        &sim,
        &mut now,
        9600,
        &Command::WriteConfig(cm.clone()),
    );
    assert!(
        matches!(
            &r[0],
            Reply::ConfigWritten {
                accepted: false,
                ..
            }
        ),
        "{r:?}"
    );

    // Baud change: the A0 arrives at the old rate; a host still at 9600 then hears garbage.
    let (_, r) = exchange(
        &mut lms,
        &sim,
        &mut now,
        9600,
        &Command::SwitchMode(OperatingMode::Baud(Baud::B38400)),
    );
    assert_eq!(r, vec![Reply::ModeSwitch(ModeSwitchResult::Ok)]);
    assert_eq!(lms.baud(), 38400);
    let (raw, r) = exchange(&mut lms, &sim, &mut now, 9600, &Command::RequestStatus);
    assert!(
        r.is_empty() && raw.is_empty(),
        "a 9600 host is not understood at 38400"
    );
    let (_, r) = exchange(&mut lms, &sim, &mut now, 38400, &Command::RequestStatus);
    let Reply::Status(st) = &r[0] else {
        panic!("{r:?}")
    };
    assert_eq!(st.baud(), Some(Baud::B38400));
    assert_eq!(st.variant(), Variant::A180_R100);
    // In installation mode the units change takes effect in the next scans.
    let (_, r) = exchange(
        &mut lms,
        &sim,
        &mut now,
        38400,
        &Command::SwitchMode(OperatingMode::Installation {
            password: *b"SICK_LMS",
        }),
    );
    assert_eq!(r, vec![Reply::ModeSwitch(ModeSwitchResult::Ok)]);
    let (_, r) = exchange(&mut lms, &sim, &mut now, 38400, &Command::WriteConfig(cm));
    assert!(
        matches!(&r[0], Reply::ConfigWritten { accepted: true, .. }),
        "{r:?}"
    );
    assert_eq!(lms.units(), Units::Centimetres);
    let (_, r) = exchange(&mut lms, &sim, &mut now, 38400, &Command::RequestScan);
    let Reply::Scan(s) = &r[0] else {
        panic!("{r:?}")
    };
    assert_eq!(s.info.units, Units::Centimetres);
    assert_eq!(s.values.len(), 181);
    // Unknown commands: ACK + 0x92.
    let (_, r) = exchange(
        &mut lms,
        &sim,
        &mut now,
        38400,
        &Command::Other {
            code: 0x66,
            data: vec![],
        },
    );
    assert!(matches!(&r[0], Reply::NotAcknowledged { .. }), "{r:?}");
    // Reset: 0x91 at the current rate, then a restart at 9600 with a new power-on telegram.
    let (_, r) = exchange(&mut lms, &sim, &mut now, 38400, &Command::Reset);
    assert_eq!(r, vec![Reply::ResetAck]);
    assert_eq!(lms.baud(), 9600);
    assert_eq!(lms.stats().power_ons, 2);
    let (_, r) = exchange(&mut lms, &sim, &mut now, 9600, &Command::RequestType);
    assert_eq!(
        r,
        vec![Reply::Type {
            text: b"LMS200;30106".to_vec()
        }]
    );
}
