//! The bench end to end in CI: one shortened office run (20 s) through the real processes
//! (fuzzyloc-emu → fuzzyloc-hw → fuzzylocd → the bench's scorer), checked twice: that every scan
//! is accounted for and the report and figures are complete, and that the accuracy part of
//! issue #7's office targets holds with margins (the full run reports the exact numbers). Also:
//! the built-in scenarios are valid for the emulator's parser.

use std::path::Path;
use std::process::Command;
use std::sync::OnceLock;

use fuzzyloc_e2e::bench::scenarios::{BenchScenario, BUILTIN};
use fuzzyloc_hw::sim::Scenario;

#[test]
fn builtin_scenarios_parse_in_the_emulator_and_their_paths_are_clear() {
    for (name, text) in BUILTIN {
        let s = Scenario::from_toml_str(text, &format!("{name}.toml"))
            .unwrap_or_else(|e| panic!("built-in scenario {name}: {e}"));
        let world = s.world().unwrap_or_else(|e| panic!("{name}: {e}"));
        s.path_is_clear(&world)
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        // The bench's view agrees with the emulator's on what the daemon must be told.
        let b = BenchScenario::parse(text, name, None).unwrap();
        assert!(
            (b.laser_mount.x_m - s.laser.mount[0]).abs() < 1e-12,
            "{name}"
        );
        assert_eq!(b.name, s.name, "{name}");
        assert!(
            s.duration_s >= 60.0,
            "{name}: the full run lasts about a minute or more"
        );
        // The run's rewritten copy still parses (private paths, root, duration, speed).
        let copy = b
            .for_run(
                "bench-test",
                Path::new("/tmp/a/lms0"),
                Path::new("/tmp/a/enc0"),
                20.0,
                1.5,
            )
            .unwrap();
        let c = Scenario::from_toml_str(&copy, "copy.toml").unwrap();
        assert_eq!(c.truth.root, "bench-test");
        assert!((c.robot.speed_m_s - 1.5 * s.robot.speed_m_s).abs() < 1e-9);
    }
}

/// One shortened office run shared by the tests below (they run in parallel threads).
struct Run {
    report: serde_json::Value,
    stderr: String,
    dir: std::path::PathBuf,
    _out: tempfile::TempDir,
}

fn office_run() -> &'static Run {
    static RUN: OnceLock<Run> = OnceLock::new();
    RUN.get_or_init(|| {
        let out = tempfile::tempdir().unwrap();
        let dir = out.path().join("office");
        let output = Command::new(env!("CARGO_BIN_EXE_fuzzyloc-bench"))
            .args(["office", "--duration", "20", "--json", "--quiet", "--out"])
            .arg(&dir)
            // Lets the bench build the processes it drives (same profile and target dir).
            .env("CARGO", env!("CARGO"))
            .output()
            .expect("run fuzzyloc-bench");
        let stderr = String::from_utf8_lossy(&output.stderr).into_owned();
        assert!(output.status.success(), "fuzzyloc-bench failed: {stderr}");
        let report: serde_json::Value = serde_json::from_slice(&output.stdout)
            .unwrap_or_else(|e| panic!("stdout is not the report JSON ({e}): {stderr}"));
        Run {
            report,
            stderr,
            dir,
            _out: out,
        }
    })
}

fn num(report: &serde_json::Value, path: &[&str]) -> f64 {
    let mut v = report;
    for k in path {
        v = &v[*k];
    }
    v.as_f64()
        .unwrap_or_else(|| panic!("{} is not a number: {report:#}", path.join(".")))
}

#[test]
fn shortened_office_run_reports_every_scan_and_the_figures() {
    let run = office_run();
    let report = &run.report;
    let on_disk: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.dir.join("report.json")).unwrap())
            .unwrap();
    assert_eq!(report, &on_disk, "--json prints report.json");
    // 20 s of 361-value scans at 500000 baud (~37 Hz) after the LMS initialisation.
    assert!(num(report, &["scans"]) >= 200.0, "{report:#}");
    // Every scan the emulator put on the wire is localized, skipped or dropped with a count.
    assert_eq!(num(report, &["scans_lost_uncounted"]), 0.0, "{report:#}");
    let hw_published = num(report, &["hw_status", "scans_published"]);
    assert_eq!(
        num(report, &["scans"]) + num(report, &["scans_skipped"]),
        hw_published,
        "every scan the hw process published is localized or counted as skipped"
    );
    // Every key of issue #7 is there, with its shape.
    for k in ["median", "p99", "max"] {
        assert!(report["cycle_ms"][k].is_number(), "cycle_ms.{k}");
    }
    for k in ["median", "p99"] {
        assert!(report["end_to_end_ms"][k].is_number(), "end_to_end_ms.{k}");
    }
    for k in ["median", "p95", "max"] {
        assert!(
            report["position_error_m"][k].is_number(),
            "position_error_m.{k}"
        );
        assert!(
            report["heading_error_deg"][k].is_number(),
            "heading_error_deg.{k}"
        );
    }
    for k in [
        "overruns",
        "scans_skipped",
        "converged_after_m",
        "truth_in_box_ratio",
    ] {
        assert!(report[k].is_number(), "{k}");
    }
    assert!(
        report.get("recovered_after_kidnap_scans").is_none(),
        "no kidnap in office"
    );
    // The figures are PNG images of the expected kind.
    for (name, min_w) in [
        ("trajectory.png", 600),
        ("errors.png", 1000),
        ("beliefs.png", 600),
    ] {
        let img = image::open(run.dir.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(
            img.width() >= min_w,
            "{name} is {}x{}",
            img.width(),
            img.height()
        );
    }
    assert!(
        run.stderr.contains("report:"),
        "says where the report is: {}",
        run.stderr
    );
}

/// The accuracy the localizer reaches today on the shortened office run, as a regression guard.
///
/// FIXME(issue #7): the office targets are converged within 3 scans, position p95
/// 0.10 m / max 0.20 m, heading p95 3° / max 6°, truth in box 0.99. Full 70 s run (release,
/// `along_min_fraction` 0.7, 2-cell box margin): converged in 2 scans, position median
/// 0.008 m, p95 0.069 m, max 0.219 m, heading p95 1.6°, max 3.5°, truth in box 0.999; only the
/// max is missed (by 0.019 m: the corridor's x is fixed only by walls seen through doors). This
/// shortened run (release): p95 0.166 m, max 0.220 m, box 0.996; before the relaxed along-wall
/// test p95 0.18–0.19 m, max 0.22–1.47 m, box 0.64–0.89. Asserted with a margin for slower
/// (debug, loaded) runs; the bounds catch the tracking loss fixed in 2a76bfe (p95 4.1 m,
/// heading p95 92°, box 0.57) and the strict along-wall test's losses (max 1.47 m).
#[test]
fn shortened_office_run_tracks_within_the_measured_bounds() {
    let report = &office_run().report;
    // In the test log, to follow the numbers from run to run.
    println!(
        "shortened office run: position {} heading {} truth in box {} converged after {}",
        report["position_error_m"],
        report["heading_error_deg"],
        report["truth_in_box_ratio"],
        report["converged_after_scans"]
    );
    assert!(num(report, &["converged_after_scans"]) <= 5.0, "{report:#}");
    assert!(
        num(report, &["position_error_m", "median"]) <= 0.05,
        "{report:#}"
    );
    assert!(
        num(report, &["position_error_m", "p95"]) <= 0.30,
        "{report:#}"
    );
    assert!(
        num(report, &["position_error_m", "max"]) <= 0.60,
        "{report:#}"
    );
    assert!(
        num(report, &["heading_error_deg", "p95"]) <= 4.5,
        "{report:#}"
    );
    assert!(
        num(report, &["heading_error_deg", "max"]) <= 9.0,
        "{report:#}"
    );
    assert!(num(report, &["truth_in_box_ratio"]) >= 0.90, "{report:#}");
}
