//! The emulated SICK LMS 2xx, sans-IO: host bytes and time in, paced wire bytes out. Telegrams
//! are built and parsed with the protocol codec (`fuzzyloc_codecs::sick::protocol`); this module holds only
//! the device's behaviour.
//!
//! Behaviour:
//! * Power-up: silent for `power_up_delay`, then the 0x90 power-on telegram at 9600 baud, in
//!   request mode (0x25) with the configured variant and units.
//! * Every command with a good CRC is answered with `0x06` (ACK) and its reply; a telegram with a
//!   bad CRC gets `0x15` (NAK); a command it does not support gets ACK + `0x92`.
//! * `0x20 0x00 <password>`: installation mode if the password is `SICK_LMS`, else `A0 01`.
//! * `0x20 0x4x/0x48`: `A0 00` at the old baud, then the LMS switches (host bytes are read at
//!   whatever speed the LMS is at when they arrive).
//! * `0x20 0x24`: streams `0xB0` scans: whenever the line is idle the newest complete scan goes
//!   out ([`fuzzyloc_sim::ScanScheduler`]), so the rate is the mirror rate limited by the baud.
//! * `0x3B`: supported variants accepted (`BB 01`), others refused (`BB 00` + the active one). A
//!   variant change while streaming stops the stream (the real device's quirk).
//! * `0x77` only in installation mode; units (block E 0/1) and measuring mode (block D) take
//!   effect and persist across power cycles like the EEPROM; otherwise `F7 00`.
//! * `0x10`: `0x91`, then a restart (9600, a new 0x90).
//! * When the host's termios speed differs from the LMS's, bytes both ways are garbled.

use fuzzyloc_core::geometry::Pose2;

use super::faults::{FaultConfig, FaultInjector, FaultStats};
use super::pacing::BaudLine;
use fuzzyloc_codecs::sick::protocol::{
    decode_command, encode_reply, Baud, Command, DeframeEvent, Deframer, DeframerConfig, LmsConfig,
    LmsStatus, MeasuringMode, ModeSwitchResult, OperatingMode, Reply, ScanInfo, ScanTelegram,
    StatusByte, Units, Variant, ACK, DEFAULT_PASSWORD, NAK,
};
use fuzzyloc_sim::{RangeUnit, ScanScheduler, SimScan, Simulation};

/// The real power-on text of an LMS200-30106.
pub const POWER_ON_TEXT: &[u8] = b"LMS200;301063;V02.10 ";

/// Settings of the emulated LMS.
#[derive(Debug, Clone, PartialEq)]
pub struct LmsEmuConfig {
    /// From power-on to the 0x90 telegram.
    pub power_up_delay_ns: u64,
    /// The baud at start. 9600 = a fresh power-up; another rate = an LMS that is already
    /// running at that speed (a host restart), which sends no power-on telegram.
    pub start_baud: u32,
    pub type_string: String,
    pub variant: Variant,
    pub units: Units,
    pub measuring_mode: MeasuringMode,
    /// Length of the configuration block (0x74/0x77), 35 like sicktoolbox/MRPT.
    pub config_len: usize,
    pub faults: FaultConfig,
    pub seed: u64,
}

impl Default for LmsEmuConfig {
    fn default() -> Self {
        Self {
            power_up_delay_ns: 500_000_000,
            start_baud: 9600,
            type_string: "LMS200;30106".into(),
            variant: Variant::A180_R100,
            units: Units::Millimetres,
            measuring_mode: MeasuringMode::DEFAULT,
            config_len: 35,
            faults: FaultConfig::default(),
            seed: 1,
        }
    }
}

/// Operating mode of the emulated device.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum LmsMode {
    Request,
    Continuous,
    Installation,
    Diagnostic,
}

impl LmsMode {
    fn byte(self) -> u8 {
        match self {
            LmsMode::Request => 0x25,
            LmsMode::Continuous => 0x24,
            LmsMode::Installation => 0x00,
            LmsMode::Diagnostic => 0x10,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Power {
    Off { until_ns: u64 },
    Booting { ready_ns: u64 },
    On,
}

/// A scan telegram that went out (for tests and the bench: what the host should receive).
#[derive(Debug, Clone, PartialEq)]
pub struct SentScan {
    pub seq: u64,
    /// Acquisition time, simulation ns.
    pub acq_ns: u64,
    /// When its first byte was queued, simulation ns.
    pub queued_ns: u64,
    pub robot_pose: Pose2,
    pub variant: Variant,
    pub units: Units,
    pub values: Vec<u16>,
    pub crc_corrupted: bool,
}

/// Something the emulated LMS did.
#[derive(Debug, Clone, PartialEq)]
pub enum LmsEvent {
    PoweredOn { at_ns: u64 },
    Command { at_ns: u64, code: u8 },
    BaudSwitch { at_ns: u64, baud: u32 },
    Scan(Box<SentScan>),
}

/// Counters of the emulated LMS.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct LmsStats {
    pub commands: u64,
    pub naks: u64,
    pub scans_sent: u64,
    pub power_ons: u64,
    pub host_bytes_garbled: u64,
}

/// The emulated LMS.
#[derive(Debug)]
pub struct LmsEmulator {
    cfg: LmsEmuConfig,
    line: BaudLine,
    faults: FaultInjector,
    deframer: Deframer,
    frame: Vec<u8>,
    tx: Vec<u8>,
    chunk: Vec<u8>,
    power: Power,
    mode: LmsMode,
    variant: Variant,
    config: LmsConfig,
    sched: ScanScheduler,
    scan: SimScan,
    stalled_until_ns: u64,
    last_poll_ns: u64,
    /// A polled scan (0x30 0x01) to send on the next poll.
    pending_scan: Option<(u64, u64)>,
    /// After 0x10 the device is "off" but its 0x91 reply still goes out.
    reset_pending: bool,
    /// The stream has ended ([`LmsEmulator::end_stream`]): no scan starts any more.
    ended: bool,
    events: Vec<LmsEvent>,
    record_events: bool,
    stats: LmsStats,
}

impl LmsEmulator {
    pub fn new(cfg: LmsEmuConfig, now_ns: u64) -> Self {
        let fresh = cfg.start_baud == 9600;
        let config =
            LmsConfig::factory(cfg.config_len, cfg.units).with_measuring_mode(cfg.measuring_mode);
        let mut e = Self {
            line: BaudLine::new(cfg.start_baud),
            faults: FaultInjector::new(cfg.faults, cfg.seed ^ 0x11u64 << 56),
            deframer: Deframer::new(DeframerConfig::TO_LMS),
            frame: Vec::with_capacity(1024),
            tx: Vec::with_capacity(1024),
            chunk: Vec::with_capacity(4096),
            power: if fresh {
                Power::Booting {
                    ready_ns: now_ns + cfg.power_up_delay_ns,
                }
            } else {
                Power::On
            },
            mode: LmsMode::Request,
            variant: cfg.variant,
            config,
            sched: ScanScheduler::new(now_ns, cfg.variant.scan_period_ns()),
            scan: SimScan::default(),
            stalled_until_ns: 0,
            last_poll_ns: now_ns,
            pending_scan: None,
            reset_pending: false,
            ended: false,
            events: Vec::new(),
            record_events: false,
            stats: LmsStats::default(),
            cfg,
        };
        e.line.set_baud(e.cfg.start_baud, now_ns);
        e
    }

    /// Keep a log of [`LmsEvent`]s (drained with [`LmsEmulator::take_events`]).
    pub fn record_events(&mut self, on: bool) {
        self.record_events = on;
    }

    pub fn take_events(&mut self) -> Vec<LmsEvent> {
        std::mem::take(&mut self.events)
    }

    fn event(&mut self, e: LmsEvent) {
        if self.record_events {
            self.events.push(e);
        }
    }

    /// The LMS's current serial speed.
    pub fn baud(&self) -> u32 {
        self.line.baud()
    }

    pub fn mode(&self) -> LmsMode {
        self.mode
    }

    pub fn variant(&self) -> Variant {
        self.variant
    }

    pub fn units(&self) -> Units {
        self.config.units().unwrap_or(Units::Millimetres)
    }

    pub fn is_on(&self) -> bool {
        self.power == Power::On
    }

    pub fn stats(&self) -> LmsStats {
        self.stats
    }

    pub fn fault_stats(&self) -> FaultStats {
        self.faults.stats
    }

    /// Changes the continuous fault rates (a `crc_rate` / `drop_rate` event).
    pub fn faults_mut(&mut self) -> &mut FaultConfig {
        &mut self.faults.cfg
    }

    /// Switches the LMS off for `off_ns`, then it boots as after power-on: 9600 baud, request
    /// mode, the initial variant, the configuration it had (EEPROM), a new 0x90.
    pub fn power_cycle(&mut self, now_ns: u64, off_ns: u64) {
        self.power = Power::Off {
            until_ns: now_ns + off_ns,
        };
        self.reset_pending = false;
        self.pending_scan = None;
        self.line.clear();
        self.deframer.clear();
        self.mode = LmsMode::Request;
        self.variant = self.cfg.variant;
    }

    /// The LMS neither sends nor answers until `now + dur` (bytes from the host are lost).
    pub fn stall(&mut self, now_ns: u64, dur_ns: u64) {
        self.stalled_until_ns = self.stalled_until_ns.max(now_ns + dur_ns);
        self.line.clear();
    }

    /// Sends `n` random bytes now (a `garbage` event).
    pub fn inject_garbage(&mut self, now_ns: u64, n: usize) {
        let g = self.faults.garbage(n);
        self.line.push(now_ns, &g);
    }

    /// Ends the stream, as a device switched off after its last scan: the telegram on the wire
    /// goes out in full, but no scan (streamed or requested) and no garbage starts any more. A
    /// host that reads until the line is idle has then received every scan that was sent
    /// (the emulator's end of a run, so that no scan is announced and then cut off).
    pub fn end_stream(&mut self) {
        self.ended = true;
        self.pending_scan = None;
    }

    /// Whether nothing is queued on the line and its last byte has left the wire by `now_ns`.
    pub fn line_idle(&self, now_ns: u64) -> bool {
        self.line.is_idle(now_ns)
    }

    fn stalled(&self, now_ns: u64) -> bool {
        now_ns < self.stalled_until_ns
    }

    /// Bytes the host wrote, read at `now_ns`. `host_baud` is the speed the host's termios is
    /// set to (`None` = unknown, assumed to match).
    pub fn on_host_bytes(&mut self, now_ns: u64, bytes: &[u8], host_baud: Option<u32>) {
        if self.power != Power::On || self.stalled(now_ns) || bytes.is_empty() {
            return;
        }
        if let Some(h) = host_baud.filter(|&b| b != self.line.baud()) {
            let mut g = bytes.to_vec();
            self.faults.garble(&mut g, h, self.line.baud());
            self.stats.host_bytes_garbled += bytes.len() as u64;
            self.deframer.push(&g);
        } else {
            self.deframer.push(bytes);
        }
        let mut frame = std::mem::take(&mut self.frame);
        while let Some(ev) = self.deframer.pop(&mut frame) {
            match ev {
                DeframeEvent::Frame { .. } => match decode_command(&frame) {
                    Ok(cmd) => self.handle(now_ns, cmd),
                    Err(_) => {
                        self.line.push(now_ns, &[ACK]);
                        self.send(now_ns, &Reply::NotAcknowledged { data: Vec::new() });
                    }
                },
                DeframeEvent::BadCrc { .. } => {
                    self.stats.naks += 1;
                    self.line.push(now_ns, &[NAK]);
                }
                _ => {}
            }
        }
        self.frame = frame;
    }

    fn send(&mut self, now_ns: u64, reply: &Reply) {
        self.tx.clear();
        encode_reply(reply, StatusByte::OK, &mut self.tx);
        self.line.push(now_ns, &self.tx);
    }

    fn status(&self) -> LmsStatus {
        let baud = Baud::from_bits_per_s(self.line.baud()).unwrap_or(Baud::B9600);
        LmsStatus::synthetic(
            self.mode.byte(),
            self.variant,
            self.units(),
            self.config.measuring_mode(),
            baud,
        )
    }

    fn handle(&mut self, now_ns: u64, cmd: Command) {
        self.stats.commands += 1;
        self.event(LmsEvent::Command {
            at_ns: now_ns,
            code: cmd.code(),
        });
        self.line.push(now_ns, &[ACK]);
        match cmd {
            Command::Reset => {
                self.send(now_ns, &Reply::ResetAck);
                // The 0x91 goes out, then the device restarts (at 9600 after the boot delay).
                self.power = Power::Off { until_ns: now_ns };
                self.mode = LmsMode::Request;
                self.variant = self.cfg.variant;
                self.reset_pending = true;
            }
            Command::SwitchMode(m) => {
                let result = match m {
                    OperatingMode::Installation { password } if password == DEFAULT_PASSWORD => {
                        self.mode = LmsMode::Installation;
                        ModeSwitchResult::Ok
                    }
                    OperatingMode::Installation { .. } => ModeSwitchResult::WrongPassword,
                    OperatingMode::Diagnostic => {
                        self.mode = LmsMode::Diagnostic;
                        ModeSwitchResult::Ok
                    }
                    OperatingMode::Continuous => {
                        self.mode = LmsMode::Continuous;
                        self.sched.skip_to(now_ns);
                        ModeSwitchResult::Ok
                    }
                    OperatingMode::RequestOnly => {
                        self.mode = LmsMode::Request;
                        ModeSwitchResult::Ok
                    }
                    OperatingMode::Baud(b) => {
                        self.send(now_ns, &Reply::ModeSwitch(ModeSwitchResult::Ok));
                        self.line.push_switch(now_ns, b.bits_per_s());
                        self.event(LmsEvent::BaudSwitch {
                            at_ns: now_ns,
                            baud: b.bits_per_s(),
                        });
                        return;
                    }
                    OperatingMode::Other { mode, .. } => {
                        // Mean values, subranges, partial scans: not emulated.
                        self.send(now_ns, &Reply::NotAcknowledged { data: vec![mode] });
                        return;
                    }
                };
                self.send(now_ns, &Reply::ModeSwitch(result));
            }
            Command::RequestScan => {
                let seq = self.sched.completed_count(now_ns).saturating_sub(1);
                let acq = self
                    .sched
                    .next_completion_ns(now_ns)
                    .saturating_sub(self.sched.period_ns());
                self.pending_scan = Some((seq, acq));
            }
            Command::RequestStatus => {
                let s = self.status();
                self.send(now_ns, &Reply::Status(Box::new(s)));
            }
            Command::RequestErrors => self.send(now_ns, &Reply::Errors(Vec::new())),
            Command::RequestType => {
                let text = self.cfg.type_string.clone().into_bytes();
                self.send(now_ns, &Reply::Type { text });
            }
            Command::SetVariant(v) => {
                let accepted = v.is_supported();
                if accepted {
                    self.variant = v;
                    self.sched.restart(now_ns, v.scan_period_ns());
                    if self.mode == LmsMode::Continuous {
                        self.mode = LmsMode::Request;
                    }
                }
                self.send(
                    now_ns,
                    &Reply::Variant {
                        accepted,
                        variant: self.variant,
                    },
                );
            }
            Command::ReadConfig => {
                let c = self.config.clone();
                self.send(now_ns, &Reply::Config(c));
            }
            Command::WriteConfig(c) => {
                let usable = c.units().is_some()
                    && fuzzyloc_sim::RangeCodes::for_mode(c.measuring_mode().0).is_some();
                let accepted = self.mode == LmsMode::Installation && usable;
                if accepted {
                    self.config = c;
                }
                let config = self.config.clone();
                self.send(now_ns, &Reply::ConfigWritten { accepted, config });
            }
            Command::Other { code, .. } => {
                self.send(now_ns, &Reply::NotAcknowledged { data: vec![code] })
            }
        }
    }

    fn send_scan(&mut self, now_ns: u64, seq: u64, acq_ns: u64, sim: &Simulation) {
        let units = self.units();
        let mode = self.config.measuring_mode();
        sim.scan_into(
            seq,
            acq_ns,
            self.variant,
            RangeUnit::from(units),
            mode.0,
            &mut self.scan,
        );
        let info = ScanInfo {
            n_values: self.scan.values.len() as u16,
            partial_index: 0,
            partial: false,
            bit10: false,
            units,
        };
        let realtime_index = (self.config.availability() & 0x02 != 0).then_some(seq as u8);
        let telegram = ScanTelegram {
            info,
            values: std::mem::take(&mut self.scan.values),
            realtime_index,
        };
        let reply = Reply::Scan(telegram);
        self.tx.clear();
        encode_reply(&reply, StatusByte::OK, &mut self.tx);
        let Reply::Scan(telegram) = reply else {
            unreachable!()
        };
        let crc_corrupted = self.faults.maybe_corrupt_crc(&mut self.tx);
        self.line.push(now_ns, &self.tx);
        self.stats.scans_sent += 1;
        if self.record_events {
            let sent = SentScan {
                seq,
                acq_ns,
                queued_ns: now_ns,
                robot_pose: self.scan.robot_pose,
                variant: self.variant,
                units,
                values: telegram.values.clone(),
                crc_corrupted,
            };
            self.events.push(LmsEvent::Scan(Box::new(sent)));
        }
        self.scan.values = telegram.values;
    }

    /// When [`LmsEmulator::poll`] next has work (a byte due, a scan completing, boot done).
    pub fn next_wakeup_ns(&self, now_ns: u64) -> u64 {
        let mut t = now_ns + 50_000_000;
        if let Some(e) = self.line.next_event_ns(now_ns) {
            t = t.min(e);
        }
        match self.power {
            Power::Off { until_ns } => t = t.min(until_ns),
            Power::Booting { ready_ns } => t = t.min(ready_ns),
            Power::On if self.mode == LmsMode::Continuous => {
                t = t.min(self.sched.next_completion_ns(now_ns))
            }
            Power::On => {}
        }
        t.max(now_ns)
    }

    /// Advances the device to `now_ns` (the simulation must be advanced to `now_ns` already) and
    /// appends the bytes that have left the wire by then to `out`, garbled if the host's speed
    /// differs.
    pub fn poll(
        &mut self,
        now_ns: u64,
        sim: &Simulation,
        host_baud: Option<u32>,
        out: &mut Vec<u8>,
    ) {
        let dt_s = now_ns.saturating_sub(self.last_poll_ns) as f64 * 1e-9;
        self.last_poll_ns = now_ns;
        loop {
            match self.power {
                Power::Off { until_ns } if now_ns >= until_ns && self.line.is_idle(now_ns) => {
                    self.line.clear();
                    self.line.set_baud(9600, until_ns);
                    self.deframer.clear();
                    self.reset_pending = false;
                    self.power = Power::Booting {
                        ready_ns: until_ns + self.cfg.power_up_delay_ns,
                    };
                }
                Power::Booting { ready_ns } if now_ns >= ready_ns => {
                    self.power = Power::On;
                    self.mode = LmsMode::Request;
                    self.sched.restart(ready_ns, self.variant.scan_period_ns());
                    self.send(
                        ready_ns,
                        &Reply::PowerOn {
                            text: POWER_ON_TEXT.to_vec(),
                        },
                    );
                    self.stats.power_ons += 1;
                    self.event(LmsEvent::PoweredOn { at_ns: ready_ns });
                }
                _ => break,
            }
        }
        let stalled = self.stalled(now_ns);
        if self.power == Power::On && !stalled && !self.ended {
            if let Some((seq, acq)) = self.pending_scan.take() {
                self.send_scan(now_ns, seq, acq, sim);
            }
            if self.mode == LmsMode::Continuous && self.line.is_idle(now_ns) {
                if let Some((seq, acq)) = self.sched.take_latest(now_ns) {
                    self.send_scan(now_ns, seq, acq, sim);
                }
            }
            if self.line.is_idle(now_ns) {
                if let Some(g) = self.faults.garbage_due(dt_s) {
                    self.line.push(now_ns, &g);
                }
            }
        }
        loop {
            self.chunk.clear();
            let baud = self.line.take_due(now_ns, &mut self.chunk);
            if self.chunk.is_empty() {
                break;
            }
            if stalled || matches!(self.power, Power::Off { .. }) && !self.reset_pending {
                continue;
            }
            if let Some(h) = host_baud.filter(|&h| h != baud) {
                self.faults.garble(&mut self.chunk, baud, h);
            }
            self.faults.drop_bytes(&mut self.chunk);
            out.extend_from_slice(&self.chunk);
        }
    }
}
