//! `scripts/fuzzyloc-hw.service` beside `scripts/fuzzylocd.service`. The two
//! units must agree on what iceoryx2 needs (the same user, no IPC removal, no private /tmp),
//! both must stop on a configuration error instead of restarting, and the hw unit's command
//! line must be one `fuzzyloc-hw` accepts.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::Command;

fn unit(name: &str) -> BTreeMap<String, String> {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../scripts")
        .join(name);
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path:?}: {e}"));
    text.lines()
        .map(str::trim)
        .filter(|l| !l.starts_with('#') && !l.starts_with('['))
        .filter_map(|l| l.split_once('='))
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect()
}

#[test]
fn the_hw_unit_matches_the_daemon_unit_and_its_command_line_parses() {
    let hw = unit("fuzzyloc-hw.service");
    let daemon = unit("fuzzylocd.service");
    for key in [
        "User",
        "Group",
        "RemoveIPC",
        "PrivateTmp",
        "RestartPreventExitStatus",
        "RuntimeDirectory",
        "RuntimeDirectoryMode",
        "RuntimeDirectoryPreserve",
        "Environment",
    ] {
        assert_eq!(hw.get(key), daemon.get(key), "{key}");
        assert!(hw.contains_key(key), "{key}");
    }
    assert_eq!(hw["RestartPreventExitStatus"], "2");
    assert_eq!(hw["Before"], "fuzzylocd.service");
    assert!(daemon["After"].contains("fuzzyloc-hw.service"));
    assert!(hw["Environment"].starts_with("RUST_LOG="));
    // iceoryx2's files in the units' own runtime directory, whose mode the
    // processes accept.
    let ipc = format!("FUZZYLOC_IPC_DIR=/run/{}", hw["RuntimeDirectory"]);
    assert!(
        hw["Environment"].split_whitespace().any(|a| a == ipc),
        "{}",
        hw["Environment"]
    );
    assert_eq!(hw["RuntimeDirectoryPreserve"], "yes");
    let mode = u32::from_str_radix(&hw["RuntimeDirectoryMode"], 8).unwrap();
    let dir = tempfile::tempdir().unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(dir.path(), std::fs::Permissions::from_mode(mode)).unwrap();
    assert_eq!(fuzzyloc_shm::services::check_ipc_dir(dir.path()), Ok(()));

    // The unit's arguments with a config of our own: accepted (exit 0 with --print-config).
    let args: Vec<&str> = hw["ExecStart"].split_whitespace().collect();
    assert!(args[0].ends_with("/fuzzyloc-hw"), "{args:?}");
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("fuzzyloc-hw.toml");
    std::fs::write(&config, "").unwrap();
    let mut rest: Vec<String> = args[1..].iter().map(|s| s.to_string()).collect();
    let i = rest.iter().position(|a| a == "--config").expect("--config") + 1;
    rest[i] = config.display().to_string();
    let out = Command::new(env!("CARGO_BIN_EXE_fuzzyloc-hw"))
        .args(&rest)
        .arg("--print-config")
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
