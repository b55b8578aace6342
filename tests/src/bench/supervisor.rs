//! Child processes of a bench run: each in its own process group, killed with its group when
//! the supervisor is dropped (also on panic), and with `PR_SET_PDEATHSIG` so that even a
//! `kill -9` of the bench leaves no orphan behind.

use std::ffi::OsStr;
use std::fs::File;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};

/// One supervised child.
#[derive(Debug)]
pub struct Managed {
    pub name: String,
    child: Child,
    pub log: PathBuf,
    exited: Option<ExitStatus>,
}

impl Managed {
    pub fn pid(&self) -> u32 {
        self.child.id()
    }
    /// `Some(status)` once the process has exited (reaped).
    pub fn poll(&mut self) -> Option<ExitStatus> {
        if self.exited.is_none() {
            self.exited = self.child.try_wait().ok().flatten();
        }
        self.exited
    }
    /// Sends `sig` to the child's whole process group.
    fn signal_group(&self, sig: libc::c_int) {
        if self.exited.is_none() {
            // SAFETY: kill(2) with a negative pid signals the process group we created.
            unsafe {
                libc::kill(-(self.child.id() as libc::pid_t), sig);
            }
        }
    }
    /// SIGTERM, wait up to `grace`, then SIGKILL; always reaps.
    pub fn stop(&mut self, grace: Duration) -> Option<ExitStatus> {
        if self.poll().is_some() {
            // The leader is gone; make sure nothing of its group lingers.
            // SAFETY: as above.
            unsafe {
                libc::kill(-(self.child.id() as libc::pid_t), libc::SIGKILL);
            }
            return self.exited;
        }
        self.signal_group(libc::SIGTERM);
        let deadline = Instant::now() + grace;
        while Instant::now() < deadline {
            if self.poll().is_some() {
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        if self.poll().is_none() {
            tracing::warn!(name = %self.name, "did not exit after SIGTERM; killing");
        }
        // Kill the group even when the leader exited: a leftover grandchild must not survive.
        // SAFETY: as above.
        unsafe {
            libc::kill(-(self.child.id() as libc::pid_t), libc::SIGKILL);
        }
        if self.exited.is_none() {
            self.exited = self.child.wait().ok();
        }
        self.exited
    }
}

/// Owns the children of one run; stops them in reverse start order.
#[derive(Debug, Default)]
pub struct Supervisor {
    children: Vec<Managed>,
}

impl Supervisor {
    pub fn new() -> Self {
        Self::default()
    }

    /// Starts `program args…` with stdout and stderr appended to `log`, in a new process group.
    pub fn spawn<I, S>(&mut self, name: &str, program: &Path, args: I, log: &Path) -> Result<u32>
    where
        I: IntoIterator<Item = S>,
        S: AsRef<OsStr>,
    {
        let out = File::create(log).with_context(|| format!("creating log {}", log.display()))?;
        let err = out.try_clone().context("duplicating the log file handle")?;
        let mut cmd = Command::new(program);
        cmd.args(args)
            .stdin(Stdio::null())
            .stdout(out)
            .stderr(err)
            .process_group(0);
        crate::die_with_parent(&mut cmd);
        let child = cmd
            .spawn()
            .with_context(|| format!("starting {}", program.display()))?;
        let pid = child.id();
        tracing::info!(name, pid, program = %program.display(), "started");
        self.children.push(Managed {
            name: name.into(),
            child,
            log: log.to_path_buf(),
            exited: None,
        });
        Ok(pid)
    }

    /// The first child that has exited, with its status (a failure of the run).
    pub fn exited(&mut self) -> Option<(String, ExitStatus, PathBuf)> {
        self.children
            .iter_mut()
            .find_map(|c| c.poll().map(|s| (c.name.clone(), s, c.log.clone())))
    }

    pub fn get_mut(&mut self, name: &str) -> Option<&mut Managed> {
        self.children.iter_mut().find(|c| c.name == name)
    }

    /// Stops one child by name.
    pub fn stop(&mut self, name: &str, grace: Duration) -> Option<ExitStatus> {
        self.get_mut(name).and_then(|c| c.stop(grace))
    }

    /// Stops every child, the last started first.
    pub fn stop_all(&mut self, grace: Duration) {
        for c in self.children.iter_mut().rev() {
            c.stop(grace);
        }
    }

    pub fn pids(&self) -> Vec<u32> {
        self.children.iter().map(|c| c.pid()).collect()
    }
}

impl Drop for Supervisor {
    fn drop(&mut self) {
        self.stop_all(Duration::from_secs(2));
    }
}

/// The last `n` lines of a log file (for error messages).
pub fn log_tail(path: &Path, n: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

/// The binaries the bench drives.
pub const BINARIES: [&str; 3] = ["fuzzyloc-emu", "fuzzyloc-hw", "fuzzylocd"];

/// Finds the bench's sibling binaries (`FUZZYLOC_BIN_DIR` overrides the directory). When one is
/// missing or older than the bench itself and the bench runs under `cargo run` (`CARGO` is
/// set), builds them with the same profile; otherwise says which command to run.
pub fn locate_binaries() -> Result<(PathBuf, [PathBuf; 3])> {
    let exe = std::env::current_exe().context("finding the bench executable")?;
    let dir = match std::env::var_os("FUZZYLOC_BIN_DIR") {
        Some(d) => PathBuf::from(d),
        None => exe
            .parent()
            .context("bench executable has no directory")?
            .to_path_buf(),
    };
    let paths = BINARIES.map(|b| dir.join(b));
    let exe_mtime = std::fs::metadata(&exe).and_then(|m| m.modified()).ok();
    let stale = |p: &PathBuf| match (std::fs::metadata(p).and_then(|m| m.modified()), exe_mtime) {
        (Err(_), _) => true,
        (Ok(t), Some(e)) => t < e,
        (Ok(_), None) => false,
    };
    let release = dir.file_name() == Some(OsStr::new("release"));
    // The whole workspace, not `-p fuzzyloc-hw -p fuzzyloc-daemon`: cargo unifies features
    // over the packages it is asked for, so the two packages alone resolved the shared
    // dependencies (nalgebra, image, ...) differently from `cargo build` / `cargo test` at the
    // root and recompiled them on the bench's first run (docs/decisions.md, "Bench build").
    let build_cmd = format!(
        "cargo build{} --workspace --bins",
        if release { " --release" } else { "" }
    );
    if paths.iter().any(stale) {
        let missing: Vec<&str> = BINARIES
            .iter()
            .zip(&paths)
            .filter(|(_, p)| !p.exists())
            .map(|(b, _)| *b)
            .collect();
        match std::env::var_os("CARGO") {
            Some(cargo) if std::env::var_os("FUZZYLOC_BIN_DIR").is_none() => {
                eprintln!("fuzzyloc-bench: building the processes it drives ({build_cmd}) ...");
                let mut cmd = Command::new(cargo);
                cmd.args(["build", "--workspace", "--bins"]);
                if release {
                    cmd.arg("--release");
                }
                // Same target dir as the bench (target/<profile>/fuzzyloc-bench), whatever
                // --target-dir or CARGO_TARGET_DIR the user gave.
                if let Some(target_dir) = dir.parent() {
                    cmd.arg("--target-dir").arg(target_dir);
                }
                if let Some(manifest_dir) = option_env!("CARGO_MANIFEST_DIR") {
                    cmd.current_dir(Path::new(manifest_dir).join(".."));
                }
                let status = cmd.status().context("running cargo build")?;
                if !status.success() {
                    bail!("`{build_cmd}` failed ({status}); fix the build and run again");
                }
            }
            _ if !missing.is_empty() => bail!(
                "missing {} next to {} (in {}): run `{build_cmd}` in the workspace first",
                missing.join(", "),
                exe.display(),
                dir.display()
            ),
            _ => tracing::info!(
                "some driven binaries are older than the bench; `{build_cmd}` rebuilds them"
            ),
        }
        if let Some(p) = paths.iter().find(|p| !p.exists()) {
            bail!("{} still missing after the build", p.display());
        }
    }
    Ok((dir, paths))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn alive(pid: u32) -> bool {
        // SAFETY: signal 0 only checks existence.
        unsafe { libc::kill(pid as libc::pid_t, 0) == 0 }
    }

    #[test]
    fn drop_kills_the_whole_process_group() {
        let dir = tempfile::tempdir().unwrap();
        let pidfile = dir.path().join("grandchild.pid");
        let log = dir.path().join("sh.log");
        // Written then renamed: the file appears only with its whole content (the shell's
        // redirect creates it empty first, and the test would race that).
        let script = format!(
            "sleep 30 & echo $! > {p}.tmp; mv {p}.tmp {p}; wait",
            p = pidfile.display()
        );
        let leader;
        {
            let mut s = Supervisor::new();
            leader = s
                .spawn("sh", Path::new("/bin/sh"), ["-c", &script], &log)
                .unwrap();
            let t0 = Instant::now();
            while !pidfile.exists() && t0.elapsed() < Duration::from_secs(5) {
                std::thread::sleep(Duration::from_millis(10));
            }
            assert!(s.exited().is_none());
        }
        let gc: u32 = std::fs::read_to_string(&pidfile)
            .unwrap()
            .trim()
            .parse()
            .unwrap();
        // Reaped leader, killed grandchild (give the kernel a moment to reap it via init).
        let t0 = Instant::now();
        while alive(gc) && t0.elapsed() < Duration::from_secs(3) {
            std::thread::sleep(Duration::from_millis(10));
        }
        assert!(!alive(leader), "leader {leader} survived");
        assert!(!alive(gc), "grandchild {gc} survived");
    }

    #[test]
    fn reports_an_exited_child_and_its_log() {
        let dir = tempfile::tempdir().unwrap();
        let log = dir.path().join("f.log");
        let mut s = Supervisor::new();
        s.spawn(
            "failing",
            Path::new("/bin/sh"),
            ["-c", "echo boom >&2; exit 3"],
            &log,
        )
        .unwrap();
        let t0 = Instant::now();
        let got = loop {
            if let Some(x) = s.exited() {
                break x;
            }
            assert!(
                t0.elapsed() < Duration::from_secs(60),
                "watchdog: sh never exited"
            );
            std::thread::sleep(Duration::from_millis(10));
        };
        assert_eq!(got.0, "failing");
        assert_eq!(got.1.code(), Some(3));
        assert_eq!(log_tail(&got.2, 5), "boom");
    }
}
