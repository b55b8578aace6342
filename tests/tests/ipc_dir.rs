//! iceoryx2's files in a directory of the robot's own (`FUZZYLOC_IPC_DIR`,
//! `/run/fuzzyloc` from the units' `RuntimeDirectory=`) instead of `/tmp/iceoryx2`, which any
//! local user may create first. A directory other users can reach into is refused before any
//! node is made, with exit 2 (configuration); daemon and clients given the same private
//! directory find each other there and only there. Every wait is a watchdog.

use std::os::unix::fs::PermissionsExt;
use std::process::{Command, Output};

use fuzzyloc_e2e::client_support::{fuzzyloc_bin, run_with_watchdog};
use fuzzyloc_e2e::{daemon_config, fuzzylocd, unique_root, wait_for, Proc, Scratch, WATCHDOG};

const ENV: &str = fuzzyloc_shm::services::IPC_DIR_ENV;

fn dir_with_mode(mode: u32) -> tempfile::TempDir {
    let d = tempfile::tempdir().unwrap();
    std::fs::set_permissions(d.path(), std::fs::Permissions::from_mode(mode)).unwrap();
    d
}

fn status(root: &str, ipc_dir: Option<&std::path::Path>) -> Output {
    let mut cmd = Command::new(fuzzyloc_bin());
    cmd.env_remove("FUZZYLOC_ROOT").env_remove(ENV);
    if let Some(d) = ipc_dir {
        cmd.env(ENV, d);
    }
    cmd.args(["--root", root, "status", "--json"]);
    run_with_watchdog(cmd)
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

#[test]
fn an_ipc_dir_other_users_can_reach_is_refused_with_exit_2() {
    let open = dir_with_mode(0o777);
    let scratch = Scratch::new();
    let root = unique_root("ipcopen");
    let cfg = scratch.write("d.toml", &daemon_config(&root, ""));

    let mut cmd = Command::new(fuzzylocd());
    cmd.arg("--config").arg(&cfg).env(ENV, open.path());
    let mut d = Proc::spawn("fuzzylocd", cmd);
    let st = d
        .wait_timeout(WATCHDOG)
        .expect("the daemon must refuse at once");
    let e = d.stderr_text();
    assert_eq!(st.code(), Some(2), "{e}");
    assert!(
        e.contains(&format!("{ENV}={}", open.path().display()))
            && e.contains("other users have access")
            && e.contains("mode 0777"),
        "{e}"
    );
    // Nothing was made in it.
    assert_eq!(std::fs::read_dir(open.path()).unwrap().count(), 0);

    // The clients refuse it the same way.
    let o = status(&root, Some(open.path()));
    assert_eq!(o.status.code(), Some(2), "{}", text(&o.stderr));
    assert!(
        text(&o.stderr).contains("other users have access"),
        "{}",
        text(&o.stderr)
    );

    // A directory that does not exist says how to make one.
    let missing = open.path().join("nope");
    let o = status(&root, Some(&missing));
    assert_eq!(o.status.code(), Some(2), "{}", text(&o.stderr));
    assert!(
        text(&o.stderr).contains("no such directory") && text(&o.stderr).contains("0750"),
        "{}",
        text(&o.stderr)
    );
}

#[test]
fn daemon_and_clients_meet_in_a_private_ipc_dir_and_nowhere_else() {
    let private = dir_with_mode(0o750);
    let scratch = Scratch::new();
    let root = unique_root("ipcown");
    let cfg = scratch.write("d.toml", &daemon_config(&root, ""));
    let mut cmd = Command::new(fuzzylocd());
    cmd.arg("--config")
        .arg(&cfg)
        .env(ENV, private.path())
        .env("FUZZYLOC_LOG", "info");
    let mut d = Proc::spawn("fuzzylocd", cmd);

    // A client given the same directory finds the daemon.
    let o = wait_for("status through the private directory", || {
        assert!(d.try_status().is_none(), "daemon died: {}", d.stderr_text());
        let o = status(&root, Some(private.path()));
        o.status.success().then_some(o)
    });
    let js: serde_json::Value = serde_json::from_slice(&o.stdout).expect("status --json");
    assert!(js.is_object(), "{js}");
    // iceoryx2 keeps its node and service records there...
    assert!(std::fs::read_dir(private.path()).unwrap().count() > 0);
    // ...and a client on the default directory does not see this daemon at all.
    let o = status(&root, None);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o.stderr));
    assert!(
        text(&o.stderr).contains("no fuzzylocd daemon"),
        "{}",
        text(&o.stderr)
    );

    d.signal(libc::SIGTERM);
    let st = d.wait_timeout(WATCHDOG).expect("SIGTERM must stop it");
    assert_eq!(st.code(), Some(0), "{}", d.stderr_text());
}
