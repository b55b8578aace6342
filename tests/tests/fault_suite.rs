//! The fault suite, run by CI: the whole system as an operator runs it — the emulated
//! robot (`fuzzyloc-emu`: SICK LMS and wheel encoders on pseudo-terminals, standing still in the
//! office at a known pose) → `fuzzyloc-hw run` → `fuzzylocd` → the `fuzzyloc` CLI and the client
//! library — driven through faults, one scripted step after the other:
//!
//! 1. start: poses, localized at the truth; the status counts scans and odometry;
//! 2. `kill -9` of each process in turn, with what `fuzzyloc status` says while it is down
//!    (exit codes, "no input (hw silent)", no daemon) and the recovery after its restart: hw,
//!    the emulator, the daemon (restarted from its state file, then from a corrupt one);
//! 3. a flood of the control service (fire-and-forget requests of every kind, and clients
//!    asking all the while), refusals with their reasons, a wrong `set-pose`;
//! 4. many clients: 64 pose followers at once (16 `fuzzyloc pose --follow` processes and 48
//!    subscribers of the test process, 8 of which never read), with status and relocalize;
//! 5. one malformed file of each kind: daemon config, map, hw config, scenario, CARMEN log
//!    (the state file is step 2's);
//! 6. a clean stop (SIGTERM, exit 0).
//!
//! Throughout, an auditor thread reads every pose the daemon publishes: none may be reported
//! localized 1 m or more from the truth, and none republished without a scan ("no scan") may be
//! reported localized. No process may panic (rc 101, "panicked at") or die of a signal it was
//! not sent. Every step has an explicit deadline: its waits end there with a message, and a
//! watchdog thread aborts the test (its processes die with it, `PR_SET_PDEATHSIG`) if a step
//! hangs past it anyway. Wall-clock time is only ever a watchdog, never an assertion.
//!
//! Everything runs in a private iceoryx2 world (`FUZZYLOC_IPC_PREFIX`, `FUZZYLOC_IPC_DIR`), so
//! the `kill -9`s and the flood reach no other test. The test makes all its data itself.

use std::collections::BTreeMap;
use std::io::Write as _;
use std::path::PathBuf;
use std::process::{Command, Output};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use fuzzyloc_client::{ClientBuilder, RequestError, SetPose};
use fuzzyloc_core::geometry::{angle_diff, Pose2};
use fuzzyloc_e2e::client_support::{fuzzyloc_bin, run_with_timeout, Followers};
use fuzzyloc_e2e::{
    daemon_config, die_with_parent, fuzzylocd, remove_shm, synth, unique_root, workspace_bin,
    IpcWorld, Observer, Proc, Scratch,
};
use fuzzyloc_shm::services::{self, Root};
use fuzzyloc_shm::{ControlKind, ControlRequest, PoseEstimate, ReasonCode, POSE_FLAG_NO_SCAN};

/// Where the emulated robot stands (it does not move: a restarted emulator puts it back at its
/// start, which must not look like a kidnap).
const TRUTH: Pose2 = Pose2 {
    x_m: 7.95,
    y_m: 4.05,
    heading_rad: 0.0,
};
/// A localized pose this far from the truth is a confident wrong pose.
const WRONG_M: f64 = 1.0;
/// How long a step may hang past its deadline before the watchdog aborts the test.
const GRACE: Duration = Duration::from_secs(15);
/// Localized poses that count as "localized again".
const AGAIN: u64 = 5;

// ---------------------------------------------------------------------------------------------
// The watchdog.

/// Runs the steps, each with its deadline, and aborts the test process when one hangs
/// [`GRACE`] past it (an iceoryx2 call that never returns, say): the children get SIGKILL with
/// it. Steps end their own waits at the deadline with a message; this is the backstop.
struct Watchdog {
    current: Arc<Mutex<Option<(String, Instant)>>>,
    done: Arc<AtomicBool>,
    times: Vec<(String, Duration)>,
}

/// Clears the watchdog's step when the step ends, also by a panic.
struct StepGuard<'a>(&'a Mutex<Option<(String, Instant)>>);

impl Drop for StepGuard<'_> {
    fn drop(&mut self) {
        *self.0.lock().unwrap_or_else(|e| e.into_inner()) = None;
    }
}

impl Watchdog {
    /// `world_prefix`: the shared memory to remove before aborting.
    fn start(world_prefix: &str) -> Watchdog {
        let current = Arc::new(Mutex::new(None::<(String, Instant)>));
        let done = Arc::new(AtomicBool::new(false));
        let (c, d, prefix) = (current.clone(), done.clone(), world_prefix.to_string());
        std::thread::spawn(move || {
            while !d.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(100));
                let late = c
                    .lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .as_ref()
                    .filter(|(_, until)| Instant::now() > *until + GRACE)
                    .map(|(name, _)| name.clone());
                if let Some(name) = late {
                    // Straight to fd 2: the test harness's capture would die with the process.
                    let _ = writeln!(
                        std::io::stderr(),
                        "fault suite: step `{name}` hangs {GRACE:?} past its deadline: aborting"
                    );
                    remove_shm(&prefix);
                    std::process::abort();
                }
            }
        });
        Watchdog {
            current,
            done,
            times: Vec::new(),
        }
    }

    /// Runs step `name`, which must end within `limit`; `f` gets its deadline.
    fn step<T>(&mut self, name: &str, limit: Duration, f: impl FnOnce(Instant) -> T) -> T {
        let t0 = Instant::now();
        let until = t0 + limit;
        *self.current.lock().unwrap() = Some((name.to_string(), until));
        let guard = StepGuard(&self.current);
        let out = f(until);
        drop(guard);
        // Every wait inside the step ends at `until` with its own message; the time is only
        // reported (the watchdog thread ends a step that hangs).
        let took = t0.elapsed();
        eprintln!(
            "fault suite: step `{name}` done in {:.1} s",
            took.as_secs_f64()
        );
        self.times.push((name.to_string(), took));
        out
    }
}

impl Drop for Watchdog {
    fn drop(&mut self) {
        self.done.store(true, Ordering::Relaxed);
    }
}

/// Time left until `until` (at least 1 ms, so that a wait on it still returns).
fn left(until: Instant) -> Duration {
    until
        .saturating_duration_since(Instant::now())
        .max(Duration::from_millis(1))
}

// ---------------------------------------------------------------------------------------------
// The pose auditor.

/// What the auditor saw of the daemon's poses.
#[derive(Debug, Clone, Default)]
struct Seen {
    poses: u64,
    /// Poses computed from a scan (not the "no scan" republications of a stale pose) ...
    fresh: u64,
    /// ... of which localized (each checked against the truth), and not localized.
    localized: u64,
    unlocalized: u64,
    /// "No scan" poses, and those of them at reliability 0.
    stale: u64,
    stale_zero: u64,
    /// Over the localized poses.
    max_err_m: f64,
    max_heading_err_deg: f64,
    /// Per daemon instance (its pose numbers start again at 1): the localized flags of its
    /// first 16 poses from a scan, and how many of its poses were localized.
    instances: Vec<(Vec<bool>, u64)>,
    last_seq: u64,
    /// Confident wrong poses, and localized "no scan" poses (at most 20 kept).
    violations: Vec<String>,
    n_violations: u64,
    /// The last error of the subscription, if any.
    receive_error: Option<String>,
}

impl Seen {
    fn violation(&mut self, what: String) {
        self.n_violations += 1;
        if self.violations.len() < 20 {
            self.violations.push(what);
        }
    }

    fn record(&mut self, p: &PoseEstimate) {
        self.poses += 1;
        if self.instances.is_empty() || p.seq < self.last_seq {
            self.instances.push((Vec::new(), 0));
        }
        self.last_seq = p.seq;
        if p.flags & POSE_FLAG_NO_SCAN != 0 {
            self.stale += 1;
            self.stale_zero += u64::from(p.reliability == 0.0);
            if p.is_localized() {
                self.violation(format!("pose {} without a scan reported localized", p.seq));
            }
            return;
        }
        self.fresh += 1;
        let inst = self.instances.last_mut().expect("an instance");
        if inst.0.len() < 16 {
            inst.0.push(p.is_localized());
        }
        if !p.is_localized() {
            self.unlocalized += 1;
            return;
        }
        inst.1 += 1;
        self.localized += 1;
        let err_m = (p.x_m - TRUTH.x_m).hypot(p.y_m - TRUTH.y_m);
        let err_deg = angle_diff(p.heading_rad, TRUTH.heading_rad)
            .abs()
            .to_degrees();
        self.max_err_m = self.max_err_m.max(err_m);
        self.max_heading_err_deg = self.max_heading_err_deg.max(err_deg);
        if err_m >= WRONG_M {
            self.violation(format!(
                "pose {} (scan {}) localized at ({:.2}, {:.2}), {err_m:.2} m from the truth, \
                 reliability {:.2}",
                p.seq, p.scan_seq, p.x_m, p.y_m, p.reliability
            ));
        }
    }

    /// Localized poses of the newest daemon instance.
    fn instance_localized(&self) -> u64 {
        self.instances.last().map_or(0, |i| i.1)
    }
}

/// Subscribes to the daemon's poses on its own thread (iceoryx2 ports stay on the thread that
/// made them) for the whole suite, across daemon restarts, and checks each one.
struct Auditor {
    seen: Arc<Mutex<Seen>>,
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<()>>,
}

impl Auditor {
    fn start(root: &str) -> Auditor {
        let seen = Arc::new(Mutex::new(Seen::default()));
        let stop = Arc::new(AtomicBool::new(false));
        let (s, st, root) = (seen.clone(), stop.clone(), root.to_string());
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let handle = std::thread::spawn(move || {
            let node = services::create_node("e2e-fault-audit").expect("auditor node");
            let r = Root::new(&root).expect("root");
            let poses = services::pose(&node, &r)
                .expect("pose service")
                .subscriber(Some(16))
                .expect("pose subscriber");
            ready_tx.send(()).expect("ready");
            while !st.load(Ordering::Relaxed) {
                loop {
                    match poses.subscriber.receive() {
                        Ok(Some(p)) => s.lock().unwrap().record(&p),
                        Ok(None) => break,
                        Err(e) => {
                            s.lock().unwrap().receive_error = Some(format!("{e:?}"));
                            break;
                        }
                    }
                }
                let _ = poses
                    .listener
                    .timed_wait(|_| {}, Duration::from_millis(100));
            }
        });
        ready_rx
            .recv_timeout(Duration::from_secs(30))
            .expect("the auditor subscribed");
        Auditor {
            seen,
            stop,
            handle: Some(handle),
        }
    }

    fn seen(&self) -> Seen {
        self.seen.lock().unwrap().clone()
    }

    /// Asserts that no pose so far was confidently wrong.
    fn assert_clean(&self, step: &str) {
        let s = self.seen();
        assert_eq!(
            s.n_violations, 0,
            "{step}: {} confident wrong pose(s): {:?}",
            s.n_violations, s.violations
        );
    }

    /// Waits until `cond` holds for what was seen, up to `until`; `problem` (a dead process,
    /// say) ends the wait early. Panics with `what` and the counts when it does not hold.
    fn wait(
        &self,
        what: &str,
        until: Instant,
        problem: &mut dyn FnMut() -> Option<String>,
        mut cond: impl FnMut(&Seen) -> bool,
    ) -> Seen {
        loop {
            let s = self.seen();
            if cond(&s) {
                return s;
            }
            if let Some(p) = problem() {
                panic!("while waiting for {what}: {p}");
            }
            assert!(
                Instant::now() < until,
                "watchdog: gave up waiting for {what}; poses seen: {s:?}"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    fn finish(mut self) -> Seen {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            h.join().expect("the auditor thread");
        }
        self.seen()
    }
}

impl Drop for Auditor {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

// ---------------------------------------------------------------------------------------------
// Running the binaries.

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// What every run must show: it ended by itself (not by a signal: an abort is SIGABRT, rc 134
/// in a shell), not with Rust's panic code 101, and said nothing of a panic.
fn assert_no_panic(o: &Output, what: &str) {
    let e = text(&o.stderr);
    assert!(o.status.code().is_some(), "{what}: {}: {e}", o.status);
    assert_ne!(o.status.code(), Some(101), "{what} panicked: {e}");
    assert!(!e.contains("panicked at"), "{what}: {e}");
}

/// Asserts exit code `code` and that stderr says every one of `needles`.
fn assert_exit(o: &Output, code: i32, needles: &[&str], what: &str) {
    assert_no_panic(o, what);
    let e = text(&o.stderr);
    assert_eq!(o.status.code(), Some(code), "{what}: {e}");
    for n in needles {
        assert!(e.contains(n), "{what}: {n:?} missing from: {e}");
    }
}

/// `fuzzyloc --root ROOT ARGS…`, killed (failing the test) at `until`.
fn cli(root: &str, args: &[&str], until: Instant) -> Output {
    let mut cmd = Command::new(fuzzyloc_bin());
    cmd.env_remove("FUZZYLOC_ROOT")
        .args(["--root", root])
        .args(args);
    run_with_timeout(cmd, left(until))
}

/// `fuzzyloc status --json`, which must answer.
fn status_json(root: &str, until: Instant) -> serde_json::Value {
    let o = cli(root, &["--timeout", "10", "status", "--json"], until);
    assert_exit(&o, 0, &[], "fuzzyloc status --json");
    serde_json::from_slice(&o.stdout).expect("status --json prints JSON")
}

fn count(v: &serde_json::Value, key: &str) -> u64 {
    v[key].as_u64().unwrap_or_else(|| panic!("no {key} in {v}"))
}

/// Polls `fuzzyloc status --json` until `cond` holds for an answer (it sees every answer),
/// up to `until`.
fn status_until(
    root: &str,
    what: &str,
    until: Instant,
    mut cond: impl FnMut(&serde_json::Value) -> bool,
) -> serde_json::Value {
    loop {
        let v = status_json(root, until);
        if cond(&v) {
            return v;
        }
        assert!(
            Instant::now() < until,
            "watchdog: gave up waiting for {what}; last status {v}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

// ---------------------------------------------------------------------------------------------
// The pipeline.

/// The emulated robot, hw and the daemon on one root, each restartable.
struct Pipeline {
    _dir: Scratch,
    root: String,
    lms: PathBuf,
    scenario: PathBuf,
    hw_config: PathBuf,
    daemon_config: PathBuf,
    state: PathBuf,
    emu: Option<Proc>,
    hw: Option<Proc>,
    daemon: Option<Proc>,
}

impl Pipeline {
    fn new(root: &str) -> Pipeline {
        let dir = Scratch::new();
        let lms = dir.path().join("lms0");
        let enc = dir.path().join("enc0");
        let state = dir.path().join("pose.toml");
        let scenario = dir.write(
            "scenario.toml",
            &format!(
                "name = \"fault-suite\"\nseed = 11\nduration_s = 0.0\n\
                 [world]\nmap = \"office\"\n\
                 [robot]\nstart = [{x}, {y}, 0.0]\nwaypoints = []\n\
                 [laser]\nmount = [{lx}, 0.0, 0.0]\nangle_deg = 180\nresolution_cdeg = 100\n\
                 [lms]\npath = {lms:?}\npower_up_delay_s = 0.5\nbaud = 9600\n\
                 [encoder_bridge]\nkind = \"arduino\"\npath = {enc:?}\n\
                 [truth]\npublish = true\nroot = {root:?}\n",
                x = TRUTH.x_m,
                y = TRUTH.y_m,
                lx = synth::LASER_X_M,
                lms = lms.display().to_string(),
                enc = enc.display().to_string(),
            ),
        );
        let hw_config = dir.write("fuzzyloc-hw.toml", &hw_config(root, &lms, &enc));
        // A status that says "no input" is then ≥ 1 s after the last scan: reliability 0.
        let extra = format!(
            "scan_timeout_ms = 1000\nstate_file = {:?}\nsave_pose_period_s = 0.5\n\
             start_from_state = true",
            state.display().to_string()
        );
        let daemon_config = dir.write("fuzzylocd.toml", &daemon_config(root, &extra));
        Pipeline {
            _dir: dir,
            root: root.to_string(),
            lms,
            scenario,
            hw_config,
            daemon_config,
            state,
            emu: None,
            hw: None,
            daemon: None,
        }
    }

    fn start_emu(&mut self, until: Instant) {
        let mut cmd = Command::new(workspace_bin("fuzzyloc-emu", "fuzzyloc-emu"));
        cmd.arg("--scenario")
            .arg(&self.scenario)
            .env("RUST_LOG", "info");
        die_with_parent(&mut cmd);
        let mut emu = Proc::spawn("fuzzyloc-emu", cmd);
        // Ready once both ptys are linked (a killed emulator leaves its old links behind).
        while !emu.stderr_text().contains("emulator running") {
            if let Some(st) = emu.try_status() {
                panic!("fuzzyloc-emu exited ({st}): {}", emu.stderr_text());
            }
            assert!(
                Instant::now() < until,
                "watchdog: the emulator is not ready"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
        self.emu = Some(emu);
    }

    fn start_hw(&mut self) {
        let mut cmd = Command::new(workspace_bin("fuzzyloc-hw", "fuzzyloc-hw"));
        cmd.arg("run")
            .arg("--config")
            .arg(&self.hw_config)
            .env("RUST_LOG", "info");
        die_with_parent(&mut cmd);
        self.hw = Some(Proc::spawn("fuzzyloc-hw", cmd));
    }

    fn start_daemon(&mut self) {
        let mut cmd = Command::new(fuzzylocd());
        cmd.arg("--config")
            .arg(&self.daemon_config)
            .env("FUZZYLOC_LOG", "info");
        die_with_parent(&mut cmd);
        self.daemon = Some(Proc::spawn("fuzzylocd", cmd));
    }

    /// A process that should run and has exited, or a panic in a log.
    fn problem(&mut self) -> Option<String> {
        for p in [&mut self.emu, &mut self.hw, &mut self.daemon]
            .into_iter()
            .flatten()
        {
            if let Some(st) = p.try_status() {
                return Some(format!("{} exited ({st}): {}", p.name, p.stderr_text()));
            }
            if p.stderr_text().contains("panicked at") {
                return Some(format!("{} panicked: {}", p.name, p.stderr_text()));
            }
        }
        None
    }

    fn assert_running(&mut self, step: &str) {
        if let Some(p) = self.problem() {
            panic!("{step}: {p}");
        }
    }

    /// `kill -9` of one of the processes; it must have been running.
    fn kill9(slot: &mut Option<Proc>) -> Proc {
        let mut p = slot.take().expect("running");
        assert!(p.try_status().is_none(), "{} had exited", p.name);
        let st = p.kill9();
        assert_eq!(
            std::os::unix::process::ExitStatusExt::signal(&st),
            Some(libc::SIGKILL)
        );
        p
    }

    fn daemon_stderr(&self) -> String {
        self.daemon
            .as_ref()
            .map(Proc::stderr_text)
            .unwrap_or_default()
    }
}

/// The hw process's configuration for the emulated robot; also the base of the malformed ones.
fn hw_config(root: &str, lms: &std::path::Path, enc: &std::path::Path) -> String {
    format!(
        "root = {root:?}\n\
         [laser]\nport = {lms:?}\nbaud = 38400\nangle_deg = 180\nresolution_deg = 1.0\n\
         units = \"mm\"\n[laser.mount]\nx_m = {lx}\ny_m = 0.0\nheading_deg = 0.0\n\
         [odometry]\nkind = \"arduino\"\nport = {enc:?}\nticks_per_m = 4000.0\n\
         track_width_m = 0.55\n",
        lms = lms.display().to_string(),
        enc = enc.display().to_string(),
        lx = synth::LASER_X_M,
    )
}

// ---------------------------------------------------------------------------------------------
// The steps.

/// Step 1: emulator, hw, daemon; localized at the truth; counters that move.
fn start_pipeline(p: &mut Pipeline, audit: &Auditor, until: Instant) {
    p.start_emu(until);
    // The emulator's truth is the still pose the auditor measures against.
    let node = services::create_node("e2e-fault-truth").expect("node");
    let truth = services::truth(&node, &Root::new(&p.root).unwrap())
        .expect("truth service")
        .subscriber(Some(16))
        .expect("truth subscriber");
    p.start_hw();
    p.start_daemon();
    let s = audit.wait("a localized pose", until, &mut || p.problem(), |s| {
        s.localized >= AGAIN
    });
    assert_eq!(s.instances.len(), 1);
    let t = loop {
        if let Ok(Some(t)) = truth.subscriber.receive() {
            break *t;
        }
        assert!(Instant::now() < until, "watchdog: no truth sample");
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(
        (t.x_m - TRUTH.x_m).abs() < 1e-9 && (t.y_m - TRUTH.y_m).abs() < 1e-9,
        "{t:?}"
    );
    let root = p.root.clone();
    let a = status_until(&root, "a status running and localized", until, |v| {
        v["state"] == "running" && v["localized"] == true
    });
    assert!(
        count(&a, "scans_processed") > 0 && count(&a, "odometry_seen") > 0,
        "{a}"
    );
    assert_eq!(count(&a, "scans_rejected"), 0, "{a}");
    // Scans and odometry keep being counted.
    status_until(
        &root,
        "the scan and odometry counters to move",
        until,
        |b| {
            count(b, "scans_seen") > count(&a, "scans_seen")
                && count(b, "odometry_seen") > count(&a, "odometry_seen")
        },
    );
    p.assert_running("start");
}

/// Waits, after a restart, for `AGAIN` more localized poses and for the status to count scans
/// beyond `scans_before`.
fn wait_recovered(
    p: &mut Pipeline,
    audit: &Auditor,
    until: Instant,
    what: &str,
    scans_before: u64,
) {
    let l0 = audit.seen().localized;
    audit.wait(
        &format!("localized poses again after {what}"),
        until,
        &mut || p.problem(),
        |s| s.localized >= l0 + AGAIN,
    );
    let root = p.root.clone();
    status_until(
        &root,
        &format!("the status localized and counting scans after {what}"),
        until,
        |v| {
            v["state"] == "running"
                && v["localized"] == true
                && count(v, "scans_seen") > scans_before
        },
    );
}

/// While no scan reaches the daemon: `fuzzyloc status` answers (exit 0) with "no input (hw
/// silent)", reliability 0 and not localized, the scan count stands still, and a "no scan" pose
/// at reliability 0 goes out. Returns the scan count.
fn assert_no_input(p: &mut Pipeline, audit: &Auditor, until: Instant, what: &str) -> u64 {
    let stale0 = audit.seen().stale_zero;
    let mut silent = Vec::new();
    let root = p.root.clone();
    // With scan_timeout_ms = 1000, "no input" means ≥ 1 s after the last scan: every such
    // status must have decayed to 0 and say not localized.
    status_until(&root, &format!("\"no input\" after {what}"), until, |v| {
        if v["state"] == "no input (hw silent)" {
            assert_eq!(v["reliability"].as_f64(), Some(0.0), "{what}: {v}");
            assert_eq!(v["localized"], false, "{what}: {v}");
            silent.push(count(v, "scans_seen"));
        }
        silent.len() >= 2
    });
    assert_eq!(
        silent[0], silent[1],
        "{what}: scans counted while none came"
    );
    let o = cli(&root, &["--timeout", "10", "status"], until);
    assert_exit(&o, 0, &[], "fuzzyloc status");
    let out = text(&o.stdout);
    assert!(
        out.contains("state       no input (hw silent)")
            && out.contains("reliability 0.000  not localized"),
        "{what}: {out}"
    );
    audit.wait(
        &format!("a \"no scan\" pose at reliability 0 after {what}"),
        until,
        &mut || None,
        |s| s.stale_zero > stale0,
    );
    // That was the last pose (iceoryx2 hands its history to a new subscriber at the next
    // publication only): a client asking for a pose is told why there is none (exit 1).
    let o = cli(&root, &["--timeout", "1", "pose"], until);
    assert_exit(
        &o,
        1,
        &["published no pose within 1.0 s (is the hw process publishing scans?)"],
        "fuzzyloc pose",
    );
    silent[1]
}

/// Step 2a: `kill -9` of hw, then a new hw.
fn kill_hw(p: &mut Pipeline, audit: &Auditor, until: Instant) {
    let dead = Pipeline::kill9(&mut p.hw);
    assert!(!dead.stderr_text().contains("panicked at"));
    let scans = assert_no_input(p, audit, until, "kill -9 of hw");
    let d = p.daemon_stderr();
    assert!(
        d.contains("a scan publisher died") || d.contains("no scan for 1000 ms"),
        "{d}"
    );
    p.start_hw();
    wait_recovered(p, audit, until, "hw restarted", scans);
}

/// Step 2b: `kill -9` of the emulator (hw keeps running and reconnects), then a new one.
fn kill_emulator(p: &mut Pipeline, audit: &Auditor, until: Instant) {
    let lms = p.lms.display().to_string();
    Pipeline::kill9(&mut p.emu);
    let scans = assert_no_input(p, audit, until, "kill -9 of the emulator");
    let hw = p.hw.as_mut().expect("hw");
    assert!(hw.try_status().is_none(), "hw exited: {}", hw.stderr_text());
    let e = hw.stderr_text();
    assert!(
        e.contains(&format!("{lms}: device disconnected")) && e.contains("will reconnect"),
        "hw: {e}"
    );
    let streaming = e.matches("Streaming").count();
    p.start_emu(until);
    wait_recovered(p, audit, until, "the emulator restarted", scans);
    let e = p.hw.as_ref().expect("hw").stderr_text();
    assert!(e.matches("Streaming").count() > streaming, "hw: {e}");
}

/// Step 2c: `kill -9` of the daemon; while it is down the clients say so (exit 1); a new one
/// starts from the state file, which is a prior (not localized until scans confirm it).
fn kill_daemon(p: &mut Pipeline, audit: &Auditor, until: Instant) {
    while !p.state.exists() {
        assert!(Instant::now() < until, "watchdog: no state file");
        std::thread::sleep(Duration::from_millis(50));
    }
    let dead = Pipeline::kill9(&mut p.daemon);
    assert!(!dead.stderr_text().contains("panicked at"));
    let no_daemon = format!("no fuzzylocd daemon is serving root '{}'", p.root);
    for args in [&["status"][..], &["relocalize"]] {
        let o = cli(&p.root, args, until);
        assert_exit(&o, 1, &[&no_daemon], "a client without a daemon");
    }
    let instances = audit.seen().instances.len();
    p.start_daemon();
    audit.wait(
        "the restarted daemon localized",
        until,
        &mut || p.problem(),
        |s| s.instances.len() > instances && s.instance_localized() >= AGAIN,
    );
    let s = audit.seen();
    let first = &s.instances.last().unwrap().0;
    assert!(
        !first[0],
        "the saved pose was reported localized before a scan confirmed it: {first:?}"
    );
    let e = p.daemon_stderr();
    assert!(e.contains("starting from the saved pose"), "{e}");
    // The restarted daemon holds the root: a second one (a unit started twice) is refused.
    let mut cmd = Command::new(fuzzylocd());
    cmd.arg("--config").arg(&p.daemon_config);
    let o = run_with_timeout(cmd, left(until));
    let pid = format!("pid {}", p.daemon.as_ref().expect("daemon").pid());
    assert_exit(&o, 1, &["already serves root", &pid], "a second daemon");
    p.assert_running("daemon restarted");
}

/// Step 2d: the same with a corrupt state file: ignored with a warning naming it.
fn restart_daemon_on_corrupt_state(p: &mut Pipeline, audit: &Auditor, until: Instant) {
    Pipeline::kill9(&mut p.daemon);
    std::fs::write(&p.state, b"x_m = \"\xff\x00 [[[\n").expect("corrupt the state file");
    let instances = audit.seen().instances.len();
    p.start_daemon();
    audit.wait(
        "the daemon localized from ignorance",
        until,
        &mut || p.problem(),
        |s| s.instances.len() > instances && s.instance_localized() >= AGAIN,
    );
    let e = p.daemon_stderr();
    assert!(
        e.contains(&format!("no usable saved pose ({}", p.state.display()))
            && e.contains("starting from ignorance"),
        "{e}"
    );
}

/// One request of the flood: every kind, and the invalid ones.
fn flood_request(k: u64) -> ControlRequest {
    match k % 8 {
        0..=2 => ControlRequest::new(ControlKind::GetStatus, 0),
        3 => ControlRequest {
            kind: 42,
            ..Default::default()
        },
        4 => ControlRequest::set_pose(0, 2.0, 4.85, 0.0, -1.0, 0.2),
        5 => ControlRequest::set_pose(0, 100.0, 4.0, 0.0, 0.3, 0.2),
        6 => ControlRequest::set_pose(0, f64::NAN, 4.0, 1e20, 1e300, 0.2),
        _ => ControlRequest::new(ControlKind::BeliefSnapshot, 0),
    }
}

/// A well-behaved client during the flood: `n` requests, each waited for (status, and a
/// set-pose outside the map that must be refused with its reason). Returns the answers.
fn polite_client(root: &str, i: usize, n: usize, until: Instant) -> Result<usize, String> {
    let mut c = ClientBuilder::new(root)
        .node_name(format!("e2e-fault-polite-{i}"))
        .request_timeout(Duration::from_secs(10))
        .create()
        .map_err(|e| format!("client {i}: {e}"))?;
    for j in 0..n {
        if Instant::now() > until {
            return Err(format!("client {i}: watchdog after {j} answers"));
        }
        if j % 2 == 0 {
            c.status()
                .map_err(|e| format!("client {i}, status {j}: {e}"))?;
            continue;
        }
        match c.set_pose(&SetPose::new(100.0, 4.0, 0.0)) {
            Err(RequestError::Refused {
                code: Some(ReasonCode::OutsideMap),
                reason,
                ..
            }) if reason.contains("outside the map") => {}
            Err(e) => return Err(format!("client {i}, set-pose {j}: {e}")),
            Ok(_) => return Err(format!("client {i}, set-pose {j}: accepted")),
        }
    }
    Ok(n)
}

/// Step 3: the flood. Fire-and-forget requests as fast as this thread sends them, until the
/// daemon has published `AGAIN` poses from scans meanwhile (and at least 2000 were offered),
/// while four clients ask and wait; then the refusals and a wrong set-pose.
fn flood_control(p: &mut Pipeline, audit: &Auditor, until: Instant) {
    let root = p.root.clone();
    let r0 = count(&status_json(&root, until), "requests");
    let polite: Vec<_> = (0..4)
        .map(|i| {
            let root = root.clone();
            std::thread::spawn(move || polite_client(&root, i, 40, until))
        })
        .collect();
    let mut obs = Observer::new(&root);
    let fresh0 = audit.seen().fresh;
    let (mut k, mut sent) = (0u64, 0u64);
    let mut refused: BTreeMap<String, u64> = BTreeMap::new();
    loop {
        if k % 64 == 0 {
            let fresh = audit.seen().fresh - fresh0;
            if fresh >= AGAIN && k >= 2000 {
                break;
            }
            assert!(
                Instant::now() < until,
                "watchdog: {fresh} poses from scans during a flood of {sent} requests"
            );
            if let Some(e) = p.problem() {
                panic!("during the flood: {e}");
            }
        }
        match obs.send_only(flood_request(k)) {
            Ok(()) => sent += 1,
            Err(e) => *refused.entry(e).or_default() += 1,
        }
        k += 1;
    }
    let mut answered = 0;
    for h in polite {
        answered += h
            .join()
            .expect("client thread")
            .unwrap_or_else(|e| panic!("{e}"));
    }
    p.assert_running("flood");
    let st = status_json(&root, until);
    let handled = count(&st, "requests") - r0;
    eprintln!(
        "fault suite: flood: {sent} fire-and-forget requests sent (refused by iceoryx2: \
         {refused:?}), {answered} asked and answered, {handled} handled by the daemon"
    );
    // Each of the ≥ AGAIN scans of the flood woke the daemon, which then drained the flood's
    // requests too: some of them were handled besides the polite clients' (and the 2 status).
    assert!(
        handled >= answered as u64 + 2 + AGAIN,
        "{handled} handled: {st}"
    );
    flood_refusals(&mut obs, &root, until);
    wrong_set_pose(p, audit, until);
}

/// After the flood, each refusal has its code and a reason that names the problem.
fn flood_refusals(obs: &mut Observer, root: &str, until: Instant) {
    for (k, code, needle) in [
        (3, ReasonCode::UnknownKind, "unknown request kind 42"),
        (4, ReasonCode::InvalidValue, "sigma_xy_m"),
        (5, ReasonCode::OutsideMap, "outside the map"),
    ] {
        let r = obs
            .request(flood_request(k), left(until))
            .unwrap_or_else(|| panic!("watchdog: no answer to {needle}"));
        assert!(!r.is_accepted());
        assert_eq!(r.reason_code(), Some(code), "{}", r.reason_str());
        assert!(r.reason_str().contains(needle), "{}", r.reason_str());
        assert!(r.reason_str().len() < 200, "{}", r.reason_str());
    }
    let o = cli(root, &["set-pose", "100", "4", "0"], until);
    assert_exit(&o, 1, &["outside the map"], "set-pose outside the map");
    let o = cli(
        root,
        &["set-pose", "1", "2", "3", "--sigma-xy", "1e300"],
        until,
    );
    assert_exit(&o, 2, &["--sigma-xy"], "set-pose --sigma-xy 1e300");
    assert!(text(&o.stderr).len() < 400, "{}", text(&o.stderr));
}

/// A wrong set-pose 3.5 m away is accepted: a prior, never reported localized unless
/// confirmed; the daemon finds the robot where it is again.
fn wrong_set_pose(p: &mut Pipeline, audit: &Auditor, until: Instant) {
    let u0 = audit.seen().unlocalized;
    let o = cli(&p.root, &["set-pose", "4.45", "4.05", "0"], until);
    assert_exit(&o, 0, &[], "set-pose 4.45 4.05 0");
    audit.wait(
        "a pose not localized after the wrong set-pose",
        until,
        &mut || p.problem(),
        |s| s.unlocalized > u0,
    );
    let l0 = audit.seen().localized;
    audit.wait(
        "localized at the truth after the wrong set-pose",
        until,
        &mut || p.problem(),
        |s| s.localized >= l0 + AGAIN,
    );
    audit.assert_clean("wrong set-pose");
}

/// Followers of step 4: `fuzzyloc pose --follow` processes, and pose subscribers of the test
/// process (planners) of which some never read.
const CLI_FOLLOWERS: usize = 16;
const IN_PROCESS_FOLLOWERS: usize = 48;
const STALLED: usize = 8;

/// Pose subscribers of one node of this process; the first [`STALLED`] never read (a client
/// that does not keep up must not hold the daemon back).
struct Planners {
    subs: Vec<fuzzyloc_shm::TopicSubscriber<fuzzyloc_shm::PoseEstimateV2>>,
    got: Vec<u64>,
    _node: iceoryx2::prelude::Node<services::Ipc>,
}

impl Planners {
    fn new(root: &str) -> Planners {
        let node = services::create_node("e2e-fault-planners").expect("node");
        let topic = services::pose_v2(&node, &Root::new(root).unwrap()).expect("pose_v2");
        let subs: Vec<_> = (0..IN_PROCESS_FOLLOWERS)
            .map(|i| {
                topic
                    .subscriber(Some(4))
                    .unwrap_or_else(|e| panic!("pose subscriber {i}: {e}"))
            })
            .collect();
        Planners {
            got: vec![0; subs.len()],
            subs,
            _node: node,
        }
    }

    /// Reads what came (all but the stalled ones); true when each reader has `n` poses.
    fn read(&mut self, n: u64) -> bool {
        for (s, got) in self.subs.iter().zip(&mut self.got).skip(STALLED) {
            while let Ok(Some(_)) = s.subscriber.receive() {
                *got += 1;
            }
        }
        self.got[STALLED..].iter().all(|&g| g >= n)
    }
}

/// Step 4: many clients at once — 16 `fuzzyloc pose --follow` and 48 pose subscribers of this
/// process (64 followers; 8 of them never read), and with them up status and relocalize; the
/// daemon localizes again; Ctrl-C ends every follower with exit 0. (The 64-process version is
/// `client_capacity.rs`; every node costs every other iceoryx2 participant a little, so 64
/// debug processes would not fit CI's minutes.)
fn many_clients(p: &mut Pipeline, audit: &Auditor, until: Instant) {
    let root = p.root.clone();
    let mut f = Followers::spawn(&root, CLI_FOLLOWERS, 60);
    let mut planners = Planners::new(&root);
    f.wait_all_printed(until, || {
        planners.read(1);
        p.problem()
    });
    assert!(f.errors.is_empty(), "followers complained: {:?}", f.errors);
    audit.wait(
        "every planner following",
        until,
        &mut || p.problem(),
        |_| planners.read(1),
    );
    let o = cli(&root, &["--timeout", "30", "status"], until);
    assert_exit(&o, 0, &[], "status with 64 followers");
    assert!(
        text(&o.stdout).contains("state       running"),
        "{}",
        text(&o.stdout)
    );
    let o = cli(&root, &["--timeout", "30", "relocalize"], until);
    assert_exit(&o, 0, &[], "relocalize with 64 followers");
    assert!(
        text(&o.stdout).contains("relocalizing"),
        "{}",
        text(&o.stdout)
    );
    // From ignorance the daemon may localize on the first scan here: no unlocalized pose to
    // wait for, only localized ones after the reset (none of them wrong).
    let l0 = audit.seen().localized;
    let got = planners.got.clone();
    audit.wait(
        "localized again after relocalize, with 64 followers",
        until,
        &mut || p.problem(),
        |s| s.localized >= l0 + AGAIN,
    );
    // The planners that read go on receiving.
    planners.read(0);
    for (i, (a, b)) in got.iter().zip(&planners.got).enumerate().skip(STALLED) {
        assert!(b > a, "planner {i} stopped receiving");
    }
    f.assert_running();
    for (i, st) in f.interrupt_all(until).into_iter().enumerate() {
        let st = st.unwrap_or_else(|| panic!("follower {i} ignored Ctrl-C"));
        assert_eq!(st.code(), Some(0), "follower {i}: {st}");
    }
    p.assert_running("many clients");
}

/// Step 6: SIGTERM to each, daemon first: exit 0; the state file is the daemon's again.
fn stop_pipeline(p: &mut Pipeline, until: Instant) {
    for slot in [&mut p.daemon, &mut p.hw, &mut p.emu] {
        let mut proc = slot.take().expect("running");
        proc.signal(libc::SIGTERM);
        let st = proc
            .wait_timeout(left(until))
            .unwrap_or_else(|| panic!("watchdog: {} ignored SIGTERM", proc.name));
        let e = proc.stderr_text();
        assert_eq!(st.code(), Some(0), "{}: {e}", proc.name);
        assert!(!e.contains("panicked at"), "{}: {e}", proc.name);
    }
    let saved: toml::Table = std::fs::read_to_string(&p.state)
        .expect("state file")
        .parse()
        .expect("the daemon rewrote the state file");
    assert_eq!(saved["map"].as_str(), Some("office"));
}

// ---------------------------------------------------------------------------------------------
// Step 5: malformed files.

/// One malformed file: the command that reads it, the exit code and what stderr must say.
struct Case {
    what: &'static str,
    cmd: Command,
    code: i32,
    needles: Vec<String>,
}

fn case(what: &'static str, program: PathBuf, args: &[&str], code: i32, needles: &[&str]) -> Case {
    let mut cmd = Command::new(program);
    cmd.args(args).env_remove("FUZZYLOC_ROOT");
    Case {
        what,
        cmd,
        code,
        needles: needles.iter().map(|s| s.to_string()).collect(),
    }
}

/// The daemon's and the map's malformed files.
fn daemon_cases(dir: &Scratch) -> Vec<Case> {
    let root = unique_root("files");
    let good = daemon_config(&root, "");
    let path = |name: &str, text: &str| dir.write(name, text).display().to_string();
    let syntax = path(
        "syntax.toml",
        &good.replace("map = \"office\"", "map = \"office"),
    );
    let typo = path("typo.toml", &daemon_config(&root, "bugdet_ms = 10.0"));
    let range = path("range.toml", &format!("{good}[lps]\ncapacity = 0\n"));
    let with_map = |name: &str, map: &str| {
        let m = path(&format!("{name}-map.toml"), map);
        path(name, &good.replace("\"office\"", &format!("{m:?}")))
    };
    let zero = with_map("zero.toml", "walls = [[0,0,10,0],[3,3,3,3]]\n");
    let far = with_map("far.toml", "walls = [[0,0,10,0],[0,0,1e300,5]]\n");
    let d = fuzzylocd;
    vec![
        case(
            "daemon config: not TOML",
            d(),
            &["--config", &syntax, "--check"],
            2,
            &["syntax.toml", "not valid TOML"],
        ),
        case(
            "daemon config: unknown key",
            d(),
            &["--config", &typo],
            2,
            &["typo.toml", "`bugdet_ms`", "did you mean `budget_ms`"],
        ),
        case(
            "daemon config: out of range",
            d(),
            &["--config", &range, "--check"],
            2,
            &["range.toml", "`lps.capacity`", "[1, 4096]"],
        ),
        case(
            "map: zero-length wall",
            d(),
            &["--config", &zero, "--check"],
            2,
            &["zero.toml-map.toml", "walls[1]", "zero-length"],
        ),
        case(
            "map: extreme coordinates",
            d(),
            &["--config", &far],
            2,
            &["far.toml-map.toml", "walls[1]", "±10000 m"],
        ),
    ]
}

/// The hw process's and the emulator's malformed files.
fn device_cases(dir: &Scratch) -> Vec<Case> {
    let (lms, enc) = (dir.path().join("no-lms"), dir.path().join("no-enc"));
    let good = hw_config(&unique_root("files"), &lms, &enc);
    let path = |name: &str, text: &str| dir.write(name, text).display().to_string();
    let typo = path(
        "hw-typo.toml",
        &good.replace("baud = 38400", "baud = 38400\nbogus = 1"),
    );
    let range = path(
        "hw-range.toml",
        &good.replace("track_width_m = 0.55", "track_width_m = 0"),
    );
    let syntax = path("hw-syntax.toml", &good.replace("[laser]", "[laser"));
    let scenario = path(
        "scenario-typo.toml",
        "[robot]\nstart = [1.0, 4.0, 0.0]\nwaypoints = []\nspeeed_m_s = 1.0\n",
    );
    let hw = || workspace_bin("fuzzyloc-hw", "fuzzyloc-hw");
    let emu = workspace_bin("fuzzyloc-emu", "fuzzyloc-emu");
    vec![
        case(
            "hw config: unknown key",
            hw(),
            &["run", "--config", &typo],
            2,
            &["hw-typo.toml", "bogus"],
        ),
        case(
            "hw config: out of range",
            hw(),
            &["run", "--config", &range],
            2,
            &["odometry.track_width_m", "(0, 10]"],
        ),
        case(
            "hw config: not TOML",
            hw(),
            &["run", "--config", &syntax],
            2,
            &["hw-syntax.toml", "invalid table header"],
        ),
        case(
            "scenario: unknown key",
            emu,
            &["--scenario", &scenario],
            2,
            &["scenario-typo.toml", "speeed_m_s"],
        ),
    ]
}

/// CARMEN logs: one bad line among good ones (reported by line, skipped), and one without any
/// scan (refused, exit 2), by the replay and by the offline evaluation.
fn carmen_cases(dir: &Scratch) -> Vec<Case> {
    let flaser = |t: f64| format!("FLASER 3 1.0 2.0 3.0 1 2 0 1 2 0 {t} h {t}\n");
    let mut bad = String::new();
    for (i, t) in [1.0, 1.1, 1.2, 1.3, 1.4, 1.5].iter().enumerate() {
        bad.push_str(&if i == 2 {
            "FLASER 3 1.0 x 3.0 1 2 0 1 2 0 1.2 h 1.2\n".to_string()
        } else {
            flaser(*t)
        });
    }
    let bad = dir.write("bad-line.log", &bad).display().to_string();
    let empty = dir
        .write(
            "no-scan.log",
            "# a log without scans\nPARAM robot_width 0.5 nohost 0\n",
        )
        .display()
        .to_string();
    let root = unique_root("files");
    let replay = |log: &str| {
        vec![
            "replay".to_string(),
            "--carmen".into(),
            log.into(),
            "--root".into(),
            root.clone(),
            "--max".into(),
            "--max-gap-ms".into(),
            "0".into(),
            "--startup-delay-s".into(),
            "0".into(),
        ]
    };
    let (r_bad, r_empty) = (replay(&bad), replay(&empty));
    let hw = || workspace_bin("fuzzyloc-hw", "fuzzyloc-hw");
    let eval = |log: &str| ["eval", "--map", "office", "--carmen", log].map(str::to_string);
    let (e_bad, e_empty) = (eval(&bad), eval(&empty));
    let line3 = format!("{bad}: line 3: FLASER");
    vec![
        case(
            "CARMEN log with a bad line: replay",
            hw(),
            &a(&r_bad),
            0,
            &[&line3],
        ),
        case(
            "CARMEN log without a scan: replay",
            hw(),
            &a(&r_empty),
            2,
            &["no-scan.log", "no front-laser scan"],
        ),
        case(
            "CARMEN log with a bad line: eval",
            fuzzyloc_bin(),
            &a(&e_bad),
            0,
            &[&line3],
        ),
        case(
            "CARMEN log without a scan: eval",
            fuzzyloc_bin(),
            &a(&e_empty),
            2,
            &["no-scan.log", "no front-laser scan"],
        ),
    ]
}

fn a(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

/// Step 5: every malformed file, each read by the binary that takes it.
fn malformed_files(until: Instant) {
    let dir = Scratch::new();
    let cases: Vec<Case> = daemon_cases(&dir)
        .into_iter()
        .chain(device_cases(&dir))
        .chain(carmen_cases(&dir))
        .collect();
    for c in cases {
        let o = run_with_timeout(c.cmd, left(until).min(Duration::from_secs(30)));
        let needles: Vec<&str> = c.needles.iter().map(String::as_str).collect();
        assert_exit(&o, c.code, &needles, c.what);
        eprintln!("fault suite: {}: exit {}", c.what, c.code);
    }
}

// ---------------------------------------------------------------------------------------------

#[test]
fn fault_suite() {
    // Built before the clock starts (CI has built them already).
    for (p, b) in [
        ("fuzzyloc-emu", "fuzzyloc-emu"),
        ("fuzzyloc-hw", "fuzzyloc-hw"),
        ("fuzzyloc-daemon", "fuzzylocd"),
        ("fuzzyloc-cli", "fuzzyloc"),
    ] {
        workspace_bin(p, b);
    }
    let world = IpcWorld::new("fault");
    world.enter();
    let t0 = Instant::now();
    let mut w = Watchdog::start(&world.prefix);
    let root = unique_root("faults");
    let mut p = Pipeline::new(&root);
    let audit = w.step("0 auditor", Duration::from_secs(30), |_| {
        Auditor::start(&root)
    });
    let s = Duration::from_secs(30);
    w.step("1 pipeline up", s, |u| start_pipeline(&mut p, &audit, u));
    w.step("2a kill -9 hw", s, |u| kill_hw(&mut p, &audit, u));
    w.step("2b kill -9 emulator", s, |u| {
        kill_emulator(&mut p, &audit, u)
    });
    w.step("2c kill -9 daemon", s, |u| kill_daemon(&mut p, &audit, u));
    w.step("2d corrupt state file", s, |u| {
        restart_daemon_on_corrupt_state(&mut p, &audit, u)
    });
    w.step("3 control flood", s, |u| flood_control(&mut p, &audit, u));
    w.step("4 many clients", Duration::from_secs(60), |u| {
        many_clients(&mut p, &audit, u)
    });
    w.step("5 malformed files", s, malformed_files);
    w.step("6 stop", s, |u| stop_pipeline(&mut p, u));
    let seen = audit.finish();
    let steps: Vec<String> = w
        .times
        .iter()
        .map(|(n, t)| format!("{n} {:.1} s", t.as_secs_f64()))
        .collect();
    eprintln!(
        "fault suite: {:.1} s ({}); poses {} ({} from scans, {} localized, max error {:.2} m / \
         {:.1}°; {} without a scan, {} at reliability 0); {} daemon instances; receive error {:?}",
        t0.elapsed().as_secs_f64(),
        steps.join(", "),
        seen.poses,
        seen.fresh,
        seen.localized,
        seen.max_err_m,
        seen.max_heading_err_deg,
        seen.stale,
        seen.stale_zero,
        seen.instances.len(),
        seen.receive_error
    );
    assert_eq!(
        seen.n_violations, 0,
        "confident wrong poses: {:?}",
        seen.violations
    );
    assert_eq!(seen.instances.len(), 3, "daemon instances");
}
