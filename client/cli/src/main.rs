//! `fuzzyloc`: talk to a running `fuzzylocd` (pose, status, control, belief snapshots, a live
//! terminal view) and run the offline tools (map building and rendering, evaluation on logs).
//!
//! Exit codes: 0 success, 1 runtime failure (e.g. no daemon serves the root, a request was
//! refused or timed out), 2 bad usage (clap's own code for argument errors).

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};
use fuzzyloc_cli::offline;
use fuzzyloc_cli::plot::{self, LegendItem, Mark};
use fuzzyloc_cli::render::{Canvas, Color, ColorMap, GridView, HeatMapStyle, WorldRect};
use fuzzyloc_client::{
    BeliefSnapshot, Client, ClientBuilder, DaemonStatus, LpsSegments, PoseEstimateV2, ReceiveError,
    SetPose,
};
use fuzzyloc_core::map::Map;

const AFTER_HELP: &str = "\
Examples:
  fuzzyloc pose                          print the latest pose once
  fuzzyloc pose --follow --json | jq .x_m
                                         one JSON object per pose, as they arrive
  fuzzyloc --root robot2 status          status of the daemon serving root 'robot2'
  fuzzyloc relocalize                    forget the pose, localize globally again
  fuzzyloc set-pose 3.2 4.5 90 --sigma-xy 0.3
                                         the robot is at (3.2 m, 4.5 m) facing +y (90°)
  fuzzyloc belief --png belief.png --map office
                                         the possibility grid as a picture (like Fig. 9)
  fuzzyloc watch                         live view in the terminal (Ctrl-C to stop)
  fuzzyloc latency --count 1000          scan → pose-at-client latency percentiles
  fuzzyloc map render office --png office.png
                                         offline tools need no daemon

The root selects which daemon (robot) to talk to: iceoryx2 services are named
fuzzyloc/<root>/... and fuzzylocd's config sets the same root.

Exit codes: 0 ok, 1 runtime failure (no daemon, refused, timeout), 2 bad usage.";

/// Client of the fuzzyloc localization daemon (`fuzzylocd`) and offline tools.
#[derive(Debug, Parser)]
#[command(
    name = "fuzzyloc",
    version,
    about = "Talk to the fuzzyloc localization daemon (pose, status, control, belief pictures, \
             live view) and run the offline tools (maps, evaluation).",
    after_help = AFTER_HELP
)]
struct Cli {
    /// Service root of the daemon (robot name): services are `fuzzyloc/<ROOT>/...`. For the
    /// commands that talk to a daemon (also accepted after the command; `map` and `eval` take
    /// none).
    #[arg(long, env = "FUZZYLOC_ROOT", default_value = "default")]
    root: String,
    /// How long to wait for the daemon's answer, in seconds (daemon commands, as --root).
    #[arg(long, default_value_t = 3.0, value_name = "SECS")]
    timeout: f64,
    /// More log output (-v info, -vv debug, -vvv trace); RUST_LOG overrides.
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    verbose: u8,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Print the robot's estimated pose (world frame).
    #[command(after_help = "Examples:\n  fuzzyloc pose\n  fuzzyloc pose --follow --json")]
    Pose(PoseArgs),
    /// Print the daemon's health: cycle times, overruns, inputs seen, localized.
    #[command(after_help = "Examples:\n  fuzzyloc status\n  fuzzyloc status --json")]
    Status(StatusArgs),
    /// Forget the current pose: global localization from total ignorance.
    Relocalize(RelocalizeArgs),
    /// Tell the daemon where the robot is (like RViz's "2D Pose Estimate").
    ///
    /// X and Y in metres, HEADING_DEG in degrees counter-clockwise from +x (world frame).
    /// Negative values are fine: `fuzzyloc set-pose -1.5 2 -90`.
    #[command(after_help = "Examples:\n  fuzzyloc set-pose 3.2 4.5 90\n  \
                            fuzzyloc set-pose 3.2 4.5 90 --sigma-xy 0.2 --sigma-heading-deg 5")]
    SetPose(SetPoseArgs),
    /// Save a belief snapshot as a PNG heat map (walls, LPS segments, estimate, its box).
    #[command(after_help = "Examples:\n  fuzzyloc belief --png b.png\n  \
                      fuzzyloc belief --png b.png --map office --px-per-m 60\n  \
                      fuzzyloc belief --png b.png --map my_building.toml --colormap heat\n\n\
                      The picture covers the grid (and the map, when given) at PX_PER_M pixels per \
                      metre\nplus a MARGIN of pixels on every side, framed by axes in metres (64 px \
                      left, 48 px below),\na title (34 px above) and the colour scale of the \
                      possibility 0..1 with a legend (190 px right).")]
    Belief(BeliefArgs),
    /// Live view of pose and status in the terminal (redrawn in place; Ctrl-C to stop).
    Watch(WatchArgs),
    /// Measure the latency from scan acquisition to pose at this client over N poses.
    ///
    /// Latency = the time this process took the pose out of shared memory minus the scan's
    /// stamp (both CLOCK_MONOTONIC, so the publisher must run on this machine).
    #[command(after_help = "Examples:\n  fuzzyloc latency --count 1000\n  \
                            fuzzyloc latency --count 200 --json")]
    Latency(LatencyArgs),
    /// Offline map tools (no daemon needed).
    #[command(subcommand)]
    Map(offline::MapCommand),
    /// Offline evaluation on a recorded log (no daemon needed).
    Eval(offline::EvalArgs),
}

/// The options of the commands that talk to a daemon. Given after the command they win over
/// the same options before it (and over FUZZYLOC_ROOT). The offline commands (`map`, `eval`)
/// do not have them, so their help does not offer what they would ignore.
#[derive(Debug, Args, Default)]
struct LiveOpts {
    /// Service root of the daemon (robot name) [default: --root before the command,
    /// FUZZYLOC_ROOT, or "default"].
    #[arg(long = "root", value_name = "ROOT")]
    root: Option<String>,
    /// How long to wait for the daemon's answer, seconds [default: 3].
    #[arg(long = "timeout", value_name = "SECS")]
    timeout: Option<f64>,
}

/// Which daemon to talk to and how long to wait: the resolved [`LiveOpts`].
#[derive(Debug, Clone)]
struct Target {
    root: String,
    timeout_s: f64,
}

impl Target {
    fn resolve(cli: &Cli, sub: Option<&LiveOpts>) -> Target {
        Target {
            root: sub
                .and_then(|o| o.root.clone())
                .unwrap_or_else(|| cli.root.clone()),
            timeout_s: sub.and_then(|o| o.timeout).unwrap_or(cli.timeout),
        }
    }
}

impl Command {
    /// The daemon options of a live command (`None` for the offline ones).
    fn live_opts(&self) -> Option<&LiveOpts> {
        match self {
            Command::Pose(a) => Some(&a.live),
            Command::Status(a) => Some(&a.live),
            Command::Relocalize(a) => Some(&a.live),
            Command::SetPose(a) => Some(&a.live),
            Command::Belief(a) => Some(&a.live),
            Command::Watch(a) => Some(&a.live),
            Command::Latency(a) => Some(&a.live),
            Command::Map(_) | Command::Eval(_) => None,
        }
    }
}

#[derive(Debug, Args)]
struct RelocalizeArgs {
    #[command(flatten)]
    live: LiveOpts,
}

#[derive(Debug, Args)]
struct PoseArgs {
    #[command(flatten)]
    live: LiveOpts,
    /// Keep printing every new pose until Ctrl-C.
    #[arg(long)]
    follow: bool,
    /// One JSON object per line instead of text.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Args)]
struct StatusArgs {
    #[command(flatten)]
    live: LiveOpts,
    /// JSON instead of text.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Args)]
struct SetPoseArgs {
    #[command(flatten)]
    live: LiveOpts,
    /// X in metres (world frame).
    #[arg(allow_negative_numbers = true, value_name = "X")]
    x_m: f64,
    /// Y in metres (world frame).
    #[arg(allow_negative_numbers = true, value_name = "Y")]
    y_m: f64,
    /// Heading in degrees, counter-clockwise from +x.
    #[arg(allow_negative_numbers = true, value_name = "HEADING_DEG")]
    heading_deg: f64,
    /// Position uncertainty around (X, Y): 1 σ, metres, as AMCL's initial pose covariance
    /// (the daemon starts from the box of that σ, ±√3·σ).
    #[arg(long, default_value_t = 0.3, value_name = "M")]
    sigma_xy: f64,
    /// Heading uncertainty around HEADING_DEG: 1 σ, degrees (interval ±√3·σ).
    #[arg(long, default_value_t = 9.0, value_name = "D")]
    sigma_heading_deg: f64,
}

#[derive(Debug, Args)]
struct BeliefArgs {
    #[command(flatten)]
    live: LiveOpts,
    /// Output PNG file.
    #[arg(long, value_name = "FILE")]
    png: PathBuf,
    /// Overlay the walls of this map: a built-in name (office, basement) or a map TOML file
    /// (a path with a `/` or ending in `.toml`; a built-in name wins).
    #[arg(long, value_name = "FILE|NAME")]
    map: Option<String>,
    /// Scale of the picture.
    #[arg(long, default_value_t = 40.0, value_name = "N")]
    px_per_m: f64,
    /// Border around the picture, pixels.
    #[arg(long, default_value_t = 10, value_name = "PX")]
    margin: u32,
    /// Colour map of the possibility heat map.
    #[arg(long, value_enum, default_value = "grey")]
    colormap: ColorMapArg,
    /// Contrast of the heat map: a possibility p is drawn as p^GAMMA (1 = linear; smaller
    /// values make the low possibilities around the peaks visible).
    #[arg(long, default_value_t = 0.5, value_name = "G")]
    gamma: f32,
    /// Also print a JSON summary (grid shape, image size, estimate) on stdout.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum ColorMapArg {
    Grey,
    Heat,
    Viridis,
}

#[derive(Debug, Args)]
struct WatchArgs {
    #[command(flatten)]
    live: LiveOpts,
    /// Stop after this many redraws (0 = until Ctrl-C). For scripts and tests.
    #[arg(long, default_value_t = 0, value_name = "N")]
    count: u64,
}

#[derive(Debug, Args)]
struct LatencyArgs {
    #[command(flatten)]
    live: LiveOpts,
    /// Number of poses to measure.
    #[arg(long, default_value_t = 500, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    count: u64,
    /// JSON instead of text.
    #[arg(long)]
    json: bool,
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        // clap prints help/version with code 0 and usage errors with code 2.
        Err(e) => e.exit(),
    };
    init_tracing(cli.verbose);
    let result = match &cli.command {
        Command::Map(cmd) => offline::run_map(cmd),
        Command::Eval(args) => offline::run_eval(args),
        live => run_live(&cli, live),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("fuzzyloc: error: {e:#}");
            // 2 for a usage or configuration error (a bad map, log or profile), else 1.
            ExitCode::from(fuzzyloc_exit::exit_code(&e))
        }
    }
}

fn init_tracing(verbose: u8) {
    let default = match verbose {
        0 => "warn",
        1 => "info",
        2 => "debug",
        _ => "trace",
    };
    // iceoryx2 warns on every start that it uses its default config: not news for a CLI user.
    use fuzzyloc_shm::iceoryx2::prelude::{set_log_level_from_env_or, LogLevel};
    set_log_level_from_env_or(LogLevel::Error);
    let filter = tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| {
        tracing_subscriber::EnvFilter::new(format!("{default},iceoryx2_bb_loggers=error"))
    });
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}

fn timeout(t: &Target) -> Result<Duration> {
    if !(t.timeout_s.is_finite() && t.timeout_s > 0.0) {
        // Parsed fine but meaningless: a usage error, reported like clap's.
        usage_error(&format!(
            "--timeout must be a positive number of seconds, got {}",
            t.timeout_s
        ));
    }
    Ok(Duration::from_secs_f64(t.timeout_s))
}

/// Reports a usage error the way clap does (exit code 2) for checks clap cannot express.
fn usage_error(msg: &str) -> ! {
    use clap::CommandFactory;
    Cli::command()
        .error(clap::error::ErrorKind::ValueValidation, msg)
        .exit()
}

fn connect(target: &Target) -> Result<Client> {
    let t = timeout(target)?;
    let client = ClientBuilder::new(&target.root)
        .node_name("fuzzyloc-cli")
        .request_timeout(t)
        .create()?;
    Ok(client)
}

/// Fails with a clear message when no daemon serves the root.
fn require_daemon(client: &mut Client, root: &str) -> Result<()> {
    if !client.daemon_present() {
        bail!(
            "no fuzzylocd daemon is serving root '{root}' (nothing answers on fuzzyloc/{root}/control). \
             Start one with `fuzzylocd --config FILE`, or pick another root with --root / FUZZYLOC_ROOT."
        );
    }
    Ok(())
}

fn run_live(cli: &Cli, cmd: &Command) -> Result<()> {
    let target = Target::resolve(cli, cmd.live_opts());
    // The directory of iceoryx2's files is configuration: refused with exit 2.
    fuzzyloc_shm::services::ipc_config()?;
    // Validate arguments before touching shared memory.
    if let Command::SetPose(a) = cmd {
        for (name, v) in [("X", a.x_m), ("Y", a.y_m)] {
            if !v.is_finite() {
                usage_error(&format!("{name} must be a finite number, got {v}"));
            }
        }
        let max_deg = fuzzyloc_shm::SET_POSE_MAX_ABS_HEADING_RAD.to_degrees();
        if !(a.heading_deg.is_finite() && a.heading_deg.abs() <= max_deg) {
            usage_error(&format!(
                "HEADING_DEG must be within ±{max_deg:.0}°, got {}",
                short_number(a.heading_deg)
            ));
        }
        let (lo, hi) = fuzzyloc_shm::SET_POSE_SIGMA_XY_M;
        if !(a.sigma_xy >= lo && a.sigma_xy <= hi) {
            usage_error(&format!(
                "--sigma-xy must be in [{lo}, {hi}] metres, got {}",
                short_number(a.sigma_xy)
            ));
        }
        let (lo, hi) = fuzzyloc_shm::SET_POSE_SIGMA_HEADING_RAD;
        let (lo, hi) = (lo.to_degrees(), hi.to_degrees());
        if !(a.sigma_heading_deg >= lo && a.sigma_heading_deg <= hi) {
            usage_error(&format!(
                "--sigma-heading-deg must be in [{lo:.1}, {hi:.0}] degrees, got {}",
                short_number(a.sigma_heading_deg)
            ));
        }
    }
    if let Command::Belief(a) = cmd {
        if !(a.px_per_m.is_finite() && a.px_per_m > 0.0) {
            usage_error(&format!("--px-per-m must be > 0, got {}", a.px_per_m));
        }
        if !(a.gamma.is_finite() && a.gamma > 0.0) {
            usage_error(&format!("--gamma must be > 0, got {}", a.gamma));
        }
    }
    if let Err(e) = fuzzyloc_client::Root::new(&target.root) {
        usage_error(&format!("--root / FUZZYLOC_ROOT: {e}"));
    }
    let mut client = connect(&target)?;
    require_daemon(&mut client, &target.root)?;
    let t = timeout(&target)?;
    match cmd {
        Command::Pose(a) => cmd_pose(&mut client, a, t),
        Command::Status(a) => cmd_status(&mut client, a),
        Command::Relocalize(_) => {
            let r = client.relocalize()?;
            println!(
                "relocalizing: {}",
                non_empty(r.reason(), "belief reset to total ignorance")
            );
            Ok(())
        }
        Command::SetPose(a) => {
            let req = SetPose {
                x_m: a.x_m,
                y_m: a.y_m,
                heading_rad: a.heading_deg.to_radians(),
                sigma_xy_m: a.sigma_xy,
                sigma_heading_rad: a.sigma_heading_deg.to_radians(),
            };
            client.set_pose(&req)?;
            // The daemon's answer only repeats the position; the request says it all.
            println!(
                "pose set to ({:.3} m, {:.3} m, {:.1}°), 1σ {:.2} m, {:.1}°",
                a.x_m, a.y_m, a.heading_deg, a.sigma_xy, a.sigma_heading_deg,
            );
            Ok(())
        }
        Command::Belief(a) => cmd_belief(&mut client, a),
        Command::Watch(a) => cmd_watch(&mut client, &target.root, a),
        Command::Latency(a) => cmd_latency(&mut client, a, t),
        Command::Map(_) | Command::Eval(_) => unreachable!("dispatched in main"),
    }
}

use fuzzyloc_shm::short_number;

fn non_empty<'a>(s: &'a str, fallback: &'a str) -> &'a str {
    if s.is_empty() {
        fallback
    } else {
        s
    }
}

fn cmd_pose(client: &mut Client, a: &PoseArgs, t: Duration) -> Result<()> {
    let print = |p: &PoseEstimateV2, received_ns: Option<u64>| -> Result<()> {
        let mut out = std::io::stdout().lock();
        if a.json {
            writeln!(out, "{}", pose_json(p, received_ns))?;
        } else {
            writeln!(out, "{}", pose_line(p))?;
        }
        out.flush()?;
        Ok(())
    };
    if !a.follow {
        // The newest pose already published (history), else the next one.
        let p = match client.latest_pose()? {
            Some(p) => p,
            None => client.wait_pose(t).map_err(|e| no_pose(e, t))?,
        };
        return print(&p, client.last_pose_received_ns());
    }
    if let Some(p) = client.latest_pose()? {
        print(&p, client.last_pose_received_ns())?;
    }
    loop {
        match client.wait_pose(Duration::from_millis(500)) {
            Ok(p) => print(&p, client.last_pose_received_ns()).or_else(ignore_broken_pipe)?,
            Err(ReceiveError::Timeout { .. }) => continue,
            Err(ReceiveError::Interrupted { .. }) => return Ok(()),
            Err(e) => return Err(e.into()),
        }
    }
}

/// `fuzzyloc pose --follow | head` must end quietly when the reader goes away.
fn ignore_broken_pipe(e: anyhow::Error) -> Result<()> {
    match e.downcast_ref::<std::io::Error>() {
        Some(io) if io.kind() == std::io::ErrorKind::BrokenPipe => std::process::exit(0),
        _ => Err(e),
    }
}

fn no_pose(e: ReceiveError, t: Duration) -> anyhow::Error {
    match e {
        ReceiveError::Timeout { .. } => anyhow::anyhow!(
            "the daemon is running but published no pose within {:.1} s (is the hw process \
             publishing scans?)",
            t.as_secs_f64()
        ),
        other => other.into(),
    }
}

fn pose_line(p: &PoseEstimateV2) -> String {
    let (sx, sy, sh) = p.sigmas();
    format!(
        "seq {} x {:.3} m  y {:.3} m  heading {:.1}° (±{:.1}°)  1σ {:.2}/{:.2} m {:.1}°  \
         box {:.2}×{:.2} m  reliability {:.3}  {}  cycle {:.2} ms",
        p.seq,
        p.x_m,
        p.y_m,
        p.heading_rad.to_degrees(),
        0.5 * p.heading_width_rad.to_degrees(),
        sx,
        sy,
        sh.to_degrees(),
        p.box_max_x_m - p.box_min_x_m,
        p.box_max_y_m - p.box_min_y_m,
        p.reliability,
        if p.is_localized() {
            "LOCALIZED"
        } else if p.flags & fuzzyloc_shm::POSE_FLAG_NO_SCAN != 0 {
            "not localized (no scan)"
        } else {
            "not localized"
        },
        p.cycle_ns as f64 * 1e-6,
    )
}

/// JSON numbers cannot be NaN/∞: those become null.
fn num(v: f64) -> serde_json::Value {
    serde_json::Number::from_f64(v).map_or(serde_json::Value::Null, serde_json::Value::Number)
}

/// `received_ns − scan_stamp_ns` in microseconds: the scan-to-client latency (both stamps are
/// CLOCK_MONOTONIC of this machine). `None` when unknown.
fn latency_us(p: &PoseEstimateV2, received_ns: Option<u64>) -> Option<f64> {
    let r = received_ns?;
    (p.scan_stamp_ns != 0 && r >= p.scan_stamp_ns).then(|| (r - p.scan_stamp_ns) as f64 * 1e-3)
}

fn pose_json(p: &PoseEstimateV2, received_ns: Option<u64>) -> serde_json::Value {
    let hyps: Vec<_> = p
        .hypotheses()
        .iter()
        .map(|h| {
            serde_json::json!({
                "x_m": num(h.x_m), "y_m": num(h.y_m), "heading_rad": num(h.heading_rad),
                "box_min_x_m": num(h.box_min_x_m), "box_min_y_m": num(h.box_min_y_m),
                "box_max_x_m": num(h.box_max_x_m), "box_max_y_m": num(h.box_max_y_m),
                "peak": num(h.peak), "n_cells": h.n_cells,
            })
        })
        .collect();
    serde_json::json!({
        "seq": p.seq,
        "scan_seq": p.scan_seq,
        "odometry_seq": p.odometry_seq,
        "scan_stamp_ns": p.scan_stamp_ns,
        "publish_stamp_ns": p.publish_stamp_ns,
        "x_m": num(p.x_m),
        "y_m": num(p.y_m),
        "heading_rad": num(p.heading_rad),
        "heading_deg": num(p.heading_rad.to_degrees()),
        "heading_width_rad": num(p.heading_width_rad),
        "box_min_x_m": num(p.box_min_x_m),
        "box_min_y_m": num(p.box_min_y_m),
        "box_max_x_m": num(p.box_max_x_m),
        "box_max_y_m": num(p.box_max_y_m),
        "reliability": num(p.reliability),
        "focus": num(p.focus),
        "localized": p.is_localized(),
        "flags": p.flags,
        "cycle_ns": p.cycle_ns,
        "total_ns": p.total_ns,
        "skipped_scans": p.skipped_scans,
        "n_segments_extracted": p.n_segments_extracted,
        "n_segments_lps": p.n_segments_lps,
        "n_segments_observed": p.n_segments_observed,
        "received_stamp_ns": received_ns,
        "latency_us": latency_us(p, received_ns).map(num),
        "hypotheses": hyps,
        "covariance": p.cov().iter().map(|r| r.iter().map(|&v| num(v)).collect::<Vec<_>>())
            .collect::<Vec<_>>(),
        "sigma_x_m": num(p.sigmas().0),
        "sigma_y_m": num(p.sigmas().1),
        "sigma_heading_rad": num(p.sigmas().2),
        "odom": p.odom_pose().map(transform_json),
        "map_to_odom": p.map_to_odom().map(transform_json),
    })
}

fn transform_json(t: fuzzyloc_client::Transform2) -> serde_json::Value {
    serde_json::json!({
        "x_m": num(t.x_m), "y_m": num(t.y_m), "heading_rad": num(t.heading_rad),
    })
}

fn state_name(s: &DaemonStatus) -> &'static str {
    match s.state_code() {
        fuzzyloc_client::shm::DAEMON_STATE_WAITING => "waiting for the first scan",
        fuzzyloc_client::shm::DAEMON_STATE_RUNNING => "running",
        fuzzyloc_client::shm::DAEMON_STATE_NO_INPUT => "no input (hw silent)",
        fuzzyloc_client::shm::DAEMON_STATE_BUILDING => "building the grid",
        _ => "unknown",
    }
}

/// The state for people: with the build's progress while the daemon builds its grid.
fn state_text(s: &DaemonStatus) -> String {
    match s.building_permille() {
        Some(pm) => format!("{}, {} %", state_name(s), pm / 10),
        None => state_name(s).to_string(),
    }
}

fn status_json(s: &DaemonStatus) -> serde_json::Value {
    serde_json::json!({
        "seq": s.seq,
        "stamp_ns": s.stamp_ns,
        "uptime_s": num(s.uptime_ns as f64 * 1e-9),
        "state": state_name(s),
        "state_code": s.state_code(),
        "build_percent": s.building_permille().map(|pm| num(pm as f64 / 10.0)),
        "cycle_p50_ms": num(s.cycle_p50_ns as f64 * 1e-6),
        "cycle_p99_ms": num(s.cycle_p99_ns as f64 * 1e-6),
        "cycle_max_ms": num(s.cycle_max_ns as f64 * 1e-6),
        "overhead_p99_ms": num(s.overhead_p99_ns as f64 * 1e-6),
        "budget_ms": num(s.budget_ns as f64 * 1e-6),
        "overruns": s.overruns,
        "scans_seen": s.scans_seen,
        "scans_processed": s.scans_processed,
        "scans_skipped": s.scans_skipped,
        "scans_rejected": s.scans_rejected,
        "odometry_seen": s.odometry_seen,
        "odometry_rejected": s.odometry_rejected,
        "requests": s.requests,
        "beliefs_published": s.beliefs_published,
        "last_scan_seq": s.last_scan_seq,
        "x_m": num(s.x_m),
        "y_m": num(s.y_m),
        "heading_rad": num(s.heading_rad),
        "reliability": num(s.reliability),
        "localized": s.is_localized(),
    })
}

fn status_lines(s: &DaemonStatus) -> Vec<String> {
    let state = format!(
        "state       {} (up {:.1} s)",
        state_text(s),
        s.uptime_ns as f64 * 1e-9
    );
    if s.building_permille().is_some() {
        // No pose and no counts yet: only the state says something.
        return vec![
            state,
            "            the daemon answers, and serves poses once the grid is built".to_string(),
        ];
    }
    vec![
        state,
        format!(
            "pose        x {:.3} m  y {:.3} m  heading {:.1}°  reliability {:.3}  {}",
            s.x_m,
            s.y_m,
            s.heading_rad.to_degrees(),
            s.reliability,
            if s.is_localized() {
                "LOCALIZED"
            } else {
                "not localized"
            }
        ),
        format!(
            "cycle       p50 {:.2} ms  p99 {:.2} ms  max {:.2} ms  (budget {:.1} ms, overruns {})",
            s.cycle_p50_ns as f64 * 1e-6,
            s.cycle_p99_ns as f64 * 1e-6,
            s.cycle_max_ns as f64 * 1e-6,
            s.budget_ns as f64 * 1e-6,
            s.overruns
        ),
        format!(
            "overhead    p99 {:.3} ms beyond the core cycle",
            s.overhead_p99_ns as f64 * 1e-6
        ),
        format!(
            "scans       seen {}  processed {}  skipped {}  rejected {}  (last seq {})",
            s.scans_seen, s.scans_processed, s.scans_skipped, s.scans_rejected, s.last_scan_seq
        ),
        format!(
            "odometry    seen {}  rejected {}",
            s.odometry_seen, s.odometry_rejected
        ),
        format!(
            "requests    {}  beliefs published {}",
            s.requests, s.beliefs_published
        ),
    ]
}

fn cmd_status(client: &mut Client, a: &StatusArgs) -> Result<()> {
    let s = client.status()?;
    if a.json {
        println!("{}", status_json(&s));
    } else {
        for l in status_lines(&s) {
            println!("{l}");
        }
    }
    Ok(())
}

/// A built-in map name or a map file ([`fuzzyloc_core::map::resolve`]); errors are usage
/// errors (exit code 2).
fn load_map(spec: &str) -> Result<Map> {
    use fuzzyloc_exit::UsageResultExt;
    fuzzyloc_core::map::resolve(spec, None, std::fs::File::open)
        .map_err(|e| anyhow::anyhow!("--map: {e}"))
        .usage()
}

/// Everything drawn in a belief picture, gathered from the daemon (and the optional map).
struct BeliefScene<'a> {
    belief: &'a BeliefSnapshot,
    pose: Option<&'a PoseEstimateV2>,
    lps: Option<&'a LpsSegments>,
    map: Option<&'a Map>,
}

/// Draws the belief like the paper's Fig. 9: the possibility of every cell (max over heading),
/// the map walls, the LPS segments placed at the estimate, the estimate, its box, the other
/// hypotheses; framed by axes in metres, a title, the colour scale and a legend
/// ([`fuzzyloc_cli::plot::framed_map`]). Returns the image (the caller saves it).
fn render_belief(scene: &BeliefScene<'_>, a: &BeliefArgs) -> Result<image::RgbaImage> {
    let h = &scene.belief.header;
    let heights = scene
        .belief
        .heights()
        .context("belief snapshot has no height layer")?;
    let grid = GridView::new(
        h.width,
        h.height,
        h.cell_size_m,
        h.origin_x_m,
        h.origin_y_m,
        heights,
    )
    .context("belief snapshot geometry")?;
    let mut world = grid.world_rect();
    if let Some(m) = scene.map {
        if !m.walls.is_empty() {
            world = world.union(&WorldRect::around_map(m, 0.0).unwrap_or(world));
        }
    }
    let mut canvas = Canvas::new(world, a.px_per_m, a.margin, Color::WHITE)?;
    let cmap = match a.colormap {
        ColorMapArg::Grey => ColorMap::Grey,
        ColorMapArg::Heat => ColorMap::Heat,
        ColorMapArg::Viridis => ColorMap::Viridis,
    };
    // Possibility is in 0..1 after normalisation; a fixed range keeps pictures comparable.
    canvas.heat_map(
        &grid,
        &HeatMapStyle::new(cmap).range(0.0, 1.0).gamma(a.gamma),
    )?;
    if let Some(m) = scene.map {
        canvas.map(m, Color::BLUE, 2.0, Some(Color::rgba(30, 80, 220, 110)));
    }
    if let Some(p) = scene.pose {
        for hyp in p.hypotheses().iter().skip(1) {
            canvas.cross(hyp.x_m, hyp.y_m, 8.0, Color::ORANGE, 1.5);
        }
        if let Ok(b) = WorldRect::new(p.box_min_x_m, p.box_min_y_m, p.box_max_x_m, p.box_max_y_m) {
            canvas.rect(&b, Color::RED, 1.5);
        }
    }
    if let Some(l) = scene.lps {
        // Segments are in the robot frame at the LPS time: place them at the robot estimate.
        let (s, c) = l.robot_heading_rad.sin_cos();
        let to_world = |x: f32, y: f32| {
            let (x, y) = (x as f64, y as f64);
            (l.robot_x_m + c * x - s * y, l.robot_y_m + s * x + c * y)
        };
        for seg in l.segments() {
            let (ax, ay) = to_world(seg.start_x_m, seg.start_y_m);
            let (bx, by) = to_world(seg.end_x_m, seg.end_y_m);
            let wall = seg.flags & fuzzyloc_client::shm::LPS_FLAG_WALL != 0;
            let color = if wall {
                Color::GREEN
            } else {
                Color::rgba(30, 160, 60, 120)
            };
            canvas.line(ax, ay, bx, by, color, if wall { 2.5 } else { 1.5 });
        }
    }
    if let Some(p) = scene.pose {
        canvas.pose(p.x_m, p.y_m, p.heading_rad, 0.2, Color::RED, 2.0);
        canvas.cross(p.x_m, p.y_m, 10.0, Color::RED, 2.0);
    }
    let scale = plot::ColorScale {
        color_map: cmap,
        gamma: a.gamma,
        label: if a.gamma == 1.0 {
            "possibility".into()
        } else {
            format!("possibility (drawn as p^{})", a.gamma)
        },
    };
    let mut legend = Vec::new();
    if scene.map.is_some() {
        legend.push(LegendItem::new("walls", Color::BLUE, Mark::Line));
        legend.push(LegendItem::new(
            "clutter",
            Color::rgba(30, 80, 220, 110),
            Mark::Line,
        ));
    }
    if scene.lps.is_some() {
        legend.push(LegendItem::new(
            "LPS wall segments",
            Color::GREEN,
            Mark::Line,
        ));
        legend.push(LegendItem::new(
            "other LPS segments",
            Color::rgba(30, 160, 60, 120),
            Mark::Line,
        ));
    }
    if scene.pose.is_some() {
        legend.push(LegendItem::new("estimate", Color::RED, Mark::Cross));
        legend.push(LegendItem::new("estimate's box", Color::RED, Mark::Box));
        legend.push(LegendItem::new(
            "other hypotheses",
            Color::ORANGE,
            Mark::Cross,
        ));
    }
    let title = format!(
        "belief #{} ({}×{} cells of {:.2} m)",
        h.seq, h.width, h.height, h.cell_size_m
    );
    Ok(plot::framed_map(&canvas, &title, Some(&scale), &legend)?)
}

fn cmd_belief(client: &mut Client, a: &BeliefArgs) -> Result<()> {
    // Load the map first: a typo should not cost a round trip.
    let map = a.map.as_deref().map(load_map).transpose()?;
    let belief = client.belief()?;
    // A new subscriber gets the daemon's last pose with its next publication: wait a little
    // for it rather than drawing a picture without the estimate.
    let pose = match client.latest_pose()? {
        Some(p) => Some(p),
        None => match client.wait_pose(Duration::from_secs(1)) {
            Ok(p) => Some(p),
            Err(ReceiveError::Timeout { .. }) => None,
            Err(e) => return Err(e.into()),
        },
    };
    let lps = client.latest_lps()?;
    let scene = BeliefScene {
        belief: &belief,
        pose: pose.as_ref(),
        lps: lps.as_ref(),
        map: map.as_ref(),
    };
    let image = render_belief(&scene, a)?;
    image
        .save(&a.png)
        .with_context(|| format!("writing {}", a.png.display()))?;
    let h = &belief.header;
    if a.json {
        println!(
            "{}",
            serde_json::json!({
                "png": a.png.display().to_string(),
                "width_px": image.width(),
                "height_px": image.height(),
                "grid_width": h.width,
                "grid_height": h.height,
                "cell_size_m": num(h.cell_size_m),
                "origin_x_m": num(h.origin_x_m),
                "origin_y_m": num(h.origin_y_m),
                "belief_seq": h.seq,
                "pose": pose.as_ref().map(|p| pose_json(p, None)),
            })
        );
    } else {
        println!(
            "wrote {} ({}×{} px): grid {}×{} cells of {:.3} m, snapshot seq {}",
            a.png.display(),
            image.width(),
            image.height(),
            h.width,
            h.height,
            h.cell_size_m,
            h.seq
        );
    }
    Ok(())
}

fn cmd_latency(client: &mut Client, a: &LatencyArgs, t: Duration) -> Result<()> {
    // Start with a fresh pose: a buffered one would count its time in the buffer.
    let _ = client.latest_pose()?;
    let mut lat_us = Vec::with_capacity(a.count as usize);
    let mut gaps = 0u64;
    let mut last_seq: Option<u64> = None;
    while (lat_us.len() as u64) < a.count {
        let p = match client.wait_pose(t) {
            Ok(p) => p,
            Err(ReceiveError::Interrupted { .. }) => break,
            Err(e) => return Err(no_pose(e, t)),
        };
        // A pose that came with others in one wake-up is the newest; count the skipped ones.
        if let Some(s) = last_seq {
            gaps += p.seq.saturating_sub(s + 1);
        }
        last_seq = Some(p.seq);
        // A pose republished without a scan has no scan-to-client latency.
        if p.flags & fuzzyloc_shm::POSE_FLAG_NO_SCAN != 0 {
            continue;
        }
        if let Some(l) = latency_us(&p, client.last_pose_received_ns()) {
            lat_us.push(l);
        }
    }
    if lat_us.is_empty() {
        bail!("no pose with a scan stamp was received");
    }
    lat_us.sort_by(f64::total_cmp);
    // The same quantiles as every other report (interpolated between closest ranks).
    let q = |p: f64| fuzzyloc_score::stats::quantile_sorted(&lat_us, p).unwrap_or(f64::NAN);
    let (p50, p90, p99, max) = (q(0.5), q(0.9), q(0.99), lat_us[lat_us.len() - 1]);
    if a.json {
        println!(
            "{}",
            serde_json::json!({
                "n": lat_us.len(), "median_us": num(p50), "p90_us": num(p90),
                "p99_us": num(p99), "max_us": num(max), "poses_not_seen": gaps,
            })
        );
    } else {
        println!(
            "scan → pose at client over {} poses: median {:.0} µs, p90 {:.0} µs, p99 {:.0} µs, \
             max {:.0} µs ({} poses superseded before this client woke)",
            lat_us.len(),
            p50,
            p90,
            p99,
            max,
            gaps
        );
    }
    Ok(())
}

/// Redraw period of `fuzzyloc watch`.
const WATCH_FRAME: Duration = Duration::from_millis(200);

fn cmd_watch(client: &mut Client, root: &str, a: &WatchArgs) -> Result<()> {
    let mut out = std::io::stdout();
    let mut last_pose: Option<PoseEstimateV2> = None;
    let mut last_status: Option<DaemonStatus> = None;
    let mut last_pose_at: Option<Instant> = None;
    let mut redraws = 0u64;
    // Hide the cursor while drawing; show it again on every way out.
    write!(out, "\x1b[?25l")?;
    let result = (|| -> Result<()> {
        loop {
            // Collect poses for one frame period (sleeping in the pose listener), then redraw:
            // at most 5 frames per second whatever the scan rate, so the screen does not flicker.
            let frame_end = Instant::now() + WATCH_FRAME;
            loop {
                let left = frame_end.saturating_duration_since(Instant::now());
                if left.is_zero() {
                    break;
                }
                match client.wait_pose(left) {
                    Ok(p) => {
                        last_pose = Some(p);
                        last_pose_at = Some(Instant::now());
                    }
                    Err(ReceiveError::Timeout { .. }) => break,
                    Err(ReceiveError::Interrupted { .. }) => return Ok(()),
                    Err(e) => return Err(e.into()),
                }
            }
            if let Some(s) = client.latest_status()? {
                last_status = Some(s);
            }
            let mut frame = String::new();
            // Home + clear screen: a plain ANSI redraw, no curses.
            frame.push_str("\x1b[H\x1b[2J");
            frame.push_str(&format!(
                "fuzzyloc watch: root '{root}'  ({} reconnects)  Ctrl-C to stop\n\n",
                client.reconnects()
            ));
            match &last_pose {
                Some(p) => {
                    let age = last_pose_at.map_or(0.0, |t| t.elapsed().as_secs_f64());
                    frame.push_str(&format!("{}\n", pose_line(p)));
                    frame.push_str(&format!(
                        "            {} hypotheses  segments: {} extracted, {} in LPS, {} \
                         observed  (received {:.1} s ago)\n",
                        p.hypotheses().len(),
                        p.n_segments_extracted,
                        p.n_segments_lps,
                        p.n_segments_observed,
                        age
                    ));
                }
                None => frame.push_str("no pose yet\n"),
            }
            frame.push('\n');
            match &last_status {
                Some(s) => {
                    for l in status_lines(s) {
                        frame.push_str(&l);
                        frame.push('\n');
                    }
                }
                None => frame.push_str("no status yet (the daemon publishes it at 1 Hz)\n"),
            }
            out.write_all(frame.as_bytes())?;
            out.flush()?;
            redraws += 1;
            if a.count > 0 && redraws >= a.count {
                return Ok(());
            }
        }
    })();
    write!(out, "\x1b[?25h")?;
    out.flush()?;
    result
}
