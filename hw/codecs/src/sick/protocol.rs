//! SICK LMS 2xx telegrams: CRC, host commands and LMS replies, encode and decode both ways.
//!
//! Pure functions over byte slices (sans-IO). The host side (`fuzzyloc-hw`) encodes [`Command`]s
//! and decodes [`Reply`]s; the emulator does the opposite with the same code, so the telegram
//! format lives in exactly one place.
//!
//! Layout (both directions): `STX ADR LEN_lo LEN_hi CMD data… [STATUS] CRC_lo CRC_hi`, where `LEN`
//! counts `CMD` through the status byte (host→LMS telegrams have no status byte) and the CRC covers
//! `STX` through the status byte.

use thiserror::Error;

pub use super::deframer::{DeframeEvent, Deframer, DeframerConfig};

/// Start of every telegram.
pub const STX: u8 = 0x02;
/// Single acknowledge byte the LMS sends before its reply telegram.
pub const ACK: u8 = 0x06;
/// Single not-acknowledge byte.
pub const NAK: u8 = 0x15;
/// Address byte of host→LMS telegrams (the LMS's address).
pub const ADDR_TO_LMS: u8 = 0x00;
/// Address byte of LMS→host telegrams (LMS address + 0x80).
pub const ADDR_FROM_LMS: u8 = 0x80;
/// Cap on the `LEN` field: the largest real telegram (401 values) has `LEN` 806.
pub const MAX_LEN: usize = 812;
/// Bytes around the `LEN`-counted part: STX, ADR, LEN (2) and CRC (2).
pub const FRAME_OVERHEAD: usize = 6;
/// The installation-mode password every LMS 2xx uses.
pub const DEFAULT_PASSWORD: [u8; 8] = *b"SICK_LMS";

/// One byte step of the LMS checksum register: shift once, fold the top bit with 0x8005.
/// Linear over GF(2), which is what makes the 8-bytes-at-a-time tables below valid.
const fn crc_step(c: u16) -> u16 {
    if c & 0x8000 != 0 {
        ((c & 0x7FFF) << 1) ^ 0x8005
    } else {
        c << 1
    }
}

const fn crc_pow(mut v: u16, k: u32) -> u16 {
    let mut i = 0;
    while i < k {
        v = crc_step(v);
        i += 1;
    }
    v
}

/// Slice-by-8 tables. With `M` = [`crc_step`] and the per-byte update
/// `crc ← M·crc ⊕ (b_j | b_{j−1}≪8)`, eight bytes give
/// `M⁸·crc ⊕ M⁷·(p≪8) ⊕ Σ_j (M^{7−j}·b_j ⊕ M^{6−j}·(b_j≪8))` (the last byte's high-word part
/// belongs to the next block), with `p` the byte before the block. Tables 0–7: byte `j`'s
/// contribution; 8: `p`; 9, 10: `M⁸` of the register's high and low byte.
const CRC_TABLES: [[u16; 256]; 11] = {
    let mut t = [[0u16; 256]; 11];
    let mut x = 0usize;
    while x < 256 {
        let b = x as u16;
        let mut j = 0;
        while j < 8 {
            let lo = crc_pow(b, 7 - j as u32);
            let hi = if j < 7 {
                crc_pow(b << 8, 6 - j as u32)
            } else {
                0
            };
            t[j][x] = lo ^ hi;
            j += 1;
        }
        t[8][x] = crc_pow(b << 8, 7);
        t[9][x] = crc_pow(b << 8, 8);
        t[10][x] = crc_pow(b, 8);
        x += 1;
    }
    t
};

/// The LMS 2xx checksum. Not a standard CRC-16: it shifts once per *byte* and XORs in a word made
/// of the current byte (low) and the previous byte (high); no reflection, no final XOR.
/// Computed over every byte from `STX` through the status byte. Equivalent to
/// [`crc16_bytewise`] (property-tested), eight bytes per step.
#[inline]
pub fn crc16(bytes: &[u8]) -> u16 {
    let t = &CRC_TABLES;
    let mut crc: u16 = 0;
    let mut prev: u8 = 0;
    let mut chunks = bytes.chunks_exact(8);
    for c in &mut chunks {
        crc = t[9][(crc >> 8) as usize]
            ^ t[10][(crc & 0xFF) as usize]
            ^ t[8][prev as usize]
            ^ t[0][c[0] as usize]
            ^ t[1][c[1] as usize]
            ^ t[2][c[2] as usize]
            ^ t[3][c[3] as usize]
            ^ t[4][c[4] as usize]
            ^ t[5][c[5] as usize]
            ^ t[6][c[6] as usize]
            ^ t[7][c[7] as usize];
        prev = c[7];
    }
    for &b in chunks.remainder() {
        crc = crc_step(crc) ^ (b as u16 | (prev as u16) << 8);
        prev = b;
    }
    crc
}

/// The routine exactly as the telegram listing gives it, one byte at a time (reference).
pub fn crc16_bytewise(bytes: &[u8]) -> u16 {
    let mut crc: u16 = 0;
    let mut prev: u16 = 0;
    for &b in bytes {
        let cur = b as u16;
        crc = crc_step(crc);
        crc ^= cur | (prev << 8);
        prev = cur;
    }
    crc
}

// ---------------------------------------------------------------------------------------------
// Framing
// ---------------------------------------------------------------------------------------------

/// What is wrong with a byte slice that should hold exactly one telegram.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum FrameError {
    #[error("telegram too short: {len} bytes, a telegram has at least {min}")]
    TooShort { len: usize, min: usize },
    #[error("telegram does not start with STX 0x02 (found {found:#04x})")]
    NoStx { found: u8 },
    #[error("LEN field {len} is outside 1..={MAX_LEN}")]
    BadLength { len: usize },
    #[error("LEN field {len} implies {expected} bytes on the wire but {actual} were given")]
    LengthMismatch {
        len: usize,
        expected: usize,
        actual: usize,
    },
    #[error("CRC mismatch: computed {computed:#06x}, telegram carries {received:#06x}")]
    Crc { computed: u16, received: u16 },
}

/// Writes `STX addr LEN body CRC` to `out` (appending). `body` = CMD … status byte.
pub fn encode_frame(addr: u8, body: &[u8], out: &mut Vec<u8>) {
    debug_assert!(
        !body.is_empty() && body.len() <= MAX_LEN,
        "LEN {} out of range",
        body.len()
    );
    let start = out.len();
    out.push(STX);
    out.push(addr);
    out.extend_from_slice(&(body.len() as u16).to_le_bytes());
    out.extend_from_slice(body);
    let crc = crc16(&out[start..]);
    out.extend_from_slice(&crc.to_le_bytes());
}

/// A validated telegram: address byte and the `LEN`-counted body (CMD … status).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameRef<'a> {
    pub addr: u8,
    pub body: &'a [u8],
}

/// Checks STX, `LEN`, total size and CRC of one complete telegram.
pub fn parse_frame(frame: &[u8]) -> Result<FrameRef<'_>, FrameError> {
    if frame.len() < FRAME_OVERHEAD + 1 {
        return Err(FrameError::TooShort {
            len: frame.len(),
            min: FRAME_OVERHEAD + 1,
        });
    }
    if frame[0] != STX {
        return Err(FrameError::NoStx { found: frame[0] });
    }
    let len = u16::from_le_bytes([frame[2], frame[3]]) as usize;
    if len == 0 || len > MAX_LEN {
        return Err(FrameError::BadLength { len });
    }
    let expected = len + FRAME_OVERHEAD;
    if frame.len() != expected {
        return Err(FrameError::LengthMismatch {
            len,
            expected,
            actual: frame.len(),
        });
    }
    let computed = crc16(&frame[..4 + len]);
    let received = u16::from_le_bytes([frame[4 + len], frame[5 + len]]);
    if computed != received {
        return Err(FrameError::Crc { computed, received });
    }
    Ok(FrameRef {
        addr: frame[1],
        body: &frame[4..4 + len],
    })
}

// ---------------------------------------------------------------------------------------------
// Shared value types
// ---------------------------------------------------------------------------------------------

/// The serial rates an LMS 2xx supports. 500000 is RS-422 only.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum Baud {
    B9600,
    B19200,
    B38400,
    B500000,
}

impl Baud {
    pub const ALL: [Baud; 4] = [Baud::B9600, Baud::B19200, Baud::B38400, Baud::B500000];

    pub fn bits_per_s(self) -> u32 {
        match self {
            Baud::B9600 => 9600,
            Baud::B19200 => 19200,
            Baud::B38400 => 38400,
            Baud::B500000 => 500_000,
        }
    }

    pub fn from_bits_per_s(bps: u32) -> Option<Baud> {
        Baud::ALL.into_iter().find(|b| b.bits_per_s() == bps)
    }

    /// The `0x20` mode byte that switches the LMS to this rate.
    pub fn mode_byte(self) -> u8 {
        match self {
            Baud::B38400 => 0x40,
            Baud::B19200 => 0x41,
            Baud::B9600 => 0x42,
            Baud::B500000 => 0x48,
        }
    }

    /// The low byte of the baud word in the `0xB1` status (a 16 MHz UART divisor).
    pub fn status_code(self) -> u8 {
        match self {
            Baud::B500000 => 0x01,
            Baud::B38400 => 0x19,
            Baud::B19200 => 0x33,
            Baud::B9600 => 0x67,
        }
    }

    pub fn from_status_code(code: u8) -> Option<Baud> {
        Baud::ALL.into_iter().find(|b| b.status_code() == code)
    }

    /// Time to transmit `bytes` bytes in 8N1 (10 bits per byte), nanoseconds.
    pub fn wire_time_ns(self, bytes: usize) -> u64 {
        bytes as u64 * 10 * 1_000_000_000 / self.bits_per_s() as u64
    }
}

/// Measured-value units, as carried by bits 14–15 of the `0xB0` count word and config block E.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum Units {
    Centimetres,
    Millimetres,
}

impl Units {
    pub fn metres_per_count(self) -> f32 {
        match self {
            Units::Centimetres => 0.01,
            Units::Millimetres => 0.001,
        }
    }
    /// Config block E / status byte value.
    pub fn config_byte(self) -> u8 {
        match self {
            Units::Centimetres => 0,
            Units::Millimetres => 1,
        }
    }
    pub fn from_config_byte(b: u8) -> Option<Units> {
        match b {
            0 => Some(Units::Centimetres),
            1 => Some(Units::Millimetres),
            _ => None,
        }
    }
}

/// Scan angle and angular resolution (`0x3B` data and `0xBB` reply).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub struct Variant {
    pub angle_deg: u16,
    /// Angular resolution in 1/100 degree (25, 50, 100).
    pub resolution_cdeg: u16,
}

impl Variant {
    pub const A180_R100: Variant = Variant {
        angle_deg: 180,
        resolution_cdeg: 100,
    };
    pub const A180_R50: Variant = Variant {
        angle_deg: 180,
        resolution_cdeg: 50,
    };
    pub const A100_R100: Variant = Variant {
        angle_deg: 100,
        resolution_cdeg: 100,
    };
    pub const A100_R50: Variant = Variant {
        angle_deg: 100,
        resolution_cdeg: 50,
    };
    pub const A100_R25: Variant = Variant {
        angle_deg: 100,
        resolution_cdeg: 25,
    };
    /// The five combinations the LMS accepts (there is no 180°/0.25°).
    pub const SUPPORTED: [Variant; 5] = [
        Self::A180_R100,
        Self::A180_R50,
        Self::A100_R100,
        Self::A100_R50,
        Self::A100_R25,
    ];

    pub fn is_supported(&self) -> bool {
        Self::SUPPORTED.contains(self)
    }

    /// Values per complete scan: 181, 361, 101, 201, 401.
    pub fn n_values(&self) -> usize {
        self.angle_deg as usize * 100 / self.resolution_cdeg.max(1) as usize + 1
    }

    pub fn increment_rad(&self) -> f64 {
        (self.resolution_cdeg as f64 / 100.0).to_radians()
    }

    /// Angle of the first beam in the laser frame (x forward), radians: the LMS sweeps
    /// counter-clockwise from its right; the 100° variants cover 40°…140° of the 180° field.
    pub fn start_angle_rad(&self) -> f64 {
        -(self.angle_deg as f64 / 2.0).to_radians()
    }

    /// How long one complete scan takes at the 75 Hz mirror: interlaced sub-scans at 0.5°/0.25°.
    pub fn scan_period_ns(&self) -> u64 {
        let sub_scans = (100 / self.resolution_cdeg.max(1)).max(1) as u64;
        sub_scans * 1_000_000_000 / 75
    }
}

/// Measuring mode (config block D): which bits of a value word hold the range.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub struct MeasuringMode(pub u8);

impl MeasuringMode {
    /// The factory default: 8 m (mm) / 80 m (cm), 13 range bits, flags field A, B, dazzle.
    pub const DEFAULT: MeasuringMode = MeasuringMode(0x00);

    /// Number of range bits, or `None` for modes without ranges (0x3F reflectivity) or unknown.
    pub fn range_bits(self) -> Option<u32> {
        match self.0 {
            0x00..=0x02 => Some(13),
            0x03 | 0x04 => Some(14),
            0x05 | 0x06 => Some(15),
            0x0F => Some(16),
            _ => None,
        }
    }

    /// Whether the top codes of the range field are reserved error codes (all flag-carrying modes).
    pub fn has_reserved_codes(self) -> bool {
        matches!(self.range_bits(), Some(13..=15))
    }

    /// Largest valid range count, e.g. 8182 in 13-bit modes (8183… are reserved codes).
    pub fn max_valid_count(self) -> Option<u32> {
        let bits = self.range_bits()?;
        let all = (1u32 << bits) - 1;
        Some(if self.has_reserved_codes() {
            all - 9
        } else {
            all
        })
    }
}

/// The reserved range codes of the 13/14/15-bit modes (as offsets below the all-ones value).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
pub enum ReservedCode {
    /// all ones (e.g. 8191): measurement not valid
    NotValid,
    /// −1 (8190): dazzling
    Dazzle,
    /// −2 (8189): operation overflow
    Overflow,
    /// −4 (8187): signal-to-noise ratio too small
    SignalToNoise,
    /// −5 (8186): error when reading channel 1
    Channel1,
    /// −8 (8183): measured value greater than maximum
    AboveMaximum,
    /// other codes in the reserved band (not documented)
    Undocumented,
}

/// One value word classified for a measuring mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Measurement {
    /// A range count (multiply by the units) and the flag bits above the range field.
    Range {
        count: u32,
        flags: u16,
    },
    Reserved {
        code: ReservedCode,
        flags: u16,
    },
}

/// Classifies one value word. Modes without ranges return the whole word as a count.
#[inline]
pub fn classify_value(word: u16, mode: MeasuringMode) -> Measurement {
    let bits = mode.range_bits().unwrap_or(16);
    if bits >= 16 {
        return Measurement::Range {
            count: word as u32,
            flags: 0,
        };
    }
    let mask = (1u32 << bits) - 1;
    let count = word as u32 & mask;
    let flags = (word as u32 >> bits) as u16;
    if mode.has_reserved_codes() && count > mask - 9 {
        let code = match mask - count {
            0 => ReservedCode::NotValid,
            1 => ReservedCode::Dazzle,
            2 => ReservedCode::Overflow,
            4 => ReservedCode::SignalToNoise,
            5 => ReservedCode::Channel1,
            8 => ReservedCode::AboveMaximum,
            _ => ReservedCode::Undocumented,
        };
        return Measurement::Reserved { code, flags };
    }
    Measurement::Range { count, flags }
}

/// The status byte at the end of every LMS→host telegram.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
pub struct StatusByte(pub u8);

impl StatusByte {
    /// What real LMS200 units send when all is well (bit 4 set, meaning undocumented).
    pub const OK: StatusByte = StatusByte(0x10);
    /// bits 0–2: 0 no error, 1 info, 2 warning, 3 error, 4 fatal.
    pub fn severity(self) -> u8 {
        self.0 & 0x07
    }
    pub fn is_error(self) -> bool {
        self.severity() >= 3
    }
    pub fn implausible(self) -> bool {
        self.0 & 0x40 != 0
    }
    pub fn pollution(self) -> bool {
        self.0 & 0x80 != 0
    }
}

// ---------------------------------------------------------------------------------------------
// Host → LMS commands
// ---------------------------------------------------------------------------------------------

/// The `0x20` operating modes the driver uses.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum OperatingMode {
    /// 0x00 + 8-byte password: needed before `0x77`.
    Installation { password: [u8; 8] },
    /// 0x10
    Diagnostic,
    /// 0x24: continuous output of all measured values (streams `0xB0`).
    Continuous,
    /// 0x25: measured values on request only (the idle mode).
    RequestOnly,
    /// 0x40/0x41/0x42/0x48: switch the serial rate (the reply comes at the old rate).
    Baud(Baud),
    /// Any other mode byte with its parameters, passed through unchanged.
    Other { mode: u8, params: Vec<u8> },
}

impl OperatingMode {
    pub fn mode_byte(&self) -> u8 {
        match self {
            OperatingMode::Installation { .. } => 0x00,
            OperatingMode::Diagnostic => 0x10,
            OperatingMode::Continuous => 0x24,
            OperatingMode::RequestOnly => 0x25,
            OperatingMode::Baud(b) => b.mode_byte(),
            OperatingMode::Other { mode, .. } => *mode,
        }
    }
}

/// Every host command the driver (or a test) sends.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Command {
    /// 0x10: reset; the LMS answers 0x91, later 0x90 at 9600.
    Reset,
    /// 0x20: switch operating mode or baud.
    SwitchMode(OperatingMode),
    /// 0x30 0x01: one complete scan.
    RequestScan,
    /// 0x31: status (`0xB1`).
    RequestStatus,
    /// 0x32: error telegram (`0xB2`).
    RequestErrors,
    /// 0x3A: LMS type string (`0xBA`).
    RequestType,
    /// 0x3B: change scan angle / resolution.
    SetVariant(Variant),
    /// 0x74: read configuration (`0xF4`).
    ReadConfig,
    /// 0x77: write configuration (`0xF7`), requires installation mode.
    WriteConfig(LmsConfig),
    /// Any other command code with its data.
    Other { code: u8, data: Vec<u8> },
}

impl Command {
    pub fn code(&self) -> u8 {
        match self {
            Command::Reset => 0x10,
            Command::SwitchMode(_) => 0x20,
            Command::RequestScan => 0x30,
            Command::RequestStatus => 0x31,
            Command::RequestErrors => 0x32,
            Command::RequestType => 0x3A,
            Command::SetVariant(_) => 0x3B,
            Command::ReadConfig => 0x74,
            Command::WriteConfig(_) => 0x77,
            Command::Other { code, .. } => *code,
        }
    }

    /// The reply code the LMS answers with (command + 0x80).
    pub fn reply_code(&self) -> u8 {
        self.code() | 0x80
    }
}

/// Appends the complete host→LMS telegram for `cmd` to `out`.
pub fn encode(cmd: &Command, out: &mut Vec<u8>) {
    let mut body = Vec::with_capacity(48);
    body.push(cmd.code());
    match cmd {
        Command::Reset
        | Command::RequestStatus
        | Command::RequestErrors
        | Command::RequestType
        | Command::ReadConfig => {}
        Command::SwitchMode(m) => {
            body.push(m.mode_byte());
            match m {
                OperatingMode::Installation { password } => body.extend_from_slice(password),
                OperatingMode::Other { params, .. } => body.extend_from_slice(params),
                _ => {}
            }
        }
        Command::RequestScan => body.push(0x01),
        Command::SetVariant(v) => {
            body.extend_from_slice(&v.angle_deg.to_le_bytes());
            body.extend_from_slice(&v.resolution_cdeg.to_le_bytes());
        }
        Command::WriteConfig(c) => body.extend_from_slice(c.as_bytes()),
        Command::Other { data, .. } => body.extend_from_slice(data),
    }
    encode_frame(ADDR_TO_LMS, &body, out);
}

/// Why a host telegram could not be decoded.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum CommandError {
    #[error(transparent)]
    Frame(#[from] FrameError),
    #[error("command {code:#04x}: {detail}")]
    BadData { code: u8, detail: String },
}

/// Decodes one complete host→LMS telegram (the emulator's side).
pub fn decode_command(frame: &[u8]) -> Result<Command, CommandError> {
    let f = parse_frame(frame)?;
    let code = f.body[0];
    let data = &f.body[1..];
    let bad = |detail: String| CommandError::BadData { code, detail };
    let need = |n: usize| {
        if data.len() == n {
            Ok(())
        } else {
            Err(CommandError::BadData {
                code,
                detail: format!("expected {n} data bytes, got {}", data.len()),
            })
        }
    };
    Ok(match code {
        0x10 => need(0).map(|_| Command::Reset)?,
        0x20 => {
            let (&mode, params) = data
                .split_first()
                .ok_or_else(|| bad("mode switch without a mode byte".into()))?;
            let m = match (mode, params.len()) {
                (0x00, 8) => {
                    let mut password = [0u8; 8];
                    password.copy_from_slice(params);
                    OperatingMode::Installation { password }
                }
                (0x10, 0) => OperatingMode::Diagnostic,
                (0x24, 0) => OperatingMode::Continuous,
                (0x25, 0) => OperatingMode::RequestOnly,
                (0x40, 0) => OperatingMode::Baud(Baud::B38400),
                (0x41, 0) => OperatingMode::Baud(Baud::B19200),
                (0x42, 0) => OperatingMode::Baud(Baud::B9600),
                (0x48, 0) => OperatingMode::Baud(Baud::B500000),
                (0x00 | 0x10 | 0x24 | 0x25 | 0x40 | 0x41 | 0x42 | 0x48, n) => {
                    return Err(bad(format!("mode {mode:#04x} with {n} parameter bytes")))
                }
                _ => OperatingMode::Other {
                    mode,
                    params: params.to_vec(),
                },
            };
            Command::SwitchMode(m)
        }
        0x30 => {
            need(1)?;
            if data[0] != 0x01 {
                // Other 0x30 sub-requests are passed through unchanged.
                Command::Other {
                    code,
                    data: data.to_vec(),
                }
            } else {
                Command::RequestScan
            }
        }
        0x31 => need(0).map(|_| Command::RequestStatus)?,
        0x32 => need(0).map(|_| Command::RequestErrors)?,
        0x3A => need(0).map(|_| Command::RequestType)?,
        0x3B => {
            need(4)?;
            Command::SetVariant(Variant {
                angle_deg: u16::from_le_bytes([data[0], data[1]]),
                resolution_cdeg: u16::from_le_bytes([data[2], data[3]]),
            })
        }
        0x74 => need(0).map(|_| Command::ReadConfig)?,
        0x77 => Command::WriteConfig(LmsConfig::from_bytes(data).map_err(|e| bad(e.to_string()))?),
        _ => Command::Other {
            code,
            data: data.to_vec(),
        },
    })
}

// ---------------------------------------------------------------------------------------------
// Configuration blocks (0x74 / 0x77 / 0xF4 / 0xF7)
// ---------------------------------------------------------------------------------------------

/// Config bytes as read with `0x74` and written with `0x77` (blocks A, B, C, D, E, …). Firmware
/// versions differ in length (7 to 35 bytes are seen in drivers); the bytes are kept verbatim and
/// only the blocks the driver changes are interpreted.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct LmsConfig {
    bytes: Vec<u8>,
}

/// Why config bytes are not usable.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum ConfigError {
    #[error(
        "config has {len} bytes; blocks A–E need at least {min} and at most {max} are allowed"
    )]
    BadLength { len: usize, min: usize, max: usize },
}

impl LmsConfig {
    /// Blocks A (2) + B (2) + C + D + E.
    pub const MIN_LEN: usize = 7;
    pub const MAX_LEN: usize = 40;
    const BLOCK_C: usize = 4;
    const BLOCK_D: usize = 5;
    const BLOCK_E: usize = 6;

    pub fn from_bytes(bytes: &[u8]) -> Result<Self, ConfigError> {
        if bytes.len() < Self::MIN_LEN || bytes.len() > Self::MAX_LEN {
            return Err(ConfigError::BadLength {
                len: bytes.len(),
                min: Self::MIN_LEN,
                max: Self::MAX_LEN,
            });
        }
        Ok(Self {
            bytes: bytes.to_vec(),
        })
    }

    /// A plausible factory configuration of `len` bytes (emulator default): blanking 0,
    /// thresholds 0, availability 0, measuring mode 0 (8 m / 80 m), the given units.
    pub fn factory(len: usize, units: Units) -> Self {
        let mut bytes = vec![0u8; len.clamp(Self::MIN_LEN, Self::MAX_LEN)];
        bytes[Self::BLOCK_E] = units.config_byte();
        Self { bytes }
    }

    pub fn as_bytes(&self) -> &[u8] {
        &self.bytes
    }
    /// Block C: availability flags (bit 1 = send real-time indices).
    pub fn availability(&self) -> u8 {
        self.bytes[Self::BLOCK_C]
    }
    pub fn measuring_mode(&self) -> MeasuringMode {
        MeasuringMode(self.bytes[Self::BLOCK_D])
    }
    /// Block E raw value (0 cm, 1 mm; Player also uses 2).
    pub fn units_byte(&self) -> u8 {
        self.bytes[Self::BLOCK_E]
    }
    pub fn units(&self) -> Option<Units> {
        Units::from_config_byte(self.units_byte())
    }
    pub fn with_measuring_mode(mut self, m: MeasuringMode) -> Self {
        self.bytes[Self::BLOCK_D] = m.0;
        self
    }
    pub fn with_units(mut self, u: Units) -> Self {
        self.bytes[Self::BLOCK_E] = u.config_byte();
        self
    }
    pub fn with_availability(mut self, flags: u8) -> Self {
        self.bytes[Self::BLOCK_C] = flags;
        self
    }
}

// ---------------------------------------------------------------------------------------------
// LMS → host replies
// ---------------------------------------------------------------------------------------------

/// Result byte of the `0xA0` mode-switch reply.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
pub enum ModeSwitchResult {
    Ok,
    WrongPassword,
    LmsFault,
    Other(u8),
}

impl ModeSwitchResult {
    pub fn byte(self) -> u8 {
        match self {
            ModeSwitchResult::Ok => 0,
            ModeSwitchResult::WrongPassword => 1,
            ModeSwitchResult::LmsFault => 2,
            ModeSwitchResult::Other(b) => b,
        }
    }
    pub fn from_byte(b: u8) -> Self {
        match b {
            0 => ModeSwitchResult::Ok,
            1 => ModeSwitchResult::WrongPassword,
            2 => ModeSwitchResult::LmsFault,
            b => ModeSwitchResult::Other(b),
        }
    }
}

/// The `0xB0` count word: value count and flags.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
pub struct ScanInfo {
    /// Number of values (bits 0–9).
    pub n_values: u16,
    /// Partial-scan index 0..=3 (bits 11–12): offset 0/0.25/0.5/0.75° of interlaced sub-scans.
    pub partial_index: u8,
    /// Partial-scan flag (bit 13).
    pub partial: bool,
    /// Reserved bit 10, kept so a round trip is lossless.
    pub bit10: bool,
    pub units: Units,
}

impl ScanInfo {
    pub fn word(&self) -> u16 {
        (self.n_values & 0x03FF)
            | (self.bit10 as u16) << 10
            | ((self.partial_index as u16) & 0x3) << 11
            | (self.partial as u16) << 13
            | match self.units {
                Units::Centimetres => 0,
                Units::Millimetres => 0x4000,
            }
    }

    pub fn from_word(w: u16) -> Result<Self, ReplyError> {
        let units = match w >> 14 {
            0 => Units::Centimetres,
            1 => Units::Millimetres,
            bits => return Err(ReplyError::UnknownUnits { bits: bits as u8 }),
        };
        Ok(Self {
            n_values: w & 0x03FF,
            bit10: w & 0x0400 != 0,
            partial_index: ((w >> 11) & 0x3) as u8,
            partial: w & 0x2000 != 0,
            units,
        })
    }
}

/// A `0xB0` scan telegram: count word, raw value words, optional real-time index.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ScanTelegram {
    pub info: ScanInfo,
    pub values: Vec<u16>,
    /// Present only when config block C bit 1 ("send real-time indices") is set.
    pub realtime_index: Option<u8>,
}

/// The `0xB1` status reply: 152 data bytes kept verbatim, with accessors for the fields the
/// driver needs (offsets are the design reference's payload indices minus one).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct LmsStatus {
    pub raw: [u8; LmsStatus::LEN],
}

impl LmsStatus {
    pub const LEN: usize = 152;

    fn u16_at(&self, payload_index: usize) -> u16 {
        u16::from_le_bytes([self.raw[payload_index - 1], self.raw[payload_index]])
    }

    /// A status block describing an LMS in the given state (used by the emulator).
    pub fn synthetic(
        mode: u8,
        variant: Variant,
        units: Units,
        measuring_mode: MeasuringMode,
        baud: Baud,
    ) -> Self {
        let mut raw = [0u8; Self::LEN];
        raw[..7].copy_from_slice(b"V02.10 ");
        raw[8 - 1] = mode;
        raw[102 - 1] = measuring_mode.0;
        raw[107 - 1..109 - 1].copy_from_slice(&variant.angle_deg.to_le_bytes());
        raw[109 - 1..111 - 1].copy_from_slice(&variant.resolution_cdeg.to_le_bytes());
        raw[116 - 1] = baud.status_code();
        raw[122 - 1] = units.config_byte();
        raw[123 - 1] = 1;
        Self { raw }
    }

    pub fn software_version(&self) -> &[u8] {
        &self.raw[0..7]
    }
    /// Operating mode (0x25 request mode, 0x24 streaming, …).
    pub fn operating_mode(&self) -> u8 {
        self.raw[8 - 1]
    }
    /// Non-zero means the LMS reports an error.
    pub fn device_status(&self) -> u8 {
        self.raw[9 - 1]
    }
    pub fn measuring_mode(&self) -> MeasuringMode {
        MeasuringMode(self.raw[102 - 1])
    }
    pub fn variant(&self) -> Variant {
        Variant {
            angle_deg: self.u16_at(107),
            resolution_cdeg: self.u16_at(109),
        }
    }
    pub fn baud(&self) -> Option<Baud> {
        Baud::from_status_code(self.raw[116 - 1])
    }
    pub fn units(&self) -> Option<Units> {
        Units::from_config_byte(self.raw[122 - 1])
    }
}

/// Every LMS→host reply the driver understands, plus a lossless fallback.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Reply {
    /// 0x90: power-on telegram (ASCII, e.g. `LMS200;301063;V02.10 `), sent at 9600 after power-up
    /// or reset.
    PowerOn { text: Vec<u8> },
    /// 0x91: reset acknowledged.
    ResetAck,
    /// 0x92: not acknowledge, incorrect command.
    NotAcknowledged { data: Vec<u8> },
    /// 0xA0: mode switch result.
    ModeSwitch(ModeSwitchResult),
    /// 0xB0: measured values.
    Scan(ScanTelegram),
    /// 0xB1: status.
    Status(Box<LmsStatus>),
    /// 0xB2: error telegram, pairs of (type, number).
    Errors(Vec<(u8, u8)>),
    /// 0xBA: type string, e.g. `LMS200;30106`.
    Type { text: Vec<u8> },
    /// 0xBB: variant switch; `accepted == false` means the previous variant is still active.
    Variant { accepted: bool, variant: Variant },
    /// 0xF4: configuration.
    Config(LmsConfig),
    /// 0xF7: configuration write result and the active configuration.
    ConfigWritten { accepted: bool, config: LmsConfig },
    /// Anything else, kept verbatim.
    Other { code: u8, data: Vec<u8> },
}

impl Reply {
    pub fn code(&self) -> u8 {
        match self {
            Reply::PowerOn { .. } => 0x90,
            Reply::ResetAck => 0x91,
            Reply::NotAcknowledged { .. } => 0x92,
            Reply::ModeSwitch(_) => 0xA0,
            Reply::Scan(_) => 0xB0,
            Reply::Status(_) => 0xB1,
            Reply::Errors(_) => 0xB2,
            Reply::Type { .. } => 0xBA,
            Reply::Variant { .. } => 0xBB,
            Reply::Config(_) => 0xF4,
            Reply::ConfigWritten { .. } => 0xF7,
            Reply::Other { code, .. } => *code,
        }
    }

    /// A short name for logs and JSON.
    pub fn kind(&self) -> &'static str {
        match self {
            Reply::PowerOn { .. } => "power_on",
            Reply::ResetAck => "reset_ack",
            Reply::NotAcknowledged { .. } => "not_acknowledged",
            Reply::ModeSwitch(_) => "mode_switch",
            Reply::Scan(_) => "scan",
            Reply::Status(_) => "status",
            Reply::Errors(_) => "errors",
            Reply::Type { .. } => "type",
            Reply::Variant { .. } => "variant",
            Reply::Config(_) => "config",
            Reply::ConfigWritten { .. } => "config_written",
            Reply::Other { .. } => "other",
        }
    }
}

/// A decoded LMS→host telegram.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Telegram {
    pub addr: u8,
    pub reply: Reply,
    pub status: StatusByte,
}

/// Why an LMS→host telegram could not be decoded.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum ReplyError {
    #[error(transparent)]
    Frame(#[from] FrameError),
    #[error("reply {code:#04x}: expected {expected} data bytes, got {got}")]
    DataLength {
        code: u8,
        expected: String,
        got: usize,
    },
    #[error("scan count word announces {n} values, but LEN leaves room for {room} bytes")]
    ScanCount { n: usize, room: usize },
    #[error("scan count word has unknown units bits {bits:#04b} (00 cm and 01 mm are defined)")]
    UnknownUnits { bits: u8 },
    #[error("reply {code:#04x}: {detail}")]
    BadData { code: u8, detail: String },
}

/// Appends a complete LMS→host telegram (address 0x80) carrying `reply` and `status`.
pub fn encode_reply(reply: &Reply, status: StatusByte, out: &mut Vec<u8>) {
    let mut body = Vec::with_capacity(match reply {
        Reply::Scan(s) => 5 + 2 * s.values.len(),
        _ => 160,
    });
    body.push(reply.code());
    match reply {
        Reply::ResetAck => {}
        Reply::PowerOn { text } | Reply::Type { text } => body.extend_from_slice(text),
        Reply::NotAcknowledged { data } | Reply::Other { data, .. } => body.extend_from_slice(data),
        Reply::ModeSwitch(r) => body.push(r.byte()),
        Reply::Scan(s) => {
            let info = ScanInfo {
                n_values: s.values.len() as u16,
                ..s.info
            };
            body.extend_from_slice(&info.word().to_le_bytes());
            for v in &s.values {
                body.extend_from_slice(&v.to_le_bytes());
            }
            if let Some(i) = s.realtime_index {
                body.push(i);
            }
        }
        Reply::Status(s) => body.extend_from_slice(&s.raw),
        Reply::Errors(pairs) => {
            for &(t, n) in pairs {
                body.push(t);
                body.push(n);
            }
        }
        Reply::Variant { accepted, variant } => {
            body.push(*accepted as u8);
            body.extend_from_slice(&variant.angle_deg.to_le_bytes());
            body.extend_from_slice(&variant.resolution_cdeg.to_le_bytes());
        }
        Reply::Config(c) => body.extend_from_slice(c.as_bytes()),
        Reply::ConfigWritten { accepted, config } => {
            body.push(*accepted as u8);
            body.extend_from_slice(config.as_bytes());
        }
    }
    body.push(status.0);
    encode_frame(ADDR_FROM_LMS, &body, out);
}

/// Splits an LMS→host frame into (code, data, status) after checking framing and CRC.
pub fn reply_parts(frame: &[u8]) -> Result<(u8, &[u8], StatusByte, u8), ReplyError> {
    let f = parse_frame(frame)?;
    if f.body.len() < 2 {
        return Err(ReplyError::DataLength {
            code: f.body[0],
            expected: "a status byte".into(),
            got: 0,
        });
    }
    let (code, rest) = (f.body[0], &f.body[1..]);
    let (status, data) = rest.split_last().expect("len checked");
    Ok((code, data, StatusByte(*status), f.addr))
}

/// Decodes the count word of a `0xB0` data block and the raw values into `values` (cleared
/// first; the caller keeps the buffer so the hot path does not allocate). Returns the info and
/// the optional real-time index.
#[inline]
pub fn decode_scan_values(
    data: &[u8],
    values: &mut Vec<u16>,
) -> Result<(ScanInfo, Option<u8>), ReplyError> {
    if data.len() < 2 {
        return Err(ReplyError::DataLength {
            code: 0xB0,
            expected: ">= 2".into(),
            got: data.len(),
        });
    }
    let info = ScanInfo::from_word(u16::from_le_bytes([data[0], data[1]]))?;
    let n = info.n_values as usize;
    let room = data.len() - 2;
    let rt = match room.checked_sub(2 * n) {
        Some(0) => None,
        Some(1) => Some(data[data.len() - 1]),
        _ => return Err(ReplyError::ScanCount { n, room }),
    };
    values.clear();
    values.extend(
        data[2..2 + 2 * n]
            .chunks_exact(2)
            .map(|c| u16::from_le_bytes([c[0], c[1]])),
    );
    Ok((info, rt))
}

fn need_len(code: u8, data: &[u8], n: usize) -> Result<(), ReplyError> {
    if data.len() == n {
        Ok(())
    } else {
        Err(ReplyError::DataLength {
            code,
            expected: n.to_string(),
            got: data.len(),
        })
    }
}

/// Decodes one complete LMS→host telegram.
pub fn decode_reply(frame: &[u8]) -> Result<Telegram, ReplyError> {
    let (code, data, status, addr) = reply_parts(frame)?;
    let cfg = |d: &[u8]| {
        LmsConfig::from_bytes(d).map_err(|e| ReplyError::BadData {
            code,
            detail: e.to_string(),
        })
    };
    let reply = match code {
        0x90 => Reply::PowerOn {
            text: data.to_vec(),
        },
        0x91 => {
            need_len(code, data, 0)?;
            Reply::ResetAck
        }
        0x92 => Reply::NotAcknowledged {
            data: data.to_vec(),
        },
        0xA0 => {
            need_len(code, data, 1)?;
            Reply::ModeSwitch(ModeSwitchResult::from_byte(data[0]))
        }
        0xB0 => {
            let mut values = Vec::new();
            let (info, realtime_index) = decode_scan_values(data, &mut values)?;
            Reply::Scan(ScanTelegram {
                info,
                values,
                realtime_index,
            })
        }
        0xB1 => {
            need_len(code, data, LmsStatus::LEN)?;
            let mut raw = [0u8; LmsStatus::LEN];
            raw.copy_from_slice(data);
            Reply::Status(Box::new(LmsStatus { raw }))
        }
        0xB2 => {
            if data.len() % 2 != 0 {
                return Err(ReplyError::DataLength {
                    code,
                    expected: "an even number".into(),
                    got: data.len(),
                });
            }
            Reply::Errors(data.chunks_exact(2).map(|c| (c[0], c[1])).collect())
        }
        0xBA => Reply::Type {
            text: data.to_vec(),
        },
        0xBB => {
            need_len(code, data, 5)?;
            Reply::Variant {
                accepted: data[0] != 0,
                variant: Variant {
                    angle_deg: u16::from_le_bytes([data[1], data[2]]),
                    resolution_cdeg: u16::from_le_bytes([data[3], data[4]]),
                },
            }
        }
        0xF4 => Reply::Config(cfg(data)?),
        0xF7 => {
            let (&acc, rest) = data.split_first().ok_or(ReplyError::DataLength {
                code,
                expected: ">= 1".into(),
                got: 0,
            })?;
            Reply::ConfigWritten {
                accepted: acc != 0,
                config: cfg(rest)?,
            }
        }
        _ => Reply::Other {
            code,
            data: data.to_vec(),
        },
    };
    Ok(Telegram {
        addr,
        reply,
        status,
    })
}

/// Converts raw value words to metres in place of `out` (cleared first): reserved codes become
/// NaN so they can never be mistaken for an obstacle at 8 m. Returns how many were reserved.
#[inline]
pub fn values_to_ranges_m(
    values: &[u16],
    units: Units,
    mode: MeasuringMode,
    out: &mut Vec<f32>,
) -> usize {
    let scale = units.metres_per_count();
    out.clear();
    out.resize(values.len(), 0.0);
    let bits = mode.range_bits().unwrap_or(16);
    if bits >= 16 {
        for (o, &v) in out.iter_mut().zip(values) {
            *o = v as f32 * scale;
        }
        return 0;
    }
    let mask = (1u16 << bits) - 1;
    let first_reserved = if mode.has_reserved_codes() {
        mask - 8
    } else {
        u16::MAX
    };
    // Branch-free select so the loop vectorises.
    let mut reserved = 0usize;
    for (o, &v) in out.iter_mut().zip(values) {
        let c = v & mask;
        let bad = c >= first_reserved;
        reserved += bad as usize;
        *o = if bad { f32::NAN } else { c as f32 * scale };
    }
    reserved
}

/// The largest valid range in metres for a mode and units (e.g. 8.182 m at 13 bits in mm).
pub fn max_range_m(units: Units, mode: MeasuringMode) -> f32 {
    mode.max_valid_count().unwrap_or(u16::MAX as u32) as f32 * units.metres_per_count()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sliced_crc_equals_the_bytewise_routine() {
        let mut x = 0x1234_5678u32;
        for len in 0..200 {
            let v: Vec<u8> = (0..len)
                .map(|_| {
                    x ^= x << 13;
                    x ^= x >> 17;
                    x ^= x << 5;
                    x as u8
                })
                .collect();
            assert_eq!(crc16(&v), crc16_bytewise(&v), "len {len}");
        }
    }

    #[test]
    fn crc_matches_rl_formulation() {
        // rl writes it as c = b0; c = (c<<1) ^ (c&0x8000 ? 0x8005 : 0); c ^= (b[i-1]<<8)|b[i]
        let data = [0x02u8, 0x80, 0x03, 0x00, 0xA0, 0x00, 0x10];
        let mut c = data[0] as u16;
        for i in 1..data.len() {
            let poly = if c & 0x8000 != 0 { 0x8005 } else { 0 };
            c = (c << 1) ^ poly;
            c ^= ((data[i - 1] as u16) << 8) | data[i] as u16;
        }
        assert_eq!(c, crc16(&data));
        assert_eq!(crc16(&data), 0x0A16);
    }

    #[test]
    fn classify_reserved_codes() {
        let m = MeasuringMode::DEFAULT;
        assert_eq!(
            classify_value(8182, m),
            Measurement::Range {
                count: 8182,
                flags: 0
            }
        );
        assert_eq!(
            classify_value(8191 | 0x8000, m),
            Measurement::Reserved {
                code: ReservedCode::NotValid,
                flags: 4
            }
        );
        assert_eq!(
            classify_value(8183, m),
            Measurement::Reserved {
                code: ReservedCode::AboveMaximum,
                flags: 0
            }
        );
        assert_eq!(
            classify_value(8186, m),
            Measurement::Reserved {
                code: ReservedCode::Channel1,
                flags: 0
            }
        );
        assert_eq!(
            classify_value(0x3FFE, MeasuringMode(0x03)),
            Measurement::Reserved {
                code: ReservedCode::Dazzle,
                flags: 0
            }
        );
        assert_eq!(
            classify_value(0xFFFF, MeasuringMode(0x0F)),
            Measurement::Range {
                count: 0xFFFF,
                flags: 0
            }
        );
        assert!((max_range_m(Units::Millimetres, m) - 8.182).abs() < 1e-6);
    }

    #[test]
    fn variant_counts_and_periods() {
        let counts: Vec<usize> = Variant::SUPPORTED.iter().map(|v| v.n_values()).collect();
        assert_eq!(counts, vec![181, 361, 101, 201, 401]);
        assert_eq!(Variant::A180_R50.scan_period_ns(), 2 * 1_000_000_000 / 75);
        assert_eq!(Baud::B9600.wire_time_ns(372), 387_500_000);
    }
}
