//! `fuzzyloc-hw`: the device side of fuzzyloc.
//!
//! * `fuzzyloc-hw run` reads a SICK LMS 2xx and a wheel-odometry bridge (ros_arduino_bridge or
//!   iRobot rFLEX) over serial ports and publishes scans, odometry and a 1 Hz status over
//!   iceoryx2 (`fuzzyloc/<root>/{scan,odometry,hw_status}`).
//! * `fuzzyloc-hw decode lms|rflex|arduino FILE` decodes a capture into one JSON object per
//!   frame or event.
//! * `fuzzyloc-hw replay …` replays a CARMEN log (`replay.rs`).
//! * `fuzzyloc-hw record --carmen OUT.log.gz` records the live samples as one (`record.rs`).

mod decode;
mod record;
mod replay;
mod run;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(
    name = "fuzzyloc-hw",
    version,
    about = "Serial device bridges for fuzzyloc: SICK LMS 2xx laser, wheel odometry, capture decoder",
    long_about = "Serial device bridges for fuzzyloc.\n\n\
        `run` initialises a SICK LMS 2xx (power-up or probe over a list of rates, switch to the \
        target rate, variant, units, continuous mode) and polls a wheel-odometry bridge, and \
        publishes zero-copy samples over iceoryx2 under fuzzyloc/<root>/.\n\n\
        Examples:\n  \
        fuzzyloc-hw run --laser-port /dev/ttyUSB0 --laser-baud 500000 --variant 180/0.5 \
        --odometry arduino --odometry-port /dev/ttyACM0 --ticks-per-m 4000 --track-width 0.42\n  \
        fuzzyloc-hw run --config robot.toml\n  \
        fuzzyloc-hw record --carmen run.log.gz --mount 0.2,0,0\n  \
        fuzzyloc-hw decode lms capture.hex | jq 'select(.kind==\"scan\") | .n_values'"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the bridges and publish over iceoryx2 (Ctrl-C / SIGTERM to stop).
    Run(Box<run::RunArgs>),
    /// Decode a capture file (raw bytes or whitespace-separated hex) into JSON lines.
    Decode(decode::DecodeArgs),
    /// Replay a CARMEN log as if it came from the hardware.
    Replay(replay::ReplayArgs),
    /// Record the live scans, odometry and truth as a CARMEN log (Ctrl-C / SIGTERM to stop).
    Record(record::RecordArgs),
}

/// Exit codes: 0 ok, 1 runtime failure, 2 usage or configuration error (clap's own usage
/// errors exit 2 too).
/// Logs to stderr through `tracing` (`RUST_LOG`, default `info`); a second call is a no-op.
fn init_logging() {
    let _ = tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .try_init();
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let r = match &cli.command {
        Command::Run(a) => run::run(a),
        Command::Decode(a) => decode::run(a),
        Command::Replay(a) => replay::run(a),
        Command::Record(a) => record::run(a),
    };
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("fuzzyloc-hw: error: {e:#}");
            ExitCode::from(fuzzyloc_exit::exit_code(&e))
        }
    }
}
