//! The scorer: compares every published pose with the simulator's ground truth at the scan's
//! acquisition time and turns the run into the report's metrics.
//!
//! It is pure (no IPC, no clock): the live subscriber ([`super::live`]) feeds it records with
//! the stamps the processes published, so it is tested with synthetic runs.
//!
//! Scoring is `fuzzyloc_score`'s, `fuzzyloc eval`'s too (errors, box, 2σ, convergence,
//! quantiles); this module adds what is particular to a live run:
//! - the error of an estimate is measured against the truth *interpolated at the scan's stamp*
//!   (truth samples arrive once per emitted scan; across a teleport the nearer side is used,
//!   never a blend of the two places);
//! - convergence from ignorance is the first converged estimate before any teleport;
//!   `converged_after_scans` counts estimates from the first one (1 = the first scan already
//!   converged), `converged_after_m` is the true path length travelled until that scan;
//! - errors, heading errors, the truth-in-box ratio and the 2σ shares are taken over the
//!   estimates from the convergence on, except the recovery windows after a kidnap (teleport →
//!   recovery, or the rest of the run when it never recovers) which are reported separately;
//! - cycle times and end-to-end latencies are taken over all estimates.

use fuzzyloc_core::covariance::PoseCovariance;
use fuzzyloc_core::geometry::{angle_diff, Pose2};
use fuzzyloc_score::{position_error_m, PoseBox, PoseScore};

use super::stats::{self, MedianP95Max, MedianP99, MedianP99Max};

/// One ground-truth sample (the `Truth` message).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthRecord {
    /// True acquisition time of the scan this sample belongs to, ns (the processes' shared clock).
    pub stamp_ns: u64,
    pub pose: Pose2,
    /// The emulator's sequence number of the sample (gaps: samples the scorer missed).
    pub seq: u64,
    /// The scan taken at this pose (its mirror count), 0 when the sample is not tied to a scan
    /// (a kidnap's).
    pub scan_seq: u64,
}

/// One published estimate (the `PoseEstimate` message), with the time the scorer received it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimateRecord {
    /// Sequence number of the pose message (to count the scorer's own losses).
    pub seq: u64,
    /// Stamp of the scan this estimate is for, ns.
    pub scan_stamp_ns: u64,
    /// When the scorer took it from shared memory, ns (same clock).
    pub recv_ns: u64,
    pub pose: Pose2,
    pub box_min_x_m: f64,
    pub box_min_y_m: f64,
    pub box_max_x_m: f64,
    pub box_max_y_m: f64,
    pub localized: bool,
    pub reliability: f64,
    /// The daemon's own measure of the localization cycle, ms.
    pub cycle_ms: f64,
    /// When the daemon published the pose (monotonic ns), and its whole per-scan processing
    /// (take the scan out of shared memory → publish), ms.
    pub publish_ns: u64,
    pub processing_ms: f64,
    /// Diagnostics of the cycle: segments extracted / in the LPS / observed, `POSE_FLAG_*`.
    pub n_segments: [u32; 3],
    pub flags: u32,
    /// The published covariance over (x, y, yaw), row-major (`PoseEstimateV2::covariance`).
    pub covariance: [f64; 9],
}

impl EstimateRecord {
    /// Whether the true pose `t` is inside the 2σ ellipse (position) and within 2σ (heading).
    pub fn within_2sigma(&self, t: &Pose2) -> (bool, bool) {
        fuzzyloc_score::within_2sigma(&self.pose, &self.pose_covariance(), t)
    }

    pub fn pose_box(&self) -> PoseBox {
        PoseBox {
            min_x_m: self.box_min_x_m,
            min_y_m: self.box_min_y_m,
            max_x_m: self.box_max_x_m,
            max_y_m: self.box_max_y_m,
        }
    }

    pub fn pose_covariance(&self) -> PoseCovariance {
        PoseCovariance::from_row_major(&self.covariance)
    }
}

/// A time window (truth clock, ns) during which a fault was injected.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultWindow {
    pub label: &'static str,
    pub start_ns: u64,
    pub end_ns: u64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScoreConfig {
    /// Position error under which a `localized` estimate counts as converged
    /// ([`fuzzyloc_score::CONVERGED_ERROR_M`]).
    pub converged_error_m: f64,
    /// A truth step larger than this between consecutive samples is a teleport (kidnap).
    pub teleport_jump_m: f64,
    /// ... or a heading step larger than this.
    pub teleport_jump_rad: f64,
    /// Truth is interpolated across gaps up to this long; beyond, only a sample within
    /// `max_truth_gap_ns / 4` of the stamp is used.
    pub max_truth_gap_ns: u64,
    /// Estimates this long after the end of a fault still count as "during" the fault.
    pub fault_settle_ns: u64,
}

impl Default for ScoreConfig {
    fn default() -> Self {
        Self {
            converged_error_m: fuzzyloc_score::CONVERGED_ERROR_M,
            teleport_jump_m: 0.5,
            teleport_jump_rad: 0.6,
            max_truth_gap_ns: 3_000_000_000,
            fault_settle_ns: 2_000_000_000,
        }
    }
}

/// Where an estimate falls in the run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Before the first convergence.
    Converging,
    /// Scored: after convergence, outside kidnap recovery windows.
    Tracking,
    /// Between a teleport and the recovery.
    Kidnapped,
}

/// One estimate with its error (a point of the error-over-time figure).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScoredEstimate {
    pub estimate: EstimateRecord,
    /// Truth at the scan's stamp; `None` when no truth covers that time.
    pub truth: Option<Pose2>,
    /// Seconds since the first truth sample.
    pub t_s: f64,
    /// The estimate against the truth (NaN errors and no hits when no truth covers it).
    pub score: PoseScore,
    pub phase: Phase,
    /// Inside (or within the settle time after) a fault window.
    pub in_fault: bool,
}

/// What happened after one teleport.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KidnapOutcome {
    pub stamp_ns: u64,
    /// Estimates from the teleport until the first one not `localized` (1 = the first).
    pub localized_dropped_after_scans: Option<usize>,
    /// Estimates from the teleport until the first converged one (localized, error < 0.3 m).
    pub recovered_after_scans: Option<usize>,
}

/// Errors during and after the fault windows (the faults scenario).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultPhases {
    pub during_position_error_m: Option<MedianP95Max>,
    pub during_heading_error_deg: Option<MedianP95Max>,
    pub during_scans: usize,
    pub during_not_localized_scans: usize,
    pub after_position_error_m: Option<MedianP95Max>,
    pub after_heading_error_deg: Option<MedianP95Max>,
    pub after_scans: usize,
}

/// The scorer's result.
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    pub series: Vec<ScoredEstimate>,
    /// Truth trajectory (for the figures), in time order.
    pub truth: Vec<TruthRecord>,
    pub scans: usize,
    pub converged_after_scans: Option<usize>,
    pub converged_after_m: Option<f64>,
    pub position_error_m: Option<MedianP95Max>,
    pub heading_error_deg: Option<MedianP95Max>,
    pub truth_in_box_ratio: Option<f64>,
    /// Shares of the scored estimates inside the 2σ ellipse / within the heading's 2σ.
    pub truth_in_2sigma_ratio: Option<f64>,
    pub heading_in_2sigma_ratio: Option<f64>,
    pub cycle_ms: Option<MedianP99Max>,
    pub end_to_end_ms: Option<MedianP99>,
    pub kidnaps: Vec<KidnapOutcome>,
    pub faults: Option<FaultPhases>,
    /// Estimates with no truth to compare with (not scored).
    pub estimates_without_truth: usize,
    /// Pose messages the scorer itself missed (gaps in their sequence numbers).
    pub poses_missed_by_scorer: u64,
    /// Scans the emulator emitted: its truth samples of scans, plus those the scorer missed
    /// ([`scans_emitted`]).
    pub scans_emitted: u64,
    /// Truth samples the scorer missed (gaps in their sequence numbers).
    pub truth_missed_by_scorer: u64,
    pub path_length_m: f64,
}

/// Accumulates truth and estimates during a run.
#[derive(Debug, Default, Clone)]
pub struct Scorer {
    truth: Vec<TruthRecord>,
    estimates: Vec<EstimateRecord>,
}

impl Scorer {
    pub fn new() -> Self {
        Self::default()
    }
    pub fn push_truth(&mut self, t: TruthRecord) {
        self.truth.push(t);
    }
    pub fn push_estimate(&mut self, e: EstimateRecord) {
        self.estimates.push(e);
    }
    pub fn n_truth(&self) -> usize {
        self.truth.len()
    }
    pub fn n_estimates(&self) -> usize {
        self.estimates.len()
    }
    pub fn last_estimate(&self) -> Option<&EstimateRecord> {
        self.estimates.last()
    }
    pub fn first_truth_stamp_ns(&self) -> Option<u64> {
        self.truth.iter().map(|t| t.stamp_ns).min()
    }

    /// The estimate with pose sequence number `seq`.
    pub fn estimate_by_seq(&self, seq: u64) -> Option<EstimateRecord> {
        self.estimates.iter().rev().find(|e| e.seq == seq).copied()
    }
    /// The estimate for the scan stamped `stamp_ns`.
    pub fn estimate_by_stamp(&self, stamp_ns: u64) -> Option<EstimateRecord> {
        self.estimates
            .iter()
            .rev()
            .find(|e| e.scan_stamp_ns == stamp_ns)
            .copied()
    }
    /// Truth at a stamp (see [`truth_at`]).
    pub fn truth_at(&self, stamp_ns: u64, cfg: &ScoreConfig) -> Option<Pose2> {
        let mut truth = self.truth.clone();
        truth.sort_by_key(|t| t.stamp_ns);
        truth_at(&truth, stamp_ns, cfg)
    }

    /// Position error of the latest estimate (for the progress line).
    pub fn latest_error_m(&self, cfg: &ScoreConfig) -> Option<f64> {
        let e = self.estimates.last()?;
        let mut truth = self.truth.clone();
        truth.sort_by_key(|t| t.stamp_ns);
        let t = truth_at(&truth, e.scan_stamp_ns, cfg)?;
        Some(position_error_m(&e.pose, &t))
    }

    pub fn evaluate(&self, cfg: &ScoreConfig, faults: &[FaultWindow]) -> Evaluation {
        let mut truth = self.truth.clone();
        truth.sort_by_key(|t| t.stamp_ns);
        truth.dedup_by_key(|t| (t.stamp_ns, t.scan_seq));
        let mut estimates = self.estimates.clone();
        estimates.sort_by_key(|e| e.scan_stamp_ns);

        let t0 = truth.first().map(|t| t.stamp_ns).unwrap_or(0);
        let teleports = teleport_stamps(&truth, cfg);
        let path_cum = cumulative_path(&truth, cfg);

        let mut series: Vec<ScoredEstimate> = estimates
            .iter()
            .map(|e| score_estimate(e, &truth, t0, faults, cfg))
            .collect();

        // Convergence from ignorance (before any teleport).
        let first_teleport = teleports.first().copied().unwrap_or(u64::MAX);
        let converged_idx = series
            .iter()
            .position(|s| s.estimate.scan_stamp_ns < first_teleport && is_converged(s, cfg));
        let (kidnaps, windows) = kidnap_outcomes(&series, &teleports, cfg);
        if let Some(ci) = converged_idx {
            assign_phases(&mut series[ci..], &windows);
        }

        let tracked = fuzzyloc_score::tracking_stats(
            series
                .iter()
                .filter(|s| s.phase == Phase::Tracking && s.truth.is_some())
                .map(|s| s.score),
        );
        let cycle: Vec<f64> = series.iter().map(|s| s.estimate.cycle_ms).collect();
        let e2e: Vec<f64> = series
            .iter()
            .map(|s| (s.estimate.recv_ns as f64 - s.estimate.scan_stamp_ns as f64) * 1e-6)
            .collect();

        let truth_missed = truth_missed(&truth);
        let converged_after_m = converged_idx
            .map(|i| path_length_until(&truth, &path_cum, series[i].estimate.scan_stamp_ns));

        Evaluation {
            scans: series.len(),
            converged_after_scans: converged_idx.map(|i| i + 1),
            converged_after_m,
            position_error_m: tracked.position_error_m,
            heading_error_deg: tracked.heading_error_deg,
            truth_in_box_ratio: tracked.truth_in_box_ratio,
            truth_in_2sigma_ratio: tracked.truth_in_2sigma_ratio,
            heading_in_2sigma_ratio: tracked.heading_in_2sigma_ratio,
            cycle_ms: stats::median_p99_max(&cycle),
            end_to_end_ms: stats::median_p99(&e2e),
            kidnaps,
            faults: fault_phases(&series, faults, cfg),
            estimates_without_truth: series.iter().filter(|s| s.truth.is_none()).count(),
            poses_missed_by_scorer: poses_missed(&estimates),
            scans_emitted: scans_emitted(&truth, truth_missed),
            truth_missed_by_scorer: truth_missed,
            path_length_m: path_cum.last().copied().unwrap_or(0.0),
            series,
            truth,
        }
    }
}

/// One estimate against the time-sorted truth (first sample at `t0`): its errors, whether the
/// truth is in its box and 2σ ellipse, and whether it falls in a fault window. Its phase is
/// set later ([`assign_phases`]).
fn score_estimate(
    e: &EstimateRecord,
    truth: &[TruthRecord],
    t0: u64,
    faults: &[FaultWindow],
    cfg: &ScoreConfig,
) -> ScoredEstimate {
    let truth_pose = truth_at(truth, e.scan_stamp_ns, cfg);
    let score = match truth_pose {
        Some(t) => fuzzyloc_score::score_pose(&e.pose, &e.pose_box(), &e.pose_covariance(), &t),
        None => PoseScore {
            position_error_m: f64::NAN,
            heading_error_deg: f64::NAN,
            truth_in_box: false,
            truth_in_2sigma: false,
            heading_in_2sigma: false,
        },
    };
    let in_fault = faults.iter().any(|w| {
        e.scan_stamp_ns >= w.start_ns
            && e.scan_stamp_ns <= w.end_ns.saturating_add(cfg.fault_settle_ns)
    });
    ScoredEstimate {
        estimate: *e,
        truth: truth_pose,
        t_s: (e.scan_stamp_ns as f64 - t0 as f64) * 1e-9,
        score,
        phase: Phase::Converging,
        in_fault,
    }
}

/// A `localized` estimate within [`ScoreConfig::converged_error_m`] of the truth.
fn is_converged(s: &ScoredEstimate, cfg: &ScoreConfig) -> bool {
    fuzzyloc_score::is_converged(
        s.estimate.localized,
        s.score.position_error_m,
        cfg.converged_error_m,
    )
}

/// Per teleport: what happened after it, and its recovery window (from the teleport to the
/// first converged estimate, open-ended when there is none).
fn kidnap_outcomes(
    series: &[ScoredEstimate],
    teleports: &[u64],
    cfg: &ScoreConfig,
) -> (Vec<KidnapOutcome>, Vec<(u64, u64)>) {
    let mut kidnaps = Vec::new();
    let mut windows: Vec<(u64, u64)> = Vec::new();
    for &k in teleports {
        let after: Vec<&ScoredEstimate> = series
            .iter()
            .filter(|s| s.estimate.scan_stamp_ns >= k)
            .collect();
        let dropped = after
            .iter()
            .position(|s| !s.estimate.localized)
            .map(|i| i + 1);
        let recovered_i = after.iter().position(|s| is_converged(s, cfg));
        let end = recovered_i
            .map(|i| after[i].estimate.scan_stamp_ns)
            .unwrap_or(u64::MAX);
        windows.push((k, end));
        kidnaps.push(KidnapOutcome {
            stamp_ns: k,
            localized_dropped_after_scans: dropped,
            recovered_after_scans: recovered_i.map(|i| i + 1),
        });
    }
    (kidnaps, windows)
}

/// Marks the estimates from the first convergence on: kidnapped inside a recovery window,
/// tracking outside.
fn assign_phases(since_converged: &mut [ScoredEstimate], windows: &[(u64, u64)]) {
    for s in since_converged {
        let st = s.estimate.scan_stamp_ns;
        s.phase = if windows.iter().any(|&(a, b)| st >= a && st < b) {
            Phase::Kidnapped
        } else {
            Phase::Tracking
        };
    }
}

/// The errors of the converged estimates during the fault windows and after the last one has
/// settled; `None` without fault windows.
fn fault_phases(
    series: &[ScoredEstimate],
    faults: &[FaultWindow],
    cfg: &ScoreConfig,
) -> Option<FaultPhases> {
    if faults.is_empty() {
        return None;
    }
    let last_end = faults.iter().map(|w| w.end_ns).max().unwrap_or(0);
    let tracked_or_lost = |s: &&ScoredEstimate| s.phase != Phase::Converging;
    let during: Vec<&ScoredEstimate> = series
        .iter()
        .filter(|s| s.in_fault)
        .filter(tracked_or_lost)
        .collect();
    let after: Vec<&ScoredEstimate> = series
        .iter()
        .filter(|s| {
            !s.in_fault && s.estimate.scan_stamp_ns > last_end.saturating_add(cfg.fault_settle_ns)
        })
        .filter(tracked_or_lost)
        .collect();
    let errs = |v: &[&ScoredEstimate]| {
        (
            stats::median_p95_max(
                &v.iter()
                    .map(|s| s.score.position_error_m)
                    .collect::<Vec<_>>(),
            ),
            stats::median_p95_max(
                &v.iter()
                    .map(|s| s.score.heading_error_deg)
                    .collect::<Vec<_>>(),
            ),
        )
    };
    let (dp, dh) = errs(&during);
    let (ap, ah) = errs(&after);
    Some(FaultPhases {
        during_position_error_m: dp,
        during_heading_error_deg: dh,
        during_scans: during.len(),
        during_not_localized_scans: during.iter().filter(|s| !s.estimate.localized).count(),
        after_position_error_m: ap,
        after_heading_error_deg: ah,
        after_scans: after.len(),
    })
}

/// Pose messages missing between the first and the last sequence number received.
fn poses_missed(estimates: &[EstimateRecord]) -> u64 {
    seq_gaps(estimates.iter().map(|e| e.seq))
}

/// Truth samples missing between the first and the last sequence number received.
fn truth_missed(truth: &[TruthRecord]) -> u64 {
    seq_gaps(truth.iter().map(|t| t.seq))
}

/// Sequence numbers missing between the smallest and the largest of `seqs` (repeats count once).
fn seq_gaps(seqs: impl Iterator<Item = u64>) -> u64 {
    let mut seqs: Vec<u64> = seqs.collect();
    seqs.sort_unstable();
    seqs.dedup();
    match (seqs.first(), seqs.last()) {
        (Some(a), Some(b)) => (b - a + 1) - seqs.len() as u64,
        _ => 0,
    }
}

/// The scans the emulator emitted: one truth sample per scan telegram it put on the wire, by
/// count, not by time. The emulator ends a run only once the hw process has read every byte
/// it sent, so this is also what the hw process received; no cut-off applies. Samples not tied
/// to a scan (a kidnap's, `scan_seq` 0) do not count; `missed` samples the scorer lost from
/// its subscription do, as scans (the bench turns the periodic truth samples off, so only a
/// kidnap's missed sample would be counted wrongly). Scans of an unplugged laser count too:
/// the LMS scanned them and the robot lost them, so the hw process must count them
/// (fuzzyloc-hw counts gaps in the scan timing as missed scans).
fn scans_emitted(truth: &[TruthRecord], missed: u64) -> u64 {
    truth.iter().filter(|t| t.scan_seq != 0).count() as u64 + missed
}

fn is_jump(a: &TruthRecord, b: &TruthRecord, cfg: &ScoreConfig) -> bool {
    position_error_m(&a.pose, &b.pose) > cfg.teleport_jump_m
        || angle_diff(a.pose.heading_rad, b.pose.heading_rad).abs() > cfg.teleport_jump_rad
}

/// Stamps of the first truth sample after each teleport.
pub fn teleport_stamps(truth: &[TruthRecord], cfg: &ScoreConfig) -> Vec<u64> {
    truth
        .windows(2)
        .filter(|w| is_jump(&w[0], &w[1], cfg))
        .map(|w| w[1].stamp_ns)
        .collect()
}

/// Cumulative true path length at each truth sample, not counting teleports.
fn cumulative_path(truth: &[TruthRecord], cfg: &ScoreConfig) -> Vec<f64> {
    let mut acc = 0.0;
    let mut out = Vec::with_capacity(truth.len());
    for (i, t) in truth.iter().enumerate() {
        if i > 0 && !is_jump(&truth[i - 1], t, cfg) {
            acc += position_error_m(&truth[i - 1].pose, &t.pose);
        }
        out.push(acc);
    }
    out
}

fn path_length_until(truth: &[TruthRecord], cum: &[f64], stamp_ns: u64) -> f64 {
    let i = truth.partition_point(|t| t.stamp_ns <= stamp_ns);
    if i == 0 {
        0.0
    } else {
        cum[i - 1]
    }
}

/// Truth at `stamp_ns` from time-sorted samples: linear interpolation between the neighbours
/// (never across a teleport: then the nearer side), `None` outside the covered time.
pub fn truth_at(truth: &[TruthRecord], stamp_ns: u64, cfg: &ScoreConfig) -> Option<Pose2> {
    let near = cfg.max_truth_gap_ns / 4;
    let i = truth.partition_point(|t| t.stamp_ns < stamp_ns);
    let after = truth.get(i);
    let before = i.checked_sub(1).and_then(|j| truth.get(j));
    match (before, after) {
        (_, Some(a)) if a.stamp_ns == stamp_ns => Some(a.pose),
        (Some(b), Some(a)) => {
            let gap = a.stamp_ns - b.stamp_ns;
            if gap <= cfg.max_truth_gap_ns && !is_jump(b, a, cfg) {
                let f = (stamp_ns - b.stamp_ns) as f64 / gap as f64;
                let dh = angle_diff(a.pose.heading_rad, b.pose.heading_rad);
                Some(Pose2::new(
                    b.pose.x_m + (a.pose.x_m - b.pose.x_m) * f,
                    b.pose.y_m + (a.pose.y_m - b.pose.y_m) * f,
                    fuzzyloc_core::geometry::wrap_angle(b.pose.heading_rad + dh * f),
                ))
            } else {
                let (db, da) = (stamp_ns - b.stamp_ns, a.stamp_ns - stamp_ns);
                let (d, p) = if db <= da { (db, b.pose) } else { (da, a.pose) };
                (d <= near).then_some(p)
            }
        }
        (Some(b), None) => (stamp_ns - b.stamp_ns <= near).then_some(b.pose),
        (None, Some(a)) => (a.stamp_ns - stamp_ns <= near).then_some(a.pose),
        (None, None) => None,
    }
}

#[cfg(test)]
pub(crate) mod synthetic {
    //! Synthetic runs: a robot on a straight line at 0.4 m/s, scans at 20 Hz, an estimator with a
    //! known error profile.
    use super::*;

    pub const DT_NS: u64 = 50_000_000;

    pub fn truth_line(n: usize, t0_ns: u64) -> Vec<TruthRecord> {
        (0..n)
            .map(|i| TruthRecord {
                stamp_ns: t0_ns + i as u64 * DT_NS,
                pose: Pose2::new(1.0 + 0.02 * i as f64, 2.0, 0.0),
                seq: i as u64 + 1,
                scan_seq: i as u64 + 1,
            })
            .collect()
    }

    pub fn estimate(
        i: u64,
        stamp_ns: u64,
        pose: Pose2,
        localized: bool,
        half_box: f64,
    ) -> EstimateRecord {
        EstimateRecord {
            seq: i,
            scan_stamp_ns: stamp_ns,
            recv_ns: stamp_ns + 2_000_000,
            pose,
            box_min_x_m: pose.x_m - half_box,
            box_min_y_m: pose.y_m - half_box,
            box_max_x_m: pose.x_m + half_box,
            box_max_y_m: pose.y_m + half_box,
            localized,
            reliability: if localized { 0.9 } else { 0.1 },
            cycle_ms: 0.5 + 0.001 * i as f64,
            publish_ns: stamp_ns + 1_900_000,
            processing_ms: 0.6,
            n_segments: [5, 7, 4],
            flags: 0,
            // 1σ of half the box along x and y (the 2σ ellipse touches the box), 0.05 rad.
            covariance: [
                0.25 * half_box * half_box,
                0.0,
                0.0,
                0.0,
                0.25 * half_box * half_box,
                0.0,
                0.0,
                0.0,
                0.0025,
            ],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::synthetic::*;
    use super::*;

    fn run_line(error_of: impl Fn(usize) -> (f64, bool)) -> Evaluation {
        let truth = truth_line(100, 1_000_000_000);
        let mut s = Scorer::new();
        for t in &truth {
            s.push_truth(*t);
        }
        for (i, t) in truth.iter().enumerate() {
            let (err, loc) = error_of(i);
            // Stamp between two truth samples: the scorer must interpolate.
            let stamp = t.stamp_ns + DT_NS / 2;
            let tp = truth_at(&truth, stamp, &ScoreConfig::default()).unwrap();
            let p = Pose2::new(tp.x_m, tp.y_m + err, tp.heading_rad + err);
            s.push_estimate(estimate(i as u64, stamp, p, loc, 0.15));
        }
        s.evaluate(&ScoreConfig::default(), &[])
    }

    /// The 2σ shares count the scored estimates (from convergence on) whose
    /// truth lies inside the ellipse, with the boundary cases on either side.
    #[test]
    fn two_sigma_shares_count_the_converged_scans_inside_the_ellipse() {
        // Box half 0.15 m → σ 0.075 m, 2σ 0.15 m; heading σ 0.05 rad, 2σ 0.1 rad. Errors are
        // applied to y and to the heading (run_line): 0.05 is inside both, 0.12 inside the
        // ellipse and outside the heading's 2σ, 0.2 outside both.
        let ev = run_line(|i| match i {
            0..=9 => (3.0, false), // not converged: not counted
            10..=69 => (0.05, true),
            70..=84 => (0.12, true),
            _ => (0.2, true),
        });
        assert_eq!(ev.converged_after_scans, Some(11));
        // 90 scored: 75 inside the ellipse, 60 inside the heading's 2σ.
        assert!((ev.truth_in_2sigma_ratio.unwrap() - 75.0 / 90.0).abs() < 1e-12);
        assert!((ev.heading_in_2sigma_ratio.unwrap() - 60.0 / 90.0).abs() < 1e-12);
        let s = &ev.series[80];
        assert!(s.score.truth_in_2sigma && !s.score.heading_in_2sigma);
        // A covariance along a diagonal: the same error is in or out depending on direction.
        let mut e = estimate(0, 0, Pose2::IDENTITY, true, 0.1);
        e.covariance = [1.0, 0.99, 0.0, 0.99, 1.0, 0.0, 0.0, 0.0, 0.01];
        assert!(e.within_2sigma(&Pose2::new(1.0, 1.0, 0.0)).0);
        assert!(!e.within_2sigma(&Pose2::new(1.0, -1.0, 0.0)).0);
        // Not converged at all: no share.
        let ev = run_line(|_| (3.0, false));
        assert_eq!(ev.truth_in_2sigma_ratio, None);
    }

    #[test]
    fn interpolates_truth_between_samples() {
        let truth = truth_line(3, 0);
        let p = truth_at(&truth, DT_NS / 4, &ScoreConfig::default()).unwrap();
        assert!((p.x_m - 1.005).abs() < 1e-12);
        assert!(truth_at(&truth, 10 * DT_NS + 2_000_000_000, &ScoreConfig::default()).is_none());
    }

    #[test]
    fn convergence_after_the_first_localized_close_estimate() {
        // Lost (2 m off) for 4 scans, localized but 0.5 m off at scan 5, then 0.05 m off.
        let ev = run_line(|i| match i {
            0..=3 => (2.0, false),
            4 => (0.5, true),
            _ => (0.05, true),
        });
        assert_eq!(ev.scans, 100);
        assert_eq!(ev.converged_after_scans, Some(6));
        // The 6th estimate is at 5.5 sample periods: 5.5 × 0.02 m, but path length counts
        // whole truth samples up to the stamp (5 × 0.02 m).
        assert!((ev.converged_after_m.unwrap() - 0.10).abs() < 1e-9);
        let pe = ev.position_error_m.unwrap();
        assert!((pe.median - 0.05).abs() < 1e-9 && (pe.max - 0.05).abs() < 1e-9);
        let he = ev.heading_error_deg.unwrap();
        assert!((he.p95 - 0.05f64.to_degrees()).abs() < 1e-6);
        assert_eq!(ev.truth_in_box_ratio, Some(1.0));
        let c = ev.cycle_ms.unwrap();
        assert!((c.max - 0.599).abs() < 1e-9);
        let l = ev.end_to_end_ms.unwrap();
        assert!((l.median - 2.0).abs() < 1e-9);
        assert_eq!(ev.poses_missed_by_scorer, 0);
        assert_eq!(ev.scans_emitted, 100);
        assert_eq!(ev.truth_missed_by_scorer, 0);
        assert!((ev.path_length_m - 1.98).abs() < 1e-9);
    }

    /// Emitted scans are counted by the emulator's truth samples, not by time: every scan's
    /// sample, the last ones too; samples the scorer's subscription missed (gaps in their
    /// sequence numbers) count as scans; a kidnap's sample (not tied to a scan) does not.
    #[test]
    fn emitted_scans_are_the_scan_truth_samples_by_sequence() {
        let mut truth = truth_line(100, 0);
        let kidnap = TruthRecord {
            stamp_ns: 60 * DT_NS - 1,
            pose: Pose2::new(5.0, 5.0, 1.0),
            seq: 0,
            scan_seq: 0,
        };
        truth.insert(60, kidnap);
        for (k, t) in truth.iter_mut().enumerate() {
            t.seq = k as u64 + 1;
        }
        let mut s = Scorer::new();
        // The scorer missed the samples of scans 21-23 (sequence numbers 21-23).
        for t in truth.iter().filter(|t| !(21..=23).contains(&t.seq)) {
            s.push_truth(*t);
            s.push_estimate(estimate(t.seq, t.stamp_ns, t.pose, true, 0.1));
        }
        let ev = s.evaluate(&ScoreConfig::default(), &[]);
        // 97 scan samples received + 3 missed; the kidnap's sample is no scan.
        assert_eq!(ev.truth_missed_by_scorer, 3);
        assert_eq!(ev.scans_emitted, 100);
        assert_eq!(ev.truth.len(), 98);
    }

    #[test]
    fn truth_outside_the_box_counts() {
        // Error 0.2 m with a ±0.15 m box: truth outside on every 4th scan.
        let ev = run_line(|i| (if i % 4 == 0 { 0.2 } else { 0.05 }, true));
        assert_eq!(ev.converged_after_scans, Some(1));
        assert_eq!(ev.truth_in_box_ratio, Some(0.75));
    }

    #[test]
    fn never_converged_has_no_error_statistics() {
        let ev = run_line(|_| (1.0, true));
        assert_eq!(ev.converged_after_scans, None);
        assert_eq!(ev.position_error_m, None);
        assert_eq!(ev.truth_in_box_ratio, None);
        assert!(ev.cycle_ms.is_some());
    }

    #[test]
    fn kidnap_drop_and_recovery_are_counted_and_excluded() {
        let mut truth = truth_line(100, 0);
        // Teleport at sample 50: 3 m away.
        for t in truth.iter_mut().skip(50) {
            t.pose.y_m += 3.0;
        }
        let mut s = Scorer::new();
        for t in &truth {
            s.push_truth(*t);
        }
        let old_y = 2.0;
        for (i, t) in truth.iter().enumerate() {
            let (y, loc) = match i {
                0..=49 => (t.pose.y_m + 0.02, true),
                50..=51 => (old_y, true),  // still believes the old place
                52..=59 => (old_y, false), // lost
                _ => (t.pose.y_m - 0.03, true),
            };
            let p = Pose2::new(t.pose.x_m, y, 0.0);
            s.push_estimate(estimate(i as u64, t.stamp_ns, p, loc, 0.1));
        }
        let ev = s.evaluate(&ScoreConfig::default(), &[]);
        assert_eq!(ev.kidnaps.len(), 1);
        let k = ev.kidnaps[0];
        assert_eq!(k.stamp_ns, 50 * DT_NS);
        assert_eq!(k.localized_dropped_after_scans, Some(3));
        assert_eq!(k.recovered_after_scans, Some(11));
        // The recovery window is excluded from the error statistics.
        let pe = ev.position_error_m.unwrap();
        assert!((pe.max - 0.03).abs() < 1e-9);
        assert_eq!(
            ev.series
                .iter()
                .filter(|s| s.phase == Phase::Kidnapped)
                .count(),
            10
        );
        // The teleport step does not count as travelled distance (98 steps of 0.02 m).
        assert!((ev.path_length_m - 1.96).abs() < 1e-9);
    }

    #[test]
    fn missed_poses_and_fault_phases() {
        let truth = truth_line(100, 0);
        let mut s = Scorer::new();
        for t in &truth {
            s.push_truth(*t);
        }
        for (i, t) in truth.iter().enumerate() {
            if i == 10 || i == 11 {
                continue; // the scorer missed two pose messages
            }
            let in_outage = (40..50).contains(&i);
            let err = if in_outage { 0.12 } else { 0.03 };
            let p = Pose2::new(t.pose.x_m + err, t.pose.y_m, 0.0);
            s.push_estimate(estimate(i as u64, t.stamp_ns, p, !in_outage, 0.2));
        }
        let w = FaultWindow {
            label: "laser unplug",
            start_ns: 40 * DT_NS,
            end_ns: 49 * DT_NS,
        };
        let cfg = ScoreConfig {
            fault_settle_ns: 0,
            ..ScoreConfig::default()
        };
        let ev = s.evaluate(&cfg, &[w]);
        assert_eq!(ev.poses_missed_by_scorer, 2);
        // The 10 scans of the unplugged laser were emitted (and lost on the way).
        assert_eq!(ev.scans_emitted, 100);
        let f = ev.faults.unwrap();
        assert_eq!(f.during_scans, 10);
        assert_eq!(f.during_not_localized_scans, 10);
        assert!((f.during_position_error_m.unwrap().max - 0.12).abs() < 1e-9);
        assert_eq!(f.after_scans, 50);
        assert!((f.after_position_error_m.unwrap().max - 0.03).abs() < 1e-9);
    }
}
