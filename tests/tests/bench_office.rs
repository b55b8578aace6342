//! The bench end to end in CI: one shortened office run (20 s) through the real processes
//! (fuzzyloc-emu → fuzzyloc-hw → fuzzylocd → the bench's scorer). Only what needs the real
//! processes is checked here: the plumbing (every scan the emulator sent is localized, skipped
//! or counted as dropped; every pose reaches the scorer or is counted as missed), the report's
//! shape and its files. How accurate the localizer is depends, in a run paced by the wall clock,
//! on the machine's load; its guard runs in virtual time (accuracy_virtual_time.rs). Also: the
//! built-in scenarios are valid for the emulator's parser.

use std::path::Path;
use std::process::Command;
use std::sync::OnceLock;

use fuzzyloc_e2e::bench::scenarios::{BenchScenario, BUILTIN};
use fuzzyloc_sim::Scenario;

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
        // The processes the bench drives, built as the tests' own units (a no-op after
        // `cargo test --workspace`; the bench's own `cargo build --workspace --bins` would
        // resolve the shared dependencies' features without the dev-dependencies and rebuild).
        for (package, bin) in [
            ("fuzzyloc-emu", "fuzzyloc-emu"),
            ("fuzzyloc-hw", "fuzzyloc-hw"),
            ("fuzzyloc-daemon", "fuzzylocd"),
        ] {
            fuzzyloc_e2e::workspace_bin(package, bin);
        }
        let output = Command::new(env!("CARGO_BIN_EXE_fuzzyloc-bench"))
            .args(["office", "--duration", "20", "--json", "--quiet", "--out"])
            .arg(&dir)
            .env("FUZZYLOC_BIN_DIR", fuzzyloc_e2e::profile_dir())
            .env_remove("CARGO")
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

/// The report's `run.json` (the run's details beside the report).
fn run_json(run: &Run) -> serde_json::Value {
    let text = std::fs::read_to_string(run.dir.join("run.json")).expect("run.json written");
    serde_json::from_str(&text).expect("run.json is JSON")
}

/// Data rows of a CSV file the bench wrote, after checking its header.
fn csv_rows(run: &Run, name: &str, header: &str) -> usize {
    let text =
        std::fs::read_to_string(run.dir.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some(header), "{name}");
    lines.count()
}

/// Counts, not rates: how many scans a 20 s run gets depends on the machine (the LMS's
/// initialisation and the emulator's pacing run on the wall clock), but every one of them must
/// be accounted for, whatever the load: the emulator ends its stream only once the hw process
/// has read every byte, and the bench reads the counters once they are final (no cut-off by
/// time).
#[test]
fn shortened_office_run_accounts_for_every_scan_and_pose() {
    let run = office_run();
    let report = &run.report;
    let details = run_json(run);
    let emitted = num(&details, &["scans_emitted"]);
    let hw_published = num(report, &["hw_status", "scans_published"]);
    let hw_dropped = num(report, &["hw_status", "dropped"]);
    let scans = num(report, &["scans"]);
    let missed = num(&details, &["poses_missed_by_scorer"]);
    assert!(emitted > 0.0 && scans > 0.0, "{report:#}");
    // Every scan the emulator put on the wire, the last ones too, is localized, skipped or
    // dropped with a count.
    assert_eq!(
        num(report, &["scans_lost_uncounted"]),
        0.0,
        "{report:#}\n{details:#}"
    );
    // And the hw process published no scan the emulator did not emit.
    assert!(hw_published <= emitted, "{report:#}\n{details:#}");
    // The daemon accounted for every scan the hw process published (the bench waits for the
    // counters to settle after the run).
    let daemon = |k: &str| num(&details, &["daemon_status", k]);
    let processed = daemon("scans_processed");
    assert_eq!(num(report, &["scans_skipped"]), daemon("scans_skipped"));
    assert_eq!(
        processed + daemon("scans_skipped") + daemon("scans_rejected"),
        hw_published,
        "{report:#}\n{details:#}"
    );
    // A pose per processed scan, scored by the bench or missing from its subscription: gaps in
    // the sequence are counted as missed, and only a bench descheduled for longer than its
    // buffer (16 poses) misses any. A tenth missing would be broken plumbing, not load.
    assert!(scans + missed <= processed, "{details:#}");
    assert!(10.0 * (processed - scans) <= processed, "{details:#}");
    // Counted drops are telegrams cut on a descheduled line; a quarter of them would be a
    // broken link, not load.
    assert!(4.0 * hw_dropped <= emitted, "{report:#}");
    // Each pose the scorer got is paired with the emulator's truth and written to errors.csv.
    assert_eq!(
        num(&details, &["estimates_without_truth"]),
        0.0,
        "{details:#}"
    );
    let header = "t_s,scan_stamp_ns,x_m,y_m,heading_rad,truth_x_m,truth_y_m,truth_heading_rad,\
                  position_error_m,heading_error_deg,localized,truth_in_box,cycle_ms,phase,\
                  reliability,segments_extracted,segments_lps,segments_observed,flags";
    assert_eq!(csv_rows(run, "errors.csv", header) as f64, scans);
    // One truth sample per scan sent: those the scorer received, and those its subscription
    // missed (counted as emitted).
    let truth_rows = csv_rows(run, "truth.csv", "stamp_ns,scan_seq,x_m,y_m,heading_rad");
    let truth_missed = num(&details, &["truth_missed_by_scorer"]);
    assert_eq!(
        truth_rows as f64 + truth_missed,
        emitted,
        "{truth_rows} truth rows, {truth_missed} missed"
    );
    let odometry_rows = csv_rows(run, "odometry.csv", "stamp_ns,x_m,y_m,heading_rad");
    assert!(odometry_rows > 0 && num(report, &["hw_status", "odometry_published"]) > 0.0);
}

#[test]
fn shortened_office_run_writes_the_report_its_details_and_the_figures() {
    let run = office_run();
    let report = &run.report;
    let on_disk: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.dir.join("report.json")).unwrap())
            .unwrap();
    assert_eq!(report, &on_disk, "--json prints report.json");
    let details = run_json(run);
    assert_eq!(details["scenario"], "office");
    assert_eq!(details["kind"], "office");
    assert_eq!(num(&details, &["duration_s"]), 20.0);
    assert!(
        details.get("report").is_none(),
        "the report is report.json, not repeated"
    );
    for k in ["targets", "figures", "latency_ms", "daemon_status"] {
        assert!(!details[k].is_null(), "run.json: {k}");
    }
    // The run's inputs are kept beside the report and still parse.
    Scenario::load(&run.dir.join("scenario.toml")).expect("scenario.toml");
    let daemon: toml::Table = std::fs::read_to_string(run.dir.join("fuzzylocd.toml"))
        .unwrap()
        .parse()
        .expect("fuzzylocd.toml");
    assert_eq!(daemon["map"].as_str(), Some("office"));
    for log in ["fuzzyloc-emu.log", "fuzzyloc-hw.log", "fuzzylocd.log"] {
        assert!(run.dir.join("logs").join(log).is_file(), "logs/{log}");
    }
    // Every key of the report is there, with its shape (the values are the virtual-time guard's).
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
        "converged_after_scans",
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

/// The run's CARMEN log is kept beside the report; it holds the scans the hw
/// process published with the emulator's truth, and the offline evaluation reads it.
#[test]
fn shortened_office_run_keeps_its_carmen_log_and_eval_reads_it() {
    use fuzzyloc_carmen::{CarmenLog, ReadConfig};
    let run = office_run();
    let details = run_json(run);
    let path = run.dir.join("run.log.gz");
    assert_eq!(
        details["carmen_log"].as_str(),
        Some(path.to_str().unwrap()),
        "{details:#}"
    );
    let log = CarmenLog::read_file(&path, &ReadConfig::default()).expect("run.log.gz reads");
    assert!(
        log.bad_lines.is_empty(),
        "{:?}",
        &log.bad_lines[..3.min(log.bad_lines.len())]
    );
    assert_eq!(log.param("fuzzyloc_robot_pose"), Some("truth"));
    // The recorder subscribes before the first scan and only the queue of a descheduled
    // recorder can lose one: a tenth missing would be broken plumbing, not load.
    let published = num(&run.report, &["hw_status", "scans_published"]);
    let n = log.scans.len() as f64;
    assert!(
        n <= published && 10.0 * (published - n) <= published,
        "{n} of {published}"
    );
    assert!(
        log.scans.iter().all(|s| s.last_odom.is_some()),
        "odometry at every scan"
    );
    let mount = log.laser_mount;
    assert!((mount.x_m - 0.2).abs() < 1e-9, "{mount:?}");
    let eval = fuzzyloc_cli::offline::EvalArgs {
        map: "office".into(),
        carmen: path,
        subset: fuzzyloc_cli::offline::Subset::All,
        odometry: fuzzyloc_cli::offline::eval::OdometryKind::Derived,
        seed: 1,
        mode: fuzzyloc_cli::offline::eval::Mode::Tracking,
        starts: 1,
        window_m: 30.0,
        max_scans: Some(40),
        start_sigma_xy_m: 0.3,
        start_sigma_heading_deg: 5.0,
        json: false,
        figures: None,
        config: None,
        quiet: true,
    };
    fuzzyloc_cli::offline::run_eval(&eval).expect("fuzzyloc eval on the recorded log");
}
