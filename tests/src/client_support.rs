//! Helpers of the client tests (`tests/tests/client_*.rs`), on top of the crate's shared ones
//! (binaries, roots, processes, the synthetic robot): run the `fuzzyloc` CLI under a watchdog,
//! a stand-in daemon for testing the CLI and the client library on their own, PNG checks.
//!
//! Every wait here is a watchdog (a generous deadline that fails the test with a message when
//! it passes), never a timing assertion.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use fuzzyloc_shm::services::{self, Ipc};
use fuzzyloc_shm::{
    now_ns, BeliefHeader, ControlKind, ControlRequest, ControlResponse, PoseEstimate,
    PoseEstimateV2, ReasonCode, Root,
};

use crate::WATCHDOG;

/// The `fuzzyloc` CLI binary, built first if needed (see [`crate::workspace_bin`]).
pub fn fuzzyloc_bin() -> PathBuf {
    crate::workspace_bin("fuzzyloc-cli", "fuzzyloc")
}

/// Runs `fuzzyloc --root ROOT ARGS…` to completion under a watchdog (killed after
/// [`WATCHDOG`]). `FUZZYLOC_ROOT` is removed from the environment so only `--root` counts.
pub fn run_cli(root: Option<&str>, args: &[&str]) -> Output {
    let mut cmd = Command::new(fuzzyloc_bin());
    cmd.env_remove("FUZZYLOC_ROOT");
    if let Some(r) = root {
        cmd.args(["--root", r]);
    }
    cmd.args(args);
    run_with_watchdog(cmd)
}

/// Runs a command to completion, killing it if it outlives [`WATCHDOG`].
pub fn run_with_watchdog(cmd: Command) -> Output {
    run_with_timeout(cmd, WATCHDOG)
}

/// Runs a command to completion, killing it (and failing the test) if it outlives `timeout`.
pub fn run_with_timeout(mut cmd: Command, timeout: Duration) -> Output {
    cmd.stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let mut child = cmd.spawn().expect("spawn");
    let mut out = child.stdout.take().expect("stdout");
    let mut err = child.stderr.take().expect("stderr");
    let t_out = std::thread::spawn(move || {
        let mut v = Vec::new();
        let _ = out.read_to_end(&mut v);
        v
    });
    let t_err = std::thread::spawn(move || {
        let mut v = Vec::new();
        let _ = err.read_to_end(&mut v);
        v
    });
    let start = Instant::now();
    let status = loop {
        if let Some(st) = child.try_wait().expect("try_wait") {
            break st;
        }
        if start.elapsed() > timeout {
            let _ = child.kill();
            let st = child.wait().expect("wait");
            panic!("watchdog: {cmd:?} did not finish within {timeout:?} ({st})");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    Output {
        status,
        stdout: t_out.join().unwrap(),
        stderr: t_err.join().unwrap(),
    }
}

/// What the stand-in daemon received (for assertions).
#[derive(Debug, Default, Clone)]
pub struct FakeLog {
    pub requests: Vec<ControlRequest>,
}

/// A stand-in for `fuzzylocd` on its own thread: publishes a pose per tick, answers control
/// requests (set-pose moves its pose, relocalize resets it, snapshot publishes a small belief),
/// refuses set-pose outside 0..12 × 0..9 m. Lets the CLI be tested without the real daemon.
pub struct FakeDaemon {
    stop: Arc<AtomicBool>,
    pub log: Arc<Mutex<FakeLog>>,
    handle: Option<JoinHandle<()>>,
}

/// Geometry of the fake belief: 25 × 18 cells of 0.5 m, cell (0,0) centred at (0.25, 0.25).
pub const FAKE_GRID: (u32, u32, f64, f64, f64) = (25, 18, 0.5, 0.25, 0.25);

impl FakeDaemon {
    pub fn start(root: &str) -> FakeDaemon {
        let stop = Arc::new(AtomicBool::new(false));
        let log = Arc::new(Mutex::new(FakeLog::default()));
        let (s, l) = (stop.clone(), log.clone());
        let root = root.to_string();
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let handle = std::thread::spawn(move || fake_daemon_main(&root, &s, &l, ready_tx));
        ready_rx
            .recv_timeout(WATCHDOG)
            .expect("fake daemon did not start");
        FakeDaemon {
            stop,
            log,
            handle: Some(handle),
        }
    }
}

impl Drop for FakeDaemon {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

/// map→odom of the fake daemon's poses (x_m, y_m, heading_rad).
pub const FAKE_MAP_TO_ODOM: (f64, f64, f64) = (1.5, -0.5, 0.25);

/// The odometry pose that goes with the map pose (x, y, θ): `FAKE_MAP_TO_ODOM⁻¹ ∘ pose`.
pub fn fake_odom_pose(x_m: f64, y_m: f64, heading_rad: f64) -> (f64, f64, f64) {
    let (tx, ty, th) = FAKE_MAP_TO_ODOM;
    let (s, c) = th.sin_cos();
    let (dx, dy) = (x_m - tx, y_m - ty);
    (c * dx + s * dy, -s * dx + c * dy, heading_rad - th)
}

fn fake_daemon_main(
    root: &str,
    stop: &AtomicBool,
    log: &Mutex<FakeLog>,
    ready: std::sync::mpsc::Sender<()>,
) {
    let node = services::create_node("fake-daemon").expect("node");
    let r = Root::new(root).expect("root");
    let pose_pub = services::pose_v2(&node, &r)
        .expect("pose")
        .publisher()
        .expect("pub");
    let (w, h, cell, ox, oy) = FAKE_GRID;
    let n_floats = (w * h * fuzzyloc_shm::BELIEF_LAYERS) as usize;
    let belief_pub = services::belief(&node, &r)
        .expect("belief")
        .belief_publisher(n_floats)
        .expect("pub");
    let control = services::control(&node, &r).expect("control");
    let server: iceoryx2::port::server::Server<Ipc, ControlRequest, (), ControlResponse, ()> =
        control.rpc.server_builder().create().expect("server");
    let requests = control
        .requests
        .listener_builder()
        .create()
        .expect("listener");
    let replies = control
        .replies
        .notifier_builder()
        .create()
        .expect("notifier");
    ready.send(()).expect("ready");
    let (mut x, mut y, mut th, mut box_half) = (2.0, 3.0, 0.5, 6.0);
    let mut seq = 0u64;
    let mut belief_seq = 0u64;
    while !stop.load(Ordering::Relaxed) {
        seq += 1;
        let p = PoseEstimate {
            seq,
            scan_seq: seq,
            scan_stamp_ns: now_ns(),
            publish_stamp_ns: now_ns(),
            x_m: x,
            y_m: y,
            heading_rad: th,
            heading_width_rad: 0.2,
            box_min_x_m: x - box_half,
            box_min_y_m: y - box_half,
            box_max_x_m: x + box_half,
            box_max_y_m: y + box_half,
            reliability: 0.8,
            focus: 0.5,
            localized: u32::from(box_half < 1.0),
            ..Default::default()
        };
        // v2: σ = half the box and 0.1 rad; the odometry frame is the map frame moved by
        // FAKE_MAP_TO_ODOM.
        let (s_xy, s_h) = (0.5 * box_half, 0.1);
        let odom = fake_odom_pose(x, y, th);
        let v2 = PoseEstimateV2 {
            estimate: p,
            covariance: [
                s_xy * s_xy,
                0.0,
                0.0,
                0.0,
                s_xy * s_xy,
                0.0,
                0.0,
                0.0,
                s_h * s_h,
            ],
            odom_x_m: odom.0,
            odom_y_m: odom.1,
            odom_heading_rad: odom.2,
            odom_valid: 1,
            _pad: 0,
        };
        pose_pub.send_copy(v2).expect("send pose");
        // Sleep in the request listener (20 ms), then answer whatever came.
        let _ = requests.timed_wait(|_| {}, Duration::from_millis(20));
        while let Ok(Some(active)) = server.receive() {
            let req = *active.payload();
            log.lock().unwrap().requests.push(req);
            let mut resp = match req.kind() {
                Some(ControlKind::SetPose) => {
                    if !(0.0..=12.0).contains(&req.x_m) || !(0.0..=9.0).contains(&req.y_m) {
                        ControlResponse::new(&req, ReasonCode::OutsideMap, "outside the map")
                    } else {
                        (x, y, th, box_half) = (req.x_m, req.y_m, req.heading_rad, req.sigma_xy_m);
                        ControlResponse::new(&req, ReasonCode::Ok, "pose set")
                    }
                }
                Some(ControlKind::Relocalize) => {
                    box_half = 6.0;
                    ControlResponse::new(&req, ReasonCode::Ok, "global localization")
                }
                Some(ControlKind::BeliefSnapshot) => {
                    belief_seq += 1;
                    let n = (w * h) as usize;
                    // Height: a bump around the pose; other layers: constants.
                    let sample = belief_pub
                        .publisher
                        .loan_slice_uninit(n_floats)
                        .expect("loan");
                    let mut sample = sample.write_from_fn(|i| {
                        if i >= n {
                            return 0.1;
                        }
                        let (c, r) = ((i % w as usize) as f64, (i / w as usize) as f64);
                        let (cx, cy) = (ox + c * cell, oy + r * cell);
                        (-((cx - x).powi(2) + (cy - y).powi(2)) / 2.0).exp() as f32
                    });
                    *sample.user_header_mut() = BeliefHeader {
                        stamp_ns: now_ns(),
                        seq: belief_seq,
                        pose_seq: seq,
                        scan_seq: seq,
                        width: w,
                        height: h,
                        n_layers: fuzzyloc_shm::BELIEF_LAYERS,
                        _pad: 0,
                        cell_size_m: cell,
                        origin_x_m: ox,
                        origin_y_m: oy,
                    };
                    sample.send().expect("send belief");
                    belief_pub.notify().expect("notify belief");
                    let mut r = ControlResponse::new(&req, ReasonCode::Ok, "");
                    r.belief_seq = belief_seq;
                    r
                }
                Some(ControlKind::GetStatus) => ControlResponse::new(&req, ReasonCode::Ok, ""),
                None => ControlResponse::new(&req, ReasonCode::UnknownKind, "unknown kind"),
            };
            resp.status.x_m = x;
            resp.status.y_m = y;
            resp.status.heading_rad = th;
            resp.status.state = fuzzyloc_shm::DAEMON_STATE_RUNNING;
            resp.status.scans_seen = seq;
            active.send_copy(resp).expect("respond");
            replies.notify().expect("notify reply");
        }
    }
}

/// Decodes a PNG file and returns its size (panics with the reason if it is not a PNG).
pub fn png_size(path: &Path) -> (u32, u32) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(
        &bytes[..8],
        b"\x89PNG\r\n\x1a\n",
        "{} is not a PNG",
        path.display()
    );
    let img = image::load_from_memory_with_format(&bytes, image::ImageFormat::Png)
        .unwrap_or_else(|e| panic!("{}: invalid PNG: {e}", path.display()));
    (img.width(), img.height())
}

/// Size of a belief picture without `--map`: the grid's extent at `px_per_m` plus the margin,
/// framed by the axes, title, colour scale and legend (the formula documented in
/// `fuzzyloc belief --help`).
pub fn expected_belief_png_size(h: &BeliefHeader, px_per_m: f64, margin_px: u32) -> (u32, u32) {
    // Same rounding as the canvas: up, ignoring floating-point dust (15.3 m · 40 = 612.0000001).
    let side = |cells: u32| {
        (cells as f64 * h.cell_size_m * px_per_m - 1e-6)
            .ceil()
            .max(1.0) as u32
            + 2 * margin_px
    };
    fuzzyloc_figures::plot::framed_size(side(h.width), side(h.height))
}

/// `fuzzyloc pose --follow` processes on one root (many clients at once). Each one's
/// first line on stdout and every line on stderr come back on a channel; the rest of stdout is
/// read and dropped (a closed pipe would end a follower). Killed when dropped.
pub struct Followers {
    children: Vec<std::process::Child>,
    rx: std::sync::mpsc::Receiver<(usize, String)>,
    printed: Vec<bool>,
    /// Lines the followers wrote on stderr, as "index: line".
    pub errors: Vec<String>,
}

impl Followers {
    /// Starts `n` followers: `fuzzyloc --root ROOT --timeout TIMEOUT_S pose --follow`.
    pub fn spawn(root: &str, n: usize, timeout_s: u32) -> Followers {
        use std::io::{BufRead, BufReader};
        let (tx, rx) = std::sync::mpsc::channel::<(usize, String)>();
        let mut children = Vec::with_capacity(n);
        for i in 0..n {
            let mut cmd = Command::new(fuzzyloc_bin());
            cmd.env_remove("FUZZYLOC_ROOT")
                .args(["--root", root, "--timeout", &timeout_s.to_string()])
                .args(["pose", "--follow"])
                .stdin(Stdio::null())
                .stdout(Stdio::piped())
                .stderr(Stdio::piped());
            crate::die_with_parent(&mut cmd);
            let mut child = cmd.spawn().expect("spawn follower");
            let out = child.stdout.take().expect("stdout");
            let err = child.stderr.take().expect("stderr");
            let tx_out = tx.clone();
            std::thread::spawn(move || {
                let mut lines = BufReader::new(out).lines().map_while(Result::ok);
                if let Some(line) = lines.next() {
                    let _ = tx_out.send((i, line));
                }
                for _ in lines {}
            });
            let tx_err = tx.clone();
            std::thread::spawn(move || {
                for l in BufReader::new(err).lines().map_while(Result::ok) {
                    let _ = tx_err.send((i, format!("stderr: {l}")));
                }
            });
            children.push(child);
        }
        Followers {
            children,
            rx,
            printed: vec![false; n],
            errors: Vec::new(),
        }
    }

    pub fn len(&self) -> usize {
        self.children.len()
    }

    pub fn is_empty(&self) -> bool {
        self.children.is_empty()
    }

    /// Waits until every follower printed a pose line (`seq …`), up to `until`. `problem` is
    /// asked between waits (e.g. whether the daemon died) and ends the wait with a panic when
    /// it says something. Panics on the watchdog with how many printed and what they said.
    pub fn wait_all_printed(
        &mut self,
        until: Instant,
        mut problem: impl FnMut() -> Option<String>,
    ) {
        while self.printed.iter().any(|p| !p) {
            let n = self.printed.iter().filter(|p| **p).count();
            assert!(
                Instant::now() < until,
                "watchdog: {n} of {} followers printed a pose; errors {:?}",
                self.len(),
                self.errors
            );
            if let Some(p) = problem() {
                panic!("{p} ({n} of {} followers printed a pose)", self.len());
            }
            if let Ok((i, line)) = self.rx.recv_timeout(Duration::from_millis(200)) {
                if let Some(e) = line.strip_prefix("stderr: ") {
                    self.errors.push(format!("{i}: {e}"));
                } else {
                    assert!(line.starts_with("seq "), "follower {i}: {line}");
                    self.printed[i] = true;
                }
            }
        }
    }

    /// Asserts that no follower has exited.
    pub fn assert_running(&mut self) {
        for (i, c) in self.children.iter_mut().enumerate() {
            let st = c.try_wait().expect("try_wait");
            assert!(st.is_none(), "follower {i} exited: {st:?}");
        }
    }

    /// SIGINT to every follower (Ctrl-C ends `--follow`), then their exit statuses, each waited
    /// for up to `until` (`None`: still running then, and killed).
    pub fn interrupt_all(&mut self, until: Instant) -> Vec<Option<std::process::ExitStatus>> {
        for c in &self.children {
            // SAFETY: kill(2) on our own child, not reaped yet.
            unsafe { libc::kill(c.id() as libc::pid_t, libc::SIGINT) };
        }
        self.children
            .iter_mut()
            .map(|c| loop {
                if let Some(st) = c.try_wait().expect("try_wait") {
                    break Some(st);
                }
                if Instant::now() >= until {
                    let _ = c.kill();
                    let _ = c.wait();
                    break None;
                }
                std::thread::sleep(Duration::from_millis(20));
            })
            .collect()
    }
}

impl Drop for Followers {
    fn drop(&mut self) {
        for c in &mut self.children {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}
