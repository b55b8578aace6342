//! Every usage or configuration error of `fuzzyloc-hw` exits 2 (README: 0 ok, 1 runtime
//! failure, 2 usage), before any device or service is opened, with a message that names the key
//! or flag. `fuzzyloc-emu`'s are checked beside it (hw/emu/tests/exit_codes.rs).

use std::process::{Command, Output};

mod usage;
use usage::assert_usage;

fn hw(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_fuzzyloc-hw"))
        .args(args)
        .env("FUZZYLOC_ROOT", "exit-codes-never-used")
        .output()
        .expect("run fuzzyloc-hw")
}

#[test]
fn hw_run_config_and_flag_errors_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("robot.toml");
    std::fs::write(&bad, "[laser]\nbogus = 1\n").unwrap();
    let cfg = bad.to_str().unwrap();
    assert_usage(&hw(&["run", "--config", cfg]), &["bogus", "robot.toml"]);
    let missing = dir.path().join("missing.toml");
    assert_usage(
        &hw(&["run", "--config", missing.to_str().unwrap()]),
        &["missing.toml"],
    );
    let nowhere = dir.path().join("no-such-tty");
    let port = nowhere.to_str().unwrap();
    assert_usage(
        &hw(&["run", "--laser-port", port, "--laser-baud", "1234"]),
        &["1234"],
    );
    assert_usage(
        &hw(&["run", "--laser-port", port, "--mount", "1", "2"]),
        &["--mount"],
    );
    assert_usage(
        &hw(&["run", "--laser-port", port, "--variant", "170/3"]),
        &["not supported"],
    );
    assert_usage(&hw(&["run", "--no-laser"]), &["nothing to run"]);
    // clap's own errors keep their 2.
    assert_usage(&hw(&["run", "--no-such-flag"]), &["--no-such-flag"]);
}

#[test]
fn hw_run_values_out_of_range_name_their_key() {
    let port = "/nonexistent/fuzzyloc-tty";
    let odo = [
        "run",
        "--no-laser",
        "--odometry",
        "arduino",
        "--odometry-port",
        port,
    ];
    for (flag, v, key) in [
        ("--track-width", "nan", "odometry.track_width_m"),
        ("--track-width", "0", "odometry.track_width_m"),
        ("--poll-hz", "0", "odometry.poll_hz"),
        ("--ticks-per-m", "inf", "odometry.ticks_per_m"),
    ] {
        let mut args = odo.to_vec();
        args.extend([flag, v]);
        assert_usage(&hw(&args), &[key, flag]);
    }
    let laser = ["run", "--laser-port", port, "--mount"];
    for mount in ["0.1,0,nan", "1e300,0,0", "0.1,0,400"] {
        let mut args = laser.to_vec();
        args.push(mount);
        let out = hw(&args);
        assert_usage(&out, &["laser.mount"]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.len() < 300, "no 300-digit numbers: {err}");
    }
}

/// Angles are degrees: the radian flag and config keys are refused (exit 2) naming their new
/// name; `--mount` takes degrees.
#[test]
fn hw_radian_flags_and_keys_are_refused_naming_the_degrees_ones() {
    let port = "/nonexistent/fuzzyloc-tty";
    assert_usage(
        &hw(&[
            "run",
            "--no-laser",
            "--odometry",
            "rflex",
            "--odometry-port",
            port,
            "--ticks-per-rad",
            "37000",
        ]),
        &["--ticks-per-rad was renamed to --ticks-per-deg"],
    );
    let dir = tempfile::tempdir().unwrap();
    for (text, msg) in [
        (
            "[laser]\nmount = [0.2, 0, 0]\n",
            "[laser.mount] with x_m, y_m and heading_deg",
        ),
        (
            "[laser.mount]\nheading_rad = 0\n",
            "renamed to `laser.mount.heading_deg`",
        ),
        (
            "[odometry]\nticks_per_rad = 1\n",
            "renamed to `odometry.ticks_per_deg`",
        ),
    ] {
        let cfg = dir.path().join("robot.toml");
        std::fs::write(&cfg, text).unwrap();
        assert_usage(
            &hw(&["run", "--config", cfg.to_str().unwrap()]),
            &[msg, "robot.toml"],
        );
    }
    // --mount's heading in degrees, printed as [laser.mount] heading_deg.
    let out = hw(&[
        "run",
        "--print-config",
        "--mount",
        "0.2,0,90",
        "--ticks-per-deg",
        "600",
    ]);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let t: toml::Table = text.parse().unwrap();
    assert_eq!(
        t["laser"]["mount"]["heading_deg"].as_float(),
        Some(90.0),
        "{text}"
    );
    assert_eq!(
        t["odometry"]["ticks_per_deg"].as_float(),
        Some(600.0),
        "{text}"
    );
    assert_usage(
        &hw(&[
            "record",
            "--carmen",
            "/tmp/fuzzyloc-never.log",
            "--mount",
            "0,0,400",
        ]),
        &["HEADING_DEG", "±360°"],
    );
}

#[test]
fn hw_replay_usage_errors_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("one.log");
    std::fs::write(&log, "FLASER 3 1 2 3 0 0 0 0 0 0 1.0 h 1.0\n").unwrap();
    let log = log.to_str().unwrap();
    assert_usage(
        &hw(&["replay", "--carmen", log, "--rate", "0"]),
        &["--rate"],
    );
    assert_usage(
        &hw(&["replay", "--carmen", log, "--rate", "nan"]),
        &["--rate"],
    );
    assert_usage(
        &hw(&["replay", "--carmen", log, "--max-log-gap-s", "0"]),
        &["--max-log-gap-s"],
    );
    let missing = dir.path().join("missing.log");
    assert_usage(
        &hw(&["replay", "--carmen", missing.to_str().unwrap()]),
        &["missing.log"],
    );
    let empty = dir.path().join("empty.log");
    std::fs::write(&empty, "# nothing\n").unwrap();
    assert_usage(
        &hw(&["replay", "--carmen", empty.to_str().unwrap()]),
        &["no front-laser scan"],
    );
}

#[test]
fn hw_decode_usage_errors_exit_2() {
    assert_usage(
        &hw(&["decode", "lms", "/nonexistent/capture.hex"]),
        &["capture.hex"],
    );
}

#[test]
fn replay_help_names_no_missing_flag() {
    let out = hw(&["replay", "--help"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(0));
    assert!(!text.contains("fuzzylocd --map"), "{text}");
    assert!(text.contains("fuzzylocd --config"), "{text}");
}
