//! The sans-IO LMS session against a scripted in-process peer on a simulated wire: bytes cross
//! only when both ends use the same rate, time is simulated.

mod fake_lms;

use fake_lms::FakeLms;
use fuzzyloc_codecs::sick::protocol::*;
use fuzzyloc_codecs::sick::session::*;

struct Wire {
    now_ns: u64,
    host_baud: u32,
    lms: FakeLms,
    to_host: Vec<(Baud, Vec<u8>)>,
    scans: Vec<LmsScan>,
    events: Vec<SessionEvent>,
    writes: Vec<Vec<u8>>,
    sent_values: Vec<Vec<u16>>,
}

impl Wire {
    fn new(lms: FakeLms) -> Self {
        Self {
            now_ns: 1_000_000_000,
            host_baud: 0,
            lms,
            to_host: Vec::new(),
            scans: Vec::new(),
            events: Vec::new(),
            writes: Vec::new(),
            sent_values: Vec::new(),
        }
    }

    fn run_actions(&mut self, s: &mut Session) {
        while let Some(a) = s.poll_action() {
            match a {
                Action::Write(b) => {
                    self.writes.push(b.clone());
                    if self.host_baud == self.lms.baud.bits_per_s() {
                        let r = self.lms.receive(&b);
                        self.to_host.extend(r);
                    }
                }
                Action::SetBaud(b) => self.host_baud = b,
                Action::FlushInput => self.to_host.clear(),
                Action::Scan(sc) => {
                    self.scans.push(sc.clone());
                    s.recycle(sc);
                }
                Action::Event(e) => self.events.push(e),
            }
        }
    }

    /// Advances simulated time by `dt_ns`, delivering pending LMS bytes (and a scan every 40 ms
    /// of simulated time while streaming).
    fn step(&mut self, s: &mut Session, dt_ns: u64) {
        self.now_ns += dt_ns;
        if self.lms.streaming && self.now_ns % 40_000_000 < dt_ns {
            let mut b = Vec::new();
            let v = self.lms.scan(&mut b);
            self.sent_values.push(v);
            self.to_host.push((self.lms.baud, b));
        }
        let pending = std::mem::take(&mut self.to_host);
        for (baud, bytes) in pending {
            if baud.bits_per_s() == self.host_baud {
                // Deliver in two pieces to exercise the deframer.
                let mid = bytes.len() / 2;
                s.handle_bytes(self.now_ns, &bytes[..mid]);
                self.run_actions(s);
                s.handle_bytes(self.now_ns, &bytes[mid..]);
            } else {
                // Wrong rate: the host sees garbage of about the same length.
                let garbage: Vec<u8> = bytes.iter().map(|b| b.wrapping_mul(7) | 0x01).collect();
                s.handle_bytes(self.now_ns, &garbage);
            }
            self.run_actions(s);
        }
        if s.next_deadline_ns().is_some_and(|d| d <= self.now_ns) {
            s.tick(self.now_ns);
        }
        self.run_actions(s);
    }
}

fn cfg(target: Baud) -> SessionConfig {
    SessionConfig {
        bauds: vec![Baud::B9600, Baud::B38400, Baud::B500000],
        target_baud: target,
        variant: Variant::A180_R50,
        units: Units::Millimetres,
        ..SessionConfig::default()
    }
}

/// An LMS already at `baud` and a session brought up to streaming at that rate (5 ms steps).
fn streaming_at(baud: Baud, steps: usize) -> (Wire, Session) {
    let mut lms = FakeLms::new(Units::Millimetres);
    lms.baud = baud;
    let mut w = Wire::new(lms);
    let mut s = Session::new(cfg(baud));
    s.start(w.now_ns);
    w.run_actions(&mut s);
    for _ in 0..steps {
        w.step(&mut s, 5_000_000);
    }
    assert_eq!(s.state(), SessionState::Streaming);
    (w, s)
}

#[test]
fn power_up_to_streaming_at_500k_with_config_and_variant() {
    let mut w = Wire::new(FakeLms::new(Units::Centimetres));
    let mut s = Session::new(SessionConfig {
        power_up_wait_ms: 2000,
        ..cfg(Baud::B500000)
    });
    s.start(w.now_ns);
    w.run_actions(&mut s);
    assert_eq!(w.host_baud, 9600);
    assert_eq!(s.state(), SessionState::WaitingForPowerOn);
    let mut p = Vec::new();
    w.lms.power_on(&mut p);
    w.to_host.push((Baud::B9600, p));
    for _ in 0..400 {
        w.step(&mut s, 5_000_000);
    }
    assert_eq!(
        s.state(),
        SessionState::Streaming,
        "events: {:#?}",
        w.events
    );
    assert_eq!(w.host_baud, 500_000);
    assert_eq!(w.lms.baud, Baud::B500000);
    assert_eq!(w.lms.variant, Variant::A180_R50);
    assert_eq!(w.lms.config.units(), Some(Units::Millimetres));
    assert_eq!(w.lms.config_writes, 1);
    assert!(w.events.contains(&SessionEvent::PowerOn {
        text: "LMS200;301063;V02.10".into()
    }));
    assert!(w
        .events
        .contains(&SessionEvent::BaudSwitched { baud: 500_000 }));
    // Every scan the peer sent arrived, equal, in order.
    assert!(w.scans.len() >= 10);
    assert_eq!(w.scans.len(), w.sent_values.len());
    for (k, (got, want)) in w.scans.iter().zip(&w.sent_values).enumerate() {
        assert_eq!(&got.raw, want, "scan {k}");
        assert_eq!(got.seq, k as u64);
        assert_eq!(got.ranges_m.len(), 361);
        for (r, v) in got.ranges_m.iter().zip(want) {
            assert!((r - *v as f32 * 0.001).abs() < 1e-6);
        }
        assert!((got.increment_rad - 0.5f64.to_radians()).abs() < 1e-12);
        assert!((got.start_angle_rad + std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }
    // Timestamp rule: the stamp precedes the read that completed the telegram by its wire time.
    let wire_ns = Baud::B500000.wire_time_ns(732);
    let last = w.scans.last().unwrap();
    assert_eq!(
        last.stamp_ns % 40_000_000,
        (40_000_000 - wire_ns % 40_000_000) % 40_000_000
    );
    // Config written exactly once, only in installation mode.
    let c = s.counters();
    assert_eq!(c.crc_errors, 0);
    assert_eq!(c.scans as usize, w.scans.len());
}

#[test]
fn config_is_not_rewritten_when_it_matches_and_lms_already_fast() {
    // An LMS left at 38400 by a previous run, already in mm and at 180/0.5.
    let mut lms = FakeLms::new(Units::Millimetres);
    lms.baud = Baud::B38400;
    lms.variant = Variant::A180_R50;
    let mut w = Wire::new(lms);
    let mut s = Session::new(cfg(Baud::B38400));
    s.start(w.now_ns);
    w.run_actions(&mut s);
    for _ in 0..600 {
        w.step(&mut s, 5_000_000);
    }
    assert_eq!(
        s.state(),
        SessionState::Streaming,
        "events: {:#?}",
        w.events
    );
    assert_eq!(w.lms.config_writes, 0);
    assert!(w.events.contains(&SessionEvent::NoAnswer { baud: 9600 }));
    assert!(w
        .events
        .contains(&SessionEvent::BaudDetected { baud: 38400 }));
    assert!(w.events.contains(&SessionEvent::ConfigUnchanged));
    assert!(!w
        .lms
        .commands
        .iter()
        .any(|c| matches!(c, Command::SetVariant(_) | Command::WriteConfig(_))));
    assert!(!w.scans.is_empty());
}

#[test]
fn silence_triggers_reinit_and_recovery() {
    let (mut w, mut s) = streaming_at(Baud::B38400, 600);
    // The LMS resets behind our back: back at 9600, not streaming.
    w.lms.streaming = false;
    w.lms.baud = Baud::B9600;
    for _ in 0..2000 {
        w.step(&mut s, 5_000_000);
    }
    assert!(
        w.events
            .iter()
            .any(|e| matches!(e, SessionEvent::Silence { .. })),
        "{:#?}",
        w.events
    );
    assert_eq!(s.state(), SessionState::Streaming, "{:#?}", w.events);
    assert_eq!(w.lms.baud, Baud::B38400);
    assert!(s.counters().reinits >= 1);
    // A reset LMS did not scan while it was down: no scan counts as missed.
    assert_eq!(s.counters().scans_missed, 0);
}

#[test]
fn scans_streamed_while_the_host_could_not_read_count_as_missed_after_a_reinit() {
    let (mut w, mut s) = streaming_at(Baud::B38400, 600);
    // The cable is out for 2 s: the LMS keeps streaming at 38400 (a scan every 40 ms), the
    // host reads nothing, detects the silence and probes in vain.
    let mut sink = Vec::new();
    for _ in 0..400 {
        w.now_ns += 5_000_000;
        if w.now_ns % 40_000_000 < 5_000_000 {
            w.lms.scan(&mut sink);
        }
        w.to_host.clear();
        if s.next_deadline_ns().is_some_and(|d| d <= w.now_ns) {
            s.tick(w.now_ns);
        }
        while let Some(a) = s.poll_action() {
            match a {
                Action::SetBaud(b) => w.host_baud = b,
                Action::Event(e) => w.events.push(e),
                _ => {}
            }
        }
    }
    assert!(
        w.events
            .iter()
            .any(|e| matches!(e, SessionEvent::Silence { .. })),
        "the silence was noticed: {:#?}",
        w.events
    );
    // Plugged back in: the session finds the LMS still at 38400 and starts it again.
    for _ in 0..2000 {
        w.step(&mut s, 5_000_000);
    }
    assert_eq!(s.state(), SessionState::Streaming, "{:#?}", w.events);
    assert!(s.counters().reinits >= 1);
    // 50 scans (2 s at 25 Hz) plus the few until the probe stopped the stream (measured 52).
    let missed = s.counters().scans_missed;
    assert!((48..=60).contains(&missed), "missed {missed}");
}

#[test]
fn nak_is_retried_and_garbage_does_not_break_sync() {
    let mut lms = FakeLms::new(Units::Millimetres);
    lms.variant = Variant::A180_R50;
    let mut w = Wire::new(lms);
    let mut s = Session::new(SessionConfig {
        query_type: false,
        ..cfg(Baud::B9600)
    });
    s.start(w.now_ns);
    // Swallow the first write and answer NAK instead.
    let first = s.poll_action();
    while let Some(a) = s.poll_action() {
        if let Action::SetBaud(b) = a {
            w.host_baud = b;
        }
    }
    assert!(matches!(first, Some(Action::SetBaud(9600))));
    w.host_baud = 9600;
    w.to_host.push((Baud::B9600, vec![0x55, NAK]));
    w.step(&mut s, 1_000_000);
    assert!(w.events.contains(&SessionEvent::Nak));
    // The resend reached the peer and the session went on.
    for _ in 0..400 {
        w.step(&mut s, 5_000_000);
    }
    assert_eq!(s.state(), SessionState::Streaming, "{:#?}", w.events);
    // Garbage with false starts between scans while streaming.
    let before = w.scans.len();
    let naks = s.counters().naks;
    w.to_host.push((
        Baud::B9600,
        vec![0x02, 0x80, 0x10, 0x00, 0xB0, 0x13, 0x06, 0x15],
    ));
    for _ in 0..100 {
        w.step(&mut s, 5_000_000);
    }
    assert!(w.scans.len() >= before + 10);
    assert_eq!(w.scans.len(), w.sent_values.len());
    assert_eq!(w.scans.last().unwrap().raw, *w.sent_values.last().unwrap());
    // A 0x15 byte in the stream while no request awaits its ACK is data, not a NAK.
    assert_eq!(s.counters().naks, naks);
}

#[test]
fn stop_leaves_continuous_mode() {
    let mut s = Session::new(cfg(Baud::B9600));
    s.start(0);
    while s.poll_action().is_some() {}
    s.stop(1);
    let a = s.poll_action().unwrap();
    let mut want = Vec::new();
    encode(&Command::SwitchMode(OperatingMode::RequestOnly), &mut want);
    assert_eq!(a, Action::Write(want));
    assert_eq!(s.state(), SessionState::Idle);
}

#[test]
fn burst_of_scans_in_one_read_gets_increasing_back_dated_stamps() {
    let mut lms = FakeLms::new(Units::Millimetres);
    lms.baud = Baud::B38400;
    lms.variant = Variant::A180_R50;
    let mut w = Wire::new(lms);
    let mut s = Session::new(cfg(Baud::B38400));
    s.start(w.now_ns);
    w.run_actions(&mut s);
    for _ in 0..400 {
        w.step(&mut s, 5_000_000);
    }
    assert_eq!(s.state(), SessionState::Streaming);
    let n0 = w.scans.len();
    // Three scans arrive in one read (e.g. after the process was descheduled).
    w.lms.streaming = false;
    let mut burst = Vec::new();
    for _ in 0..3 {
        w.lms.scan(&mut burst);
    }
    let t = w.now_ns + 2_000_000_000;
    s.handle_bytes(t, &burst);
    w.run_actions(&mut s);
    let new = &w.scans[n0..];
    assert_eq!(new.len(), 3);
    let b = Baud::B38400.wire_time_ns(1);
    // The last one ends at the read, each starts one telegram time before it ends.
    assert_eq!(new[2].stamp_ns, t - 732 * b);
    assert_eq!(new[1].stamp_ns, t - 2 * 732 * b);
    assert_eq!(new[0].stamp_ns, t - 3 * 732 * b);
    assert!(new[0].stamp_ns > w.scans[n0 - 1].stamp_ns);
}

#[test]
fn a_sender_stalling_mid_scan_keeps_its_scan_while_streaming() {
    let (mut w, mut s) = streaming_at(Baud::B38400, 400);
    w.lms.streaming = false;
    let n0 = w.scans.len();
    let mut f = Vec::new();
    let want = w.lms.scan(&mut f);
    let t = w.now_ns + 10_000_000;
    s.handle_bytes(t, &f[..300]);
    // 300 ms of nothing (well past the inter-byte timeout), then the rest.
    s.tick(t + 300_000_000);
    s.handle_bytes(t + 300_000_000, &f[300..]);
    w.run_actions(&mut s);
    assert_eq!(
        w.scans.len(),
        n0 + 1,
        "{:#?}",
        &w.events[w.events.len().saturating_sub(3)..]
    );
    assert_eq!(w.scans.last().unwrap().raw, want);
    assert_eq!(s.counters().resyncs, 0);
}

#[test]
fn scans_missing_from_the_stream_are_counted() {
    let (mut w, mut s) = streaming_at(Baud::B500000, 400);
    assert!(w.scans.len() >= 10, "{}", w.scans.len());
    assert_eq!(
        s.counters().scans_missed,
        0,
        "a regular stream misses nothing"
    );
    // The cable is cut for 10 scan periods (40 ms each): the LMS scans, nothing arrives.
    let mut sink = Vec::new();
    for _ in 0..10 {
        w.now_ns += 40_000_000;
        w.lms.scan(&mut sink);
    }
    let n0 = w.scans.len();
    for _ in 0..40 {
        w.step(&mut s, 5_000_000);
    }
    assert!(w.scans.len() > n0, "streaming resumed");
    // One slot may be shared with the scan in flight when the cut started.
    let missed = s.counters().scans_missed;
    assert!((9..=11).contains(&missed), "missed {missed}");
    // A corrupted telegram is a CRC error and its slot one more missed scan.
    let mut bad = Vec::new();
    w.lms.scan(&mut bad);
    let k = bad.len() / 2;
    bad[k] ^= 0x55;
    w.now_ns += 40_000_000;
    s.handle_bytes(w.now_ns, &bad);
    w.run_actions(&mut s);
    let crc_before = s.counters().crc_errors;
    assert!(crc_before >= 1);
    for _ in 0..40 {
        w.step(&mut s, 5_000_000);
    }
    assert_eq!(
        s.counters().scans_missed,
        missed + 1,
        "the corrupted scan's slot"
    );
}
