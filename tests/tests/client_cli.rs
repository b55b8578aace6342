//! The `fuzzyloc` CLI as a real process against a stand-in daemon (same services, same
//! messages, run by the test) and without any daemon: exit codes, JSON output, the PNG, and
//! that control commands reach the daemon with the right values.

use fuzzyloc_e2e::client_support::{
    expected_belief_png_size, fuzzyloc_bin, png_size, run_cli, run_with_watchdog, FakeDaemon,
    FAKE_GRID,
};
use fuzzyloc_e2e::{unique_root, Scratch};
use fuzzyloc_shm::{BeliefHeader, ControlKind};

fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}
fn stdout(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[test]
fn no_daemon_exits_1_and_says_so() {
    let root = unique_root("nodaemon");
    for args in [
        &["pose"][..],
        &["status", "--json"],
        &["relocalize"],
        &["set-pose", "1", "2", "90"],
        &["belief", "--png", "/tmp/never-written.png"],
    ] {
        let o = run_cli(Some(&root), args);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {}", stderr(&o));
        let e = stderr(&o);
        assert!(
            e.contains("no fuzzylocd daemon") && e.contains(&root),
            "{args:?}: {e}"
        );
        assert!(stdout(&o).is_empty(), "{args:?} printed {:?}", stdout(&o));
    }
    assert!(!std::path::Path::new("/tmp/never-written.png").exists());
}

#[test]
fn bad_usage_exits_2() {
    let root = unique_root("usage");
    for args in [
        &["pose", "--bogus"][..],
        &["set-pose", "1", "2"],
        &["set-pose", "1", "two", "3"],
        &["set-pose", "1", "2", "3", "--sigma-xy", "-1"],
        &["set-pose", "1", "2", "3", "--sigma-heading-deg", "0"],
        &["belief"],
        &["belief", "--png", "x.png", "--px-per-m", "0"],
        &["frobnicate"],
        &[],
    ] {
        let o = run_cli(Some(&root), args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(
            !stderr(&o).is_empty(),
            "{args:?}: a usage error must explain itself"
        );
    }
    // An invalid root is a usage error too, and the message names it.
    let o = run_cli(Some("a/b"), &["status"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("a/b"), "{}", stderr(&o));
}

/// Set-pose numbers beyond their documented ranges are usage errors that name
/// the argument, with short numbers.
#[test]
fn set_pose_out_of_range_exits_2_naming_the_argument() {
    let root = unique_root("r14range");
    for (args, name) in [
        (
            &["set-pose", "1", "2", "3", "--sigma-xy", "1e300"][..],
            "--sigma-xy",
        ),
        (
            &["set-pose", "1", "2", "3", "--sigma-xy", "1e-300"],
            "--sigma-xy",
        ),
        (&["set-pose", "1", "2", "1e20"], "HEADING_DEG"),
        (
            &["set-pose", "1", "2", "3", "--sigma-heading-deg", "1e-300"],
            "--sigma-heading-deg",
        ),
        (
            &["set-pose", "1", "2", "3", "--sigma-heading-deg", "500"],
            "--sigma-heading-deg",
        ),
    ] {
        let o = run_cli(Some(&root), args);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {e}");
        assert!(e.contains(name), "{args:?}: {e}");
        assert!(e.len() < 400 && !e.contains("00000000000"), "{args:?}: {e}");
    }
}

/// A map with extreme numbers (one the first scan would fail on) is refused at load, with exit
/// code 2, by `fuzzylocd --check` and by `fuzzyloc eval`.
#[test]
fn an_extreme_map_is_a_configuration_error_everywhere() {
    let dir = Scratch::new();
    let map = dir.write("bad.toml", "walls = [[0,0,10,0],[0,0,1e300,5]]\n");
    let cfg = dir.write(
        "robot.toml",
        &format!(
            "map = {:?}\n[laser_mount]\nx_m = 0\ny_m = 0\nheading_deg = 0\n",
            map.display().to_string()
        ),
    );
    let o = std::process::Command::new(fuzzyloc_e2e::fuzzylocd())
        .arg("--config")
        .arg(&cfg)
        .arg("--check")
        .output()
        .unwrap();
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(e.contains("walls[1]") && e.contains("±10000 m"), "{e}");
    let log = dir.write("one.log", "FLASER 3 1 2 3 0 0 0 0 0 0 1.0 h 1.0\n");
    let o = run_cli(
        None,
        &[
            "eval",
            "--map",
            map.to_str().unwrap(),
            "--carmen",
            log.to_str().unwrap(),
        ],
    );
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(e.contains("walls[1]"), "{e}");
    assert!(!e.contains("panicked"), "{e}");
}

/// The offline commands: a log without a scan, or without enough of them for the subset, and
/// out-of-range `map build` options are usage errors (exit 2), like an unreadable log.
#[test]
fn offline_bad_logs_and_options_exit_2() {
    let dir = Scratch::new();
    let empty = dir.write("no-scan.log", "# a log without scans\n");
    let one = dir.write("one.log", "FLASER 3 1 2 3 0 0 0 0 0 0 1.0 h 1.0\n");
    let out = dir.path().join("built.toml");
    let (e, one, out) = (
        empty.to_str().unwrap(),
        one.to_str().unwrap(),
        out.to_str().unwrap(),
    );
    let build = ["map", "build", "--out", out, "--carmen"];
    for (args, needle) in [
        (
            vec!["eval", "--map", "office", "--carmen", e],
            "no front-laser scan",
        ),
        ([&build[..], &[e]].concat(), "no front-laser scan"),
        (vec!["eval", "--map", "office", "--carmen", one], "need 2"),
        (
            [&build[..], &[one, "--subset", "odd"]].concat(),
            "no scan with a pose",
        ),
        (
            [&build[..], &[one, "--uncertainty-m", "5"]].concat(),
            "--uncertainty-m",
        ),
        (
            [&build[..], &[one, "--max-duplicate-offset-m", "5"]].concat(),
            "--max-duplicate-offset-m",
        ),
    ] {
        let o = run_cli(None, &args);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(
            err.contains(needle) && !err.contains("panicked"),
            "{args:?}: {err}"
        );
    }
    assert!(std::fs::metadata(out).is_err(), "nothing was built");
}

/// No part of an error message appears twice (an error chain does not repeat its causes).
fn assert_no_repeats(msg: &str) {
    let parts: Vec<&str> = msg.trim().split(": ").collect();
    for (i, a) in parts.iter().enumerate() {
        assert!(!parts[i + 1..].contains(a), "{a:?} repeats in {msg:?}");
    }
}

/// Another user gets "permission denied" naming iceoryx2's directory and its
/// owner, not `InternalError`, and the message does not repeat itself. Needs root (to run the
/// CLI as `nobody` with setpriv); as another user the CLI is already that other user, and the
/// message check runs on the no-daemon error instead.
#[test]
fn another_user_gets_permission_denied_once() {
    let root = unique_root("perm");
    // A service of ours exists, so that iceoryx2's directories do too.
    let _d = FakeDaemon::start(&root);
    let is_root = unsafe { libc::geteuid() } == 0;
    let setpriv = std::path::Path::new("/usr/bin/setpriv");
    if !(is_root && setpriv.exists()) {
        let o = run_cli(Some(&unique_root("permnone")), &["status"]);
        assert_no_repeats(&stderr(&o));
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(dir.path(), std::fs::Permissions::from_mode(0o755)).unwrap();
    let bin = dir.path().join("fuzzyloc");
    std::fs::copy(fuzzyloc_bin(), &bin).unwrap();
    let mut cmd = std::process::Command::new(setpriv);
    cmd.args(["--reuid=65534", "--regid=65534", "--clear-groups"])
        .arg(&bin)
        .args(["--root", &root, "status"])
        .env_remove("FUZZYLOC_ROOT");
    let o = run_with_watchdog(cmd);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(
        e.contains("permission denied") && e.contains("uid 65534"),
        "{e}"
    );
    assert!(!e.contains("InternalError"), "{e}");
    assert_no_repeats(&e);
}

#[test]
fn help_teaches_with_examples() {
    let o = run_cli(None, &["--help"]);
    assert_eq!(o.status.code(), Some(0));
    let h = stdout(&o);
    for needle in [
        "Examples:",
        "fuzzyloc set-pose",
        "--root",
        "FUZZYLOC_ROOT",
        "Exit codes",
    ] {
        assert!(h.contains(needle), "--help lacks {needle:?}:\n{h}");
    }
    let o = run_cli(None, &["set-pose", "--help"]);
    assert_eq!(o.status.code(), Some(0));
    assert!(stdout(&o).contains("--sigma-xy"));
}

#[test]
fn root_comes_from_the_environment() {
    let root = unique_root("env");
    let _d = FakeDaemon::start(&root);
    let mut cmd = std::process::Command::new(fuzzyloc_bin());
    cmd.env("FUZZYLOC_ROOT", &root).args(["pose", "--json"]);
    let o = run_with_watchdog(cmd);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    // And --root wins over the environment.
    let mut cmd = std::process::Command::new(fuzzyloc_bin());
    cmd.env("FUZZYLOC_ROOT", &root)
        .args(["--root", &unique_root("other"), "pose"]);
    let o = run_with_watchdog(cmd);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
}

#[test]
fn pose_json_parses_and_carries_the_estimate() {
    let root = unique_root("posejson");
    let _d = FakeDaemon::start(&root);
    let o = run_cli(Some(&root), &["pose", "--json"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let text = stdout(&o);
    assert_eq!(text.lines().count(), 1, "{text}");
    let v: serde_json::Value = serde_json::from_str(text.trim()).expect("valid JSON");
    // The fake daemon starts at (2, 3, 0.5 rad) with a ±6 m box.
    assert_eq!(v["x_m"].as_f64(), Some(2.0));
    assert_eq!(v["y_m"].as_f64(), Some(3.0));
    assert!((v["heading_deg"].as_f64().unwrap() - 0.5f64.to_degrees()).abs() < 1e-9);
    assert_eq!(v["box_max_x_m"].as_f64(), Some(8.0));
    assert_eq!(v["localized"].as_bool(), Some(false));
    assert!(v["seq"].as_u64().unwrap() >= 1);
    assert!(v["hypotheses"].is_array());
    // v2: covariance (1σ = half the fake box), odometry pose, map→odom.
    let cov = &v["covariance"];
    assert_eq!(cov[0][0].as_f64(), Some(9.0), "{cov}");
    assert_eq!(cov[1][1].as_f64(), Some(9.0));
    assert!((cov[2][2].as_f64().unwrap() - 0.01).abs() < 1e-12);
    assert_eq!(cov[0][1].as_f64(), Some(0.0));
    assert_eq!(v["sigma_x_m"].as_f64(), Some(3.0));
    let odom = fuzzyloc_e2e::client_support::fake_odom_pose(2.0, 3.0, 0.5);
    assert!(
        (v["odom"]["x_m"].as_f64().unwrap() - odom.0).abs() < 1e-12,
        "{}",
        v["odom"]
    );
    let (tx, ty, th) = fuzzyloc_e2e::client_support::FAKE_MAP_TO_ODOM;
    let m2o = &v["map_to_odom"];
    assert!((m2o["x_m"].as_f64().unwrap() - tx).abs() < 1e-9, "{m2o}");
    assert!((m2o["y_m"].as_f64().unwrap() - ty).abs() < 1e-9, "{m2o}");
    assert!(
        (m2o["heading_rad"].as_f64().unwrap() - th).abs() < 1e-9,
        "{m2o}"
    );
    // Text form: one line with the numbers.
    let o = run_cli(Some(&root), &["pose"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(stdout(&o).contains("x 2.000 m"), "{}", stdout(&o));
}

#[test]
fn set_pose_and_relocalize_reach_the_daemon() {
    let root = unique_root("ctl");
    let d = FakeDaemon::start(&root);
    let o = run_cli(
        Some(&root),
        &[
            "set-pose",
            "4.5",
            "-0.0",
            "-90",
            "--sigma-xy",
            "0.25",
            "--sigma-heading-deg",
            "5",
        ],
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let o = run_cli(Some(&root), &["pose", "--json"]);
    let v: serde_json::Value = serde_json::from_str(stdout(&o).trim()).unwrap();
    assert_eq!(v["x_m"].as_f64(), Some(4.5));
    assert!((v["heading_deg"].as_f64().unwrap() + 90.0).abs() < 1e-9);
    assert_eq!(v["box_max_x_m"].as_f64(), Some(4.75));
    assert_eq!(v["localized"].as_bool(), Some(true));
    {
        let log = d.log.lock().unwrap();
        let r = log.requests.last().unwrap();
        assert_eq!(r.kind(), Some(ControlKind::SetPose));
        assert!((r.sigma_heading_rad - 5f64.to_radians()).abs() < 1e-12);
        assert_eq!(r.sigma_xy_m, 0.25);
    }
    // Refused outside the map: exit 1 with the daemon's reason.
    let o = run_cli(Some(&root), &["set-pose", "40", "2", "0"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("outside the map"), "{}", stderr(&o));
    let o = run_cli(Some(&root), &["relocalize"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let o = run_cli(Some(&root), &["pose", "--json"]);
    let v: serde_json::Value = serde_json::from_str(stdout(&o).trim()).unwrap();
    assert_eq!(
        v["localized"].as_bool(),
        Some(false),
        "relocalize resets the box"
    );
    let kinds: Vec<_> = d
        .log
        .lock()
        .unwrap()
        .requests
        .iter()
        .map(|r| r.kind())
        .collect();
    assert!(kinds.contains(&Some(ControlKind::Relocalize)));
}

#[test]
fn status_json_parses() {
    let root = unique_root("status");
    let _d = FakeDaemon::start(&root);
    let o = run_cli(Some(&root), &["status", "--json"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_str(stdout(&o).trim()).expect("JSON");
    assert_eq!(v["state"].as_str(), Some("running"));
    assert_eq!(v["x_m"].as_f64(), Some(2.0));
    assert!(v["scans_seen"].as_u64().unwrap() >= 1);
    let o = run_cli(Some(&root), &["status"]);
    assert_eq!(o.status.code(), Some(0));
    assert!(stdout(&o).contains("state       running"), "{}", stdout(&o));
}

#[test]
fn belief_png_has_the_documented_size() {
    let root = unique_root("belief");
    let _d = FakeDaemon::start(&root);
    let dir = Scratch::new();
    let png = dir.path().join("b.png");
    let png_s = png.to_str().unwrap();
    let o = run_cli(
        Some(&root),
        &[
            "belief",
            "--png",
            png_s,
            "--px-per-m",
            "20",
            "--margin",
            "7",
            "--json",
        ],
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_str(stdout(&o).trim()).expect("JSON");
    let (w, h, cell, ox, oy) = FAKE_GRID;
    let header = BeliefHeader {
        width: w,
        height: h,
        cell_size_m: cell,
        origin_x_m: ox,
        origin_y_m: oy,
        ..Default::default()
    };
    let expected = expected_belief_png_size(&header, 20.0, 7);
    // 25 × 0.5 m × 20 px/m + 14 = 264 plus the frame (64 left, 190 right);
    // 18 × 0.5 × 20 + 14 = 194 plus the frame (34 above, 48 below).
    assert_eq!(expected, (264 + 64 + 190, 194 + 34 + 48));
    assert_eq!(png_size(&png), expected);
    assert_eq!(v["width_px"].as_u64(), Some(264 + 64 + 190));
    assert_eq!(v["grid_width"].as_u64(), Some(w as u64));
    // The heat map is drawn: the pixel at the belief's peak (the pose, 2, 3) is dark in grey,
    // a far corner of the grid is light.
    let img = image::open(&png).unwrap().to_rgba8();
    let (left, top) = (64.0, 34.0);
    let px = |x_m: f64, y_m: f64| {
        let c = left + 7.0 + (x_m - (ox - cell / 2.0)) * 20.0;
        let r = top + 7.0 + ((oy - cell / 2.0 + h as f64 * cell) - y_m) * 20.0;
        img.get_pixel(c as u32, r as u32).0
    };
    assert!(px(2.3, 3.3)[0] < 60, "peak {:?}", px(2.3, 3.3));
    assert!(px(12.0, 8.5)[0] > 200, "corner {:?}", px(12.0, 8.5));
    // The frame: tick labels of the axes in metres left of and below the heat map, the title
    // above, and on the right the colour scale, possibility 1 (black in grey) at its top and 0
    // (white) at its bottom, and the legend (the estimate in red).
    let dark = |x0: u32, y0: u32, x1: u32, y1: u32| {
        (y0..y1)
            .flat_map(|y| (x0..x1).map(move |x| (x, y)))
            .filter(|&(x, y)| img.get_pixel(x, y).0[0] < 128)
            .count()
    };
    let (cw, ch) = (264, 194);
    assert!(dark(0, 34, 62, 34 + ch) > 30, "no y axis labels");
    assert!(
        dark(64, 34 + ch + 2, 64 + cw, 34 + ch + 48) > 30,
        "no x axis labels"
    );
    assert!(dark(64, 0, 64 + cw, 32) > 30, "no title");
    let bar_x = 64 + cw + 12 + 66 + 15;
    assert!(img.get_pixel(bar_x, 34 + 10).0[0] < 40, "colour bar top");
    let right = (64 + cw..img.width()).flat_map(|x| (0..img.height()).map(move |y| (x, y)));
    let red = right
        .filter(|&(x, y)| {
            let p = img.get_pixel(x, y).0;
            p[0] > 180 && p[1] < 80 && p[2] < 80
        })
        .count();
    assert!(red > 10, "no estimate in the legend");
    // With a map the picture covers the map too (the office is 12.5 × 9.1 m, larger than
    // the fake grid): still a valid PNG, at least as large.
    let png2 = dir.path().join("m.png");
    let o = run_cli(
        Some(&root),
        &[
            "belief",
            "--png",
            png2.to_str().unwrap(),
            "--map",
            "office",
            "--px-per-m",
            "20",
        ],
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let (w2, h2) = png_size(&png2);
    assert!(w2 >= 250 && h2 >= 182, "{w2}×{h2}");
    // An unknown map is reported before anything is drawn.
    let o = run_cli(
        Some(&root),
        &[
            "belief",
            "--png",
            png2.to_str().unwrap(),
            "--map",
            "no-such-map",
        ],
    );
    // A usage error (exit 2), not a runtime failure.
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("no-such-map") && stderr(&o).contains("office"));
}

#[test]
fn watch_redraws_then_stops_with_count() {
    let root = unique_root("watch");
    let _d = FakeDaemon::start(&root);
    let o = run_cli(Some(&root), &["watch", "--count", "3"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let out = stdout(&o);
    assert_eq!(out.matches("\x1b[H\x1b[2J").count(), 3, "three redraws");
    assert!(out.contains("fuzzyloc watch: root"), "{out}");
    assert!(out.contains("x 2.000 m"), "{out}");
}

#[test]
fn pose_follow_streams_json_lines_until_sigint() {
    use std::io::BufRead;
    let root = unique_root("follow");
    let _d = FakeDaemon::start(&root);
    let mut child = std::process::Command::new(fuzzyloc_bin())
        .env_remove("FUZZYLOC_ROOT")
        .args(["--root", &root, "pose", "--follow", "--json"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("spawn");
    let out = child.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(out).lines() {
            if tx.send(line.expect("utf-8 line")).is_err() {
                break;
            }
        }
    });
    let mut seqs = Vec::new();
    while seqs.len() < 3 {
        let line = rx
            .recv_timeout(fuzzyloc_e2e::WATCHDOG)
            .expect("watchdog: no pose line");
        let v: serde_json::Value = serde_json::from_str(&line).expect("each line is JSON");
        assert!(
            v["latency_us"].is_number() || v["latency_us"].is_null(),
            "{v}"
        );
        seqs.push(v["seq"].as_u64().unwrap());
    }
    assert!(
        seqs.windows(2).all(|w| w[1] > w[0]),
        "one line per new pose: {seqs:?}"
    );
    // SAFETY: signalling our own child.
    unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGINT) };
    let start = std::time::Instant::now();
    let status = loop {
        if let Some(st) = child.try_wait().unwrap() {
            break st;
        }
        if start.elapsed() > fuzzyloc_e2e::WATCHDOG {
            let _ = child.kill();
            panic!("watchdog: pose --follow ignored SIGINT");
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    };
    assert_eq!(status.code(), Some(0), "Ctrl-C ends --follow cleanly");
}

#[test]
fn latency_reports_ordered_percentiles() {
    let root = unique_root("latency");
    let _d = FakeDaemon::start(&root);
    let o = run_cli(Some(&root), &["latency", "--count", "5", "--json"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_str(stdout(&o).trim()).expect("JSON");
    assert_eq!(v["n"].as_u64(), Some(5));
    let q = |k: &str| v[k].as_f64().unwrap_or_else(|| panic!("{k} in {v}"));
    assert!(0.0 <= q("median_us") && q("median_us") <= q("p90_us"));
    assert!(q("p90_us") <= q("p99_us") && q("p99_us") <= q("max_us"));
    let o = run_cli(Some(&root), &["latency", "--count", "0"]);
    assert_eq!(o.status.code(), Some(2), "a count of 0 is a usage error");
}

/// The offline commands do not offer the daemon-only --root and --timeout;
/// the daemon commands take them before or after the command, after winning.
#[test]
fn offline_commands_do_not_offer_root_and_timeout() {
    for args in [
        &["eval", "--help"][..],
        &["map", "--help"],
        &["map", "build", "--help"],
        &["map", "render", "--help"],
    ] {
        let o = run_cli(None, args);
        assert_eq!(o.status.code(), Some(0), "{args:?}: {}", stderr(&o));
        let h = stdout(&o);
        assert!(
            !h.contains("--root") && !h.contains("--timeout"),
            "{args:?} offers a daemon option:\n{h}"
        );
    }
    for cmd in [
        "pose",
        "status",
        "relocalize",
        "set-pose",
        "belief",
        "watch",
        "latency",
    ] {
        let o = run_cli(None, &[cmd, "--help"]);
        let h = stdout(&o);
        assert!(
            h.contains("--root") && h.contains("--timeout"),
            "{cmd}:\n{h}"
        );
    }
}

#[test]
fn root_after_the_command_wins_over_the_one_before() {
    let root = unique_root("after");
    let _d = FakeDaemon::start(&root);
    let mut cmd = std::process::Command::new(fuzzyloc_bin());
    cmd.env_remove("FUZZYLOC_ROOT").args([
        "--root",
        &unique_root("before"),
        "pose",
        "--root",
        &root,
        "--timeout",
        "10",
        "--json",
    ]);
    let o = run_with_watchdog(cmd);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let mut cmd = std::process::Command::new(fuzzyloc_bin());
    cmd.env("FUZZYLOC_ROOT", unique_root("env"))
        .args(["status", "--root", &root, "--json"]);
    let o = run_with_watchdog(cmd);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    // A meaningless timeout after the command is refused like one before it.
    let o = run_cli(Some(&root), &["status", "--timeout", "0"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}
