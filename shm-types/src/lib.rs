//! fuzzyloc-shm: the shared-memory message types and the iceoryx2 service definitions used by
//! every fuzzyloc process (hw, replay, emulator, daemon, client, CLI, bench).
//!
//! # Rules (why this crate exists)
//! * Every payload is `#[repr(C)]`, [`ZeroCopySend`], carries an explicit versioned
//!   `#[type_name("fuzzyloc.X.v1")]` (iceoryx2 compares the name, size and alignment on open, not
//!   the field layout) and has its size asserted at compile time. Padding is explicit (`_pad`).
//!   A layout change MUST bump the `.vN` suffix.
//! * No `bool`, enums, `Option`, `Vec` or pointers in shared memory: flags and kinds are `u32`
//!   with named constants and checked accessors, so a garbage byte can never be undefined behaviour.
//! * Time stamps are `CLOCK_MONOTONIC` nanoseconds ([`now_ns`]) so that latencies measured across
//!   processes on one machine are meaningful.
//! * The first creator of an iceoryx2 service fixes its QoS, so every service is built by exactly
//!   one function in [`services`]; no process may call `service_builder` for a fuzzyloc service
//!   itself.
//!
//! This crate must not depend on `fuzzyloc-core` (the client library uses it without the core).

pub mod control;
pub mod services;

pub use control::{
    ControlKind, ControlRequest, ControlResponse, ReasonCode, REASON_LEN,
    SET_POSE_MAX_ABS_HEADING_RAD, SET_POSE_SIGMA_HEADING_RAD, SET_POSE_SIGMA_XY_M,
};
pub use iceoryx2;
pub use services::{
    ClientCapacity, Ipc, Root, ServiceError, Topic, TopicPublisher, TopicSubscriber,
    MAX_CLIENT_CAPACITY,
};

use iceoryx2::prelude::ZeroCopySend;

/// Most beams a [`LaserScan`] can carry (a SICK LMS 2xx at 0.25° over 180° has 721).
pub const MAX_BEAMS: usize = 1024;

/// A number for a message: plain when it reads well, else 4 significant digits in exponent
/// form, so a refusal of `1e300` never prints 300 digits.
pub fn short_number(v: f64) -> String {
    if v == 0.0 || !v.is_finite() || (1e-3..1e6).contains(&v.abs()) {
        format!("{v}")
    } else {
        format!("{v:.3e}")
    }
}
/// Most hypotheses in a [`PoseEstimate`] (equal to `fuzzyloc_core::localizer::MAX_HYPOTHESES`;
/// the daemon asserts the equality at compile time).
pub const MAX_HYPOTHESES: usize = 8;
/// Most segments in an [`LpsSegments`] message (the rest are dropped, oldest-seen last).
pub const MAX_LPS_SEGMENTS: usize = 128;

/// Monotonic clock in nanoseconds (`CLOCK_MONOTONIC`), the time base of every stamp.
pub fn now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes into the timespec we own; CLOCK_MONOTONIC always exists.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// A scan with more beams than [`MAX_BEAMS`] cannot be published.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("scan has {n_beams} beams, more than MAX_BEAMS = {MAX_BEAMS}")]
pub struct TooManyBeams {
    pub n_beams: usize,
}

/// One laser sweep (`fuzzyloc/<root>/scan`). Beam `i < n_ranges` points at
/// `start_angle_rad + i·increment_rad` in the laser frame. **An invalid beam (no return, dazzle,
/// max range) is NaN**; entries at `i ≥ n_ranges` are unused (NaN by convention).
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("fuzzyloc.LaserScan.v1")]
pub struct LaserScan {
    /// Acquisition time (monotonic ns).
    pub stamp_ns: u64,
    /// Publisher's sequence number, +1 per scan; gaps mean lost or skipped scans.
    pub seq: u64,
    pub start_angle_rad: f64,
    pub increment_rad: f64,
    pub max_range_m: f64,
    pub n_ranges: u32,
    pub _pad: u32,
    pub ranges_m: [f32; MAX_BEAMS],
}
const _: () = assert!(core::mem::size_of::<LaserScan>() == 4144);

impl Default for LaserScan {
    fn default() -> Self {
        LaserScan {
            stamp_ns: 0,
            seq: 0,
            start_angle_rad: 0.0,
            increment_rad: 0.0,
            max_range_m: 0.0,
            n_ranges: 0,
            _pad: 0,
            ranges_m: [f32::NAN; MAX_BEAMS],
        }
    }
}

impl LaserScan {
    /// The used beams (`n_ranges` clamped to [`MAX_BEAMS`], so a corrupt count cannot overrun).
    pub fn ranges(&self) -> &[f32] {
        &self.ranges_m[..(self.n_ranges as usize).min(MAX_BEAMS)]
    }

    /// Copies `ranges` in (invalid beams should already be NaN) and marks the rest unused.
    pub fn set_ranges(&mut self, ranges: &[f32]) -> Result<(), TooManyBeams> {
        if ranges.len() > MAX_BEAMS {
            return Err(TooManyBeams {
                n_beams: ranges.len(),
            });
        }
        self.ranges_m[..ranges.len()].copy_from_slice(ranges);
        self.ranges_m[ranges.len()..].fill(f32::NAN);
        self.n_ranges = ranges.len() as u32;
        Ok(())
    }

    /// True when `n_ranges` fits and the geometry is finite with a positive max range.
    pub fn is_well_formed(&self) -> bool {
        (self.n_ranges as usize) <= MAX_BEAMS
            && self.start_angle_rad.is_finite()
            && self.increment_rad.is_finite()
            && self.max_range_m.is_finite()
            && self.max_range_m > 0.0
    }
}

/// Where an [`OdometrySample`] comes from ([`OdometrySample::source`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OdometrySource {
    /// Wheel encoders (Arduino bridge): `left_m`/`right_m` are meaningful.
    Wheels,
    /// A base that reports translation and rotation (rFLEX).
    Rflex,
    /// The simulator / emulator.
    Sim,
    /// A recorded log (CARMEN replay).
    Replay,
}

impl OdometrySource {
    pub const fn code(self) -> u32 {
        match self {
            OdometrySource::Wheels => 1,
            OdometrySource::Rflex => 2,
            OdometrySource::Sim => 3,
            OdometrySource::Replay => 4,
        }
    }
    pub const fn from_code(code: u32) -> Option<OdometrySource> {
        match code {
            1 => Some(OdometrySource::Wheels),
            2 => Some(OdometrySource::Rflex),
            3 => Some(OdometrySource::Sim),
            4 => Some(OdometrySource::Replay),
            _ => None,
        }
    }
}

/// Dead reckoning (`fuzzyloc/<root>/odometry`): the **cumulative** pose in the odometry frame
/// integrated by the hw process with the paper's eq. 1–3 (`fuzzyloc_core::Displacement`), plus
/// the cumulative raw values. A consumer takes the displacement between two samples with
/// `Displacement::between(pose(a), pose(b))`, so a lost sample loses no motion.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("fuzzyloc.OdometrySample.v1")]
pub struct OdometrySample {
    /// Time of the encoder reading (monotonic ns).
    pub stamp_ns: u64,
    pub seq: u64,
    pub x_m: f64,
    pub y_m: f64,
    /// Cumulative heading, NOT wrapped (turning twice gives 4π).
    pub heading_rad: f64,
    /// Cumulative distance of the left / right wheel (0 when the source has no wheels).
    pub left_m: f64,
    pub right_m: f64,
    /// Cumulative signed path length and rotation.
    pub translation_m: f64,
    pub rotation_rad: f64,
    /// [`OdometrySource::code`].
    pub source: u32,
    pub _pad: u32,
}
const _: () = assert!(core::mem::size_of::<OdometrySample>() == 80);

impl OdometrySample {
    pub fn source(&self) -> Option<OdometrySource> {
        OdometrySource::from_code(self.source)
    }
    pub fn is_finite(&self) -> bool {
        self.x_m.is_finite() && self.y_m.is_finite() && self.heading_rad.is_finite()
    }
}

/// One mode of the belief (a connected component of the top region), world frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("fuzzyloc.Hypothesis.v1")]
pub struct Hypothesis {
    pub x_m: f64,
    pub y_m: f64,
    pub heading_rad: f64,
    pub box_min_x_m: f64,
    pub box_min_y_m: f64,
    pub box_max_x_m: f64,
    pub box_max_y_m: f64,
    /// Highest cell possibility of the component (before normalisation).
    pub peak: f64,
    pub n_cells: u32,
    pub _pad: u32,
}
const _: () = assert!(core::mem::size_of::<Hypothesis>() == 72);

/// [`PoseEstimate::flags`]: the scan had no usable segment, the belief was only predicted.
pub const POSE_FLAG_ONLY_PREDICTED: u32 = 1;
/// [`PoseEstimate::flags`]: odometry since the previous scan was rejected (absurd / NaN).
pub const POSE_FLAG_ODOMETRY_REJECTED: u32 = 2;
/// [`PoseEstimate::flags`]: no odometry sample was available for this scan.
pub const POSE_FLAG_NO_ODOMETRY: u32 = 4;
/// [`PoseEstimate::flags`]: published without a new scan (none for longer than the daemon's
/// stale delay): the last scan's pose with its reliability decayed, never localized.
pub const POSE_FLAG_NO_SCAN: u32 = 8;

/// The localizer's output after one scan (`fuzzyloc/<root>/pose`), world frame. Version 1,
/// still published for v1 readers; [`PoseEstimateV2`] (`pose_v2`) embeds it and adds the
/// covariance and the odometry pose.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("fuzzyloc.PoseEstimate.v1")]
pub struct PoseEstimate {
    /// The daemon's pose sequence number (+1 per published pose).
    pub seq: u64,
    /// Time of the scan this estimate refers to (monotonic ns).
    pub scan_stamp_ns: u64,
    /// When the daemon published it (monotonic ns).
    pub publish_stamp_ns: u64,
    /// `seq` of the scan used, and of the newest odometry sample used (0 = none).
    pub scan_seq: u64,
    pub odometry_seq: u64,
    pub x_m: f64,
    pub y_m: f64,
    pub heading_rad: f64,
    /// α-cut width of the heading at the estimate.
    pub heading_width_rad: f64,
    pub box_min_x_m: f64,
    pub box_min_y_m: f64,
    pub box_max_x_m: f64,
    pub box_max_y_m: f64,
    /// `max h − max b` before normalisation (the paper's reliability: the highest cell height
    /// minus the highest bias).
    pub reliability: f64,
    /// `1 − box area / map area`.
    pub focus: f64,
    /// Time spent in `Localizer::handle_scan` (the core cycle).
    pub cycle_ns: u64,
    /// Time from taking the scan out of shared memory to publishing this estimate.
    pub total_ns: u64,
    /// Scans dropped since the previous pose (arrived faster than processed, or lost).
    pub skipped_scans: u32,
    /// 1 when there is one mode with high reliability, else 0.
    pub localized: u32,
    /// `POSE_FLAG_*` bits.
    pub flags: u32,
    pub n_hypotheses: u32,
    pub n_segments_extracted: u32,
    pub n_segments_lps: u32,
    pub n_segments_observed: u32,
    pub _pad: u32,
    pub hypotheses: [Hypothesis; MAX_HYPOTHESES],
}
const _: () = assert!(core::mem::size_of::<PoseEstimate>() == 168 + 72 * MAX_HYPOTHESES);

impl PoseEstimate {
    pub fn is_localized(&self) -> bool {
        self.localized != 0
    }
    /// The valid hypotheses (count clamped to the array).
    pub fn hypotheses(&self) -> &[Hypothesis] {
        &self.hypotheses[..(self.n_hypotheses as usize).min(MAX_HYPOTHESES)]
    }
}

/// A planar rigid transform or pose (x, y, yaw): what a TF tree carries in 2-D. Plain Rust, not
/// a shared-memory payload (this crate does not depend on the core's `Pose2`).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Transform2 {
    pub x_m: f64,
    pub y_m: f64,
    pub heading_rad: f64,
}

impl Transform2 {
    pub const IDENTITY: Transform2 = Transform2 {
        x_m: 0.0,
        y_m: 0.0,
        heading_rad: 0.0,
    };

    pub fn new(x_m: f64, y_m: f64, heading_rad: f64) -> Self {
        Self {
            x_m,
            y_m,
            heading_rad,
        }
    }

    /// `self ∘ other`: `other` expressed in this transform's frame (heading wrapped to (−π, π]).
    pub fn compose(&self, other: &Transform2) -> Transform2 {
        let (s, c) = self.heading_rad.sin_cos();
        Transform2 {
            x_m: self.x_m + c * other.x_m - s * other.y_m,
            y_m: self.y_m + s * other.x_m + c * other.y_m,
            heading_rad: wrap_angle_rad(self.heading_rad + other.heading_rad),
        }
    }

    /// The inverse: the parent frame expressed in this frame.
    pub fn inverse(&self) -> Transform2 {
        let (s, c) = self.heading_rad.sin_cos();
        Transform2 {
            x_m: -(c * self.x_m + s * self.y_m),
            y_m: s * self.x_m - c * self.y_m,
            heading_rad: wrap_angle_rad(-self.heading_rad),
        }
    }
}

/// Wraps an angle to (−π, π].
pub fn wrap_angle_rad(a_rad: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    let mut a = a_rad % TAU;
    if a <= -PI {
        a += TAU;
    } else if a > PI {
        a -= TAU;
    }
    a
}

/// The localizer's output with what a planner and a TF tree need besides the v1 fields
/// (`fuzzyloc/<root>/pose_v2`; the daemon still publishes the v1 part alone on `pose`, so v1
/// readers keep working).
///
/// * `covariance`: 3 × 3 over (x_m, y_m, heading_rad), row-major, m², m·rad, rad², **1 σ**
///   semantics, mapped from the box, heading width and hypotheses by
///   `fuzzyloc_core::covariance` (documented there and in docs/decisions.md). The position's
///   2σ ellipse is the set with `eᵀ Σxy⁻¹ e ≤ 4` ([`PoseEstimateV2::within_sigmas`]).
/// * `odom_*`: the odometry pose (odometry frame, as the `odometry` topic reports it: heading
///   cumulative, not wrapped), interpolated to `scan_stamp_ns`, that the estimate was computed
///   against. With it `map→odom = pose ∘ odom⁻¹` (REP-105), [`PoseEstimateV2::map_to_odom`].
///   Only meaningful when `odom_valid` is 1 (no odometry sample had arrived otherwise).
///
/// It dereferences to the v1 [`PoseEstimate`] it embeds, so `p.x_m` or `p.is_localized()` read
/// as before (a v2 message *is* a v1 message plus fields: the layout nests it unchanged).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("fuzzyloc.PoseEstimate.v2")]
pub struct PoseEstimateV2 {
    /// Every v1 field, unchanged.
    pub estimate: PoseEstimate,
    pub covariance: [f64; 9],
    pub odom_x_m: f64,
    pub odom_y_m: f64,
    pub odom_heading_rad: f64,
    /// 1 when the `odom_*` fields hold the odometry pose, 0 when no odometry had arrived.
    pub odom_valid: u32,
    pub _pad: u32,
}
const _: () = assert!(
    core::mem::size_of::<PoseEstimateV2>() == core::mem::size_of::<PoseEstimate>() + 72 + 24 + 8
);

impl core::ops::Deref for PoseEstimateV2 {
    type Target = PoseEstimate;
    fn deref(&self) -> &PoseEstimate {
        &self.estimate
    }
}

impl core::ops::DerefMut for PoseEstimateV2 {
    fn deref_mut(&mut self) -> &mut PoseEstimate {
        &mut self.estimate
    }
}

impl PoseEstimateV2 {
    /// The covariance as rows: `cov()[i][j]` over (x, y, yaw).
    pub fn cov(&self) -> [[f64; 3]; 3] {
        let c = &self.covariance;
        [[c[0], c[1], c[2]], [c[3], c[4], c[5]], [c[6], c[7], c[8]]]
    }
    /// σ of x, y (metres) and yaw (radians): square roots of the diagonal.
    pub fn sigmas(&self) -> (f64, f64, f64) {
        let s = |v: f64| v.max(0.0).sqrt();
        (
            s(self.covariance[0]),
            s(self.covariance[4]),
            s(self.covariance[8]),
        )
    }
    /// Whether the position (x_m, y_m) lies inside the `k`-σ ellipse of the covariance.
    pub fn within_sigmas(&self, x_m: f64, y_m: f64, k: f64) -> bool {
        let (a, b, d) = (self.covariance[0], self.covariance[1], self.covariance[4]);
        let det = a * d - b * b;
        let (dx, dy) = (x_m - self.x_m, y_m - self.y_m);
        det > 0.0 && (d * dx * dx - 2.0 * b * dx * dy + a * dy * dy) <= k * k * det
    }
    /// The estimate as a transform (robot in the map frame).
    pub fn map_pose(&self) -> Transform2 {
        Transform2::new(self.x_m, self.y_m, self.heading_rad)
    }
    /// The odometry pose the estimate was computed against (robot in the odometry frame),
    /// `None` when no odometry had arrived.
    pub fn odom_pose(&self) -> Option<Transform2> {
        (self.odom_valid != 0)
            .then(|| Transform2::new(self.odom_x_m, self.odom_y_m, self.odom_heading_rad))
    }
    /// map→odom (REP-105): the odometry frame expressed in the map frame,
    /// `pose ∘ odom⁻¹`, so that `map_to_odom ∘ odom = pose`. `None` without odometry.
    pub fn map_to_odom(&self) -> Option<Transform2> {
        self.odom_pose()
            .map(|odom| self.map_pose().compose(&odom.inverse()))
    }
}

/// Number of `f32` layers in a belief snapshot.
pub const BELIEF_LAYERS: u32 = 5;
/// Layer index: cell possibility (height) of the trapezoid, 0..1.
pub const BELIEF_LAYER_HEIGHT: u32 = 0;
/// Layer index: heading of the trapezoid's centre, radians.
pub const BELIEF_LAYER_CENTRE: u32 = 1;
/// Layer index: full core width of the heading trapezoid, radians.
pub const BELIEF_LAYER_CORE: u32 = 2;
/// Layer index: full support width of the heading trapezoid, radians.
pub const BELIEF_LAYER_SUPPORT: u32 = 3;
/// Layer index: bias (uniform floor) of the cell.
pub const BELIEF_LAYER_BIAS: u32 = 4;

/// Header of a belief snapshot (`fuzzyloc/<root>/belief`, payload `[f32]`).
///
/// **Layout of the slice: separate layers** (structure of arrays, like the core's grid):
/// `n_layers · width · height` floats; the value of layer `k` at cell `(row, col)` is at
/// `k·width·height + row·width + col`, row along +y. Layers are `BELIEF_LAYER_*`.
/// The world position of the centre of cell `(row, col)` is
/// `(origin_x_m + col·cell_size_m, origin_y_m + row·cell_size_m)`.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("fuzzyloc.BeliefHeader.v1")]
pub struct BeliefHeader {
    /// Time of the scan after which the grid was taken (monotonic ns).
    pub stamp_ns: u64,
    /// Snapshot sequence number, and the `seq` of the pose/scan it belongs to.
    pub seq: u64,
    pub pose_seq: u64,
    pub scan_seq: u64,
    pub width: u32,
    pub height: u32,
    pub n_layers: u32,
    pub _pad: u32,
    pub cell_size_m: f64,
    /// World coordinates of the CENTRE of cell (0, 0).
    pub origin_x_m: f64,
    pub origin_y_m: f64,
}
const _: () = assert!(core::mem::size_of::<BeliefHeader>() == 72);

impl BeliefHeader {
    pub fn n_cells(&self) -> usize {
        self.width as usize * self.height as usize
    }
    /// Expected slice length in floats.
    pub fn n_floats(&self) -> usize {
        self.n_cells() * self.n_layers as usize
    }
    /// The floats of layer `k` out of a slice, if the slice is long enough.
    pub fn layer<'a>(&self, slice: &'a [f32], k: u32) -> Option<&'a [f32]> {
        if k >= self.n_layers {
            return None;
        }
        let n = self.n_cells();
        slice.get(k as usize * n..(k as usize + 1) * n)
    }
}

/// [`LpsSegment::flags`]: the segment passed the wall filter (it feeds the grid).
pub const LPS_FLAG_WALL: u32 = 1;

/// One fuzzy segment of the local perceptual state, robot frame (f32: for viewers only).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("fuzzyloc.LpsSegment.v1")]
pub struct LpsSegment {
    pub rho_m: f32,
    pub phi_rad: f32,
    pub rho_core_m: f32,
    pub rho_support_m: f32,
    pub phi_core_rad: f32,
    pub phi_support_rad: f32,
    pub start_x_m: f32,
    pub start_y_m: f32,
    pub end_x_m: f32,
    pub end_y_m: f32,
    pub n_points: u32,
    pub n_observations: u32,
    pub scans_since_seen: u32,
    /// `LPS_FLAG_*` bits.
    pub flags: u32,
}
const _: () = assert!(core::mem::size_of::<LpsSegment>() == 56);

/// The LPS after a scan (`fuzzyloc/<root>/lps`), with the robot pose estimated at that time so a
/// viewer can draw the segments in the world.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("fuzzyloc.LpsSegments.v1")]
pub struct LpsSegments {
    pub stamp_ns: u64,
    pub scan_seq: u64,
    pub pose_seq: u64,
    pub robot_x_m: f64,
    pub robot_y_m: f64,
    pub robot_heading_rad: f64,
    pub n_segments: u32,
    /// Segments that did not fit into [`MAX_LPS_SEGMENTS`].
    pub n_dropped: u32,
    pub segments: [LpsSegment; MAX_LPS_SEGMENTS],
}
const _: () = assert!(core::mem::size_of::<LpsSegments>() == 56 + 56 * MAX_LPS_SEGMENTS);

impl Default for LpsSegments {
    fn default() -> Self {
        LpsSegments {
            stamp_ns: 0,
            scan_seq: 0,
            pose_seq: 0,
            robot_x_m: 0.0,
            robot_y_m: 0.0,
            robot_heading_rad: 0.0,
            n_segments: 0,
            n_dropped: 0,
            segments: [LpsSegment::default(); MAX_LPS_SEGMENTS],
        }
    }
}

impl LpsSegments {
    pub fn segments(&self) -> &[LpsSegment] {
        &self.segments[..(self.n_segments as usize).min(MAX_LPS_SEGMENTS)]
    }
}

/// Ground truth of a simulated robot (`fuzzyloc/<root>/truth`, emulator → bench), world frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("fuzzyloc.Truth.v1")]
pub struct Truth {
    pub stamp_ns: u64,
    pub seq: u64,
    /// `seq` of the scan taken at this pose (0 when the sample is not tied to a scan).
    pub scan_seq: u64,
    pub x_m: f64,
    pub y_m: f64,
    pub heading_rad: f64,
}
const _: () = assert!(core::mem::size_of::<Truth>() == 48);

/// [`HwStatus::devices`] bit: the laser is connected and streaming.
pub const HW_DEVICE_LASER: u32 = 1;
/// [`HwStatus::devices`] bit: the odometry source is connected and streaming.
pub const HW_DEVICE_ODOMETRY: u32 = 2;

/// Counters of the hw process (`fuzzyloc/<root>/hw_status`), all cumulative since its start.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("fuzzyloc.HwStatus.v1")]
pub struct HwStatus {
    pub stamp_ns: u64,
    pub seq: u64,
    pub uptime_ns: u64,
    /// Telegrams decoded successfully (all devices).
    pub telegrams: u64,
    pub crc_errors: u64,
    /// Times the deframer lost sync and searched for the next frame start.
    pub resyncs: u64,
    pub naks: u64,
    pub reconnects: u64,
    /// Samples lost in the hw process: invalid content, queue full, publish failure, and scans
    /// missing from the LMS stream (CRC errors, garbage, an unplugged cable: gaps in the scan
    /// timing, `SessionCounters::scans_missed`).
    pub dropped: u64,
    pub scans_published: u64,
    pub odometry_published: u64,
    /// hw-defined code of the most recent error (0 = none), see fuzzyloc-hw.
    pub last_error_code: u32,
    /// `HW_DEVICE_*` bits.
    pub devices: u32,
}
const _: () = assert!(core::mem::size_of::<HwStatus>() == 96);

/// [`DaemonStatus::state`]: the daemon has a localizer but has not processed a scan yet.
pub const DAEMON_STATE_WAITING: u32 = 1;
/// [`DaemonStatus::state`]: scans are being processed.
pub const DAEMON_STATE_RUNNING: u32 = 2;
/// [`DaemonStatus::state`]: no scan for longer than the watchdog (hw silent).
pub const DAEMON_STATE_NO_INPUT: u32 = 3;
/// [`DaemonStatus::state`]: the daemon is building the grid for its map (a large map takes
/// seconds); no pose yet. The build's progress is in the state's upper 16 bits
/// ([`DaemonStatus::building_permille`]); [`DaemonStatus::state_code`] gives the code alone.
pub const DAEMON_STATE_BUILDING: u32 = 4;
/// The bits of [`DaemonStatus::state`] that hold the `DAEMON_STATE_*` code.
pub const DAEMON_STATE_CODE_MASK: u32 = 0xffff;

/// The daemon's health (`fuzzyloc/<root>/daemon_status`, 1 Hz, and in `GetStatus` replies).
/// Cycle statistics are over the whole run (log-bucket histogram, ≤ 3 % relative error).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("fuzzyloc.DaemonStatus.v1")]
pub struct DaemonStatus {
    pub stamp_ns: u64,
    pub seq: u64,
    pub uptime_ns: u64,
    /// Core cycle (`handle_scan`) percentiles and maximum.
    pub cycle_p50_ns: u64,
    pub cycle_p99_ns: u64,
    pub cycle_max_ns: u64,
    /// Whole per-scan processing (receive → publish) minus the core cycle, p99.
    pub overhead_p99_ns: u64,
    /// The cycle budget and how often the whole processing exceeded it.
    pub budget_ns: u64,
    pub overruns: u64,
    pub scans_seen: u64,
    pub scans_processed: u64,
    pub scans_skipped: u64,
    /// Scans refused as malformed (bad count, non-finite geometry).
    pub scans_rejected: u64,
    pub odometry_seen: u64,
    pub odometry_rejected: u64,
    pub requests: u64,
    pub beliefs_published: u64,
    pub last_scan_seq: u64,
    pub x_m: f64,
    pub y_m: f64,
    pub heading_rad: f64,
    pub reliability: f64,
    pub localized: u32,
    /// `DAEMON_STATE_*` in the lower 16 bits; with [`DAEMON_STATE_BUILDING`], the build's
    /// progress in per mille in the upper 16 (0 for every other state). The progress rides in
    /// this field so that the layout, and every reader of `.v1`, stays as it was.
    pub state: u32,
}
const _: () = assert!(core::mem::size_of::<DaemonStatus>() == 184);

impl DaemonStatus {
    pub fn is_localized(&self) -> bool {
        self.localized != 0
    }
    /// The `DAEMON_STATE_*` code, without the build's progress.
    pub fn state_code(&self) -> u32 {
        self.state & DAEMON_STATE_CODE_MASK
    }
    /// While the daemon builds its grid: how far it has come, per mille (at most 1000).
    pub fn building_permille(&self) -> Option<u32> {
        (self.state_code() == DAEMON_STATE_BUILDING).then(|| (self.state >> 16).min(1000))
    }
    /// Marks the status as building, `permille` of the way (clamped to 1000).
    pub fn set_building(&mut self, permille: u32) {
        self.state = DAEMON_STATE_BUILDING | (permille.min(1000) << 16);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn type_names_are_versioned_and_explicit() {
        // SAFETY: type_name() is only unsafe because implementors promise the layout; we read it.
        let names = unsafe {
            [
                LaserScan::type_name(),
                OdometrySample::type_name(),
                PoseEstimate::type_name(),
                PoseEstimateV2::type_name(),
                BeliefHeader::type_name(),
                LpsSegments::type_name(),
                Truth::type_name(),
                HwStatus::type_name(),
                DaemonStatus::type_name(),
                ControlRequest::type_name(),
                ControlResponse::type_name(),
            ]
        };
        for n in names {
            assert!(n.starts_with("fuzzyloc.") && n.contains(".v"), "{n}");
        }
        assert_eq!(names[0], "fuzzyloc.LaserScan.v1");
        assert_eq!(names[2], "fuzzyloc.PoseEstimate.v1");
        assert_eq!(names[3], "fuzzyloc.PoseEstimate.v2");
    }

    #[test]
    fn the_build_progress_rides_in_the_state_without_changing_the_other_codes() {
        let mut s = DaemonStatus {
            state: DAEMON_STATE_RUNNING,
            ..Default::default()
        };
        assert_eq!(
            (s.state_code(), s.building_permille()),
            (DAEMON_STATE_RUNNING, None)
        );
        s.set_building(420);
        assert_eq!(s.state_code(), DAEMON_STATE_BUILDING);
        assert_eq!(s.building_permille(), Some(420));
        s.set_building(5000);
        assert_eq!(s.building_permille(), Some(1000));
        s.set_building(0);
        assert_eq!(s.state, DAEMON_STATE_BUILDING);
    }

    #[test]
    fn scan_ranges_round_trip_and_clamp() {
        let mut s = LaserScan::default();
        s.set_ranges(&[1.0, f32::NAN, 3.0]).unwrap();
        assert_eq!(s.n_ranges, 3);
        assert_eq!(s.ranges()[0], 1.0);
        assert!(s.ranges()[1].is_nan());
        assert!(s.ranges_m[3].is_nan());
        let err = s.set_ranges(&[0.0; MAX_BEAMS + 1]).unwrap_err();
        assert_eq!(err.n_beams, MAX_BEAMS + 1);
        assert_eq!(s.n_ranges, 3, "a refused set leaves the scan unchanged");
        s.n_ranges = u32::MAX; // corrupt count from shm
        assert_eq!(s.ranges().len(), MAX_BEAMS);
        assert!(!s.is_well_formed());
    }

    #[test]
    fn belief_layers_index_separate_planes() {
        let h = BeliefHeader {
            width: 3,
            height: 2,
            n_layers: BELIEF_LAYERS,
            ..Default::default()
        };
        let slice: Vec<f32> = (0..h.n_floats()).map(|i| i as f32).collect();
        assert_eq!(h.n_floats(), 30);
        let centres = h.layer(&slice, BELIEF_LAYER_CENTRE).unwrap();
        assert_eq!(centres, &[6.0, 7.0, 8.0, 9.0, 10.0, 11.0]);
        assert!(h.layer(&slice, BELIEF_LAYERS).is_none());
        assert!(h.layer(&slice[..29], BELIEF_LAYER_BIAS).is_none());
    }

    #[test]
    fn odometry_source_codes_round_trip() {
        for s in [
            OdometrySource::Wheels,
            OdometrySource::Rflex,
            OdometrySource::Sim,
            OdometrySource::Replay,
        ] {
            assert_eq!(OdometrySource::from_code(s.code()), Some(s));
        }
        assert_eq!(OdometrySource::from_code(0), None);
        assert_eq!(OdometrySource::from_code(77), None);
    }

    fn v2(x: f64, y: f64, h: f64, odom: Option<(f64, f64, f64)>) -> PoseEstimateV2 {
        let mut p = PoseEstimateV2 {
            estimate: PoseEstimate {
                x_m: x,
                y_m: y,
                heading_rad: h,
                ..Default::default()
            },
            ..Default::default()
        };
        if let Some((ox, oy, oh)) = odom {
            (p.odom_x_m, p.odom_y_m, p.odom_heading_rad, p.odom_valid) = (ox, oy, oh, 1);
        }
        p
    }

    /// `map_to_odom ∘ odom = pose` (REP-105), within 1e-9, for poses all
    /// round the circle and cumulative (unwrapped) odometry headings.
    #[test]
    fn map_to_odom_composes_back_to_the_pose() {
        let cases = [
            ((3.0, 4.5, 0.3), (0.0, 0.0, 0.0)),
            ((-2.0, 7.25, 3.1), (10.0, -3.0, -2.9)),
            (
                (12.5, -1.0, -3.1),
                (-4.0, 2.0, 4.0 * std::f64::consts::PI + 0.2),
            ),
            ((0.1, 0.2, 1.5), (100.0, 250.0, -17.0)),
        ];
        for ((x, y, h), odom) in cases {
            let p = v2(x, y, h, Some(odom));
            let m2o = p.map_to_odom().unwrap();
            let back = m2o.compose(&p.odom_pose().unwrap());
            assert!(
                (back.x_m - x).abs() < 1e-9 && (back.y_m - y).abs() < 1e-9,
                "{back:?}"
            );
            assert!(
                wrap_angle_rad(back.heading_rad - h).abs() < 1e-9,
                "{back:?}"
            );
            let id = m2o.compose(&m2o.inverse());
            assert!(id.x_m.abs() < 1e-9 && id.y_m.abs() < 1e-9 && id.heading_rad.abs() < 1e-9);
        }
        // Identity odometry: map→odom is the pose itself.
        let p = v2(1.0, 2.0, 0.5, Some((0.0, 0.0, 0.0)));
        assert_eq!(p.map_to_odom(), Some(Transform2::new(1.0, 2.0, 0.5)));
        assert_eq!(v2(1.0, 2.0, 0.5, None).map_to_odom(), None);
    }

    #[test]
    fn v2_embeds_v1_and_reads_its_covariance() {
        let mut p = v2(1.0, 2.0, 0.0, None);
        p.estimate.seq = 7;
        p.covariance = [0.04, 0.0, 0.0, 0.0, 0.09, 0.0, 0.0, 0.0, 0.01];
        assert_eq!(p.seq, 7, "v1 fields read through the v2 message");
        let (sx, sy, sh) = p.sigmas();
        assert!((sx - 0.2).abs() < 1e-12 && (sy - 0.3).abs() < 1e-12 && (sh - 0.1).abs() < 1e-12);
        assert!(p.within_sigmas(1.399, 2.0, 2.0), "just inside 2σ along x");
        assert!(!p.within_sigmas(1.41, 2.0, 2.0));
        assert!(p.within_sigmas(1.0, 2.59, 2.0) && !p.within_sigmas(1.3, 2.45, 2.0));
        assert_eq!(p.cov()[1][1], 0.09);
        assert!(
            !PoseEstimateV2::default().within_sigmas(0.0, 0.0, 2.0),
            "no covariance"
        );
        // The embedded v1 part is the first bytes: a v1 message is the v2 prefix.
        assert_eq!(core::mem::offset_of!(PoseEstimateV2, estimate), 0);
    }

    #[test]
    fn clamped_accessors_never_overrun() {
        let p = PoseEstimate {
            n_hypotheses: 1000,
            ..Default::default()
        };
        assert_eq!(p.hypotheses().len(), MAX_HYPOTHESES);
        let l = LpsSegments {
            n_segments: 9999,
            ..Default::default()
        };
        assert_eq!(l.segments().len(), MAX_LPS_SEGMENTS);
    }
}
