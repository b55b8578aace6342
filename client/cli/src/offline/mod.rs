//! Offline tools on recorded robot logs. The `fuzzyloc` binary's `main.rs`
//! dispatches `fuzzyloc map ...` to [`run_map`] and `fuzzyloc eval ...` to [`run_eval`].
//!
//! * `fuzzyloc map build --carmen LOG --subset even --out MAP.toml`: a line map of walls from
//!   the log's scans at their ground-truth poses ([`mapbuild`]).
//! * `fuzzyloc map render MAP.toml --png FILE [--carmen LOG]`: draws a map, optionally over
//!   the log's scan points and its true path.
//! * `fuzzyloc map import MAP.yaml --out MAP.toml` / `fuzzyloc map export MAP.toml --yaml
//!   OUT.yaml`: ROS occupancy maps in and out ([`rosmap`], on `fuzzyloc_mapio`).
//! * `fuzzyloc eval --map MAP.toml --carmen LOG --subset odd ...`: runs the log through the
//!   localizer, no IPC, and scores it ([`eval`]).
//!
//! Map and evaluation subsets are disjoint (`even`/`odd`, `first-half`/`second-half`) so that
//! the map never "peeks" at the scans it is evaluated on.

pub mod eval;
pub mod figures;
pub mod mapbuild;
pub mod profile;
pub mod rosmap;
#[cfg(test)]
mod sim_tests;

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use fuzzyloc_carmen::{CarmenLog, ReadConfig};
use fuzzyloc_core::localizer::{Localizer, LocalizerConfig};
use fuzzyloc_core::map::Map;
use fuzzyloc_exit::{UsageError, UsageResultExt};

use self::eval::{EvalConfig, Mode, OdometryKind};
use self::mapbuild::{MapBuildConfig, MapBuilder};

/// Which scans of a log a tool uses (indices count the log's front-laser scans with a pose).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Subset {
    /// Scans 0, 2, 4, ...
    Even,
    /// Scans 1, 3, 5, ...
    Odd,
    /// The first half of the scans (by count).
    FirstHalf,
    /// The second half of the scans (by count).
    SecondHalf,
    /// Every scan.
    All,
}

impl Subset {
    /// Indices into `log.scans` of the subset (only scans with a ground truth).
    pub fn select(&self, log: &CarmenLog) -> Vec<usize> {
        let with_truth: Vec<usize> = (0..log.scans.len())
            .filter(|&i| log.scans[i].truth.is_some())
            .collect();
        let n = with_truth.len();
        with_truth
            .into_iter()
            .enumerate()
            .filter(|&(j, _)| match self {
                Subset::Even => j % 2 == 0,
                Subset::Odd => j % 2 == 1,
                Subset::FirstHalf => j < n / 2,
                Subset::SecondHalf => j >= n / 2,
                Subset::All => true,
            })
            .map(|(_, i)| i)
            .collect()
    }

    pub fn name(&self) -> &'static str {
        match self {
            Subset::Even => "even",
            Subset::Odd => "odd",
            Subset::FirstHalf => "first-half",
            Subset::SecondHalf => "second-half",
            Subset::All => "all",
        }
    }
}

const MAP_AFTER_HELP: &str = "\
Examples:
  fuzzyloc map build --carmen intel-corrected.log.gz --subset even --out intel-even.toml
  fuzzyloc map render intel-even.toml --png intel-even.png --carmen intel-corrected.log.gz
  fuzzyloc map render office --png office.png          (a built-in map)

The built map is the a-priori map for `fuzzyloc eval`: build it from `even` and evaluate on
`odd` (or first-half / second-half) so that the map never contains the evaluated scans.";

/// `fuzzyloc map build|render`.
#[derive(Debug, clap::Subcommand)]
pub enum MapCommand {
    /// Build a line map of walls from a CARMEN log's scans at their corrected poses.
    ///
    /// Each scan's fuzzy segments (the localizer's own extractor) are moved to the world frame
    /// with the log's ground-truth pose and fused with collinear, overlapping segments; walls
    /// shorter than --min-length-m or seen in fewer than --min-scans scans are dropped.
    #[command(after_help = MAP_AFTER_HELP)]
    Build(MapBuildArgs),
    /// Draw a map (TOML file or built-in name) as a PNG, optionally over a log's scan points.
    #[command(after_help = MAP_AFTER_HELP)]
    Render(MapRenderArgs),
    /// Import a ROS map_server / nav2 occupancy map (YAML + PGM/PNG) as a line map.
    #[command(after_help = rosmap::IMPORT_AFTER_HELP)]
    Import(rosmap::MapImportArgs),
    /// Export a line map as a ROS occupancy map (YAML + PGM), e.g. to view it in RViz.
    #[command(after_help = rosmap::IMPORT_AFTER_HELP)]
    Export(rosmap::MapExportArgs),
}

/// `fuzzyloc map build`.
#[derive(Debug, clap::Args)]
pub struct MapBuildArgs {
    /// CARMEN log (plain or .gz) with corrected poses.
    #[arg(long, value_name = "LOG")]
    pub carmen: PathBuf,
    /// Which scans to build from.
    #[arg(long, value_enum, default_value_t = Subset::Even)]
    pub subset: Subset,
    /// Output map (TOML, the map format that `fuzzylocd`'s `map` config key reads).
    #[arg(long, value_name = "MAP.toml")]
    pub out: PathBuf,
    /// Shortest wall kept, metres.
    #[arg(long, default_value_t = 1.0, value_name = "M")]
    pub min_length_m: f64,
    /// Fewest distinct scans a kept wall was seen in.
    #[arg(long, default_value_t = 3, value_name = "N")]
    pub min_scans: u32,
    /// Largest direction difference for fusing two segments, degrees.
    #[arg(long, default_value_t = 3.0, value_name = "DEG")]
    pub max_angle_deg: f64,
    /// Largest distance of a segment's endpoints from the wall it joins, metres.
    #[arg(long, default_value_t = 0.05, value_name = "M")]
    pub max_offset_m: f64,
    /// Largest gap along the line between a segment and the wall it joins, metres.
    #[arg(long, default_value_t = 0.20, value_name = "M")]
    pub max_gap_m: f64,
    /// Drop walls that more than this fraction of the beams meeting them pass through (free
    /// space check with the same scans); 1 disables it.
    #[arg(long, default_value_t = 0.3, value_name = "RATIO")]
    pub max_pass_through: f64,
    /// Drop a wall when a better supported wall (fitted to more readings) runs along it: both
    /// its endpoints within this distance of that wall's line, directions within 10°, and 90 %
    /// of its length beside it (a surface fitted twice); 0 keeps every wall.
    #[arg(long, default_value_t = 0.2, value_name = "M")]
    pub max_duplicate_offset_m: f64,
    /// The wall uncertainty the map declares (`uncertainty_m`, widening the localizer's
    /// sensor-model bands); default: measured, the 90 % quantile of the used segments' distance
    /// from the wall they run along.
    #[arg(long, value_name = "M")]
    pub uncertainty_m: Option<f64>,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

/// `fuzzyloc map render`.
#[derive(Debug, clap::Args)]
pub struct MapRenderArgs {
    /// The name of a built-in map, or a map TOML file (a path with a `/` or ending in `.toml`;
    /// a built-in name wins).
    #[arg(value_name = "MAP")]
    pub map: String,
    /// Output PNG.
    #[arg(long, value_name = "FILE")]
    pub png: PathBuf,
    /// Draw this log's scan points (at their corrected poses) and true path under the map.
    #[arg(long, value_name = "LOG")]
    pub carmen: Option<PathBuf>,
    /// Which of the log's scans to draw.
    #[arg(long, value_enum, default_value_t = Subset::All)]
    pub subset: Subset,
    /// Resolution, pixels per metre.
    #[arg(long, default_value_t = 40.0, value_name = "PX")]
    pub px_per_m: f64,
}

const EVAL_AFTER_HELP: &str = "\
Examples:
  fuzzyloc eval --map intel-even.toml --carmen intel-corrected.log.gz --subset odd \\
      --odometry derived --mode tracking
  fuzzyloc eval --map intel-even.toml --carmen intel-corrected.log.gz --subset odd \\
      --odometry synthetic --seed 3 --mode global --starts 20 --json --figures out/

Odometry: `derived` chains the log's ODOM increments (in the SLAM-corrected logs the ODOM
stream is re-anchored at every corrected pose; the re-anchoring jumps are skipped, so it is
real but lossy odometry); `synthetic` takes the true increments and adds the declared,
seeded skid-steer noise (rotation scale 1.07, sigma_theta = 0.1|dtheta| + 1 deg/m,
sigma_d = 5 %, lateral slip 2 %).

Metrics (from the convergence on): position and heading error of the estimate against the
log's corrected pose, truth inside the reported box, cycle time (odometry + scan). Global mode
runs --starts times from total ignorance at evenly spaced scans, each for --window-m of path;
a start succeeds when it converges (localized, error < 0.3 m) and then stays within 0.3 m for
90 % of the remaining scans.";

/// `fuzzyloc eval`.
#[derive(Debug, clap::Args)]
#[command(after_help = EVAL_AFTER_HELP)]
pub struct EvalArgs {
    /// A-priori map: a built-in name, or a TOML file (e.g. from `fuzzyloc map build`; a path
    /// with a `/` or ending in `.toml`).
    #[arg(long, value_name = "MAP")]
    pub map: String,
    /// CARMEN log (plain or .gz) with corrected poses (the ground truth).
    #[arg(long, value_name = "LOG")]
    pub carmen: PathBuf,
    /// Which scans to evaluate on (disjoint from the map's).
    #[arg(long, value_enum, default_value_t = Subset::Odd)]
    pub subset: Subset,
    /// Odometry fed between scans.
    #[arg(long, value_enum, default_value_t = OdometryKind::Derived)]
    pub odometry: OdometryKind,
    /// Seed of the synthetic odometry noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Tracking from the first scan's true pose, or global localization from ignorance.
    #[arg(long, value_enum, default_value_t = Mode::Tracking)]
    pub mode: Mode,
    /// Global mode: number of runs from ignorance, evenly spaced over the log.
    #[arg(long, default_value_t = 20, value_name = "K")]
    pub starts: usize,
    /// Global mode: true path length of each run, metres.
    #[arg(long, default_value_t = 30.0, value_name = "M")]
    pub window_m: f64,
    /// Use only the first N scans of the subset (quick runs).
    #[arg(long, value_name = "N")]
    pub max_scans: Option<usize>,
    /// Tracking start: half-width of the initial box, metres.
    #[arg(long, default_value_t = 0.3, value_name = "M")]
    pub start_sigma_xy_m: f64,
    /// Tracking start: half-width of the initial heading interval, degrees.
    #[arg(long, default_value_t = 5.0, value_name = "DEG")]
    pub start_sigma_heading_deg: f64,
    /// Print the report as JSON (the bench's report.json keys + global_success_ratio, starts).
    #[arg(long)]
    pub json: bool,
    /// Write figures (trajectory over the map, error along the path) into this directory.
    #[arg(long, value_name = "DIR")]
    pub figures: Option<PathBuf>,
    /// Localizer parameter overrides: a TOML file in the daemon's format, its algorithm keys
    /// only (`max_odometry_jump_m`, `[extractor]`, `[lps]`, `[registration]`, `[grid]` and its subtables; read by
    /// fuzzyloc-config, see `fuzzylocd --print-config`). Default: the core's defaults.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// A built-in map name or a map file ([`fuzzyloc_core::map::resolve`]).
/// Errors are usage errors (exit code 2): the map is named on the command line.
pub fn load_map(name: &str) -> Result<Map> {
    fuzzyloc_core::map::resolve(name, None, std::fs::File::open).usage()
}

/// Reads a CARMEN log, reporting its bad lines on the log output.
pub fn load_log(path: &Path) -> Result<CarmenLog> {
    // Named on the command line: an unreadable log is a usage error (exit code 2).
    let log = CarmenLog::read_file(path, &ReadConfig::default()).usage()?;
    for b in log.bad_lines.iter().take(20) {
        tracing::warn!("{}: {b}", path.display());
    }
    if !log.bad_lines.is_empty() {
        tracing::warn!(
            "{}: {} bad line(s) skipped",
            path.display(),
            log.bad_lines.len()
        );
    }
    if log.scans.is_empty() {
        // A log without scans is a bad input file, like an unreadable one (exit code 2).
        fuzzyloc_exit::usage_bail!(
            "{}: no front-laser scan (FLASER, ROBOTLASER1, RAWLASER1) in {} lines",
            path.display(),
            log.n_lines
        );
    }
    tracing::info!(
        "{}: {} scans, {} ODOM lines, laser mount {:?}",
        path.display(),
        log.scans.len(),
        log.odometry.len(),
        log.laser_mount
    );
    Ok(log)
}

fn progress_bar(len: u64, quiet: bool, what: &str) -> indicatif::ProgressBar {
    if quiet {
        return indicatif::ProgressBar::hidden();
    }
    let pb = indicatif::ProgressBar::new(len);
    pb.set_style(
        indicatif::ProgressStyle::with_template(
            "{msg} [{bar:40}] {pos}/{len} scans, {per_sec}, eta {eta}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    pb.set_message(what.to_string());
    pb
}

pub fn run_map(cmd: &MapCommand) -> Result<()> {
    match cmd {
        MapCommand::Build(a) => build_map(a),
        MapCommand::Render(a) => render_map(a),
        MapCommand::Import(a) => rosmap::import(a),
        MapCommand::Export(a) => rosmap::export(a),
    }
}

fn build_map(a: &MapBuildArgs) -> Result<()> {
    // Options first: a bad one should not cost a log's parse and a whole build.
    if let Some(u) = a.uncertainty_m {
        if !(u.is_finite() && (0.0..=1.0).contains(&u)) {
            fuzzyloc_exit::usage_bail!("--uncertainty-m {u}: must be a number of metres in [0, 1]");
        }
    }
    let d = a.max_duplicate_offset_m;
    if !(d.is_finite() && (0.0..=1.0).contains(&d)) {
        fuzzyloc_exit::usage_bail!(
            "--max-duplicate-offset-m {d}: must be a number of metres in [0, 1] (0 keeps every wall)"
        );
    }
    let log = load_log(&a.carmen)?;
    let idx = a.subset.select(&log);
    if idx.is_empty() {
        fuzzyloc_exit::usage_bail!(
            "{}: the subset {} has no scan with a pose",
            a.carmen.display(),
            a.subset.name()
        );
    }
    let cfg = MapBuildConfig {
        max_angle_rad: a.max_angle_deg.to_radians(),
        max_offset_m: a.max_offset_m,
        max_gap_m: a.max_gap_m,
        min_length_m: a.min_length_m,
        min_scans: a.min_scans,
        max_pass_through: a.max_pass_through,
        max_duplicate_offset_m: a.max_duplicate_offset_m,
        ..Default::default()
    };
    // The localizer's own perception, with its documented defaults.
    let extractor = LocalizerConfig::new(log.laser_mount).extractor;
    let mut b = MapBuilder::new(cfg, extractor, log.laser_mount);
    let t0 = Instant::now();
    let pb = progress_bar(idx.len() as u64, a.json, "map build");
    for &i in &idx {
        let s = &log.scans[i];
        b.add_scan(&s.scan, &s.truth.expect("selected scans have a pose"));
        pb.inc(1);
    }
    pb.finish_and_clear();
    let raster = b.take_points();
    let (walls, stats) = b.finish();
    let points = raster.points(&walls);
    if walls.is_empty() {
        bail!(
            "no wall survived the filters ({stats:?}); try a lower --min-scans or --min-length-m"
        );
    }
    let stem = a
        .carmen
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let stem = stem
        .trim_end_matches(".gz")
        .trim_end_matches(".log")
        .to_string();
    let uncertainty_m = a.uncertainty_m.unwrap_or(stats.uncertainty_m);
    let mut map =
        Map::new(format!("{stem}-{}", a.subset.name()), walls).with_uncertainty(uncertainty_m);
    map.points = points;
    // A huge log could give more points than a map may hold: refused here, not at loading.
    map.validate(&a.out.display().to_string())
        .map_err(|e| anyhow::anyhow!("the built map cannot be written: {e}"))?;
    let total_len: f64 = map.walls.iter().map(|w| w.length_m()).sum();
    let header = format!(
        "# Built by: fuzzyloc map build --carmen {} --subset {} --min-length-m {} --min-scans {} \
         --max-angle-deg {} --max-offset-m {} --max-gap-m {} --max-pass-through {} --max-duplicate-offset-m {}{}\n# {} scans, {} segments used, {} walls, {:.1} m of wall\n",
        a.carmen.display(),
        a.subset.name(),
        a.min_length_m,
        a.min_scans,
        a.max_angle_deg,
        a.max_offset_m,
        a.max_gap_m,
        a.max_pass_through,
        a.max_duplicate_offset_m,
        a.uncertainty_m
            .map_or(String::new(), |u| format!(" --uncertainty-m {u}")),
        stats.scans_used,
        stats.segments_used,
        map.walls.len(),
        total_len
    );
    std::fs::write(&a.out, header + &map.to_toml_string())
        .with_context(|| format!("writing {}", a.out.display()))?;
    let bounds = map.bounds();
    let elapsed = t0.elapsed().as_secs_f64();
    if a.json {
        println!(
            "{}",
            serde_json::json!({
                "out": a.out.display().to_string(),
                "scans": stats.scans_used,
                "segments_extracted": stats.segments_extracted,
                "segments_used": stats.segments_used,
                "clusters": stats.clusters,
                "walls_carved": stats.walls_carved,
                "walls_duplicate": stats.walls_duplicate,
                "uncertainty_m": uncertainty_m,
                "measured_spread_m": stats.uncertainty_m,
                "walls": map.walls.len(),
                "wall_length_m": total_len,
                "points": map.points.len(),
                "extent_m": [bounds.width_m(), bounds.height_m()],
                "seconds": elapsed,
            })
        );
    } else {
        println!(
            "{}: {} walls ({total_len:.1} m) and {} points from {} scans ({} segments, {} clusters, {} carved, {} duplicates), {:.1} x {:.1} m, uncertainty {uncertainty_m:.3} m, {elapsed:.1} s",
            a.out.display(),
            map.walls.len(),
            map.points.len(),
            stats.scans_used,
            stats.segments_used,
            stats.clusters,
            stats.walls_carved,
            stats.walls_duplicate,
            bounds.width_m(),
            bounds.height_m()
        );
    }
    Ok(())
}

fn render_map(a: &MapRenderArgs) -> Result<()> {
    let map = load_map(&a.map)?;
    let log = a.carmen.as_deref().map(load_log).transpose()?;
    let idx = log.as_ref().map(|l| a.subset.select(l)).unwrap_or_default();
    figures::map_over_scans(&map, log.as_ref(), &idx, a.px_per_m, &a.png)?;
    println!("{}: {} walls", a.png.display(), map.walls.len());
    Ok(())
}

pub fn run_eval(a: &EvalArgs) -> Result<()> {
    let map = load_map(&a.map)?;
    let log = load_log(&a.carmen)?;
    let mut idx = a.subset.select(&log);
    if let Some(n) = a.max_scans {
        idx.truncate(n);
    }
    if idx.len() < 2 {
        fuzzyloc_exit::usage_bail!(
            "{}: the subset {} has {} scan(s) with a pose, need 2",
            a.carmen.display(),
            a.subset.name(),
            idx.len()
        );
    }
    let cfg = EvalConfig {
        odometry: a.odometry,
        seed: a.seed,
        mode: a.mode,
        starts: a.starts,
        window_m: a.window_m,
        start_sigma_xy_m: a.start_sigma_xy_m,
        start_sigma_heading_rad: a.start_sigma_heading_deg.to_radians(),
        ..Default::default()
    };
    let n_walls = map.walls.len();
    let t_build = std::time::Instant::now();
    let mut loc = Localizer::new(
        map.clone(),
        localizer_config(&log, a.config.as_deref()).usage()?,
    )
    .map_err(|e| UsageError::new(format!("{}: cannot build the localizer: {e}", a.map)))?;
    tracing::info!(
        "{}: localizer built in {:.2} s ({} × {} cells, {} wall records)",
        a.map,
        t_build.elapsed().as_secs_f64(),
        loc.grid().width(),
        loc.grid().height(),
        loc.grid().wall_table().len()
    );
    let expected = match a.mode {
        Mode::Tracking => idx.len() as u64,
        // Each run covers about window_m of path; the bar's length is an estimate.
        Mode::Global => (a.starts as f64
            * idx.len() as f64
            * (a.window_m / log.truth_path_length_m().max(1e-9)).min(1.0))
        .ceil() as u64,
    };
    let pb = progress_bar(expected, a.quiet || a.json, "eval");
    let t0 = Instant::now();
    let ev = eval::evaluate(&log, &idx, &mut loc, &cfg, &mut || pb.inc(1));
    pb.finish_and_clear();
    let elapsed = t0.elapsed().as_secs_f64();
    if let Some(dir) = &a.figures {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        figures::evaluation(&map, &log, &ev, dir)?;
    }
    let mut j = ev.to_json();
    let obj = j.as_object_mut().expect("object");
    obj.insert("log".into(), a.carmen.display().to_string().into());
    obj.insert("map".into(), a.map.clone().into());
    obj.insert("map_walls".into(), n_walls.into());
    obj.insert("subset".into(), a.subset.name().into());
    obj.insert(
        "odometry".into(),
        format!("{:?}", a.odometry).to_lowercase().into(),
    );
    obj.insert("seed".into(), a.seed.into());
    obj.insert(
        "config".into(),
        a.config.as_ref().map(|p| p.display().to_string()).into(),
    );
    obj.insert("mode".into(), format!("{:?}", a.mode).to_lowercase().into());
    obj.insert("seconds".into(), elapsed.into());
    // Map quality, independent of the localizer: beams (< 8 m, every 4th) of the evaluated
    // scans at their true poses that end within 10 cm of a wall (any wall / walls of >= 2 m).
    let agree = |min_wall_m| eval::map_agreement(&log, &idx, &map, 0.10, min_wall_m, 8.0, 4);
    obj.insert("map_agreement_10cm".into(), agree(0.0).into());
    obj.insert("map_agreement_10cm_walls_2m".into(), agree(2.0).into());
    // What the log's odometry can support: its derived increments against the truth
    // (reversing the logged odometry lost, rotation and translation errors per increment).
    let od = log.derived_odometry_agreement(&idx);
    obj.insert(
        "derived_odometry".into(),
        serde_json::json!({
            "increments": od.increments,
            "path_m": od.path_m,
            "backward_increments": od.backward,
            "backward_m": od.backward_m,
            "backward_reported_forward": od.backward_reported_forward,
            "rotation_error_deg_median": od.rotation_error_deg_median,
            "rotation_error_deg_p95": od.rotation_error_deg_p95,
            "translation_error_m_median": od.translation_error_m_median,
            "translation_error_m_p95": od.translation_error_m_p95,
        }),
    );
    // The localizer's own counters: where the belief was reset, what was rejected.
    let st = loc.stats();
    obj.insert(
        "localizer_stats".into(),
        serde_json::json!({
            "resets_on_collapse": st.grid.resets_on_collapse,
            "resets_on_rejection": st.grid.resets_on_rejection,
            "lps_resets": st.lps_resets,
            "observations_applied": st.grid.observations_applied,
            "observations_rejected": st.grid.observations_rejected,
            "observations_unmatched": st.grid.observations_unmatched,
            "odometry_rejected": st.odometry_rejected,
            "odometry_corrected": st.odometry_corrected,
        }),
    );
    if a.json {
        println!("{}", serde_json::to_string_pretty(&j)?);
    } else {
        print_human(&ev, a, elapsed);
        println!("  localizer            {}", j["localizer_stats"]);
        println!(
            "  map agreement        {} of beams within 10 cm of a wall ({} of walls >= 2 m)",
            j["map_agreement_10cm"], j["map_agreement_10cm_walls_2m"]
        );
        println!(
            "  derived odometry     {} increments over {:.0} m: {} reversing ({:.1} m), {} of \
             them reported forwards; per increment rotation error median {:.2}° p95 {:.2}°, \
             translation error median {:.3} m p95 {:.3} m",
            od.increments,
            od.path_m,
            od.backward,
            od.backward_m,
            od.backward_reported_forward,
            od.rotation_error_deg_median,
            od.rotation_error_deg_p95,
            od.translation_error_m_median,
            od.translation_error_m_p95
        );
    }
    Ok(())
}

/// The localizer's configuration for a log: its laser mount, the overrides of `config` (if
/// any) over the documented defaults.
fn localizer_config(log: &CarmenLog, config: Option<&Path>) -> Result<LocalizerConfig> {
    let Some(path) = config else {
        return Ok(LocalizerConfig::new(log.laser_mount));
    };
    let shown = path.display().to_string();
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {shown}"))?;
    Ok(profile::localizer_config(&text, &shown, log.laser_mount)?)
}

fn print_human(ev: &eval::Evaluation, a: &EvalArgs, elapsed: f64) {
    let opt = |v: Option<f64>, unit: &str| v.map_or("n/a".to_string(), |v| format!("{v:.3}{unit}"));
    println!(
        "{} on {} ({} subset, {:?} odometry, {:?} mode): {} scans in {elapsed:.1} s",
        a.map,
        a.carmen.display(),
        a.subset.name(),
        a.odometry,
        a.mode,
        ev.scans
    );
    println!(
        "  converged after      {} scans, {}",
        opt(ev.converged_after_scans, ""),
        opt(ev.converged_after_m, " m")
    );
    if let Some(p) = ev.position_error_m {
        println!(
            "  position error       median {:.3} m, p95 {:.3} m, max {:.3} m",
            p.median, p.p95, p.max
        );
    }
    if let Some(h) = ev.heading_error_deg {
        println!(
            "  heading error        median {:.2}°, p95 {:.2}°, max {:.2}°",
            h.median, h.p95, h.max
        );
    }
    println!("  truth in box         {}", opt(ev.truth_in_box_ratio, ""));
    println!(
        "  truth in 2σ ellipse  {} (heading within 2σ {}; target ≥ 0.90)",
        opt(ev.truth_in_2sigma_ratio, ""),
        opt(ev.heading_in_2sigma_ratio, "")
    );
    if let Some(c) = ev.cycle_ms {
        println!(
            "  cycle                median {:.3} ms, p99 {:.3} ms, max {:.3} ms",
            c.median, c.p99, c.max
        );
    }
    if let Some(g) = ev.global_success_ratio {
        println!("  global success       {:.2} of {} starts", g, ev.starts);
    }
    println!(
        "  confident & wrong    {} scans (> 1 m); odometry pieces rejected {}; scans without segments {}",
        ev.confident_wrong_scans, ev.odometry_rejected, ev.scans_without_segments
    );
}
