//! Fault injection on an emulated device's output: CRC corruption, byte drops, garbage bursts,
//! and the garbling a baud mismatch causes. Deterministic from its seed.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

/// Continuous fault rates of one device (the scenario's `[lms]` / `[encoder_bridge]` keys).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FaultConfig {
    /// Fraction of telegrams sent with a corrupted CRC byte.
    pub crc_corruption_rate: f64,
    /// Probability that a byte sent is lost.
    pub byte_drop_rate: f64,
    /// Mean random garbage bursts per minute, sent between telegrams.
    pub garbage_bursts_per_min: f64,
    pub garbage_burst_len: usize,
}

/// What was injected so far.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct FaultStats {
    pub crc_corrupted: u64,
    pub bytes_dropped: u64,
    pub garbage_bytes: u64,
    pub garbled_bytes: u64,
}

#[derive(Debug, Clone)]
pub struct FaultInjector {
    pub cfg: FaultConfig,
    rng: ChaCha8Rng,
    pub stats: FaultStats,
}

impl FaultInjector {
    pub fn new(cfg: FaultConfig, seed: u64) -> Self {
        Self {
            cfg,
            rng: ChaCha8Rng::seed_from_u64(seed),
            stats: FaultStats::default(),
        }
    }

    /// With probability `crc_corruption_rate`, flips bits of the last byte (the CRC's high
    /// byte) of a complete telegram. Returns whether it did.
    pub fn maybe_corrupt_crc(&mut self, frame: &mut [u8]) -> bool {
        if self.cfg.crc_corruption_rate > 0.0
            && !frame.is_empty()
            && self.rng.gen::<f64>() < self.cfg.crc_corruption_rate
        {
            let last = frame.len() - 1;
            frame[last] ^= self.rng.gen_range(1..=255u8);
            self.stats.crc_corrupted += 1;
            true
        } else {
            false
        }
    }

    /// Removes each byte with probability `byte_drop_rate`.
    pub fn drop_bytes(&mut self, bytes: &mut Vec<u8>) {
        if self.cfg.byte_drop_rate <= 0.0 {
            return;
        }
        let p = self.cfg.byte_drop_rate;
        let before = bytes.len();
        let rng = &mut self.rng;
        bytes.retain(|_| rng.gen::<f64>() >= p);
        self.stats.bytes_dropped += (before - bytes.len()) as u64;
    }

    /// A garbage burst, if one falls into the last `dt_s` seconds (Poisson).
    pub fn garbage_due(&mut self, dt_s: f64) -> Option<Vec<u8>> {
        let rate = self.cfg.garbage_bursts_per_min / 60.0;
        if rate > 0.0 && self.rng.gen::<f64>() < rate * dt_s {
            Some(self.garbage(self.cfg.garbage_burst_len))
        } else {
            None
        }
    }

    /// `n` random bytes.
    pub fn garbage(&mut self, n: usize) -> Vec<u8> {
        self.stats.garbage_bytes += n as u64;
        (0..n).map(|_| self.rng.gen()).collect()
    }

    /// What a receiver at `rx_baud` makes of bytes sent at `tx_baud`: framing errors and wrong
    /// bits. Every byte becomes a random one, and the receiver sees about one byte per own byte
    /// time when it is the slower side (`rx/tx` of them), minus a quarter lost to framing.
    pub fn garble(&mut self, bytes: &mut Vec<u8>, tx_baud: u32, rx_baud: u32) {
        let keep = 0.75 * (rx_baud.max(1) as f64 / tx_baud.max(1) as f64).min(1.0);
        let rng = &mut self.rng;
        let before = bytes.len() as u64;
        bytes.retain(|_| rng.gen::<f64>() < keep);
        for b in bytes.iter_mut() {
            *b = rng.gen();
        }
        self.stats.garbled_bytes += before;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rates_are_honoured_and_deterministic() {
        let cfg = FaultConfig {
            crc_corruption_rate: 0.01,
            byte_drop_rate: 0.1,
            ..FaultConfig::default()
        };
        let mut a = FaultInjector::new(cfg, 9);
        let mut b = FaultInjector::new(cfg, 9);
        let mut n = 0;
        for _ in 0..10_000 {
            let mut f = [0x02, 0x80, 0x03, 0x00, 0xA0, 0x00, 0x10, 0x16, 0x0A];
            let mut g = f;
            let hit = a.maybe_corrupt_crc(&mut f);
            assert_eq!(hit, b.maybe_corrupt_crc(&mut g));
            if hit {
                n += 1;
                assert_ne!(f[8], 0x0A);
                assert_eq!(f[..8], [0x02, 0x80, 0x03, 0x00, 0xA0, 0x00, 0x10, 0x16]);
            }
        }
        assert!((60..=140).contains(&n), "≈1 % of 10000: {n}");
        let mut bytes = vec![7u8; 10_000];
        a.drop_bytes(&mut bytes);
        assert!((8_800..=9_200).contains(&bytes.len()), "{}", bytes.len());
        assert_eq!(a.stats.bytes_dropped, 10_000 - bytes.len() as u64);
    }

    #[test]
    fn garbling_destroys_the_bytes() {
        let mut f = FaultInjector::new(FaultConfig::default(), 1);
        let mut bytes = vec![0x02u8; 1000];
        f.garble(&mut bytes, 38400, 500_000);
        assert!(bytes.len() < 900 && bytes.len() > 600, "{}", bytes.len());
        assert!(bytes.iter().filter(|&&b| b == 0x02).count() < 20);
        // A 9600 receiver on a 500000 line sees about 2 % as many bytes.
        let mut fast = vec![0x02u8; 10_000];
        f.garble(&mut fast, 500_000, 9600);
        assert!((80..=220).contains(&fast.len()), "{}", fast.len());
    }
}
