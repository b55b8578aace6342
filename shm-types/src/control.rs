//! Control requests to the daemon over iceoryx2 request-response (`fuzzyloc/<root>/control`).
//!
//! The client sends a [`ControlRequest`] and then notifies the `control` event service (the
//! daemon sleeps in a WaitSet); the daemon answers with exactly one [`ControlResponse`] and
//! notifies the `control_reply` event service, so clients can wait without polling too.

use crate::DaemonStatus;
use iceoryx2::prelude::ZeroCopySend;

/// Length of the reason text buffer in a [`ControlResponse`] (UTF-8, NUL-padded).
pub const REASON_LEN: usize = 128;

/// What a request asks for ([`ControlRequest::kind`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ControlKind {
    /// Back to total ignorance: global localization.
    Relocalize,
    /// A known pose with uncertainty (like RViz's "2D Pose Estimate").
    SetPose,
    /// Publish a belief snapshot now on `fuzzyloc/<root>/belief`.
    BeliefSnapshot,
    /// Reply with the current [`DaemonStatus`].
    GetStatus,
}

impl ControlKind {
    pub const fn code(self) -> u32 {
        match self {
            ControlKind::Relocalize => 1,
            ControlKind::SetPose => 2,
            ControlKind::BeliefSnapshot => 3,
            ControlKind::GetStatus => 4,
        }
    }
    pub const fn from_code(code: u32) -> Option<ControlKind> {
        match code {
            1 => Some(ControlKind::Relocalize),
            2 => Some(ControlKind::SetPose),
            3 => Some(ControlKind::BeliefSnapshot),
            4 => Some(ControlKind::GetStatus),
            _ => None,
        }
    }
}

/// A control request. Only `SetPose` uses the pose fields (world frame).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("fuzzyloc.ControlRequest.v1")]
pub struct ControlRequest {
    /// [`ControlKind::code`].
    pub kind: u32,
    pub _pad: u32,
    /// Client-chosen id echoed in the response.
    pub request_id: u64,
    pub x_m: f64,
    pub y_m: f64,
    pub heading_rad: f64,
    /// Position uncertainty, 1 σ (as AMCL's initial pose), metres, > 0. The daemon starts
    /// from the box of that σ (half-width √3·σ, `fuzzyloc_core::covariance`).
    pub sigma_xy_m: f64,
    /// Heading uncertainty, 1 σ, radians, > 0 (interval ±√3·σ, at most ±π).
    pub sigma_heading_rad: f64,
}
const _: () = assert!(core::mem::size_of::<ControlRequest>() == 56);

/// Accepted range of a set-pose `sigma_xy_m`, metres: a centimetre to a building.
pub const SET_POSE_SIGMA_XY_M: (f64, f64) = (0.01, 1000.0);
/// Accepted range of a set-pose `sigma_heading_rad`: 0.1° to ±180°.
pub const SET_POSE_SIGMA_HEADING_RAD: (f64, f64) =
    (0.1 * core::f64::consts::PI / 180.0, core::f64::consts::PI);
/// Largest accepted |heading| of a set-pose, radians (±720°; beyond it the angle has lost its
/// precision, e.g. 1e20 rad).
pub const SET_POSE_MAX_ABS_HEADING_RAD: f64 = 4.0 * core::f64::consts::PI;

impl ControlRequest {
    /// Checks a set-pose request's numbers against the documented ranges (the map bounds are
    /// the daemon's to check). The message names the field and shows the value briefly.
    pub fn check_set_pose(&self) -> Result<(), String> {
        for (name, v) in [("x_m", self.x_m), ("y_m", self.y_m)] {
            if !v.is_finite() {
                return Err(format!("{name} must be a finite number, got {v}"));
            }
        }
        if !(self.heading_rad.is_finite() && self.heading_rad.abs() <= SET_POSE_MAX_ABS_HEADING_RAD)
        {
            return Err(format!(
                "heading_rad must be within ±{:.2} rad (±720°), got {}",
                SET_POSE_MAX_ABS_HEADING_RAD,
                crate::short_number(self.heading_rad)
            ));
        }
        let (lo, hi) = SET_POSE_SIGMA_XY_M;
        if !(self.sigma_xy_m >= lo && self.sigma_xy_m <= hi) {
            return Err(format!(
                "sigma_xy_m must be in [{lo}, {hi}] m, got {}",
                crate::short_number(self.sigma_xy_m)
            ));
        }
        let (lo, hi) = SET_POSE_SIGMA_HEADING_RAD;
        if !(self.sigma_heading_rad >= lo && self.sigma_heading_rad <= hi) {
            return Err(format!(
                "sigma_heading_rad must be in [{lo:.5}, {hi:.5}] rad (0.1° to 180°), got {}",
                crate::short_number(self.sigma_heading_rad)
            ));
        }
        Ok(())
    }
}

impl ControlRequest {
    pub fn new(kind: ControlKind, request_id: u64) -> Self {
        ControlRequest {
            kind: kind.code(),
            request_id,
            ..Default::default()
        }
    }
    pub fn set_pose(
        request_id: u64,
        x_m: f64,
        y_m: f64,
        heading_rad: f64,
        sigma_xy_m: f64,
        sigma_heading_rad: f64,
    ) -> Self {
        ControlRequest {
            kind: ControlKind::SetPose.code(),
            _pad: 0,
            request_id,
            x_m,
            y_m,
            heading_rad,
            sigma_xy_m,
            sigma_heading_rad,
        }
    }
    pub fn kind(&self) -> Option<ControlKind> {
        ControlKind::from_code(self.kind)
    }
}

/// Why a request was refused ([`ControlResponse::reason_code`]); 0 means accepted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReasonCode {
    Ok,
    /// `kind` is not a known [`ControlKind`].
    UnknownKind,
    /// The pose is outside the map bounds.
    OutsideMap,
    /// A value is NaN/∞ or a sigma is not positive.
    InvalidValue,
    /// The daemon failed internally (e.g. could not publish the snapshot).
    Internal,
    /// The daemon is still building the grid for its map: ask again when it serves.
    Building,
}

impl ReasonCode {
    pub const fn code(self) -> u32 {
        match self {
            ReasonCode::Ok => 0,
            ReasonCode::UnknownKind => 1,
            ReasonCode::OutsideMap => 2,
            ReasonCode::InvalidValue => 3,
            ReasonCode::Internal => 4,
            ReasonCode::Building => 5,
        }
    }
    pub const fn from_code(code: u32) -> Option<ReasonCode> {
        match code {
            0 => Some(ReasonCode::Ok),
            1 => Some(ReasonCode::UnknownKind),
            2 => Some(ReasonCode::OutsideMap),
            3 => Some(ReasonCode::InvalidValue),
            4 => Some(ReasonCode::Internal),
            5 => Some(ReasonCode::Building),
            _ => None,
        }
    }
}

/// The daemon's answer to one [`ControlRequest`].
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("fuzzyloc.ControlResponse.v1")]
pub struct ControlResponse {
    /// Echo of the request's kind and id.
    pub kind: u32,
    /// 1 when the request was carried out.
    pub accepted: u32,
    pub request_id: u64,
    /// [`ReasonCode::code`].
    pub reason_code: u32,
    /// Bytes used in `reason`.
    pub reason_len: u32,
    /// Human-readable reason, UTF-8 (truncated on a char boundary to [`REASON_LEN`]).
    pub reason: [u8; REASON_LEN],
    /// For `BeliefSnapshot`: the `seq` of the snapshot published; else 0.
    pub belief_seq: u64,
    /// The status at the time of the answer (filled for every kind).
    pub status: DaemonStatus,
}
const _: () = assert!(core::mem::size_of::<ControlResponse>() == 24 + REASON_LEN + 8 + 184);

impl Default for ControlResponse {
    fn default() -> Self {
        ControlResponse {
            kind: 0,
            accepted: 0,
            request_id: 0,
            reason_code: 0,
            reason_len: 0,
            reason: [0; REASON_LEN],
            belief_seq: 0,
            status: DaemonStatus::default(),
        }
    }
}

impl ControlResponse {
    /// A response to `req` with the given outcome; `reason` is truncated to fit.
    pub fn new(req: &ControlRequest, code: ReasonCode, reason: &str) -> Self {
        let mut r = ControlResponse {
            kind: req.kind,
            accepted: u32::from(code == ReasonCode::Ok),
            request_id: req.request_id,
            reason_code: code.code(),
            ..Default::default()
        };
        r.set_reason(reason);
        r
    }
    pub fn is_accepted(&self) -> bool {
        self.accepted != 0
    }
    pub fn reason_code(&self) -> Option<ReasonCode> {
        ReasonCode::from_code(self.reason_code)
    }
    pub fn set_reason(&mut self, text: &str) {
        let mut n = text.len().min(REASON_LEN);
        while !text.is_char_boundary(n) {
            n -= 1;
        }
        self.reason = [0; REASON_LEN];
        self.reason[..n].copy_from_slice(&text.as_bytes()[..n]);
        self.reason_len = n as u32;
    }
    /// The reason text; invalid UTF-8 from a corrupt sample yields the valid prefix.
    pub fn reason_str(&self) -> &str {
        let bytes = &self.reason[..(self.reason_len as usize).min(REASON_LEN)];
        match core::str::from_utf8(bytes) {
            Ok(s) => s,
            Err(e) => core::str::from_utf8(&bytes[..e.valid_up_to()]).unwrap_or(""),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reason_truncates_on_char_boundary() {
        let req = ControlRequest::new(ControlKind::SetPose, 7);
        let long = "é".repeat(100); // 200 bytes
        let r = ControlResponse::new(&req, ReasonCode::OutsideMap, &long);
        assert_eq!(r.reason_len, 128);
        assert_eq!(r.reason_str().chars().count(), 64);
        assert!(!r.is_accepted());
        assert_eq!(r.reason_code(), Some(ReasonCode::OutsideMap));
        assert_eq!(r.request_id, 7);
        let ok = ControlResponse::new(&req, ReasonCode::Ok, "pose set");
        assert!(ok.is_accepted());
        assert_eq!(ok.reason_str(), "pose set");
    }

    #[test]
    fn corrupt_reason_yields_valid_prefix() {
        let mut r = ControlResponse::default();
        r.reason[..3].copy_from_slice(b"ab\xff");
        r.reason_len = 999;
        assert_eq!(r.reason_str(), "ab");
    }

    #[test]
    fn kinds_round_trip() {
        for k in [
            ControlKind::Relocalize,
            ControlKind::SetPose,
            ControlKind::BeliefSnapshot,
            ControlKind::GetStatus,
        ] {
            assert_eq!(ControlRequest::new(k, 1).kind(), Some(k));
        }
        assert_eq!(ControlKind::from_code(0), None);
        for c in 0..5 {
            assert_eq!(ReasonCode::from_code(c).map(ReasonCode::code), Some(c));
        }
    }
}
