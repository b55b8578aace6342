//! fuzzyloc-e2e: cross-process tests and the bench.
//!
//! Shared helpers of the daemon tests (`tests/tests/daemon_*.rs`), usable by any e2e test:
//! build and locate the workspace binaries, unique service roots, process guards that kill
//! their child on drop, watchdog waits (never timing assertions), and in [`synth`] a synthetic
//! robot that publishes ray-cast scans and odometry on a root.

pub mod bench;
pub mod client_support;
pub mod synth;

use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// The generous deadline a test waits for anything (start-up, convergence) before failing.
pub const WATCHDOG: Duration = Duration::from_secs(90);

/// `target/<profile>` of the running test executable (`target/<profile>/deps/<test>`).
pub fn profile_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("current_exe");
    let deps = exe.parent().expect("deps dir");
    deps.parent().expect("profile dir").to_path_buf()
}

/// Returns the path of binary `bin` of workspace package `package`, in the same target dir
/// and profile as the running test, after one build per process of every workspace binary
/// with the units of `cargo test --workspace` (the README's test command).
///
/// The build is `cargo build --workspace --bins --tests`, not `-p package --bin bin` or
/// `--bins` alone: cargo resolves features over the packages and targets it is asked for, and
/// the tests' dev-dependencies enable features of shared dependencies (iceoryx2's `bitflags`,
/// `regex-syntax`, `zerocopy`, ...). A narrower build resolved them differently, recompiled a
/// third of the dependency tree and relinked the binaries in every test process of a fresh
/// checkout (docs/decisions.md, "Bench build"); this one is a no-op after `cargo test
/// --workspace`. A nested `cargo build` from inside a test works (cargo's build lock is
/// released while tests run). `bin` must be a binary of `package` (checked against `cargo
/// metadata`, so a caller such as the deployment guide's test still catches a wrong `-p`).
pub fn workspace_bin(package: &str, bin: &str) -> PathBuf {
    // The workspace's binaries by package (from `cargo metadata`), once the build has run.
    static BUILT: Mutex<Option<Vec<(String, String)>>> = Mutex::new(None);
    let dir = profile_dir();
    let path = dir.join(bin);
    let mut built = BUILT.lock().unwrap_or_else(|e| e.into_inner());
    if built.is_none() {
        let target_dir = dir.parent().expect("target dir");
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let mut cmd = Command::new(env!("CARGO"));
        cmd.args(["build", "--workspace", "--bins", "--tests", "--target-dir"])
            .arg(target_dir)
            .current_dir(&root);
        match dir.file_name().and_then(|n| n.to_str()) {
            Some("debug") | None => {}
            Some("release") => {
                cmd.arg("--release");
            }
            Some(profile) => {
                cmd.args(["--profile", profile]);
            }
        }
        let status = cmd.status().expect("run cargo build");
        assert!(
            status.success(),
            "cargo build --workspace --bins --tests failed"
        );
        *built = Some(workspace_bins(&root));
    }
    let bins = built.as_ref().expect("set above");
    assert!(
        bins.iter().any(|(p, b)| p == package && b == bin),
        "package {package} has no binary {bin} (the workspace's: {bins:?})"
    );
    assert!(path.exists(), "{} missing after the build", path.display());
    path
}

/// Every (package, binary) of the workspace at `root`, from `cargo metadata`.
fn workspace_bins(root: &Path) -> Vec<(String, String)> {
    let out = Command::new(env!("CARGO"))
        .args([
            "metadata",
            "--no-deps",
            "--format-version",
            "1",
            "--offline",
        ])
        .current_dir(root)
        .output()
        .expect("run cargo metadata");
    assert!(out.status.success(), "cargo metadata failed");
    let meta: serde_json::Value = serde_json::from_slice(&out.stdout).expect("metadata JSON");
    let mut bins = Vec::new();
    for p in meta["packages"].as_array().expect("packages") {
        for t in p["targets"].as_array().expect("targets") {
            if t["kind"]
                .as_array()
                .is_some_and(|k| k.iter().any(|k| k == "bin"))
            {
                bins.push((
                    p["name"].as_str().unwrap_or_default().to_string(),
                    t["name"].as_str().unwrap_or_default().to_string(),
                ));
            }
        }
    }
    bins
}

/// `fuzzylocd`, built if needed.
pub fn fuzzylocd() -> PathBuf {
    workspace_bin("fuzzyloc-daemon", "fuzzylocd")
}

/// A service root that no other test (or test process) uses.
pub fn unique_root(tag: &str) -> String {
    static N: AtomicU64 = AtomicU64::new(0);
    format!(
        "e2e-{tag}-{}-{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed),
        fuzzyloc_shm::now_ns() % 1_000_000
    )
}

/// A scratch directory under the system temp dir, removed on drop.
pub struct Scratch(PathBuf);

impl Scratch {
    pub fn new() -> Scratch {
        let p = std::env::temp_dir().join(unique_root("scratch"));
        std::fs::create_dir_all(&p).expect("create scratch dir");
        Scratch(p)
    }
    pub fn path(&self) -> &Path {
        &self.0
    }
    /// Writes `text` to `name` in the directory and returns the path.
    pub fn write(&self, name: &str, text: &str) -> PathBuf {
        let p = self.0.join(name);
        std::fs::write(&p, text).expect("write scratch file");
        p
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

impl Default for Scratch {
    fn default() -> Self {
        Self::new()
    }
}

/// A private iceoryx2 world: its own file prefix (`FUZZYLOC_IPC_PREFIX`, which `/dev/shm` obeys
/// too) and its own directory (`FUZZYLOC_IPC_DIR`, mode 0700), so that processes started in it
/// meet only each other, whatever they damage or leave behind. Dropped, it removes what the
/// processes left in `/dev/shm` under the prefix.
pub struct IpcWorld {
    pub prefix: String,
    dir: Scratch,
}

impl IpcWorld {
    /// `tag`: letters and digits, a few of them (the prefix is at most 32 characters).
    pub fn new(tag: &str) -> IpcWorld {
        use std::os::unix::fs::PermissionsExt;
        let dir = Scratch::new();
        std::fs::set_permissions(dir.path(), std::fs::Permissions::from_mode(0o700))
            .expect("chmod 0700");
        IpcWorld {
            prefix: format!("fzt{tag}{}_", std::process::id()),
            dir,
        }
    }

    pub fn dir(&self) -> &Path {
        self.dir.path()
    }

    /// Puts `cmd` in this world (and takes `FUZZYLOC_ROOT` away: only `--root` counts).
    pub fn env(&self, cmd: &mut Command) {
        use fuzzyloc_shm::services::{IPC_DIR_ENV, IPC_PREFIX_ENV};
        cmd.env(IPC_PREFIX_ENV, &self.prefix)
            .env(IPC_DIR_ENV, self.dir.path())
            .env_remove("FUZZYLOC_ROOT");
    }

    /// Puts this test process itself in the world: its own iceoryx2 nodes (observers, clients)
    /// and every child it starts from now on. Call it before any other thread of the process
    /// reads the environment (at the start of a test binary's only test).
    pub fn enter(&self) {
        use fuzzyloc_shm::services::{IPC_DIR_ENV, IPC_PREFIX_ENV};
        std::env::set_var(IPC_PREFIX_ENV, &self.prefix);
        std::env::set_var(IPC_DIR_ENV, self.dir.path());
        std::env::remove_var("FUZZYLOC_ROOT");
    }

    /// The node counter, once a process has made it.
    pub fn counter(&self) -> Option<PathBuf> {
        std::fs::read_dir("/dev/shm").ok()?.flatten().find_map(|e| {
            let n = e.file_name().to_str()?.to_string();
            (n.starts_with(&self.prefix) && n.ends_with(".global_mgmt")).then(|| e.path())
        })
    }

    pub fn remove_counter(&self) {
        if let Some(p) = self.counter() {
            let _ = std::fs::remove_file(&p).or_else(|_| std::fs::remove_dir_all(&p));
        }
    }
}

impl Drop for IpcWorld {
    fn drop(&mut self) {
        remove_shm(&self.prefix);
    }
}

/// Removes what iceoryx2 left in `/dev/shm` under `prefix` (an [`IpcWorld`]'s).
pub fn remove_shm(prefix: &str) {
    for e in std::fs::read_dir("/dev/shm")
        .into_iter()
        .flatten()
        .flatten()
    {
        if e.file_name().to_string_lossy().starts_with(prefix) {
            let p = e.path();
            let _ = std::fs::remove_file(&p).or_else(|_| std::fs::remove_dir_all(&p));
        }
    }
}

/// Makes the child get SIGKILL when the thread that starts it ends (`PR_SET_PDEATHSIG`): even
/// an aborted test, or a `kill -9` of the bench, leaves no orphan behind. Start long-lived
/// children from a thread that outlives them (the test's own).
pub fn die_with_parent(cmd: &mut Command) {
    // SAFETY: only async-signal-safe calls between fork and exec (prctl, getppid).
    unsafe {
        cmd.pre_exec(|| {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            // The parent may have died between fork and prctl.
            if libc::getppid() == 1 {
                return Err(std::io::Error::other("parent exited"));
            }
            Ok(())
        });
    }
}

/// A minimal daemon configuration on the office map for `root`, plus `extra` top-level lines.
pub fn daemon_config(root: &str, extra: &str) -> String {
    format!(
        "root = \"{root}\"\nmap = \"office\"\nbelief_rate_hz = 2.0\n{extra}\n\
         [laser_mount]\nx_m = {}\ny_m = 0.0\nheading_deg = 0.0\n",
        synth::LASER_X_M
    )
}

/// A child process that is killed (SIGKILL) and reaped when dropped, so a failing test never
/// leaves a daemon behind. Its stderr goes to a file, readable with [`Proc::stderr_text`].
pub struct Proc {
    pub name: String,
    child: Option<Child>,
    stderr_path: PathBuf,
    _dir: Scratch,
    status: Option<ExitStatus>,
}

impl Proc {
    pub fn spawn(name: &str, mut cmd: Command) -> Proc {
        let dir = Scratch::new();
        let stderr_path = dir.path().join("stderr.log");
        let err = std::fs::File::create(&stderr_path).expect("stderr file");
        cmd.stdin(Stdio::null()).stdout(Stdio::null()).stderr(err);
        let child = cmd.spawn().unwrap_or_else(|e| panic!("spawn {name}: {e}"));
        Proc {
            name: name.to_string(),
            child: Some(child),
            stderr_path,
            _dir: dir,
            status: None,
        }
    }

    /// Starts `fuzzylocd --config <config>`.
    pub fn daemon(config: &Path) -> Proc {
        let mut cmd = Command::new(fuzzylocd());
        // A CI runner under systemd may set $CACHE_DIRECTORY: the test daemons keep out of it.
        cmd.arg("--config")
            .arg(config)
            .env("FUZZYLOC_LOG", "info")
            .env_remove("CACHE_DIRECTORY");
        Proc::spawn("fuzzylocd", cmd)
    }

    pub fn pid(&self) -> u32 {
        self.child.as_ref().map_or(0, |c| c.id())
    }

    pub fn stderr_text(&self) -> String {
        std::fs::read_to_string(&self.stderr_path).unwrap_or_default()
    }

    /// The exit status if the process has ended (non-blocking).
    pub fn try_status(&mut self) -> Option<ExitStatus> {
        if self.status.is_none() {
            if let Some(c) = self.child.as_mut() {
                self.status = c.try_wait().expect("try_wait");
            }
        }
        self.status
    }

    /// Waits up to `timeout` for the process to end.
    pub fn wait_timeout(&mut self, timeout: Duration) -> Option<ExitStatus> {
        let until = Instant::now() + timeout;
        loop {
            if let Some(s) = self.try_status() {
                return Some(s);
            }
            if Instant::now() > until {
                return None;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Sends a signal (e.g. `libc::SIGTERM`).
    pub fn signal(&self, sig: i32) {
        if self.status.is_none() {
            // SAFETY: kill(2) on our own child's pid; it is not reaped yet, so not reused.
            unsafe { libc::kill(self.pid() as i32, sig) };
        }
    }

    /// `kill -9` and reap.
    pub fn kill9(&mut self) -> ExitStatus {
        self.signal(libc::SIGKILL);
        self.wait_timeout(WATCHDOG)
            .expect("SIGKILL must end the process")
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            if self.status.is_none() {
                let _ = c.kill();
                let _ = c.wait();
            }
        }
    }
}

/// Polls `f` every 20 ms until it yields a value; panics with `what` after [`WATCHDOG`].
pub fn wait_for<T>(what: &str, mut f: impl FnMut() -> Option<T>) -> T {
    let until = Instant::now() + WATCHDOG;
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(
            Instant::now() < until,
            "watchdog: gave up waiting for {what}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// CPU time (user + system) of a process from `/proc/<pid>/stat`, in clock ticks.
pub fn cpu_ticks(pid: u32) -> Option<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    Some(f.get(11)?.parse::<u64>().ok()? + f.get(12)?.parse::<u64>().ok()?)
}

/// Clock ticks per second (`sysconf(_SC_CLK_TCK)`).
pub fn ticks_per_s() -> f64 {
    // SAFETY: sysconf has no preconditions.
    unsafe { libc::sysconf(libc::_SC_CLK_TCK) as f64 }
}

/// A test-side iceoryx2 participant on a root: pose and status subscriptions and a control
/// client, all woken by their event services (no busy polling).
pub struct Observer {
    pub root: fuzzyloc_shm::Root,
    pub poses: fuzzyloc_shm::TopicSubscriber<fuzzyloc_shm::PoseEstimate>,
    pub status: fuzzyloc_shm::TopicSubscriber<fuzzyloc_shm::DaemonStatus>,
    control: fuzzyloc_shm::services::Control,
    client: iceoryx2::port::client::Client<
        fuzzyloc_shm::Ipc,
        fuzzyloc_shm::ControlRequest,
        (),
        fuzzyloc_shm::ControlResponse,
        (),
    >,
    requests: iceoryx2::port::notifier::Notifier<fuzzyloc_shm::Ipc>,
    replies: iceoryx2::port::listener::Listener<fuzzyloc_shm::Ipc>,
    next_id: u64,
    // Declared last: dropped after the ports.
    _node: iceoryx2::prelude::Node<fuzzyloc_shm::Ipc>,
}

impl Observer {
    pub fn new(root: &str) -> Observer {
        use fuzzyloc_shm::services;
        let root = fuzzyloc_shm::Root::new(root).expect("root");
        let node = services::create_node("e2e-observer").expect("node");
        let poses = services::pose(&node, &root)
            .unwrap()
            .subscriber(Some(16))
            .unwrap();
        let status = services::daemon_status(&node, &root)
            .unwrap()
            .subscriber(None)
            .unwrap();
        let control = services::control(&node, &root).unwrap();
        let client = control
            .rpc
            .client_builder()
            .create()
            .expect("control client");
        let requests = control
            .requests
            .notifier_builder()
            .create()
            .expect("notifier");
        let replies = control
            .replies
            .listener_builder()
            .create()
            .expect("listener");
        Observer {
            root,
            poses,
            status,
            control,
            client,
            requests,
            replies,
            next_id: 1,
            _node: node,
        }
    }

    /// Waits (on the event) for the next pose satisfying `accept`, up to `timeout`.
    pub fn next_pose_where(
        &self,
        timeout: Duration,
        mut accept: impl FnMut(&fuzzyloc_shm::PoseEstimate) -> bool,
    ) -> Option<fuzzyloc_shm::PoseEstimate> {
        let until = Instant::now() + timeout;
        loop {
            while let Ok(Some(p)) = self.poses.subscriber.receive() {
                if accept(&p) {
                    return Some(*p);
                }
            }
            let now = Instant::now();
            if now >= until {
                return None;
            }
            let wait = (until - now).min(Duration::from_millis(200));
            let _ = self.poses.listener.timed_wait(|_| {}, wait);
        }
    }

    /// Waits for a daemon status sample (the daemon publishes one per second).
    pub fn next_status(&self, timeout: Duration) -> Option<fuzzyloc_shm::DaemonStatus> {
        let until = Instant::now() + timeout;
        loop {
            if let Ok(Some(s)) = self.status.subscriber.receive() {
                return Some(*s);
            }
            let now = Instant::now();
            if now >= until {
                return None;
            }
            let _ = self
                .status
                .listener
                .timed_wait(|_| {}, (until - now).min(Duration::from_millis(200)));
        }
    }

    /// Sends a control request and waits for its response.
    pub fn request(
        &mut self,
        mut req: fuzzyloc_shm::ControlRequest,
        timeout: Duration,
    ) -> Option<fuzzyloc_shm::ControlResponse> {
        req.request_id = self.next_id;
        self.next_id += 1;
        let pending = self.client.send_copy(req).expect("send request");
        self.requests.notify().expect("notify request");
        let until = Instant::now() + timeout;
        loop {
            if let Ok(Some(r)) = pending.receive() {
                return Some(*r);
            }
            let now = Instant::now();
            if now >= until {
                return None;
            }
            let _ = self
                .replies
                .timed_wait(|_| {}, (until - now).min(Duration::from_millis(100)));
        }
    }

    /// Sends a control request and does not wait for its answer (fire and forget: the pending
    /// response is dropped at once), then notifies the daemon; `Err` is iceoryx2's refusal.
    pub fn send_only(&mut self, mut req: fuzzyloc_shm::ControlRequest) -> Result<(), String> {
        req.request_id = self.next_id;
        self.next_id += 1;
        drop(self.client.send_copy(req).map_err(|e| format!("{e:?}"))?);
        self.requests.notify().map_err(|e| format!("{e:?}"))?;
        Ok(())
    }

    /// Like [`Observer::request`], re-sent every second until answered (a request sent before
    /// the daemon's server exists is never delivered) by a daemon that serves, up to
    /// [`WATCHDOG`]: while the daemon builds its grid it answers "building", and the request
    /// is sent again.
    pub fn request_until_served(
        &mut self,
        req: fuzzyloc_shm::ControlRequest,
    ) -> Option<fuzzyloc_shm::ControlResponse> {
        let until = Instant::now() + WATCHDOG;
        while Instant::now() < until {
            if let Some(r) = self.request(req, Duration::from_secs(1)) {
                let building = r.status.building_permille().is_some()
                    || r.reason_code() == Some(fuzzyloc_shm::ReasonCode::Building);
                if !building {
                    return Some(r);
                }
                std::thread::sleep(Duration::from_millis(20));
            }
        }
        None
    }

    pub fn control_name(&self) -> &str {
        &self.control.name
    }
}
