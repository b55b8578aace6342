//! Serial device emulators on pseudo-terminals: the SICK LMS 2xx, a ros_arduino_bridge
//! board and an rFLEX base, sensing the simulated world of [`fuzzyloc_sim`], so the real
//! `fuzzyloc-hw` process runs unchanged against them.
//!
//! Layers:
//! * [`pty`]: ptys in raw mode with stable symlinks (socat `link=` style), the host's termios
//!   speed read back from the master;
//! * [`pacing`]: bytes released at the baud rate (a pty has no speed);
//! * [`faults`]: CRC corruption, byte drops, garbage bursts, baud-mismatch garbling;
//! * [`lms`], [`bridges`]: the devices, sans-IO (bytes and time in, bytes out), built on the
//!   protocol codecs of `fuzzyloc_codecs` (`sick`, `arduino`, `rflex`);
//! * [`Emulator`]: the scenario player: clock, simulation, timed events (unplug, power cycle,
//!   stall, garbage, rates, encoder stall, kidnap), pty I/O and ground truth over iceoryx2.

pub mod bridges;
pub mod faults;
pub mod lms;
pub mod pacing;
pub mod pty;

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::Sender;

use fuzzyloc_core::geometry::Pose2;

use bridges::{ArduinoEmulator, RflexEmulator};
use faults::FaultConfig;
use lms::{LmsEmuConfig, LmsEmulator, LmsEvent, SentScan};
use pty::{PtyDevice, PtyError};

use fuzzyloc_codecs::sick::protocol::MeasuringMode;
use fuzzyloc_sim::scenario::{BridgeKind, Device, Event, EventKind, Scenario, ScenarioError};
use fuzzyloc_sim::Simulation;

/// Why the emulator could not start or stopped.
#[derive(Debug, thiserror::Error)]
pub enum EmuError {
    #[error(transparent)]
    Pty(#[from] PtyError),
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    #[error("laser settings of the scenario: {0}")]
    Laser(String),
    #[error("ground truth publisher: {0}")]
    Truth(String),
    #[error("pty I/O on {path}: {error}")]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
}

/// Overrides of the scenario's device settings (from the command line).
#[derive(Debug, Clone, Default)]
pub struct EmuOptions {
    /// Symlink path of the LMS (overrides `[lms] path`); `Some("")` disables the LMS.
    pub lms_path: Option<PathBuf>,
    /// Symlink path of the encoder bridge (overrides `[encoder_bridge] path`).
    pub encoders_path: Option<PathBuf>,
    /// Overrides `[truth] publish`.
    pub publish_truth: Option<bool>,
    /// Overrides `[truth] root`.
    pub root: Option<String>,
    /// Overrides `duration_s` (0 = until stopped).
    pub duration_s: Option<f64>,
    /// Extra continuous faults for the LMS (a non-zero flag overrides the scenario).
    pub lms_faults: Option<FaultConfig>,
}

/// Something the emulator did, with monotonic timestamps (for tests and the bench log).
#[derive(Debug, Clone, PartialEq)]
pub enum EmuRecord {
    /// A scan telegram was queued on the LMS line; `acq_mono_ns` is its true acquisition time.
    Scan {
        acq_mono_ns: u64,
        scan: Box<SentScan>,
    },
    PoweredOn {
        mono_ns: u64,
    },
    LmsCommand {
        mono_ns: u64,
        code: u8,
    },
    BaudSwitch {
        mono_ns: u64,
        baud: u32,
    },
    Unplugged {
        mono_ns: u64,
        device: Device,
    },
    Replugged {
        mono_ns: u64,
        device: Device,
        path: PathBuf,
    },
    /// An `e` reply or an rFLEX report pair, with the counts sent.
    Encoders {
        mono_ns: u64,
        counts: [i32; 2],
    },
    Kidnapped {
        mono_ns: u64,
        pose: Pose2,
    },
}

/// Where truth samples go: iceoryx2 (`fuzzyloc/<root>/truth`) in the binary.
pub trait TruthSink {
    fn publish(&mut self, truth: fuzzyloc_shm::Truth) -> Result<(), String>;
}

/// The iceoryx2 truth publisher (via the shared service definitions of `fuzzyloc_shm`).
pub struct ShmTruth {
    _node: iceoryx2::node::Node<fuzzyloc_shm::services::Ipc>,
    publisher: fuzzyloc_shm::services::TopicPublisher<fuzzyloc_shm::Truth>,
}

impl ShmTruth {
    pub fn new(root: &str) -> Result<Self, EmuError> {
        use fuzzyloc_shm::services;
        let err = |e: services::ServiceError| EmuError::Truth(e.to_string());
        let root = services::Root::new(root).map_err(err)?;
        let node = services::create_node_with(
            "fuzzyloc-emu",
            iceoryx2::prelude::SignalHandlingMode::Disabled,
        )
        .map_err(err)?;
        let publisher = services::truth(&node, &root)
            .map_err(err)?
            .publisher()
            .map_err(err)?;
        Ok(Self {
            _node: node,
            publisher,
        })
    }
}

impl TruthSink for ShmTruth {
    fn publish(&mut self, truth: fuzzyloc_shm::Truth) -> Result<(), String> {
        self.publisher.send_copy(truth).map_err(|e| e.to_string())
    }
}

/// A device's pty, which an unplug removes and a replug recreates at the same path.
#[derive(Debug)]
struct Port {
    device: Device,
    path: PathBuf,
    baud: u32,
    dev: Option<PtyDevice>,
    back_at_ns: Option<u64>,
    buf: Vec<u8>,
    out: Vec<u8>,
}

impl Port {
    fn open(device: Device, path: &Path, baud: u32) -> Result<Port, EmuError> {
        let dev = PtyDevice::open(path, baud)?;
        tracing::info!(device = ?device, link = %path.display(), pty = %dev.pty.slave_path().display(), "device ready");
        Ok(Port {
            device,
            path: path.into(),
            baud,
            dev: Some(dev),
            back_at_ns: None,
            buf: vec![0; 4096],
            out: Vec::with_capacity(4096),
        })
    }

    fn unplug(&mut self, now_ns: u64, dur_ns: u64) {
        self.dev = None;
        self.back_at_ns = Some(now_ns + dur_ns);
        tracing::info!(device = ?self.device, link = %self.path.display(), "unplugged");
    }

    /// Replugs when due; returns whether it did.
    fn maintain(&mut self, now_ns: u64) -> Result<bool, EmuError> {
        if self.back_at_ns.is_some_and(|t| now_ns >= t) {
            self.back_at_ns = None;
            let dev = PtyDevice::open(&self.path, self.baud)?;
            tracing::info!(device = ?self.device, link = %self.path.display(), pty = %dev.pty.slave_path().display(), "replugged");
            self.dev = Some(dev);
            return Ok(true);
        }
        Ok(false)
    }

    fn host_baud(&self) -> Option<u32> {
        self.dev
            .as_ref()
            .and_then(|d| d.pty.host_baud())
            .filter(|&b| b > 0)
    }

    /// Reads what the host wrote (nothing while unplugged).
    fn read(&mut self) -> &[u8] {
        let mut n = 0;
        if let Some(d) = &self.dev {
            while n < self.buf.len() {
                match d.pty.read(&mut self.buf[n..]) {
                    Ok(0) | Err(_) => break,
                    Ok(k) => n += k,
                }
            }
        }
        &self.buf[..n]
    }

    /// Writes `self.out`. Bytes sent while unplugged, and bytes the pty cannot take, are lost
    /// like bytes on a line nobody listens to; with `keep` the latter wait for the next flush
    /// instead (the end of a run, when every byte sent must reach the host).
    fn flush(&mut self, keep: bool) {
        if let Some(d) = &self.dev {
            if !self.out.is_empty() {
                match d.pty.write(&self.out) {
                    Ok(n) if keep => {
                        self.out.drain(..n);
                        return;
                    }
                    Ok(_) => {}
                    Err(e) => {
                        tracing::debug!(device = ?self.device, error = %e, "write to pty failed")
                    }
                }
            }
        }
        self.out.clear();
    }

    /// Whether every byte flushed so far has been read by the host (or lost to an unplug).
    fn delivered(&self) -> bool {
        self.out.is_empty()
            && self.dev.as_ref().is_none_or(|d| {
                // An error polling our own fd: nothing is known to wait, so nothing to wait for.
                !d.pty.host_has_unread().unwrap_or(false)
            })
    }

    fn fd(&self) -> Option<i32> {
        self.dev.as_ref().map(|d| d.pty.master_fd())
    }
}

#[derive(Debug)]
enum Bridge {
    Arduino(ArduinoEmulator),
    Rflex(RflexEmulator),
}

/// Counters reported when the emulator stops.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct EmuSummary {
    pub scenario: String,
    pub sim_time_s: f64,
    pub lms: Option<lms::LmsStats>,
    pub lms_faults: Option<faults::FaultStats>,
    pub bridge: Option<bridges::BridgeStats>,
    pub events_applied: usize,
    pub truth_published: u64,
    pub truth_errors: u64,
    /// Whether, at the end of the run, the host had read every byte the streaming LMS sent
    /// before its pty was closed ([`Emulator::run`]); `false` when [`DRAIN_WATCHDOG`] ran out
    /// first, `None` without an LMS, when it was not streaming or when no host had it open.
    pub lms_drained: Option<bool>,
    /// Longest time between two emulator iterations (a stalled emulator delays bytes: a host
    /// with a 35 ms inter-byte timeout then drops a truncated telegram).
    pub max_loop_gap_ms: f64,
    /// Iterations that came more than 20 ms after the previous one.
    pub late_loops: u64,
    /// Longest single iteration.
    pub max_step_ms: f64,
}

/// How long the end of a run waits for the host to read what the LMS sent (a host that does
/// not read at all, e.g. none is connected, must not keep the emulator from exiting).
pub const DRAIN_WATCHDOG: std::time::Duration = std::time::Duration::from_secs(5);

/// The scenario player.
pub struct Emulator {
    pub sim: Simulation,
    name: String,
    lms: Option<(LmsEmulator, Port)>,
    bridge: Option<(Bridge, Port)>,
    events: Vec<Event>,
    next_event: usize,
    origin_mono_ns: u64,
    duration_ns: u64,
    truth: Option<Box<dyn TruthSink>>,
    truth_period_ns: u64,
    next_truth_ns: u64,
    truth_seq: u64,
    recorder: Option<Sender<EmuRecord>>,
    summary: EmuSummary,
    /// The run is ending ([`Emulator::end_stream`]): timed events no longer apply.
    ending: bool,
}

impl Emulator {
    /// Builds the world, the simulation and the devices (ptys and links are created now) of a
    /// scenario. Truth is published only if a sink is given ([`Emulator::with_truth`]).
    pub fn from_scenario(s: &Scenario, opts: &EmuOptions) -> Result<Self, EmuError> {
        let world = s.world()?;
        let sim = Simulation::new(world, s.sim_config());
        let origin = fuzzyloc_shm::now_ns();
        let variant = s
            .laser
            .variant()
            .ok_or_else(|| EmuError::Laser("unsupported variant".into()))?;
        let lms_path = opts.lms_path.clone().unwrap_or_else(|| s.lms.path.clone());
        let lms = if lms_path.as_os_str().is_empty() {
            None
        } else {
            let faults = opts.lms_faults.unwrap_or(FaultConfig {
                crc_corruption_rate: s.lms.crc_corruption_rate,
                byte_drop_rate: s.lms.byte_drop_rate,
                garbage_bursts_per_min: s.lms.garbage_bursts_per_min,
                garbage_burst_len: s.lms.garbage_burst_len,
            });
            let cfg = LmsEmuConfig {
                power_up_delay_ns: (s.lms.power_up_delay_s * 1e9) as u64,
                start_baud: s.lms.baud,
                type_string: s.lms.type_string.clone(),
                variant,
                units: s.laser.units.into(),
                measuring_mode: MeasuringMode(s.laser.measuring_mode),
                config_len: 35,
                faults,
                seed: s.seed,
            };
            let mut dev = LmsEmulator::new(cfg, 0);
            dev.record_events(true);
            Some((dev, Port::open(Device::Lms, &lms_path, s.lms.baud)?))
        };
        let enc_path = opts
            .encoders_path
            .clone()
            .unwrap_or_else(|| s.encoder_bridge.path.clone());
        let b = &s.encoder_bridge;
        let faults = FaultConfig {
            crc_corruption_rate: 0.0,
            byte_drop_rate: b.byte_drop_rate,
            garbage_bursts_per_min: b.garbage_bursts_per_min,
            garbage_burst_len: b.garbage_burst_len,
        };
        let bridge = match b.kind {
            _ if enc_path.as_os_str().is_empty() => None,
            BridgeKind::None => None,
            BridgeKind::Arduino => Some((
                Bridge::Arduino(ArduinoEmulator::new(faults, s.seed ^ 0xA5)),
                Port::open(Device::Encoders, &enc_path, bridges::ARDUINO_BAUD)?,
            )),
            BridgeKind::Rflex => Some((
                Bridge::Rflex(RflexEmulator::new(
                    b.dist_ticks_per_m,
                    // Per radian, as the rFLEX codec counts (and as the device process converts
                    // its `odometry.ticks_per_deg`).
                    b.angle_ticks_per_deg.to_degrees(),
                    faults,
                    s.seed ^ 0x5A,
                )),
                Port::open(Device::Encoders, &enc_path, bridges::RFLEX_BAUD)?,
            )),
        };
        let duration_s = opts.duration_s.unwrap_or(s.duration_s);
        Ok(Self {
            sim,
            name: s.name.clone(),
            lms,
            bridge,
            events: s.events.clone(),
            next_event: 0,
            origin_mono_ns: origin,
            duration_ns: (duration_s * 1e9) as u64,
            truth: None,
            truth_period_ns: if s.truth.rate_hz > 0.0 {
                (1e9 / s.truth.rate_hz) as u64
            } else {
                0
            },
            next_truth_ns: 0,
            truth_seq: 0,
            recorder: None,
            summary: EmuSummary {
                scenario: s.name.clone(),
                ..EmuSummary::default()
            },
            ending: false,
        })
    }

    /// Publishes ground truth to `sink` (one sample per scan sent, plus `[truth] rate_hz`).
    pub fn with_truth(mut self, sink: Box<dyn TruthSink>) -> Self {
        self.truth = Some(sink);
        self
    }

    /// Sends an [`EmuRecord`] for everything the devices do.
    pub fn with_recorder(mut self, tx: Sender<EmuRecord>) -> Self {
        self.recorder = Some(tx);
        self
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    /// Monotonic time of simulation time 0.
    pub fn origin_mono_ns(&self) -> u64 {
        self.origin_mono_ns
    }

    pub fn lms(&self) -> Option<&LmsEmulator> {
        self.lms.as_ref().map(|(d, _)| d)
    }

    fn record(&self, r: EmuRecord) {
        if let Some(tx) = &self.recorder {
            let _ = tx.send(r);
        }
    }

    fn mono(&self, sim_ns: u64) -> u64 {
        self.origin_mono_ns + sim_ns
    }

    fn publish_truth(&mut self, sim_ns: u64, pose: Pose2, scan_seq: u64) {
        let stamp_ns = self.mono(sim_ns);
        if let Some(sink) = &mut self.truth {
            self.truth_seq += 1;
            let t = fuzzyloc_shm::Truth {
                stamp_ns,
                seq: self.truth_seq,
                scan_seq,
                x_m: pose.x_m,
                y_m: pose.y_m,
                heading_rad: pose.heading_rad,
            };
            match sink.publish(t) {
                Ok(()) => self.summary.truth_published += 1,
                Err(e) => {
                    self.summary.truth_errors += 1;
                    tracing::warn!(error = %e, "truth not published");
                }
            }
        }
    }

    fn apply(&mut self, e: &Event, now: u64) -> Result<(), EmuError> {
        tracing::info!(at_s = e.at_s, kind = ?e.kind, device = ?e.device, "event");
        let dur = e.duration_ns();
        let mono = self.mono(now);
        match e.kind {
            EventKind::Unplug => {
                if let Some(port) = self.port_mut(e.device) {
                    port.unplug(now, dur);
                    let device = port.device;
                    self.record(EmuRecord::Unplugged {
                        mono_ns: mono,
                        device,
                    });
                }
            }
            EventKind::PowerCycle => {
                if let Some((d, _)) = &mut self.lms {
                    d.power_cycle(now, dur);
                }
            }
            EventKind::Stall => match e.device {
                Some(Device::Lms) => {
                    if let Some((d, _)) = &mut self.lms {
                        d.stall(now, dur)
                    }
                }
                _ => match &mut self.bridge {
                    Some((Bridge::Arduino(a), _)) => a.stall(now, dur),
                    Some((Bridge::Rflex(r), _)) => r.stall(now, dur),
                    None => {}
                },
            },
            EventKind::Garbage => {
                let n = e.bytes.unwrap_or(0);
                match e.device {
                    Some(Device::Lms) => {
                        if let Some((d, _)) = &mut self.lms {
                            d.inject_garbage(now, n)
                        }
                    }
                    _ => match &mut self.bridge {
                        Some((Bridge::Arduino(a), _)) => a.inject_garbage(now, n),
                        Some((Bridge::Rflex(r), _)) => r.inject_garbage(now, n),
                        None => {}
                    },
                }
            }
            EventKind::CrcRate => {
                if let Some((d, _)) = &mut self.lms {
                    d.faults_mut().crc_corruption_rate = e.rate.unwrap_or(0.0);
                }
            }
            EventKind::DropRate => {
                let rate = e.rate.unwrap_or(0.0);
                match e.device {
                    Some(Device::Lms) => {
                        if let Some((d, _)) = &mut self.lms {
                            d.faults_mut().byte_drop_rate = rate
                        }
                    }
                    _ => match &mut self.bridge {
                        Some((Bridge::Arduino(a), _)) => a.faults_mut().byte_drop_rate = rate,
                        Some((Bridge::Rflex(r), _)) => r.faults_mut().byte_drop_rate = rate,
                        None => {}
                    },
                }
            }
            EventKind::EncoderStall => self.sim.stall_encoders(dur),
            EventKind::Kidnap => {
                if let Some(p) = e.target_pose() {
                    self.sim.kidnap(p);
                    self.record(EmuRecord::Kidnapped {
                        mono_ns: mono,
                        pose: p,
                    });
                    self.publish_truth(now, self.sim.true_pose(), 0);
                }
            }
        }
        self.summary.events_applied += 1;
        Ok(())
    }

    fn port_mut(&mut self, device: Option<Device>) -> Option<&mut Port> {
        match device {
            Some(Device::Lms) => self.lms.as_mut().map(|(_, p)| p),
            Some(Device::Encoders) => self.bridge.as_mut().map(|(_, p)| p),
            None => None,
        }
    }

    /// One iteration at simulation time `now` (ns since the origin): advance the world, apply
    /// due events, feed host bytes, send due bytes. Returns when it next has work.
    pub fn step(&mut self, now: u64) -> Result<u64, EmuError> {
        self.sim.advance_to(now);
        while let Some(e) = self.events.get(self.next_event).cloned() {
            if e.at_ns() > now || self.ending {
                break;
            }
            self.next_event += 1;
            self.apply(&e, now)?;
        }
        let mut wake = now + 20_000_000;
        if let Some(e) = self.events.get(self.next_event) {
            wake = wake.min(e.at_ns());
        }
        let mut records = Vec::new();
        let mut truths = Vec::new();
        if let Some((dev, port)) = &mut self.lms {
            if port.maintain(now)? {
                records.push(EmuRecord::Replugged {
                    mono_ns: self.origin_mono_ns + now,
                    device: Device::Lms,
                    path: port.path.clone(),
                });
            }
            let host_baud = port.host_baud();
            let bytes = port.read().to_vec();
            dev.on_host_bytes(now, &bytes, host_baud);
            let mut out = std::mem::take(&mut port.out);
            dev.poll(now, &self.sim, host_baud, &mut out);
            port.out = out;
            port.flush(self.ending);
            for ev in dev.take_events() {
                if !matches!(ev, LmsEvent::Scan(_)) {
                    tracing::debug!(event = ?ev, baud = dev.baud(), host_baud = ?host_baud, "lms");
                }
                let o = self.origin_mono_ns;
                records.push(match ev {
                    LmsEvent::PoweredOn { at_ns } => EmuRecord::PoweredOn { mono_ns: o + at_ns },
                    LmsEvent::Command { at_ns, code } => EmuRecord::LmsCommand {
                        mono_ns: o + at_ns,
                        code,
                    },
                    LmsEvent::BaudSwitch { at_ns, baud } => EmuRecord::BaudSwitch {
                        mono_ns: o + at_ns,
                        baud,
                    },
                    LmsEvent::Scan(s) => {
                        truths.push((s.acq_ns, s.robot_pose, s.seq));
                        EmuRecord::Scan {
                            acq_mono_ns: o + s.acq_ns,
                            scan: s,
                        }
                    }
                });
            }
            wake = wake.min(dev.next_wakeup_ns(now));
            if port.back_at_ns.is_some() {
                wake = wake.min(port.back_at_ns.unwrap_or(wake));
            }
        }
        if let Some((dev, port)) = &mut self.bridge {
            if port.maintain(now)? {
                records.push(EmuRecord::Replugged {
                    mono_ns: self.origin_mono_ns + now,
                    device: Device::Encoders,
                    path: port.path.clone(),
                });
            }
            let host_baud = port.host_baud();
            let bytes = port.read().to_vec();
            let mut out = std::mem::take(&mut port.out);
            match dev {
                Bridge::Arduino(a) => {
                    let before = a.stats().reports_sent;
                    a.on_host_bytes(now, &bytes, host_baud, &mut self.sim);
                    a.poll(now, host_baud, &mut out);
                    if a.stats().reports_sent != before {
                        if let Some(c) = a.last_reported {
                            records.push(EmuRecord::Encoders {
                                mono_ns: self.origin_mono_ns + now,
                                counts: c,
                            });
                        }
                    }
                    wake = wake.min(a.next_wakeup_ns(now));
                }
                Bridge::Rflex(r) => {
                    r.on_host_bytes(now, &bytes, host_baud);
                    let before = r.stats().reports_sent;
                    r.poll(now, &self.sim, host_baud, &mut out);
                    if r.stats().reports_sent != before {
                        if let Some(c) = r.last_reported {
                            records.push(EmuRecord::Encoders {
                                mono_ns: self.origin_mono_ns + now,
                                counts: c,
                            });
                        }
                    }
                    wake = wake.min(r.next_wakeup_ns(now));
                }
            }
            port.out = out;
            port.flush(self.ending);
            if let Some(t) = port.back_at_ns {
                wake = wake.min(t);
            }
        }
        for (acq, pose, seq) in truths {
            self.publish_truth(acq, pose, seq);
        }
        if self.truth_period_ns > 0 && now >= self.next_truth_ns {
            self.publish_truth(now, self.sim.true_pose(), 0);
            self.next_truth_ns = now + self.truth_period_ns;
        }
        for r in records {
            self.record(r);
        }
        Ok(wake.max(now))
    }

    /// Runs until `stop` is set or the scenario's duration has passed, ends the stream
    /// ([`Emulator::end_stream`]), then removes the links.
    pub fn run(&mut self, stop: &AtomicBool) -> Result<EmuSummary, EmuError> {
        let mut last: Option<u64> = None;
        loop {
            let now = self.sim_now_ns();
            if stop.load(Ordering::Relaxed) || (self.duration_ns > 0 && now >= self.duration_ns) {
                break;
            }
            self.iterate(now, &mut last)?;
        }
        self.end_stream(&mut last)?;
        Ok(self.finish())
    }

    /// Simulation time now: monotonic time since the origin.
    fn sim_now_ns(&self) -> u64 {
        fuzzyloc_shm::now_ns().saturating_sub(self.origin_mono_ns)
    }

    /// The end of a run, like a device switched off after its last scan: the LMS starts no
    /// scan any more, the telegram on the wire goes out in full, and the emulator waits until
    /// the host has read every byte. Closing a pty discards what its host has not read yet (the
    /// kernel hangs up the host's side), so without this the last scans, announced by their
    /// truth samples, would vanish without the host ever knowing of them, more of them the
    /// more the host lags behind. Timed events no longer apply. Waits only for a streaming
    /// LMS whose device a host has open, and gives up after [`DRAIN_WATCHDOG`];
    /// [`EmuSummary::lms_drained`] says which.
    fn end_stream(&mut self, last: &mut Option<u64>) -> Result<(), EmuError> {
        self.ending = true;
        let Some((dev, _)) = &mut self.lms else {
            return Ok(());
        };
        // A host that switched the LMS to streaming and still has the device open reads it; one
        // that did not, or has closed it (stopped before the emulator), is not waited for.
        let streaming = dev.mode() == lms::LmsMode::Continuous;
        dev.end_stream();
        if !streaming {
            return Ok(());
        }
        let attached = self
            .lms
            .as_mut()
            .and_then(|(_, port)| port.dev.as_mut())
            .map(|d| {
                d.pty.host_attached().unwrap_or_else(|e| {
                    tracing::warn!(error = %e, "cannot tell whether a host has the LMS open");
                    true
                })
            });
        if attached == Some(false) {
            tracing::info!("no host has the LMS open: nothing to wait for");
            return Ok(());
        }
        let watchdog = std::time::Instant::now() + DRAIN_WATCHDOG;
        loop {
            let now = self.sim_now_ns();
            let delivered = self
                .lms
                .as_ref()
                .is_none_or(|(dev, port)| dev.line_idle(now) && port.delivered());
            if delivered || std::time::Instant::now() >= watchdog {
                if !delivered {
                    tracing::warn!(
                        "the host did not read all the LMS sent within {DRAIN_WATCHDOG:?}"
                    );
                }
                self.summary.lms_drained = Some(delivered);
                return Ok(());
            }
            self.iterate(now, last)?;
        }
    }

    /// One iteration of the loop at simulation time `now` (the previous one at `last`): the
    /// step, its timing statistics, and the sleep until there is work.
    fn iterate(&mut self, now: u64, last: &mut Option<u64>) -> Result<(), EmuError> {
        if let Some(prev) = *last {
            let gap_ms = (now - prev) as f64 * 1e-6;
            self.summary.max_loop_gap_ms = self.summary.max_loop_gap_ms.max(gap_ms);
            if gap_ms > 20.0 {
                self.summary.late_loops += 1;
                tracing::debug!(gap_ms, "emulator loop late");
            }
        }
        *last = Some(now);
        let wake = self.step(now)?;
        let step_ms =
            fuzzyloc_shm::now_ns().saturating_sub(self.origin_mono_ns + now) as f64 * 1e-6;
        self.summary.max_step_ms = self.summary.max_step_ms.max(step_ms);
        // Sleep until the next byte is due or the host writes (at most 5 ms, so host bytes
        // and events are never late by more than that, nor the end of a run's check for what
        // the host has read).
        let timeout_ns = wake.saturating_sub(now).clamp(100_000, 5_000_000);
        let mut fds: Vec<libc::pollfd> = [
            self.lms.as_ref().and_then(|(_, p)| p.fd()),
            self.bridge.as_ref().and_then(|(_, p)| p.fd()),
        ]
        .into_iter()
        .flatten()
        .map(|fd| libc::pollfd {
            fd,
            events: libc::POLLIN,
            revents: 0,
        })
        .collect();
        let ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: timeout_ns as libc::c_long,
        };
        // SAFETY: fds is a valid array of pollfd for its length; ts outlives the call.
        unsafe {
            libc::ppoll(
                fds.as_mut_ptr(),
                fds.len() as libc::nfds_t,
                &ts,
                std::ptr::null(),
            )
        };
        Ok(())
    }

    /// Closes the ptys and removes the links; returns the counters.
    pub fn finish(&mut self) -> EmuSummary {
        let now = fuzzyloc_shm::now_ns().saturating_sub(self.origin_mono_ns);
        let mut s = self.summary.clone();
        s.sim_time_s = now as f64 * 1e-9;
        if let Some((d, p)) = &mut self.lms {
            s.lms = Some(d.stats());
            s.lms_faults = Some(d.fault_stats());
            p.dev = None;
            p.back_at_ns = None;
        }
        if let Some((b, p)) = &mut self.bridge {
            s.bridge = Some(match b {
                Bridge::Arduino(a) => a.stats(),
                Bridge::Rflex(r) => r.stats(),
            });
            p.dev = None;
            p.back_at_ns = None;
        }
        s
    }
}
