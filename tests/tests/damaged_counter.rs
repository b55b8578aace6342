//! iceoryx2's node counter in `/dev/shm` is world-writable (iceoryx2 creates
//! it with global access; daemon/README.md). However another user damages it (truncated,
//! overwritten, replaced by a directory or a symbolic link), the daemon and the clients give up
//! within their timeout plus 2 s, exit 1 and name the file. Each case runs under a private
//! prefix (`FUZZYLOC_IPC_PREFIX`) and a private directory (`FUZZYLOC_IPC_DIR`), so the damage
//! never reaches another test's processes; every wait is a watchdog.

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use fuzzyloc_e2e::client_support::{fuzzyloc_bin, run_with_watchdog};
use fuzzyloc_e2e::{daemon_config, fuzzylocd, unique_root, IpcWorld, Proc, Scratch};
use fuzzyloc_shm::services::{IPC_DIR_ENV, IPC_PREFIX_ENV};

/// The clients' `--timeout`, and the margin the issue allows beyond it.
const CLIENT_TIMEOUT_S: u64 = 1;
const MARGIN: Duration = Duration::from_secs(2);

fn status(w: &IpcWorld, root: &str) -> (std::process::Output, Duration) {
    let mut cmd = Command::new(fuzzyloc_bin());
    w.env(&mut cmd);
    cmd.args([
        "--root",
        root,
        "--timeout",
        &CLIENT_TIMEOUT_S.to_string(),
        "status",
    ]);
    let t = Instant::now();
    let o = run_with_watchdog(cmd);
    (o, t.elapsed())
}

/// The kinds of damage another user can do to the counter at `p`.
fn damage(kind: &str, p: &Path) {
    match kind {
        "truncated" => std::fs::write(p, [0u8; 5]).unwrap(),
        "overwritten" => std::fs::write(p, [0xa5u8; 16]).unwrap(),
        "a directory" => {
            std::fs::remove_file(p).unwrap();
            std::fs::create_dir(p).unwrap();
        }
        "a symbolic link" => {
            std::fs::remove_file(p).unwrap();
            std::os::unix::fs::symlink("/nonexistent-fuzzyloc-counter", p).unwrap();
        }
        _ => unreachable!("{kind}"),
    }
}

#[test]
fn a_damaged_node_counter_ends_every_process_within_its_timeout_naming_the_file() {
    let w = IpcWorld::new("ctr");
    let root = unique_root("ctr");
    let scratch = Scratch::new();
    let cfg = scratch.write("d.toml", &daemon_config(&root, ""));
    for kind in ["truncated", "overwritten", "a directory", "a symbolic link"] {
        // A healthy counter first: a client makes it, finds no daemon and says so.
        w.remove_counter();
        let (o, _) = status(&w, &root);
        let e = String::from_utf8_lossy(&o.stderr).into_owned();
        assert_eq!(o.status.code(), Some(1), "{e}");
        assert!(e.contains("no fuzzylocd daemon"), "{e}");
        let counter = w.counter().expect("the client made the node counter");
        assert_eq!(std::fs::metadata(&counter).unwrap().len(), 16);
        damage(kind, &counter);
        let shown = counter.display().to_string();

        // The client: within its timeout + 2 s, exit 1, the file named.
        let (o, took) = status(&w, &root);
        let e = String::from_utf8_lossy(&o.stderr).into_owned();
        assert!(
            took <= Duration::from_secs(CLIENT_TIMEOUT_S) + MARGIN,
            "{kind}: {took:?}"
        );
        assert_eq!(o.status.code(), Some(1), "{kind}: {e}");
        assert!(
            e.contains(&shown) && e.contains("node counter") && !e.contains("panicked"),
            "{kind}: {e}"
        );

        // The daemon: refuses at start, the same way.
        let mut cmd = Command::new(fuzzylocd());
        w.env(&mut cmd);
        cmd.arg("--config").arg(&cfg);
        let t = Instant::now();
        let mut d = Proc::spawn("fuzzylocd", cmd);
        let st = d.wait_timeout(Duration::from_secs(CLIENT_TIMEOUT_S) + MARGIN);
        let e = d.stderr_text();
        let st = st.unwrap_or_else(|| {
            panic!("{kind}: the daemon still runs after {:?}: {e}", t.elapsed())
        });
        assert_eq!(st.code(), Some(1), "{kind}: {e}");
        assert!(e.contains(&shown) && !e.contains("panicked"), "{kind}: {e}");
    }
    // Removed, the counter is made anew and everything works again.
    w.remove_counter();
    let (o, _) = status(&w, &root);
    assert!(String::from_utf8_lossy(&o.stderr).contains("no fuzzylocd daemon"));
}

#[test]
fn a_bad_ipc_prefix_is_refused_with_exit_2() {
    for (value, why) in [
        ("", "1 to 32"),
        ("a/b", "only letters"),
        (&"x".repeat(33)[..], "1 to 32"),
    ] {
        let mut cmd = Command::new(fuzzyloc_bin());
        cmd.env(IPC_PREFIX_ENV, value)
            .env_remove(IPC_DIR_ENV)
            .args(["--root", "nobody", "status"]);
        let o = run_with_watchdog(cmd);
        let e = String::from_utf8_lossy(&o.stderr).into_owned();
        assert_eq!(o.status.code(), Some(2), "{value:?}: {e}");
        assert!(
            e.contains(IPC_PREFIX_ENV) && e.contains(why),
            "{value:?}: {e}"
        );

        let scratch = Scratch::new();
        let cfg = scratch.write("d.toml", &daemon_config("nobody", ""));
        let mut cmd = Command::new(fuzzylocd());
        cmd.env(IPC_PREFIX_ENV, value)
            .env_remove(IPC_DIR_ENV)
            .arg("--config")
            .arg(&cfg);
        let mut d = Proc::spawn("fuzzylocd", cmd);
        let st = d
            .wait_timeout(Duration::from_secs(30))
            .expect("refused at once");
        assert_eq!(st.code(), Some(2), "{value:?}: {}", d.stderr_text());
        assert!(d.stderr_text().contains(IPC_PREFIX_ENV));
    }
}
