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

fn check(
    name: &str,
    target: &str,
    v: Option<f64>,
    ok: impl Fn(f64) -> bool,
    unit: &str,
) -> TargetCheck {
    TargetCheck {
        name: name.into(),
        target: target.into(),
        measured: v
            .map(|v| format!("{v:.3}{unit}"))
            .unwrap_or_else(|| "not reached".into()),
        met: v.is_some_and(ok),
    }
}

/// The bench's targets for a scenario kind ("office", "basement", "kidnap", "faults").
pub fn targets(kind: &str, r: &Report) -> Vec<TargetCheck> {
    let pe = r.position_error_m;
    let he = r.heading_error_deg;
    let mut v = Vec::new();
    let common_tail = |v: &mut Vec<TargetCheck>| {
        v.push(check(
            "cycle median",
            "<= 1 ms",
            r.cycle_ms.map(|c| c.median),
            |x| x <= 1.0,
            " ms",
        ));
        v.push(check(
            "cycle p99",
            "< 18 ms",
            r.cycle_ms.map(|c| c.p99),
            |x| x < 18.0,
            " ms",
        ));
        v.push(check(
            "scans lost uncounted",
            "= 0",
            Some(r.scans_lost_uncounted as f64),
            |x| x == 0.0,
            "",
        ));
    };
    // The published covariance is calibrated where the robot is tracked.
    let two_sigma = |v: &mut Vec<TargetCheck>| {
        v.push(check(
            "truth in 2σ ellipse",
            ">= 0.90",
            r.truth_in_2sigma_ratio,
            |x| x >= 0.90,
            "",
        ));
    };
    match kind {
        "basement" => {
            v.push(check(
                "converged after",
                "<= 15 m",
                r.converged_after_m,
                |x| x <= 15.0,
                " m",
            ));
            v.push(check(
                "position p95",
                "<= 0.15 m",
                pe.map(|e| e.p95),
                |x| x <= 0.15,
                " m",
            ));
            v.push(check(
                "position max",
                "<= 0.35 m",
                pe.map(|e| e.max),
                |x| x <= 0.35,
                " m",
            ));
            two_sigma(&mut v);
            common_tail(&mut v);
        }
        "kidnap" => {
            let d = r
                .localized_dropped_after_kidnap_scans
                .flatten()
                .map(|x| x as f64);
            let rec = r.recovered_after_kidnap_scans.flatten().map(|x| x as f64);
            v.push(check(
                "localized drops after kidnap",
                "<= 5 scans",
                d,
                |x| x <= 5.0,
                "",
            ));
            v.push(check(
                "recovered after kidnap",
                "<= 30 scans",
                rec,
                |x| x <= 30.0,
                "",
            ));
            common_tail(&mut v);
        }
        "faults" => {
            v.push(check(
                "tracking after faults (position p95)",
                "<= 0.10 m",
                r.faults
                    .and_then(|f| f.after_position_error_m)
                    .map(|e| e.p95),
                |x| x <= 0.10,
                " m",
            ));
            v.push(check(
                "scans lost uncounted",
                "= 0",
                Some(r.scans_lost_uncounted as f64),
                |x| x == 0.0,
                "",
            ));
        }
        _ => {
            let conv = r.converged_after_scans.map(|x| x as f64);
            v.push(check(
                "converged after",
                "<= 3 scans",
                conv,
                |x| x <= 3.0,
                "",
            ));
            v.push(check(
                "position p95",
                "<= 0.10 m",
                pe.map(|e| e.p95),
                |x| x <= 0.10,
                " m",
            ));
            v.push(check(
                "position max",
                "<= 0.20 m",
                pe.map(|e| e.max),
                |x| x <= 0.20,
                " m",
            ));
            v.push(check(
                "heading p95",
                "<= 3 deg",
                he.map(|e| e.p95),
                |x| x <= 3.0,
                " deg",
            ));
            v.push(check(
                "heading max",
                "<= 6 deg",
                he.map(|e| e.max),
                |x| x <= 6.0,
                " deg",
            ));
            v.push(check(
                "truth in box",
                ">= 0.99",
                r.truth_in_box_ratio,
                |x| x >= 0.99,
                "",
            ));
            two_sigma(&mut v);
            common_tail(&mut v);
        }
    }
    v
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
