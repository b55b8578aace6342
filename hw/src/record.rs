//! Recording live samples as a CARMEN log (`fuzzyloc-hw record`), sans-IO: the binary feeds
//! scans, odometry and truth as they come out of shared memory together with the time it took
//! them ([`Pairing`]), and writes what comes out through [`fuzzyloc_carmen::CarmenWriter`]
//! ([`write_scan`]) into a [`SizedSink`] that keeps the file under its size limit.
//!
//! **Pairing.** Scans, odometry and truth come from different publishers at different rates
//! and arrive in any order. A scan is held until the odometry and the truth have a sample at
//! or after its stamp (then both are interpolated at the scan's stamp), or until it has waited
//! [`PairingConfig::hold_ns`] (then the odometry is held at its last sample and the truth is
//! taken only if a sample is near). Stamps are the publishers' (`CLOCK_MONOTONIC` ns), never
//! the time of arrival, so the log's times are the acquisition times.
//!
//! **What a scan becomes.** Per scan an `ODOM` line (the odometry interpolated at the scan,
//! with the velocities of the samples around it), then a `ROBOTLASER1` line: its explicit beam
//! geometry fits any LMS variant, its laser and robot poses carry the mount. The robot pose is
//! the truth when there is one, else the odometry, as in a raw CARMEN log; the
//! `fuzzyloc_robot_pose` PARAM says which (a log recorded on a real robot needs SLAM
//! correction before `fuzzyloc eval` scores anything but odometry). Invalid beams (NaN on the
//! wire) are written as the laser's maximum range, which readers take as "no return".

use std::collections::VecDeque;
use std::io::{self, Write};

use fuzzyloc_core::geometry::{angle_diff, wrap_angle, Pose2};

use fuzzyloc_carmen::{CarmenWriter, LaserConfig};

/// One scan as received.
#[derive(Debug, Clone, PartialEq)]
pub struct RecScan {
    pub stamp_ns: u64,
    pub seq: u64,
    pub start_angle_rad: f64,
    pub increment_rad: f64,
    pub max_range_m: f64,
    /// NaN = no return.
    pub ranges_m: Vec<f32>,
}

/// A stamped pose (odometry: cumulative frame, heading may be unwrapped; truth: world frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stamped {
    pub stamp_ns: u64,
    pub pose: Pose2,
}

/// A pose interpolated at a scan.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AtScan {
    /// Heading wrapped to (−π, π].
    pub pose: Pose2,
    /// Forward and rotational velocity of the samples around the scan (m/s, rad/s).
    pub tv_m_s: f64,
    pub rv_rad_s: f64,
    /// The scan lies outside the samples' time span: the pose is the nearest sample's.
    pub clamped: bool,
}

/// A scan with the poses that belong to it, ready to be written.
#[derive(Debug, Clone, PartialEq)]
pub struct Paired {
    pub scan: RecScan,
    pub odometry: Option<AtScan>,
    pub truth: Option<Pose2>,
}

/// How long samples are waited for and when a truth is believed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairingConfig {
    /// Longest wait of a scan for the odometry and truth after it (receive time, ns).
    pub hold_ns: u64,
    /// Truth samples further apart than this are not interpolated between (ns).
    pub truth_max_gap_ns: u64,
    /// Outside the truth's samples (or across a gap) the nearest one is used within this (ns).
    pub truth_near_ns: u64,
    /// Consecutive truth samples further apart than this (m) are a teleport (a kidnapped
    /// robot): the nearer side is used, never a pose in between.
    pub truth_jump_m: f64,
}

impl Default for PairingConfig {
    fn default() -> Self {
        Self {
            hold_ns: 500_000_000,
            truth_max_gap_ns: 500_000_000,
            truth_near_ns: 100_000_000,
            truth_jump_m: 0.5,
        }
    }
}

/// Time-ordered samples of one stream.
#[derive(Debug, Default)]
struct Timeline {
    samples: VecDeque<Stamped>,
}

/// More samples than this are never kept (a stream whose scans stopped).
const MAX_TIMELINE: usize = 100_000;

impl Timeline {
    fn push(&mut self, s: Stamped) {
        // A sample older than the newest is out of order (a restarted publisher): the streams
        // are monotonic, so it starts over.
        if self.samples.back().is_some_and(|b| s.stamp_ns < b.stamp_ns) {
            self.samples.clear();
        }
        if self.samples.len() >= MAX_TIMELINE {
            self.samples.pop_front();
        }
        self.samples.push_back(s);
    }

    fn covers(&self, t_ns: u64) -> bool {
        self.samples.back().is_some_and(|b| b.stamp_ns >= t_ns)
    }

    /// Forgets the samples no scan at or after `t_ns` can need (keeps the last one before).
    fn trim_before(&mut self, t_ns: u64) {
        while self.samples.len() > 1 && self.samples[1].stamp_ns <= t_ns {
            self.samples.pop_front();
        }
    }

    /// The samples around `t_ns`: (last at or before, first after).
    fn bracket(&self, t_ns: u64) -> (Option<&Stamped>, Option<&Stamped>) {
        let i = self.samples.partition_point(|s| s.stamp_ns <= t_ns);
        (
            i.checked_sub(1).and_then(|j| self.samples.get(j)),
            self.samples.get(i),
        )
    }

    /// Odometry at `t_ns`: linear between the neighbours, clamped to the ends.
    fn odometry_at(&self, t_ns: u64) -> Option<AtScan> {
        let (b, a) = self.bracket(t_ns);
        let velocities = |b: &Stamped, a: &Stamped| {
            let dt_s = (a.stamp_ns - b.stamp_ns) as f64 * 1e-9;
            if dt_s <= 0.0 {
                return (0.0, 0.0);
            }
            let d = b.pose.between(&a.pose);
            (
                d.x_m / dt_s,
                angle_diff(a.pose.heading_rad, b.pose.heading_rad) / dt_s,
            )
        };
        let wrapped = |p: Pose2| Pose2::new(p.x_m, p.y_m, wrap_angle(p.heading_rad));
        match (b, a) {
            (Some(b), Some(a)) => {
                let (tv_m_s, rv_rad_s) = velocities(b, a);
                Some(AtScan {
                    pose: wrapped(lerp(b, a, t_ns)),
                    tv_m_s,
                    rv_rad_s,
                    clamped: false,
                })
            }
            (Some(b), None) => Some(AtScan {
                pose: wrapped(b.pose),
                tv_m_s: 0.0,
                rv_rad_s: 0.0,
                clamped: b.stamp_ns != t_ns,
            }),
            (None, Some(a)) => Some(AtScan {
                pose: wrapped(a.pose),
                tv_m_s: 0.0,
                rv_rad_s: 0.0,
                clamped: true,
            }),
            (None, None) => None,
        }
    }

    /// Truth at `t_ns`: linear between close neighbours, else the nearest one if near.
    fn truth_at(&self, t_ns: u64, c: &PairingConfig) -> Option<Pose2> {
        let near = |s: &Stamped| (s.stamp_ns.abs_diff(t_ns) <= c.truth_near_ns).then_some(s.pose);
        match self.bracket(t_ns) {
            (Some(b), _) if b.stamp_ns == t_ns => Some(b.pose),
            (Some(b), Some(a)) => {
                let jump = (a.pose.x_m - b.pose.x_m).hypot(a.pose.y_m - b.pose.y_m);
                if a.stamp_ns - b.stamp_ns <= c.truth_max_gap_ns && jump <= c.truth_jump_m {
                    let p = lerp(b, a, t_ns);
                    Some(Pose2::new(p.x_m, p.y_m, wrap_angle(p.heading_rad)))
                } else if t_ns - b.stamp_ns <= a.stamp_ns - t_ns {
                    near(b)
                } else {
                    near(a)
                }
            }
            (Some(s), None) | (None, Some(s)) => near(s),
            (None, None) => None,
        }
    }
}

/// `b + (a − b)·f` at `t_ns` between the two samples (heading by its short difference).
fn lerp(b: &Stamped, a: &Stamped, t_ns: u64) -> Pose2 {
    if t_ns <= b.stamp_ns || a.stamp_ns <= b.stamp_ns {
        return b.pose;
    }
    let f = (t_ns - b.stamp_ns) as f64 / (a.stamp_ns - b.stamp_ns) as f64;
    let dh = angle_diff(a.pose.heading_rad, b.pose.heading_rad);
    Pose2::new(
        b.pose.x_m + (a.pose.x_m - b.pose.x_m) * f,
        b.pose.y_m + (a.pose.y_m - b.pose.y_m) * f,
        b.pose.heading_rad + dh * f,
    )
}

/// Holds scans until their odometry and truth are known (see the module docs).
#[derive(Debug, Default)]
pub struct Pairing {
    config: PairingConfig,
    /// Scans with the time they were received.
    pending: VecDeque<(RecScan, u64)>,
    odometry: Timeline,
    truth: Timeline,
}

impl Pairing {
    pub fn new(config: PairingConfig) -> Self {
        Self {
            config,
            ..Self::default()
        }
    }

    /// A scan received at `recv_ns`.
    pub fn push_scan(&mut self, scan: RecScan, recv_ns: u64) {
        self.pending.push_back((scan, recv_ns));
    }

    pub fn push_odometry(&mut self, s: Stamped) {
        self.odometry.push(s);
    }

    pub fn push_truth(&mut self, s: Stamped) {
        self.truth.push(s);
    }

    /// Scans still waiting.
    pub fn pending(&self) -> usize {
        self.pending.len()
    }

    /// The next scan whose poses are known (or that has waited long enough) at `now_ns`;
    /// with `flush`, the next scan whatever it waits for (at the end of a recording).
    pub fn next_ready(&mut self, now_ns: u64, flush: bool) -> Option<Paired> {
        let (scan, recv_ns) = self.pending.front()?;
        let t = scan.stamp_ns;
        let waited = now_ns.saturating_sub(*recv_ns) >= self.config.hold_ns;
        if !(flush || waited || (self.odometry.covers(t) && self.truth.covers(t))) {
            return None;
        }
        let (scan, _) = self.pending.pop_front()?;
        let paired = Paired {
            odometry: self.odometry.odometry_at(t),
            truth: self.truth.truth_at(t, &self.config),
            scan,
        };
        self.odometry.trim_before(t);
        self.truth.trim_before(t);
        Some(paired)
    }
}

/// `robot_frontlaser_*` PARAM lines for the mount, and the recorder's own.
pub fn write_header(w: &mut CarmenWriter, mount: &Pose2, t_s: f64) {
    w.param("robot_frontlaser_offset", &mount.x_m.to_string(), t_s);
    w.param("robot_frontlaser_side_offset", &mount.y_m.to_string(), t_s);
    w.param(
        "robot_frontlaser_angular_offset",
        &mount.heading_rad.to_string(),
        t_s,
    );
}

/// Value of the `fuzzyloc_robot_pose` PARAM: what the laser lines' robot poses are.
pub fn robot_pose_source(p: &Paired) -> &'static str {
    if p.truth.is_some() {
        "truth"
    } else if p.odometry.is_some() {
        "odometry"
    } else {
        "none"
    }
}

/// Appends one paired scan: its `ODOM` line (when there is odometry), then its `ROBOTLASER1`.
/// `ranges` is scratch space.
pub fn write_scan(w: &mut CarmenWriter, p: &Paired, mount: &Pose2, ranges: &mut Vec<f32>) {
    let s = &p.scan;
    let t_s = s.stamp_ns as f64 * 1e-9;
    let (tv, rv) = p.odometry.map_or((0.0, 0.0), |o| (o.tv_m_s, o.rv_rad_s));
    if let Some(o) = &p.odometry {
        w.odom(&o.pose, tv, rv, t_s);
    }
    let robot = p
        .truth
        .or(p.odometry.map(|o| o.pose))
        .unwrap_or(Pose2::IDENTITY);
    let laser = robot.compose(mount);
    ranges.clear();
    ranges.extend(s.ranges_m.iter().map(|&r| {
        if r.is_finite() && r > 0.0 {
            r
        } else {
            s.max_range_m as f32
        }
    }));
    let n = ranges.len();
    let config = LaserConfig {
        laser_type: 0,
        start_angle_rad: s.start_angle_rad,
        fov_rad: s.increment_rad * n.saturating_sub(1) as f64,
        increment_rad: s.increment_rad,
        max_range_m: s.max_range_m,
        accuracy_m: 0.01,
        remission_mode: 0,
    };
    w.robot_laser(&config, ranges, &laser, &robot, (tv, rv), t_s);
}

/// The recording reached its size limit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("the log would exceed its size limit of {limit_bytes} bytes ({written_bytes} written)")]
pub struct SizeLimit {
    pub limit_bytes: u64,
    pub written_bytes: u64,
}

/// Why a write to a [`SizedSink`] failed.
#[derive(Debug, thiserror::Error)]
pub enum SinkError {
    #[error(transparent)]
    Full(#[from] SizeLimit),
    #[error(transparent)]
    Io(#[from] io::Error),
}

/// Counts the bytes that reach the file.
#[derive(Debug)]
struct Counting<W> {
    inner: W,
    bytes: u64,
}

impl<W: Write> Write for Counting<W> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.bytes += n as u64;
        Ok(n)
    }
    fn flush(&mut self) -> io::Result<()> {
        self.inner.flush()
    }
}

#[derive(Debug)]
enum Encoding<W: Write> {
    Plain(Counting<W>),
    Gzip(flate2::write::GzEncoder<Counting<W>>),
}

/// A gzip stream is sync-flushed after this much input, so the bytes on disk are known to
/// within this much (deflate never grows data by more than a few bytes per 16 KiB block).
const GZIP_FLUSH_EVERY_BYTES: u64 = 1 << 20;
/// Bound on what a sync flush and the gzip trailer add (bytes).
const GZIP_OVERHEAD_BYTES: u64 = 64;

/// A plain or gzip output that never grows past `limit_bytes`: a chunk that could push the
/// file over the limit is refused whole ([`SizeLimit`]), so the file always ends with a
/// complete line and, once [`SizedSink::finish`]ed, a complete gzip stream.
#[derive(Debug)]
pub struct SizedSink<W: Write> {
    enc: Encoding<W>,
    limit_bytes: u64,
    /// Input bytes given to the gzip encoder since its last flush.
    unflushed_bytes: u64,
    /// Uncompressed bytes accepted.
    pub text_bytes: u64,
}

impl<W: Write> SizedSink<W> {
    pub fn new(inner: W, gzip: bool, limit_bytes: u64) -> Self {
        let c = Counting { inner, bytes: 0 };
        let enc = if gzip {
            Encoding::Gzip(flate2::write::GzEncoder::new(
                c,
                flate2::Compression::default(),
            ))
        } else {
            Encoding::Plain(c)
        };
        Self {
            enc,
            limit_bytes,
            unflushed_bytes: 0,
            text_bytes: 0,
        }
    }

    /// Bytes that reached the file so far.
    pub fn file_bytes(&self) -> u64 {
        match &self.enc {
            Encoding::Plain(c) => c.bytes,
            Encoding::Gzip(g) => g.get_ref().bytes,
        }
    }

    /// The most the file can hold once everything accepted so far is flushed.
    pub fn bound_bytes(&self) -> u64 {
        match &self.enc {
            Encoding::Plain(c) => c.bytes,
            Encoding::Gzip(g) => {
                let u = self.unflushed_bytes;
                g.get_ref().bytes + u + u / 1000 + GZIP_OVERHEAD_BYTES
            }
        }
    }

    /// Writes `chunk` whole, or refuses it whole when it could push the file over the limit.
    pub fn write_chunk(&mut self, chunk: &[u8]) -> Result<(), SinkError> {
        let n = chunk.len() as u64;
        let growth = match self.enc {
            Encoding::Plain(_) => n,
            Encoding::Gzip(_) => n + n / 1000,
        };
        if self.bound_bytes() + growth > self.limit_bytes {
            return Err(SizeLimit {
                limit_bytes: self.limit_bytes,
                written_bytes: self.file_bytes(),
            }
            .into());
        }
        match &mut self.enc {
            Encoding::Plain(c) => c.write_all(chunk)?,
            Encoding::Gzip(g) => {
                g.write_all(chunk)?;
                self.unflushed_bytes += n;
                if self.unflushed_bytes >= GZIP_FLUSH_EVERY_BYTES {
                    g.flush()?;
                    self.unflushed_bytes = 0;
                }
            }
        }
        self.text_bytes += n;
        Ok(())
    }

    /// Pushes everything accepted so far to the file (a sync flush for gzip).
    pub fn flush(&mut self) -> io::Result<()> {
        match &mut self.enc {
            Encoding::Plain(c) => c.flush(),
            Encoding::Gzip(g) => {
                g.flush()?;
                self.unflushed_bytes = 0;
                Ok(())
            }
        }
    }

    /// Completes the stream (gzip trailer) and returns the inner writer and the file size.
    pub fn finish(self) -> io::Result<(W, u64)> {
        match self.enc {
            Encoding::Plain(mut c) => {
                c.flush()?;
                Ok((c.inner, c.bytes))
            }
            Encoding::Gzip(g) => {
                let mut c = g.finish()?;
                c.flush()?;
                Ok((c.inner, c.bytes))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fuzzyloc_carmen::{CarmenLog, ReadConfig};

    fn scan(seq: u64, stamp_ns: u64) -> RecScan {
        RecScan {
            stamp_ns,
            seq,
            start_angle_rad: -1.0,
            increment_rad: 0.01,
            max_range_m: 8.0,
            ranges_m: vec![1.5, f32::NAN, 2.25],
        }
    }

    fn at(stamp_ns: u64, x_m: f64, heading_rad: f64) -> Stamped {
        Stamped {
            stamp_ns,
            pose: Pose2::new(x_m, 0.0, heading_rad),
        }
    }

    #[test]
    fn a_scan_waits_for_the_odometry_after_it_and_is_interpolated() {
        let mut p = Pairing::new(PairingConfig::default());
        p.push_truth(at(0, 10.0, 0.0));
        p.push_truth(at(200, 10.25, 0.0));
        p.push_odometry(at(0, 0.0, 0.0));
        p.push_scan(scan(1, 100), 1_000);
        assert_eq!(
            p.next_ready(1_000, false),
            None,
            "odometry at 100 not known yet"
        );
        p.push_odometry(at(200_000_000, 2.0, 0.2));
        let r = p.next_ready(1_000, false).unwrap();
        let o = r.odometry.unwrap();
        assert!((o.pose.x_m - 1e-6).abs() < 1e-12 && !o.clamped, "{o:?}");
        // 2 m forward and 0.2 rad in 0.2 s.
        assert!((o.tv_m_s - 10.0).abs() < 1e-9, "{o:?}");
        assert!((o.rv_rad_s - 1.0).abs() < 1e-9);
        assert_eq!(r.truth, Some(Pose2::new(10.125, 0.0, 0.0)));
    }

    #[test]
    fn without_truth_a_scan_is_written_after_the_hold_with_the_odometry_only() {
        let c = PairingConfig::default();
        let mut p = Pairing::new(c);
        p.push_odometry(at(0, 0.0, 0.0));
        p.push_odometry(at(200, 2.0, 0.0));
        p.push_scan(scan(1, 100), 5);
        assert_eq!(p.next_ready(5 + c.hold_ns - 1, false), None);
        let r = p.next_ready(5 + c.hold_ns, false).unwrap();
        assert_eq!(r.truth, None);
        assert_eq!(robot_pose_source(&r), "odometry");
        assert_eq!(r.odometry.unwrap().pose, Pose2::new(1.0, 0.0, 0.0));
    }

    #[test]
    fn a_truth_teleport_is_never_interpolated_across() {
        let c = PairingConfig::default();
        let mut p = Pairing::new(c);
        p.push_truth(at(0, 0.0, 0.0));
        p.push_truth(at(100_000_000, 5.0, 0.0));
        p.push_scan(scan(1, 30_000_000), 0);
        p.push_scan(scan(2, 70_000_000), 0);
        assert_eq!(
            p.next_ready(0, true).unwrap().truth,
            Some(at(0, 0.0, 0.0).pose)
        );
        assert_eq!(
            p.next_ready(0, true).unwrap().truth,
            Some(at(0, 5.0, 0.0).pose)
        );
        assert_eq!(p.next_ready(0, true), None);
    }

    #[test]
    fn paired_scans_read_back_with_their_geometry_poses_and_stamps() {
        let mount = Pose2::new(0.2, -0.05, 0.1);
        let mut w = CarmenWriter::new();
        write_header(&mut w, &mount, 0.0);
        let stamp_ns = 12_345_678_901_234;
        let p = Paired {
            scan: scan(1, stamp_ns),
            odometry: Some(AtScan {
                pose: Pose2::new(1.0, 2.0, 3.0),
                tv_m_s: 0.5,
                rv_rad_s: -0.1,
                clamped: false,
            }),
            truth: Some(Pose2::new(4.0, 5.0, -1.0)),
        };
        write_scan(&mut w, &p, &mount, &mut Vec::new());
        let log = CarmenLog::from_text_bytes(w.as_str().as_bytes(), &ReadConfig::default());
        assert!(log.bad_lines.is_empty(), "{:?}", log.bad_lines);
        let s = &log.scans[0];
        assert_eq!(s.scan.stamp_ns, stamp_ns);
        assert_eq!(s.truth, Some(Pose2::new(4.0, 5.0, -1.0)));
        assert_eq!(s.scan.ranges_m[0], 1.5);
        assert_eq!(s.scan.valid, vec![true, false, true]);
        assert_eq!((s.scan.start_angle_rad, s.scan.increment_rad), (-1.0, 0.01));
        assert_eq!(log.odometry[0].pose, Pose2::new(1.0, 2.0, 3.0));
        let m = log.laser_mount;
        assert!((m.x_m - 0.2).abs() < 1e-12 && (m.y_m + 0.05).abs() < 1e-12);
        assert!((m.heading_rad - 0.1).abs() < 1e-12);
    }

    #[test]
    fn the_sink_refuses_a_chunk_that_would_pass_the_limit_and_stays_readable() {
        for gzip in [false, true] {
            let line = b"ODOM 1 2 3 0 0 0 1 h 1\n";
            let mut sink = SizedSink::new(Vec::new(), gzip, 1_000);
            let mut accepted = 0;
            let err = loop {
                match sink.write_chunk(line) {
                    Ok(()) => accepted += 1,
                    Err(e) => break e,
                }
            };
            assert!(matches!(
                err,
                SinkError::Full(SizeLimit {
                    limit_bytes: 1_000,
                    ..
                })
            ));
            let (bytes, n) = sink.finish().unwrap();
            assert!(n <= 1_000 && n == bytes.len() as u64, "{n}");
            let log = CarmenLog::from_bytes(&bytes, "t", &ReadConfig::default()).unwrap();
            assert_eq!(log.odometry.len(), accepted, "gzip {gzip}");
            assert!(accepted > 10);
        }
    }
}
