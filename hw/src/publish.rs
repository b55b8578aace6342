//! iceoryx2 publishers for scans, odometry, hw status and truth, shared by the `fuzzyloc-hw`
//! process and the CARMEN replay (the emulator publishes its truth itself). Each publish writes
//! the sample in place in shared memory (no 4 KB copy on the stack), sends it and then notifies
//! the matching event service (publish-subscribe alone never wakes a subscriber). Services come from
//! `fuzzyloc_shm::services`, the one place that fixes their QoS.
//!
//! Sequence numbers start at 1 (0 means "none" in consumers) and increase by one per sample.

use fuzzyloc_core::geometry::Pose2;
use fuzzyloc_shm::iceoryx2::prelude::Node;
use fuzzyloc_shm::services::{self, Ipc, Root, SendError, ServiceError, TopicPublisher};
use fuzzyloc_shm::{HwStatus, LaserScan, OdometrySample as ShmOdometry, Truth, MAX_BEAMS};

use fuzzyloc_codecs::odometry::{DeadReckoner, OdometrySample};

pub use fuzzyloc_shm::OdometrySource as OdometryKind;

/// Why a sample could not be published.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PublishError {
    #[error(transparent)]
    Service(#[from] ServiceError),
    #[error(transparent)]
    Send(#[from] SendError),
    #[error("scan has {n} beams; at most {MAX_BEAMS} fit in a LaserScan")]
    TooManyBeams { n: usize },
    #[error("scan geometry is not finite (start {start_angle_rad}, increment {increment_rad}, max range {max_range_m})")]
    BadGeometry {
        start_angle_rad: f64,
        increment_rad: f64,
        max_range_m: f64,
    },
    #[error("odometry sample is not finite: {detail}")]
    NotFinite { detail: String },
}

fn send_err(name: &str, what: &'static str, e: impl core::fmt::Debug) -> PublishError {
    PublishError::Send(SendError {
        name: name.to_string(),
        what,
        detail: format!("{e:?}"),
    })
}

/// Publishes [`LaserScan`]s on `fuzzyloc/<root>/scan`.
#[derive(Debug)]
pub struct ScanPublisher {
    port: TopicPublisher<LaserScan>,
    seq: u64,
}

impl ScanPublisher {
    pub fn new(node: &Node<Ipc>, root: &Root) -> Result<Self, PublishError> {
        Ok(Self {
            port: services::scan(node, root)?.publisher()?,
            seq: 0,
        })
    }

    /// The `seq` of the last published scan (0 = none yet).
    pub fn last_seq(&self) -> u64 {
        self.seq
    }

    /// Publishes one scan; invalid beams must already be NaN. Returns its `seq`.
    pub fn publish(
        &mut self,
        stamp_ns: u64,
        start_angle_rad: f64,
        increment_rad: f64,
        max_range_m: f64,
        ranges_m: &[f32],
    ) -> Result<u64, PublishError> {
        if ranges_m.len() > MAX_BEAMS {
            return Err(PublishError::TooManyBeams { n: ranges_m.len() });
        }
        if !(start_angle_rad.is_finite()
            && increment_rad.is_finite()
            && max_range_m.is_finite()
            && max_range_m > 0.0)
        {
            return Err(PublishError::BadGeometry {
                start_angle_rad,
                increment_rad,
                max_range_m,
            });
        }
        let name = &self.port.name;
        let mut sample = self
            .port
            .publisher
            .loan_uninit()
            .map_err(|e| send_err(name, "loan", e))?;
        let seq = self.seq + 1;
        let p = sample.payload_mut().as_mut_ptr();
        // SAFETY: `p` points to an uninitialised LaserScan in shared memory that we own until
        // `send`; every field is written through raw pointers (no reference to uninitialised
        // memory is formed) before `assume_init`.
        let sample = unsafe {
            core::ptr::addr_of_mut!((*p).stamp_ns).write(stamp_ns);
            core::ptr::addr_of_mut!((*p).seq).write(seq);
            core::ptr::addr_of_mut!((*p).start_angle_rad).write(start_angle_rad);
            core::ptr::addr_of_mut!((*p).increment_rad).write(increment_rad);
            core::ptr::addr_of_mut!((*p).max_range_m).write(max_range_m);
            core::ptr::addr_of_mut!((*p).n_ranges).write(ranges_m.len() as u32);
            core::ptr::addr_of_mut!((*p)._pad).write(0);
            let r = core::ptr::addr_of_mut!((*p).ranges_m) as *mut f32;
            core::ptr::copy_nonoverlapping(ranges_m.as_ptr(), r, ranges_m.len());
            for i in ranges_m.len()..MAX_BEAMS {
                r.add(i).write(f32::NAN);
            }
            sample.assume_init()
        };
        sample.send().map_err(|e| send_err(name, "send", e))?;
        self.port.notify()?;
        self.seq = seq;
        Ok(seq)
    }

    /// Publishes a core [`fuzzyloc_core::scan::Scan`]: beams that are not usable become NaN.
    pub fn publish_core_scan(
        &mut self,
        scan: &fuzzyloc_core::scan::Scan,
        scratch: &mut Vec<f32>,
    ) -> Result<u64, PublishError> {
        scratch.clear();
        scratch.extend((0..scan.len()).map(|i| {
            if scan.is_usable(i) {
                scan.ranges_m[i]
            } else {
                f32::NAN
            }
        }));
        self.publish(
            scan.stamp_ns,
            scan.start_angle_rad,
            scan.increment_rad,
            scan.max_range_m,
            scratch,
        )
    }
}

/// Publishes cumulative dead reckoning on `fuzzyloc/<root>/odometry`.
#[derive(Debug)]
pub struct OdometryPublisher {
    port: TopicPublisher<ShmOdometry>,
    seq: u64,
    kind: OdometryKind,
    reckoner: DeadReckoner,
}

impl OdometryPublisher {
    /// `track_width_m` is used to integrate wheel samples (paper eq. 1–3).
    pub fn new(
        node: &Node<Ipc>,
        root: &Root,
        kind: OdometryKind,
        track_width_m: f64,
    ) -> Result<Self, PublishError> {
        Ok(Self {
            port: services::odometry(node, root)?.publisher()?,
            seq: 0,
            kind,
            reckoner: DeadReckoner::new(track_width_m),
        })
    }

    pub fn last_seq(&self) -> u64 {
        self.seq
    }

    pub fn reckoner(&self) -> &DeadReckoner {
        &self.reckoner
    }

    /// Integrates a displacement sample into the cumulative pose and publishes it.
    pub fn publish_sample(&mut self, s: &OdometrySample) -> Result<u64, PublishError> {
        let d = s.displacement(self.reckoner.track_width_m);
        if !d.is_finite() {
            return Err(PublishError::NotFinite {
                detail: format!("{s:?}"),
            });
        }
        self.reckoner.add(s);
        let r = self.reckoner.clone();
        // The cumulative heading is kept unwrapped (the reckoner's pose heading is wrapped).
        self.publish_cumulative(
            s.stamp_ns,
            Pose2::new(r.pose.x_m, r.pose.y_m, r.rotation_rad),
            (r.left_m, r.right_m),
            r.translation_m,
            r.rotation_rad,
        )
    }

    /// Publishes an already cumulative pose (replay and emulator, which integrate themselves).
    /// `pose.heading_rad` is the unwrapped cumulative heading.
    pub fn publish_cumulative(
        &mut self,
        stamp_ns: u64,
        pose: Pose2,
        wheels_m: (f64, f64),
        translation_m: f64,
        rotation_rad: f64,
    ) -> Result<u64, PublishError> {
        if !(pose.is_finite() && translation_m.is_finite() && rotation_rad.is_finite()) {
            return Err(PublishError::NotFinite {
                detail: format!("{pose:?}"),
            });
        }
        let seq = self.seq + 1;
        let v = ShmOdometry {
            stamp_ns,
            seq,
            x_m: pose.x_m,
            y_m: pose.y_m,
            heading_rad: pose.heading_rad,
            left_m: wheels_m.0,
            right_m: wheels_m.1,
            translation_m,
            rotation_rad,
            source: self.kind.code(),
            _pad: 0,
        };
        self.port.send_copy(v)?;
        self.seq = seq;
        Ok(seq)
    }
}

/// Publishes the 1 Hz [`HwStatus`] on `fuzzyloc/<root>/hw_status`.
#[derive(Debug)]
pub struct StatusPublisher {
    port: TopicPublisher<HwStatus>,
    seq: u64,
}

impl StatusPublisher {
    pub fn new(node: &Node<Ipc>, root: &Root) -> Result<Self, PublishError> {
        Ok(Self {
            port: services::hw_status(node, root)?.publisher()?,
            seq: 0,
        })
    }

    /// Publishes `status` with `stamp_ns` and the next `seq` filled in.
    pub fn publish(&mut self, stamp_ns: u64, mut status: HwStatus) -> Result<u64, PublishError> {
        self.seq += 1;
        status.stamp_ns = stamp_ns;
        status.seq = self.seq;
        self.port.send_copy(status)?;
        Ok(self.seq)
    }
}

/// Publishes ground truth (emulator, replay of logs with truth) on `fuzzyloc/<root>/truth`.
#[derive(Debug)]
pub struct TruthPublisher {
    port: TopicPublisher<Truth>,
    seq: u64,
}

impl TruthPublisher {
    pub fn new(node: &Node<Ipc>, root: &Root) -> Result<Self, PublishError> {
        Ok(Self {
            port: services::truth(node, root)?.publisher()?,
            seq: 0,
        })
    }

    /// `scan_seq` = seq of the scan taken at this pose (0 if none).
    pub fn publish(
        &mut self,
        stamp_ns: u64,
        scan_seq: u64,
        pose: Pose2,
    ) -> Result<u64, PublishError> {
        if !pose.is_finite() {
            return Err(PublishError::NotFinite {
                detail: format!("{pose:?}"),
            });
        }
        self.seq += 1;
        let v = Truth {
            stamp_ns,
            seq: self.seq,
            scan_seq,
            x_m: pose.x_m,
            y_m: pose.y_m,
            heading_rad: pose.heading_rad,
        };
        self.port.send_copy(v)?;
        Ok(self.seq)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fuzzyloc_codecs::odometry::Motion;

    fn root(tag: &str) -> Root {
        Root::new(&format!("h3-test-{tag}-{}", std::process::id())).unwrap()
    }

    #[test]
    fn scan_and_odometry_reach_a_subscriber_and_wake_its_listener() {
        let node = services::create_node("h3-publish-test").unwrap();
        let root = root("pub");
        let sub = services::scan(&node, &root)
            .unwrap()
            .subscriber(None)
            .unwrap();
        let odo_sub = services::odometry(&node, &root)
            .unwrap()
            .subscriber(None)
            .unwrap();
        let mut scans = ScanPublisher::new(&node, &root).unwrap();
        let mut odo = OdometryPublisher::new(&node, &root, OdometryKind::Wheels, 0.5).unwrap();
        let ranges = [1.0f32, f32::NAN, 2.5];
        assert_eq!(scans.publish(42, -1.5, 0.01, 8.0, &ranges).unwrap(), 1);
        let s = sub.subscriber.receive().unwrap().expect("one scan");
        assert_eq!((s.stamp_ns, s.seq, s.n_ranges), (42, 1, 3));
        assert_eq!(s.ranges()[0], 1.0);
        assert!(
            s.ranges()[1].is_nan() && s.ranges_m[3].is_nan() && s.ranges_m[MAX_BEAMS - 1].is_nan()
        );
        assert_eq!(s.ranges()[2], 2.5);
        let mut woke = 0;
        sub.listener.try_wait(|_| woke += 1).unwrap();
        assert!(woke >= 1, "send must be followed by notify");
        // Too many beams and bad geometry are refused without publishing.
        assert!(matches!(
            scans.publish(0, 0.0, 0.01, 8.0, &[0.0; MAX_BEAMS + 1]),
            Err(PublishError::TooManyBeams { .. })
        ));
        assert!(matches!(
            scans.publish(0, f64::NAN, 0.01, 8.0, &ranges),
            Err(PublishError::BadGeometry { .. })
        ));
        assert_eq!(scans.last_seq(), 1);

        let q = 0.25 * std::f64::consts::PI * 0.5;
        odo.publish_sample(&OdometrySample {
            stamp_ns: 7,
            motion: Motion::Wheels {
                left_m: 1.0,
                right_m: 1.0,
            },
        })
        .unwrap();
        odo.publish_sample(&OdometrySample {
            stamp_ns: 8,
            motion: Motion::Wheels {
                left_m: -q,
                right_m: q,
            },
        })
        .unwrap();
        let mut last = None;
        while let Some(x) = odo_sub.subscriber.receive().unwrap() {
            last = Some(*x);
        }
        let o = last.unwrap();
        assert_eq!(
            (o.seq, o.stamp_ns, o.source),
            (2, 8, OdometryKind::Wheels.code())
        );
        assert!((o.x_m - 1.0).abs() < 1e-12 && o.y_m.abs() < 1e-12);
        assert!((o.heading_rad - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!((o.left_m - (1.0 - q)).abs() < 1e-12 && (o.translation_m - 1.0).abs() < 1e-12);
        let bad = OdometrySample {
            stamp_ns: 9,
            motion: Motion::Wheels {
                left_m: f64::NAN,
                right_m: 0.0,
            },
        };
        assert!(matches!(
            odo.publish_sample(&bad),
            Err(PublishError::NotFinite { .. })
        ));
        assert_eq!(odo.last_seq(), 2);
    }
}
