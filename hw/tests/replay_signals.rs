//! `fuzzyloc-hw replay` ends on SIGINT/SIGTERM while it waits between scans,
//! and a jump in the log's time longer than `--max-log-gap-s` is reported and skipped.
//! Watchdogs only, no timing assertions.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

const WATCHDOG: Duration = Duration::from_secs(60);

/// Three scans 0.1 s apart, then a three-hour jump, then one more.
fn jumpy_log() -> String {
    let line = |t: f64| format!("FLASER 3 1 2 3 0 0 0 0 0 0 {t} h {t}\n");
    [10.0, 10.1, 10.2, 10_810.2]
        .iter()
        .map(|&t| line(t))
        .collect()
}

struct Replay {
    child: Child,
    lines: mpsc::Receiver<String>,
    seen: Vec<String>,
}

impl Replay {
    fn spawn(log: &std::path::Path, root: &str, extra: &[&str]) -> Replay {
        let mut child = Command::new(env!("CARGO_BIN_EXE_fuzzyloc-hw"))
            .args([
                "replay",
                "--startup-delay-s",
                "0",
                "--root",
                root,
                "--carmen",
            ])
            .arg(log)
            .args(extra)
            .env("RUST_LOG", "info")
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn replay");
        let (tx, lines) = mpsc::channel();
        let err = child.stderr.take().unwrap();
        std::thread::spawn(move || {
            for l in BufReader::new(err).lines().map_while(Result::ok) {
                if tx.send(l).is_err() {
                    break;
                }
            }
        });
        Replay {
            child,
            lines,
            seen: Vec::new(),
        }
    }
    /// Waits (under the watchdog) for a stderr line containing `needle`.
    fn wait_line(&mut self, needle: &str) {
        let end = Instant::now() + WATCHDOG;
        while Instant::now() < end {
            if let Ok(l) = self.lines.recv_timeout(Duration::from_millis(100)) {
                let hit = l.contains(needle);
                self.seen.push(l);
                if hit {
                    return;
                }
            }
        }
        let _ = self.child.kill();
        panic!("watchdog: no {needle:?} in {:#?}", self.seen);
    }
    fn wait_exit(&mut self) -> ExitStatus {
        let end = Instant::now() + WATCHDOG;
        while Instant::now() < end {
            if let Some(s) = self.child.try_wait().unwrap() {
                while let Ok(l) = self.lines.recv_timeout(Duration::from_millis(200)) {
                    self.seen.push(l);
                }
                return s;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.child.kill();
        panic!("watchdog: replay still running; stderr {:#?}", self.seen);
    }
    fn stderr(&self) -> String {
        self.seen.join("\n")
    }
}

fn root(tag: &str) -> String {
    format!("r14{tag}{}", std::process::id())
}

#[test]
fn replay_stops_on_sigterm_and_sigint_while_waiting() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("jumpy.log");
    std::fs::write(&log, jumpy_log()).unwrap();
    for (sig, tag) in [(libc::SIGTERM, "term"), (libc::SIGINT, "int")] {
        // With the gap allowed, the replay waits three hours before its fourth scan.
        let mut r = Replay::spawn(&log, &root(tag), &["--max-log-gap-s", "100000"]);
        r.wait_line("replaying under");
        unsafe { libc::kill(r.child.id() as i32, sig) };
        let status = r.wait_exit();
        assert_eq!(status.code(), Some(0), "{}", r.stderr());
        assert!(r.stderr().contains("stopped by signal"), "{}", r.stderr());
    }
}

#[test]
fn replay_reports_and_skips_a_jump_in_the_logs_time() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("jumpy.log");
    std::fs::write(&log, jumpy_log()).unwrap();
    let mut r = Replay::spawn(&log, &root("gap"), &["--rate", "10"]);
    let status = r.wait_exit();
    let err = r.stderr();
    assert_eq!(status.code(), Some(0), "{err}");
    assert!(err.contains("jumps by 10800.0 s before line 4"), "{err}");
    assert!(err.contains("replayed 4 scans"), "{err}");
    assert!(err.contains("1 time jumps skipped"), "{err}");
}
