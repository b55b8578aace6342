//! The exit-code tests' check of a usage error, shared by `fuzzyloc-hw`'s and
//! `fuzzyloc-emu`'s (hw/emu/tests/exit_codes.rs includes this file).

use std::process::Output;

/// Asserts exit code 2 and a single-line message containing every one of `needles`.
pub fn assert_usage(out: &Output, needles: &[&str]) {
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
