//! `fuzzyloc-emu`'s scenario player over real ptys against the hw drivers: the SICK session
//! driver (`sick::driver::LmsDriver` on a `serial::SerialLink`) and the ros_arduino_bridge
//! odometry source. Timing is asserted only with generous watchdogs.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{channel, Receiver};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use fuzzyloc_codecs::arduino::{ArduinoConfig, ArduinoSource};
use fuzzyloc_codecs::odometry::{Motion, OdometrySample, OdometrySource};
use fuzzyloc_codecs::sick::protocol::{Baud, Units, Variant};
use fuzzyloc_codecs::sick::session::{LmsScan, Session, SessionConfig, SessionEvent, SessionState};
use fuzzyloc_emu::lms::SentScan;
use fuzzyloc_emu::{EmuOptions, EmuRecord, EmuSummary, Emulator};
use fuzzyloc_hw::driver::LmsDriver;
use fuzzyloc_hw::serial::{Link, LinkError, SerialLink, SerialOptions};
use fuzzyloc_sim::scenario::Scenario;

fn scenario(dir: &Path, extra: &str) -> Scenario {
    let text = format!(
        r#"
seed = 5
[world]
map = "office"
[robot]
start = [1.0, 4.0, 0.0]
waypoints = [[7.95, 4.0], [7.95, 2.5], [5.0, 2.5], [7.95, 2.5], [7.95, 4.0], [1.0, 4.0]]
looped = true
[lms]
path = "{lms}"
power_up_delay_s = 1.0
[encoder_bridge]
kind = "arduino"
path = "{enc}"
[truth]
publish = false
{extra}
"#,
        lms = dir.join("lms0").display(),
        enc = dir.join("enc0").display()
    );
    Scenario::from_toml_str(&text, "test scenario").unwrap()
}

/// The emulator running in its own thread (it is built there: it owns ptys and is not `Send`).
struct Running {
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<EmuSummary>>,
    records_rx: Receiver<EmuRecord>,
    /// What the emulator recorded so far ([`Running::collect`]).
    records: Vec<EmuRecord>,
    /// Monotonic time of the emulator's simulation time 0: its clock, on which the scenario's
    /// events happen.
    origin_mono: u64,
}

impl Running {
    fn start(s: Scenario) -> Running {
        let stop = Arc::new(AtomicBool::new(false));
        let (tx, records) = channel();
        let (ready_tx, ready) = channel();
        let st = stop.clone();
        let handle = std::thread::spawn(move || {
            let mut emu = Emulator::from_scenario(&s, &EmuOptions::default())
                .unwrap()
                .with_recorder(tx);
            ready_tx.send(emu.origin_mono_ns()).unwrap();
            emu.run(&st).unwrap()
        });
        let origin_mono = ready
            .recv_timeout(Duration::from_secs(10))
            .expect("emulator ready");
        Running {
            stop,
            handle: Some(handle),
            records_rx: records,
            records: Vec::new(),
            origin_mono,
        }
    }

    /// The emulator's simulation time now (what its loop computes at each iteration).
    fn sim_ns(&self) -> u64 {
        fuzzyloc_shm::now_ns().saturating_sub(self.origin_mono)
    }

    /// Takes what the emulator has recorded since the last call.
    fn collect(&mut self) {
        self.records.extend(self.records_rx.try_iter());
    }

    /// Good scan telegrams (CRC intact) queued after `sim_ns`, on the emulator's clock.
    fn good_scans_queued_after(&mut self, sim_ns: u64) -> usize {
        self.collect();
        self.records
            .iter()
            .filter(|r| {
                matches!(r, EmuRecord::Scan { scan, .. }
                    if !scan.crc_corrupted && scan.queued_ns > sim_ns)
            })
            .count()
    }

    /// Stops the emulator just after it queued a scan telegram (the one a plain stop would cut
    /// off), while `host` reads on until the emulator has ended its stream and exited. Every
    /// scan it sent has then reached the host, which then sees the device go away. Also returns
    /// when the stop was raised (monotonic ns). The time limit is a watchdog for a hang only.
    fn finish(mut self, host: &mut Host) -> (EmuSummary, Vec<EmuRecord>, u64) {
        let watchdog = Instant::now() + Duration::from_secs(60);
        let scans = |r: &[EmuRecord]| {
            r.iter()
                .filter(|r| matches!(r, EmuRecord::Scan { .. }))
                .count()
        };
        self.collect();
        let before = scans(&self.records);
        while scans(&self.records) == before {
            assert!(Instant::now() < watchdog, "no scan to stop after");
            host.poll();
            self.collect();
        }
        self.stop.store(true, Ordering::Relaxed);
        let stopped_mono = fuzzyloc_shm::now_ns();
        let handle = self.handle.take().unwrap();
        while !handle.is_finished() {
            assert!(
                Instant::now() < watchdog,
                "the emulator did not end its stream"
            );
            host.poll();
        }
        let summary = handle.join().unwrap();
        // The emulator has closed the device; the host may not have polled the hang-up yet.
        while host.driver.is_some() {
            assert!(
                Instant::now() < watchdog,
                "the host did not see the device go"
            );
            host.poll();
        }
        self.collect();
        (summary, std::mem::take(&mut self.records), stopped_mono)
    }
}

fn session_cfg() -> SessionConfig {
    SessionConfig {
        target_baud: Baud::B500000,
        variant: Variant::A180_R100,
        units: Units::Millimetres,
        power_up_wait_ms: 3000,
        ..SessionConfig::default()
    }
}

fn open(path: &Path, baud: u32) -> Option<SerialLink> {
    SerialLink::open(
        path,
        SerialOptions {
            baud,
            ..SerialOptions::default()
        },
    )
    .ok()
}

/// The host side: an LMS driver that reconnects (polling the path every 100 ms) after a
/// disconnect and then probes the last known rate first, without waiting for a power-on.
struct Host {
    path: PathBuf,
    driver: Option<LmsDriver<SerialLink>>,
    last_baud: Baud,
    scans: Vec<(u64, LmsScan)>,
    events: Vec<SessionEvent>,
    /// Monotonic times of the reconnects and disconnects (the emulator's records use the same
    /// clock).
    reconnects: Vec<u64>,
    disconnects: Vec<u64>,
    reinits: u64,
    crc_errors: u64,
    bad_telegrams: u64,
}

impl Host {
    fn new(path: &Path) -> Host {
        let link = open(path, 9600).expect("the LMS link exists");
        let driver = LmsDriver::new(Session::new(session_cfg()), link, fuzzyloc_shm::now_ns);
        Host {
            path: path.into(),
            driver: Some(driver),
            last_baud: Baud::B9600,
            scans: Vec::new(),
            events: Vec::new(),
            reconnects: Vec::new(),
            disconnects: Vec::new(),
            reinits: 0,
            crc_errors: 0,
            bad_telegrams: 0,
        }
    }

    fn poll(&mut self) {
        let Some(d) = &mut self.driver else {
            if let Some(link) = open(&self.path, self.last_baud.bits_per_s()) {
                let mut bauds = vec![self.last_baud];
                bauds.extend(Baud::ALL.into_iter().filter(|&b| b != self.last_baud));
                let cfg = SessionConfig {
                    bauds,
                    power_up_wait_ms: 0,
                    ..session_cfg()
                };
                self.driver = Some(LmsDriver::new(
                    Session::new(cfg),
                    link,
                    fuzzyloc_shm::now_ns,
                ));
                self.reconnects.push(fuzzyloc_shm::now_ns());
            } else {
                std::thread::sleep(Duration::from_millis(100));
            }
            return;
        };
        let (scans, events) = (&mut self.scans, &mut self.events);
        let r = d.poll(
            Duration::from_millis(5),
            &mut |s| {
                scans.push((fuzzyloc_shm::now_ns(), s));
                None
            },
            &mut |e| events.push(e.clone()),
        );
        self.last_baud = d.session().baud();
        let c = d.session().counters();
        if let Err(LinkError::Disconnected { .. }) = r {
            // Counters of a session are per connection: keep the totals.
            self.reinits += c.reinits;
            self.crc_errors += c.crc_errors;
            self.bad_telegrams += c.bad_telegrams;
            self.driver = None;
            self.disconnects.push(fuzzyloc_shm::now_ns());
        }
    }

    fn streaming(&self) -> bool {
        self.driver
            .as_ref()
            .is_some_and(|d| d.session().state() == SessionState::Streaming)
    }

    /// `(re-initialisations, CRC errors, bad telegrams)` over all connections.
    fn totals(&self) -> (u64, u64, u64) {
        let c = self
            .driver
            .as_ref()
            .map(|d| d.session().counters())
            .unwrap_or_default();
        (
            self.reinits + c.reinits,
            self.crc_errors + c.crc_errors,
            self.bad_telegrams + c.bad_telegrams,
        )
    }
}

fn sent_scans(records: &[EmuRecord]) -> Vec<SentScan> {
    records
        .iter()
        .filter_map(|r| {
            if let EmuRecord::Scan { scan, .. } = r {
                Some((**scan).clone())
            } else {
                None
            }
        })
        .collect()
}

/// Every delivered scan equals a sent one word for word, in order; returns, per sent scan,
/// whether it was delivered.
fn assert_delivered_exactly(sent: &[SentScan], got: &[(u64, LmsScan)]) -> Vec<bool> {
    let mut delivered = vec![false; sent.len()];
    let mut i = 0;
    for (k, (_, s)) in got.iter().enumerate() {
        while i < sent.len() && (sent[i].crc_corrupted || sent[i].values != s.raw) {
            i += 1;
        }
        assert!(i < sent.len(), "delivered scan {k} matches no sent scan");
        delivered[i] = true;
        i += 1;
    }
    delivered
}

#[test]
fn driver_initialises_from_power_up_to_500000_streams_exact_scans_and_odometry_matches_ticks() {
    let dir = tempfile::tempdir().unwrap();
    let emu = Running::start(scenario(dir.path(), ""));
    let mut host = Host::new(&dir.path().join("lms0"));
    let enc_link = open(&dir.path().join("enc0"), 57600).expect("encoder link");
    let mut odo = OdoHost::new(enc_link);
    let deadline = Instant::now() + Duration::from_secs(30);
    while Instant::now() < deadline && (host.scans.len() < 60 || odo.samples.len() < 15) {
        host.poll();
        odo.poll();
    }
    assert!(host.streaming(), "{:?}", host.events);
    let (summary, records, _) = emu.finish(&mut host);
    assert!(
        host.events
            .iter()
            .any(|e| matches!(e, SessionEvent::PowerOn { .. })),
        "{:?}",
        host.events
    );
    assert!(host
        .events
        .iter()
        .any(|e| matches!(e, SessionEvent::BaudSwitched { baud: 500_000 })));
    assert!(records
        .iter()
        .any(|r| matches!(r, EmuRecord::BaudSwitch { baud: 500_000, .. })));
    let sent = sent_scans(&records);
    assert!(host.scans.len() >= 60, "{} scans", host.scans.len());
    assert_delivered_exactly(&sent, &host.scans);
    // No re-initialisation and no CRC error; a telegram cut by the host's 35 ms inter-byte
    // timeout (an emulator descheduled on a loaded machine) is the only tolerated loss.
    let (reinits, crc_errors, cut) = host.totals();
    assert_eq!(reinits, 0);
    assert!(
        crc_errors <= cut,
        "{crc_errors} CRC errors, {cut} cut telegrams"
    );
    assert_eq!(summary.lms.unwrap().power_ons, 1);
    // The emulator was stopped with a telegram on the wire and the host reading on: it ended
    // its stream only once the host had read every byte, so every scan it sent arrived, the
    // last one too (cut telegrams as above aside).
    assert_eq!(summary.lms_drained, Some(true));
    let missing = sent.len() - host.scans.len();
    assert!(
        missing as u64 <= cut,
        "{missing} of {} sent scans missing ({cut} cut)",
        sent.len()
    );

    // Odometry: each sample is the difference of two consecutive `e` replies, in metres.
    let counts: Vec<[i32; 2]> = records
        .iter()
        .filter_map(|r| {
            if let EmuRecord::Encoders { counts, .. } = r {
                Some(*counts)
            } else {
                None
            }
        })
        .collect();
    assert!(
        odo.samples.len() >= 15 && counts.len() > odo.samples.len(),
        "{} samples, {} replies",
        odo.samples.len(),
        counts.len()
    );
    // Odometry: the source's first reply is its baseline; after it, each sample is the
    // difference of two of the emulator's `e` replies (consecutive unless the host timed out
    // and skipped one), in metres. So every running sum lands exactly on a reply.
    let tpm = ArduinoConfig::default().ticks_per_m;
    let mut pos = 0;
    let mut single_steps = 0;
    for (k, s) in odo.samples.iter().enumerate() {
        let Motion::Wheels { left_m, right_m } = s.motion else {
            panic!("{s:?}")
        };
        let (dl, dr) = (left_m * tpm, right_m * tpm);
        assert!(
            (dl - dl.round()).abs() < 1e-6 && (dr - dr.round()).abs() < 1e-6,
            "whole ticks: {dl} {dr}"
        );
        let d = [dl.round() as i64, dr.round() as i64];
        // The sample is the difference of two replies at or after the previous sample's end
        // (normally the next one; later ones when the host timed out or reset its baseline).
        let found = (pos..counts.len()).find_map(|a| {
            (a + 1..counts.len().min(a + 6)).find_map(|b| {
                let hit = (counts[b][0] - counts[a][0]) as i64 == d[0]
                    && (counts[b][1] - counts[a][1]) as i64 == d[1];
                hit.then_some((a, b))
            })
        });
        let Some((a, b)) = found else {
            panic!("sample {k}: {d:?} ticks is no difference of replies after {pos}: {counts:?}")
        };
        if b == a + 1 && (a == pos || k == 0) {
            single_steps += 1;
        }
        pos = b;
    }
    // A sample spans more than one reply only after a reply the source gave up on (a timeout,
    // which a loaded machine causes), a bad reply or a jump it refused: each one is counted.
    let c = odo.src.counters();
    let skips = (odo.samples.len() - single_steps) as u64;
    assert!(
        skips <= c.timeouts + c.bad_replies + c.jumps,
        "{skips} of {} samples span several replies: {c:?}",
        odo.samples.len()
    );
    let moved: f64 = odo
        .samples
        .iter()
        .map(|s| {
            if let Motion::Wheels { left_m, right_m } = s.motion {
                0.5 * (left_m + right_m)
            } else {
                0.0
            }
        })
        .sum();
    assert!(moved > 0.2, "the robot drove: {moved} m");
}

/// The ros_arduino_bridge source over a pty.
struct OdoHost {
    link: SerialLink,
    src: ArduinoSource,
    samples: Vec<OdometrySample>,
    buf: Vec<u8>,
}

impl OdoHost {
    fn new(link: SerialLink) -> Self {
        let mut src = ArduinoSource::new(ArduinoConfig::default());
        src.start(fuzzyloc_shm::now_ns());
        Self {
            link,
            src,
            samples: Vec::new(),
            buf: vec![0; 256],
        }
    }

    fn poll(&mut self) {
        let now = fuzzyloc_shm::now_ns();
        self.src.tick(now);
        while let Some(w) = self.src.poll_write() {
            self.link.write_all(&w).unwrap();
        }
        let n = self
            .link
            .read_timeout(&mut self.buf, Duration::from_millis(1))
            .unwrap();
        if n > 0 {
            self.src
                .handle_bytes(fuzzyloc_shm::now_ns(), &self.buf[..n]);
        }
        while let Some(s) = self.src.poll_sample() {
            self.samples.push(s);
        }
    }
}

#[test]
fn driver_survives_unplug_and_power_cycle_and_drops_corrupted_scans() {
    let dir = tempfile::tempdir().unwrap();
    let events = r#"
[[events]]
at_s = 4.0
kind = "unplug"
device = "lms"
duration_s = 2.0
[[events]]
at_s = 12.0
kind = "power_cycle"
device = "lms"
[[events]]
at_s = 18.0
kind = "crc_rate"
device = "lms"
rate = 0.05
"#;
    let mut emu = Running::start(scenario(dir.path(), events));
    let mut host = Host::new(&dir.path().join("lms0"));
    // Phases on the emulator's clock (its events are scheduled on it), not the test's: the
    // totals just before the CRC faults start, then on to 24 s and at least 25 good scans
    // queued after 18.5 s (how many fit in a stretch of its clock depends on how often a
    // loaded machine runs it). The time limit is a watchdog.
    let (from, window_scans) = (18_500_000_000, 25);
    let watchdog = Instant::now() + Duration::from_secs(120);
    let mut before_crc = None;
    while emu.sim_ns() < 24_000_000_000 || emu.good_scans_queued_after(from) < window_scans {
        assert!(Instant::now() < watchdog, "24 s of scenario took 120 s");
        host.poll();
        if before_crc.is_none() && emu.sim_ns() > 17_500_000_000 {
            before_crc = Some(host.totals());
        }
    }
    let (_, crc_before, cut_before) = before_crc.unwrap();
    assert!(
        host.streaming(),
        "{:?}",
        &host.events[host.events.len().saturating_sub(10)..]
    );
    let origin_mono = emu.origin_mono;
    let (summary, records, stopped_mono) = emu.finish(&mut host);
    let replugs: Vec<u64> = records
        .iter()
        .filter_map(|r| {
            if let EmuRecord::Replugged { mono_ns, .. } = r {
                Some(*mono_ns)
            } else {
                None
            }
        })
        .collect();
    assert_eq!(replugs.len(), 1, "replugged once");
    // Unplug: the driver noticed, reconnected after the device came back, and streamed again
    // before the next event (the power cycle at 12 s); then the emulator's exit.
    assert_eq!(host.disconnects.len(), 2, "one disconnect and the end");
    assert!(host.disconnects[1] > stopped_mono);
    assert_eq!(host.reconnects.len(), 1);
    let (back, rc) = (replugs[0], host.reconnects[0]);
    let power_cycle = origin_mono + 12_000_000_000;
    assert!(
        host.disconnects[0] < back && back <= rc,
        "unplugged, replugged, reconnected"
    );
    let resumed = host
        .scans
        .iter()
        .find(|(t, _)| *t > rc)
        .map(|(t, _)| *t)
        .expect("scans after the reconnect");
    assert!(
        resumed < power_cycle,
        "streaming {} ms after the reconnect, {} ms after the power cycle was due",
        (resumed - rc) / 1_000_000,
        (resumed as i64 - power_cycle as i64) / 1_000_000
    );
    // Power cycle at t = 12 s: a new 0x90, the session re-initialised and streams again.
    assert_eq!(summary.lms.unwrap().power_ons, 2);
    let (reinits, crc_errors, cut) = host.totals();
    assert!(reinits >= 1, "power cycle detected");
    let powered_on: Vec<u64> = records
        .iter()
        .filter_map(|r| {
            if let EmuRecord::PoweredOn { mono_ns } = r {
                Some(*mono_ns)
            } else {
                None
            }
        })
        .collect();
    assert_eq!(powered_on.len(), 2, "{powered_on:?}");
    assert!(powered_on[1] > power_cycle);
    // 5 % corrupted from t = 18 s: each counted once, every good one delivered word for word.
    // The emulator ended its stream with the host reading, so everything it sent arrived.
    assert_eq!(summary.lms_drained, Some(true));
    let sent = sent_scans(&records);
    let corrupted = sent.iter().filter(|s| s.crc_corrupted).count() as u64;
    assert!(corrupted >= 3, "{corrupted}");
    let (crc_late, cut_late) = (crc_errors - crc_before, cut - cut_before);
    assert!(
        crc_late + cut_late >= corrupted && crc_late <= corrupted,
        "crc errors {crc_late} (+{cut_late} cut) vs corrupted {corrupted}"
    );
    let delivered = assert_delivered_exactly(&sent, &host.scans);
    // After the power cycle the session streams again: from its first scan delivered on, every
    // good scan queued before the CRC faults reached the host (only a telegram cut by the
    // inter-byte timeout on a loaded machine may be missing).
    let powered_sim = powered_on[1] - origin_mono;
    let first_after = (0..sent.len())
        .find(|&k| delivered[k] && sent[k].queued_ns > powered_sim)
        .expect("scans after the power cycle");
    let crc_from = 18_000_000_000;
    let streamed: Vec<usize> = (first_after..sent.len())
        .filter(|&k| sent[k].queued_ns < crc_from)
        .collect();
    let missing = streamed.iter().filter(|&&k| !delivered[k]).count();
    assert!(
        missing as u64 <= cut_before,
        "{missing} of {} scans missing after the power cycle ({cut_before} cut)",
        streamed.len()
    );
    // Every good scan queued from 18.5 s to the end, the last one too, reached the host (only
    // a telegram cut by the inter-byte timeout on a loaded machine may be missing).
    let window: Vec<usize> = (0..sent.len())
        .filter(|&k| !sent[k].crc_corrupted && sent[k].queued_ns > from)
        .collect();
    let missing = window.iter().filter(|&&k| !delivered[k]).count();
    // Not vacuous: the run went on until the window held that many.
    assert!(
        window.len() >= window_scans,
        "{} good scans in the window",
        window.len()
    );
    assert!(
        missing as u64 <= cut_late,
        "{missing} of {} good scans missing ({cut_late} cut)",
        window.len()
    );
}

/// A host that closed the device before the emulator stopped is not waited for: the end of the
/// run finds no host with the LMS open and closes at once, without claiming a drain.
#[test]
fn a_host_that_has_gone_is_not_waited_for_at_the_end() {
    let dir = tempfile::tempdir().unwrap();
    let mut emu = Running::start(scenario(dir.path(), ""));
    let mut host = Host::new(&dir.path().join("lms0"));
    // Until a few scans streamed; the time limit is a watchdog for a hang only.
    let watchdog = Instant::now() + Duration::from_secs(60);
    while host.scans.len() < 5 {
        assert!(Instant::now() < watchdog, "{:?}", host.events);
        host.poll();
    }
    assert!(host.streaming());
    drop(host);
    emu.stop.store(true, Ordering::Relaxed);
    let summary = emu.handle.take().unwrap().join().unwrap();
    assert_eq!(summary.lms_drained, None);
    assert!(summary.lms.unwrap().scans_sent >= 5);
}
