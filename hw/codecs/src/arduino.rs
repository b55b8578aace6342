//! ros_arduino_bridge (ROSArduinoBridge firmware; also `diffdrive_arduino` for ROS 2): the ASCII
//! line protocol, both directions, and a sans-IO odometry source that polls `e`.
//!
//! Requests are `<letter>[ <arg1>[ <arg2>]]\r`; the firmware runs a command on CR only. Every reply
//! is one `Serial.println` line ending in `\r\n`. Replies are parsed strictly: `e` must answer
//! exactly two signed 32-bit decimal integers separated by one space (left first).

use std::collections::VecDeque;

use thiserror::Error;

use crate::odometry::{Motion, OdometryCounters, OdometryEvent, OdometrySample, OdometrySource};

/// The reply the firmware gives to an unknown command, and to `e`/`m`/`r`/`u` when it was built
/// without `USE_BASE` (the shipped default).
pub const INVALID_COMMAND: &str = "Invalid Command";
/// Longest reply line accepted; real replies are < 30 characters.
pub const MAX_LINE: usize = 64;

/// Host → bridge requests.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Request {
    /// `b`: baud check (the Python driver's "connected" probe).
    GetBaud,
    /// `e`: read encoders.
    ReadEncoders,
    /// `r`: reset encoders and PID state.
    ResetEncoders,
    /// `m L R`: target speeds in encoder ticks per PID frame (1/30 s).
    MotorSpeeds { left: i32, right: i32 },
    /// `u Kp:Kd:Ki:Ko`: integer PID gains.
    UpdatePid { kp: i32, kd: i32, ki: i32, ko: i32 },
    /// Anything else: letter and raw argument text.
    Other { letter: char, args: String },
}

/// Appends the request line (CR-terminated) to `out`.
pub fn encode_request(r: &Request, out: &mut Vec<u8>) {
    let s = match r {
        Request::GetBaud => "b".to_string(),
        Request::ReadEncoders => "e".to_string(),
        Request::ResetEncoders => "r".to_string(),
        Request::MotorSpeeds { left, right } => format!("m {left} {right}"),
        Request::UpdatePid { kp, kd, ki, ko } => format!("u {kp}:{kd}:{ki}:{ko}"),
        Request::Other { letter, args } if args.is_empty() => letter.to_string(),
        Request::Other { letter, args } => format!("{letter} {args}"),
    };
    out.extend_from_slice(s.as_bytes());
    out.push(b'\r');
}

/// Why a line could not be parsed.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum LineError {
    #[error("line {line:?} is not ASCII text")]
    NotAscii { line: String },
    #[error("empty line")]
    Empty,
    #[error("line {line:?}: {detail}")]
    Malformed { line: String, detail: String },
    #[error("line longer than {MAX_LINE} bytes (starts {start:?})")]
    TooLong { start: String },
}

fn parse_i32(tok: &str, line: &str, what: &str) -> Result<i32, LineError> {
    // Optional '-', then digits only (no '+', no spaces, no overflow).
    let digits = tok.strip_prefix('-').unwrap_or(tok);
    if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return Err(LineError::Malformed {
            line: line.into(),
            detail: format!("{what} {tok:?} is not a decimal integer"),
        });
    }
    tok.parse::<i32>().map_err(|_| LineError::Malformed {
        line: line.into(),
        detail: format!("{what} {tok} does not fit in 32 bits"),
    })
}

/// Replies come from `Serial.print(long)`: canonical decimal only, so a leading zero or `-0`
/// means line noise (a corrupted digit), not a count.
fn parse_i32_canonical(tok: &str, line: &str, what: &str) -> Result<i32, LineError> {
    let v = parse_i32(tok, line, what)?;
    if v.to_string() != tok {
        return Err(LineError::Malformed {
            line: line.into(),
            detail: format!("{what} {tok:?} is not in canonical form (leading zero or -0)"),
        });
    }
    Ok(v)
}

/// Decodes one request line (without its CR), the way the firmware would (emulator side).
pub fn decode_request(line: &[u8]) -> Result<Request, LineError> {
    let text = std::str::from_utf8(line)
        .ok()
        .filter(|s| s.is_ascii())
        .ok_or_else(|| LineError::NotAscii {
            line: String::from_utf8_lossy(line).into(),
        })?;
    let t = text.trim_start_matches([' ', '\n']);
    let mut chars = t.chars();
    let letter = chars.next().ok_or(LineError::Empty)?;
    let args = chars.as_str().trim();
    let toks: Vec<&str> = args.split(' ').filter(|s| !s.is_empty()).collect();
    let bad = |d: &str| LineError::Malformed {
        line: text.into(),
        detail: d.into(),
    };
    Ok(match letter {
        'b' if toks.is_empty() => Request::GetBaud,
        'e' if toks.is_empty() => Request::ReadEncoders,
        'r' if toks.is_empty() => Request::ResetEncoders,
        'm' => {
            if toks.len() != 2 {
                return Err(bad("m needs two speeds"));
            }
            Request::MotorSpeeds {
                left: parse_i32(toks[0], text, "left speed")?,
                right: parse_i32(toks[1], text, "right speed")?,
            }
        }
        'u' => {
            let g: Vec<&str> = args.split(':').collect();
            if toks.len() != 1 || g.len() != 4 {
                return Err(bad("u needs Kp:Kd:Ki:Ko"));
            }
            Request::UpdatePid {
                kp: parse_i32(g[0], text, "Kp")?,
                kd: parse_i32(g[1], text, "Kd")?,
                ki: parse_i32(g[2], text, "Ki")?,
                ko: parse_i32(g[3], text, "Ko")?,
            }
        }
        l => Request::Other {
            letter: l,
            args: args.to_string(),
        },
    })
}

/// Bridge → host replies.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Reply {
    /// `<left> <right>`: cumulative encoder counts (32-bit `long` on AVR).
    Encoders { left: i32, right: i32 },
    /// `OK`
    Ok,
    /// `Invalid Command`
    InvalidCommand,
    /// A single integer (the `b` baud reply, analog/digital reads).
    Value(i64),
}

/// Appends the reply line (CR LF-terminated, as `Serial.println` sends it).
pub fn encode_reply(r: &Reply, out: &mut Vec<u8>) {
    let s = match r {
        Reply::Encoders { left, right } => format!("{left} {right}"),
        Reply::Ok => "OK".into(),
        Reply::InvalidCommand => INVALID_COMMAND.into(),
        Reply::Value(v) => v.to_string(),
    };
    out.extend_from_slice(s.as_bytes());
    out.extend_from_slice(b"\r\n");
}

/// Decodes a reply line (without CR/LF) given the request it answers.
pub fn decode_reply(req: &Request, line: &[u8]) -> Result<Reply, LineError> {
    let text = std::str::from_utf8(line)
        .ok()
        .filter(|s| s.is_ascii())
        .ok_or_else(|| LineError::NotAscii {
            line: String::from_utf8_lossy(line).into(),
        })?;
    if text.is_empty() {
        return Err(LineError::Empty);
    }
    if text == INVALID_COMMAND {
        return Ok(Reply::InvalidCommand);
    }
    let bad = |d: &str| LineError::Malformed {
        line: text.into(),
        detail: d.into(),
    };
    match req {
        Request::ReadEncoders => {
            let mut it = text.split(' ');
            let (Some(l), Some(r), None) = (it.next(), it.next(), it.next()) else {
                return Err(bad("expected exactly two counts separated by one space"));
            };
            Ok(Reply::Encoders {
                left: parse_i32_canonical(l, text, "left count")?,
                right: parse_i32_canonical(r, text, "right count")?,
            })
        }
        Request::ResetEncoders | Request::MotorSpeeds { .. } | Request::UpdatePid { .. } => {
            if text == "OK" {
                Ok(Reply::Ok)
            } else {
                Err(bad("expected OK"))
            }
        }
        Request::GetBaud | Request::Other { .. } => {
            if text == "OK" {
                return Ok(Reply::Ok);
            }
            let digits = text.strip_prefix('-').unwrap_or(text);
            if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
                return Err(bad("expected an integer"));
            }
            text.parse()
                .map(Reply::Value)
                .map_err(|_| bad("integer out of range"))
        }
    }
}

/// Splits a byte stream into lines. `terminator` ends a line (`\r` for both directions: replies
/// end `\r\n` and the `\n` left behind is dropped at the start of the next line, exactly like the
/// Python driver, which reads to CR and flushes).
#[derive(Debug, Clone)]
pub struct LineSplitter {
    buf: Vec<u8>,
    overflow: bool,
    ready: VecDeque<Result<Vec<u8>, LineError>>,
}

impl Default for LineSplitter {
    fn default() -> Self {
        Self::new()
    }
}

impl LineSplitter {
    pub fn new() -> Self {
        Self {
            buf: Vec::with_capacity(MAX_LINE),
            overflow: false,
            ready: VecDeque::new(),
        }
    }

    pub fn push(&mut self, bytes: &[u8]) {
        for &b in bytes {
            match b {
                b'\r' => {
                    let line = std::mem::take(&mut self.buf);
                    if self.overflow {
                        self.overflow = false;
                    } else {
                        self.ready.push_back(Ok(line));
                    }
                }
                b'\n' if self.buf.is_empty() => {}
                _ if self.overflow => {}
                _ if self.buf.len() >= MAX_LINE => {
                    let start = String::from_utf8_lossy(&self.buf[..16]).into_owned();
                    self.ready.push_back(Err(LineError::TooLong { start }));
                    self.buf.clear();
                    self.overflow = true;
                }
                _ => self.buf.push(b),
            }
        }
    }

    pub fn pop(&mut self) -> Option<Result<Vec<u8>, LineError>> {
        self.ready.pop_front()
    }

    pub fn clear(&mut self) {
        self.buf.clear();
        self.ready.clear();
        self.overflow = false;
    }
}

/// 32-bit wrap-safe encoder delta: the firmware's `long` counters wrap at ±2³¹.
#[inline]
pub fn wrapping_delta(prev: i32, now: i32) -> i64 {
    now.wrapping_sub(prev) as i64
}

/// Configuration of the ros_arduino_bridge odometry source.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ArduinoConfig {
    /// `ticks_per_meter = encoder_resolution · gear_reduction / (wheel_diameter · π)`.
    pub ticks_per_m: f64,
    pub poll_hz: f64,
    pub reply_timeout_ms: u64,
    /// Reset the encoders with `r` at start.
    pub reset_on_start: bool,
    /// Deltas implying a wheel speed above this are dropped as implausible.
    pub max_wheel_speed_m_s: f64,
}

impl Default for ArduinoConfig {
    fn default() -> Self {
        Self {
            ticks_per_m: 4000.0,
            poll_hz: 10.0,
            reply_timeout_ms: 100,
            reset_on_start: false,
            max_wheel_speed_m_s: 5.0,
        }
    }
}

/// Sans-IO ros_arduino_bridge odometry source: polls `e` at `poll_hz`, one request in flight.
#[derive(Debug)]
pub struct ArduinoSource {
    cfg: ArduinoConfig,
    lines: LineSplitter,
    pending: Option<(Request, u64)>,
    next_poll_ns: u64,
    retried: bool,
    last: Option<(i32, i32, u64)>,
    connected: bool,
    writes: VecDeque<Vec<u8>>,
    samples: VecDeque<OdometrySample>,
    events: VecDeque<OdometryEvent>,
    counters: OdometryCounters,
    started: bool,
}

impl ArduinoSource {
    pub fn new(cfg: ArduinoConfig) -> Self {
        Self {
            cfg,
            lines: LineSplitter::new(),
            pending: None,
            next_poll_ns: 0,
            retried: false,
            last: None,
            connected: false,
            writes: VecDeque::new(),
            samples: VecDeque::new(),
            events: VecDeque::new(),
            counters: OdometryCounters::default(),
            started: false,
        }
    }

    fn period_ns(&self) -> u64 {
        (1e9 / self.cfg.poll_hz.max(0.1)) as u64
    }

    fn send(&mut self, now_ns: u64, r: Request) {
        let mut b = Vec::with_capacity(8);
        encode_request(&r, &mut b);
        self.writes.push_back(b);
        self.pending = Some((r, now_ns));
        self.counters.requests += 1;
    }

    fn on_line(&mut self, now_ns: u64, line: Vec<u8>) {
        let Some((req, sent_ns)) = self.pending.take() else {
            self.counters.bad_replies += 1;
            self.events.push_back(OdometryEvent::BadReply {
                detail: format!("unsolicited line {:?}", String::from_utf8_lossy(&line)),
            });
            return;
        };
        match decode_reply(&req, &line) {
            Ok(Reply::InvalidCommand) if req != (Request::GetBaud) => {
                self.counters.bad_replies += 1;
                self.events.push_back(OdometryEvent::Misconfigured {
                    detail: format!(
                        "the bridge answered {INVALID_COMMAND:?} to {:?}: firmware built without \
                         USE_BASE (define USE_BASE in ROSArduinoBridge.ino and reflash)",
                        String::from_utf8_lossy(&{
                            let mut b = Vec::new();
                            encode_request(&req, &mut b);
                            b.pop();
                            b
                        })
                    ),
                });
            }
            Ok(Reply::Encoders { left, right }) => {
                if !self.connected {
                    self.connected = true;
                    self.events.push_back(OdometryEvent::Connected {
                        detail: format!("encoders {left} {right}"),
                    });
                }
                self.retried = false;
                // The reading was taken between request and reply: use the midpoint.
                let stamp_ns = sent_ns + (now_ns.saturating_sub(sent_ns)) / 2;
                if let Some((pl, pr, pt)) = self.last {
                    let dl = wrapping_delta(pl, left) as f64 / self.cfg.ticks_per_m;
                    let dr = wrapping_delta(pr, right) as f64 / self.cfg.ticks_per_m;
                    let dt_s = (stamp_ns.saturating_sub(pt) as f64 * 1e-9).max(1e-3);
                    let limit = self.cfg.max_wheel_speed_m_s * dt_s;
                    if dl.abs() > limit || dr.abs() > limit {
                        self.counters.jumps += 1;
                        self.events.push_back(OdometryEvent::ImplausibleJump {
                            detail: format!(
                                "encoders jumped from ({pl}, {pr}) to ({left}, {right}) in \
                                 {dt_s:.3} s: {dl:.3} m / {dr:.3} m exceeds {:.1} m/s",
                                self.cfg.max_wheel_speed_m_s
                            ),
                        });
                    } else {
                        self.counters.samples += 1;
                        self.samples.push_back(OdometrySample {
                            stamp_ns,
                            motion: Motion::Wheels {
                                left_m: dl,
                                right_m: dr,
                            },
                        });
                    }
                }
                self.last = Some((left, right, stamp_ns));
            }
            Ok(_) => {}
            Err(e) => {
                self.counters.bad_replies += 1;
                self.events.push_back(OdometryEvent::BadReply {
                    detail: e.to_string(),
                });
            }
        }
    }
}

impl OdometrySource for ArduinoSource {
    fn name(&self) -> &'static str {
        "arduino"
    }

    fn start(&mut self, now_ns: u64) {
        self.lines.clear();
        self.pending = None;
        self.last = None;
        self.connected = false;
        self.started = true;
        self.next_poll_ns = now_ns;
        if self.cfg.reset_on_start {
            self.send(now_ns, Request::ResetEncoders);
        }
    }

    fn handle_bytes(&mut self, now_ns: u64, bytes: &[u8]) {
        self.lines.push(bytes);
        while let Some(l) = self.lines.pop() {
            match l {
                Ok(line) => self.on_line(now_ns, line),
                Err(e) => {
                    self.counters.bad_replies += 1;
                    self.events.push_back(OdometryEvent::BadReply {
                        detail: e.to_string(),
                    });
                }
            }
        }
        self.tick(now_ns);
    }

    fn tick(&mut self, now_ns: u64) {
        if !self.started {
            return;
        }
        if let Some((req, sent)) = &self.pending {
            let waited = now_ns.saturating_sub(*sent);
            if waited < self.cfg.reply_timeout_ms * 1_000_000 {
                return;
            }
            let req = req.clone();
            self.counters.timeouts += 1;
            self.events.push_back(OdometryEvent::Timeout {
                waited_ms: waited / 1_000_000,
            });
            self.pending = None;
            self.lines.clear();
            if !self.retried {
                // Like the Python driver: one immediate retry, then wait for the next period.
                self.retried = true;
                self.send(now_ns, req);
                return;
            }
            self.connected = false;
        }
        if now_ns >= self.next_poll_ns {
            let p = self.period_ns();
            self.next_poll_ns = (self.next_poll_ns + p).max(now_ns + p / 2);
            self.send(now_ns, Request::ReadEncoders);
        }
    }

    fn next_deadline_ns(&self) -> Option<u64> {
        if !self.started {
            return None;
        }
        Some(match &self.pending {
            Some((_, sent)) => sent + self.cfg.reply_timeout_ms * 1_000_000,
            None => self.next_poll_ns,
        })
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
}
