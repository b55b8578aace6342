//! Scenario: the bench's office loop (hw/scenarios/office.toml: corridor east, into room B, west
//! along the room and back, out and west; 720° of turning in place per lap) with the emulator's
//! "very unreliable" skid-steer encoder model (hw/sim/src/encoders.rs defaults: right wheel 1 %
//! larger, turn slip 8 % ± 10 % drawn per turn, drive slip ± 2 % per leg). Tracking from a known
//! start must hold through the turns.

#[path = "localization_sim.rs"]
mod sim;

use fuzzyloc_core::geometry::Pose2;
use fuzzyloc_core::{Displacement, Localizer, LocalizerConfig};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr_free::normal;
use sim::*;

mod rand_distr_free {
    use rand::Rng;
    /// Box–Muller standard normal (no extra dependency).
    pub fn normal(rng: &mut impl Rng) -> f64 {
        let u1: f64 = rng.gen_range(f64::EPSILON..1.0);
        let u2: f64 = rng.gen_range(0.0..1.0);
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// The emulator's encoder model reduced to the host's differential odometry.
struct SkidSteer {
    rng: ChaCha8Rng,
    turning: Option<bool>,
    k: f64,
    e: f64,
}

const TRACK_M: f64 = 0.55;
const RIGHT_SCALE: f64 = 1.01;

impl SkidSteer {
    fn new(seed: u64) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(seed),
            turning: None,
            k: 0.08,
            e: 0.0,
        }
    }
    fn measure(&mut self, from: &Pose2, to: &Pose2) -> Displacement {
        let d = Displacement::between(from, to);
        let ds = d.translation_m() * if d.dx_m < 0.0 { -1.0 } else { 1.0 };
        let turning = d.dtheta_rad.abs() > 1e-9 && ds.abs() < 1e-9;
        if self.turning != Some(turning) {
            if turning {
                self.k = 0.08 + 0.10 * normal(&mut self.rng);
            } else {
                self.e = 0.02 * normal(&mut self.rng);
            }
            self.turning = Some(turning);
        }
        let dl = ds * (1.0 + self.e) - (1.0 + self.k) * TRACK_M * d.dtheta_rad / 2.0;
        let dr =
            (ds * (1.0 + self.e) + (1.0 + self.k) * TRACK_M * d.dtheta_rad / 2.0) / RIGHT_SCALE;
        Displacement::from_translation_rotation((dl + dr) / 2.0, (dr - dl) / TRACK_M)
    }
}

fn office_loop(laps: usize) -> Vec<Pose2> {
    let start = Pose2::new(1.2, 4.05, 0.0);
    let lap = [
        (7.95, 4.05),
        (7.95, 2.4),
        (5.0, 2.4),
        (7.95, 2.4),
        (7.95, 4.05),
        (1.2, 4.05),
    ];
    let mut wps = Vec::new();
    for _ in 0..laps {
        wps.extend_from_slice(&lap);
    }
    trajectory(start, &wps, 0.45, 45f64.to_radians())
}

struct Outcome {
    errs: Vec<f64>,
    heads: Vec<f64>,
    in_box: usize,
    n: usize,
}

fn run_loop(seed: u64, verbose: bool) -> Outcome {
    let map = fuzzyloc_core::map::builtin("office").unwrap();
    let cfg = LocalizerConfig::new(mount());
    let mut loc = Localizer::new(map.clone(), cfg).unwrap();
    let truth = office_loop(1);
    // Tracking: the start is known to ±0.3 m, ±5° (global localization from ignorance is
    // measured by localization_office.rs and the bench).
    loc.set_pose(truth[0], 0.3, 5f64.to_radians()).unwrap();
    let mut odo = SkidSteer::new(seed);
    let mut laser = Laser::new(seed + 1);
    let mut out = Outcome {
        errs: vec![],
        heads: vec![],
        in_box: 0,
        n: 0,
    };
    let mut n_scan = 0;
    for k in 0..truth.len() {
        if k > 0 {
            loc.handle_odometry(odo.measure(&truth[k - 1], &truth[k]))
                .unwrap();
        }
        if k % SCAN_EVERY == 0 {
            let scan = laser.scan(&map, &truth[k], k as u64 * 20_000_000);
            let summary = loc.handle_scan(&scan);
            n_scan += 1;
            let e = loc.estimate();
            let t = truth[k];
            let (ep, eh) = errors(&e.pose, &t);
            if n_scan > 1 {
                out.errs.push(ep);
                out.heads.push(eh);
                out.n += 1;
                if t.x_m >= e.box_min_x_m
                    && t.x_m <= e.box_max_x_m
                    && t.y_m >= e.box_min_y_m
                    && t.y_m <= e.box_max_y_m
                {
                    out.in_box += 1;
                }
            }
            if verbose {
                let st = loc.stats();
                println!(
                    "scan {n_scan:3} e=({:.2},{:.2}) t=({:.2},{:.2},{:6.1}) err {ep:.3} m {:6.1}° rel {:.2} hyp {} \
                     obs {} rej {} | rejected {} resets {}/{} full {}",
                    e.pose.x_m,
                    e.pose.y_m,
                    t.x_m,
                    t.y_m,
                    t.heading_rad.to_degrees(),
                    eh.to_degrees(),
                    e.reliability,
                    e.hypotheses.len(),
                    summary.n_segments_observed,
                    summary.n_segments_rejected,
                    st.grid.observations_rejected,
                    st.grid.resets_on_rejection,
                    st.grid.resets_on_collapse,
                    st.grid.full_passes,
                );
            }
        }
    }
    out
}

fn pct(v: &[f64], q: f64) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.partial_cmp(b).unwrap());
    s[((s.len() - 1) as f64 * q).round() as usize]
}

#[test]
fn office_loop_with_skid_steer_odometry_keeps_track() {
    for seed in [7u64, 8, 9] {
        let o = run_loop(seed, std::env::var("LOOP_VERBOSE").is_ok());
        let (p95, max) = (pct(&o.errs, 0.95), pct(&o.errs, 1.0));
        let (h95, hmax) = (pct(&o.heads, 0.95), pct(&o.heads, 1.0));
        let box_ratio = o.in_box as f64 / o.n as f64;
        println!(
            "seed {seed}: {} scans, error p95 {p95:.3} m max {max:.3} m, heading p95 {:.1}° max \
             {:.1}°, truth in box {box_ratio:.3}",
            o.n,
            h95.to_degrees(),
            hmax.to_degrees()
        );
        // Before the fixes (hull of disjoint candidates, min_consistency 0.5) every seed lost
        // track: p95 5–7 m, heading errors up to 180°, truth in box 0.49–0.62. Measured with
        // the 0.5 and 0.7 along-wall fractions (identical): max 0.171–0.206 m, heading max
        // 2.9–4.0°, truth in box 1.0 (0.86–0.96 with a 1-cell box margin).
        assert!(max <= 0.25, "seed {seed}: max error {max:.3} m");
        assert!(
            hmax <= 6f64.to_radians(),
            "seed {seed}: max heading {:.1}°",
            hmax.to_degrees()
        );
        assert!(
            box_ratio >= 0.97,
            "seed {seed}: truth in box {box_ratio:.3}"
        );
    }
}
