//! Sans-IO LMS 2xx session: time and received bytes in, actions out.
//!
//! The caller owns the serial port and the clock. It calls [`Session::start`], then feeds every
//! read with [`Session::handle_bytes`] and calls [`Session::tick`] whenever
//! [`Session::next_deadline_ns`] passes, and executes the [`Action`]s it pops in order
//! (write bytes, change the host UART rate, discard pending input, deliver a scan, log an event).
//!
//! Initialisation:
//! 1. Listen at the first configured rate for up to `power_up_wait_ms` for the `0x90` power-on
//!    telegram (or any valid telegram).
//! 2. Probe: at each configured rate, send `20 25` (request mode) and wait for `A0`; any valid
//!    telegram at that rate proves the rate. Re-initialisations probe the last known rate first.
//! 3. `0x3A` type (optional), `0x31` status (variant, units, measuring mode).
//! 4. `0x74` read config; only if measuring mode or units differ: installation mode → `0x77` →
//!    `F7 01` → `20 25` (the EEPROM is written only when the configuration differs).
//! 5. `0x3B` variant, only if the status shows a different one.
//! 6. Baud switch if needed: `20 4x` → `A0` arrives at the *old* rate → host switches → settle
//!    (250 ms) → verify with `0x31` at the new rate.
//! 7. `20 24` → `A0` → stream `B0` scans. Silence for `silence_timeout_ms` → re-initialise.
//!
//! **Scan timestamp rule.** The LMS transmits a scan right after measuring it, so the scan's
//! time is taken as the moment its first byte left the scanner:
//! `stamp = t_last_byte − frame_bytes · 10 / baud + stamp_offset_ns`, where `t_last_byte` is
//! the arrival of the telegram's last byte, estimated as `t_read − trailing · 10 / baud`
//! (`t_read` is the time passed with the read that completed it; `trailing` the bytes of that
//! read that came after the telegram). `stamp_offset_ns` (default 0) absorbs a known fixed
//! latency (USB-serial adapter buffering, the mirror's position at transmission). Both times are
//! clamped so that a telegram neither ends nor starts before the previous telegram's last byte,
//! and stamps strictly increase: a link that delivers faster than its nominal rate (a pty, a
//! buffered adapter releasing a burst) cannot produce out-of-order stamps.

use std::collections::VecDeque;

use super::protocol::*;

/// Session parameters (defaults follow the public drivers' timeouts).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct SessionConfig {
    /// Rates to probe, in order (the LMS powers up at 9600).
    pub bauds: Vec<Baud>,
    /// Rate to run at.
    pub target_baud: Baud,
    pub variant: Variant,
    pub units: Units,
    pub measuring_mode: MeasuringMode,
    /// Listen this long for the power-on telegram before probing.
    pub power_up_wait_ms: u64,
    /// Ordinary request timeout.
    pub reply_timeout_ms: u64,
    /// Mode-switch timeout (`0x20`, `0x3B`).
    pub mode_timeout_ms: u64,
    /// Configuration write timeout (`0x77`).
    pub config_timeout_ms: u64,
    /// Timeout per rate while probing.
    pub probe_timeout_ms: u64,
    /// Attempts per request (NAK or timeout → resend).
    pub tries: u32,
    /// Pause after the host changed its rate.
    pub baud_settle_ms: u64,
    /// No scan for this long while streaming → re-initialise.
    pub silence_timeout_ms: u64,
    /// Inter-byte timeout: a partial telegram older than this is truncated. The LMS itself never
    /// pauses inside a telegram (sicktoolbox uses 35 ms); 100 ms tolerates a loaded host or a
    /// USB adapter's latency timer, and costs only recovery time on a line that went quiet.
    pub byte_timeout_ms: u64,
    /// Whether the EEPROM may be written when units / measuring mode differ.
    pub allow_config_write: bool,
    /// Ask for the type string (`0x3A`) during initialisation.
    pub query_type: bool,
    pub stamp_offset_ns: i64,
}

impl Default for SessionConfig {
    fn default() -> Self {
        Self {
            bauds: vec![Baud::B9600, Baud::B38400, Baud::B500000, Baud::B19200],
            target_baud: Baud::B38400,
            variant: Variant::A180_R50,
            units: Units::Millimetres,
            measuring_mode: MeasuringMode::DEFAULT,
            power_up_wait_ms: 0,
            reply_timeout_ms: 1000,
            mode_timeout_ms: 3000,
            config_timeout_ms: 15_000,
            probe_timeout_ms: 600,
            tries: 3,
            baud_settle_ms: 250,
            silence_timeout_ms: 1000,
            byte_timeout_ms: 100,
            allow_config_write: true,
            query_type: true,
            stamp_offset_ns: 0,
        }
    }
}

/// One decoded scan, ready to publish. Buffers are recycled through [`Session::recycle`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LmsScan {
    pub stamp_ns: u64,
    pub seq: u64,
    pub start_angle_rad: f64,
    pub increment_rad: f64,
    pub max_range_m: f32,
    /// Metres; NaN for the reserved error codes.
    pub ranges_m: Vec<f32>,
    pub raw: Vec<u16>,
    pub reserved_values: u32,
    pub partial_index: u8,
    pub partial: bool,
    pub status: u8,
    pub realtime_index: Option<u8>,
}

/// What the session wants logged or counted.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum SessionEvent {
    PowerOn {
        text: String,
    },
    NoAnswer {
        baud: u32,
    },
    BaudDetected {
        baud: u32,
    },
    Identified {
        text: String,
    },
    StatusRead {
        angle_deg: u16,
        resolution_cdeg: u16,
        units: Option<Units>,
        mode: u8,
    },
    ConfigUnchanged,
    ConfigWritten {
        accepted: bool,
    },
    ConfigDiffers {
        detail: String,
    },
    VariantSet {
        accepted: bool,
        angle_deg: u16,
        resolution_cdeg: u16,
    },
    BaudSwitched {
        baud: u32,
    },
    Streaming {
        baud: u32,
        angle_deg: u16,
        resolution_cdeg: u16,
    },
    Silence {
        ms: u64,
    },
    Retry {
        step: &'static str,
        attempt: u32,
        reason: String,
    },
    StepFailed {
        step: &'static str,
        reason: String,
    },
    Nak,
    /// A telegram failed to frame or decode (CRC, length, truncation, content).
    BadTelegram {
        detail: String,
    },
    /// The status byte reports an error or fatal condition.
    LmsError {
        status: u8,
    },
    Stopped,
}

/// What the caller must do, in order.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    Write(Vec<u8>),
    /// Set the host UART to this rate (bits per second).
    SetBaud(u32),
    /// Discard bytes pending in the OS input buffer.
    FlushInput,
    Scan(LmsScan),
    Event(SessionEvent),
}

/// Counters for the hw status sample.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct SessionCounters {
    pub telegrams: u64,
    pub scans: u64,
    pub crc_errors: u64,
    pub resyncs: u64,
    pub naks: u64,
    pub reinits: u64,
    pub timeouts: u64,
    pub bad_telegrams: u64,
    /// Scans missing from the stream, whatever the cause: a gap between two scan stamps of
    /// more than 1.5 scan periods is `round(gap / period) − 1` missing scans. Covers telegrams
    /// lost to CRC errors and garbage (which the deframer also counts, as causes: one bad
    /// frame can cost several resyncs, so those counters are not a count of lost scans) and
    /// while the port was closed (an unplugged cable, a reconnect). The period is a running
    /// estimate of the scan interval. No loss is counted while the LMS did not scan: after a
    /// power-on telegram, and across our own re-initialisation (which stops the stream).
    pub scans_missed: u64,
}

/// Coarse state, for status displays.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum SessionState {
    Idle,
    WaitingForPowerOn,
    Probing,
    Configuring,
    Streaming,
}

#[derive(Debug, Clone, PartialEq)]
enum Phase {
    Idle,
    WaitPowerOn { until_ns: u64 },
    Probe { idx: usize, seen_valid: bool },
    Identify,
    Status,
    ReadConfig,
    InstallMode(LmsConfig),
    WriteConfig,
    LeaveInstall,
    SetVariant,
    SwitchBaud,
    Settle { until_ns: u64 },
    VerifyBaud,
    StartContinuous,
    Streaming,
}

impl Phase {
    fn name(&self) -> &'static str {
        match self {
            Phase::Idle => "idle",
            Phase::WaitPowerOn { .. } => "wait_power_on",
            Phase::Probe { .. } => "probe",
            Phase::Identify => "type",
            Phase::Status => "status",
            Phase::ReadConfig => "read_config",
            Phase::InstallMode(_) => "installation_mode",
            Phase::WriteConfig => "write_config",
            Phase::LeaveInstall => "leave_installation_mode",
            Phase::SetVariant => "variant",
            Phase::SwitchBaud => "baud_switch",
            Phase::Settle { .. } => "baud_settle",
            Phase::VerifyBaud => "verify_baud",
            Phase::StartContinuous => "continuous_mode",
            Phase::Streaming => "streaming",
        }
    }
}

#[derive(Debug, Clone)]
struct Pending {
    bytes: Vec<u8>,
    expect: u8,
    deadline_ns: u64,
    timeout_ns: u64,
    tries_left: u32,
    /// No ACK/NAK token seen since the last write.
    awaiting_ack: bool,
}

/// The LMS session state machine.
#[derive(Debug)]
pub struct Session {
    cfg: SessionConfig,
    phase: Phase,
    pending: Option<Pending>,
    deframer: Deframer,
    frame: Vec<u8>,
    values: Vec<u16>,
    actions: VecDeque<Action>,
    pool: Vec<LmsScan>,
    baud: Baud,
    probe_order: Vec<Baud>,
    active_variant: Variant,
    active_units: Units,
    active_mode: MeasuringMode,
    status_variant: Option<Variant>,
    last_rx_ns: u64,
    last_scan_ns: u64,
    prev_last_byte_ns: u64,
    prev_stamp_ns: Option<u64>,
    /// Gap detection ([`SessionCounters::scans_missed`]): the previous scan's stamp and the
    /// running scan-period estimate.
    gap_prev_stamp_ns: Option<u64>,
    gap_period_ns: Option<f64>,
    seq: u64,
    counters: SessionCounters,
    last_error: Option<String>,
}

fn ms(v: u64) -> u64 {
    v * 1_000_000
}

impl Session {
    pub fn new(cfg: SessionConfig) -> Self {
        let baud = cfg.bauds.first().copied().unwrap_or(Baud::B9600);
        Self {
            active_variant: cfg.variant,
            active_units: cfg.units,
            active_mode: cfg.measuring_mode,
            probe_order: Vec::new(),
            cfg,
            phase: Phase::Idle,
            pending: None,
            deframer: Deframer::new(DeframerConfig::FROM_LMS),
            frame: Vec::with_capacity(MAX_LEN + FRAME_OVERHEAD),
            values: Vec::with_capacity(401),
            actions: VecDeque::new(),
            pool: Vec::new(),
            baud,
            status_variant: None,
            last_rx_ns: 0,
            last_scan_ns: 0,
            prev_last_byte_ns: 0,
            prev_stamp_ns: None,
            gap_prev_stamp_ns: None,
            gap_period_ns: None,
            seq: 0,
            counters: SessionCounters::default(),
            last_error: None,
        }
    }

    pub fn config(&self) -> &SessionConfig {
        &self.cfg
    }

    /// The rate the host UART should currently be at.
    pub fn baud(&self) -> Baud {
        self.baud
    }

    pub fn state(&self) -> SessionState {
        match self.phase {
            Phase::Idle => SessionState::Idle,
            Phase::WaitPowerOn { .. } => SessionState::WaitingForPowerOn,
            Phase::Probe { .. } => SessionState::Probing,
            Phase::Streaming => SessionState::Streaming,
            _ => SessionState::Configuring,
        }
    }

    /// The variant, units and measuring mode scans are decoded with.
    pub fn active(&self) -> (Variant, Units, MeasuringMode) {
        (self.active_variant, self.active_units, self.active_mode)
    }

    pub fn counters(&self) -> SessionCounters {
        let d = self.deframer.stats();
        SessionCounters {
            crc_errors: d.crc_errors,
            resyncs: d.resyncs,
            ..self.counters
        }
    }

    pub fn last_error(&self) -> Option<&str> {
        self.last_error.as_deref()
    }

    pub fn poll_action(&mut self) -> Option<Action> {
        self.actions.pop_front()
    }

    /// Returns a delivered scan's buffers so the next scan reuses them (no allocation per scan).
    pub fn recycle(&mut self, scan: LmsScan) {
        if self.pool.len() < 8 {
            self.pool.push(scan);
        }
    }

    fn event(&mut self, e: SessionEvent) {
        if let SessionEvent::StepFailed { reason, step } = &e {
            self.last_error = Some(format!("{step}: {reason}"));
        }
        self.actions.push_back(Action::Event(e));
    }

    fn set_baud(&mut self, b: Baud) {
        self.baud = b;
        self.actions.push_back(Action::SetBaud(b.bits_per_s()));
        self.actions.push_back(Action::FlushInput);
        self.deframer.clear();
    }

    fn request(&mut self, now_ns: u64, cmd: &Command, timeout_ms: u64, tries: u32) {
        let mut bytes = Vec::new();
        encode(cmd, &mut bytes);
        self.actions.push_back(Action::Write(bytes.clone()));
        self.pending = Some(Pending {
            bytes,
            expect: cmd.reply_code(),
            deadline_ns: now_ns + ms(timeout_ms),
            timeout_ns: ms(timeout_ms),
            tries_left: tries.saturating_sub(1),
            awaiting_ack: true,
        });
    }

    /// Begins (or restarts) initialisation at `now_ns`.
    pub fn start(&mut self, now_ns: u64) {
        self.pending = None;
        self.probe_order = self.cfg.bauds.clone();
        if self.probe_order.is_empty() {
            self.probe_order.push(Baud::B9600);
        }
        self.last_rx_ns = now_ns;
        if self.cfg.power_up_wait_ms > 0 {
            let first = self.probe_order[0];
            self.set_baud(first);
            self.phase = Phase::WaitPowerOn {
                until_ns: now_ns + ms(self.cfg.power_up_wait_ms),
            };
        } else {
            self.enter_probe(now_ns, 0);
        }
    }

    /// Leaves continuous mode (send before closing the port).
    pub fn stop(&mut self, _now_ns: u64) {
        let mut b = Vec::new();
        encode(&Command::SwitchMode(OperatingMode::RequestOnly), &mut b);
        self.actions.push_back(Action::Write(b));
        self.pending = None;
        self.phase = Phase::Idle;
        self.event(SessionEvent::Stopped);
    }

    /// Re-initialise after silence or a failed step: probe the current rate first.
    fn reinit(&mut self, now_ns: u64) {
        self.counters.reinits += 1;
        let cur = self.baud;
        let mut order = vec![cur];
        order.extend(self.cfg.bauds.iter().copied().filter(|b| *b != cur));
        self.probe_order = order;
        self.pending = None;
        self.enter_probe(now_ns, 0);
    }

    fn enter_probe(&mut self, now_ns: u64, idx: usize) {
        let idx = idx % self.probe_order.len();
        let b = self.probe_order[idx];
        self.set_baud(b);
        self.phase = Phase::Probe {
            idx,
            seen_valid: false,
        };
        self.request(
            now_ns,
            &Command::SwitchMode(OperatingMode::RequestOnly),
            self.cfg.probe_timeout_ms,
            1,
        );
    }

    fn after_probe(&mut self, now_ns: u64) {
        self.event(SessionEvent::BaudDetected {
            baud: self.baud.bits_per_s(),
        });
        // The probe has just switched continuous output off, and the set-up that follows sends
        // no scans: close the gap count here (scans_missed). If the LMS still answers at the
        // target rate it kept streaming while we could not read it (an unplugged cable): the
        // slots up to now are lost scans. At another rate it was reset (a power cycle whose
        // power-on telegram we could not read at our rate): it did not scan, no loss.
        if self.baud == self.cfg.target_baud {
            self.count_gap(now_ns);
        }
        self.gap_prev_stamp_ns = None;
        self.gap_period_ns = None;
        if self.cfg.query_type {
            self.phase = Phase::Identify;
            self.request(
                now_ns,
                &Command::RequestType,
                self.cfg.reply_timeout_ms,
                self.cfg.tries,
            );
        } else {
            self.enter_status(now_ns);
        }
    }

    fn enter_status(&mut self, now_ns: u64) {
        self.phase = Phase::Status;
        self.request(
            now_ns,
            &Command::RequestStatus,
            self.cfg.reply_timeout_ms,
            self.cfg.tries,
        );
    }

    fn enter_variant(&mut self, now_ns: u64) {
        if self.status_variant == Some(self.cfg.variant) {
            self.active_variant = self.cfg.variant;
            self.enter_baud(now_ns);
            return;
        }
        self.phase = Phase::SetVariant;
        self.request(
            now_ns,
            &Command::SetVariant(self.cfg.variant),
            self.cfg.mode_timeout_ms,
            self.cfg.tries,
        );
    }

    fn enter_baud(&mut self, now_ns: u64) {
        if self.baud == self.cfg.target_baud {
            self.enter_continuous(now_ns);
            return;
        }
        self.phase = Phase::SwitchBaud;
        self.request(
            now_ns,
            &Command::SwitchMode(OperatingMode::Baud(self.cfg.target_baud)),
            self.cfg.mode_timeout_ms,
            self.cfg.tries,
        );
    }

    fn enter_continuous(&mut self, now_ns: u64) {
        self.phase = Phase::StartContinuous;
        self.request(
            now_ns,
            &Command::SwitchMode(OperatingMode::Continuous),
            self.cfg.mode_timeout_ms,
            self.cfg.tries,
        );
    }

    /// A step failed for good: optional steps are skipped, essential ones re-initialise.
    fn step_failed(&mut self, now_ns: u64, reason: String) {
        let step = self.phase.name();
        self.pending = None;
        match self.phase.clone() {
            Phase::Probe { idx, .. } => {
                self.event(SessionEvent::NoAnswer {
                    baud: self.baud.bits_per_s(),
                });
                self.enter_probe(now_ns, idx + 1);
            }
            Phase::Identify => {
                self.event(SessionEvent::StepFailed { step, reason });
                self.enter_status(now_ns);
            }
            Phase::Status => {
                self.event(SessionEvent::StepFailed { step, reason });
                self.status_variant = None;
                self.phase = Phase::ReadConfig;
                self.request(
                    now_ns,
                    &Command::ReadConfig,
                    self.cfg.reply_timeout_ms,
                    self.cfg.tries,
                );
            }
            Phase::ReadConfig | Phase::InstallMode(_) | Phase::WriteConfig => {
                self.event(SessionEvent::StepFailed { step, reason });
                if matches!(self.phase, Phase::ReadConfig) {
                    self.enter_variant(now_ns);
                } else {
                    // Possibly still in installation mode: leave it.
                    self.phase = Phase::LeaveInstall;
                    self.request(
                        now_ns,
                        &Command::SwitchMode(OperatingMode::RequestOnly),
                        self.cfg.mode_timeout_ms,
                        self.cfg.tries,
                    );
                }
            }
            _ => {
                self.event(SessionEvent::StepFailed { step, reason });
                self.reinit(now_ns);
            }
        }
    }

    /// Bytes read at `now_ns`.
    pub fn handle_bytes(&mut self, now_ns: u64, bytes: &[u8]) {
        if bytes.is_empty() {
            return;
        }
        self.last_rx_ns = now_ns;
        self.deframer.push(bytes);
        self.drain_deframer(now_ns);
        self.tick(now_ns);
    }

    fn drain_deframer(&mut self, now_ns: u64) {
        let mut frame = std::mem::take(&mut self.frame);
        while let Some(ev) = self.deframer.pop(&mut frame) {
            match ev {
                DeframeEvent::Frame { len } => {
                    self.counters.telegrams += 1;
                    let trailing = self.deframer.buffered();
                    self.on_frame(now_ns, &frame[..len], trailing);
                }
                // A 0x06/0x15 byte counts only as the first token after one of our writes: the
                // same values occur inside scan data that is rescanned after a resync.
                DeframeEvent::Nak if self.pending.as_ref().is_some_and(|p| p.awaiting_ack) => {
                    self.counters.naks += 1;
                    self.event(SessionEvent::Nak);
                    let p = self.pending.as_mut().expect("checked");
                    if p.tries_left > 0 {
                        p.tries_left -= 1;
                        p.deadline_ns = now_ns + p.timeout_ns;
                        let b = p.bytes.clone();
                        self.actions.push_back(Action::Write(b));
                    } else {
                        p.awaiting_ack = false;
                        self.step_failed(now_ns, "the LMS answered NAK to every try".into());
                    }
                }
                DeframeEvent::Ack => {
                    if let Some(p) = self.pending.as_mut() {
                        p.awaiting_ack = false;
                    }
                }
                DeframeEvent::Nak | DeframeEvent::Skipped { .. } => {}
                DeframeEvent::BadLength { len } => {
                    // Only worth a log line when synchronised (at a wrong rate this is noise).
                    if matches!(self.phase, Phase::Streaming) {
                        self.event(SessionEvent::BadTelegram {
                            detail: format!("header announced LEN {len} (cap {MAX_LEN})"),
                        });
                    }
                }
                DeframeEvent::BadCrc {
                    len,
                    computed,
                    received,
                } => {
                    if matches!(self.phase, Phase::Streaming) {
                        self.event(SessionEvent::BadTelegram {
                            detail: format!(
                                "CRC mismatch in a {len}-byte telegram: computed {computed:#06x}, \
                                 received {received:#06x}"
                            ),
                        });
                    }
                }
                DeframeEvent::Truncated { have, need } => {
                    if matches!(self.phase, Phase::Streaming) {
                        self.event(SessionEvent::BadTelegram {
                            detail: format!("telegram truncated after {have} of {need} bytes"),
                        });
                    }
                }
            }
        }
        self.frame = frame;
    }

    fn on_frame(&mut self, now_ns: u64, frame: &[u8], trailing: usize) {
        // Hot path: scans are decoded into recycled buffers without building a `Reply`.
        if frame[4] == 0xB0 && matches!(self.phase, Phase::Streaming) {
            self.on_scan(frame, trailing);
            return;
        }
        let t = match decode_reply(frame) {
            Ok(t) => t,
            Err(e) => {
                self.counters.bad_telegrams += 1;
                self.event(SessionEvent::BadTelegram {
                    detail: e.to_string(),
                });
                return;
            }
        };
        if t.status.severity() >= 3 {
            self.event(SessionEvent::LmsError { status: t.status.0 });
        }
        if matches!(t.reply, Reply::PowerOn { .. }) {
            // The LMS (re)booted: it did not scan while it was off, so the gap to its next
            // scan is no loss (scans_missed).
            self.gap_prev_stamp_ns = None;
            self.gap_period_ns = None;
        }
        match (&self.phase, &t.reply) {
            (Phase::WaitPowerOn { .. }, Reply::PowerOn { text }) => {
                let text = String::from_utf8_lossy(text).trim().to_string();
                self.event(SessionEvent::PowerOn { text });
                self.enter_probe(now_ns, 0);
                return;
            }
            (Phase::WaitPowerOn { .. }, _) => {
                // Something valid at this rate: the LMS is alive here.
                self.enter_probe(now_ns, 0);
                return;
            }
            (
                Phase::Probe {
                    idx,
                    seen_valid: false,
                },
                r,
            ) if r.code() != 0xA0 => {
                // Valid telegrams (e.g. streamed scans) prove the rate: wait for the A0 longer.
                let idx = *idx;
                self.phase = Phase::Probe {
                    idx,
                    seen_valid: true,
                };
                if let Some(p) = self.pending.as_mut() {
                    p.deadline_ns = now_ns + ms(self.cfg.mode_timeout_ms);
                }
                return;
            }
            (_, Reply::PowerOn { text }) => {
                // An unexpected power-on: the LMS reset (back at 9600, default mode).
                let text = String::from_utf8_lossy(text).trim().to_string();
                self.event(SessionEvent::PowerOn { text });
                if !matches!(self.phase, Phase::Probe { .. }) {
                    self.reinit(now_ns);
                }
                return;
            }
            _ => {}
        }
        let Some(p) = &self.pending else {
            return;
        };
        if t.reply.code() == 0x92 {
            let b = p.bytes.clone();
            self.step_failed(
                now_ns,
                format!("LMS replied 0x92 (incorrect command) to {b:02X?}"),
            );
            return;
        }
        if t.reply.code() != p.expect {
            return; // e.g. scans still arriving while leaving continuous mode
        }
        self.pending = None;
        self.on_reply(now_ns, t.reply);
    }

    fn on_reply(&mut self, now_ns: u64, reply: Reply) {
        match (self.phase.clone(), reply) {
            (Phase::Probe { .. }, Reply::ModeSwitch(ModeSwitchResult::Ok)) => {
                self.after_probe(now_ns)
            }
            (Phase::Probe { .. }, Reply::ModeSwitch(r)) => {
                // It answered, so the rate is right, but the mode was refused.
                self.event(SessionEvent::StepFailed {
                    step: "probe",
                    reason: format!("request mode refused: {r:?}"),
                });
                self.after_probe(now_ns);
            }
            (Phase::Identify, Reply::Type { text }) => {
                let text = String::from_utf8_lossy(&text).trim().to_string();
                self.event(SessionEvent::Identified { text });
                self.enter_status(now_ns);
            }
            (Phase::Status, Reply::Status(st)) => {
                let v = st.variant();
                self.status_variant = Some(v);
                self.event(SessionEvent::StatusRead {
                    angle_deg: v.angle_deg,
                    resolution_cdeg: v.resolution_cdeg,
                    units: st.units(),
                    mode: st.operating_mode(),
                });
                self.phase = Phase::ReadConfig;
                self.request(
                    now_ns,
                    &Command::ReadConfig,
                    self.cfg.reply_timeout_ms,
                    self.cfg.tries,
                );
            }
            (Phase::ReadConfig, Reply::Config(c)) => {
                let want = c
                    .clone()
                    .with_units(self.cfg.units)
                    .with_measuring_mode(self.cfg.measuring_mode);
                if want == c {
                    self.active_units = self.cfg.units;
                    self.active_mode = self.cfg.measuring_mode;
                    self.event(SessionEvent::ConfigUnchanged);
                    self.enter_variant(now_ns);
                } else if !self.cfg.allow_config_write {
                    self.active_units = c.units().unwrap_or(self.cfg.units);
                    self.active_mode = c.measuring_mode();
                    self.event(SessionEvent::ConfigDiffers {
                        detail: format!(
                            "LMS has units byte {} and measuring mode {:#04x}; writing is \
                             disabled, using them as they are",
                            c.units_byte(),
                            c.measuring_mode().0
                        ),
                    });
                    self.enter_variant(now_ns);
                } else {
                    self.phase = Phase::InstallMode(want);
                    self.request(
                        now_ns,
                        &Command::SwitchMode(OperatingMode::Installation {
                            password: DEFAULT_PASSWORD,
                        }),
                        self.cfg.mode_timeout_ms,
                        self.cfg.tries,
                    );
                }
            }
            (Phase::InstallMode(want), Reply::ModeSwitch(ModeSwitchResult::Ok)) => {
                self.phase = Phase::WriteConfig;
                self.request(
                    now_ns,
                    &Command::WriteConfig(want),
                    self.cfg.config_timeout_ms,
                    1, // never repeat an EEPROM write blindly
                );
            }
            (Phase::InstallMode(_), Reply::ModeSwitch(r)) => {
                self.phase = Phase::InstallMode(LmsConfig::factory(7, self.cfg.units));
                self.step_failed(now_ns, format!("installation mode refused: {r:?}"));
            }
            (Phase::WriteConfig, Reply::ConfigWritten { accepted, config }) => {
                self.event(SessionEvent::ConfigWritten { accepted });
                self.active_units = config.units().unwrap_or(self.cfg.units);
                self.active_mode = config.measuring_mode();
                self.phase = Phase::LeaveInstall;
                self.request(
                    now_ns,
                    &Command::SwitchMode(OperatingMode::RequestOnly),
                    self.cfg.mode_timeout_ms,
                    self.cfg.tries,
                );
            }
            (Phase::LeaveInstall, Reply::ModeSwitch(_)) => self.enter_variant(now_ns),
            (Phase::SetVariant, Reply::Variant { accepted, variant }) => {
                self.event(SessionEvent::VariantSet {
                    accepted,
                    angle_deg: variant.angle_deg,
                    resolution_cdeg: variant.resolution_cdeg,
                });
                if variant.is_supported() {
                    self.active_variant = variant;
                }
                self.enter_baud(now_ns);
            }
            (Phase::SwitchBaud, Reply::ModeSwitch(ModeSwitchResult::Ok)) => {
                // The A0 came at the old rate; now the host follows and waits.
                let b = self.cfg.target_baud;
                self.set_baud(b);
                self.phase = Phase::Settle {
                    until_ns: now_ns + ms(self.cfg.baud_settle_ms),
                };
            }
            (Phase::SwitchBaud, Reply::ModeSwitch(r)) => {
                self.event(SessionEvent::StepFailed {
                    step: "baud_switch",
                    reason: format!("refused: {r:?}; staying at {}", self.baud.bits_per_s()),
                });
                self.enter_continuous(now_ns);
            }
            (Phase::VerifyBaud, Reply::Status(_)) => {
                self.event(SessionEvent::BaudSwitched {
                    baud: self.baud.bits_per_s(),
                });
                self.enter_continuous(now_ns);
            }
            (Phase::StartContinuous, Reply::ModeSwitch(ModeSwitchResult::Ok)) => {
                self.phase = Phase::Streaming;
                self.last_scan_ns = now_ns;
                self.event(SessionEvent::Streaming {
                    baud: self.baud.bits_per_s(),
                    angle_deg: self.active_variant.angle_deg,
                    resolution_cdeg: self.active_variant.resolution_cdeg,
                });
            }
            (_, r) => {
                let step = self.phase.name();
                self.step_failed(
                    now_ns,
                    format!("unexpected reply {} in step {step}", r.kind()),
                );
            }
        }
    }

    /// Updates [`SessionCounters::scans_missed`] with a scan stamped `stamp_ns` (or, from
    /// `after_probe`, with the instant the stream was switched off).
    fn count_gap(&mut self, stamp_ns: u64) {
        if let Some(prev) = self.gap_prev_stamp_ns {
            let dt = stamp_ns.saturating_sub(prev) as f64;
            match self.gap_period_ns {
                Some(p) if dt > 1.5 * p => {
                    self.counters.scans_missed += ((dt / p).round() as u64).saturating_sub(1);
                }
                Some(p) => self.gap_period_ns = Some(0.9 * p + 0.1 * dt),
                None if dt > 0.0 => self.gap_period_ns = Some(dt),
                None => {}
            }
        }
        self.gap_prev_stamp_ns = Some(stamp_ns);
    }

    fn on_scan(&mut self, frame: &[u8], trailing: usize) {
        let (data, status) = match reply_parts(frame) {
            Ok((_, data, status, _)) => (data, status),
            Err(e) => {
                self.counters.bad_telegrams += 1;
                self.event(SessionEvent::BadTelegram {
                    detail: e.to_string(),
                });
                return;
            }
        };
        let mut values = std::mem::take(&mut self.values);
        let decoded = decode_scan_values(data, &mut values);
        let (info, rt) = match decoded {
            Ok(x) => x,
            Err(e) => {
                self.values = values;
                self.counters.bad_telegrams += 1;
                self.event(SessionEvent::BadTelegram {
                    detail: e.to_string(),
                });
                return;
            }
        };
        let mut scan = self.pool.pop().unwrap_or_default();
        let reserved =
            values_to_ranges_m(&values, info.units, self.active_mode, &mut scan.ranges_m);
        // The count word, not the configuration, is authoritative for the values' units.
        self.active_units = info.units;
        let byte_ns = self.baud.wire_time_ns(1);
        // A telegram cannot end before the previous one ended, nor start before it ended
        // (matters when a link delivers faster than its nominal rate, e.g. an unpaced pty).
        let last_byte_ns = self
            .last_rx_ns
            .saturating_sub(trailing as u64 * byte_ns)
            .max(self.prev_last_byte_ns);
        let start_ns = last_byte_ns
            .saturating_sub(frame.len() as u64 * byte_ns)
            .max(self.prev_last_byte_ns);
        self.prev_last_byte_ns = last_byte_ns;
        let stamp = (start_ns as i64 + self.cfg.stamp_offset_ns)
            .max(self.prev_stamp_ns.map_or(0, |p| p as i64 + 1));
        let v = self.active_variant;
        // The value count decides the geometry when it disagrees with the variant (partial or
        // subrange scans): spread over the variant's angle.
        let n = values.len().max(1);
        let increment_rad = if n == v.n_values() || n < 2 {
            v.increment_rad()
        } else {
            (v.angle_deg as f64).to_radians() / (n - 1) as f64
        };
        scan.stamp_ns = stamp.max(0) as u64;
        self.prev_stamp_ns = Some(scan.stamp_ns);
        self.count_gap(scan.stamp_ns);
        scan.seq = self.seq;
        scan.start_angle_rad = v.start_angle_rad()
            + if info.partial {
                info.partial_index as f64 * 0.25f64.to_radians()
            } else {
                0.0
            };
        scan.increment_rad = increment_rad;
        scan.max_range_m = max_range_m(info.units, self.active_mode);
        scan.raw.clear();
        scan.raw.extend_from_slice(&values);
        scan.reserved_values = reserved as u32;
        scan.partial_index = info.partial_index;
        scan.partial = info.partial;
        scan.status = status.0;
        scan.realtime_index = rt;
        self.values = values;
        self.seq += 1;
        self.counters.scans += 1;
        self.last_scan_ns = self.last_rx_ns;
        if status.severity() >= 3 {
            self.event(SessionEvent::LmsError { status: status.0 });
        }
        self.actions.push_back(Action::Scan(scan));
    }

    /// Silence limit while streaming: the configured value, but at least three scan
    /// transmission times (a 401-value scan takes 846 ms at 9600 baud).
    fn silence_ns(&self) -> u64 {
        let scan_bytes = 2 * self.active_variant.n_values() + 10;
        ms(self.cfg.silence_timeout_ms).max(3 * self.baud.wire_time_ns(scan_bytes))
    }

    /// When `tick` must run next.
    pub fn next_deadline_ns(&self) -> Option<u64> {
        let mut d: Option<u64> = None;
        let mut consider = |t: u64| d = Some(d.map_or(t, |x: u64| x.min(t)));
        if let Some(p) = &self.pending {
            consider(p.deadline_ns);
        }
        match self.phase {
            Phase::WaitPowerOn { until_ns } | Phase::Settle { until_ns } => consider(until_ns),
            Phase::Streaming => consider(self.last_scan_ns + self.silence_ns()),
            _ => {}
        }
        if self.byte_timeout_applies() {
            consider(self.last_rx_ns + ms(self.cfg.byte_timeout_ms));
        }
        d
    }

    /// The inter-byte timeout releases telegrams stuck behind a false start when the line goes
    /// quiet (request/response phases). While streaming the next scan always follows, so the
    /// CRC check resolves false starts anyway, and a sender that merely stalls mid-telegram
    /// (a loaded emulator, a USB hiccup) keeps its telegram; true silence is the silence timer's.
    fn byte_timeout_applies(&self) -> bool {
        self.deframer.buffered() > 0 && !matches!(self.phase, Phase::Streaming)
    }

    /// Advances timers to `now_ns`.
    pub fn tick(&mut self, now_ns: u64) {
        if self.byte_timeout_applies() && now_ns >= self.last_rx_ns + ms(self.cfg.byte_timeout_ms) {
            self.deframer.flush();
            self.drain_deframer(now_ns);
        }
        match self.phase {
            Phase::WaitPowerOn { until_ns } if now_ns >= until_ns => {
                self.enter_probe(now_ns, 0);
                return;
            }
            Phase::Settle { until_ns } if now_ns >= until_ns => {
                self.phase = Phase::VerifyBaud;
                self.request(
                    now_ns,
                    &Command::RequestStatus,
                    self.cfg.reply_timeout_ms,
                    self.cfg.tries,
                );
                return;
            }
            Phase::Streaming if now_ns >= self.last_scan_ns + self.silence_ns() => {
                let silent = (now_ns - self.last_scan_ns) / 1_000_000;
                self.event(SessionEvent::Silence { ms: silent });
                self.reinit(now_ns);
                return;
            }
            _ => {}
        }
        let Some(p) = self.pending.as_mut() else {
            return;
        };
        if now_ns < p.deadline_ns {
            return;
        }
        self.counters.timeouts += 1;
        if p.tries_left > 0 {
            p.tries_left -= 1;
            p.deadline_ns = now_ns + p.timeout_ns;
            p.awaiting_ack = true;
            let b = p.bytes.clone();
            let attempt = self.cfg.tries - p.tries_left;
            let step = self.phase.name();
            self.actions.push_back(Action::Write(b));
            self.event(SessionEvent::Retry {
                step,
                attempt,
                reason: "no reply".into(),
            });
        } else {
            let waited = p.timeout_ns / 1_000_000;
            self.step_failed(now_ns, format!("no reply within {waited} ms"));
        }
    }
}
