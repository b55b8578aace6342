//! fuzzyloc-score: how pose estimates are scored against ground truth, one definition for the
//! bench's `report.json` (live runs) and `fuzzyloc eval` (CARMEN logs), so both report the same
//! numbers for the same estimates.
//!
//! Definitions:
//! - the position error is the distance between the estimated and the true position; the
//!   heading error the absolute wrapped difference of the headings, in degrees;
//! - the truth is in the box when the true position lies inside the published bounding box
//!   (bounds included); in the 2σ ellipse when it lies inside the 2σ ellipse of the published
//!   position covariance; the heading is within 2σ when its error is at most twice the yaw
//!   standard deviation;
//! - an estimate has converged when it is `localized` with a position error below
//!   [`CONVERGED_ERROR_M`]; it is confidently wrong when it is `localized` with an error above
//!   [`CONFIDENT_WRONG_ERROR_M`];
//! - the error statistics and shares ([`TrackingStats`]) are taken over the estimates the
//!   caller scores (from the convergence on, outside kidnap recovery windows for the bench);
//! - quantiles interpolate between closest ranks ([`stats::quantile_sorted`]).
//!
//! Pure: no I/O, no clock, no IPC.

pub mod stats;

use fuzzyloc_core::covariance::PoseCovariance;
use fuzzyloc_core::geometry::{angle_diff, Pose2};

use stats::{median_p95_max, MedianP95Max};

/// Position error under which a `localized` estimate counts as converged, metres.
pub const CONVERGED_ERROR_M: f64 = 0.3;

/// Position error above which a `localized` estimate counts as confidently wrong, metres.
pub const CONFIDENT_WRONG_ERROR_M: f64 = 1.0;

/// The published axis-aligned bounding box of an estimate, world frame, metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseBox {
    pub min_x_m: f64,
    pub min_y_m: f64,
    pub max_x_m: f64,
    pub max_y_m: f64,
}

impl PoseBox {
    /// Whether `(x_m, y_m)` lies inside, bounds included.
    pub fn contains(&self, x_m: f64, y_m: f64) -> bool {
        self.min_x_m <= x_m && x_m <= self.max_x_m && self.min_y_m <= y_m && y_m <= self.max_y_m
    }
}

/// How one estimate compares with the truth at its time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseScore {
    pub position_error_m: f64,
    pub heading_error_deg: f64,
    pub truth_in_box: bool,
    /// The true position lies in the 2σ ellipse of the estimate's covariance.
    pub truth_in_2sigma: bool,
    /// The heading error is at most 2σ of the estimate's yaw variance.
    pub heading_in_2sigma: bool,
}

/// Distance between the estimated and the true position, metres.
pub fn position_error_m(estimate: &Pose2, truth: &Pose2) -> f64 {
    (estimate.x_m - truth.x_m).hypot(estimate.y_m - truth.y_m)
}

/// Absolute wrapped heading difference, radians.
fn heading_error_rad(estimate: &Pose2, truth: &Pose2) -> f64 {
    angle_diff(estimate.heading_rad, truth.heading_rad).abs()
}

/// Whether the truth is inside the 2σ ellipse of `cov` around the estimate (position), and
/// within 2σ of its yaw variance (heading).
pub fn within_2sigma(estimate: &Pose2, cov: &PoseCovariance, truth: &Pose2) -> (bool, bool) {
    let position =
        cov.position_within_sigmas(truth.x_m - estimate.x_m, truth.y_m - estimate.y_m, 2.0);
    let heading = heading_error_rad(estimate, truth) <= 2.0 * cov.sigma_heading_rad();
    (position, heading)
}

/// Scores `estimate`, published with `bbox` and `cov`, against `truth`.
pub fn score_pose(
    estimate: &Pose2,
    bbox: &PoseBox,
    cov: &PoseCovariance,
    truth: &Pose2,
) -> PoseScore {
    let (truth_in_2sigma, heading_in_2sigma) = within_2sigma(estimate, cov, truth);
    PoseScore {
        position_error_m: position_error_m(estimate, truth),
        heading_error_deg: heading_error_rad(estimate, truth).to_degrees(),
        truth_in_box: bbox.contains(truth.x_m, truth.y_m),
        truth_in_2sigma,
        heading_in_2sigma,
    }
}

/// A `localized` estimate within `converged_error_m` of the truth (strictly below).
pub fn is_converged(localized: bool, position_error_m: f64, converged_error_m: f64) -> bool {
    localized && position_error_m < converged_error_m
}

/// A `localized` estimate more than `wrong_error_m` from the truth.
pub fn is_confident_wrong(localized: bool, position_error_m: f64, wrong_error_m: f64) -> bool {
    localized && position_error_m > wrong_error_m
}

/// The index of the first converged estimate among `(localized, position_error_m)` pairs.
pub fn first_converged(
    estimates: impl IntoIterator<Item = (bool, f64)>,
    converged_error_m: f64,
) -> Option<usize> {
    estimates
        .into_iter()
        .position(|(localized, err)| is_converged(localized, err, converged_error_m))
}

/// The longest run of consecutive confidently wrong estimates among `(localized,
/// position_error_m)` pairs.
pub fn longest_confident_wrong_streak(
    estimates: impl IntoIterator<Item = (bool, f64)>,
    wrong_error_m: f64,
) -> usize {
    let (mut longest, mut streak) = (0, 0);
    for (localized, err) in estimates {
        if is_confident_wrong(localized, err, wrong_error_m) {
            streak += 1;
            longest = longest.max(streak);
        } else {
            streak = 0;
        }
    }
    longest
}

/// The error statistics and shares of a set of scored estimates.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TrackingStats {
    /// How many estimates were scored.
    pub scans: usize,
    pub position_error_m: Option<MedianP95Max>,
    pub heading_error_deg: Option<MedianP95Max>,
    pub truth_in_box_ratio: Option<f64>,
    pub truth_in_2sigma_ratio: Option<f64>,
    pub heading_in_2sigma_ratio: Option<f64>,
}

/// Pools `scores` (`None` everywhere when there are none).
pub fn tracking_stats(scores: impl IntoIterator<Item = PoseScore>) -> TrackingStats {
    let scores: Vec<PoseScore> = scores.into_iter().collect();
    let n = scores.len();
    let share = |f: fn(&PoseScore) -> bool| {
        (n > 0).then(|| scores.iter().filter(|s| f(s)).count() as f64 / n as f64)
    };
    let of = |f: fn(&PoseScore) -> f64| median_p95_max(&scores.iter().map(f).collect::<Vec<_>>());
    TrackingStats {
        scans: n,
        position_error_m: of(|s| s.position_error_m),
        heading_error_deg: of(|s| s.heading_error_deg),
        truth_in_box_ratio: share(|s| s.truth_in_box),
        truth_in_2sigma_ratio: share(|s| s.truth_in_2sigma),
        heading_in_2sigma_ratio: share(|s| s.heading_in_2sigma),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A covariance with σx = σy = `sigma_xy_m`, uncorrelated, and σθ = `sigma_rad`.
    fn cov(sigma_xy_m: f64, sigma_rad: f64) -> PoseCovariance {
        let (v, w) = (sigma_xy_m * sigma_xy_m, sigma_rad * sigma_rad);
        PoseCovariance::from_row_major(&[v, 0.0, 0.0, 0.0, v, 0.0, 0.0, 0.0, w])
    }

    const BOX: PoseBox = PoseBox {
        min_x_m: 0.9,
        min_y_m: 1.9,
        max_x_m: 1.1,
        max_y_m: 2.1,
    };

    #[test]
    fn a_pose_is_scored_by_distance_wrapped_heading_box_and_2sigma() {
        let e = Pose2::new(1.0, 2.0, 3.1);
        // 0.03 m east, 0.04 m north (0.05 m); heading across ±π: 3.1 vs −3.1 is 0.0832 rad.
        let t = Pose2::new(1.03, 2.04, -3.1);
        let s = score_pose(&e, &BOX, &cov(0.05, 0.05), &t);
        assert!((s.position_error_m - 0.05).abs() < 1e-12);
        let wrapped = 2.0 * std::f64::consts::PI - 6.2;
        assert!((s.heading_error_deg - wrapped.to_degrees()).abs() < 1e-9);
        assert!(s.truth_in_box);
        // 0.05 m is 1σ: inside the 2σ ellipse; 0.0832 rad is within 2σ = 0.1 rad.
        assert!(s.truth_in_2sigma && s.heading_in_2sigma);
        // σ 0.02 m, 0.03 rad: 0.05 m is 2.5σ (outside), 0.0832 rad is above 2σ = 0.06.
        let tight = score_pose(&e, &BOX, &cov(0.02, 0.03), &t);
        assert!(!tight.truth_in_2sigma && !tight.heading_in_2sigma);
        // The box's bounds are inside; a hair beyond is not.
        assert!(BOX.contains(1.1, 1.9));
        assert!(!BOX.contains(1.1 + 1e-9, 2.0));
    }

    #[test]
    fn convergence_is_localized_and_strictly_below_the_threshold() {
        let run = [(false, 0.1), (true, 0.3), (true, 0.299), (true, 0.1)];
        assert_eq!(first_converged(run, CONVERGED_ERROR_M), Some(2));
        assert_eq!(first_converged([(false, 0.0); 3], CONVERGED_ERROR_M), None);
        assert!(is_converged(true, 0.2, 0.3) && !is_converged(true, 0.3, 0.3));
    }

    #[test]
    fn the_longest_confident_wrong_streak_counts_localized_estimates_beyond_a_metre() {
        // 2 wrong, broken by an unlocalized one, then 3 wrong, broken by a close one, then 1;
        // exactly 1 m is not wrong.
        let run = [
            (true, 1.5),
            (true, 2.0),
            (false, 3.0),
            (true, 1.1),
            (true, 4.0),
            (true, 1.01),
            (true, 0.2),
            (true, 9.0),
            (true, 1.0),
        ];
        assert_eq!(
            longest_confident_wrong_streak(run, CONFIDENT_WRONG_ERROR_M),
            3
        );
        assert_eq!(longest_confident_wrong_streak([], 1.0), 0);
    }

    #[test]
    fn tracking_stats_pool_errors_and_shares() {
        let s = |err: f64, in_box: bool, pos: bool, head: bool| PoseScore {
            position_error_m: err,
            heading_error_deg: 10.0 * err,
            truth_in_box: in_box,
            truth_in_2sigma: pos,
            heading_in_2sigma: head,
        };
        let t = tracking_stats([
            s(0.01, true, true, true),
            s(0.02, true, true, false),
            s(0.03, true, false, false),
            s(0.04, false, false, false),
        ]);
        assert_eq!(t.scans, 4);
        let p = t.position_error_m.unwrap();
        // numpy.quantile([0.01, 0.02, 0.03, 0.04], [0.5, 0.95]) = [0.025, 0.0385].
        assert!((p.median - 0.025).abs() < 1e-12 && (p.p95 - 0.0385).abs() < 1e-12);
        assert!((t.heading_error_deg.unwrap().max - 0.4).abs() < 1e-12);
        assert_eq!(t.truth_in_box_ratio, Some(0.75));
        assert_eq!(t.truth_in_2sigma_ratio, Some(0.5));
        assert_eq!(t.heading_in_2sigma_ratio, Some(0.25));
        assert_eq!(tracking_stats([]), TrackingStats::default());
    }
}
