//! iRobot/RWI rFLEX (ATRV-Jr, the paper's robot): packets both ways, a streaming deframer with
//! escape handling, and a sans-IO odometry source.
//!
//! Packet: `1B 02 | port | id | opcode | len | data[len] | xor | 1B 03`, `xor` = XOR of port
//! through the end of data; multi-byte values big-endian. Escapes inside a packet (the ROS reader's
//! rules): `1B 00` → a literal `0x1B`, `1B 01` → dropped, `1B 03` → end, `1B 02` → a new packet
//! starts (the old one was truncated). Host commands avoid `0x1B` in their data instead of
//! escaping it (both public drivers do so; the base may not unstuff).

use std::collections::VecDeque;

use thiserror::Error;

use crate::odometry::{Motion, OdometryCounters, OdometryEvent, OdometrySample, OdometrySource};

pub const ESC: u8 = 0x1B;
pub const SOH: u8 = 0x01;
pub const STX: u8 = 0x02;
pub const ETX: u8 = 0x03;

pub const PORT_SYSTEM: u8 = 1;
pub const PORT_MOTION: u8 = 2;

pub const OP_SYS_STATUS: u8 = 1;
pub const OP_MOT_AXIS_SET_DIR: u8 = 7;
pub const OP_MOT_SET_DEFAULTS: u8 = 10;
pub const OP_MOT_BRAKE_SET: u8 = 11;
pub const OP_MOT_BRAKE_RELEASE: u8 = 12;
pub const OP_MOT_SYSTEM_REPORT: u8 = 33;
pub const OP_MOT_SYSTEM_REPORT_REQ: u8 = 34;

/// ATRV-Jr conversion constants (rhogroup/rflex `atrvjr_config.h`).
pub const ATRVJR_TICKS_PER_M: f64 = 90_810.0;
pub const ATRVJR_TICKS_PER_RAD: f64 = 37_000.0;

/// A raw rFLEX packet (unescaped).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Packet {
    pub port: u8,
    pub id: u8,
    pub opcode: u8,
    pub data: Vec<u8>,
}

/// XOR checksum over port, id, opcode, len and data.
pub fn checksum(port: u8, id: u8, opcode: u8, data: &[u8]) -> u8 {
    data.iter()
        .fold(port ^ id ^ opcode ^ data.len() as u8, |a, &b| a ^ b)
}

/// How `0x1B` inside a packet is written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Escaping {
    /// `0x1B` → `1B 00` (what the base does; the emulator uses it).
    Stuff,
    /// Write verbatim (host side: callers keep `0x1B` out of the data).
    Verbatim,
}

/// Appends the framed packet to `out`. Data longer than 255 bytes is a caller bug (panics in
/// debug builds; truncated `len` otherwise would corrupt the packet, so it asserts).
pub fn encode_packet(p: &Packet, esc: Escaping, out: &mut Vec<u8>) {
    assert!(p.data.len() <= 255, "rFLEX data is limited to 255 bytes");
    out.extend_from_slice(&[ESC, STX]);
    let xor = checksum(p.port, p.id, p.opcode, &p.data);
    let body = [p.port, p.id, p.opcode, p.data.len() as u8];
    for &b in body
        .iter()
        .chain(p.data.iter())
        .chain(std::iter::once(&xor))
    {
        out.push(b);
        if b == ESC && esc == Escaping::Stuff {
            out.push(0x00);
        }
    }
    out.extend_from_slice(&[ESC, ETX]);
}

/// Per-axis report in `MOT_SYSTEM_REPORT` (port 2, opcode 33, 25 data bytes).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct MotReport {
    pub rv: u32,
    pub timestamp: u32,
    /// 0 = translation, 1 = rotation.
    pub axis: u8,
    /// Cumulative distance (axis 0) or bearing (axis 1), ticks.
    pub position: i32,
    pub velocity: i32,
    pub acceleration: i32,
    pub torque: i32,
}

/// Typed rFLEX messages (the odometry subset), both directions.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Message {
    /// Host: enable (`period > 0`, `axis_mask` 3 = axes 0 and 1) or disable (0, 0) reports.
    MotSystemReportReq {
        period: u32,
        axis_mask: u32,
    },
    /// Base: one axis report.
    MotSystemReport(MotReport),
    /// Host: velocity command for one axis (`direction` 1 = positive).
    MotAxisSetDir {
        axis: u8,
        velocity: u32,
        acceleration: u32,
        torque: u32,
        direction: u8,
    },
    MotSetDefaults,
    MotBrakeSet,
    MotBrakeRelease,
    /// Host request (no data).
    SysStatusRequest,
    /// Base: system status.
    SysStatus {
        timestamp: u32,
        volts: u32,
        brake: u8,
    },
    Other(Packet),
}

fn be32(d: &[u8], i: usize) -> u32 {
    u32::from_be_bytes([d[i], d[i + 1], d[i + 2], d[i + 3]])
}

impl Message {
    /// The packet for this message with packet id `id`.
    pub fn to_packet(&self, id: u8) -> Packet {
        let mut data = Vec::new();
        let (port, opcode) = match self {
            Message::MotSystemReportReq { period, axis_mask } => {
                data.extend_from_slice(&period.to_be_bytes());
                data.extend_from_slice(&axis_mask.to_be_bytes());
                (PORT_MOTION, OP_MOT_SYSTEM_REPORT_REQ)
            }
            Message::MotSystemReport(r) => {
                data.extend_from_slice(&r.rv.to_be_bytes());
                data.extend_from_slice(&r.timestamp.to_be_bytes());
                data.push(r.axis);
                for v in [r.position, r.velocity, r.acceleration, r.torque] {
                    data.extend_from_slice(&v.to_be_bytes());
                }
                (PORT_MOTION, OP_MOT_SYSTEM_REPORT)
            }
            Message::MotAxisSetDir {
                axis,
                velocity,
                acceleration,
                torque,
                direction,
            } => {
                data.push(*axis);
                for v in [velocity, acceleration, torque] {
                    data.extend_from_slice(&v.to_be_bytes());
                }
                data.push(*direction);
                (PORT_MOTION, OP_MOT_AXIS_SET_DIR)
            }
            Message::MotSetDefaults => (PORT_MOTION, OP_MOT_SET_DEFAULTS),
            Message::MotBrakeSet => (PORT_MOTION, OP_MOT_BRAKE_SET),
            Message::MotBrakeRelease => (PORT_MOTION, OP_MOT_BRAKE_RELEASE),
            Message::SysStatusRequest => (PORT_SYSTEM, OP_SYS_STATUS),
            Message::SysStatus {
                timestamp,
                volts,
                brake,
            } => {
                data.extend_from_slice(&timestamp.to_be_bytes());
                data.extend_from_slice(&volts.to_be_bytes());
                data.push(*brake);
                (PORT_SYSTEM, OP_SYS_STATUS)
            }
            Message::Other(p) => return p.clone(),
        };
        Packet {
            port,
            id,
            opcode,
            data,
        }
    }

    /// Interprets a packet. Known opcodes with a wrong data length are errors.
    pub fn from_packet(p: &Packet) -> Result<Message, PacketError> {
        let d = &p.data;
        let need = |n: usize| {
            if d.len() == n {
                Ok(())
            } else {
                Err(PacketError::DataLength {
                    port: p.port,
                    opcode: p.opcode,
                    expected: n,
                    got: d.len(),
                })
            }
        };
        Ok(match (p.port, p.opcode) {
            (PORT_MOTION, OP_MOT_SYSTEM_REPORT_REQ) => {
                need(8)?;
                Message::MotSystemReportReq {
                    period: be32(d, 0),
                    axis_mask: be32(d, 4),
                }
            }
            (PORT_MOTION, OP_MOT_SYSTEM_REPORT) => {
                need(25)?;
                Message::MotSystemReport(MotReport {
                    rv: be32(d, 0),
                    timestamp: be32(d, 4),
                    axis: d[8],
                    position: be32(d, 9) as i32,
                    velocity: be32(d, 13) as i32,
                    acceleration: be32(d, 17) as i32,
                    torque: be32(d, 21) as i32,
                })
            }
            (PORT_MOTION, OP_MOT_AXIS_SET_DIR) => {
                need(14)?;
                Message::MotAxisSetDir {
                    axis: d[0],
                    velocity: be32(d, 1),
                    acceleration: be32(d, 5),
                    torque: be32(d, 9),
                    direction: d[13],
                }
            }
            (PORT_MOTION, OP_MOT_SET_DEFAULTS) => need(0).map(|_| Message::MotSetDefaults)?,
            (PORT_MOTION, OP_MOT_BRAKE_SET) => need(0).map(|_| Message::MotBrakeSet)?,
            (PORT_MOTION, OP_MOT_BRAKE_RELEASE) => need(0).map(|_| Message::MotBrakeRelease)?,
            (PORT_SYSTEM, OP_SYS_STATUS) if d.is_empty() => Message::SysStatusRequest,
            (PORT_SYSTEM, OP_SYS_STATUS) => {
                need(9)?;
                Message::SysStatus {
                    timestamp: be32(d, 0),
                    volts: be32(d, 4),
                    brake: d[8],
                }
            }
            _ => Message::Other(p.clone()),
        })
    }
}

/// Appends the host command `m` (id `id`) verbatim: the host messages used here contain no `0x1B`
/// unless their values do; [`avoid_esc`] fixes velocity values beforehand.
///
/// If the checksum itself would be `0x1B`, the packet id's low bit is flipped (ids are free for
/// the host; drivers send 0) so that no unescaped `0x1B` precedes the `1B 03` terminator.
pub fn encode_host(m: &Message, id: u8, out: &mut Vec<u8>) {
    let mut p = m.to_packet(id);
    if checksum(p.port, p.id, p.opcode, &p.data) == ESC {
        p.id ^= 0x01;
    }
    encode_packet(&p, Escaping::Verbatim, out)
}

/// Appends a base-side message (escaped), as the controller sends it.
pub fn encode_base(m: &Message, id: u8, out: &mut Vec<u8>) {
    encode_packet(&m.to_packet(id), Escaping::Stuff, out)
}

/// The nearest value to `v` whose big-endian bytes contain no `0x1B` (the drivers' workaround for
/// the base not unstuffing host data).
pub fn avoid_esc(mut v: u32) -> u32 {
    while v.to_be_bytes().contains(&ESC) {
        v = v.wrapping_add(1);
    }
    v
}

/// Why a packet candidate was rejected.
#[derive(Debug, Clone, PartialEq, Eq, Error, serde::Serialize)]
pub enum PacketError {
    #[error("packet body of {got} bytes is shorter than the 5-byte header + checksum")]
    TooShort { got: usize },
    #[error("len field {len} implies {expected} body bytes, got {got}")]
    LengthMismatch {
        len: usize,
        expected: usize,
        got: usize,
    },
    #[error("checksum mismatch: computed {computed:#04x}, packet carries {received:#04x}")]
    Checksum { computed: u8, received: u8 },
    #[error("port {port} opcode {opcode}: expected {expected} data bytes, got {got}")]
    DataLength {
        port: u8,
        opcode: u8,
        expected: usize,
        got: usize,
    },
    #[error("packet restarted (1B 02) after {got} body bytes: truncated")]
    Truncated { got: usize },
    #[error("invalid escape 1B {next:#04x} inside a packet")]
    BadEscape { next: u8 },
    #[error("packet body exceeds {max} bytes without 1B 03")]
    Overlong { max: usize },
}

/// One output of [`PacketDeframer::pop`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PacketEvent {
    Packet(Packet),
    /// Bytes outside any packet.
    Skipped {
        bytes: usize,
    },
    Rejected(PacketError),
}

/// Streaming rFLEX deframer.
#[derive(Debug, Clone, Default)]
pub struct PacketDeframer {
    in_packet: bool,
    esc: bool,
    body: Vec<u8>,
    skipped: usize,
    out: VecDeque<PacketEvent>,
}

const MAX_BODY: usize = 255 + 5;

impl PacketDeframer {
    pub fn new() -> Self {
        Self::default()
    }

    fn flush_skip(&mut self) {
        if self.skipped > 0 {
            self.out.push_back(PacketEvent::Skipped {
                bytes: std::mem::take(&mut self.skipped),
            });
        }
    }

    fn finish(&mut self) {
        let b = std::mem::take(&mut self.body);
        self.in_packet = false;
        self.out.push_back(match validate_body(&b) {
            Ok(p) => PacketEvent::Packet(p),
            Err(e) => PacketEvent::Rejected(e),
        });
    }

    pub fn push(&mut self, bytes: &[u8]) {
        for &b in bytes {
            if self.esc {
                self.esc = false;
                if b == ESC && !self.in_packet {
                    // `1B 1B 02`: the first ESC was garbage, the second may start a packet.
                    self.skipped += 1;
                    self.esc = true;
                    continue;
                }
                match (self.in_packet, b) {
                    (_, STX) => {
                        self.flush_skip();
                        if self.in_packet {
                            let got = self.body.len();
                            self.out
                                .push_back(PacketEvent::Rejected(PacketError::Truncated { got }));
                        }
                        self.in_packet = true;
                        self.body.clear();
                    }
                    (true, ETX) => self.finish(),
                    (true, 0x00) => self.body.push(ESC),
                    (true, SOH) => {}
                    (true, next) => {
                        self.in_packet = false;
                        self.body.clear();
                        self.out
                            .push_back(PacketEvent::Rejected(PacketError::BadEscape { next }));
                        // The second ESC of `1B 1B` may begin `1B 02`.
                        self.esc = next == ESC;
                    }
                    (false, _) => self.skipped += 2,
                }
                continue;
            }
            if b == ESC {
                self.esc = true;
                continue;
            }
            if self.in_packet {
                self.body.push(b);
                if self.body.len() > MAX_BODY {
                    self.in_packet = false;
                    self.body.clear();
                    self.out
                        .push_back(PacketEvent::Rejected(PacketError::Overlong {
                            max: MAX_BODY,
                        }));
                }
            } else {
                self.skipped += 1;
            }
        }
    }

    pub fn pop(&mut self) -> Option<PacketEvent> {
        if self.out.is_empty() && !self.in_packet && !self.esc {
            self.flush_skip();
        }
        self.out.pop_front()
    }
}

/// Validates an unescaped body `port id opcode len data xor`.
pub fn validate_body(b: &[u8]) -> Result<Packet, PacketError> {
    if b.len() < 5 {
        return Err(PacketError::TooShort { got: b.len() });
    }
    let len = b[3] as usize;
    if b.len() != len + 5 {
        return Err(PacketError::LengthMismatch {
            len,
            expected: len + 5,
            got: b.len(),
        });
    }
    let data = &b[4..4 + len];
    let computed = checksum(b[0], b[1], b[2], data);
    let received = b[4 + len];
    if computed != received {
        return Err(PacketError::Checksum { computed, received });
    }
    Ok(Packet {
        port: b[0],
        id: b[1],
        opcode: b[2],
        data: data.to_vec(),
    })
}

/// Decodes a complete framed packet from a byte slice (convenience for tests and the emulator).
pub fn decode_packet(frame: &[u8]) -> Result<Packet, PacketError> {
    let mut d = PacketDeframer::new();
    d.push(frame);
    let mut last_err = PacketError::TooShort { got: 0 };
    while let Some(e) = d.pop() {
        match e {
            PacketEvent::Packet(p) => return Ok(p),
            PacketEvent::Rejected(err) => last_err = err,
            PacketEvent::Skipped { .. } => {}
        }
    }
    Err(last_err)
}

/// rFLEX odometry source configuration (ATRV-Jr defaults).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RflexConfig {
    pub ticks_per_m: f64,
    pub ticks_per_rad: f64,
    /// `MOT_SYSTEM_REPORT_REQ` period; drivers send 100000 (units undocumented).
    pub report_period: u32,
    /// Re-send the report request if no report arrived for this long.
    pub silence_timeout_ms: u64,
    /// Release the brake at start (only for a robot that will be driven).
    pub release_brake: bool,
    pub max_speed_m_s: f64,
    pub max_rate_rad_s: f64,
}

impl Default for RflexConfig {
    fn default() -> Self {
        Self {
            ticks_per_m: ATRVJR_TICKS_PER_M,
            ticks_per_rad: ATRVJR_TICKS_PER_RAD,
            report_period: 100_000,
            silence_timeout_ms: 1000,
            release_brake: false,
            max_speed_m_s: 5.0,
            max_rate_rad_s: 10.0,
        }
    }
}

/// Sans-IO rFLEX odometry source: enables reports, integrates axis 0 (distance) and axis 1
/// (bearing) deltas, emits one translation/rotation sample when both axes have reported.
#[derive(Debug)]
pub struct RflexSource {
    cfg: RflexConfig,
    deframer: PacketDeframer,
    started: bool,
    last_rx_ns: u64,
    last_pos: [Option<i32>; 2],
    fresh: [Option<(i32, u64)>; 2],
    last_sample_ns: u64,
    connected: bool,
    writes: VecDeque<Vec<u8>>,
    samples: VecDeque<OdometrySample>,
    events: VecDeque<OdometryEvent>,
    counters: OdometryCounters,
}

impl RflexSource {
    pub fn new(cfg: RflexConfig) -> Self {
        Self {
            cfg,
            deframer: PacketDeframer::new(),
            started: false,
            last_rx_ns: 0,
            last_pos: [None; 2],
            fresh: [None; 2],
            last_sample_ns: 0,
            connected: false,
            writes: VecDeque::new(),
            samples: VecDeque::new(),
            events: VecDeque::new(),
            counters: OdometryCounters::default(),
        }
    }

    fn request_reports(&mut self) {
        let mut b = Vec::new();
        encode_host(
            &Message::MotSystemReportReq {
                period: self.cfg.report_period,
                axis_mask: 3,
            },
            0,
            &mut b,
        );
        self.writes.push_back(b);
        self.counters.requests += 1;
    }

    fn on_report(&mut self, now_ns: u64, r: MotReport) {
        let axis = r.axis as usize;
        if axis > 1 {
            return;
        }
        if !self.connected {
            self.connected = true;
            self.events.push_back(OdometryEvent::Connected {
                detail: format!("rFLEX report {r:?}"),
            });
        }
        self.fresh[axis] = Some((r.position, now_ns));
        let (Some((p0, t0)), Some((p1, t1))) = (self.fresh[0], self.fresh[1]) else {
            return;
        };
        self.fresh = [None; 2];
        let stamp_ns = t0.max(t1);
        if let (Some(l0), Some(l1)) = (self.last_pos[0], self.last_pos[1]) {
            let ds = p0.wrapping_sub(l0) as f64 / self.cfg.ticks_per_m;
            let dth = p1.wrapping_sub(l1) as f64 / self.cfg.ticks_per_rad;
            let dt_s = (stamp_ns.saturating_sub(self.last_sample_ns) as f64 * 1e-9).max(1e-3);
            if ds.abs() > self.cfg.max_speed_m_s * dt_s
                || dth.abs() > self.cfg.max_rate_rad_s * dt_s
            {
                self.counters.jumps += 1;
                self.events.push_back(OdometryEvent::ImplausibleJump {
                    detail: format!(
                        "rFLEX position jumped by {ds:.3} m / {dth:.3} rad in {dt_s:.3} s \
                         (distance {l0}→{p0}, bearing {l1}→{p1} ticks)"
                    ),
                });
            } else {
                self.counters.samples += 1;
                self.samples.push_back(OdometrySample {
                    stamp_ns,
                    motion: Motion::TranslationRotation {
                        translation_m: ds,
                        rotation_rad: dth,
                    },
                });
            }
        }
        self.last_pos = [Some(p0), Some(p1)];
        self.last_sample_ns = stamp_ns;
    }
}

impl OdometrySource for RflexSource {
    fn name(&self) -> &'static str {
        "rflex"
    }

    fn start(&mut self, now_ns: u64) {
        self.deframer = PacketDeframer::new();
        self.started = true;
        self.last_rx_ns = now_ns;
        self.last_pos = [None; 2];
        self.fresh = [None; 2];
        self.connected = false;
        if self.cfg.release_brake {
            let mut b = Vec::new();
            encode_host(&Message::MotSetDefaults, 0, &mut b);
            encode_host(&Message::MotBrakeRelease, 0, &mut b);
            self.writes.push_back(b);
        }
        self.request_reports();
    }

    fn handle_bytes(&mut self, now_ns: u64, bytes: &[u8]) {
        self.deframer.push(bytes);
        while let Some(ev) = self.deframer.pop() {
            match ev {
                PacketEvent::Packet(p) => match Message::from_packet(&p) {
                    Ok(Message::MotSystemReport(r)) => {
                        self.last_rx_ns = now_ns;
                        self.on_report(now_ns, r);
                    }
                    Ok(_) => self.last_rx_ns = now_ns,
                    Err(e) => {
                        self.counters.bad_replies += 1;
                        self.events.push_back(OdometryEvent::BadReply {
                            detail: e.to_string(),
                        });
                    }
                },
                PacketEvent::Rejected(e) => {
                    self.counters.bad_replies += 1;
                    self.events.push_back(OdometryEvent::BadReply {
                        detail: e.to_string(),
                    });
                }
                PacketEvent::Skipped { .. } => {}
            }
        }
    }

    fn tick(&mut self, now_ns: u64) {
        if !self.started {
            return;
        }
        let waited = now_ns.saturating_sub(self.last_rx_ns);
        if waited >= self.cfg.silence_timeout_ms * 1_000_000 {
            self.counters.timeouts += 1;
            self.events.push_back(OdometryEvent::Timeout {
                waited_ms: waited / 1_000_000,
            });
            self.connected = false;
            self.last_rx_ns = now_ns;
            self.request_reports();
        }
    }

    fn next_deadline_ns(&self) -> Option<u64> {
        self.started
            .then(|| self.last_rx_ns + self.cfg.silence_timeout_ms * 1_000_000)
    }

    fn poll_write(&mut self) -> Option<Vec<u8>> {
        self.writes.pop_front()
    }
    fn poll_sample(&mut self) -> Option<OdometrySample> {
        self.samples.pop_front()
    }
    fn poll_event(&mut self) -> Option<OdometryEvent> {
        self.events.pop_front()
    }
    fn counters(&self) -> OdometryCounters {
        self.counters
    }

    fn shutdown_bytes(&mut self) -> Vec<u8> {
        let mut b = Vec::new();
        encode_host(
            &Message::MotSystemReportReq {
                period: 0,
                axis_mask: 0,
            },
            0,
            &mut b,
        );
        b
    }
}
