//! `fuzzylocd`: the fuzzyloc localizer daemon. Exit codes: 0 clean stop (SIGINT/SIGTERM),
//! 1 runtime failure, 2 bad usage or configuration.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use fuzzyloc_core::grid::BuildProgress;
use fuzzyloc_daemon::cache::GridCache;
use fuzzyloc_daemon::config::{default_config_text, CacheDir};
use fuzzyloc_daemon::{force_clean, run, DaemonConfig, RunError};

/// The fuzzyloc localizer daemon: subscribes to laser scans and odometry of one robot
/// (iceoryx2 services `fuzzyloc/<root>/scan` and `/odometry`), runs the fuzzy-segment
/// localizer on every scan, publishes `/pose`, `/lps`, `/belief` and a 1 Hz `/daemon_status`,
/// and answers control requests on `/control` (relocalize, set pose, belief snapshot, status).
///
/// Start with the documented defaults:  fuzzylocd --print-config > robot.toml
/// then edit `map` and `[laser_mount]`, check it with  fuzzylocd --config robot.toml --check
/// and run  fuzzylocd --config robot.toml.  Logs go to stderr (filter: RUST_LOG=debug; the
/// older FUZZYLOC_LOG, when set, wins over RUST_LOG).
/// Stop it with Ctrl-C or SIGTERM; it saves the last reliable pose if `state_file` is set.
#[derive(Debug, Parser)]
#[command(name = "fuzzylocd", version, verbatim_doc_comment)]
struct Args {
    /// The daemon's TOML configuration (see --print-config for every key and its default).
    #[arg(long, value_name = "FILE", required_unless_present = "print_config")]
    config: Option<PathBuf>,
    /// Override the config's `root` (the robot name in service names).
    #[arg(long, value_name = "NAME")]
    root: Option<String>,
    /// Validate the configuration (and build the localizer, or take it from the grid cache;
    /// nothing is written), then exit.
    #[arg(long)]
    check: bool,
    /// Print a complete configuration with every default value and exit.
    #[arg(long)]
    print_config: bool,
    /// Before starting, remove this root's daemon services by force (pose, lps, belief,
    /// daemon_status, control). Only for services left broken by a crash during their creation
    /// (open errors such as HangsInCreation); refused while a daemon serves the root.
    #[arg(long)]
    force_clean: bool,
}

fn main() -> ExitCode {
    let args = Args::parse(); // usage errors exit with code 2
    if args.print_config {
        print!("{}", default_config_text());
        return ExitCode::SUCCESS;
    }
    init_logging();
    let path = args.config.expect("clap requires --config");
    let mut config = match DaemonConfig::from_file(&path) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("fuzzylocd: bad configuration: {e}");
            return ExitCode::from(2);
        }
    };
    if let Some(root) = args.root {
        if let Err(e) = fuzzyloc_shm::Root::new(&root) {
            eprintln!("fuzzylocd: --root: {e}");
            return ExitCode::from(2);
        }
        config.root = root;
    }
    // Where iceoryx2's files go is configuration too: refuse an untrusted directory at once.
    if let Err(e) = fuzzyloc_shm::services::ipc_config() {
        eprintln!("fuzzylocd: {e}");
        return ExitCode::from(2);
    }
    // And so is where the grid cache lives.
    let cache_env = std::env::var_os("CACHE_DIRECTORY");
    let cache = match config.cache_dir.resolve(cache_env.as_deref()) {
        None => None,
        Some(dir) => match GridCache::open(&dir, &config.root) {
            Ok(c) => Some(c),
            Err(e) => {
                let from = match config.cache_dir {
                    CacheDir::Default => " (from $CACHE_DIRECTORY)",
                    _ => "",
                };
                eprintln!("fuzzylocd: cache_dir{from} {e}");
                return ExitCode::from(2);
            }
        },
    };
    if args.check {
        // Builds the localizer (or takes it from the cache), but writes nothing.
        let progress = BuildProgress::new();
        return match fuzzyloc_daemon::cache::localizer(&config, cache.as_ref(), &progress, false) {
            Ok(_) => {
                println!("{}: ok", path.display());
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("fuzzylocd: bad configuration: {}: {e}", path.display());
                ExitCode::from(2)
            }
        };
    }
    if args.force_clean {
        let root = fuzzyloc_shm::Root::new(&config.root).expect("validated root");
        match force_clean(&root) {
            Ok(removed) if removed.is_empty() => tracing::info!("--force-clean: nothing to remove"),
            Ok(removed) => tracing::info!("--force-clean removed {}", removed.join(", ")),
            Err(e) => {
                eprintln!("fuzzylocd: --force-clean: {e}");
                return ExitCode::from(1);
            }
        }
    }
    match run(config, cache) {
        Ok(()) => ExitCode::SUCCESS,
        Err(RunError::Build(e)) => {
            eprintln!("fuzzylocd: bad configuration: {}: {e}", path.display());
            ExitCode::from(2)
        }
        Err(e) => {
            eprintln!("fuzzylocd: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}

fn init_logging() {
    use tracing_subscriber::EnvFilter;
    let (fz, rust) = (
        std::env::var("FUZZYLOC_LOG").ok(),
        std::env::var("RUST_LOG").ok(),
    );
    let (spec, source) = fuzzyloc_daemon::logging::filter_spec(fz.as_deref(), rust.as_deref());
    let (filter, bad) = match EnvFilter::try_new(&spec) {
        Ok(f) => (f, None),
        Err(e) => (
            EnvFilter::new(fuzzyloc_daemon::logging::DEFAULT_FILTER),
            Some(e),
        ),
    };
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
    if let Some(e) = bad {
        tracing::warn!("{source}={spec:?} is not a valid log filter ({e}); logging at info");
    }
    fuzzyloc_shm::iceoryx2::prelude::set_log_level_from_env_or(
        fuzzyloc_shm::iceoryx2::prelude::LogLevel::Warn,
    );
}
