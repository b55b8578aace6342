//! The `fuzzyloc-hw run` process end to end over two pseudo-terminals: a scripted LMS peer and a
//! scripted ros_arduino_bridge peer. The test subscribes over iceoryx2 and checks that the scans
//! published equal what the LMS peer sent, that odometry integrates the peer's encoder counts,
//! that the 1 Hz status counts, and that SIGTERM stops the process cleanly (it leaves continuous
//! mode on its way out).

mod lms_pty;

use std::io::Read;
use std::os::fd::OwnedFd;
use std::path::Path;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use fuzzyloc_codecs::sick::protocol::{Command as LmsCommand, OperatingMode, Units, Variant};
use fuzzyloc_shm::iceoryx2::prelude::Node;
use fuzzyloc_shm::services::{self, Ipc, Root, TopicSubscriber};
use fuzzyloc_shm::{HwStatus, LaserScan, OdometrySample};
use lms_pty::{openpty_raw, read_fd, write_fd, FakeLms, PtyLms};

/// The tests of this file run one at a time. Pseudo-terminal numbers are reused as soon as
/// both ends close, and the replug test closes and reopens its device while the other test's
/// process holds raw /dev/pts paths: run concurrently, one test once received the other's
/// scans (and on a loaded 2-core machine the two processes starved each other's peers).
static SERIAL: Mutex<()> = Mutex::new(());

fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    // A failed test poisons the lock; the next one still runs alone.
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// The scripted LMS peer on `master`: answers the process's telegrams at the baud rate it has
/// set, streams a 180°/1° scan every 20 ms while in continuous mode (recording each into
/// `sent`), and after `stop` serves until the process has left continuous mode (at most 10 s).
fn spawn_lms_peer(
    master: OwnedFd,
    slave: OwnedFd,
    stop: Arc<AtomicBool>,
    sent: Arc<Mutex<Vec<Vec<u16>>>>,
) -> JoinHandle<FakeLms> {
    std::thread::spawn(move || {
        let _keep = slave;
        let mut lms = FakeLms::new(Units::Millimetres);
        lms.variant = Variant::A180_R100;
        let mut peer = PtyLms::new(lms, Duration::from_millis(20));
        peer.serve(&master, &stop, &sent);
        peer.lms
    })
}

/// The scripted ros_arduino_bridge peer on `master`: answers each `e` with encoder counts that
/// grow by 40 (left) and 60 (right) ticks per poll, anything else with `Invalid Command`,
/// until `stop`. Returns the number of polls answered.
fn spawn_encoder_peer(master: OwnedFd, slave: OwnedFd, stop: Arc<AtomicBool>) -> JoinHandle<u32> {
    std::thread::spawn(move || {
        let _keep = slave;
        let (mut l, mut r, mut polls) = (1000i64, -500i64, 0u32);
        let mut buf = [0u8; 256];
        let mut line = Vec::new();
        while !stop.load(Ordering::Relaxed) {
            let n = read_fd(&master, 5, &mut buf);
            for &b in &buf[..n] {
                if b != b'\r' {
                    line.push(b);
                    continue;
                }
                if line == b"e" {
                    write_fd(&master, format!("{l} {r}\r\n").as_bytes());
                    l += 40; // 4 cm per poll at 1000 ticks/m
                    r += 60;
                    polls += 1;
                } else {
                    write_fd(&master, b"Invalid Command\r\n");
                }
                line.clear();
            }
        }
        polls
    })
}

/// `fuzzyloc-hw run` under `root_name` with the LMS at `lms_path` (180°/1°, mm, 38400 baud)
/// and ros_arduino_bridge odometry at `enc_path`, printing its status as JSON.
fn spawn_hw_run(root_name: &str, lms_path: &Path, enc_path: &Path) -> Child {
    Command::new(env!("CARGO_BIN_EXE_fuzzyloc-hw"))
        .args(["run", "--root", root_name, "--laser-port"])
        .arg(lms_path)
        .args([
            "--laser-bauds",
            "9600,38400",
            "--laser-baud",
            "38400",
            "--variant",
            "180/1",
        ])
        .args(["--units", "mm", "--odometry", "arduino", "--odometry-port"])
        .arg(enc_path)
        .args([
            "--ticks-per-m",
            "1000",
            "--track-width",
            "0.5",
            "--poll-hz",
            "20",
            "--json",
        ])
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn fuzzyloc-hw")
}

/// What the test's subscribers received from the process.
#[derive(Default)]
struct Received {
    scans: Vec<LaserScan>,
    last_odo: Option<OdometrySample>,
    last_status: Option<HwStatus>,
}

/// The test's subscribers to the process's scans, odometry and status.
struct Subscribers {
    scans: TopicSubscriber<LaserScan>,
    odo: TopicSubscriber<OdometrySample>,
    status: TopicSubscriber<HwStatus>,
    _node: Node<Ipc>,
}

impl Subscribers {
    fn new(root: &Root) -> Self {
        let node = services::create_node("h3-proc-test").unwrap();
        let scans = services::scan(&node, root)
            .unwrap()
            .subscriber(None)
            .unwrap();
        let odo = services::odometry(&node, root)
            .unwrap()
            .subscriber(None)
            .unwrap();
        let status = services::hw_status(&node, root)
            .unwrap()
            .subscriber(None)
            .unwrap();
        Self {
            scans,
            odo,
            status,
            _node: node,
        }
    }

    /// Collects until 40 scans and a status have arrived (at most 30 s).
    fn receive(&self) -> Received {
        let deadline = Instant::now() + Duration::from_secs(30);
        let mut got = Received::default();
        while Instant::now() < deadline && (got.scans.len() < 40 || got.last_status.is_none()) {
            while let Some(s) = self.scans.subscriber.receive().unwrap() {
                got.scans.push(*s);
            }
            while let Some(o) = self.odo.subscriber.receive().unwrap() {
                got.last_odo = Some(*o);
            }
            while let Some(s) = self.status.subscriber.receive().unwrap() {
                got.last_status = Some(*s);
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        got
    }
}

/// Sends SIGTERM to `child` and waits for it (at most 10 s); its exit status, stdout, stderr.
fn terminate(mut child: Child) -> (ExitStatus, String, String) {
    // SAFETY: signalling our own child process.
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let t_kill = Instant::now();
    let exit = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(
            t_kill.elapsed() < Duration::from_secs(10),
            "fuzzyloc-hw did not stop on SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut stderr = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut stderr)
        .unwrap();
    let mut stdout = String::new();
    child
        .stdout
        .take()
        .unwrap()
        .read_to_string(&mut stdout)
        .unwrap();
    (exit, stdout, stderr)
}

/// The published scans equal what the peer sent (by sequence number), in increasing order.
fn assert_scans_are_the_peers(got_scans: &[LaserScan], sent: &[Vec<u16>], stderr: &str) {
    assert!(
        got_scans.len() >= 40,
        "{} scans; stderr:\n{stderr}",
        got_scans.len()
    );
    for s in got_scans {
        let k = s.seq as usize - 1;
        assert_eq!(s.n_ranges, 181);
        for (i, r) in s.ranges().iter().enumerate() {
            assert!(
                (r - sent[k][i] as f32 / 1000.0).abs() < 1e-6,
                "scan {k} beam {i}"
            );
        }
        assert!((s.increment_rad - 1f64.to_radians()).abs() < 1e-12);
        assert!((s.max_range_m - 8.182).abs() < 1e-4);
    }
    assert!(got_scans
        .windows(2)
        .all(|w| w[1].seq > w[0].seq && w[1].stamp_ns > w[0].stamp_ns));
}

#[test]
fn hw_process_publishes_peer_scans_and_odometry_and_stops_on_sigterm() {
    let _alone = one_at_a_time();
    let (lms_master, lms_slave, lms_path) = openpty_raw();
    let (enc_master, enc_slave, enc_path) = openpty_raw();
    let stop = Arc::new(AtomicBool::new(false));
    let sent: Arc<Mutex<Vec<Vec<u16>>>> = Arc::default();
    let lms_peer = spawn_lms_peer(lms_master, lms_slave, stop.clone(), sent.clone());
    let enc_peer = spawn_encoder_peer(enc_master, enc_slave, stop.clone());

    let root_name = format!("h3-proc-{}", std::process::id());
    let root = Root::new(&root_name).unwrap();
    let subscribers = Subscribers::new(&root);
    let child = spawn_hw_run(&root_name, &lms_path, &enc_path);
    let got = subscribers.receive();
    let (exit, stdout, stderr) = terminate(child);
    stop.store(true, Ordering::Relaxed);
    let lms = lms_peer.join().unwrap();
    let polls = enc_peer.join().unwrap();

    assert!(exit.success(), "exit {exit:?}; stderr:\n{stderr}");
    assert_scans_are_the_peers(&got.scans, &sent.lock().unwrap(), &stderr);
    assert_eq!(lms.baud.bits_per_s(), 38400);
    assert!(!lms.streaming, "SIGTERM must leave continuous mode");
    assert!(matches!(
        lms.commands.last(),
        Some(LmsCommand::SwitchMode(OperatingMode::RequestOnly))
    ));
    // Odometry: cumulative wheel travel matches the counts the peer served (first reply is the
    // baseline; the process may have published fewer samples than polls answered).
    let o = got.last_odo.expect("odometry published");
    assert!(polls >= 3 && o.seq >= 2, "polls {polls}, seq {}", o.seq);
    assert!((o.left_m - 0.04 * o.seq as f64).abs() < 1e-9, "{o:?}");
    assert!((o.right_m - 0.06 * o.seq as f64).abs() < 1e-9, "{o:?}");
    let st = got.last_status.expect("hw status published");
    assert!(
        st.telegrams > 0 && st.scans_published > 0 && st.crc_errors == 0,
        "{st:?}"
    );
    assert!(
        stdout
            .lines()
            .next()
            .is_some_and(|l| l.contains("\"scans_published\"")),
        "{stdout}"
    );
}

/// USB-serial unplug: the device (pty) disappears and a new one appears at the same path.
#[test]
fn hw_process_reconnects_after_the_device_comes_back() {
    let _alone = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("lms0");
    let (m1, s1, p1) = openpty_raw();
    std::os::unix::fs::symlink(&p1, &link).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let unplugged = Arc::new(AtomicBool::new(false));
    let scans_after_replug = Arc::new(std::sync::atomic::AtomicU64::new(0));
    let peer = {
        let (stop, unplugged, after) =
            (stop.clone(), unplugged.clone(), scans_after_replug.clone());
        let link = link.clone();
        std::thread::spawn(move || {
            let mut peer = PtyLms::new(FakeLms::new(Units::Millimetres), Duration::from_millis(20));
            let mut dev = Some((m1, s1));
            let mut replugged = false;
            let t0 = Instant::now();
            while !stop.load(Ordering::Relaxed) {
                if !replugged && peer.lms.scans_sent >= 20 && dev.is_some() {
                    drop(dev.take()); // unplug: both ends closed, the process sees a hangup
                    std::fs::remove_file(&link).unwrap();
                    unplugged.store(true, Ordering::Relaxed);
                    std::thread::sleep(Duration::from_millis(1200));
                    let (m, s, p) = openpty_raw();
                    std::os::unix::fs::symlink(&p, &link).unwrap();
                    dev = Some((m, s));
                    replugged = true;
                    peer.lms.streaming = false; // the adapter lost what was in flight
                }
                let Some((m, _)) = &dev else { continue };
                if peer.step(m).is_some() && replugged {
                    after.fetch_add(1, Ordering::Relaxed);
                }
                assert!(t0.elapsed() < Duration::from_secs(40), "peer ran too long");
            }
        })
    };
    let root_name = format!("h3-replug-{}", std::process::id());
    let root = Root::new(&root_name).unwrap();
    let node = services::create_node("h3-replug-test").unwrap();
    let scans = services::scan(&node, &root)
        .unwrap()
        .subscriber(None)
        .unwrap();
    let status = services::hw_status(&node, &root)
        .unwrap()
        .subscriber(None)
        .unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_fuzzyloc-hw"))
        .args(["run", "--root", &root_name, "--laser-port"])
        .arg(&link)
        .args([
            "--laser-bauds",
            "9600,38400",
            "--laser-baud",
            "38400",
            "--variant",
            "180/1",
        ])
        .env("RUST_LOG", "info")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut seqs = Vec::new();
    let mut reconnects = 0;
    while Instant::now() < deadline
        && (scans_after_replug.load(Ordering::Relaxed) < 20 || reconnects == 0)
    {
        while let Some(s) = scans.subscriber.receive().unwrap() {
            seqs.push(s.seq);
        }
        while let Some(s) = status.subscriber.receive().unwrap() {
            reconnects = s.reconnects;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    // SAFETY: signalling our own child.
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let exit = child.wait().unwrap();
    let mut stderr = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut stderr)
        .unwrap();
    stop.store(true, Ordering::Relaxed);
    peer.join().unwrap();
    assert!(unplugged.load(Ordering::Relaxed));
    assert!(exit.success(), "{exit:?}\n{stderr}");
    assert!(reconnects >= 1, "no reconnect counted; stderr:\n{stderr}");
    assert!(
        scans_after_replug.load(Ordering::Relaxed) >= 20,
        "stderr:\n{stderr}"
    );
    // Publishing went on after the replug, with the same increasing sequence.
    assert!(
        seqs.len() >= 35 && seqs.windows(2).all(|w| w[1] > w[0]),
        "{seqs:?}"
    );
    assert!(
        stderr.contains("disconnected") || stderr.contains("device"),
        "{stderr}"
    );
}
