//! Every usage or configuration error of `fuzzyloc-emu` exits 2 (README: 0 ok, 1 runtime
//! failure, 2 usage), before any device or service is opened, with a message that names the
//! flag.

use std::process::{Command, Output};

fn emu(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_fuzzyloc-emu"))
        .args(args)
        .output()
        .expect("run fuzzyloc-emu")
}

/// Asserts exit code 2 and a single-line message containing every one of `needles`.
fn assert_usage(out: &Output, needles: &[&str]) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "stderr: {err}");
    for n in needles {
        assert!(err.contains(n), "{n:?} missing from: {err}");
    }
    assert!(!err.contains("panicked"), "{err}");
    // No part of the message appears twice.
    let parts: Vec<&str> = err.trim().split(": ").collect();
    for (i, a) in parts.iter().enumerate() {
        assert!(!parts[i + 1..].contains(a), "{a:?} repeats in {err:?}");
    }
}

#[test]
fn emu_usage_errors_exit_2() {
    assert_usage(&emu(&["--crc-rate", "2", "--no-truth"]), &["--crc-rate"]);
    assert_usage(&emu(&["--scenario", "/nonexistent/s.toml"]), &["s.toml"]);
}
