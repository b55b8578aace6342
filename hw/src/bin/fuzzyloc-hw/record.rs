//! `fuzzyloc-hw record --carmen OUT.log[.gz]`: subscribes to the live scans, odometry and
//! truth of a root and writes them as a CARMEN log that `fuzzyloc eval`, `fuzzyloc map build`
//! and `fuzzyloc-hw replay` read (pairing and line format: `fuzzyloc_hw::record`).
//!
//! It stops on SIGINT/SIGTERM, after `--max-scans` or `--duration-s`, or before the file would
//! pass `--max-mb`; every way flushes what it holds and completes the gzip stream, so the file
//! is always readable. Exit codes: 0 a log was written, 1 a runtime failure (I/O, shared
//! memory) or nothing recorded, 2 bad usage.

use std::fs::File;
use std::io::BufWriter;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use fuzzyloc_carmen::CarmenWriter;
use fuzzyloc_core::geometry::Pose2;
use fuzzyloc_exit::usage_bail;
use fuzzyloc_exit::{num, UsageResultExt};
use fuzzyloc_hw::record::{
    robot_pose_source, write_header, write_scan, Paired, Pairing, PairingConfig, RecScan,
    SinkError, SizedSink, Stamped,
};
use fuzzyloc_shm::iceoryx2::prelude::SignalHandlingMode;
use fuzzyloc_shm::services::{self, Root, TopicSubscriber};
use fuzzyloc_shm::{now_ns, LaserScan, OdometrySample, Truth};
use tracing::{debug, info, warn};

#[derive(Debug, clap::Args)]
#[command(after_help = "Examples:\n  \
    fuzzyloc-hw record --carmen run.log.gz                 until Ctrl-C\n  \
    fuzzyloc-hw record --carmen run.log.gz --mount 0.2,0,0 --max-mb 200 --json\n\n\
    The log plays back with `fuzzyloc-hw replay --carmen run.log.gz`. Its robot poses are the\n\
    truth when one is published (simulator, replay), else the odometry, as in a raw CARMEN log:\n\
    correct it with a SLAM tool before `fuzzyloc map build` or `fuzzyloc eval` on a real robot.")]
pub struct RecordArgs {
    /// Output CARMEN log; a name ending in .gz is gzip-compressed.
    #[arg(long, value_name = "OUT")]
    pub carmen: PathBuf,
    /// Service root: records fuzzyloc/<root>/{scan,odometry,truth}.
    #[arg(long, env = "FUZZYLOC_ROOT", default_value = "default")]
    pub root: String,
    /// Laser mount on the robot, X_M,Y_M,HEADING_DEG (metres, metres, degrees; as
    /// `fuzzyloc-hw run --mount`): written
    /// into the log so that replay and the offline tools place the laser right.
    #[arg(
        long,
        value_delimiter = ',',
        num_args = 1..=3,
        allow_negative_numbers = true,
        value_name = "X_M,Y_M,HEADING_DEG"
    )]
    pub mount: Option<Vec<f64>>,
    /// Stop before the file would grow past this many megabytes (10^6 bytes). Measured on the
    /// bench's office run: 0.9 kB per 361-beam scan gzip-compressed, about 4 kB plain, so at
    /// 75 Hz the default holds about 8 hours gzip-compressed (under 2 hours plain).
    #[arg(long, default_value_t = 2000.0, value_name = "MB")]
    pub max_mb: f64,
    /// Stop after this many scans.
    #[arg(long, value_name = "N")]
    pub max_scans: Option<u64>,
    /// Stop after this many seconds.
    #[arg(long, value_name = "S")]
    pub duration_s: Option<f64>,
    /// Overwrite OUT if it exists.
    #[arg(long)]
    pub force: bool,
    /// Print a JSON summary on stdout at the end.
    #[arg(long)]
    pub json: bool,
}

/// Why the recording ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Stop {
    Signal,
    SizeLimit,
    MaxScans,
    Duration,
}

impl Stop {
    fn as_str(self) -> &'static str {
        match self {
            Stop::Signal => "signal",
            Stop::SizeLimit => "size_limit",
            Stop::MaxScans => "max_scans",
            Stop::Duration => "duration",
        }
    }
}

#[derive(Debug, Default)]
struct Counts {
    scans_received: u64,
    scans_written: u64,
    /// Gaps in the scans' sequence numbers: scans this recorder never saw.
    scans_missed: u64,
    odometry: u64,
    truth: u64,
    with_truth: u64,
    without_odometry: u64,
    odometry_clamped: u64,
    first_stamp_ns: Option<u64>,
    last_stamp_ns: u64,
    last_seq: u64,
}

struct Ports {
    scan: TopicSubscriber<LaserScan>,
    odometry: TopicSubscriber<OdometrySample>,
    truth: TopicSubscriber<Truth>,
}

fn validate(a: &RecordArgs) -> Result<Pose2> {
    if !(a.max_mb.is_finite() && a.max_mb > 0.0 && a.max_mb <= 1e7) {
        usage_bail!(
            "--max-mb must be in (0, 1e7] megabytes, got {}",
            num(a.max_mb)
        );
    }
    if let Some(d) = a.duration_s {
        if !(d.is_finite() && d > 0.0) {
            usage_bail!("--duration-s must be > 0 seconds, got {}", num(d));
        }
    }
    if a.max_scans == Some(0) {
        usage_bail!("--max-scans must be at least 1");
    }
    let mount = match a.mount.as_deref() {
        None => Pose2::IDENTITY,
        Some([x, y, h])
            if [x, y].iter().all(|v| v.is_finite() && v.abs() <= 10.0)
                && h.is_finite()
                && h.abs() <= 360.0 =>
        {
            Pose2::new(*x, *y, h.to_radians())
        }
        Some(v) => usage_bail!(
            "--mount needs X_M,Y_M,HEADING_DEG: three finite numbers, x and y within ±10 m, \
             the heading within ±360°, got {v:?}"
        ),
    };
    if a.carmen.exists() && !a.force {
        usage_bail!(
            "{} exists (give --force to overwrite it)",
            a.carmen.display()
        );
    }
    Ok(mount)
}

pub fn run(a: &RecordArgs) -> Result<()> {
    crate::init_logging();
    let mount = validate(a)?;
    let root = Root::new(&a.root).context("--root").usage()?;
    let file = File::create(&a.carmen)
        .with_context(|| format!("cannot create {}", a.carmen.display()))
        .usage()?;
    let gzip = a.carmen.extension().is_some_and(|e| e == "gz");
    let limit_bytes = (a.max_mb * 1e6) as u64;
    let mut sink = SizedSink::new(BufWriter::new(file), gzip, limit_bytes);

    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst))
            .context("installing the SIGINT/SIGTERM handler")?;
    }
    // Signals are ours (ctrlc), so iceoryx2 must not take them.
    let node = services::create_node_with("fuzzyloc-hw-record", SignalHandlingMode::Disabled)?;
    let ports = Ports {
        scan: services::scan(&node, &root)?.subscriber(Some(64))?,
        odometry: services::odometry(&node, &root)?.subscriber(Some(64))?,
        truth: services::truth(&node, &root)?.subscriber(Some(64))?,
    };
    let mut w = CarmenWriter::new();
    write_header(&mut w, &mount, 0.0);
    let header = w.into_string();
    sink.write_chunk(header.as_bytes())
        .map_err(|e| anyhow::anyhow!("{}: {e}", a.carmen.display()))
        .usage()?;
    info!(
        "recording fuzzyloc/{root}/{{scan,odometry,truth}} into {} (Ctrl-C to stop, at most {} MB)",
        a.carmen.display(),
        a.max_mb
    );

    let mut counts = Counts::default();
    let result = record_loop(a, &ports, &stop, &mount, &mut sink, &mut counts);
    let (reason, loop_error) = match result {
        Ok(r) => (Some(r), None),
        Err(e) => (None, Some(e)),
    };
    // Whatever ended the loop, the file is completed: a log cut short is still a log.
    let (mut out, bytes) = sink
        .finish()
        .with_context(|| format!("completing {}", a.carmen.display()))?;
    std::io::Write::flush(&mut out).with_context(|| format!("writing {}", a.carmen.display()))?;
    out.get_ref().sync_all().ok();
    if let Some(e) = loop_error {
        return Err(e);
    }
    let reason = reason.expect("no error means a reason");
    summarize(a, &counts, bytes, reason)
}

fn summarize(a: &RecordArgs, c: &Counts, bytes: u64, reason: Stop) -> Result<()> {
    let span_s = c
        .first_stamp_ns
        .map_or(0.0, |f| (c.last_stamp_ns - f) as f64 * 1e-9);
    info!(
        "stopped ({}): {} scans ({} with truth, {} missed), {} odometry and {} truth samples, \
         {:.1} s of log, {:.3} MB in {}",
        reason.as_str(),
        c.scans_written,
        c.with_truth,
        c.scans_missed,
        c.odometry,
        c.truth,
        span_s,
        bytes as f64 * 1e-6,
        a.carmen.display()
    );
    if a.json {
        println!(
            "{}",
            serde_json::json!({
                "path": a.carmen.display().to_string(),
                "stopped": reason.as_str(),
                "scans": c.scans_written,
                "scans_received": c.scans_received,
                "scans_missed": c.scans_missed,
                "scans_with_truth": c.with_truth,
                "scans_without_odometry": c.without_odometry,
                "scans_odometry_clamped": c.odometry_clamped,
                "odometry_samples": c.odometry,
                "truth_samples": c.truth,
                "log_span_s": span_s,
                "bytes": bytes,
                "max_bytes": (a.max_mb * 1e6) as u64,
            })
        );
    }
    if c.scans_written == 0 {
        bail!(
            "no scan was recorded: is `fuzzyloc-hw run` (or replay) publishing on root '{}'? \
             (the log {} holds its header only)",
            a.root,
            a.carmen.display()
        );
    }
    Ok(())
}

/// Receives, pairs and writes until a stop condition; returns which one.
fn record_loop(
    a: &RecordArgs,
    ports: &Ports,
    stop: &AtomicBool,
    mount: &Pose2,
    sink: &mut SizedSink<BufWriter<File>>,
    c: &mut Counts,
) -> Result<Stop> {
    let mut pairing = Pairing::new(PairingConfig::default());
    let t0 = now_ns();
    let end_ns = a.duration_s.map(|d| t0 + (d * 1e9) as u64);
    let mut next_progress_ns = t0 + 5_000_000_000;
    let mut w = CarmenWriter::default();
    let mut ranges = Vec::new();
    let mut pose_source: Option<&'static str> = None;
    loop {
        let signalled = stop.load(Ordering::SeqCst);
        let now = now_ns();
        let timed_out = end_ns.is_some_and(|e| now >= e);
        if !(signalled || timed_out) {
            // A signal interrupts the wait (Err): the flag is read at the top of the loop.
            let _ = ports
                .scan
                .listener
                .timed_wait(|_| {}, Duration::from_millis(50));
        }
        receive(ports, &mut pairing, c)?;
        let now = now_ns();
        let flush = signalled || timed_out;
        while let Some(p) = pairing.next_ready(now, flush) {
            w.clear();
            if pose_source.is_none() {
                // The first scan decides what the log's robot poses are (the PARAM says).
                let src = robot_pose_source(&p);
                w.param("fuzzyloc_robot_pose", src, p.scan.stamp_ns as f64 * 1e-9);
                pose_source = Some(src);
            }
            write_scan(&mut w, &p, mount, &mut ranges);
            match sink.write_chunk(w.as_str().as_bytes()) {
                Ok(()) => {
                    count_written(c, &p);
                    debug!("scan {} written", p.scan.seq);
                }
                Err(SinkError::Full(e)) => {
                    warn!(
                        "size limit reached: {e}; stopping with {} scans in {} (raise --max-mb \
                         to record longer)",
                        c.scans_written,
                        a.carmen.display()
                    );
                    return Ok(Stop::SizeLimit);
                }
                Err(SinkError::Io(e)) => {
                    return Err(e).with_context(|| format!("writing {}", a.carmen.display()))
                }
            }
            if a.max_scans.is_some_and(|n| c.scans_written >= n) {
                return Ok(Stop::MaxScans);
            }
        }
        if flush {
            return Ok(if signalled {
                Stop::Signal
            } else {
                Stop::Duration
            });
        }
        if now >= next_progress_ns {
            next_progress_ns = now + 5_000_000_000;
            info!(
                "{} scans ({} missed), {} odometry, {} truth samples, {:.2} MB",
                c.scans_written,
                c.scans_missed,
                c.odometry,
                c.truth,
                sink.bound_bytes() as f64 * 1e-6
            );
        }
    }
}

fn count_written(c: &mut Counts, p: &Paired) {
    if c.scans_written == 0 {
        info!(
            "first scan written (seq {}, {} beams, {})",
            p.scan.seq,
            p.scan.ranges_m.len(),
            robot_pose_source(p)
        );
    }
    c.scans_written += 1;
    c.with_truth += u64::from(p.truth.is_some());
    c.without_odometry += u64::from(p.odometry.is_none());
    c.odometry_clamped += u64::from(p.odometry.is_some_and(|o| o.clamped));
    c.first_stamp_ns.get_or_insert(p.scan.stamp_ns);
    c.last_stamp_ns = p.scan.stamp_ns;
}

/// Takes everything pending out of shared memory into the pairing.
fn receive(ports: &Ports, pairing: &mut Pairing, c: &mut Counts) -> Result<()> {
    for dead in [
        ports.scan.drain_events(),
        ports.odometry.drain_events(),
        ports.truth.drain_events(),
    ] {
        if dead {
            info!("a publisher went away (the recorder keeps waiting for it)");
        }
    }
    while let Some(s) = ports.odometry.subscriber.receive().context("odometry")? {
        let o = s.payload();
        if o.is_finite() {
            c.odometry += 1;
            pairing.push_odometry(Stamped {
                stamp_ns: o.stamp_ns,
                pose: Pose2::new(o.x_m, o.y_m, o.heading_rad),
            });
        }
    }
    while let Some(s) = ports.truth.subscriber.receive().context("truth")? {
        let t = s.payload();
        let pose = Pose2::new(t.x_m, t.y_m, t.heading_rad);
        if pose.is_finite() {
            c.truth += 1;
            pairing.push_truth(Stamped {
                stamp_ns: t.stamp_ns,
                pose,
            });
        }
    }
    let recv_ns = now_ns();
    while let Some(s) = ports.scan.subscriber.receive().context("scan")? {
        let l = s.payload();
        if !l.is_well_formed() {
            warn!("scan seq {}: malformed geometry, skipped", l.seq);
            continue;
        }
        c.scans_received += 1;
        // A restarted publisher starts at 1 again: only forward gaps are losses.
        if c.last_seq != 0 && l.seq > c.last_seq + 1 {
            c.scans_missed += l.seq - c.last_seq - 1;
        }
        c.last_seq = l.seq;
        pairing.push_scan(
            RecScan {
                stamp_ns: l.stamp_ns,
                seq: l.seq,
                start_angle_rad: l.start_angle_rad,
                increment_rad: l.increment_rad,
                max_range_m: l.max_range_m,
                ranges_m: l.ranges().to_vec(),
            },
            recv_ns,
        );
    }
    Ok(())
}
