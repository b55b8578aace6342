//! Every usage or configuration error of `fuzzyloc-emu` exits 2 (README: 0 ok, 1 runtime
//! failure, 2 usage), before any device or service is opened, with a message that names the
//! flag.

use std::process::{Command, Output};

#[path = "../../tests/usage/mod.rs"]
mod usage;
use usage::assert_usage;

fn emu(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_fuzzyloc-emu"))
        .args(args)
        .output()
        .expect("run fuzzyloc-emu")
}

#[test]
fn emu_usage_errors_exit_2() {
    assert_usage(&emu(&["--crc-rate", "2", "--no-truth"]), &["--crc-rate"]);
    assert_usage(&emu(&["--scenario", "/nonexistent/s.toml"]), &["s.toml"]);
}
