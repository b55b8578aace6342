//! The live side of the scorer: iceoryx2 subscriptions to truth, poses, belief snapshots, LPS
//! segments and both status services of one run's root, feeding [`Scorer`].
//!
//! All ports live on the calling thread (iceoryx2 `ipc` ports are `!Send`). The bench wakes on
//! the pose event (with a timeout that doubles as its supervision tick) and drains every
//! subscriber each time, so nothing waits in a queue longer than one pose period.

use std::time::Duration;

use anyhow::{Context, Result};
use fuzzyloc_core::geometry::Pose2;
use fuzzyloc_shm::iceoryx2::prelude::*;
use fuzzyloc_shm::services::{self, TopicSubscriber};
use fuzzyloc_shm::{
    now_ns, BeliefHeader, DaemonStatus, HwStatus, LpsSegments, OdometrySample, PoseEstimateV2,
    Root, Truth, BELIEF_LAYER_HEIGHT, LPS_FLAG_WALL,
};

use super::figures::BeliefSnapshot;
use super::report::{DaemonCounters, HwCounters};
use super::scorer::{EstimateRecord, Scorer, TruthRecord};

/// Converts a published pose to the scorer's record.
pub fn estimate_record(p: &PoseEstimateV2, recv_ns: u64) -> EstimateRecord {
    EstimateRecord {
        seq: p.seq,
        scan_stamp_ns: p.scan_stamp_ns,
        recv_ns,
        pose: Pose2::new(p.x_m, p.y_m, p.heading_rad),
        box_min_x_m: p.box_min_x_m,
        box_min_y_m: p.box_min_y_m,
        box_max_x_m: p.box_max_x_m,
        box_max_y_m: p.box_max_y_m,
        localized: p.is_localized(),
        reliability: p.reliability,
        cycle_ms: p.cycle_ns as f64 * 1e-6,
        publish_ns: p.publish_stamp_ns,
        processing_ms: p.total_ns as f64 * 1e-6,
        n_segments: [
            p.n_segments_extracted,
            p.n_segments_lps,
            p.n_segments_observed,
        ],
        flags: p.flags,
        covariance: p.covariance,
    }
}

pub fn truth_record(t: &Truth) -> TruthRecord {
    TruthRecord {
        stamp_ns: t.stamp_ns,
        pose: Pose2::new(t.x_m, t.y_m, t.heading_rad),
        seq: t.seq,
        scan_seq: t.scan_seq,
    }
}

/// Every counter of a hw status sample, by name; and the scans it dropped with a count.
pub fn hw_counters(s: &HwStatus) -> HwCounters {
    let all = [
        ("uptime_ns", s.uptime_ns),
        ("telegrams", s.telegrams),
        ("crc_errors", s.crc_errors),
        ("resyncs", s.resyncs),
        ("naks", s.naks),
        ("reconnects", s.reconnects),
        ("dropped", s.dropped),
        ("scans_published", s.scans_published),
        ("odometry_published", s.odometry_published),
        ("last_error_code", u64::from(s.last_error_code)),
        ("devices", u64::from(s.devices)),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    HwCounters {
        all,
        // `dropped` is every scan lost in hw (queue full, publish failed, missing from the
        // stream: CRC errors, garbage, unplugged). CRC errors and resyncs are its causes, not
        // extra losses (one bad frame can cost several resyncs).
        scans_dropped_counted: s.dropped,
    }
}

pub fn daemon_counters(s: &DaemonStatus) -> DaemonCounters {
    DaemonCounters {
        scans_processed: s.scans_processed,
        overruns: s.overruns,
        scans_skipped: s.scans_skipped + s.scans_rejected,
    }
}

/// Which belief snapshots to keep: the first `n_first` (convergence from ignorance), then one
/// every `every_s` seconds, at most `max` in all.
#[derive(Debug, Clone, Copy)]
pub struct SnapshotPlan {
    pub n_first: usize,
    pub every_s: f64,
    pub max: usize,
}

/// The subscriptions of one run.
pub struct Live {
    pub node: Node<services::Ipc>,
    truth: TopicSubscriber<Truth>,
    pose: TopicSubscriber<PoseEstimateV2>,
    lps: TopicSubscriber<LpsSegments>,
    belief: TopicSubscriber<[f32], BeliefHeader>,
    hw: TopicSubscriber<HwStatus>,
    daemon: TopicSubscriber<DaemonStatus>,
    odometry: TopicSubscriber<OdometrySample>,
    /// Every odometry sample (stamp, x, y, heading), written to `odometry.csv`.
    pub odometry_log: Vec<(u64, f64, f64, f64)>,
    pub scorer: Scorer,
    pub last_hw: Option<HwStatus>,
    pub last_daemon: Option<DaemonStatus>,
    /// Sequence number of the newest pose received, stale ones included (the drain after the
    /// run waits for the daemon's last).
    pub last_pose_seq: u64,
    last_lps: Option<Box<LpsSegments>>,
    /// Kept snapshots with the pose sequence number they belong to.
    snapshots: Vec<(u64, BeliefSnapshot)>,
    plan: SnapshotPlan,
    next_snapshot_s: f64,
}

impl Live {
    /// Opens (or creates) every service of `root` the scorer reads.
    pub fn connect(root: &Root, plan: SnapshotPlan) -> Result<Live> {
        let node = services::create_node_with("fuzzyloc-bench", SignalHandlingMode::Disabled)
            .context("creating the bench's iceoryx2 node")?;
        let truth = services::truth(&node, root)?.subscriber(Some(64))?;
        let pose = services::pose_v2(&node, root)?.subscriber(Some(16))?;
        let lps = services::lps(&node, root)?.subscriber(Some(2))?;
        let belief = services::belief(&node, root)?.subscriber(Some(1))?;
        let hw = services::hw_status(&node, root)?.subscriber(Some(4))?;
        let daemon = services::daemon_status(&node, root)?.subscriber(Some(4))?;
        let odometry = services::odometry(&node, root)?.subscriber(Some(64))?;
        Ok(Live {
            node,
            truth,
            pose,
            lps,
            belief,
            hw,
            daemon,
            odometry,
            odometry_log: Vec::new(),
            scorer: Scorer::new(),
            last_hw: None,
            last_daemon: None,
            last_pose_seq: 0,
            last_lps: None,
            snapshots: Vec::new(),
            plan,
            next_snapshot_s: 0.0,
        })
    }

    /// Blocks until a pose arrives or `timeout` passes, then drains every subscription.
    pub fn wait_and_drain(&mut self, timeout: Duration) -> Result<()> {
        // An Err here is an interrupt; the caller's own flag decides what to do.
        let _ = self.pose.listener.timed_wait(|_| {}, timeout);
        self.drain()
    }

    /// Takes everything pending out of shared memory.
    pub fn drain(&mut self) -> Result<()> {
        for dead in [
            self.truth.drain_events(),
            self.pose.drain_events(),
            self.lps.drain_events(),
            self.belief.drain_events(),
            self.hw.drain_events(),
            self.daemon.drain_events(),
            self.odometry.drain_events(),
        ] {
            if dead {
                tracing::debug!("a publisher of the run died");
            }
        }
        while let Some(s) = self.truth.subscriber.receive().context("receiving truth")? {
            self.scorer.push_truth(truth_record(s.payload()));
        }
        while let Some(s) = self.pose.subscriber.receive().context("receiving a pose")? {
            self.last_pose_seq = self.last_pose_seq.max(s.payload().seq);
            // The bench scores one estimate per scan: poses republished while no scan arrives
            // (reliability decaying, never localized) are not estimates of a scan.
            if s.payload().flags & fuzzyloc_shm::POSE_FLAG_NO_SCAN != 0 {
                continue;
            }
            let recv = now_ns();
            self.scorer
                .push_estimate(estimate_record(s.payload(), recv));
        }
        while let Some(s) = self
            .odometry
            .subscriber
            .receive()
            .context("receiving odometry")?
        {
            let o = s.payload();
            self.odometry_log
                .push((o.stamp_ns, o.x_m, o.y_m, o.heading_rad));
        }
        while let Some(s) = self
            .lps
            .subscriber
            .receive()
            .context("receiving LPS segments")?
        {
            self.last_lps = Some(Box::new(*s.payload()));
        }
        while let Some(s) = self
            .hw
            .subscriber
            .receive()
            .context("receiving hw status")?
        {
            self.last_hw = Some(*s.payload());
        }
        while let Some(s) = self
            .daemon
            .subscriber
            .receive()
            .context("receiving daemon status")?
        {
            self.last_daemon = Some(*s.payload());
        }
        while let Some(s) = self
            .belief
            .subscriber
            .receive()
            .context("receiving a belief")?
        {
            let h = *s.user_header();
            self.consider_snapshot(&h, s.payload());
        }
        Ok(())
    }

    fn consider_snapshot(&mut self, h: &BeliefHeader, cells: &[f32]) {
        let Some(t0) = self.scorer.first_truth_stamp_ns() else {
            return;
        };
        let t_s = (h.stamp_ns as f64 - t0 as f64) * 1e-9;
        let keep_first = self.snapshots.len() < self.plan.n_first;
        if self.snapshots.len() >= self.plan.max || !(keep_first || t_s >= self.next_snapshot_s) {
            return;
        }
        let Some(heights) = h.layer(cells, BELIEF_LAYER_HEIGHT) else {
            tracing::warn!(
                floats = cells.len(),
                expected = h.n_floats(),
                "belief snapshot shorter than its header says; skipped"
            );
            return;
        };
        let mut segments_robot = Vec::new();
        let mut robot = None;
        if let Some(l) = self.last_lps.as_deref() {
            robot = Some(Pose2::new(l.robot_x_m, l.robot_y_m, l.robot_heading_rad));
            for s in l.segments() {
                segments_robot.push((
                    [s.start_x_m, s.start_y_m, s.end_x_m, s.end_y_m].map(f64::from),
                    s.flags & LPS_FLAG_WALL != 0,
                ));
            }
        }
        self.next_snapshot_s = if keep_first {
            t_s + self.plan.every_s
        } else {
            t_s.max(self.next_snapshot_s) + self.plan.every_s
        };
        self.snapshots.push((
            h.pose_seq,
            BeliefSnapshot {
                t_s,
                width: h.width,
                height: h.height,
                cell_size_m: h.cell_size_m,
                origin_x_m: h.origin_x_m,
                origin_y_m: h.origin_y_m,
                heights: heights.to_vec(),
                stamp_ns: h.stamp_ns,
                estimate: None,
                truth: None,
                segments_pose: robot,
                segments_robot,
            },
        ));
    }

    /// The kept snapshots, each with its estimate (by pose sequence number, else by stamp).
    pub fn snapshots(&self) -> Vec<BeliefSnapshot> {
        let ev_cfg = super::scorer::ScoreConfig::default();
        self.snapshots
            .iter()
            .map(|(pose_seq, b)| {
                let mut b = b.clone();
                b.estimate = self
                    .scorer
                    .estimate_by_seq(*pose_seq)
                    .or_else(|| self.scorer.estimate_by_stamp(b.stamp_ns));
                b.truth = self.scorer.truth_at(b.stamp_ns, &ev_cfg);
                b
            })
            .collect()
    }

    pub fn counters(&self) -> (DaemonCounters, HwCounters) {
        (
            self.last_daemon
                .as_ref()
                .map(daemon_counters)
                .unwrap_or_default(),
            self.last_hw.as_ref().map(hw_counters).unwrap_or_default(),
        )
    }
}
