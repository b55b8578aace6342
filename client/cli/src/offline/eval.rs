//! Offline evaluation on a CARMEN log: the log's scans go straight through
//! `fuzzyloc_core::Localizer` (no IPC), odometry between consecutive evaluated scans is either
//! the log's derived odometry or synthetic (true increments + [`SkidSteerNoise`]), and every
//! estimate is scored against the log's ground truth.
//!
//! Scoring is `fuzzyloc_score`'s, the bench's too (errors, box, 2σ, convergence, confident
//! wrong, quantiles); this module adds what is particular to a log:
//! - `converged_after_scans` counts estimates from the run's first one (1 = the first scan
//!   already converged); `converged_after_m` is the true path length until then;
//! - position/heading errors, the truth-in-box ratio and the 2σ shares are taken from the
//!   convergence on, pooled over the runs;
//! - cycle times are the wall-clock time of `handle_odometry` + `handle_scan`, over all scans.
//!
//! Global mode: `starts` runs from total ignorance, their first scans evenly spaced over the
//! evaluated scans, each lasting `window_m` of true path (or to the end of the log). A run
//! succeeds when it converges and then stays: at least `stay_ratio` of its remaining estimates
//! have an error below `converged_error_m`. "Confident wrong" = `localized` with an error above
//! `wrong_error_m`; its longest streak is reported per run.

use std::time::Instant;

use fuzzyloc_carmen::{CarmenLog, SkidSteerNoise, SyntheticOdometry};
use fuzzyloc_core::covariance::{pose_covariance, PoseCovariance};
use fuzzyloc_core::geometry::Pose2;
use fuzzyloc_core::localizer::{Estimate, Localizer};
use fuzzyloc_core::odometry::Displacement;
use fuzzyloc_score::{PoseBox, PoseScore};

/// Which odometry feeds the localizer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum OdometryKind {
    /// The log's ODOM increments chained (re-anchoring copies skipped): real, lossy.
    Derived,
    /// Ground-truth increments corrupted by the declared skid-steer noise model (seeded).
    Synthetic,
}

/// Tracking from a known start, or global localization from ignorance.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Mode {
    Tracking,
    Global,
}

/// Knobs of the scoring (not of the algorithm).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvalConfig {
    pub odometry: OdometryKind,
    pub seed: u64,
    pub mode: Mode,
    pub starts: usize,
    pub window_m: f64,
    pub converged_error_m: f64,
    pub wrong_error_m: f64,
    pub stay_ratio: f64,
    /// Tracking start: box half-width and heading half-width.
    pub start_sigma_xy_m: f64,
    pub start_sigma_heading_rad: f64,
    /// Odometry is fed in pieces no longer than this (a live source reports at a high rate).
    pub max_odometry_step_m: f64,
    pub max_odometry_step_rad: f64,
    pub noise: SkidSteerNoise,
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self {
            odometry: OdometryKind::Derived,
            seed: 1,
            mode: Mode::Tracking,
            starts: 20,
            window_m: 30.0,
            converged_error_m: fuzzyloc_score::CONVERGED_ERROR_M,
            wrong_error_m: fuzzyloc_score::CONFIDENT_WRONG_ERROR_M,
            stay_ratio: 0.9,
            start_sigma_xy_m: 0.3,
            start_sigma_heading_rad: 5f64.to_radians(),
            max_odometry_step_m: 0.25,
            max_odometry_step_rad: 10f64.to_radians(),
            noise: SkidSteerNoise::default(),
        }
    }
}

/// One scored estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scored {
    /// Index into the log's scans.
    pub scan: usize,
    pub truth: Pose2,
    pub estimate: Pose2,
    /// The estimate against the truth (errors, box, 2σ).
    pub score: PoseScore,
    pub localized: bool,
    pub cycle_ms: f64,
    /// True path length from the run's first scan, metres.
    pub path_m: f64,
    pub n_segments: u32,
}

impl Scored {
    /// `(localized, position_error_m)`, what convergence and confident wrong look at.
    fn localized_error(&self) -> (bool, f64) {
        (self.localized, self.score.position_error_m)
    }
}

/// One run (tracking: the only one; global: one per start).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Run {
    pub start_scan: usize,
    pub series: Vec<Scored>,
    pub converged_at: Option<usize>,
    pub success: bool,
    pub max_confident_wrong_run: usize,
    pub odometry_rejected: usize,
}

pub use fuzzyloc_score::stats::{median_p95_max, median_p99_max, MedianP95Max, MedianP99Max};

/// The whole evaluation's result.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Evaluation {
    pub runs: Vec<Run>,
    pub scans: usize,
    pub converged_after_scans: Option<f64>,
    pub converged_after_m: Option<f64>,
    pub position_error_m: Option<MedianP95Max>,
    pub heading_error_deg: Option<MedianP95Max>,
    pub truth_in_box_ratio: Option<f64>,
    /// Shares of the converged scans inside the 2σ ellipse / the heading's 2σ.
    pub truth_in_2sigma_ratio: Option<f64>,
    pub heading_in_2sigma_ratio: Option<f64>,
    pub cycle_ms: Option<MedianP99Max>,
    pub global_success_ratio: Option<f64>,
    pub starts: usize,
    pub odometry_rejected: usize,
    pub confident_wrong_scans: usize,
    pub scans_without_segments: usize,
}

/// Feeds odometry, then a scan, to the localizer; `on_scan` is called after each scan.
struct Driver<'a> {
    log: &'a CarmenLog,
    cfg: EvalConfig,
    synth: SyntheticOdometry,
}

impl Driver<'_> {
    fn displacement(&mut self, a: usize, b: usize) -> Displacement {
        match self.cfg.odometry {
            OdometryKind::Derived => self.log.derived_displacement(a, b),
            OdometryKind::Synthetic => {
                let t = self
                    .log
                    .true_displacement(a, b)
                    .unwrap_or(Displacement::ZERO);
                self.synth.corrupt(&t)
            }
        }
    }

    /// Feeds `d` in pieces; returns how many pieces the localizer rejected.
    fn feed(&self, loc: &mut Localizer, d: &Displacement) -> usize {
        let pieces = (d.translation_m() / self.cfg.max_odometry_step_m)
            .max(d.dtheta_rad.abs() / self.cfg.max_odometry_step_rad)
            .ceil()
            .max(1.0) as usize;
        // Equal arc pieces, the last one closing exactly on `d` (an arc's pieces only compose
        // to `d` when `d` itself is an arc).
        let step = d.fraction(1.0 / pieces as f64);
        let target = d.as_pose();
        let mut at = Pose2::IDENTITY;
        let mut rejected = 0;
        for i in 0..pieces {
            let next = if i + 1 == pieces {
                target
            } else {
                at.compose(&step.as_pose())
            };
            let rel = at.between(&next);
            let piece = Displacement {
                dx_m: rel.x_m,
                dy_m: rel.y_m,
                dtheta_rad: rel.heading_rad,
            };
            rejected += loc.handle_odometry(piece).is_err() as usize;
            at = next;
        }
        rejected
    }

    fn score(
        &self,
        k: usize,
        e: &Estimate,
        cov: &PoseCovariance,
        cycle_ms: f64,
        path_m: f64,
        n_segments: u32,
    ) -> Scored {
        let truth = self.log.scans[k]
            .truth
            .expect("evaluated scans have a truth");
        let bbox = PoseBox {
            min_x_m: e.box_min_x_m,
            min_y_m: e.box_min_y_m,
            max_x_m: e.box_max_x_m,
            max_y_m: e.box_max_y_m,
        };
        Scored {
            scan: k,
            truth,
            estimate: e.pose,
            score: fuzzyloc_score::score_pose(&e.pose, &bbox, cov, &truth),
            localized: e.localized,
            cycle_ms,
            path_m,
            n_segments,
        }
    }

    /// One run over `scans` (indices into the log), starting as the mode says.
    fn run(&mut self, loc: &mut Localizer, scans: &[usize], progress: &mut dyn FnMut()) -> Run {
        let mut run = Run {
            start_scan: scans[0],
            ..Default::default()
        };
        match self.cfg.mode {
            Mode::Tracking => {
                let t = self.log.scans[scans[0]].truth.expect("truth");
                // A start outside the map's bounds is the map's problem; the run shows it.
                if let Err(e) = loc.set_pose(
                    t,
                    self.cfg.start_sigma_xy_m,
                    self.cfg.start_sigma_heading_rad,
                ) {
                    tracing::warn!("set_pose at the first scan failed: {e}");
                }
            }
            Mode::Global => loc.reset_global(),
        }
        let mut path_m = 0.0;
        for (i, &k) in scans.iter().enumerate() {
            let t0 = Instant::now();
            if i > 0 {
                let prev = scans[i - 1];
                let d = self.displacement(prev, k);
                run.odometry_rejected += self.feed(loc, &d);
                if let (Some(a), Some(b)) = (self.log.scans[prev].truth, self.log.scans[k].truth) {
                    path_m += (b.x_m - a.x_m).hypot(b.y_m - a.y_m);
                }
            }
            let summary = loc.handle_scan(&self.log.scans[k].scan);
            let cycle_ms = t0.elapsed().as_secs_f64() * 1e3;
            let cov = pose_covariance(loc.estimate(), &loc.map().bounds());
            let s = self.score(
                k,
                loc.estimate(),
                &cov,
                cycle_ms,
                path_m,
                summary.n_segments_extracted,
            );
            // `-vv`: one line per scan, to see where and why a run loses track.
            if tracing::enabled!(tracing::Level::DEBUG) {
                let e = loc.estimate();
                let g = loc.stats().grid;
                tracing::debug!(
                    "scan {k}: truth ({:.2}, {:.2}, {:.1}°) est ({:.4}, {:.4}, {:.3}°) err {:.4} m \
                     {:.1}° (width {:.1}°) box {} rel {:.2} hyp {} loc {} floor {:.2} | segs {} lps {} obs {} rej {} | \
                     total applied {} rejected {} resets {}/{} | beams {} share {:.2} | odo ({:.3}, {:.3}, {:.2}°) reg {}/{}/{} {:?} {} | cycle {:.2} ms",
                    s.truth.x_m,
                    s.truth.y_m,
                    s.truth.heading_rad.to_degrees(),
                    e.pose.x_m,
                    e.pose.y_m,
                    e.pose.heading_rad.to_degrees(),
                    s.score.position_error_m,
                    s.score.heading_error_deg,
                    e.heading_width_rad.to_degrees(),
                    s.score.truth_in_box,
                    e.reliability,
                    e.hypotheses.len(),
                    e.localized,
                    loc.grid().floor_height(),
                    summary.n_segments_extracted,
                    summary.n_segments_lps,
                    summary.n_segments_observed,
                    summary.n_segments_rejected,
                    g.observations_applied,
                    g.observations_rejected,
                    g.resets_on_rejection,
                    g.resets_on_collapse,
                    summary.beams.n_cells,
                    summary.beams.best_share,
                    summary.odometry.dx_m,
                    summary.odometry.dy_m,
                    summary.odometry.dtheta_rad.to_degrees(),
                    summary.registration.n_pairs,
                    summary.registration.n_explained_refined,
                    summary.registration.n_explained_free,
                    summary.registration.verdict,
                    match summary.registration.correction {
                        Some(c) => format!(
                            "({:.3}, {:.3}, {:.2}°)",
                            c.dx_m,
                            c.dy_m,
                            c.dtheta_rad.to_degrees()
                        ),
                        None => "none".into(),
                    },
                    cycle_ms,
                );
            }
            // `-vvv`: the hypotheses behind the estimate.
            if tracing::enabled!(tracing::Level::TRACE) {
                for h in &loc.estimate().hypotheses {
                    tracing::trace!(
                        "  hypothesis ({:.2}, {:.2}, {:.1}°) peak {:.2} cells {}",
                        h.x_m,
                        h.y_m,
                        h.heading_rad.to_degrees(),
                        h.peak,
                        h.n_cells
                    );
                }
            }
            run.series.push(s);
            progress();
        }
        finish_run(&mut run, &self.cfg);
        run
    }
}

fn finish_run(run: &mut Run, cfg: &EvalConfig) {
    let scans = || run.series.iter().map(Scored::localized_error);
    run.converged_at = fuzzyloc_score::first_converged(scans(), cfg.converged_error_m);
    run.max_confident_wrong_run =
        fuzzyloc_score::longest_confident_wrong_streak(scans(), cfg.wrong_error_m);
    run.success = run.converged_at.is_some_and(|c| {
        let after = &run.series[c..];
        let good = after
            .iter()
            .filter(|s| s.score.position_error_m < cfg.converged_error_m)
            .count();
        good as f64 >= cfg.stay_ratio * after.len() as f64
    });
}

/// The start indices (positions in `scans`) of the global runs and each run's end (exclusive).
pub fn global_windows(path_m: &[f64], starts: usize, window_m: f64) -> Vec<(usize, usize)> {
    let n = path_m.len();
    if n == 0 || starts == 0 {
        return Vec::new();
    }
    let total = path_m[n - 1];
    // Space the starts over the part of the log that leaves each a full window, if possible.
    let last_start_m = (total - window_m).max(0.0);
    (0..starts)
        .map(|i| {
            let at_m = if starts == 1 {
                0.0
            } else {
                last_start_m * i as f64 / (starts - 1) as f64
            };
            let s = path_m.partition_point(|&p| p < at_m).min(n - 1);
            let e = path_m
                .partition_point(|&p| p <= path_m[s] + window_m)
                .max(s + 1);
            (s, e)
        })
        .collect()
}

/// Runs the evaluation. `scans` are indices into the log (each with a truth), in order.
pub fn evaluate(
    log: &CarmenLog,
    scans: &[usize],
    loc: &mut Localizer,
    cfg: &EvalConfig,
    progress: &mut dyn FnMut(),
) -> Evaluation {
    let mut d = Driver {
        log,
        cfg: *cfg,
        synth: SyntheticOdometry::new(cfg.noise, cfg.seed),
    };
    let runs = match cfg.mode {
        Mode::Tracking if !scans.is_empty() => vec![d.run(loc, scans, progress)],
        Mode::Tracking => Vec::new(),
        Mode::Global => {
            let mut path = Vec::with_capacity(scans.len());
            let mut acc = 0.0;
            for (i, &k) in scans.iter().enumerate() {
                if i > 0 {
                    let (a, b) = (
                        log.scans[scans[i - 1]].truth.unwrap(),
                        log.scans[k].truth.unwrap(),
                    );
                    acc += (b.x_m - a.x_m).hypot(b.y_m - a.y_m);
                }
                path.push(acc);
            }
            global_windows(&path, cfg.starts, cfg.window_m)
                .into_iter()
                .map(|(s, e)| d.run(loc, &scans[s..e], progress))
                .collect()
        }
    };
    summarise(runs, cfg)
}

/// Pools the runs into the report's metrics.
pub fn summarise(runs: Vec<Run>, cfg: &EvalConfig) -> Evaluation {
    let mut tracked: Vec<PoseScore> = Vec::new();
    let mut cycle = Vec::new();
    let mut conv_scans = Vec::new();
    let mut conv_m = Vec::new();
    let mut scans = 0;
    let mut ev = Evaluation::default();
    for r in &runs {
        scans += r.series.len();
        cycle.extend(r.series.iter().map(|s| s.cycle_ms));
        ev.odometry_rejected += r.odometry_rejected;
        ev.confident_wrong_scans += r
            .series
            .iter()
            .filter(|s| {
                fuzzyloc_score::is_confident_wrong(
                    s.localized,
                    s.score.position_error_m,
                    cfg.wrong_error_m,
                )
            })
            .count();
        ev.scans_without_segments += r.series.iter().filter(|s| s.n_segments == 0).count();
        if let Some(c) = r.converged_at {
            conv_scans.push((c + 1) as f64);
            conv_m.push(r.series[c].path_m);
            tracked.extend(r.series[c..].iter().map(|s| s.score));
        }
    }
    ev.scans = scans;
    // One run: its values; several: the median over the runs that converged.
    ev.converged_after_scans = median_p95_max(&conv_scans).map(|m| m.median);
    ev.converged_after_m = median_p95_max(&conv_m).map(|m| m.median);
    let t = fuzzyloc_score::tracking_stats(tracked);
    ev.position_error_m = t.position_error_m;
    ev.heading_error_deg = t.heading_error_deg;
    ev.truth_in_box_ratio = t.truth_in_box_ratio;
    ev.truth_in_2sigma_ratio = t.truth_in_2sigma_ratio;
    ev.heading_in_2sigma_ratio = t.heading_in_2sigma_ratio;
    ev.cycle_ms = median_p99_max(&cycle);
    ev.starts = runs.len();
    if cfg.mode == Mode::Global && !runs.is_empty() {
        ev.global_success_ratio =
            Some(runs.iter().filter(|r| r.success).count() as f64 / runs.len() as f64);
    }
    ev.runs = runs;
    ev
}

impl Evaluation {
    /// The report as JSON: the bench's report.json keys plus `global_success_ratio`, `starts`
    /// and per-run details.
    pub fn to_json(&self) -> serde_json::Value {
        use serde_json::json;
        let m95 = |m: &Option<MedianP95Max>| {
            m.map(|m| json!({"median": m.median, "p95": m.p95, "max": m.max}))
        };
        json!({
            "scans": self.scans,
            "converged_after_scans": self.converged_after_scans,
            "converged_after_m": self.converged_after_m,
            "position_error_m": m95(&self.position_error_m),
            "heading_error_deg": m95(&self.heading_error_deg),
            "truth_in_box_ratio": self.truth_in_box_ratio,
            "truth_in_2sigma_ratio": self.truth_in_2sigma_ratio,
            "heading_in_2sigma_ratio": self.heading_in_2sigma_ratio,
            "cycle_ms": self.cycle_ms.map(|m| json!({"median": m.median, "p99": m.p99, "max": m.max})),
            "global_success_ratio": self.global_success_ratio,
            "starts": self.starts,
            "odometry_rejected": self.odometry_rejected,
            "confident_wrong_scans": self.confident_wrong_scans,
            "scans_without_segments": self.scans_without_segments,
            "runs": self.runs.iter().map(|r| json!({
                "start_scan": r.start_scan,
                "scans": r.series.len(),
                "converged_after_scans": r.converged_at.map(|c| c + 1),
                "converged_after_m": r.converged_at.map(|c| r.series[c].path_m),
                "success": r.success,
                "max_confident_wrong_run": r.max_confident_wrong_run,
            })).collect::<Vec<_>>(),
        })
    }
}

/// How well a map explains a log: the fraction of the usable beams (range below `max_range_m`,
/// every `stride`-th) of `scans`, placed with the true poses, whose endpoint lies within
/// `max_dist_m` of a wall at least `min_wall_m` long. Independent of the localizer: it tells a
/// bad map from a bad localization.
pub fn map_agreement(
    log: &CarmenLog,
    scans: &[usize],
    map: &fuzzyloc_core::map::Map,
    max_dist_m: f64,
    min_wall_m: f64,
    max_range_m: f64,
    stride: usize,
) -> Option<f64> {
    let walls: Vec<_> = map
        .walls
        .iter()
        .filter(|w| w.length_m() >= min_wall_m)
        .collect();
    let mut pts = Vec::new();
    let (mut near, mut total) = (0usize, 0usize);
    for &k in scans {
        let s = &log.scans[k];
        let Some(t) = s.truth else { continue };
        s.scan.points_in_robot_frame(&log.laser_mount, &mut pts);
        let o = t.transform_point(fuzzyloc_core::geometry::Point2::new(
            log.laser_mount.x_m,
            log.laser_mount.y_m,
        ));
        for p in pts.iter().step_by(stride.max(1)) {
            let w = t.transform_point(*p);
            if (w - o).norm() >= max_range_m {
                continue;
            }
            total += 1;
            let close = walls.iter().any(|wall| {
                let d = wall.b - wall.a;
                let u = ((w - wall.a).dot(&d) / d.norm_squared()).clamp(0.0, 1.0);
                (wall.a + d * u - w).norm() <= max_dist_m
            });
            near += close as usize;
        }
    }
    (total > 0).then(|| near as f64 / total as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scored(err: f64, localized: bool) -> Scored {
        Scored {
            scan: 0,
            truth: Pose2::IDENTITY,
            estimate: Pose2::new(err, 0.0, 0.0),
            score: PoseScore {
                position_error_m: err,
                heading_error_deg: 1.0,
                truth_in_box: err < 0.5,
                truth_in_2sigma: err < 0.4,
                heading_in_2sigma: true,
            },
            localized,
            cycle_ms: 1.0,
            path_m: 0.0,
            n_segments: 3,
        }
    }

    #[test]
    fn success_needs_convergence_and_staying() {
        let cfg = EvalConfig::default();
        let mut r = Run {
            series: vec![scored(5.0, false), scored(0.2, true), scored(0.1, true)],
            ..Default::default()
        };
        finish_run(&mut r, &cfg);
        assert_eq!(r.converged_at, Some(1));
        assert!(r.success);
        // Converges, then leaves for good: not a success.
        let mut series = vec![scored(0.1, true)];
        series.extend((0..5).map(|_| scored(2.0, true)));
        let mut r = Run {
            series,
            ..Default::default()
        };
        finish_run(&mut r, &cfg);
        assert_eq!(r.converged_at, Some(0));
        assert!(!r.success);
        assert_eq!(r.max_confident_wrong_run, 5);
        // Never localized: no convergence even when close.
        let mut r = Run {
            series: vec![scored(0.1, false); 4],
            ..Default::default()
        };
        finish_run(&mut r, &cfg);
        assert_eq!(r.converged_at, None);
        assert!(!r.success);
    }

    #[test]
    fn summary_pools_after_convergence() {
        let cfg = EvalConfig {
            mode: Mode::Global,
            ..Default::default()
        };
        let mut a = Run {
            series: vec![scored(3.0, false), scored(0.2, true), scored(0.1, true)],
            ..Default::default()
        };
        let mut b = Run {
            series: vec![scored(3.0, false); 3],
            ..Default::default()
        };
        finish_run(&mut a, &cfg);
        finish_run(&mut b, &cfg);
        let ev = summarise(vec![a, b], &cfg);
        assert_eq!(ev.scans, 6);
        assert_eq!(ev.starts, 2);
        assert_eq!(ev.global_success_ratio, Some(0.5));
        assert_eq!(ev.converged_after_scans, Some(2.0));
        let p = ev.position_error_m.unwrap();
        assert!((p.median - 0.15).abs() < 1e-12 && (p.max - 0.2).abs() < 1e-12);
        assert_eq!(ev.truth_in_box_ratio, Some(1.0));
        let j = ev.to_json();
        for key in [
            "scans",
            "converged_after_scans",
            "converged_after_m",
            "position_error_m",
            "heading_error_deg",
            "truth_in_box_ratio",
            "cycle_ms",
            "global_success_ratio",
            "starts",
        ] {
            assert!(j.get(key).is_some(), "missing {key}");
        }
        assert_eq!(
            j["position_error_m"]["p95"]
                .as_f64()
                .map(|v| (v * 1000.0).round()),
            Some(195.0)
        );
    }

    /// The 2σ shares are over the converged scans only (from the first
    /// localized one within 0.3 m), pooled over the runs that converged.
    #[test]
    fn two_sigma_shares_pool_the_converged_scans() {
        let cfg = EvalConfig::default();
        let with = |err: f64, loc: bool, pos: bool, head: bool| {
            let mut s = scored(err, loc);
            s.score.truth_in_2sigma = pos;
            s.score.heading_in_2sigma = head;
            s
        };
        // Run a: 2 scans before convergence (outside 2σ, not counted), then 8 converged of
        // which 6 inside the ellipse and 7 within the heading's 2σ.
        let mut series = vec![
            with(4.0, false, false, false),
            with(0.2, false, false, false),
        ];
        series.extend((0..6).map(|_| with(0.1, true, true, true)));
        series.push(with(0.25, true, false, true));
        series.push(with(0.5, true, false, false));
        let mut a = Run {
            series,
            ..Default::default()
        };
        // Run b: 2 converged, both inside; run c never converges (not counted).
        let mut b = Run {
            series: vec![with(0.1, true, true, true); 2],
            ..Default::default()
        };
        let mut c = Run {
            series: vec![with(3.0, false, false, false); 5],
            ..Default::default()
        };
        for r in [&mut a, &mut b, &mut c] {
            finish_run(r, &cfg);
        }
        let ev = summarise(vec![a, b, c], &cfg);
        assert!((ev.truth_in_2sigma_ratio.unwrap() - 8.0 / 10.0).abs() < 1e-12);
        assert!((ev.heading_in_2sigma_ratio.unwrap() - 9.0 / 10.0).abs() < 1e-12);
        let j = ev.to_json();
        assert!((j["truth_in_2sigma_ratio"].as_f64().unwrap() - 0.8).abs() < 1e-12);
        assert!(j["heading_in_2sigma_ratio"].is_number());
        let none = summarise(Vec::new(), &cfg);
        assert_eq!(none.truth_in_2sigma_ratio, None);
    }

    #[test]
    fn global_windows_are_spread_and_full() {
        let path: Vec<f64> = (0..101).map(|i| i as f64).collect(); // 100 m, 1 m per scan
        let w = global_windows(&path, 5, 20.0);
        assert_eq!(w, vec![(0, 21), (20, 41), (40, 61), (60, 81), (80, 101)]);
        // A log shorter than the window: every run covers it all.
        let w = global_windows(&path[..10], 3, 20.0);
        assert!(w.iter().all(|&(s, e)| s == 0 && e == 10), "{w:?}");
    }
}
