//! The emulated encoder bridges, sans-IO like the LMS: a ros_arduino_bridge board (57600 baud,
//! ASCII lines) and an iRobot rFLEX base controller (115200 baud, binary packets). Both read the
//! simulation's encoder counts and use the protocol codecs (`fuzzyloc_codecs::arduino`, `fuzzyloc_codecs::rflex`).

use super::faults::{FaultConfig, FaultInjector, FaultStats};
use super::pacing::BaudLine;
use fuzzyloc_codecs::arduino::{self, LineSplitter, Request};
use fuzzyloc_codecs::rflex::{self, Message, MotReport, PacketDeframer, PacketEvent};
use fuzzyloc_sim::Simulation;

/// ros_arduino_bridge's fixed serial speed.
pub const ARDUINO_BAUD: u32 = 57_600;
/// rFLEX's fixed serial speed.
pub const RFLEX_BAUD: u32 = 115_200;

/// The transmit side shared by both bridges: pacing, faults, stalls, baud-mismatch garbling.
#[derive(Debug)]
struct Tx {
    line: BaudLine,
    faults: FaultInjector,
    stalled_until_ns: u64,
    last_poll_ns: u64,
    chunk: Vec<u8>,
}

impl Tx {
    fn new(baud: u32, faults: FaultConfig, seed: u64) -> Self {
        Self {
            line: BaudLine::new(baud),
            faults: FaultInjector::new(faults, seed),
            stalled_until_ns: 0,
            last_poll_ns: 0,
            chunk: Vec::new(),
        }
    }

    fn stalled(&self, now_ns: u64) -> bool {
        now_ns < self.stalled_until_ns
    }

    /// Host bytes as the device's UART sees them (garbled at the wrong speed); `None` if lost.
    fn receive<'a>(
        &mut self,
        now_ns: u64,
        bytes: &'a [u8],
        host_baud: Option<u32>,
    ) -> Option<std::borrow::Cow<'a, [u8]>> {
        if self.stalled(now_ns) || bytes.is_empty() {
            return None;
        }
        if let Some(h) = host_baud.filter(|&b| b != self.line.baud()) {
            let mut g = bytes.to_vec();
            self.faults.garble(&mut g, h, self.line.baud());
            return Some(g.into());
        }
        Some(bytes.into())
    }

    fn flush(&mut self, now_ns: u64, host_baud: Option<u32>, out: &mut Vec<u8>) {
        let dt_s = now_ns.saturating_sub(self.last_poll_ns) as f64 * 1e-9;
        self.last_poll_ns = now_ns;
        let stalled = self.stalled(now_ns);
        if !stalled && self.line.is_idle(now_ns) {
            if let Some(g) = self.faults.garbage_due(dt_s) {
                self.line.push(now_ns, &g);
            }
        }
        loop {
            self.chunk.clear();
            let baud = self.line.take_due(now_ns, &mut self.chunk);
            if self.chunk.is_empty() {
                break;
            }
            if stalled {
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

/// Counters of an emulated bridge.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct BridgeStats {
    pub requests: u64,
    pub invalid: u64,
    /// `e` replies (Arduino) or `MOT_SYSTEM_REPORT` packets (rFLEX) sent.
    pub reports_sent: u64,
}

/// An emulated ros_arduino_bridge board with `USE_BASE` (encoders and motor commands).
///
/// `e` → `<left> <right>` (cumulative 32-bit counts, wrapping like the AVR's `long`), `r` → `OK`
/// and the counts restart at 0, `b` → `57600`, `m L R` and `u …` → `OK` (the robot follows the
/// scenario's path, so motor commands change nothing), anything else → `Invalid Command`.
#[derive(Debug)]
pub struct ArduinoEmulator {
    tx: Tx,
    lines: LineSplitter,
    reply: Vec<u8>,
    stats: BridgeStats,
    /// Counts `[left, right]` of the last `e` answered (for tests).
    pub last_reported: Option<[i32; 2]>,
}

impl ArduinoEmulator {
    pub fn new(faults: FaultConfig, seed: u64) -> Self {
        Self {
            tx: Tx::new(ARDUINO_BAUD, faults, seed),
            lines: LineSplitter::new(),
            reply: Vec::new(),
            stats: BridgeStats::default(),
            last_reported: None,
        }
    }

    pub fn baud(&self) -> u32 {
        ARDUINO_BAUD
    }

    pub fn stats(&self) -> BridgeStats {
        self.stats
    }

    pub fn fault_stats(&self) -> FaultStats {
        self.tx.faults.stats
    }

    pub fn faults_mut(&mut self) -> &mut FaultConfig {
        &mut self.tx.faults.cfg
    }

    pub fn stall(&mut self, now_ns: u64, dur_ns: u64) {
        self.tx.stalled_until_ns = self.tx.stalled_until_ns.max(now_ns + dur_ns);
        self.tx.line.clear();
    }

    pub fn inject_garbage(&mut self, now_ns: u64, n: usize) {
        let g = self.tx.faults.garbage(n);
        self.tx.line.push(now_ns, &g);
    }

    /// Bytes the host wrote. The simulation must be advanced to `now_ns`.
    pub fn on_host_bytes(
        &mut self,
        now_ns: u64,
        bytes: &[u8],
        host_baud: Option<u32>,
        sim: &mut Simulation,
    ) {
        let Some(bytes) = self.tx.receive(now_ns, bytes, host_baud) else {
            return;
        };
        self.lines.push(&bytes);
        while let Some(line) = self.lines.pop() {
            self.stats.requests += 1;
            let reply = match line
                .map_err(|_| ())
                .and_then(|l| arduino::decode_request(&l).map_err(|_| ()))
            {
                Ok(Request::ReadEncoders) => {
                    let [l, r] = sim.encoders().ticks();
                    let (left, right) = (l as i32, r as i32);
                    self.last_reported = Some([left, right]);
                    self.stats.reports_sent += 1;
                    arduino::Reply::Encoders { left, right }
                }
                Ok(Request::ResetEncoders) => {
                    sim.encoders_mut().reset();
                    arduino::Reply::Ok
                }
                Ok(Request::GetBaud) => arduino::Reply::Value(ARDUINO_BAUD as i64),
                Ok(Request::MotorSpeeds { .. } | Request::UpdatePid { .. }) => arduino::Reply::Ok,
                Ok(Request::Other { .. }) | Err(()) => {
                    self.stats.invalid += 1;
                    arduino::Reply::InvalidCommand
                }
            };
            self.reply.clear();
            arduino::encode_reply(&reply, &mut self.reply);
            self.tx.line.push(now_ns, &self.reply);
        }
    }

    pub fn poll(&mut self, now_ns: u64, host_baud: Option<u32>, out: &mut Vec<u8>) {
        self.tx.flush(now_ns, host_baud, out);
    }

    pub fn next_wakeup_ns(&self, now_ns: u64) -> u64 {
        self.tx
            .line
            .next_event_ns(now_ns)
            .unwrap_or(now_ns + 50_000_000)
            .max(now_ns)
    }
}

/// An emulated rFLEX base controller (ATRV-Jr): after `MOT_SYSTEM_REPORT_REQ` with a period
/// and an axis mask it sends one `MOT_SYSTEM_REPORT` per enabled axis every period: axis 0 the
/// cumulative translation ticks, axis 1 the cumulative rotation ticks, both from the simulated
/// wheels. The period is read as microseconds (the drivers' 100000 → 10 Hz; the unit is
/// undocumented). `SYS_STATUS` is answered (timestamp, 13.2 V, brake state); brake and motion
/// commands are accepted silently.
#[derive(Debug)]
pub struct RflexEmulator {
    tx: Tx,
    deframer: PacketDeframer,
    dist_ticks_per_m: f64,
    angle_ticks_per_rad: f64,
    period_ns: u64,
    axis_mask: u32,
    next_report_ns: u64,
    last_pos: [i32; 2],
    brake: bool,
    packet: Vec<u8>,
    stats: BridgeStats,
    /// `(translation, rotation)` positions of the last report pair sent (for tests).
    pub last_reported: Option<[i32; 2]>,
}

impl RflexEmulator {
    pub fn new(
        dist_ticks_per_m: f64,
        angle_ticks_per_rad: f64,
        faults: FaultConfig,
        seed: u64,
    ) -> Self {
        Self {
            tx: Tx::new(RFLEX_BAUD, faults, seed),
            deframer: PacketDeframer::new(),
            dist_ticks_per_m,
            angle_ticks_per_rad,
            period_ns: 0,
            axis_mask: 0,
            next_report_ns: 0,
            last_pos: [0; 2],
            brake: true,
            packet: Vec::new(),
            stats: BridgeStats::default(),
            last_reported: None,
        }
    }

    pub fn baud(&self) -> u32 {
        RFLEX_BAUD
    }

    pub fn stats(&self) -> BridgeStats {
        self.stats
    }

    pub fn fault_stats(&self) -> FaultStats {
        self.tx.faults.stats
    }

    pub fn faults_mut(&mut self) -> &mut FaultConfig {
        &mut self.tx.faults.cfg
    }

    /// The report period the host asked for (0 = off).
    pub fn report_period_ns(&self) -> u64 {
        self.period_ns
    }

    pub fn stall(&mut self, now_ns: u64, dur_ns: u64) {
        self.tx.stalled_until_ns = self.tx.stalled_until_ns.max(now_ns + dur_ns);
        self.tx.line.clear();
    }

    pub fn inject_garbage(&mut self, now_ns: u64, n: usize) {
        let g = self.tx.faults.garbage(n);
        self.tx.line.push(now_ns, &g);
    }

    fn send(&mut self, now_ns: u64, m: &Message) {
        self.packet.clear();
        rflex::encode_base(m, 0, &mut self.packet);
        self.tx.line.push(now_ns, &self.packet);
    }

    pub fn on_host_bytes(&mut self, now_ns: u64, bytes: &[u8], host_baud: Option<u32>) {
        let Some(bytes) = self.tx.receive(now_ns, bytes, host_baud) else {
            return;
        };
        self.deframer.push(&bytes);
        while let Some(ev) = self.deframer.pop() {
            let PacketEvent::Packet(p) = ev else { continue };
            self.stats.requests += 1;
            match Message::from_packet(&p) {
                Ok(Message::MotSystemReportReq { period, axis_mask }) => {
                    self.period_ns = period as u64 * 1000;
                    self.axis_mask = axis_mask;
                    self.next_report_ns = now_ns + self.period_ns;
                }
                Ok(Message::SysStatusRequest) => {
                    let m = Message::SysStatus {
                        timestamp: (now_ns / 1000) as u32,
                        volts: 1200,
                        brake: self.brake as u8,
                    };
                    self.send(now_ns, &m);
                }
                Ok(Message::MotBrakeSet) => self.brake = true,
                Ok(Message::MotBrakeRelease) => self.brake = false,
                Ok(_) => {}
                Err(_) => self.stats.invalid += 1,
            }
        }
    }

    /// Sends the reports due by `now_ns` (the simulation must be advanced to `now_ns`).
    pub fn poll(
        &mut self,
        now_ns: u64,
        sim: &Simulation,
        host_baud: Option<u32>,
        out: &mut Vec<u8>,
    ) {
        if self.period_ns > 0 && now_ns >= self.next_report_ns {
            if !self.tx.stalled(now_ns) {
                let (t, r) = sim
                    .encoders()
                    .rflex_counts(self.dist_ticks_per_m, self.angle_ticks_per_rad);
                let pos = [t as i32, r as i32];
                let period_s = self.period_ns as f64 * 1e-9;
                for axis in 0..2u8 {
                    if self.axis_mask & (1 << axis) == 0 {
                        continue;
                    }
                    let i = axis as usize;
                    let velocity = (pos[i].wrapping_sub(self.last_pos[i]) as f64 / period_s) as i32;
                    let report = MotReport {
                        rv: 0,
                        timestamp: (now_ns / 1000) as u32,
                        axis,
                        position: pos[i],
                        velocity,
                        acceleration: 0,
                        torque: 0,
                    };
                    self.send(now_ns, &Message::MotSystemReport(report));
                    self.stats.reports_sent += 1;
                }
                self.last_pos = pos;
                self.last_reported = Some(pos);
            }
            // Keep the schedule even if the host was away; never send a backlog.
            while self.next_report_ns <= now_ns {
                self.next_report_ns += self.period_ns;
            }
        }
        self.tx.flush(now_ns, host_baud, out);
    }

    pub fn next_wakeup_ns(&self, now_ns: u64) -> u64 {
        let mut t = self
            .tx
            .line
            .next_event_ns(now_ns)
            .unwrap_or(now_ns + 50_000_000);
        if self.period_ns > 0 {
            t = t.min(self.next_report_ns);
        }
        t.max(now_ns)
    }
}
