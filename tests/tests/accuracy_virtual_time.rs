//! The localizer's accuracy guards, in virtual time: the bench's office and basement scenarios
//! (hw/scenarios/) simulated by `fuzzyloc-sim` — the same simulation the emulator plays, and what
//! `fuzzyloc-emu --export-carmen` writes — and fed straight to `fuzzyloc_core::Localizer` by
//! `fuzzyloc eval`'s library (`fuzzyloc_cli::offline::eval`: global start, the log's odometry).
//! No process, pty or clock is involved, so the numbers are the same on every machine and every
//! run, and the bounds sit at about 1.1× the measured values: a change that costs accuracy
//! fails here, whatever the load. The end-to-end bench test (bench_office.rs) checks only the
//! plumbing.
//!
//! The bounds are the worst value over the seeds listed, times about 1.1 (the truth-in-box
//! ratio: its misses times 1.1). When a change of the algorithm moves them, re-measure with
//! `cargo test -p fuzzyloc-e2e --test accuracy_virtual_time -- --nocapture` and update the
//! table; a bound may only become looser with a reason in the commit.

use fuzzyloc_carmen::{CarmenLog, ReadConfig};
use fuzzyloc_cli::offline::eval::{evaluate, EvalConfig, Evaluation, Mode};
use fuzzyloc_core::localizer::{Localizer, LocalizerConfig};
use fuzzyloc_sim::export::{simulate_run, to_carmen, RunSampling};
use fuzzyloc_sim::scenario::Scenario;
use fuzzyloc_sim::Simulation;

const OFFICE: &str = include_str!("../../hw/scenarios/office.toml");
const BASEMENT: &str = include_str!("../../hw/scenarios/basement.toml");

/// The line rate the bench's hw process switches the LMS to (run.rs `hw_args`): it sets the
/// scan rate, hence how many scans the localizer sees per metre.
const BENCH_LMS_BAUD: u32 = 500_000;

/// Upper bounds (lower for the truth-in-box ratio) of one scenario's guard.
#[derive(Debug)]
struct Bounds {
    scans: usize,
    converged_after_scans: f64,
    converged_after_m: f64,
    position_m: [f64; 3],
    heading_deg: [f64; 3],
    min_truth_in_box: f64,
}

/// The whole scenario (its own duration) simulated with `seed`, then localized from global
/// ignorance and scored against the simulation's truth.
fn localize(scenario_text: &str, name: &str, seed: u64) -> Evaluation {
    let mut s = Scenario::from_toml_str(scenario_text, name).expect("scenario parses");
    s.seed = seed;
    let mut sim = Simulation::new(s.world().expect("world"), s.sim_config());
    let sampling = RunSampling {
        variant: s.laser.variant().expect("LMS variant"),
        unit: s.laser.units,
        measuring_mode: s.laser.measuring_mode,
        baud: BENCH_LMS_BAUD,
        duration_s: s.duration_s,
    };
    let records = simulate_run(&mut sim, sampling);
    // Through the CARMEN text, as `--export-carmen | fuzzyloc eval` would: the guard covers the
    // writer and reader the offline tools use.
    let text = to_carmen(&records, &s.laser.mount_pose());
    let log = CarmenLog::from_text_bytes(text.as_bytes(), &ReadConfig::default());
    assert!(log.bad_lines.is_empty(), "{name}: {:?}", log.bad_lines);
    assert_eq!(
        log.scans.len(),
        records.len(),
        "{name}: every scan read back"
    );
    // The daemon's configuration in the bench: the scenario's map and mount, defaults otherwise.
    let cfg = LocalizerConfig::new(log.laser_mount);
    let mut loc = Localizer::new(s.map().expect("map"), cfg).expect("localizer");
    let eval = EvalConfig {
        mode: Mode::Global,
        starts: 1,
        window_m: f64::INFINITY,
        ..EvalConfig::default()
    };
    let idx: Vec<usize> = (0..log.scans.len()).collect();
    evaluate(&log, &idx, &mut loc, &eval, &mut || {})
}

/// The evaluation without its wall-clock part (cycle times), for comparing two runs.
fn without_clock(ev: &Evaluation) -> Evaluation {
    let mut e = ev.clone();
    e.cycle_ms = None;
    for r in &mut e.runs {
        for s in &mut r.series {
            s.cycle_ms = 0.0;
        }
    }
    e
}

/// Asserts one seed's evaluation against the bounds and returns its report line.
fn check(name: &str, seed: u64, ev: &Evaluation, b: &Bounds) -> String {
    let j = ev.to_json();
    let line = format!(
        "{name} seed {seed}: scans {} converged after {} scans / {} m, position {} m, \
         heading {} deg, truth in box {}, confident wrong {}, odometry rejected {}",
        j["scans"],
        j["converged_after_scans"],
        j["converged_after_m"],
        j["position_error_m"],
        j["heading_error_deg"],
        j["truth_in_box_ratio"],
        j["confident_wrong_scans"],
        j["odometry_rejected"],
    );
    // The scan count depends only on the duration and the line rate, not on the seed.
    assert_eq!(ev.scans, b.scans, "{line}");
    assert_eq!(ev.global_success_ratio, Some(1.0), "{line}");
    assert_eq!(ev.confident_wrong_scans, 0, "{line}");
    assert_eq!(ev.odometry_rejected, 0, "{line}");
    let conv = ev.converged_after_scans.expect("converged");
    assert!(conv <= b.converged_after_scans, "{line}");
    let conv_m = ev.converged_after_m.expect("converged");
    assert!(conv_m <= b.converged_after_m, "{line}");
    let p = ev.position_error_m.expect("converged");
    let h = ev.heading_error_deg.expect("converged");
    for (what, got, bound) in [
        ("position median", p.median, b.position_m[0]),
        ("position p95", p.p95, b.position_m[1]),
        ("position max", p.max, b.position_m[2]),
        ("heading median", h.median, b.heading_deg[0]),
        ("heading p95", h.p95, b.heading_deg[1]),
        ("heading max", h.max, b.heading_deg[2]),
    ] {
        assert!(got <= bound, "{what} {got} > {bound}: {line}");
    }
    let in_box = ev.truth_in_box_ratio.expect("converged");
    assert!(in_box >= b.min_truth_in_box, "{line}");
    line
}

/// Office, seeds 7 (the scenario's), 1 and 2, 70 s, 2625 scans each. Measured:
///
/// | seed | conv. scans / m | position median / p95 / max m | heading median / p95 / max ° | in box |
/// |------|-----------------|-------------------------------|------------------------------|--------|
/// | 7    | 36 / 0.420      | 0.00248 / 0.093 / 0.207       | 0.452 / 0.621 / 1.18         | 0.9996 |
/// | 1    | 36 / 0.420      | 0.00259 / 0.172 / 0.286       | 0.442 / 0.788 / 5.39         | 0.9907 |
/// | 2    | 36 / 0.420      | 0.00306 / 0.101 / 0.270       | 0.431 / 0.717 / 1.21         | 1.0    |
///
/// Against the bench's office targets (converged within 3 scans, position p95 0.10 m / max
/// 0.20 m, heading p95 3° / max 6°, truth in box 0.99) this run misses convergence (36
/// scans: about 1 s at 37 Hz, 0.4 m of driving from global ignorance), position p95
/// (0.093–0.172 m) and position max (0.21–0.29 m); the heading and truth-in-box targets hold.
#[test]
fn office_accuracy_in_virtual_time_stays_within_the_measured_bounds() {
    let bounds = Bounds {
        scans: 2625,
        converged_after_scans: 38.0,
        converged_after_m: 0.45,
        position_m: [0.0035, 0.19, 0.32],
        heading_deg: [0.50, 0.87, 6.0],
        // Misses 0.0093 (seed 1) × 1.1.
        min_truth_in_box: 0.9898,
    };
    for seed in [7, 1, 2] {
        let ev = localize(OFFICE, "office", seed);
        println!("{}", check("office", seed, &ev, &bounds));
    }
}

/// Basement, seed 23 (the scenario's), 120 s, 4500 scans. Measured: converged after 231 scans /
/// 3.07 m, position median 0.0039 m / p95 0.0751 m / max 0.217 m, heading median 0.478° / p95
/// 0.610° / max 1.13°, truth in box 0.9956. The bench's basement targets (converged within 15 m,
/// position p95 0.15 m, max 0.35 m) hold. The max and the box were 0.166 m and 1.0 before the
/// odometry was corrected by the scan; on this seed alone it lost them (one beam observation
/// moved the estimate 0.10 m along the corridor, docs/decisions.md "Odometry corrected by the
/// scan"), over basement seeds 1–12 and 23 it lowered the mean p95 0.119 → 0.107 m and the
/// mean max 0.224 → 0.221 m.
#[test]
fn basement_accuracy_in_virtual_time_stays_within_the_measured_bounds() {
    let bounds = Bounds {
        scans: 4500,
        converged_after_scans: 254.0,
        converged_after_m: 3.37,
        position_m: [0.0043, 0.083, 0.24],
        heading_deg: [0.53, 0.67, 1.25],
        // Misses 0.0044 × 1.1.
        min_truth_in_box: 0.9951,
    };
    let ev = localize(BASEMENT, "basement", 23);
    println!("{}", check("basement", 23, &ev, &bounds));
}

/// Nothing of the guard depends on the clock, the thread or the run: the same scenario and
/// seed give the same estimate for every scan, bit for bit.
#[test]
fn virtual_time_runs_are_deterministic() {
    let a = localize(OFFICE, "office", 7);
    let b = localize(OFFICE, "office", 7);
    // Every scan scored (the comparison below is not vacuous).
    assert_eq!(a.runs.len(), 1);
    assert_eq!(a.runs[0].series.len(), 2625);
    assert_eq!(without_clock(&a), without_clock(&b));
}
