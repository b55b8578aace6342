//! Baud pacing: a pty has no speed, so the emulator releases bytes at the rate a real 8N1 line
//! would (10 bits a byte). Virtual-time model: bytes are queued, each has an end-of-wire time,
//! and [`BaudLine::take_due`] hands out the bytes whose time has come. The same code runs in
//! wall-clock time (the emulator) and in virtual time (the rate tests).

use std::collections::VecDeque;

/// Bits on the wire per byte in 8N1 (start + 8 data + stop).
pub const BITS_PER_BYTE: u64 = 10;

/// One queued item: a byte, or a baud switch that takes effect once the bytes before it are out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Item {
    Byte(u8),
    SwitchBaud(u32),
}

/// A paced serial transmitter.
#[derive(Debug, Clone)]
pub struct BaudLine {
    baud: u32,
    queue: VecDeque<Item>,
    /// Start of the current run of back-to-back bytes.
    origin_ns: u64,
    /// Bytes released since `origin_ns`.
    sent_since_origin: u64,
    /// End time of the last byte released (the line is busy until then).
    busy_until_ns: u64,
}

impl BaudLine {
    pub fn new(baud: u32) -> Self {
        Self {
            baud: baud.max(1),
            queue: VecDeque::new(),
            origin_ns: 0,
            sent_since_origin: 0,
            busy_until_ns: 0,
        }
    }

    /// The current line speed (after every switch released so far).
    pub fn baud(&self) -> u32 {
        self.baud
    }

    /// Sets the speed now, dropping nothing (a power cycle resets the LMS to 9600).
    pub fn set_baud(&mut self, baud: u32, now_ns: u64) {
        self.baud = baud.max(1);
        self.restart_at(now_ns.max(self.busy_until_ns));
    }

    fn restart_at(&mut self, t_ns: u64) {
        self.origin_ns = t_ns;
        self.sent_since_origin = 0;
    }

    /// Time the `k`-th byte since the origin (0-based) has fully left the wire (rounded up).
    fn end_of(&self, k: u64) -> u64 {
        self.origin_ns
            + ((k as u128 + 1) * (BITS_PER_BYTE as u128) * 1_000_000_000)
                .div_ceil(self.baud as u128) as u64
    }

    /// Queues bytes at `now_ns`. A line that was idle starts sending at `now_ns`.
    pub fn push(&mut self, now_ns: u64, bytes: &[u8]) {
        if self.queue.is_empty() && self.busy_until_ns <= now_ns {
            self.restart_at(now_ns);
        }
        self.queue.extend(bytes.iter().map(|&b| Item::Byte(b)));
    }

    /// Queues a baud switch behind everything queued so far (the LMS answers a baud change at
    /// the old rate, then switches).
    pub fn push_switch(&mut self, now_ns: u64, baud: u32) {
        if self.queue.is_empty() {
            self.baud = baud.max(1);
            self.restart_at(now_ns.max(self.busy_until_ns));
        } else {
            self.queue.push_back(Item::SwitchBaud(baud.max(1)));
        }
    }

    /// Drops everything not yet sent (a power cycle, an unplug).
    pub fn clear(&mut self) {
        self.queue.clear();
    }

    /// Whether nothing is queued and the last byte has left the wire by `now_ns`.
    pub fn is_idle(&self, now_ns: u64) -> bool {
        self.queue.is_empty() && self.busy_until_ns <= now_ns
    }

    /// Queued bytes not yet released.
    pub fn queued(&self) -> usize {
        self.queue
            .iter()
            .filter(|i| matches!(i, Item::Byte(_)))
            .count()
    }

    /// When the line next has something to do: the end time of the next queued byte, or the
    /// moment it becomes idle; `None` when it is idle already.
    pub fn next_event_ns(&self, now_ns: u64) -> Option<u64> {
        match self.queue.front() {
            Some(Item::Byte(_)) => Some(self.end_of(self.sent_since_origin)),
            Some(Item::SwitchBaud(_)) => Some(now_ns),
            None if self.busy_until_ns > now_ns => Some(self.busy_until_ns),
            None => None,
        }
    }

    /// Moves the bytes that have left the wire by `now_ns` to `out` (appended) and returns the
    /// baud they were sent at. Stops at a queued baud switch once it has released bytes, so one
    /// call never mixes two speeds; call it until `out` stays unchanged.
    pub fn take_due(&mut self, now_ns: u64, out: &mut Vec<u8>) -> u32 {
        let mut released = false;
        while let Some(&item) = self.queue.front() {
            match item {
                Item::SwitchBaud(b) => {
                    if released {
                        break;
                    }
                    self.queue.pop_front();
                    self.baud = b;
                    self.restart_at(self.busy_until_ns.max(self.origin_ns));
                }
                Item::Byte(byte) => {
                    let end = self.end_of(self.sent_since_origin);
                    if end > now_ns {
                        break;
                    }
                    self.queue.pop_front();
                    out.push(byte);
                    released = true;
                    self.sent_since_origin += 1;
                    self.busy_until_ns = end;
                }
            }
        }
        self.baud
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bytes_leave_at_the_baud_rate() {
        let mut l = BaudLine::new(9600);
        l.push(1_000, &[1; 10]);
        let mut out = Vec::new();
        l.take_due(1_000 + 1_041_666, &mut out);
        assert_eq!(out.len(), 0, "one byte takes 1.0417 ms at 9600");
        l.take_due(1_000 + 1_041_667, &mut out);
        assert_eq!(out.len(), 1);
        l.take_due(1_000 + 10_416_667, &mut out);
        assert_eq!(out.len(), 10);
        assert!(l.is_idle(1_000 + 10_416_667));
    }

    #[test]
    fn a_baud_switch_applies_after_the_bytes_before_it() {
        let mut l = BaudLine::new(9600);
        l.push(0, &[0xA0; 10]);
        l.push_switch(0, 500_000);
        l.push(0, &[0xB0; 100]);
        let mut out = Vec::new();
        // 10 bytes at 9600 = 10.4167 ms, then 100 bytes at 500000 = 2 ms.
        assert_eq!(
            l.take_due(10_416_667 + 2_000_000, &mut out),
            9600,
            "stops at the switch"
        );
        assert_eq!(out.len(), 10);
        assert_eq!(l.baud(), 9600, "the switch is applied on the next take");
        assert_eq!(l.take_due(10_416_667 + 2_000_000, &mut out), 500_000);
        assert_eq!(out.len(), 110);
        assert_eq!(l.baud(), 500_000);
    }

    #[test]
    fn a_line_idle_for_a_while_restarts_at_now() {
        let mut l = BaudLine::new(500_000);
        l.push(0, &[0; 5]);
        let mut out = Vec::new();
        l.take_due(1_000_000, &mut out);
        assert_eq!(out.len(), 5);
        l.push(5_000_000, &[0; 1]);
        l.take_due(5_019_999, &mut out);
        assert_eq!(out.len(), 5);
        assert_eq!(l.next_event_ns(5_019_999), Some(5_020_000));
        l.take_due(5_020_000, &mut out);
        assert_eq!(out.len(), 6);
    }
}
