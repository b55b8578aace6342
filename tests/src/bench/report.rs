//! `report.json`: the bench's accuracy and latency metrics under fixed key names, plus the hw
//! status counters, and the checks of the targets per scenario kind (printed and written to
//! `run.json`).

use std::collections::BTreeMap;

use serde::Serialize;

use super::scorer::{Evaluation, FaultPhases};
use super::stats::{MedianP95Max, MedianP99, MedianP99Max};

/// Counters read from the daemon's last status sample.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct DaemonCounters {
    pub scans_processed: u64,
    pub overruns: u64,
    pub scans_skipped: u64,
}

/// Scans the hw process received and either published or dropped with a reason it counted.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct HwCounters {
    /// Every counter of the last `HwStatus` sample, by field name.
    pub all: BTreeMap<String, u64>,
    /// Scans the hw process lost and counted (its `dropped`: queue full, CRC errors, garbage,
    /// unplugged cable; see fuzzyloc_codecs::sick::session::SessionCounters::scans_missed).
    pub scans_dropped_counted: u64,
}

/// Error statistics during and after the faults (faults scenario only).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FaultReport {
    pub during_scans: usize,
    pub during_not_localized_scans: usize,
    pub during_position_error_m: Option<MedianP95Max>,
    pub during_heading_error_deg: Option<MedianP95Max>,
    pub after_scans: usize,
    pub after_position_error_m: Option<MedianP95Max>,
    pub after_heading_error_deg: Option<MedianP95Max>,
}

impl From<FaultPhases> for FaultReport {
    fn from(f: FaultPhases) -> Self {
        Self {
            during_scans: f.during_scans,
            during_not_localized_scans: f.during_not_localized_scans,
            during_position_error_m: f.during_position_error_m,
            during_heading_error_deg: f.during_heading_error_deg,
            after_scans: f.after_scans,
            after_position_error_m: f.after_position_error_m,
            after_heading_error_deg: f.after_heading_error_deg,
        }
    }
}

/// The content of `report.json` (its key names are an interface: keep them; `null` = not
/// reached / no data).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    /// Scans localized (pose estimates scored).
    pub scans: usize,
    pub converged_after_scans: Option<usize>,
    pub converged_after_m: Option<f64>,
    pub position_error_m: Option<MedianP95Max>,
    pub heading_error_deg: Option<MedianP95Max>,
    pub truth_in_box_ratio: Option<f64>,
    /// Share of the scored scans whose truth is inside the 2σ ellipse of the published
    /// covariance (target: at least 0.90), and whose heading error is within 2σ.
    pub truth_in_2sigma_ratio: Option<f64>,
    pub heading_in_2sigma_ratio: Option<f64>,
    pub cycle_ms: Option<MedianP99Max>,
    /// Scan acquisition (stamp) → pose taken by the scorer (a client), ms.
    pub end_to_end_ms: Option<MedianP99>,
    pub overruns: u64,
    pub scans_skipped: u64,
    /// Scans emitted by the emulator that were neither localized, nor counted as skipped by the
    /// daemon, nor counted as dropped by the hw process.
    pub scans_lost_uncounted: u64,
    /// Present (possibly `null`) when the scenario has a kidnap.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub recovered_after_kidnap_scans: Option<Option<usize>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub localized_dropped_after_kidnap_scans: Option<Option<usize>>,
    /// Present when the scenario injects faults.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub faults: Option<FaultReport>,
    /// The counters of the last hw status sample.
    pub hw_status: BTreeMap<String, u64>,
}

/// `emitted − (localized + skipped + dropped by hw)`, never negative: the scans the emulator
/// emitted that neither the daemon nor the hw process accounted for. Counts only, no time
/// window: the bench reads the counters once the run has drained (the emulator ended its
/// stream with every byte read by the hw process, whose status then showed the laser link down,
/// and the daemon had accounted for every scan the hw process published), so every emitted scan
/// has been localized, skipped or dropped with a count by then, whatever the machine's load.
pub fn lost_uncounted(emitted: u64, daemon: &DaemonCounters, hw_dropped: u64) -> u64 {
    let accounted = daemon.scans_processed + daemon.scans_skipped + hw_dropped;
    emitted.saturating_sub(accounted)
}

pub fn build(
    ev: &Evaluation,
    daemon: &DaemonCounters,
    hw: &HwCounters,
    has_kidnap: bool,
    has_faults: bool,
) -> Report {
    let k = ev.kidnaps.first();
    Report {
        scans: ev.scans,
        converged_after_scans: ev.converged_after_scans,
        converged_after_m: ev.converged_after_m,
        position_error_m: ev.position_error_m,
        heading_error_deg: ev.heading_error_deg,
        truth_in_box_ratio: ev.truth_in_box_ratio,
        truth_in_2sigma_ratio: ev.truth_in_2sigma_ratio,
        heading_in_2sigma_ratio: ev.heading_in_2sigma_ratio,
        cycle_ms: ev.cycle_ms,
        end_to_end_ms: ev.end_to_end_ms,
        overruns: daemon.overruns,
        scans_skipped: daemon.scans_skipped,
        scans_lost_uncounted: lost_uncounted(ev.scans_emitted, daemon, hw.scans_dropped_counted),
        recovered_after_kidnap_scans: has_kidnap.then(|| k.and_then(|k| k.recovered_after_scans)),
        localized_dropped_after_kidnap_scans: has_kidnap
            .then(|| k.and_then(|k| k.localized_dropped_after_scans)),
        faults: if has_faults {
            ev.faults.map(FaultReport::from)
        } else {
            None
        },
        hw_status: hw.all.clone(),
    }
}

/// One target of the bench and whether the run met it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TargetCheck {
    pub name: String,
    pub target: String,
    pub measured: String,
    pub met: bool,
}

/// A quantity of a run's [`Report`] that a target bounds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Metric {
    ConvergedAfterScans,
    ConvergedAfterM,
    PositionP95,
    PositionMax,
    HeadingP95,
    HeadingMax,
    TruthInBox,
    TruthIn2Sigma,
    CycleMedian,
    CycleP99,
    ScansLostUncounted,
    LocalizedDropsAfterKidnap,
    RecoveredAfterKidnap,
    PositionP95AfterFaults,
}

impl Metric {
    /// The measured value, `None` when the run never reached it (e.g. never converged).
    pub fn value(self, r: &Report) -> Option<f64> {
        let pe = r.position_error_m;
        let he = r.heading_error_deg;
        match self {
            Metric::ConvergedAfterScans => r.converged_after_scans.map(|x| x as f64),
            Metric::ConvergedAfterM => r.converged_after_m,
            Metric::PositionP95 => pe.map(|e| e.p95),
            Metric::PositionMax => pe.map(|e| e.max),
            Metric::HeadingP95 => he.map(|e| e.p95),
            Metric::HeadingMax => he.map(|e| e.max),
            Metric::TruthInBox => r.truth_in_box_ratio,
            Metric::TruthIn2Sigma => r.truth_in_2sigma_ratio,
            Metric::CycleMedian => r.cycle_ms.map(|c| c.median),
            Metric::CycleP99 => r.cycle_ms.map(|c| c.p99),
            Metric::ScansLostUncounted => Some(r.scans_lost_uncounted as f64),
            Metric::LocalizedDropsAfterKidnap => r
                .localized_dropped_after_kidnap_scans
                .flatten()
                .map(|x| x as f64),
            Metric::RecoveredAfterKidnap => {
                r.recovered_after_kidnap_scans.flatten().map(|x| x as f64)
            }
            Metric::PositionP95AfterFaults => r
                .faults
                .and_then(|f| f.after_position_error_m)
                .map(|e| e.p95),
        }
    }

    /// The unit the value is written with ("" for counts and ratios).
    pub fn unit(self) -> &'static str {
        match self {
            Metric::ConvergedAfterM
            | Metric::PositionP95
            | Metric::PositionMax
            | Metric::PositionP95AfterFaults => " m",
            Metric::HeadingP95 | Metric::HeadingMax => " deg",
            Metric::CycleMedian | Metric::CycleP99 => " ms",
            Metric::ConvergedAfterScans
            | Metric::LocalizedDropsAfterKidnap
            | Metric::RecoveredAfterKidnap => " scans",
            _ => "",
        }
    }
}

/// How a target bounds its metric.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Bound {
    AtMost(f64),
    Below(f64),
    AtLeast(f64),
    Exactly(f64),
}

impl Bound {
    fn holds(self, v: f64) -> bool {
        match self {
            Bound::AtMost(b) => v <= b,
            Bound::Below(b) => v < b,
            Bound::AtLeast(b) => v >= b,
            Bound::Exactly(b) => v == b,
        }
    }
    fn text(self, unit: &str) -> String {
        let (op, b) = match self {
            Bound::AtMost(b) => ("<=", b),
            Bound::Below(b) => ("<", b),
            Bound::AtLeast(b) => (">=", b),
            Bound::Exactly(b) => ("=", b),
        };
        format!("{op} {b}{unit}")
    }
}

/// One target of a scenario kind: its name in the report, the metric and the bound.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Target {
    pub name: &'static str,
    pub metric: Metric,
    pub bound: Bound,
}

const fn t(name: &'static str, metric: Metric, bound: Bound) -> Target {
    Target {
        name,
        metric,
        bound,
    }
}

/// Every kind's real-time and accounting targets.
const REAL_TIME: [Target; 3] = [
    t("cycle median", Metric::CycleMedian, Bound::AtMost(1.0)),
    t("cycle p99", Metric::CycleP99, Bound::Below(18.0)),
    t(
        "scans lost uncounted",
        Metric::ScansLostUncounted,
        Bound::Exactly(0.0),
    ),
];

/// The published covariance is calibrated where the robot is tracked.
const TWO_SIGMA: Target = t(
    "truth in 2σ ellipse",
    Metric::TruthIn2Sigma,
    Bound::AtLeast(0.90),
);

const OFFICE: [Target; 7] = [
    t(
        "converged after",
        Metric::ConvergedAfterScans,
        Bound::AtMost(3.0),
    ),
    t("position p95", Metric::PositionP95, Bound::AtMost(0.10)),
    t("position max", Metric::PositionMax, Bound::AtMost(0.20)),
    t("heading p95", Metric::HeadingP95, Bound::AtMost(3.0)),
    t("heading max", Metric::HeadingMax, Bound::AtMost(6.0)),
    t("truth in box", Metric::TruthInBox, Bound::AtLeast(0.99)),
    TWO_SIGMA,
];

const BASEMENT: [Target; 4] = [
    t(
        "converged after",
        Metric::ConvergedAfterM,
        Bound::AtMost(15.0),
    ),
    t("position p95", Metric::PositionP95, Bound::AtMost(0.15)),
    t("position max", Metric::PositionMax, Bound::AtMost(0.35)),
    TWO_SIGMA,
];

const KIDNAP: [Target; 2] = [
    t(
        "localized drops after kidnap",
        Metric::LocalizedDropsAfterKidnap,
        Bound::AtMost(5.0),
    ),
    t(
        "recovered after kidnap",
        Metric::RecoveredAfterKidnap,
        Bound::AtMost(30.0),
    ),
];

const FAULTS: [Target; 2] = [
    t(
        "tracking after faults (position p95)",
        Metric::PositionP95AfterFaults,
        Bound::AtMost(0.10),
    ),
    t(
        "scans lost uncounted",
        Metric::ScansLostUncounted,
        Bound::Exactly(0.0),
    ),
];

/// The bench's targets for a scenario kind ("office", "basement", "kidnap", "faults"; any
/// other kind has the office's).
pub fn targets_of(kind: &str) -> Vec<Target> {
    match kind {
        "basement" => [&BASEMENT[..], &REAL_TIME].concat(),
        "kidnap" => [&KIDNAP[..], &REAL_TIME].concat(),
        "faults" => FAULTS.to_vec(),
        _ => [&OFFICE[..], &REAL_TIME].concat(),
    }
}

/// The targets of `kind` checked against a run's report.
pub fn targets(kind: &str, r: &Report) -> Vec<TargetCheck> {
    targets_of(kind)
        .into_iter()
        .map(|t| {
            let v = t.metric.value(r);
            let unit = t.metric.unit();
            TargetCheck {
                name: t.name.into(),
                target: t.bound.text(unit),
                measured: v
                    .map(|v| format!("{v:.3}{unit}"))
                    .unwrap_or_else(|| "not reached".into()),
                met: v.is_some_and(|v| t.bound.holds(v)),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::super::scorer::synthetic::*;
    use super::super::scorer::{ScoreConfig, Scorer};
    use super::*;
    use fuzzyloc_core::geometry::Pose2;

    const KEYS: [&str; 13] = [
        "scans",
        "converged_after_scans",
        "converged_after_m",
        "position_error_m",
        "heading_error_deg",
        "truth_in_box_ratio",
        "cycle_ms",
        "end_to_end_ms",
        "overruns",
        "scans_skipped",
        "scans_lost_uncounted",
        "hw_status",
        "recovered_after_kidnap_scans",
    ];

    fn eval() -> Evaluation {
        let truth = truth_line(50, 0);
        let mut s = Scorer::new();
        for t in &truth {
            s.push_truth(*t);
        }
        for (i, t) in truth.iter().enumerate().skip(2) {
            let p = Pose2::new(t.pose.x_m + 0.04, t.pose.y_m, 0.01);
            s.push_estimate(estimate(i as u64, t.stamp_ns, p, true, 0.1));
        }
        s.evaluate(&ScoreConfig::default(), &[])
    }

    #[test]
    fn json_has_the_issue_keys_and_shapes() {
        let ev = eval();
        let daemon = DaemonCounters {
            scans_processed: 46,
            overruns: 0,
            scans_skipped: 1,
        };
        let hw = HwCounters {
            all: [("crc_errors".to_string(), 2u64)].into_iter().collect(),
            scans_dropped_counted: 2,
        };
        let r = build(&ev, &daemon, &hw, false, false);
        let j = serde_json::to_value(&r).unwrap();
        let obj = j.as_object().unwrap();
        let mut keys: Vec<&str> = obj.keys().map(|k| k.as_str()).collect();
        keys.sort_unstable();
        let mut want: Vec<&str> = KEYS[..12].to_vec();
        want.extend(["truth_in_2sigma_ratio", "heading_in_2sigma_ratio"]);
        want.push("localized_dropped_after_kidnap_scans");
        want.retain(|k| !k.contains("kidnap"));
        want.sort_unstable();
        assert_eq!(keys, want);
        assert!((j["position_error_m"]["median"].as_f64().unwrap() - 0.04).abs() < 1e-12);
        assert!(
            j["position_error_m"]["p95"].is_number() && j["heading_error_deg"]["max"].is_number()
        );
        assert!(j["cycle_ms"]["p99"].is_number() && j["end_to_end_ms"]["median"].is_number());
        // 50 emitted − (46 localized + 1 skipped + 2 dropped) = 1 lost without a count.
        assert_eq!(j["scans_lost_uncounted"], 1);
        assert_eq!(j["hw_status"]["crc_errors"], 2);
        assert_eq!(j["converged_after_scans"], 1);

        let k = build(&ev, &daemon, &hw, true, false);
        let j = serde_json::to_value(&k).unwrap();
        assert!(j
            .as_object()
            .unwrap()
            .contains_key("recovered_after_kidnap_scans"));
        assert!(j["recovered_after_kidnap_scans"].is_null());
    }

    /// Every emitted scan, the last ones too, is localized, skipped or dropped with a count;
    /// what is left is lost, and more accounted than emitted (hw's gap count also counts scans
    /// the emulator skipped while descheduled) is not a negative loss.
    #[test]
    fn lost_uncounted_is_emitted_minus_localized_skipped_and_dropped() {
        let daemon = DaemonCounters {
            scans_processed: 520,
            overruns: 0,
            scans_skipped: 3,
        };
        assert_eq!(lost_uncounted(532, &daemon, 9), 0);
        assert_eq!(lost_uncounted(536, &daemon, 9), 4);
        assert_eq!(lost_uncounted(530, &daemon, 9), 0);
        assert_eq!(lost_uncounted(0, &DaemonCounters::default(), 0), 0);
    }

    /// The table gives each kind its bounds, and the error plot draws the same numbers.
    #[test]
    fn targets_are_data_and_the_figures_draw_them() {
        let office = targets_of("office");
        let bound = |ts: &[Target], m: Metric| ts.iter().find(|t| t.metric == m).unwrap().bound;
        assert_eq!(bound(&office, Metric::PositionMax), Bound::AtMost(0.20));
        assert_eq!(bound(&office, Metric::CycleP99), Bound::Below(18.0));
        assert_eq!(
            bound(&targets_of("basement"), Metric::ConvergedAfterM),
            Bound::AtMost(15.0)
        );
        assert_eq!(
            bound(&targets_of("kidnap"), Metric::RecoveredAfterKidnap),
            Bound::AtMost(30.0)
        );
        assert_eq!(targets_of("faults").len(), 2);
        let [pos, head] = super::super::figures::error_targets("office");
        assert_eq!(
            pos,
            vec![
                (0.10, "target p95 ≤ 0.10 m".to_string()),
                (0.20, "target max ≤ 0.20 m".to_string())
            ]
        );
        assert_eq!(head.iter().map(|t| t.0).collect::<Vec<_>>(), vec![3.0, 6.0]);
        assert_eq!(head[0].1, "target p95 ≤ 3°");
        let [pos, head] = super::super::figures::error_targets("kidnap");
        assert!(pos.is_empty() && head.is_empty());
        // Every name is unique within a kind (the report is keyed by it).
        for kind in ["office", "basement", "kidnap", "faults"] {
            let ts = targets_of(kind);
            let mut names: Vec<_> = ts.iter().map(|t| t.name).collect();
            names.sort_unstable();
            names.dedup();
            assert_eq!(names.len(), ts.len(), "{kind}");
        }
        // A bound's text names its comparison and unit.
        let mut r = build(
            &eval(),
            &DaemonCounters::default(),
            &HwCounters::default(),
            false,
            false,
        );
        r.position_error_m = None;
        let t = targets("office", &r);
        let get = |n: &str| t.iter().find(|c| c.name == n).unwrap().clone();
        assert_eq!(get("position max").target, "<= 0.2 m");
        assert_eq!(get("cycle p99").target, "< 18 ms");
        assert_eq!(get("truth in box").target, ">= 0.99");
        assert_eq!(get("position max").measured, "not reached");
        assert!(!get("position max").met);
    }

    #[test]
    fn targets_are_checked() {
        let ev = eval();
        // 50 emitted = 48 localized + 2 skipped.
        let daemon = DaemonCounters {
            scans_processed: 48,
            overruns: 0,
            scans_skipped: 2,
        };
        let r = build(&ev, &daemon, &HwCounters::default(), false, false);
        let t = targets("office", &r);
        let get = |n: &str| t.iter().find(|c| c.name == n).unwrap().met;
        assert!(get("converged after"));
        assert!(get("position p95"));
        assert!(get("truth in box"));
        assert!(get("truth in 2σ ellipse"));
        assert!(get("scans lost uncounted"));
        let mut bad = r.clone();
        bad.position_error_m.as_mut().unwrap().max = 0.25;
        assert!(
            !targets("office", &bad)
                .iter()
                .find(|c| c.name == "position max")
                .unwrap()
                .met
        );
    }
}
