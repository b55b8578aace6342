//! Streaming LMS telegram deframer: bytes in (pieces of any size), frames and events out.
//!
//! Rules (why each exists):
//! * Outside a telegram, a lone `0x06`/`0x15` is an out-of-band ACK/NAK token: reported as an
//!   event, never allowed to break synchronisation.
//! * A candidate telegram starts at `STX` followed by an accepted address byte. The `LEN` field
//!   must be in `1..=812`; otherwise the candidate is rejected and the search resumes at
//!   `STX position + 1` (a bogus header never swallows the frame behind it).
//! * Once `LEN + 6` bytes are buffered the CRC is checked. On mismatch the search also resumes at
//!   `STX + 1`, so a truncated frame followed directly by a good one loses only the bad one.
//! * Nothing is dropped before it has been scanned; skipped bytes are reported with a count.
//! * A false start with a plausible `LEN` waits for `LEN + 6` bytes. In a live stream the CRC
//!   check then fails and the frames behind it are found again; when the line goes quiet the
//!   caller calls [`Deframer::flush`] (after the inter-byte timeout, `SessionConfig::byte_timeout_ms`), which declares
//!   every incomplete candidate truncated and rescans behind it. No look-ahead guessing: a valid
//!   telegram is never split because its data happens to contain a CRC-valid sub-frame.
//!
//! The buffer is reused: after warm-up no allocation happens per frame.

use super::protocol::{crc16, ACK, ADDR_FROM_LMS, ADDR_TO_LMS, FRAME_OVERHEAD, MAX_LEN, NAK, STX};

/// Which address bytes start a telegram.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DeframerConfig {
    /// `Some(a)`: only `STX a` starts a telegram (host side: `0x80`, emulator side: `0x00`).
    /// `None`: any address byte.
    pub address: Option<u8>,
    /// Report `0x06`/`0x15` as ACK/NAK events (host side). The emulator side turns it off.
    pub ack_nak_tokens: bool,
}

impl DeframerConfig {
    /// For the host reading what the LMS sends.
    pub const FROM_LMS: DeframerConfig = DeframerConfig {
        address: Some(ADDR_FROM_LMS),
        ack_nak_tokens: true,
    };
    /// For an emulated LMS reading what the host sends.
    pub const TO_LMS: DeframerConfig = DeframerConfig {
        address: Some(ADDR_TO_LMS),
        ack_nak_tokens: false,
    };
}

impl Default for DeframerConfig {
    fn default() -> Self {
        Self::FROM_LMS
    }
}

/// One output of [`Deframer::pop`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum DeframeEvent {
    /// A complete telegram with a valid CRC is in the caller's frame buffer (`len` bytes).
    Frame { len: usize },
    /// A single ACK byte.
    Ack,
    /// A single NAK byte.
    Nak,
    /// `bytes` bytes that belonged to no telegram were skipped.
    Skipped { bytes: usize },
    /// A header announced `LEN` outside `1..=812`; resynchronised at STX + 1.
    BadLength { len: usize },
    /// A complete candidate failed its CRC; resynchronised at STX + 1.
    BadCrc {
        len: usize,
        computed: u16,
        received: u16,
    },
    /// After [`Deframer::flush`]: a candidate had only `have` of its `need` bytes; resynchronised
    /// at STX + 1.
    Truncated { have: usize, need: usize },
}

/// Counters kept by the deframer (for the hw status sample).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct DeframerStats {
    pub frames: u64,
    pub acks: u64,
    pub naks: u64,
    pub crc_errors: u64,
    pub bad_lengths: u64,
    /// Resynchronisations (bad length or bad CRC).
    pub resyncs: u64,
    pub truncated: u64,
    pub skipped_bytes: u64,
}

/// The streaming deframer.
#[derive(Debug, Clone)]
pub struct Deframer {
    cfg: DeframerConfig,
    buf: Vec<u8>,
    /// Index of the first unscanned byte in `buf`.
    start: usize,
    /// Skipped bytes not yet reported.
    pending_skip: usize,
    /// Set by `flush`: no more bytes of the current burst will come.
    draining: bool,
    stats: DeframerStats,
}

impl Default for Deframer {
    fn default() -> Self {
        Self::new(DeframerConfig::default())
    }
}

impl Deframer {
    pub fn new(cfg: DeframerConfig) -> Self {
        Self {
            cfg,
            buf: Vec::with_capacity(4 * (MAX_LEN + FRAME_OVERHEAD)),
            start: 0,
            pending_skip: 0,
            draining: false,
            stats: DeframerStats::default(),
        }
    }

    pub fn config(&self) -> DeframerConfig {
        self.cfg
    }

    pub fn stats(&self) -> DeframerStats {
        self.stats
    }

    /// The line went quiet (inter-byte timeout): incomplete candidates are truncated telegrams.
    /// The next [`Deframer::pop`] calls report them and rescan the bytes behind them; the next
    /// [`Deframer::push`] ends the draining.
    pub fn flush(&mut self) {
        self.draining = true;
    }

    /// Appends received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        self.draining = false;
        if self.start > 0 && self.start >= self.buf.len() / 2 {
            self.buf.drain(..self.start);
            self.start = 0;
        }
        self.buf.extend_from_slice(bytes);
    }

    /// Bytes received but not yet consumed by a returned frame or event. After a `Frame` event
    /// these are the bytes that arrived *after* the frame's last byte (used for timestamps).
    pub fn buffered(&self) -> usize {
        self.buf.len() - self.start
    }

    /// Drops everything buffered (e.g. after a baud change: bytes at the old rate are garbage).
    pub fn clear(&mut self) {
        self.pending_skip += self.buffered();
        self.stats.skipped_bytes += self.buffered() as u64;
        self.buf.clear();
        self.start = 0;
    }

    fn skip(&mut self, n: usize) {
        self.start += n;
        self.pending_skip += n;
        self.stats.skipped_bytes += n as u64;
    }

    fn take_skip(&mut self) -> Option<DeframeEvent> {
        if self.pending_skip > 0 {
            let bytes = std::mem::take(&mut self.pending_skip);
            Some(DeframeEvent::Skipped { bytes })
        } else {
            None
        }
    }

    /// Returns the next frame or event, or `None` when more bytes are needed. On
    /// `DeframeEvent::Frame`, `frame` holds exactly the telegram (cleared first).
    pub fn pop(&mut self, frame: &mut Vec<u8>) -> Option<DeframeEvent> {
        loop {
            let avail = &self.buf[self.start..];
            let Some(&b0) = avail.first() else {
                return self.take_skip();
            };
            if b0 != STX {
                if self.cfg.ack_nak_tokens && (b0 == ACK || b0 == NAK) {
                    // Report skipped garbage first so events stay in stream order.
                    if let Some(e) = self.take_skip() {
                        return Some(e);
                    }
                    self.start += 1;
                    return Some(if b0 == ACK {
                        self.stats.acks += 1;
                        DeframeEvent::Ack
                    } else {
                        self.stats.naks += 1;
                        DeframeEvent::Nak
                    });
                }
                // Skip to the next STX or token in one go.
                let n = avail
                    .iter()
                    .position(|&b| b == STX || (self.cfg.ack_nak_tokens && (b == ACK || b == NAK)))
                    .unwrap_or(avail.len());
                self.skip(n);
                continue;
            }
            if avail.len() < 2 {
                if self.draining {
                    self.skip(avail.len());
                }
                return self.take_skip();
            }
            if let Some(a) = self.cfg.address {
                if avail[1] != a {
                    self.skip(1);
                    continue;
                }
            }
            if avail.len() < 4 {
                if self.draining {
                    self.skip(avail.len());
                }
                return self.take_skip();
            }
            let len = u16::from_le_bytes([avail[2], avail[3]]) as usize;
            if len == 0 || len > MAX_LEN {
                if let Some(e) = self.take_skip() {
                    return Some(e);
                }
                self.start += 1;
                self.stats.bad_lengths += 1;
                self.stats.resyncs += 1;
                self.stats.skipped_bytes += 1;
                return Some(DeframeEvent::BadLength { len });
            }
            let total = len + FRAME_OVERHEAD;
            if avail.len() < total {
                if self.draining {
                    let have = avail.len();
                    if let Some(e) = self.take_skip() {
                        return Some(e);
                    }
                    self.start += 1;
                    self.stats.truncated += 1;
                    self.stats.resyncs += 1;
                    self.stats.skipped_bytes += 1;
                    return Some(DeframeEvent::Truncated { have, need: total });
                }
                return self.take_skip();
            }
            let computed = crc16(&avail[..4 + len]);
            let received = u16::from_le_bytes([avail[4 + len], avail[5 + len]]);
            if let Some(e) = self.take_skip() {
                return Some(e);
            }
            if computed != received {
                self.start += 1;
                self.stats.crc_errors += 1;
                self.stats.resyncs += 1;
                self.stats.skipped_bytes += 1;
                return Some(DeframeEvent::BadCrc {
                    len,
                    computed,
                    received,
                });
            }
            frame.clear();
            frame.extend_from_slice(&self.buf[self.start..self.start + total]);
            self.start += total;
            self.stats.frames += 1;
            return Some(DeframeEvent::Frame { len: total });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sick::protocol::{encode_reply, ModeSwitchResult, Reply, StatusByte};

    #[test]
    fn a0_after_ack_byte() {
        let mut d = Deframer::default();
        let mut f = Vec::new();
        let mut bytes = vec![ACK];
        encode_reply(
            &Reply::ModeSwitch(ModeSwitchResult::Ok),
            StatusByte::OK,
            &mut bytes,
        );
        d.push(&bytes);
        assert_eq!(d.pop(&mut f), Some(DeframeEvent::Ack));
        assert_eq!(d.pop(&mut f), Some(DeframeEvent::Frame { len: 9 }));
        assert_eq!(f, [0x02, 0x80, 0x03, 0x00, 0xA0, 0x00, 0x10, 0x16, 0x0A]);
        assert_eq!(d.pop(&mut f), None);
        assert_eq!(d.buffered(), 0);
    }
}
