//! The LMS driver over a real pseudo-terminal pair: a scripted peer thread on the master plays
//! the LMS (power-on telegram at 9600, answers, baud switch to 500000, continuous 0xB0 scans) and
//! the driver opens the slave path through the crate's serial layer, exactly like the hw process.
//! The peer reads the rate the driver set on the slave from the master (termios2), and ignores
//! bytes (and stays silent) while the rates differ, like a real UART would garble them.

mod sick_common;

use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::time::{Duration, Instant};

use fuzzyloc_hw::serial::{SerialLink, SerialOptions};
use fuzzyloc_hw::sick::driver::LmsDriver;
use fuzzyloc_hw::sick::protocol::{Baud, Units, Variant};
use fuzzyloc_hw::sick::session::{Session, SessionConfig, SessionEvent, SessionState};
use sick_common::FakeLms;

fn openpty_raw() -> (OwnedFd, OwnedFd, PathBuf) {
    let mut master = -1;
    let mut slave = -1;
    // SAFETY: plain libc calls on fds we own; termios is fully written by tcgetattr first.
    unsafe {
        assert_eq!(
            libc::openpty(
                &mut master,
                &mut slave,
                std::ptr::null_mut(),
                std::ptr::null(),
                std::ptr::null()
            ),
            0,
            "openpty: {}",
            std::io::Error::last_os_error()
        );
        let mut t: libc::termios = std::mem::zeroed();
        assert_eq!(libc::tcgetattr(slave, &mut t), 0);
        libc::cfmakeraw(&mut t);
        assert_eq!(libc::tcsetattr(slave, libc::TCSANOW, &t), 0);
        let name = std::ffi::CStr::from_ptr(libc::ttyname(slave))
            .to_string_lossy()
            .into_owned();
        (
            OwnedFd::from_raw_fd(master),
            OwnedFd::from_raw_fd(slave),
            PathBuf::from(name),
        )
    }
}

/// The rate the slave side is set to, read through the master.
fn master_speed(fd: &OwnedFd) -> u32 {
    // SAFETY: TCGETS2 fills a termios2 we own.
    unsafe {
        let mut t: libc::termios2 = std::mem::zeroed();
        if libc::ioctl(fd.as_raw_fd(), libc::TCGETS2, &mut t) != 0 {
            return 0;
        }
        t.c_ospeed
    }
}

fn write_fd(fd: &OwnedFd, mut b: &[u8]) {
    while !b.is_empty() {
        // SAFETY: writing from a live slice to an fd we own.
        let n = unsafe { libc::write(fd.as_raw_fd(), b.as_ptr().cast(), b.len()) };
        assert!(
            n > 0,
            "write to master: {}",
            std::io::Error::last_os_error()
        );
        b = &b[n as usize..];
    }
}

fn read_fd(fd: &OwnedFd, timeout_ms: i32, buf: &mut [u8]) -> usize {
    let mut p = libc::pollfd {
        fd: fd.as_raw_fd(),
        events: libc::POLLIN,
        revents: 0,
    };
    // SAFETY: poll and read on an fd we own into a live buffer.
    unsafe {
        if libc::poll(&mut p, 1, timeout_ms) <= 0 || p.revents & libc::POLLIN == 0 {
            return 0;
        }
        let n = libc::read(fd.as_raw_fd(), buf.as_mut_ptr().cast(), buf.len());
        n.max(0) as usize
    }
}

fn now_ns() -> u64 {
    fuzzyloc_shm::now_ns()
}

#[test]
fn driver_initialises_from_power_up_to_500k_continuous_and_delivers_the_peer_scans() {
    let (master, slave_keepalive, slave_path) = openpty_raw();
    let stop = Arc::new(AtomicBool::new(false));
    let sent: Arc<Mutex<Vec<Vec<u16>>>> = Arc::default();
    let (go_tx, go_rx) = mpsc::channel::<()>();
    let peer = {
        let stop = stop.clone();
        let sent = sent.clone();
        std::thread::spawn(move || {
            let _keep = slave_keepalive; // master reads would fail with EIO if no slave were open
            let mut lms = FakeLms::new(Units::Centimetres);
            go_rx.recv().unwrap();
            let mut b = Vec::new();
            lms.power_on(&mut b);
            write_fd(&master, &b);
            let mut buf = [0u8; 2048];
            let mut next_scan = Instant::now();
            let mut stopping_since = None;
            loop {
                if stop.load(Ordering::Relaxed) {
                    // Serve until the host's last command (leave continuous mode) is read, not
                    // for a fixed moment: the test asserts it arrived. A watchdog bounds it.
                    let since = *stopping_since.get_or_insert_with(Instant::now);
                    if !lms.streaming || since.elapsed() > Duration::from_secs(10) {
                        break;
                    }
                }
                let n = read_fd(&master, 2, &mut buf);
                let host = master_speed(&master);
                if n > 0 && host == lms.baud.bits_per_s() {
                    for (baud, bytes) in lms.receive(&buf[..n]) {
                        assert_eq!(
                            baud.bits_per_s(),
                            host,
                            "replies go out at the current rate"
                        );
                        write_fd(&master, &bytes);
                    }
                }
                if lms.streaming && Instant::now() >= next_scan {
                    next_scan += Duration::from_millis(15);
                    if host == lms.baud.bits_per_s() {
                        let mut f = Vec::new();
                        let v = lms.scan(&mut f);
                        sent.lock().unwrap().push(v);
                        write_fd(&master, &f);
                    }
                }
            }
            lms
        })
    };

    let cfg = SessionConfig {
        bauds: vec![Baud::B9600, Baud::B38400, Baud::B500000],
        target_baud: Baud::B500000,
        variant: Variant::A180_R50,
        units: Units::Millimetres,
        power_up_wait_ms: 5000,
        ..SessionConfig::default()
    };
    let link = SerialLink::open(
        &slave_path,
        SerialOptions {
            baud: 9600,
            ..Default::default()
        },
    )
    .expect("open the pty slave like a serial port");
    // A second open of the same path must be refused (exclusive), with a useful message.
    let busy = SerialLink::open(&slave_path, SerialOptions::default()).unwrap_err();
    let msg = busy.to_string();
    assert!(msg.contains("busy"), "{msg}");
    assert!(
        msg.contains(&format!("pid {} (", std::process::id())),
        "holder named: {msg}"
    );

    let mut drv = LmsDriver::new(Session::new(cfg), link, now_ns);
    let mut scans = Vec::new();
    let mut events = Vec::new();
    drv.poll(
        Duration::from_millis(1),
        &mut |s| {
            scans.push(s);
            None
        },
        &mut |e| events.push(e.clone()),
    )
    .unwrap();
    go_tx.send(()).unwrap();
    let deadline = Instant::now() + Duration::from_secs(20);
    while scans.len() < 25 && Instant::now() < deadline {
        drv.poll(
            Duration::from_millis(20),
            &mut |s| {
                scans.push(s);
                None
            },
            &mut |e| events.push(e.clone()),
        )
        .unwrap();
    }
    drv.stop().unwrap();
    stop.store(true, Ordering::Relaxed);
    let lms = peer.join().unwrap();

    assert!(
        events.contains(&SessionEvent::PowerOn {
            text: "LMS200;301063;V02.10".into()
        }),
        "{events:#?}"
    );
    assert!(
        events.contains(&SessionEvent::BaudSwitched { baud: 500_000 }),
        "{events:#?}"
    );
    assert_eq!(drv.session().baud(), Baud::B500000);
    assert_eq!(lms.baud, Baud::B500000);
    assert_eq!(lms.variant, Variant::A180_R50);
    assert_eq!(lms.config.units(), Some(Units::Millimetres));
    assert!(!lms.streaming, "stop() leaves continuous mode");
    assert_eq!(drv.session().state(), SessionState::Idle);
    assert!(
        scans.len() >= 25,
        "only {} scans; events {events:#?}",
        scans.len()
    );
    let sent = sent.lock().unwrap();
    for (k, s) in scans.iter().enumerate() {
        assert_eq!(s.seq, k as u64);
        assert_eq!(s.raw, sent[k], "scan {k} differs from what the peer sent");
        assert_eq!(s.ranges_m.len(), 361);
        assert!((s.ranges_m[7] - sent[k][7] as f32 / 1000.0).abs() < 1e-6);
    }
    // Stamps are monotonic and precede the delivery.
    assert!(scans.windows(2).all(|w| w[0].stamp_ns < w[1].stamp_ns));
    assert!(scans.last().unwrap().stamp_ns < now_ns());
    assert_eq!(drv.session().counters().crc_errors, 0);
}
