//! The emulated encoder bridges against the hw odometry sources (`arduino::ArduinoSource`,
//! `rflex::RflexSource`), in virtual time: the odometry the host computes equals the
//! emulator's ticks converted.

use fuzzyloc_codecs::arduino::{self, ArduinoConfig, ArduinoSource, Request};
use fuzzyloc_codecs::odometry::{Motion, OdometrySource};
use fuzzyloc_codecs::rflex::{RflexConfig, RflexSource, ATRVJR_TICKS_PER_M, ATRVJR_TICKS_PER_RAD};
use fuzzyloc_core::map;
use fuzzyloc_emu::bridges::{ArduinoEmulator, RflexEmulator};
use fuzzyloc_emu::faults::FaultConfig;
use fuzzyloc_sim::{EncoderConfig, LaserConfig, PathConfig, SimConfig, Simulation, World};

const MS: u64 = 1_000_000;

fn sim() -> Simulation {
    let world = World::new(map::builtin("office").unwrap());
    // Short legs and turns, so both translation and rotation change.
    let path = PathConfig {
        start: [1.0, 4.0, 0.0],
        waypoints: vec![[2.0, 4.0], [2.0, 4.6], [1.0, 4.6], [1.0, 4.0]],
        speed_m_s: 0.5,
        turn_rate_deg_s: 60.0,
        looped: true,
    };
    Simulation::new(
        world,
        SimConfig {
            seed: 3,
            step_ns: MS,
            path,
            encoders: EncoderConfig::default(),
            laser: LaserConfig::default(),
        },
    )
}

#[test]
fn rflex_reports_at_the_requested_period_and_odometry_equals_the_ticks_converted() {
    let mut sim = sim();
    let mut emu = RflexEmulator::new(
        ATRVJR_TICKS_PER_M,
        ATRVJR_TICKS_PER_RAD,
        FaultConfig::default(),
        1,
    );
    let cfg = RflexConfig::default();
    let mut src = RflexSource::new(cfg);
    src.start(0);
    let (mut samples, mut reports) = (Vec::new(), Vec::new());
    let mut out = Vec::new();
    for k in 0..10_000u64 {
        let now = k * MS;
        sim.advance_to(now);
        src.tick(now);
        while let Some(w) = src.poll_write() {
            emu.on_host_bytes(now, &w, Some(115_200));
        }
        out.clear();
        let before = emu.stats().reports_sent;
        emu.poll(now, &sim, Some(115_200), &mut out);
        if emu.stats().reports_sent != before {
            reports.push(emu.last_reported.unwrap());
        }
        if !out.is_empty() {
            src.handle_bytes(now, &out);
        }
        while let Some(s) = src.poll_sample() {
            samples.push(s);
        }
    }
    // Period 100000 (µs) → 10 Hz, both axes.
    assert_eq!(emu.report_period_ns(), 100 * MS);
    assert!(
        (98..=100).contains(&reports.len()),
        "{} report pairs in 10 s",
        reports.len()
    );
    assert_eq!(samples.len(), reports.len() - 1);
    let (mut trans, mut rot) = (0.0, 0.0);
    for (k, s) in samples.iter().enumerate() {
        let Motion::TranslationRotation {
            translation_m,
            rotation_rad,
        } = s.motion
        else {
            panic!("{s:?}")
        };
        let dt = (reports[k + 1][0] - reports[k][0]) as f64 / ATRVJR_TICKS_PER_M;
        let dr = (reports[k + 1][1] - reports[k][1]) as f64 / ATRVJR_TICKS_PER_RAD;
        assert!(
            (translation_m - dt).abs() < 1e-12 && (rotation_rad - dr).abs() < 1e-12,
            "sample {k}"
        );
        trans += translation_m;
        rot += rotation_rad;
    }
    // And the totals are the simulated wheels (unreliable, but close to the truth: 10 s of a
    // 12.4 s loop of 3.2 m with four 90° turns at 60°/s).
    let (t, r) = sim
        .encoders()
        .rflex_counts(ATRVJR_TICKS_PER_M, ATRVJR_TICKS_PER_RAD);
    assert!(
        (trans - (reports.last().unwrap()[0] - reports[0][0]) as f64 / ATRVJR_TICKS_PER_M).abs()
            < 1e-9
    );
    assert!(t > 0 && r > 0, "{t} {r}");
    assert!(trans > 2.0 && trans < 4.0, "{trans} m");
    assert!(rot > 3.0 && rot < 7.0, "{rot} rad");
}

#[test]
fn arduino_answers_like_the_firmware_and_odometry_equals_the_ticks_converted() {
    let mut sim = sim();
    let mut emu = ArduinoEmulator::new(FaultConfig::default(), 1);
    let tpm = EncoderConfig::default().ticks_per_m;
    let mut src = ArduinoSource::new(ArduinoConfig {
        ticks_per_m: tpm,
        ..ArduinoConfig::default()
    });
    src.start(0);
    let (mut samples, mut replies) = (Vec::new(), Vec::new());
    let mut out = Vec::new();
    for k in 0..5_000u64 {
        let now = k * MS;
        sim.advance_to(now);
        src.tick(now);
        while let Some(w) = src.poll_write() {
            let before = emu.stats().reports_sent;
            emu.on_host_bytes(now, &w, Some(57_600), &mut sim);
            if emu.stats().reports_sent != before {
                replies.push(emu.last_reported.unwrap());
            }
        }
        out.clear();
        emu.poll(now, Some(57_600), &mut out);
        if !out.is_empty() {
            src.handle_bytes(now, &out);
        }
        while let Some(s) = src.poll_sample() {
            samples.push(s);
        }
    }
    assert!(
        replies.len() >= 49,
        "{} polls in 5 s at 10 Hz",
        replies.len()
    );
    assert_eq!(samples.len(), replies.len() - 1);
    for (k, s) in samples.iter().enumerate() {
        let Motion::Wheels { left_m, right_m } = s.motion else {
            panic!()
        };
        assert_eq!(left_m, (replies[k + 1][0] - replies[k][0]) as f64 / tpm);
        assert_eq!(right_m, (replies[k + 1][1] - replies[k][1]) as f64 / tpm);
    }
    assert_eq!(src.counters().bad_replies, 0);

    // The other commands, decoded with the codec.
    let now = 5_000 * MS;
    let ask = |emu: &mut ArduinoEmulator, sim: &mut Simulation, req: &[u8], baud: u32| {
        emu.on_host_bytes(now, req, Some(baud), sim);
        let mut out = Vec::new();
        emu.poll(now + 50 * MS, Some(baud), &mut out);
        out
    };
    assert_eq!(ask(&mut emu, &mut sim, b"b\r", 57_600), b"57600\r\n");
    let mut m = Vec::new();
    arduino::encode_request(
        &Request::MotorSpeeds {
            left: 20,
            right: -20,
        },
        &mut m,
    );
    assert_eq!(ask(&mut emu, &mut sim, &m, 57_600), b"OK\r\n");
    assert_eq!(
        ask(&mut emu, &mut sim, b"z\r", 57_600),
        b"Invalid Command\r\n"
    );
    assert_eq!(ask(&mut emu, &mut sim, b"r\r", 57_600), b"OK\r\n");
    assert_eq!(
        ask(&mut emu, &mut sim, b"e\r", 57_600),
        b"0 0\r\n",
        "counts restart at 0 after r"
    );
    // A host at the wrong speed gets garbage back, never a valid reply.
    let g = ask(&mut emu, &mut sim, b"e\r", 9600);
    assert_ne!(g, b"0 0\r\n");
    assert_eq!(
        emu.stats().reports_sent,
        replies.len() as u64 + 1,
        "the garbled e was not understood"
    );
}
