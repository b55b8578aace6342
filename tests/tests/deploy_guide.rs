//! docs/deploy.md, run: every `sh deploy-check` block of the guide, in order, against the
//! emulated robot (`fuzzyloc-emu` on pseudo-terminals, the bench's office scenario), with the
//! units' `ExecStart=` lines (scripts/*.service) started where the guide starts a unit.
//!
//! The guide's robot paths are mapped into a scratch directory and the root `robot1` to a
//! unique one, so the test needs no root and shares nothing with other tests. Blocks:
//!
//! * `sh deploy-check`: run with `bash -euo pipefail` under the watchdog; any non-zero exit
//!   fails the test (with the block, its stdout and stderr);
//! * `sh unit NAME`: the guide's `systemctl` line; the test starts `scripts/NAME.service`'s
//!   `ExecStart=` (and `Environment=`) as a background process instead;
//! * `sh robot`: needs root on the robot; not run, every line must start with `sudo`;
//! * `sh build`: the cargo command; its `--bin`s are the binaries the test builds.
//!
//! Any other `sh` block (and any `bash`/`shell`/`console` block) is an error, so a command
//! cannot be added to the guide unchecked. After the blocks: the outputs the guide describes
//! (probe summary, status, latency, belief PNG, the maps' walls, eval JSON), a wait until the
//! daemon is localized, SIGTERM to both units (exit 0) and the state file the config names.
//! Watchdog waits only, no timing assertions. About 45 s once the binaries are built.

use std::path::{Path, PathBuf};
use std::process::Command;

use fuzzyloc_e2e::client_support::{png_size, run_with_watchdog};
use fuzzyloc_e2e::{unique_root, wait_for, workspace_bin, Proc, Scratch};

/// One fenced block of the guide: its info string after "sh" and its text.
struct Block {
    kind: String,
    text: String,
    line: usize,
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace root")
        .to_path_buf()
}

/// The ```sh … blocks of a markdown text, in order. Other languages are prose.
fn sh_blocks(md: &str) -> Vec<Block> {
    let mut out = Vec::new();
    let mut cur: Option<Block> = None;
    let mut in_other = false;
    for (i, line) in md.lines().enumerate() {
        let t = line.trim_start();
        if in_other {
            in_other = !t.starts_with("```");
        } else if let Some(b) = cur.as_mut() {
            if t.starts_with("```") {
                out.push(cur.take().unwrap());
            } else {
                b.text.push_str(line);
                b.text.push('\n');
            }
        } else if let Some(info) = t.strip_prefix("```") {
            let info = info.trim();
            if info == "sh" || info.starts_with("sh ") {
                cur = Some(Block {
                    kind: info.trim_start_matches("sh").trim().to_string(),
                    text: String::new(),
                    line: i + 1,
                });
            } else {
                let lang = info.split_whitespace().next().unwrap_or("");
                assert!(
                    !["bash", "shell", "console", "zsh", "sh-session"].contains(&lang),
                    "line {}: a ```{lang} block would not be run: mark shell blocks ```sh KIND",
                    i + 1
                );
                // Another language (or none): prose, up to its closing fence.
                in_other = true;
            }
        }
    }
    assert!(cur.is_none(), "unclosed ```sh block");
    out
}

/// The guide's robot paths → the scratch robot.
struct Robot {
    subs: Vec<(String, String)>,
}

impl Robot {
    fn new(scratch: &Path, root: &str) -> Robot {
        let mut subs = Vec::new();
        for (from, sub) in [
            ("/dev/ttyUSB0", "dev/ttyUSB0"),
            ("/dev/ttyACM0", "dev/ttyACM0"),
            ("/etc/fuzzyloc", "etc/fuzzyloc"),
            ("/var/lib/fuzzyloc", "var/lib/fuzzyloc"),
            ("/var/cache/fuzzyloc", "var/cache/fuzzyloc"),
            ("/tmp/fuzzyloc", "tmp/fuzzyloc"),
            ("/run/fuzzyloc", "run/fuzzyloc"),
        ] {
            let to = scratch.join(sub);
            if !sub.starts_with("dev/") {
                std::fs::create_dir_all(&to).expect("scratch dir");
            }
            subs.push((from.to_string(), to.display().to_string()));
        }
        std::fs::create_dir_all(scratch.join("dev")).expect("scratch dev");
        // As the units' RuntimeDirectory= makes it (RuntimeDirectoryMode=0750).
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(
            scratch.join("run/fuzzyloc"),
            std::fs::Permissions::from_mode(0o750),
        )
        .expect("run dir mode");
        subs.push(("robot1".to_string(), root.to_string()));
        Robot { subs }
    }
    fn map(&self, text: &str) -> String {
        let mut t = text.to_string();
        for (a, b) in &self.subs {
            t = t.replace(a, b);
        }
        t
    }
    fn path(&self, guide_path: &str) -> PathBuf {
        PathBuf::from(self.map(guide_path))
    }
}

/// Where the units put iceoryx2's files (their `Environment=`), and every client with them.
const IPC_ENV: &str = fuzzyloc_shm::services::IPC_DIR_ENV;

/// Starts a unit's `ExecStart=` with its `Environment=` as the guide's `systemctl` would.
fn start_unit(name: &str, robot: &Robot, bin_dir: &Path) -> Proc {
    let unit = std::fs::read_to_string(repo().join("scripts").join(format!("{name}.service")))
        .unwrap_or_else(|e| panic!("scripts/{name}.service: {e}"));
    let exec = unit
        .lines()
        .find_map(|l| l.strip_prefix("ExecStart="))
        .unwrap_or_else(|| panic!("{name}.service has no ExecStart="));
    let exec = robot.map(exec);
    let mut words = exec.split_whitespace();
    let program = words.next().expect("ExecStart program");
    let program = program
        .strip_prefix("/usr/local/bin/")
        .unwrap_or_else(|| panic!("{name}.service: ExecStart not in /usr/local/bin: {program}"));
    let mut cmd = Command::new(bin_dir.join(program));
    cmd.args(words).env_remove("FUZZYLOC_ROOT");
    // CacheDirectory=NAME: systemd makes /var/cache/NAME (mode 0755) and passes it.
    if let Some(name) = unit.lines().find_map(|l| l.strip_prefix("CacheDirectory=")) {
        let dir = robot.path(&format!("/var/cache/{name}"));
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o755))
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
        cmd.env("CACHE_DIRECTORY", dir);
    }
    for env in unit.lines().filter_map(|l| l.strip_prefix("Environment=")) {
        // systemd: space-separated K=V assignments.
        for kv in env.split_whitespace() {
            let (k, v) = kv.split_once('=').expect("Environment=K=V …");
            cmd.env(k, robot.map(v));
        }
    }
    Proc::spawn(name, cmd)
}

/// The directory of the binaries the guide's build block names, built (plus the emulator that
/// stands in for the robot).
fn built_binaries(blocks: &[Block]) -> PathBuf {
    let build = blocks
        .iter()
        .find(|b| b.kind == "build")
        .expect("a ```sh build block");
    let mut bins = Vec::new();
    let words: Vec<&str> = build.text.split_whitespace().collect();
    let mut package = None;
    for w in words.windows(2) {
        match w[0] {
            "-p" => package = Some(w[1]),
            "--bin" => bins.push((package.expect("-p before --bin"), w[1])),
            _ => {}
        }
    }
    assert_eq!(bins.len(), 3, "build block: {}", build.text);
    let mut bin_dir = None;
    for (p, b) in bins.iter().chain([&("fuzzyloc-emu", "fuzzyloc-emu")]) {
        let path = workspace_bin(p, b);
        bin_dir = Some(path.parent().unwrap().to_path_buf());
    }
    bin_dir.unwrap()
}

/// The robot: the bench's office scenario on two ptys at the guide's port paths.
fn start_emulator(robot: &Robot, root: &str, bin_dir: &Path, ipc_dir: &Path) -> Proc {
    let lms = robot.path("/dev/ttyUSB0");
    let enc = robot.path("/dev/ttyACM0");
    let mut emu_cmd = Command::new(bin_dir.join("fuzzyloc-emu"));
    emu_cmd
        .env(IPC_ENV, ipc_dir)
        .arg("--scenario")
        .arg(repo().join("hw/scenarios/office.toml"))
        .args(["--root", root, "--duration", "0", "--lms"])
        .arg(&lms)
        .arg("--encoders")
        .arg(&enc);
    let mut emu = Proc::spawn("fuzzyloc-emu", emu_cmd);
    wait_for("the emulator's ptys", || {
        if let Some(s) = emu.try_status() {
            panic!("fuzzyloc-emu exited ({s}): {}", emu.stderr_text());
        }
        (lms.exists() && enc.exists()).then_some(())
    });
    emu
}

/// The guide's commands against the scratch robot: the units started so far and the output
/// of every checked block.
struct Deployment<'a> {
    robot: &'a Robot,
    root: &'a str,
    bin_dir: &'a Path,
    /// The units' iceoryx2 directory.
    ipc_dir: PathBuf,
    /// `PATH` with the built binaries first.
    path_env: String,
    units: Vec<Proc>,
    /// (guide text of the block, its stdout) of every checked block, for the output checks.
    outputs: Vec<(String, String)>,
}

impl Deployment<'_> {
    /// `fuzzyloc` with the robot's root and iceoryx2 directory.
    fn client(&self, args: &[&str]) -> Command {
        let mut c = Command::new(self.bin_dir.join("fuzzyloc"));
        c.args(["--root", self.root])
            .args(args)
            .env(IPC_ENV, &self.ipc_dir);
        c
    }

    /// Runs (or checks) one block of the guide.
    fn run_block(&mut self, b: &Block) {
        match b.kind.as_str() {
            "build" => {}
            "robot" => {
                for l in b.text.lines().filter(|l| !l.trim().is_empty()) {
                    assert!(
                        l.starts_with("sudo "),
                        "docs/deploy.md:{}: a `sh robot` line that is not a sudo command: {l}",
                        b.line
                    );
                }
            }
            k if k.starts_with("unit ") => self.start_unit_block(b, k.trim_start_matches("unit ").trim()),
            "deploy-check" => self.run_checked_block(b),
            other => panic!(
                "docs/deploy.md:{}: ```sh {other}: unknown block kind (deploy-check, unit NAME, robot, build)",
                b.line
            ),
        }
    }

    /// A `sh unit NAME` block: starts the unit; for the daemon, waits until it answers.
    fn start_unit_block(&mut self, b: &Block, name: &str) {
        assert!(
            b.text.contains("systemctl") && b.text.contains(name),
            "docs/deploy.md:{}: unit block for {name} does not start it: {}",
            b.line,
            b.text
        );
        let mut p = start_unit(name, self.robot, self.bin_dir);
        if name == "fuzzylocd" {
            // As after `systemctl start`: wait until it answers (or died).
            wait_for("fuzzylocd to answer `fuzzyloc status`", || {
                if let Some(s) = p.try_status() {
                    panic!("fuzzylocd exited ({s}): {}", p.stderr_text());
                }
                run_with_watchdog(self.client(&["status"]))
                    .status
                    .success()
                    .then_some(())
            });
        }
        self.units.push(p);
    }

    /// A `sh deploy-check` block: runs it with `bash -euo pipefail`; it must succeed.
    fn run_checked_block(&mut self, b: &Block) {
        let script = self.robot.map(&b.text);
        let mut cmd = Command::new("bash");
        cmd.args(["-euo", "pipefail", "-c", &script])
            .current_dir(repo())
            .env("PATH", &self.path_env)
            .env_remove("FUZZYLOC_ROOT")
            // The guide's step 3: every client of the robot gets the units' directory.
            .env(IPC_ENV, &self.ipc_dir);
        let t0 = std::time::Instant::now();
        let o = run_with_watchdog(cmd);
        eprintln!(
            "docs/deploy.md:{}: exit {} in {:.1} s\n{}{}",
            b.line,
            o.status,
            t0.elapsed().as_secs_f64(),
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        );
        let running: Vec<String> = self
            .units
            .iter_mut()
            .map(|u| {
                let st = u.try_status();
                format!("{} {:?}: {}", u.name, st, u.stderr_text())
            })
            .collect();
        assert!(
            o.status.success(),
            "docs/deploy.md:{}: block failed ({}):\n{script}\n--- stdout\n{}\n--- stderr\n{}\n--- units\n{}",
            b.line,
            o.status,
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr),
            running.join("\n")
        );
        self.outputs.push((
            b.text.clone(),
            String::from_utf8_lossy(&o.stdout).into_owned(),
        ));
    }

    /// What the guide says the commands show, and the files it promises.
    fn check_outputs(&self) {
        let out_of = |needle: &str| -> &str {
            &self
                .outputs
                .iter()
                .find(|(text, _)| text.contains(needle))
                .unwrap_or_else(|| panic!("no checked block runs `{needle}`"))
                .1
        };
        let probe: serde_json::Value = serde_json::from_str(
            out_of("probe.log")
                .lines()
                .last()
                .expect("the probe's JSON summary"),
        )
        .expect("the probe prints JSON");
        assert_eq!(probe["scans"], 20, "probe: {probe}");
        assert!(
            probe["odometry_samples"].as_u64() > Some(0),
            "probe without odometry: {probe}"
        );
        let checks = out_of("belief --png");
        assert!(checks.contains("running"), "status: {checks}");
        assert!(
            checks.contains("scan → pose at client"),
            "latency: {checks}"
        );
        let robot = self.robot;
        let (w, h) = png_size(&robot.path("/tmp/fuzzyloc/belief.png"));
        assert!(w > 100 && h > 100, "belief.png {w}×{h}");
        for map in ["/etc/fuzzyloc/map.toml", "/tmp/fuzzyloc/built.toml"] {
            let text = std::fs::read_to_string(robot.path(map)).expect(map);
            let v: toml::Value = toml::from_str(&text).expect(map);
            let walls = v["walls"].as_array().map_or(0, |w| w.len());
            assert!(walls >= 4, "{map}: {walls} walls");
        }
        let eval: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(robot.path("/tmp/fuzzyloc/bug-eval.json")).expect("eval"),
        )
        .expect("eval --json prints JSON");
        assert!(eval.is_object(), "eval: {eval}");

        // What the guide promised exists.
        for f in [
            "/etc/fuzzyloc/map.toml",
            "/tmp/fuzzyloc/belief.png",
            "/tmp/fuzzyloc/built.toml",
            "/tmp/fuzzyloc/bug.log.gz",
            "/tmp/fuzzyloc/bug-eval.json",
        ] {
            let p = robot.path(f);
            let len = std::fs::metadata(&p).map(|m| m.len()).unwrap_or(0);
            assert!(len > 0, "{f} ({}) missing or empty", p.display());
        }
    }

    /// Waits (watchdog only, no timing assertion) until the daemon reports itself localized.
    fn wait_localized(&self) {
        wait_for("the daemon to report localized", || {
            let o = run_with_watchdog(self.client(&["status", "--json"]));
            let v: serde_json::Value = serde_json::from_slice(&o.stdout).ok()?;
            if v["localized"] == serde_json::Value::Bool(true) {
                Some(())
            } else {
                std::thread::sleep(std::time::Duration::from_millis(200));
                None
            }
        });
    }

    /// Stops the units as systemd would (SIGTERM), the last started first; both exit 0.
    fn stop_units(&mut self) {
        for mut u in std::mem::take(&mut self.units).into_iter().rev() {
            u.signal(libc::SIGTERM);
            let st = u
                .wait_timeout(fuzzyloc_e2e::WATCHDOG)
                .unwrap_or_else(|| panic!("{} ignored SIGTERM", u.name));
            assert!(st.success(), "{} exited {st}: {}", u.name, u.stderr_text());
        }
    }
}

#[test]
fn deploy_guide_commands_run_against_the_emulated_robot() {
    let md = std::fs::read_to_string(repo().join("docs/deploy.md")).expect("docs/deploy.md");
    let blocks = sh_blocks(&md);
    assert!(
        blocks.iter().filter(|b| b.kind == "deploy-check").count() >= 8,
        "the guide lost its checked blocks"
    );
    let bin_dir = built_binaries(&blocks);
    let scratch = Scratch::new();
    let root = unique_root("deploy");
    let robot = Robot::new(scratch.path(), &root);
    let ipc_dir = robot.path("/run/fuzzyloc");
    let mut emu = start_emulator(&robot, &root, &bin_dir, &ipc_dir);
    let mut d = Deployment {
        robot: &robot,
        root: &root,
        bin_dir: &bin_dir,
        ipc_dir,
        path_env: format!(
            "{}:{}",
            bin_dir.display(),
            std::env::var("PATH").unwrap_or_default()
        ),
        units: Vec::new(),
        outputs: Vec::new(),
    };
    for b in &blocks {
        d.run_block(b);
    }
    d.check_outputs();
    assert_eq!(d.units.len(), 2, "both units started");

    // The guide's last pose was a guess (the robot drives on): the daemon drops it or confirms
    // it, and localizes on the imported map either way.
    d.wait_localized();
    d.stop_units();
    emu.signal(libc::SIGTERM);
    let _ = emu.wait_timeout(fuzzyloc_e2e::WATCHDOG);
    // The daemon wrote the last localized pose to the state file the guide's config names.
    let state = robot.path("/var/lib/fuzzyloc/pose.toml");
    assert!(state.exists(), "no state file at {}", state.display());
}

#[test]
fn sh_blocks_are_found_with_their_kind() {
    let md = "text\n```sh deploy-check\nls\n```\n```\nfuzzyloc status\n```\n```toml\nx = 1\n```\n```sh robot\nsudo a\n```\n";
    let b = sh_blocks(md);
    assert_eq!(b.len(), 2);
    assert_eq!(b[0].kind, "deploy-check");
    assert_eq!(b[0].text, "ls\n");
    assert_eq!(b[1].kind, "robot");
}

#[test]
#[should_panic(expected = "would not be run")]
fn bash_blocks_are_refused() {
    sh_blocks("```bash\nfuzzyloc status\n```\n");
}
