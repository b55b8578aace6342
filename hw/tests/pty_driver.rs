//! The LMS driver over a real pseudo-terminal pair: a scripted peer thread on the master plays
//! the LMS (power-on telegram at 9600, answers, baud switch to 500000, continuous 0xB0 scans) and
//! the driver opens the slave path through the crate's serial layer, exactly like the hw process.
//! The peer reads the rate the driver set on the slave from the master (termios2), and ignores
//! bytes (and stays silent) while the rates differ, like a real UART would garble them.

mod lms_pty;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::time::{Duration, Instant};

use fuzzyloc_codecs::sick::protocol::{Baud, Units, Variant};
use fuzzyloc_codecs::sick::session::{Session, SessionConfig, SessionEvent, SessionState};
use fuzzyloc_hw::driver::LmsDriver;
use fuzzyloc_hw::serial::{SerialLink, SerialOptions};
use lms_pty::{openpty_raw, write_fd, FakeLms, PtyLms};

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
            let mut peer = PtyLms::new(FakeLms::new(Units::Centimetres), Duration::from_millis(15));
            go_rx.recv().unwrap();
            let mut b = Vec::new();
            peer.lms.power_on(&mut b);
            write_fd(&master, &b);
            peer.serve(&master, &stop, &sent);
            peer.lms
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
