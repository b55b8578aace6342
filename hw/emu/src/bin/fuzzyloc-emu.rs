//! `fuzzyloc-emu`: serial device emulators (SICK LMS 2xx, ros_arduino_bridge or rFLEX) on ptys
//! with stable symlinks, sensing a simulated world; ground truth over iceoryx2.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use anyhow::{bail, Context, Result};
use clap::Parser;
use fuzzyloc_emu::faults::FaultConfig;
use fuzzyloc_emu::{EmuOptions, Emulator, ShmTruth};
use fuzzyloc_sim::scenario::{BridgeKind, Device, Event, EventKind, Scenario};

const EXAMPLE: &str = include_str!("../../../scenarios/example.toml");

/// Emulated serial devices for the hardware-in-loop bench.
///
/// Creates one pseudo-terminal per device and a symlink to it at the path you give (like
/// socat's `link=`), so `fuzzyloc-hw` opens `--lms`/`--encoders` exactly as it would open
/// /dev/ttyUSB0. The LMS powers up at 9600 baud, sends its 0x90 telegram, answers the commands
/// drivers use (mode, baud, variant, status, type, config, reset) and streams scans at the rate
/// the baud allows; bytes are paced by the baud rate and garbled when the host's termios speed
/// differs. The scans are ray cast in a simulated world (a built-in map or a map file, plus
/// clutter and walking people) from a skid-steer robot following the scenario's waypoints; the
/// encoder bridge reports that robot's (deliberately unreliable) wheel ticks. The true pose is
/// published on `fuzzyloc/<root>/truth`.
///
/// Examples:
///
///   fuzzyloc-emu --lms /tmp/fl/lms0 --encoders /tmp/fl/enc0
///       the built-in example scenario (office loop) without its timed faults
///
///   fuzzyloc-emu --scenario hw/scenarios/example.toml --root bench1
///       a scenario file: world, path, devices, seed, timed faults (see hw/sim/src/scenario.rs)
///
///   fuzzyloc-emu --lms /tmp/fl/lms0 --crc-rate 0.01 --unplug lms:20:2 --power-cycle 40
///       1 % corrupted telegrams, the LMS unplugged 2 s at t = 20 s, power cycled at t = 40 s
///
/// Stop with Ctrl-C (or SIGTERM): a streaming LMS finishes the telegram on the wire and, once the
/// host has read every byte (at most 5 s), the links are removed and a summary is printed.
#[derive(Debug, Parser)]
#[command(name = "fuzzyloc-emu", version, verbatim_doc_comment)]
struct Args {
    /// Scenario file (TOML). Without it, the built-in example scenario runs without its events.
    #[arg(long, value_name = "FILE")]
    scenario: Option<PathBuf>,
    /// Symlink path for the LMS pty (overrides the scenario).
    #[arg(long, value_name = "PATH")]
    lms: Option<PathBuf>,
    /// Symlink path for the encoder bridge pty (overrides the scenario).
    #[arg(long, value_name = "PATH")]
    encoders: Option<PathBuf>,
    /// Emulate no LMS.
    #[arg(long, conflicts_with = "lms")]
    no_lms: bool,
    /// Emulate no encoder bridge.
    #[arg(long, conflicts_with = "encoders")]
    no_encoders: bool,
    /// Which encoder bridge to emulate: arduino (ros_arduino_bridge, 57600) or rflex (115200).
    #[arg(long, value_name = "KIND")]
    encoder_kind: Option<String>,
    /// Built-in map (office, basement) instead of the scenario's world map.
    #[arg(long)]
    map: Option<String>,
    /// Seed of every random number (overrides the scenario).
    #[arg(long)]
    seed: Option<u64>,
    /// Stop after this many seconds (0 = until Ctrl-C; overrides the scenario).
    #[arg(long, value_name = "S")]
    duration: Option<f64>,
    /// The baud the LMS starts at (9600 = fresh power-up; 38400/500000 = already configured).
    #[arg(long)]
    lms_baud: Option<u32>,
    /// Seconds from power-on to the LMS's 0x90 telegram (the real device takes ~30 s).
    #[arg(long, value_name = "S")]
    power_up_delay: Option<f64>,
    /// iceoryx2 service root for the truth topic (fuzzyloc/<root>/truth).
    #[arg(long, env = "FUZZYLOC_ROOT")]
    root: Option<String>,
    /// Do not publish ground truth.
    #[arg(long)]
    no_truth: bool,
    /// Fraction of LMS scan telegrams sent with a corrupted CRC.
    #[arg(long, value_name = "RATE")]
    crc_rate: Option<f64>,
    /// Probability that an LMS byte is lost.
    #[arg(long, value_name = "RATE")]
    drop_rate: Option<f64>,
    /// Garbage bursts per minute on the LMS line.
    #[arg(long, value_name = "N")]
    garbage_per_min: Option<f64>,
    /// Unplug a device: DEVICE:AT_S:DURATION_S (device lms or encoders). Repeatable.
    #[arg(long, value_name = "DEV:AT:DUR")]
    unplug: Vec<String>,
    /// Stall a device (it neither sends nor answers): DEVICE:AT_S:DURATION_S. Repeatable.
    #[arg(long, value_name = "DEV:AT:DUR")]
    stall: Vec<String>,
    /// Power-cycle the LMS at AT_S seconds. Repeatable.
    #[arg(long, value_name = "AT")]
    power_cycle: Vec<f64>,
    /// Kidnap the robot: AT_S:X_M:Y_M:HEADING_DEG. Repeatable.
    #[arg(long, value_name = "AT:X:Y:DEG")]
    kidnap: Vec<String>,
    /// Print the ready line and the final summary as JSON on stdout.
    #[arg(long)]
    json: bool,
    /// Do not emulate anything: run the scenario offline in virtual time (for `--duration`, or
    /// the scenario's duration, or 60 s) and write it as a CARMEN log (true poses in the laser
    /// lines, odometry in ODOM lines; `.gz` = gzip). Timed events other than kidnaps and encoder
    /// stalls do not apply offline.
    #[arg(long, value_name = "FILE")]
    export_carmen: Option<PathBuf>,
    /// Serial rate that limits the scan rate of `--export-carmen` (9600, 19200, 38400, 500000).
    #[arg(long, default_value_t = 38400)]
    export_baud: u32,
}

fn device(s: &str) -> Result<Device> {
    Ok(match s {
        "lms" => Device::Lms,
        "encoders" | "enc" => Device::Encoders,
        _ => bail!("unknown device {s:?} (expected lms or encoders)"),
    })
}

fn numbers(spec: &str, n: usize, what: &str) -> Result<Vec<f64>> {
    let v: Vec<f64> = spec
        .split(':')
        .map(str::parse)
        .collect::<Result<_, _>>()
        .with_context(|| format!("{what} {spec:?}: not numbers"))?;
    if v.len() != n {
        bail!("{what} {spec:?}: expected {n} numbers separated by ':'");
    }
    Ok(v)
}

fn event(kind: EventKind, at_s: f64) -> Event {
    Event {
        at_s,
        kind,
        device: None,
        duration_s: None,
        bytes: None,
        rate: None,
        pose: None,
    }
}

fn build(args: &Args) -> Result<Scenario> {
    let mut s = match &args.scenario {
        Some(p) => Scenario::load(p)?,
        None => {
            let mut s = Scenario::from_toml_str(EXAMPLE, "built-in example")?;
            s.events.clear();
            s
        }
    };
    if let Some(m) = &args.map {
        s.world.map = Some(m.clone());
        s.world.map_file = None;
    }
    if let Some(seed) = args.seed {
        s.seed = seed;
    }
    if let Some(b) = args.lms_baud {
        s.lms.baud = b;
    }
    if let Some(d) = args.power_up_delay {
        s.lms.power_up_delay_s = d;
    }
    if let Some(k) = &args.encoder_kind {
        s.encoder_bridge.kind = match k.as_str() {
            "arduino" => BridgeKind::Arduino,
            "rflex" => BridgeKind::Rflex,
            "none" => BridgeKind::None,
            _ => bail!("--encoder-kind {k:?}: expected arduino, rflex or none"),
        };
    }
    for u in &args.unplug {
        let (dev, rest) = u
            .split_once(':')
            .with_context(|| format!("--unplug {u:?}: expected DEVICE:AT:DUR"))?;
        let v = numbers(rest, 2, "--unplug")?;
        s.events.push(Event {
            device: Some(device(dev)?),
            duration_s: Some(v[1]),
            ..event(EventKind::Unplug, v[0])
        });
    }
    for u in &args.stall {
        let (dev, rest) = u
            .split_once(':')
            .with_context(|| format!("--stall {u:?}: expected DEVICE:AT:DUR"))?;
        let v = numbers(rest, 2, "--stall")?;
        s.events.push(Event {
            device: Some(device(dev)?),
            duration_s: Some(v[1]),
            ..event(EventKind::Stall, v[0])
        });
    }
    for &at in &args.power_cycle {
        s.events.push(Event {
            device: Some(Device::Lms),
            ..event(EventKind::PowerCycle, at)
        });
    }
    for k in &args.kidnap {
        let v = numbers(k, 4, "--kidnap")?;
        s.events.push(Event {
            pose: Some([v[1], v[2], v[3]]),
            ..event(EventKind::Kidnap, v[0])
        });
    }
    // Re-validate everything the flags touched with the scenario's own checks.
    let text = toml::to_string(&s).context("re-serialising the scenario")?;
    let base = s.base_dir.clone();
    let mut s = Scenario::from_toml_str(&text, &s.name).context("the command-line overrides")?;
    s.base_dir = base;
    Ok(s)
}

/// `--export-carmen`: the scenario in virtual time, written as a CARMEN log.
fn export(args: &Args, s: &Scenario, path: &std::path::Path) -> Result<()> {
    use fuzzyloc_sim::export::{simulate_run_from, to_carmen, RunRecord, RunSampling};
    let duration_s = args
        .duration
        .filter(|&d| d > 0.0)
        .unwrap_or(if s.duration_s > 0.0 {
            s.duration_s
        } else {
            60.0
        });
    let variant = s.laser.variant().context("the scenario's laser variant")?;
    let mut sim = fuzzyloc_sim::Simulation::new(s.world()?, s.sim_config());
    let sampling = |until_s: f64| RunSampling {
        variant,
        unit: s.laser.units,
        measuring_mode: s.laser.measuring_mode,
        baud: args.export_baud,
        duration_s: until_s,
    };
    // Run up to each kidnap / encoder stall, apply it, go on to the next (the last piece runs
    // to the end). The odometry goes on from the last record's: encoders do not see a kidnap.
    let cuts = s.events.iter().filter(|e| {
        matches!(e.kind, EventKind::Kidnap | EventKind::EncoderStall) && e.at_s < duration_s
    });
    let mut records: Vec<RunRecord> = Vec::new();
    for e in cuts.map(Some).chain([None]) {
        let until_s = e.map_or(duration_s, |e| e.at_s);
        let odom = records.last().map_or(sim.true_pose(), |r| r.odom_pose);
        records.append(&mut simulate_run_from(&mut sim, sampling(until_s), odom));
        match e.map(|e| (e, &e.kind)) {
            Some((e, EventKind::Kidnap)) => sim.kidnap(e.target_pose().context("kidnap pose")?),
            Some((e, _)) => sim.stall_encoders(e.duration_ns()),
            None => {}
        }
    }
    let text = to_carmen(&records, &s.laser.mount_pose());
    let bytes = if path.extension().is_some_and(|x| x == "gz") {
        use std::io::Write as _;
        let mut enc = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
        enc.write_all(text.as_bytes())?;
        enc.finish()?
    } else {
        text.into_bytes()
    };
    std::fs::write(path, bytes).with_context(|| format!("writing {}", path.display()))?;
    let out = serde_json::json!({"carmen": path, "scans": records.len(), "duration_s": duration_s, "scenario": s.name});
    if args.json {
        println!("{out}");
    } else {
        eprintln!(
            "wrote {} scans ({duration_s} s) to {}",
            records.len(),
            path.display()
        );
    }
    Ok(())
}

/// Exit codes: 0 ok, 1 runtime failure, 2 usage or configuration error (a bad scenario,
/// map or flag value).
fn main() -> std::process::ExitCode {
    let args = Args::parse();
    match run(args) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("fuzzyloc-emu: error: {e:#}");
            std::process::ExitCode::from(fuzzyloc_exit::exit_code(&e))
        }
    }
}

fn run(args: Args) -> Result<()> {
    use fuzzyloc_exit::UsageResultExt;
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let s = build(&args).usage()?;
    if let Some(path) = &args.export_carmen {
        return export(&args, &s, path);
    }
    let lms_faults = (args.crc_rate.is_some()
        || args.drop_rate.is_some()
        || args.garbage_per_min.is_some())
    .then(|| FaultConfig {
        crc_corruption_rate: args.crc_rate.unwrap_or(s.lms.crc_corruption_rate),
        byte_drop_rate: args.drop_rate.unwrap_or(s.lms.byte_drop_rate),
        garbage_bursts_per_min: args.garbage_per_min.unwrap_or(s.lms.garbage_bursts_per_min),
        garbage_burst_len: s.lms.garbage_burst_len,
    });
    for (flag, v) in [
        ("--crc-rate", args.crc_rate),
        ("--drop-rate", args.drop_rate),
    ] {
        if v.is_some_and(|r| !(0.0..=1.0).contains(&r)) {
            fuzzyloc_exit::usage_bail!("{flag}: not a probability");
        }
    }
    let none = || Some(PathBuf::new());
    let opts = EmuOptions {
        lms_path: if args.no_lms {
            none()
        } else {
            args.lms.clone()
        },
        encoders_path: if args.no_encoders {
            none()
        } else {
            args.encoders.clone()
        },
        publish_truth: Some(!args.no_truth && s.truth.publish),
        root: args.root.clone(),
        duration_s: args.duration,
        lms_faults,
    };
    let mut emu = Emulator::from_scenario(&s, &opts)
        .with_context(|| format!("starting scenario {}", s.name))?;
    if opts.publish_truth == Some(true) {
        let root = args.root.clone().unwrap_or_else(|| s.truth.root.clone());
        emu = emu.with_truth(Box::new(ShmTruth::new(&root)?));
    }
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        ctrlc::set_handler(move || stop.store(true, Ordering::Relaxed))
            .context("installing the SIGINT/SIGTERM handler")?;
    }
    // The paths in use (None = device not emulated).
    let used = |o: &Option<PathBuf>, d: &PathBuf| {
        Some(o.clone().unwrap_or_else(|| d.clone())).filter(|p| !p.as_os_str().is_empty())
    };
    let lms = used(&opts.lms_path, &s.lms.path);
    let enc = used(&opts.encoders_path, &s.encoder_bridge.path)
        .filter(|_| s.encoder_bridge.kind != BridgeKind::None);
    if args.json {
        println!(
            "{}",
            serde_json::json!({"ready": true, "scenario": s.name, "lms": lms, "encoders": enc, "seed": s.seed})
        );
    } else {
        tracing::info!(scenario = %s.name, lms = ?lms, encoders = ?enc, seed = s.seed, "emulator running");
    }
    let summary = emu.run(&stop)?;
    if args.json {
        println!("{}", serde_json::to_string(&summary)?);
    } else {
        eprintln!("{}", serde_json::to_string_pretty(&summary)?);
    }
    Ok(())
}
