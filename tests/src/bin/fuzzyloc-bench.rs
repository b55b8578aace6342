//! `fuzzyloc-bench`: the hardware-in-loop bench. Runs a scenario through the real processes
//! (emulated devices → `fuzzyloc-hw` → `fuzzylocd`), scores the published poses against the
//! simulator's ground truth and writes a report folder.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use clap::Parser;
use fuzzyloc_e2e::bench::run::{self, RunOptions};
use fuzzyloc_e2e::bench::scenarios::BUILTIN;

/// Hardware-in-loop bench: emulated SICK LMS and wheel encoders on pseudo-terminals, the real
/// `fuzzyloc-hw` serial driver, the real `fuzzylocd` daemon, and a scorer that compares every
/// published pose with the simulator's ground truth.
///
/// It starts and supervises all processes (each in its own process group, with a private
/// service root and device directory), shows a progress line, stops everything at the end or on
/// Ctrl-C, and writes a report folder:
///
///   report.json      the metrics (position/heading error after convergence, convergence,
///                    truth-in-box ratio, cycle and end-to-end latency, overruns, skipped and
///                    lost scans, hw status counters)
///   run.json         the run (scenario, duration, root) and the checks of the targets
///   trajectory.png   map with the true (green) and estimated (red) paths, uncertainty boxes;
///                    axes in metres, legend
///   errors.png       position (m) and heading (degrees) error over time (s), phases shaded,
///                    the scenario's targets as labelled dashed lines, legend
///   beliefs.png      belief snapshots with the segments seen; axes in metres, colour scale
///                    of the possibility, legend
///   errors.csv       per-scan errors; scenario.toml, fuzzylocd.toml and logs/ of the run
///
/// Examples:
///   cargo run --release --bin fuzzyloc-bench -- office
///   fuzzyloc-bench office-kidnap --out /tmp/kidnap
///   fuzzyloc-bench my-scenario.toml --duration 30 --json | jq .position_error_m
///
/// The processes it drives (fuzzyloc-emu, fuzzyloc-hw, fuzzylocd) must be next to this
/// executable; under `cargo run` they are built when missing (`cargo build --release --bins`).
#[derive(Debug, Parser)]
#[command(name = "fuzzyloc-bench", version, verbatim_doc_comment)]
struct Args {
    /// A built-in scenario (office, basement, office-kidnap, office-faults) or a scenario file
    /// (format: hw/sim/src/scenario.rs).
    #[arg(required_unless_present = "list")]
    scenario: Option<String>,
    /// Report folder [default: reports/<scenario>-<UTC timestamp>].
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Run for this many seconds instead of the scenario's duration (counted from the
    /// emulator's start, the time base of the scenario's events; the hw process needs a few
    /// seconds to initialise the LMS before the first scan).
    #[arg(long, value_name = "S")]
    duration: Option<f64>,
    /// Scale the robot's driving and turning speeds (a shortened run covering more path).
    #[arg(long, value_name = "X", default_value_t = 1.0)]
    speed: f64,
    /// Print report.json on stdout (the progress line and messages stay on stderr).
    #[arg(long)]
    json: bool,
    /// No progress line.
    #[arg(long, short)]
    quiet: bool,
    /// Exit with code 3 when a target of the scenario is missed.
    #[arg(long)]
    check: bool,
    /// List the built-in scenarios and exit.
    #[arg(long)]
    list: bool,
}

fn main() -> ExitCode {
    let args = Args::parse();
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                // iceoryx2's "no config file, defaults used" is expected here.
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn,iceoryx2=error")),
        )
        .init();
    if args.list {
        for (name, text) in BUILTIN {
            let first = text.lines().next().unwrap_or("").trim_start_matches("# ");
            println!("{name:15} {first}");
        }
        return ExitCode::SUCCESS;
    }
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        if let Err(e) = ctrlc::set_handler(move || stop.store(true, Ordering::Relaxed)) {
            eprintln!("fuzzyloc-bench: cannot install the Ctrl-C handler: {e}");
        }
    }
    let opts = RunOptions {
        scenario: args.scenario.expect("clap requires it"),
        out: args.out,
        duration_s: args.duration,
        speed: args.speed,
        progress: !args.quiet,
        first_pose_timeout_s: 30.0,
    };
    match run::run(&opts, stop) {
        Ok(o) => {
            eprintln!(
                "fuzzyloc-bench: {} ({:.0} s, {} scans)",
                o.scenario, o.duration_s, o.report.scans
            );
            for t in &o.targets {
                eprintln!(
                    "  {} {:38} target {:12} measured {}",
                    if t.met { "ok  " } else { "MISS" },
                    t.name,
                    t.target,
                    t.measured
                );
            }
            eprintln!("report: {}", o.report_dir.join("report.json").display());
            eprintln!("figures: {}", o.report_dir.display());
            if args.json {
                match serde_json::to_string_pretty(&o.report) {
                    Ok(j) => println!("{j}"),
                    Err(e) => {
                        eprintln!("fuzzyloc-bench: {e}");
                        return ExitCode::FAILURE;
                    }
                }
            }
            if args.check && o.targets.iter().any(|t| !t.met) {
                return ExitCode::from(3);
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("fuzzyloc-bench: {e:#}");
            ExitCode::from(fuzzyloc_exit::exit_code(&e))
        }
    }
}
