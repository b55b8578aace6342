//! The daemon's state without any IPC: one owner of the `Localizer`, the odometry tracker, the
//! cycle statistics, and the conversions between shared-memory messages and core types. The
//! IPC loop ([`crate::daemon`]) only moves samples in and out, so all of this is unit-tested.

use fuzzyloc_core::covariance::{half_width_for_sigma, heading_half_width_for_sigma_rad};
use fuzzyloc_core::localizer::{LocalizerBuildError, SetPoseError, MAX_HYPOTHESES as CORE_MAX};
use fuzzyloc_core::{Localizer, Pose2, Scan};
use fuzzyloc_shm::{
    ControlKind, ControlRequest, ControlResponse, DaemonStatus, Hypothesis, LaserScan, LpsSegment,
    LpsSegments, OdometrySample, PoseEstimateV2, ReasonCode, DAEMON_STATE_NO_INPUT,
    DAEMON_STATE_RUNNING, DAEMON_STATE_WAITING, LPS_FLAG_WALL, MAX_HYPOTHESES, MAX_LPS_SEGMENTS,
    POSE_FLAG_NO_ODOMETRY, POSE_FLAG_NO_SCAN, POSE_FLAG_ODOMETRY_REJECTED,
    POSE_FLAG_ONLY_PREDICTED,
};

use fuzzyloc_shm::short_number;

use crate::config::DaemonConfig;
use crate::histogram::Histogram;
use crate::odometry::OdometryTracker;
use crate::state::{SavedOdometry, SavedPose};

const _: () = assert!(
    CORE_MAX == MAX_HYPOTHESES,
    "shm and core disagree on MAX_HYPOTHESES"
);

/// No scan for this long (since the last one was received): the published pose and status are
/// stale, reported not localized, and their reliability starts to decay.
/// Twice the 5 Hz period of an LMS at 38 400 baud, so a scan that is merely late does not count.
pub const STALE_AFTER_NS: u64 = 400_000_000;
/// ... reaching 0 at this age: below any localized threshold within 1 s of the last scan.
pub const STALE_ZERO_NS: u64 = 1_000_000_000;

/// The reliability of a pose computed `age_ns` ago from a scan that gave `reliability`: kept
/// up to [`STALE_AFTER_NS`], then linearly down to 0 at [`STALE_ZERO_NS`].
pub fn decayed_reliability(reliability: f64, age_ns: u64) -> f64 {
    if age_ns <= STALE_AFTER_NS {
        return reliability;
    }
    let f = (STALE_ZERO_NS.saturating_sub(age_ns)) as f64 / (STALE_ZERO_NS - STALE_AFTER_NS) as f64;
    reliability * f.clamp(0.0, 1.0)
}

/// Why a scan was not processed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ScanRejected {
    #[error("scan {seq}: beam count {n} exceeds the maximum or the geometry is not finite")]
    Malformed { seq: u64, n: u32 },
}

/// Counters and histograms over the daemon's run.
#[derive(Debug, Default)]
pub struct Stats {
    /// Core cycle (`handle_scan`).
    pub cycle: Histogram,
    /// Receive → published minus the core cycle.
    pub overhead: Histogram,
    /// Receive → published.
    pub total: Histogram,
    pub overruns: u64,
    pub scans_seen: u64,
    pub scans_processed: u64,
    pub scans_skipped: u64,
    pub scans_rejected: u64,
    pub odometry_seen: u64,
    pub odometry_rejected: u64,
    pub requests: u64,
    pub beliefs_published: u64,
    /// Sends that failed (logged; never fatal).
    pub publish_failures: u64,
}

pub struct Engine {
    pub config: DaemonConfig,
    pub localizer: Localizer,
    pub odometry: OdometryTracker,
    pub stats: Stats,
    /// The scan in core form, reused (no allocation per scan once warmed up).
    scan: Scan,
    pose: PoseEstimateV2,
    lps: Box<LpsSegments>,
    last_scan_seq: Option<u64>,
    skipped_since_pose: u32,
    pub started_ns: u64,
    pub last_scan_ns: Option<u64>,
    pub status_seq: u64,
    /// The newest pose that was localized (what the state file stores), and when its scan was
    /// received (monotonic ns): the file's time is that of the pose, not of the write.
    pub last_reliable: Option<SavedPose>,
    pub last_reliable_ns: u64,
    /// Reliability and localized flag of the last scan's pose (the published ones decay).
    scan_reliability: f64,
    scan_localized: u32,
    /// A stale pose with reliability 0 was published since the last scan: nothing more to say.
    stale_done: bool,
    /// The saved pose started from, until the first odometry sample tells how far the robot
    /// moved since it was saved.
    catch_up: Option<SavedPose>,
}

impl std::fmt::Debug for Engine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Engine")
            .field("root", &self.config.root)
            .finish_non_exhaustive()
    }
}

/// The daemon while it builds the grid (no localizer yet): its status and its answers.
#[derive(Debug, Clone)]
pub struct Building {
    started_ns: u64,
    budget_ns: u64,
    status_seq: u64,
    requests: u64,
}

impl Building {
    pub fn new(config: &DaemonConfig, started_ns: u64) -> Building {
        Building {
            started_ns,
            budget_ns: config.budget_ns,
            status_seq: 0,
            requests: 0,
        }
    }

    /// The status sample at `now_ns`, with the build `fraction` done: state building, no pose,
    /// nothing counted yet.
    pub fn status(&mut self, now_ns: u64, fraction: f64) -> DaemonStatus {
        self.status_seq += 1;
        let mut st = DaemonStatus {
            stamp_ns: now_ns,
            seq: self.status_seq,
            uptime_ns: now_ns.saturating_sub(self.started_ns),
            budget_ns: self.budget_ns,
            requests: self.requests,
            ..Default::default()
        };
        st.set_building((fraction.clamp(0.0, 1.0) * 1000.0) as u32);
        st
    }

    /// The answer to a request while building: the status for `GetStatus`; every other
    /// request is refused with [`ReasonCode::Building`] (there is no belief to change yet).
    pub fn handle_request(
        &mut self,
        req: &ControlRequest,
        now_ns: u64,
        fraction: f64,
    ) -> ControlResponse {
        self.requests += 1;
        let pct = (fraction.clamp(0.0, 1.0) * 100.0).floor();
        let mut r = match req.kind() {
            Some(ControlKind::GetStatus) => {
                ControlResponse::new(req, ReasonCode::Ok, &format!("building the grid, {pct} %"))
            }
            None => ControlResponse::new(
                req,
                ReasonCode::UnknownKind,
                &format!("unknown request kind {}", req.kind),
            ),
            Some(_) => ControlResponse::new(
                req,
                ReasonCode::Building,
                &format!("the daemon is building the grid ({pct} %): ask again when it serves"),
            ),
        };
        r.status = self.status(now_ns, fraction);
        r
    }
}

/// Converts a shared-memory scan into the core's form, reusing `out`'s buffers. NaN, ≤ 0 and
/// max-range beams are marked invalid.
pub fn scan_from_shm(s: &LaserScan, out: &mut Scan) -> Result<(), ScanRejected> {
    if !s.is_well_formed() {
        return Err(ScanRejected::Malformed {
            seq: s.seq,
            n: s.n_ranges,
        });
    }
    out.stamp_ns = s.stamp_ns;
    out.start_angle_rad = s.start_angle_rad;
    out.increment_rad = s.increment_rad;
    out.max_range_m = s.max_range_m;
    out.ranges_m.clear();
    out.valid.clear();
    for &r in s.ranges() {
        out.ranges_m.push(r);
        out.valid
            .push(r.is_finite() && r > 0.0 && (r as f64) < s.max_range_m);
    }
    Ok(())
}

impl Engine {
    pub fn new(config: DaemonConfig, now_ns: u64) -> Result<Engine, LocalizerBuildError> {
        let localizer = Localizer::new(config.map.clone(), config.localizer_config())?;
        Ok(Self::with_localizer(config, localizer, now_ns))
    }

    /// The engine around a localizer built for `config` (by [`crate::cache::localizer`]),
    /// started at `started_ns`.
    pub fn with_localizer(config: DaemonConfig, localizer: Localizer, started_ns: u64) -> Engine {
        Engine {
            config,
            localizer,
            odometry: OdometryTracker::new(),
            stats: Stats::default(),
            scan: Scan {
                ranges_m: Vec::with_capacity(fuzzyloc_shm::MAX_BEAMS),
                valid: Vec::with_capacity(fuzzyloc_shm::MAX_BEAMS),
                ..Default::default()
            },
            pose: PoseEstimateV2::default(),
            lps: Box::default(),
            last_scan_seq: None,
            skipped_since_pose: 0,
            started_ns,
            last_scan_ns: None,
            status_seq: 0,
            last_reliable: None,
            last_reliable_ns: 0,
            scan_reliability: 0.0,
            scan_localized: 0,
            stale_done: false,
            catch_up: None,
        }
    }

    /// Takes over the status numbering and the request count of the build phase, so that
    /// subscribers see one sequence.
    pub fn continue_from(&mut self, building: &Building) {
        self.status_seq = building.status_seq;
        self.stats.requests = building.requests;
    }

    /// Buffers one odometry sample (bad ones are counted and dropped).
    pub fn push_odometry(&mut self, s: &OdometrySample) {
        self.stats.odometry_seen += 1;
        if let Some(saved) = self.catch_up.take() {
            self.catch_up_from(&saved, s);
        }
        if self.odometry.push(s).is_err() {
            self.stats.odometry_rejected += 1;
        }
    }

    /// Accounts for the scans of one drain: `received` were taken out of shared memory and
    /// only the newest, `newest_seq`, will be processed. Gaps in the sequence (scans dropped by
    /// the publisher's overflow or by this drain) count as skipped.
    pub fn note_scans(&mut self, received: u64, newest_seq: u64) {
        self.stats.scans_seen += received;
        if let Some(prev) = self.last_scan_seq {
            if newest_seq > prev {
                let skipped = newest_seq - prev - 1;
                self.stats.scans_skipped += skipped;
                self.skipped_since_pose = self.skipped_since_pose.saturating_add(skipped as u32);
            }
            // newest_seq <= prev: the publisher restarted; a new baseline, nothing skipped.
        }
        self.last_scan_seq = Some(newest_seq);
    }

    /// One cycle: odometry up to the scan time, `handle_scan`, build the pose and LPS messages.
    /// `received_ns` is when the scan was taken out of shared memory (for the total time).
    pub fn process_scan(
        &mut self,
        s: &LaserScan,
        received_ns: u64,
        clock: impl Fn() -> u64,
    ) -> Result<(&PoseEstimateV2, &LpsSegments), ScanRejected> {
        if let Err(e) = scan_from_shm(s, &mut self.scan) {
            self.stats.scans_rejected += 1;
            return Err(e);
        }
        let motion = self.odometry.displacement_to(s.stamp_ns);
        let mut flags = 0;
        if motion.no_odometry {
            flags |= POSE_FLAG_NO_ODOMETRY;
        }
        if self.localizer.handle_odometry(motion.displacement).is_err() {
            self.stats.odometry_rejected += 1;
            flags |= POSE_FLAG_ODOMETRY_REJECTED;
        }
        let t0 = clock();
        let summary = self.localizer.handle_scan(&self.scan);
        let cycle_ns = clock().saturating_sub(t0);
        self.stats.cycle.record(cycle_ns);
        self.stats.scans_processed += 1;
        self.last_scan_ns = Some(received_ns);
        if summary.only_predicted {
            flags |= POSE_FLAG_ONLY_PREDICTED;
        }

        let e = self.localizer.estimate();
        let p = &mut self.pose;
        p.seq += 1;
        p.scan_stamp_ns = s.stamp_ns;
        p.scan_seq = s.seq;
        p.odometry_seq = motion.odometry_seq;
        p.x_m = e.pose.x_m;
        p.y_m = e.pose.y_m;
        p.heading_rad = e.pose.heading_rad;
        p.heading_width_rad = e.heading_width_rad;
        p.box_min_x_m = e.box_min_x_m;
        p.box_min_y_m = e.box_min_y_m;
        p.box_max_x_m = e.box_max_x_m;
        p.box_max_y_m = e.box_max_y_m;
        p.reliability = e.reliability;
        self.scan_reliability = e.reliability;
        self.stale_done = false;
        p.focus = e.focus;
        p.cycle_ns = cycle_ns;
        p.skipped_scans = std::mem::take(&mut self.skipped_since_pose);
        p.localized = u32::from(e.localized);
        self.scan_localized = p.localized;
        p.flags = flags;
        p.n_segments_extracted = summary.n_segments_extracted;
        p.n_segments_lps = summary.n_segments_lps;
        p.n_segments_observed = summary.n_segments_observed;
        let n = e.hypotheses.len().min(MAX_HYPOTHESES);
        p.n_hypotheses = n as u32;
        for (dst, h) in p.hypotheses.iter_mut().zip(e.hypotheses.iter()) {
            *dst = Hypothesis {
                x_m: h.x_m,
                y_m: h.y_m,
                heading_rad: h.heading_rad,
                box_min_x_m: h.box_min_x_m,
                box_min_y_m: h.box_min_y_m,
                box_max_x_m: h.box_max_x_m,
                box_max_y_m: h.box_max_y_m,
                peak: h.peak,
                n_cells: h.n_cells,
                _pad: 0,
            };
        }
        for dst in p.hypotheses.iter_mut().skip(n) {
            *dst = Hypothesis::default();
        }
        let bounds = self.localizer.map().bounds();
        p.covariance = fuzzyloc_core::covariance::pose_covariance(e, &bounds).to_row_major();
        // The odometry pose this estimate moved with: interpolated to the scan's stamp.
        match self.odometry.applied() {
            Some(o) => {
                (p.odom_x_m, p.odom_y_m, p.odom_heading_rad) = (o.x_m, o.y_m, o.heading_rad);
                p.odom_valid = 1;
            }
            None => {
                (p.odom_x_m, p.odom_y_m, p.odom_heading_rad) = (0.0, 0.0, 0.0);
                p.odom_valid = 0;
            }
        }
        if e.localized {
            self.last_reliable_ns = received_ns;
            self.last_reliable = Some(SavedPose {
                map: self.config.map_source.clone(),
                x_m: e.pose.x_m,
                y_m: e.pose.y_m,
                heading_rad: e.pose.heading_rad,
                reliability: e.reliability,
                saved_unix_s: 0.0,
                odometry: self.odometry.applied().map(|o| SavedOdometry {
                    seq: o.seq,
                    x_m: o.x_m,
                    y_m: o.y_m,
                    heading_rad: o.heading_rad,
                }),
            });
        }

        let l = &mut *self.lps;
        l.stamp_ns = s.stamp_ns;
        l.scan_seq = s.seq;
        l.pose_seq = p.seq;
        l.robot_x_m = e.pose.x_m;
        l.robot_y_m = e.pose.y_m;
        l.robot_heading_rad = e.pose.heading_rad;
        let segs = self.localizer.lps();
        let walls = self.localizer.wall_segments();
        let n = segs.len().min(MAX_LPS_SEGMENTS);
        l.n_segments = n as u32;
        l.n_dropped = (segs.len() - n) as u32;
        for (dst, sg) in l.segments.iter_mut().zip(segs.iter()) {
            *dst = LpsSegment {
                rho_m: sg.rho_m as f32,
                phi_rad: sg.phi_rad as f32,
                rho_core_m: sg.rho_core_m as f32,
                rho_support_m: sg.rho_support_m as f32,
                phi_core_rad: sg.phi_core_rad as f32,
                phi_support_rad: sg.phi_support_rad as f32,
                start_x_m: sg.start.x as f32,
                start_y_m: sg.start.y as f32,
                end_x_m: sg.end.x as f32,
                end_y_m: sg.end.y as f32,
                n_points: sg.n_points,
                n_observations: sg.n_observations,
                scans_since_seen: sg.scans_since_seen,
                flags: if walls.contains(sg) { LPS_FLAG_WALL } else { 0 },
            };
        }
        p.total_ns = clock().saturating_sub(received_ns);
        Ok((&self.pose, &self.lps))
    }

    /// Records the whole processing time of a scan once its outputs are published.
    pub fn finish_cycle(&mut self, received_ns: u64, published_ns: u64) {
        let total = published_ns.saturating_sub(received_ns);
        self.stats.total.record(total);
        self.stats
            .overhead
            .record(total.saturating_sub(self.pose.cycle_ns));
        if total > self.config.budget_ns {
            self.stats.overruns += 1;
        }
    }

    pub fn last_pose(&self) -> &PoseEstimateV2 {
        &self.pose
    }

    /// Reliability and localized flag of the last pose as of `now_ns` (see
    /// [`decayed_reliability`]): a pose older than [`STALE_AFTER_NS`] is not localized.
    pub fn reliability_at(&self, now_ns: u64) -> (f64, bool) {
        match self.last_scan_ns {
            None => (self.pose.reliability, self.pose.is_localized()),
            Some(t) => {
                let age = now_ns.saturating_sub(t);
                let r = decayed_reliability(self.scan_reliability, age);
                (r, self.scan_localized != 0 && age <= STALE_AFTER_NS)
            }
        }
    }

    /// While no scan arrives: the last pose again, flagged [`POSE_FLAG_NO_SCAN`], with its
    /// reliability decayed and not localized, to publish so that followers see it fall. `None`
    /// while scans are fresh, before the first scan, and once a pose at reliability 0 went out.
    pub fn stale_pose(&mut self, now_ns: u64) -> Option<PoseEstimateV2> {
        let t = self.last_scan_ns?;
        if self.stale_done || now_ns.saturating_sub(t) <= STALE_AFTER_NS {
            return None;
        }
        let (r, localized) = self.reliability_at(now_ns);
        let p = &mut self.pose;
        p.seq += 1;
        p.reliability = r;
        p.localized = u32::from(localized);
        p.flags |= POSE_FLAG_NO_SCAN;
        p.skipped_scans = 0;
        self.stale_done = r == 0.0;
        Some(*p)
    }

    /// The status sample at `now_ns`.
    pub fn status(&mut self, now_ns: u64) -> DaemonStatus {
        self.status_seq += 1;
        let s = &self.stats;
        let timeout_ns = self.config.scan_timeout_ms * 1_000_000;
        let (reliability, localized) = self.reliability_at(now_ns);
        let state = match self.last_scan_ns {
            None => DAEMON_STATE_WAITING,
            Some(t) if now_ns.saturating_sub(t) > timeout_ns => DAEMON_STATE_NO_INPUT,
            Some(_) => DAEMON_STATE_RUNNING,
        };
        DaemonStatus {
            stamp_ns: now_ns,
            seq: self.status_seq,
            uptime_ns: now_ns.saturating_sub(self.started_ns),
            cycle_p50_ns: s.cycle.quantile(0.5),
            cycle_p99_ns: s.cycle.quantile(0.99),
            cycle_max_ns: s.cycle.max(),
            overhead_p99_ns: s.overhead.quantile(0.99),
            budget_ns: self.config.budget_ns,
            overruns: s.overruns,
            scans_seen: s.scans_seen,
            scans_processed: s.scans_processed,
            scans_skipped: s.scans_skipped,
            scans_rejected: s.scans_rejected,
            odometry_seen: s.odometry_seen,
            odometry_rejected: s.odometry_rejected,
            requests: s.requests,
            beliefs_published: s.beliefs_published,
            last_scan_seq: self.last_scan_seq.unwrap_or(0),
            x_m: self.pose.x_m,
            y_m: self.pose.y_m,
            heading_rad: self.pose.heading_rad,
            reliability,
            localized: u32::from(localized),
            state,
        }
    }

    /// Starts from a saved pose (`start_from_state`) at wall-clock time `now_unix_s`; refuses
    /// one from another map, one without a time or older than `state_max_age_s`. The pose is a
    /// prior (not localized until the scans confirm it), moved by the odometry of the time the
    /// daemon was down once the first odometry sample arrives (if the hw process kept running).
    pub fn start_from(&mut self, saved: &SavedPose, now_unix_s: f64) -> Result<(), String> {
        if saved.map != self.config.map_source {
            return Err(format!(
                "saved pose is for map {:?}, this daemon runs {:?}",
                saved.map, self.config.map_source
            ));
        }
        let max = self.config.state_max_age_s;
        match saved.age_s(now_unix_s) {
            None => return Err("the saved pose has no time, or one in the future".to_string()),
            Some(age) if age > max => {
                return Err(format!(
                    "the saved pose is {age:.0} s old, more than state_max_age_s = {max}"
                ))
            }
            Some(_) => {}
        }
        self.localizer
            .set_pose(
                Pose2::new(saved.x_m, saved.y_m, saved.heading_rad),
                half_width_for_sigma(self.config.state_sigma_xy_m),
                heading_half_width_for_sigma_rad(self.config.state_sigma_heading_rad),
            )
            .map_err(|e| e.to_string())?;
        self.catch_up = saved.odometry.is_some().then(|| saved.clone());
        Ok(())
    }

    /// Moves the start pose by the odometry between the save and `s`, when `s` continues the
    /// stream of the save (a higher sequence number: the same hw process).
    fn catch_up_from(&mut self, saved: &SavedPose, s: &OdometrySample) {
        let Some(o) = saved.odometry else {
            return;
        };
        if s.seq <= o.seq || !s.is_finite() {
            tracing::warn!(
                "the odometry stream restarted since the pose was saved: the robot's motion \
                 meanwhile is unknown (the scans must confirm the saved pose)"
            );
            return;
        }
        let d = fuzzyloc_core::Displacement::between(
            &Pose2::new(o.x_m, o.y_m, o.heading_rad),
            &Pose2::new(s.x_m, s.y_m, s.heading_rad),
        );
        let start = Pose2::new(saved.x_m, saved.y_m, saved.heading_rad).compose(&d.as_pose());
        // Dead reckoning over the gap is uncertain too: 10 % of the distance and of the turn.
        let sxy = self.config.state_sigma_xy_m + 0.1 * d.translation_m();
        let sh = self.config.state_sigma_heading_rad + 0.1 * (s.heading_rad - o.heading_rad).abs();
        match self.localizer.set_pose(
            start,
            half_width_for_sigma(sxy.min(1000.0)),
            heading_half_width_for_sigma_rad(sh),
        ) {
            Ok(()) => tracing::info!(
                "the robot moved {:.2} m since the pose was saved: starting at ({:.2}, {:.2})",
                d.translation_m(),
                start.x_m,
                start.y_m
            ),
            Err(e) => tracing::warn!("the saved pose moved by the odometry is unusable: {e}"),
        }
    }

    /// Carries out a control request. Returns the response and whether a belief snapshot must
    /// be published (the caller publishes it and fills `belief_seq`). The status is filled in.
    pub fn handle_request(&mut self, req: &ControlRequest, now_ns: u64) -> (ControlResponse, bool) {
        self.stats.requests += 1;
        let mut snapshot = false;
        let (code, reason) = match req.kind() {
            None => (
                ReasonCode::UnknownKind,
                format!("unknown request kind {}", req.kind),
            ),
            Some(ControlKind::Relocalize) => {
                self.localizer.reset_global();
                (
                    ReasonCode::Ok,
                    "belief reset to ignorance (global localization)".to_string(),
                )
            }
            Some(ControlKind::SetPose) => self.set_pose(req),
            Some(ControlKind::BeliefSnapshot) => {
                snapshot = true;
                (ReasonCode::Ok, "belief snapshot published".to_string())
            }
            Some(ControlKind::GetStatus) => (ReasonCode::Ok, "status".to_string()),
        };
        let mut r = ControlResponse::new(req, code, &reason);
        r.status = self.status(now_ns);
        (r, snapshot)
    }

    fn set_pose(&mut self, req: &ControlRequest) -> (ReasonCode, String) {
        if let Err(reason) = req.check_set_pose() {
            return (ReasonCode::InvalidValue, reason);
        }
        let b = self.localizer.map().bounds();
        if !b.contains(req.x_m, req.y_m) {
            return (
                ReasonCode::OutsideMap,
                format!(
                    "pose ({}, {}) is outside the map [{:.2}, {:.2}]x[{:.2}, {:.2}]",
                    short_number(req.x_m),
                    short_number(req.y_m),
                    b.min_x_m,
                    b.max_x_m,
                    b.min_y_m,
                    b.max_y_m
                ),
            );
        }
        let pose = Pose2::new(req.x_m, req.y_m, req.heading_rad);
        // The request's sigmas are 1 σ (as AMCL's initial pose); the grid takes the half-width
        // of the box that has that σ.
        match self.localizer.set_pose(
            pose,
            half_width_for_sigma(req.sigma_xy_m),
            heading_half_width_for_sigma_rad(req.sigma_heading_rad),
        ) {
            Ok(()) => (
                ReasonCode::Ok,
                format!("pose set to ({:.2}, {:.2})", req.x_m, req.y_m),
            ),
            Err(SetPoseError::OutsideMap { x_m, y_m }) => (
                ReasonCode::OutsideMap,
                format!(
                    "pose ({}, {}) is outside the map",
                    short_number(x_m),
                    short_number(y_m)
                ),
            ),
            Err(e) => (ReasonCode::InvalidValue, e.to_string()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::DaemonConfig;

    fn engine() -> Engine {
        let text = "map = \"office\"\n[laser_mount]\nx_m = 0\ny_m = 0\nheading_deg = 0\n";
        Engine::new(DaemonConfig::from_toml_str(text, "t", None).unwrap(), 0).unwrap()
    }

    fn scan(seq: u64, t_ns: u64) -> LaserScan {
        let mut s = LaserScan {
            seq,
            stamp_ns: t_ns,
            start_angle_rad: -1.5,
            increment_rad: 0.01,
            max_range_m: 8.0,
            ..Default::default()
        };
        s.set_ranges(&[1.0, f32::NAN, 8.0, 0.0, 2.0]).unwrap();
        s
    }

    #[test]
    fn scan_conversion_marks_invalid_beams() {
        let mut out = Scan::default();
        scan_from_shm(&scan(1, 5), &mut out).unwrap();
        assert_eq!(out.valid, vec![true, false, false, false, true]);
        assert_eq!(out.ranges_m.len(), 5);
        assert_eq!(out.stamp_ns, 5);
        let mut bad = scan(2, 5);
        bad.max_range_m = f64::NAN;
        assert_eq!(
            scan_from_shm(&bad, &mut out),
            Err(ScanRejected::Malformed { seq: 2, n: 5 })
        );
    }

    #[test]
    fn skipped_scans_are_counted_from_sequence_gaps() {
        let mut e = engine();
        e.note_scans(1, 10);
        e.note_scans(3, 13); // drained 11, 12, 13: 11 and 12 skipped
        assert_eq!(e.stats.scans_skipped, 2);
        e.note_scans(1, 20); // 14..19 lost in shm overflow
        assert_eq!(e.stats.scans_skipped, 8);
        e.note_scans(1, 1); // publisher restarted
        assert_eq!(e.stats.scans_skipped, 8);
        assert_eq!(e.stats.scans_seen, 6);
        let (p, _) = e.process_scan(&scan(2, 1_000), 1_000, || 2_000).unwrap();
        assert_eq!(
            p.skipped_scans, 8,
            "skips since the previous pose are reported once"
        );
        let (p, _) = e.process_scan(&scan(3, 2_000), 2_000, || 3_000).unwrap();
        assert_eq!(p.skipped_scans, 0);
        assert_eq!(p.seq, 2);
    }

    #[test]
    fn pose_message_carries_inputs_and_flags() {
        let mut e = engine();
        let (p, l) = e.process_scan(&scan(7, 1_000), 900, || 1_500).unwrap();
        assert_eq!((p.scan_seq, p.scan_stamp_ns, p.odometry_seq), (7, 1_000, 0));
        assert_ne!(p.flags & POSE_FLAG_NO_ODOMETRY, 0);
        assert_eq!(p.total_ns, 600);
        assert_eq!(l.pose_seq, p.seq);
        e.finish_cycle(900, 900 + 20_000_000);
        assert_eq!(e.stats.overruns, 1, "20 ms > 18 ms budget");
        e.finish_cycle(900, 900 + 1_000_000);
        assert_eq!(e.stats.overruns, 1);
        let st = e.status(2_000);
        assert_eq!(
            (st.scans_processed, st.overruns, st.state),
            (1, 1, DAEMON_STATE_RUNNING)
        );
        let st = e.status(10_000_000_000);
        assert_eq!(st.state, DAEMON_STATE_NO_INPUT);
        assert_eq!(st.seq, 2);
    }

    #[test]
    fn while_building_status_is_answered_and_other_requests_wait() {
        let text = "map = \"office\"\n[laser_mount]\nx_m = 0\ny_m = 0\nheading_deg = 0\n";
        let config = DaemonConfig::from_toml_str(text, "t", None).unwrap();
        let mut b = Building::new(&config, 1_000);
        let st = b.status(501_000, 0.426);
        assert_eq!(st.state_code(), fuzzyloc_shm::DAEMON_STATE_BUILDING);
        assert_eq!(st.building_permille(), Some(426));
        assert_eq!((st.seq, st.uptime_ns, st.scans_seen), (1, 500_000, 0));
        assert_eq!(st.budget_ns, 18_000_000);
        let r = b.handle_request(&ControlRequest::new(ControlKind::GetStatus, 7), 2_000, 0.5);
        assert!(r.is_accepted());
        assert_eq!(r.reason_str(), "building the grid, 50 %");
        assert_eq!(r.status.building_permille(), Some(500));
        let r = b.handle_request(&ControlRequest::new(ControlKind::Relocalize, 8), 3_000, 0.5);
        assert!(!r.is_accepted());
        assert_eq!(r.reason_code(), Some(ReasonCode::Building));
        assert!(
            r.reason_str().contains("building the grid (50 %)"),
            "{}",
            r.reason_str()
        );
        assert_eq!(r.request_id, 8);
        // The engine that follows goes on with the same status numbers and request count.
        let mut e = Engine::new(config, 1_000).unwrap();
        e.continue_from(&b);
        let st = e.status(4_000);
        assert_eq!(
            (st.seq, st.requests),
            (4, 2),
            "three samples while building"
        );
        assert_eq!(st.state, DAEMON_STATE_WAITING);
    }

    /// After the last scan, the published pose and the status lose their
    /// confidence: not localized after 0.4 s, reliability 0 at 1 s; a new scan restores it.
    #[test]
    fn reliability_decays_while_no_scan_arrives() {
        let ms = 1_000_000u64;
        let mut e = engine();
        let t0 = 5_000 * ms;
        e.process_scan(&scan(1, t0), t0, || t0).unwrap();
        // As if the scan had localized the robot confidently (hw dies right after).
        e.scan_reliability = 0.99;
        e.scan_localized = 1;
        let st = e.status(t0 + 300 * ms);
        assert_eq!((st.reliability, st.localized), (0.99, 1));
        assert_eq!(
            e.stale_pose(t0 + 300 * ms),
            None,
            "a late scan is not stale yet"
        );
        let p = e.stale_pose(t0 + 700 * ms).expect("a stale pose");
        assert!((p.reliability - 0.495).abs() < 1e-9, "{}", p.reliability);
        assert!(!p.is_localized());
        assert_ne!(p.flags & POSE_FLAG_NO_SCAN, 0);
        assert_eq!(p.seq, 2, "a new pose message");
        let st = e.status(t0 + 1_000 * ms);
        assert_eq!((st.reliability, st.localized), (0.0, 0));
        let p = e.stale_pose(t0 + 1_000 * ms).expect("the last stale pose");
        assert_eq!(p.reliability, 0.0);
        assert_eq!(e.stale_pose(t0 + 1_500 * ms), None, "nothing more to say");
        // Scans again: the stale flag goes, reliability is the scan's again.
        let t1 = t0 + 2_000 * ms;
        let (p, _) = e.process_scan(&scan(2, t1), t1, || t1).unwrap();
        assert_eq!(p.flags & POSE_FLAG_NO_SCAN, 0);
        assert_eq!(e.status(t1).reliability, e.last_pose().reliability);
        assert_eq!(decayed_reliability(0.8, 0), 0.8);
        assert_eq!(decayed_reliability(0.8, 10 * STALE_ZERO_NS), 0.0);
    }

    #[test]
    fn malformed_scans_are_counted_and_change_nothing() {
        let mut e = engine();
        let mut s = scan(1, 0);
        s.n_ranges = 5000;
        assert!(e.process_scan(&s, 0, || 0).is_err());
        assert_eq!((e.stats.scans_rejected, e.stats.scans_processed), (1, 0));
        assert_eq!(e.last_pose().seq, 0);
    }

    #[test]
    fn odometry_is_applied_to_the_scan_time() {
        let mut e = engine();
        for (seq, t_ms, x) in [(1u64, 0u64, 0.0), (2, 100, 1.0)] {
            e.push_odometry(&OdometrySample {
                seq,
                stamp_ns: t_ms * 1_000_000,
                x_m: x,
                ..Default::default()
            });
        }
        e.push_odometry(&OdometrySample {
            seq: 3,
            x_m: f64::NAN,
            ..Default::default()
        });
        assert_eq!((e.stats.odometry_seen, e.stats.odometry_rejected), (3, 1));
        let (p, _) = e.process_scan(&scan(1, 50_000_000), 0, || 0).unwrap();
        assert_eq!(p.odometry_seq, 2);
        assert_eq!(p.flags & POSE_FLAG_NO_ODOMETRY, 0);
    }

    /// The v2 message carries the odometry pose at the scan's stamp (so
    /// that map→odom ∘ odom = pose) and a symmetric covariance with a positive diagonal; its
    /// v1 part is what v1 readers get.
    #[test]
    fn pose_v2_carries_covariance_and_the_odometry_pose() {
        let mut e = engine();
        let (p, _) = e.process_scan(&scan(1, 1_000), 0, || 0).unwrap();
        assert_eq!(p.odom_valid, 0, "no odometry yet");
        assert_eq!(p.map_to_odom(), None);
        for (seq, t_ms, x, h) in [(1u64, 0u64, 2.0, 0.0), (2, 100, 3.0, 0.4)] {
            e.push_odometry(&OdometrySample {
                seq,
                stamp_ns: t_ms * 1_000_000,
                x_m: x,
                heading_rad: h,
                ..Default::default()
            });
        }
        let p = *e.process_scan(&scan(2, 50_000_000), 0, || 0).unwrap().0;
        assert_eq!(p.odom_valid, 1);
        assert!(
            (p.odom_heading_rad - 0.2).abs() < 1e-9,
            "{}",
            p.odom_heading_rad
        );
        assert!(p.odom_x_m > 2.4 && p.odom_x_m < 2.6, "{}", p.odom_x_m);
        let c = p.cov();
        for (i, row) in c.iter().enumerate() {
            assert!(row[i] > 0.0, "{c:?}");
            for (j, v) in row.iter().enumerate() {
                assert_eq!(*v, c[j][i], "symmetric");
            }
        }
        let back = p.map_to_odom().unwrap().compose(&p.odom_pose().unwrap());
        assert!((back.x_m - p.x_m).abs() < 1e-9 && (back.y_m - p.y_m).abs() < 1e-9);
        let expected = fuzzyloc_core::covariance::pose_covariance(
            e.localizer.estimate(),
            &e.localizer.map().bounds(),
        );
        assert_eq!(p.covariance, expected.to_row_major());
        let stale = e.stale_pose(10_000_000_000).expect("stale");
        assert_eq!(stale.odom_valid, 1, "a stale pose keeps its odometry pose");
    }

    #[test]
    fn requests_are_validated_with_reasons() {
        let mut e = engine();
        let b = e.localizer.map().bounds();
        let (r, snap) = e.handle_request(&ControlRequest::set_pose(1, 1e6, 0.0, 0.0, 0.5, 0.2), 0);
        assert!(!r.is_accepted() && !snap);
        assert_eq!(r.reason_code(), Some(ReasonCode::OutsideMap));
        assert!(
            r.reason_str().contains("outside the map"),
            "{}",
            r.reason_str()
        );
        let (r, _) = e.handle_request(&ControlRequest::set_pose(2, 1.0, 1.0, 0.0, 0.0, 0.2), 0);
        assert_eq!(r.reason_code(), Some(ReasonCode::InvalidValue));
        let (r, _) = e.handle_request(
            &ControlRequest::set_pose(3, 1.0, f64::NAN, 0.0, 0.5, 0.2),
            0,
        );
        assert_eq!(r.reason_code(), Some(ReasonCode::InvalidValue));
        let cx = 0.5 * (b.min_x_m + b.max_x_m);
        let cy = 0.5 * (b.min_y_m + b.max_y_m);
        let (r, _) = e.handle_request(&ControlRequest::set_pose(4, cx, cy, 0.3, 0.5, 0.2), 0);
        assert!(r.is_accepted(), "{}", r.reason_str());
        assert_eq!(r.request_id, 4);
        let unknown = ControlRequest {
            kind: 99,
            ..Default::default()
        };
        let (r, _) = e.handle_request(&unknown, 0);
        assert_eq!(r.reason_code(), Some(ReasonCode::UnknownKind));
        let (r, snap) = e.handle_request(&ControlRequest::new(ControlKind::BeliefSnapshot, 5), 0);
        assert!(r.is_accepted() && snap);
        let (r, _) = e.handle_request(&ControlRequest::new(ControlKind::GetStatus, 6), 0);
        assert_eq!(r.status.requests, 7);
        let (r, _) = e.handle_request(&ControlRequest::new(ControlKind::Relocalize, 7), 0);
        assert!(r.is_accepted());
    }

    /// Set-pose sigmas are 1 σ, as AMCL's initial pose: a pose set with σ
    /// is published back with a position σ of at least σ, wider only by the grid's fixed band
    /// (top threshold, box margin, one cell), for a small and a large σ alike.
    #[test]
    fn a_pose_set_with_sigma_is_published_with_about_that_sigma() {
        let mut e = engine();
        let b = e.localizer.map().bounds();
        let (cx, cy) = (0.5 * (b.min_x_m + b.max_x_m), 0.5 * (b.min_y_m + b.max_y_m));
        let cell_m = e.localizer.config().grid.build.cell_size_m;
        for (i, sigma_m) in [0.3, 1.0].into_iter().enumerate() {
            let req = ControlRequest::set_pose(i as u64 + 1, cx, cy, 0.3, sigma_m, 0.1);
            let (r, _) = e.handle_request(&req, 0);
            assert!(r.is_accepted(), "{}", r.reason_str());
            let cov = fuzzyloc_core::covariance::pose_covariance(e.localizer.estimate(), &b);
            for (axis, var) in [("x", cov.m[0][0]), ("y", cov.m[1][1])] {
                let s = var.sqrt();
                // Never less than σ; wider only by the grid's own band: the cells above the
                // top threshold outside the box (h falls 1 per metre there), the box margin
                // and one cell of quantisation, whatever σ is.
                let g = &e.localizer.config().grid;
                let band_m = f64::from(1.0 - g.estimate.top_threshold)
                    + (g.estimate.box_margin_cells as f64 + 1.0) * cell_m;
                let slack = band_m * fuzzyloc_core::covariance::UNIFORM_SIGMA_PER_HALF_WIDTH;
                assert!(
                    s >= sigma_m - 1e-9 && s <= sigma_m + slack + 1e-9,
                    "σ {sigma_m} m set, σ{axis} {s} m published (cell {cell_m} m)"
                );
            }
        }
    }

    /// Set-pose numbers out of their documented ranges are refused, naming
    /// the field, without 300-digit numbers; the edges of the ranges are accepted.
    #[test]
    fn set_pose_sigmas_and_heading_are_range_checked() {
        let mut e = engine();
        let b = e.localizer.map().bounds();
        let (cx, cy) = (0.5 * (b.min_x_m + b.max_x_m), 0.5 * (b.min_y_m + b.max_y_m));
        for (i, (h, sxy, sh, field)) in [
            (0.0, 1e300, 0.2, "sigma_xy_m"),
            (0.0, 1e-300, 0.2, "sigma_xy_m"),
            (1e20, 0.5, 0.2, "heading_rad"),
            (0.0, 0.5, 1e-300, "sigma_heading_rad"),
            (0.0, 0.5, 4.0, "sigma_heading_rad"),
        ]
        .into_iter()
        .enumerate()
        {
            let req = ControlRequest::set_pose(i as u64, cx, cy, h, sxy, sh);
            let (r, _) = e.handle_request(&req, 0);
            assert_eq!(r.reason_code(), Some(ReasonCode::InvalidValue), "{field}");
            assert!(r.reason_str().contains(field), "{}", r.reason_str());
            assert!(r.reason_str().len() < 120, "{}", r.reason_str());
        }
        let (r, _) = e.handle_request(&ControlRequest::set_pose(9, 1e300, cy, 0.0, 0.5, 0.2), 0);
        assert_eq!(r.reason_code(), Some(ReasonCode::OutsideMap));
        assert!(r.reason_str().contains("1.000e300"), "{}", r.reason_str());
        let pi = std::f64::consts::PI;
        for (sxy, sh) in [(0.01, pi), (1000.0, 0.1f64.to_radians())] {
            let req = ControlRequest::set_pose(10, cx, cy, -4.0 * pi, sxy, sh);
            let (r, _) = e.handle_request(&req, 0);
            assert!(r.is_accepted(), "{sxy} {sh}: {}", r.reason_str());
        }
    }

    #[test]
    fn a_saved_pose_from_another_map_is_refused() {
        let mut e = engine();
        let saved = SavedPose {
            map: "basement".into(),
            x_m: 1.0,
            y_m: 1.0,
            heading_rad: 0.0,
            reliability: 1.0,
            saved_unix_s: 1000.0,
            odometry: None,
        };
        assert!(e
            .start_from(&saved, 1001.0)
            .unwrap_err()
            .contains("basement"));
    }

    /// A saved pose is used only when recent (it carries its time), is a
    /// prior (not localized before the scans confirm it), and is moved by the odometry of the
    /// time the daemon was down when the same hw process kept publishing.
    #[test]
    fn a_saved_pose_is_a_recent_prior_moved_by_the_odometry_since() {
        let saved = SavedPose {
            map: "office".into(),
            x_m: 2.0,
            y_m: 4.85,
            heading_rad: 0.0,
            reliability: 0.99,
            saved_unix_s: 10_000.0,
            odometry: Some(SavedOdometry {
                seq: 100,
                x_m: 5.0,
                y_m: 1.0,
                heading_rad: 0.0,
            }),
        };
        let mut e = engine();
        let err = e.start_from(&saved, 10_000.0 + 121.0).unwrap_err();
        assert!(
            err.contains("121 s old") && err.contains("state_max_age_s = 120"),
            "{err}"
        );
        let no_time = SavedPose {
            saved_unix_s: 0.0,
            ..saved.clone()
        };
        assert!(e
            .start_from(&no_time, 10_000.0)
            .unwrap_err()
            .contains("no time"));
        e.start_from(&saved, 10_008.0).unwrap();
        assert!(e.localizer.prior_pending());
        assert!(
            !e.localizer.estimate().localized,
            "a prior is not a measurement"
        );
        // The hw process kept running: 3 m forward in its odometry frame since the save.
        let s = OdometrySample {
            seq: 180,
            stamp_ns: 1,
            x_m: 8.0,
            y_m: 1.0,
            heading_rad: 0.0,
            ..Default::default()
        };
        e.push_odometry(&s);
        let p = e.localizer.estimate().pose;
        assert!(
            (p.x_m - 5.0).abs() < 0.2 && (p.y_m - 4.85).abs() < 0.2,
            "{p:?}"
        );
        // A restarted hw (lower seq): the motion is unknown, the saved pose stays as it is.
        let mut e = engine();
        e.start_from(&saved, 10_008.0).unwrap();
        e.push_odometry(&OdometrySample { seq: 3, ..s });
        let p = e.localizer.estimate().pose;
        assert!((p.x_m - 2.0).abs() < 0.2, "{p:?}");
    }
}
