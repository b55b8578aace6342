//! The `fuzzyloc-emu` process: ready line, links at the given paths, an rFLEX bridge that
//! reports at the requested period (checked on the emulator's own timestamps; the wall-clock
//! limits are watchdogs for hangs), a ros_arduino_bridge that answers, and a clean exit on
//! SIGTERM that removes its links and prints the summary.

use std::io::{BufRead, BufReader, Read};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use fuzzyloc_codecs::rflex::{self, Message, MotReport, PacketDeframer, PacketEvent};
use fuzzyloc_hw::serial::{Link, SerialLink, SerialOptions};

fn emu() -> Command {
    Command::new(env!("CARGO_BIN_EXE_fuzzyloc-emu"))
}

fn wait_ready(child: &mut std::process::Child) -> serde_json::Value {
    let out = child.stdout.as_mut().unwrap();
    let mut line = String::new();
    BufReader::new(out).read_line(&mut line).unwrap();
    serde_json::from_str(&line).unwrap_or_else(|e| panic!("ready line {line:?}: {e}"))
}

fn term(child: &mut std::process::Child) -> serde_json::Value {
    // SAFETY: kill(2) on our own child's pid.
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let status = child.wait().unwrap();
    assert!(status.success(), "{status:?}");
    let mut rest = String::new();
    child
        .stdout
        .as_mut()
        .unwrap()
        .read_to_string(&mut rest)
        .unwrap();
    serde_json::from_str(rest.lines().last().unwrap()).unwrap()
}

fn open(path: &Path, baud: u32) -> SerialLink {
    SerialLink::open(
        path,
        SerialOptions {
            baud,
            ..SerialOptions::default()
        },
    )
    .unwrap()
}

#[test]
fn rflex_process_reports_at_the_requested_period_and_cleans_up_on_sigterm() {
    let dir = tempfile::tempdir().unwrap();
    let (lms, enc) = (dir.path().join("lms0"), dir.path().join("enc0"));
    let mut child = emu()
        .args([
            "--lms",
            lms.to_str().unwrap(),
            "--encoders",
            enc.to_str().unwrap(),
        ])
        .args([
            "--encoder-kind",
            "rflex",
            "--no-truth",
            "--json",
            "--duration",
            "30",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let ready = wait_ready(&mut child);
    assert_eq!(ready["ready"], true);
    assert!(std::fs::read_link(&lms).unwrap().starts_with("/dev/pts"));
    let mut link = open(&enc, 115_200);
    let mut req = Vec::new();
    // 50000 µs → 20 Hz, both axes.
    rflex::encode_host(
        &Message::MotSystemReportReq {
            period: 50_000,
            axis_mask: 3,
        },
        0,
        &mut req,
    );
    link.write_all(&req).unwrap();
    // Read a second's worth of reports; the time limit is a watchdog for a hang only. The
    // period is checked on the emulator's own clock: each report's timestamp (µs of simulation
    // time, the rFLEX `timestamp` field).
    let mut d = PacketDeframer::new();
    let mut buf = [0u8; 512];
    let mut reports = Vec::new();
    let watchdog = Instant::now() + Duration::from_secs(30);
    while reports.iter().filter(|r: &&MotReport| r.axis == 0).count() < 21 {
        assert!(
            Instant::now() < watchdog,
            "{} reports in 30 s",
            reports.len()
        );
        let n = link
            .read_timeout(&mut buf, Duration::from_millis(20))
            .unwrap();
        d.push(&buf[..n]);
        while let Some(ev) = d.pop() {
            if let PacketEvent::Packet(p) = ev {
                if let Ok(Message::MotSystemReport(r)) = Message::from_packet(&p) {
                    reports.push(r);
                }
            }
        }
    }
    assert!(reports.iter().any(|r| r.axis == 1));
    let ax0: Vec<&MotReport> = reports.iter().filter(|r| r.axis == 0).collect();
    // Both axes of a pair are stamped alike.
    for r in reports.iter().filter(|r| r.axis == 1) {
        assert!(ax0.iter().any(|a| a.timestamp == r.timestamp), "{r:?}");
    }
    assert!(
        ax0.windows(2).all(|w| w[1].position >= w[0].position),
        "the robot drives forward first: {ax0:?}"
    );
    drop(link);
    let summary = term(&mut child);
    // A report is sent at the first iteration of the emulator's loop at or after its slot
    // (slots 50 ms apart, a slot missed only when a loop gap spans it, and no backlog): on the
    // emulator's clock each gap is a whole number of periods, late by at most the longest gap
    // between two of its iterations, which the emulator reports.
    let late_us = summary["max_loop_gap_ms"].as_f64().unwrap() * 1e3 + 1.0;
    for w in ax0.windows(2) {
        let gap_us = f64::from(w[1].timestamp.wrapping_sub(w[0].timestamp));
        let periods = (gap_us / 50_000.0).round();
        assert!(
            periods >= 1.0 && (gap_us - periods * 50_000.0).abs() <= late_us,
            "report gap {gap_us} µs at a 50000 µs period (loop gaps up to {late_us} µs)"
        );
        assert!(
            periods == 1.0 || late_us >= 50_000.0,
            "a slot skipped without a loop gap of a period: {gap_us} µs"
        );
    }
    let pairs = ax0.len();
    assert!(summary["bridge"]["reports_sent"].as_u64().unwrap() >= 2 * pairs as u64);
    assert!(
        std::fs::symlink_metadata(&lms).is_err() && std::fs::symlink_metadata(&enc).is_err(),
        "links removed"
    );
}

#[test]
fn arduino_process_answers_and_bad_flags_are_usage_errors() {
    let dir = tempfile::tempdir().unwrap();
    let enc = dir.path().join("enc0");
    let mut child = emu()
        .args([
            "--no-lms",
            "--encoders",
            enc.to_str().unwrap(),
            "--no-truth",
            "--json",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    wait_ready(&mut child);
    let mut link = open(&enc, 57_600);
    link.write_all(b"b\r").unwrap();
    let mut got = Vec::new();
    let mut buf = [0u8; 64];
    // Until the reply is complete; the time limit is a watchdog for a hang only.
    let watchdog = Instant::now() + Duration::from_secs(30);
    while !got.ends_with(b"\r\n") && Instant::now() < watchdog {
        let n = link
            .read_timeout(&mut buf, Duration::from_millis(20))
            .unwrap();
        got.extend_from_slice(&buf[..n]);
    }
    assert_eq!(got, b"57600\r\n");
    drop(link);
    let summary = term(&mut child);
    assert!(summary["lms"].is_null(), "no LMS with --no-lms");

    let out = emu()
        .args(["--unplug", "laser:1:2", "--no-lms", "--no-encoders"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown device \"laser\""));
    let out = emu()
        .args(["--kidnap", "1:2:3", "--no-lms"])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("expected 4 numbers"));
    let out = emu()
        .args(["--lms-baud", "57600", "--no-lms"])
        .output()
        .unwrap();
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("lms.baud: 57600 is not an LMS baud"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
