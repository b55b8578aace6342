//! fuzzyloc-client: a light library for planners and viewers that talk to a running `fuzzylocd`
//! over iceoryx2 shared memory. It depends only on `fuzzyloc-shm` and iceoryx2 (never on the
//! algorithm crate), so a planner links a few hundred kilobytes, not the localizer.
//!
//! ```no_run
//! use std::time::Duration;
//! use fuzzyloc_client::{ClientBuilder, SetPose};
//!
//! let mut client = ClientBuilder::new("robot1").create()?;
//! // The newest pose the daemon has published (None until the first one arrives).
//! if let Some(p) = client.latest_pose()? {
//!     let (sx, sy, syaw) = p.sigmas(); // 1 σ from the covariance (m, m, rad)
//!     println!("at ({:.2}, {:.2}) m ± ({sx:.2}, {sy:.2}), localized: {}", p.x_m, p.y_m, p.is_localized());
//! }
//! // map→odom for a TF tree (REP-105): None until a pose computed with odometry arrived.
//! if let Some(t) = client.map_to_odom()? {
//!     println!("map→odom ({:.3}, {:.3}, {:.2}°)", t.transform.x_m, t.transform.y_m, t.transform.heading_rad.to_degrees());
//! }
//! // Block (no polling: an iceoryx2 event wakes us) until the next pose, at most 1 s.
//! let p = client.wait_pose(Duration::from_secs(1))?;
//! // Control: like RViz's "2D Pose Estimate", then back to global localization.
//! client.set_pose(&SetPose::new(3.0, 4.5, 90f64.to_radians()))?;
//! client.relocalize()?;
//! let status = client.status()?;
//! let belief = client.belief()?; // a snapshot of the possibility grid
//! # let _ = (p, status, belief);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! # Reconnection
//! The client never has to be rebuilt when the daemon restarts (cleanly or after `kill -9`):
//! its ports keep the services alive, a new daemon opens the same services and connects to
//! them, and the next `receive` picks up its samples. When an iceoryx2 port reports an error
//! (for example a service left corrupted by a crash), the client drops all its ports and builds
//! them again, at most every [`RECONNECT_PAUSE`]; [`Client::reconnects`] counts this. Sequence
//! numbers restart with a new daemon, so "new" means "received since the last call", never
//! "a larger `seq`".
//!
//! # A planner: covariance and map→odom (the worked example of client/README.md)
//! ```no_run
//! use std::time::Duration;
//! use fuzzyloc_client::{ClientBuilder, ReceiveError, Transform2};
//!
//! let mut client = ClientBuilder::new("robot1").create()?;
//! loop {
//!     let p = match client.wait_pose(Duration::from_millis(500)) {
//!         Ok(p) => p,
//!         Err(ReceiveError::Timeout { .. }) => continue,     // no scan: keep the last transform
//!         Err(e) => return Err(e.into()),                    // OldDaemon: upgrade fuzzylocd
//!     };
//!     let (sx, sy, syaw) = p.sigmas();
//!     // A planner that needs 0.3 m: trust the pose when localized and its 2σ is within that.
//!     let usable = p.is_localized() && 2.0 * sx.max(sy) <= 0.3 && 2.0 * syaw <= 5f64.to_radians();
//!     // The covariance as ROS wants it (6 × 6 row-major over x, y, z, roll, pitch, yaw):
//!     let c = p.cov();
//!     let mut ros = [0.0f64; 36];
//!     for (i, r) in [0usize, 1, 5].into_iter().enumerate() {
//!         for (j, k) in [0usize, 1, 5].into_iter().enumerate() {
//!             ros[r * 6 + k] = c[i][j];
//!         }
//!     }
//!     // map→odom for TF, stamped with the scan's time (monotonic ns).
//!     if let Some(m) = client.map_to_odom()? {
//!         let t: Transform2 = m.transform;
//!         println!("map→odom at {} ns: ({:.3}, {:.3}, {:.2}°), usable {usable}",
//!                  m.stamp_ns, t.x_m, t.y_m, t.heading_rad.to_degrees());
//!         // Between poses, the robot in the map is map_to_odom ∘ (the latest odometry pose).
//!         let odom_now = Transform2::new(p.odom_x_m, p.odom_y_m, p.odom_heading_rad);
//!         let robot_in_map = t.compose(&odom_now);
//!         let _ = (robot_in_map, ros);
//!     }
//! }
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! # Pose versions
//! The client reads `PoseEstimate.v2` ([`PoseEstimateV2`]: the v1 fields plus the covariance
//! and the odometry pose; it dereferences to the v1 [`PoseEstimate`]). Against a daemon that
//! publishes only v1 (older than this client), [`Client::wait_pose`] fails with
//! [`ReceiveError::OldDaemon`] instead of timing out silently.
//!
//! # Threads and signals
//! Ports of the `ipc` service are single-threaded: a [`Client`] is `!Send`, keep it on one
//! thread (make one client per thread if needed). By default iceoryx2 turns SIGINT/SIGTERM into
//! [`ReceiveError::Interrupted`] / [`RequestError::Interrupted`] while the client waits; use
//! [`ClientBuilder::signal_handling`] with `SignalHandlingMode::Disabled` if the application
//! handles signals itself.

use std::fmt::Debug;
use std::time::{Duration, Instant};

use fuzzyloc_shm::iceoryx2;
use fuzzyloc_shm::services::{self, Control, Ipc, Topic, TopicSubscriber, EVENT_NOTIFIER_DEAD};
use iceoryx2::port::client::Client as RpcClient;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::{IceoryxSend, Node, PortFactory, SignalHandlingMode, ZeroCopySend};

pub use fuzzyloc_shm as shm;
pub use fuzzyloc_shm::{
    BeliefHeader, ControlKind, ControlRequest, ControlResponse, DaemonStatus, Hypothesis,
    LpsSegment, LpsSegments, PoseEstimate, PoseEstimateV2, ReasonCode, Root, ServiceError,
    Transform2,
};

/// Shortest pause between two attempts to rebuild broken ports.
pub const RECONNECT_PAUSE: Duration = Duration::from_millis(200);
/// Default time to wait for the daemon's answer to a request.
pub const DEFAULT_REQUEST_TIMEOUT: Duration = Duration::from_secs(2);
/// Dead-node cleanup is cheap but not free: do it at most this often while waiting.
const CLEANUP_PERIOD: Duration = Duration::from_secs(1);

/// Why a client could not be created. The message carries the cause (which is not also the
/// `source()`, so that an error chain printed with `{:#}` does not repeat it).
#[derive(Debug, thiserror::Error)]
pub enum ConnectError {
    #[error("{0}")]
    InvalidRoot(ServiceError),
    #[error("cannot open the fuzzyloc services of root '{root}': {error}")]
    Services { root: String, error: ServiceError },
}

/// Why a subscription (pose, LPS, status) gave no sample.
#[derive(Debug, thiserror::Error)]
pub enum ReceiveError {
    #[error("no new {what} within {after:?} on root '{root}'")]
    Timeout {
        what: &'static str,
        root: String,
        after: Duration,
    },
    #[error("interrupted by a signal (SIGINT/SIGTERM) while waiting for {what}")]
    Interrupted { what: &'static str },
    /// The daemon publishes poses only as `PoseEstimate.v1` (it is older than this client).
    #[error(
        "the daemon of root '{root}' publishes only fuzzyloc.PoseEstimate.v1 on fuzzyloc/{root}/pose \
         (a fuzzylocd older than this client); this client reads fuzzyloc.PoseEstimate.v2 on \
         fuzzyloc/{root}/pose_v2: upgrade fuzzylocd"
    )]
    OldDaemon { root: String },
    #[error("iceoryx2 failure on {service}: {detail} (the client will rebuild its ports)")]
    Ipc { service: String, detail: String },
}

/// " (Code)" for a refusal's reason code, nothing when the daemon sent none.
fn code_suffix(code: &Option<ReasonCode>) -> String {
    code.map(|c| format!(" ({c:?})")).unwrap_or_default()
}

/// Why a control request (relocalize, set pose, status, belief snapshot) failed.
#[derive(Debug, thiserror::Error)]
pub enum RequestError {
    #[error("no fuzzylocd daemon is serving root '{root}' (no server on fuzzyloc/{root}/control)")]
    NoDaemon { root: String },
    #[error("invalid {what}: {reason}")]
    InvalidArgument { what: &'static str, reason: String },
    #[error("the daemon refused {kind:?}: {reason}{}", code_suffix(.code))]
    Refused {
        kind: ControlKind,
        code: Option<ReasonCode>,
        reason: String,
    },
    #[error("no answer to {kind:?} within {after:?} from the daemon of root '{root}'")]
    Timeout {
        kind: ControlKind,
        root: String,
        after: Duration,
    },
    #[error("interrupted by a signal (SIGINT/SIGTERM) while waiting for the answer to {kind:?}")]
    Interrupted { kind: ControlKind },
    #[error("malformed belief snapshot: {reason}")]
    MalformedBelief { reason: String },
    #[error("iceoryx2 failure on {service}: {detail} (the client will rebuild its ports)")]
    Ipc { service: String, detail: String },
}

/// A pose to impose on the daemon, world frame; like RViz's "2D Pose Estimate".
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SetPose {
    pub x_m: f64,
    pub y_m: f64,
    pub heading_rad: f64,
    /// Position uncertainty around (x, y), 1 σ as AMCL's initial pose, metres, > 0.
    pub sigma_xy_m: f64,
    /// Heading uncertainty, 1 σ, radians, > 0.
    pub sigma_heading_rad: f64,
}

impl SetPose {
    /// A pose with the default uncertainty: 1 σ of 0.3 m and 9° (the box ±0.52 m, ±15.6°).
    pub fn new(x_m: f64, y_m: f64, heading_rad: f64) -> Self {
        Self {
            x_m,
            y_m,
            heading_rad,
            sigma_xy_m: 0.3,
            sigma_heading_rad: 9f64.to_radians(),
        }
    }
    pub fn sigma_xy_m(mut self, s: f64) -> Self {
        self.sigma_xy_m = s;
        self
    }
    pub fn sigma_heading_rad(mut self, s: f64) -> Self {
        self.sigma_heading_rad = s;
        self
    }
    fn validate(&self) -> Result<(), RequestError> {
        let bad = |reason: String| {
            Err(RequestError::InvalidArgument {
                what: "pose",
                reason,
            })
        };
        for (n, v) in [
            ("x_m", self.x_m),
            ("y_m", self.y_m),
            ("heading_rad", self.heading_rad),
        ] {
            if !v.is_finite() {
                return bad(format!("{n} = {v} is not finite"));
            }
        }
        for (n, v) in [
            ("sigma_xy_m", self.sigma_xy_m),
            ("sigma_heading_rad", self.sigma_heading_rad),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(format!("{n} = {v} must be finite and > 0"));
            }
        }
        Ok(())
    }
}

/// The daemon's answer to an accepted request.
#[derive(Debug, Clone, Copy)]
pub struct ControlReply {
    pub response: ControlResponse,
}

impl ControlReply {
    /// The daemon's human-readable comment (may be empty).
    pub fn reason(&self) -> &str {
        self.response.reason_str()
    }
    /// The daemon's status at the time of the answer.
    pub fn status(&self) -> &DaemonStatus {
        &self.response.status
    }
}

/// A copy of one belief snapshot, out of shared memory.
#[derive(Debug, Clone, PartialEq)]
pub struct BeliefSnapshot {
    pub header: BeliefHeader,
    /// `header.n_layers` planes of `width·height` floats (layout on [`BeliefHeader`]).
    pub data: Vec<f32>,
}

impl BeliefSnapshot {
    /// Checks the header against the payload: shape, layers, geometry.
    pub fn new(header: BeliefHeader, data: Vec<f32>) -> Result<Self, RequestError> {
        let bad = |reason: String| Err(RequestError::MalformedBelief { reason });
        if header.width == 0 || header.height == 0 {
            return bad(format!("empty grid {}×{}", header.width, header.height));
        }
        if header.n_layers < shm::BELIEF_LAYER_HEIGHT + 1 {
            return bad(format!("{} layers: no height layer", header.n_layers));
        }
        if data.len() != header.n_floats() {
            return bad(format!(
                "{}×{}×{} grid needs {} floats, the sample has {}",
                header.width,
                header.height,
                header.n_layers,
                header.n_floats(),
                data.len()
            ));
        }
        if !(header.cell_size_m.is_finite() && header.cell_size_m > 0.0) {
            return bad(format!("cell size {} m", header.cell_size_m));
        }
        if !(header.origin_x_m.is_finite() && header.origin_y_m.is_finite()) {
            return bad("origin not finite".to_string());
        }
        Ok(Self { header, data })
    }
    /// One layer (`shm::BELIEF_LAYER_*`), index = row·width + col, row along +y.
    pub fn layer(&self, k: u32) -> Option<&[f32]> {
        self.header.layer(&self.data, k)
    }
    /// The possibility (height) of every cell.
    pub fn heights(&self) -> Option<&[f32]> {
        self.layer(shm::BELIEF_LAYER_HEIGHT)
    }
    /// World coordinates of the centre of cell (col, row).
    pub fn cell_centre(&self, col: u32, row: u32) -> (f64, f64) {
        let h = &self.header;
        (
            h.origin_x_m + col as f64 * h.cell_size_m,
            h.origin_y_m + row as f64 * h.cell_size_m,
        )
    }
}

/// Builds a [`Client`].
#[derive(Debug, Clone)]
pub struct ClientBuilder {
    root: String,
    node_name: String,
    request_timeout: Duration,
    signal_handling: SignalHandlingMode,
}

impl ClientBuilder {
    /// A client of the daemon serving `root` (services `fuzzyloc/<root>/...`).
    pub fn new(root: impl Into<String>) -> Self {
        Self {
            root: root.into(),
            node_name: "fuzzyloc-client".to_string(),
            request_timeout: DEFAULT_REQUEST_TIMEOUT,
            signal_handling: SignalHandlingMode::HandleTerminationRequests,
        }
    }
    /// The iceoryx2 node name (shown by `iox2 node list`).
    pub fn node_name(mut self, name: impl Into<String>) -> Self {
        self.node_name = name.into();
        self
    }
    /// How long requests wait for the daemon's answer.
    pub fn request_timeout(mut self, t: Duration) -> Self {
        self.request_timeout = t;
        self
    }
    /// Whether iceoryx2 catches SIGINT/SIGTERM during waits (default: it does, and waits
    /// return `Interrupted`).
    pub fn signal_handling(mut self, mode: SignalHandlingMode) -> Self {
        self.signal_handling = mode;
        self
    }
    /// Opens (or creates, if no daemon ran yet) the services and makes the ports. Succeeds
    /// without a daemon: use [`Client::daemon_present`] to tell, or just wait for poses.
    pub fn create(self) -> Result<Client, ConnectError> {
        let root = Root::new(&self.root).map_err(ConnectError::InvalidRoot)?;
        let ports = Ports::open(&root, &self.node_name, self.signal_handling).map_err(|error| {
            ConnectError::Services {
                root: self.root.clone(),
                error,
            }
        })?;
        Ok(Client {
            root,
            node_name: self.node_name,
            signal_handling: self.signal_handling,
            request_timeout: self.request_timeout,
            ports: Some(ports),
            last_attempt: Instant::now(),
            last_cleanup: Instant::now(),
            reconnects: 0,
            pose: None,
            pose_received_ns: 0,
            pose_unread: false,
            lps: None,
            status: None,
            next_request_id: 1,
        })
    }
}

/// A subscriber with the factory that keeps its service open (field order is drop order).
struct Sub<T: Debug + IceoryxSend + ?Sized + 'static, H: Debug + ZeroCopySend = ()> {
    port: TopicSubscriber<T, H>,
    _topic: Topic<T, H>,
}

/// The request side of the control service, made on the first request.
struct Rpc {
    client: RpcClient<Ipc, ControlRequest, (), ControlResponse, ()>,
    request_notifier: Notifier<Ipc>,
    reply_listener: Listener<Ipc>,
}

/// Every port of one connection. Field order is drop order: ports before the node.
///
/// The node, the control factory (to tell whether a daemon is there) and the pose and status
/// subscribers are made at connection; the LPS and belief subscribers and the request client
/// are made on first use, so a pose follower takes no belief, LPS or request slot (followers
/// that held belief subscribers would fill the belief service and lock everyone else out).
struct Ports {
    pose: Option<Sub<PoseEstimateV2>>,
    lps: Option<Sub<LpsSegments>>,
    status: Option<Sub<DaemonStatus>>,
    belief: Option<Sub<[f32], BeliefHeader>>,
    rpc: Option<Rpc>,
    // The factory keeps the service open and answers "is a daemon there?".
    control: Control,
    node: Node<Ipc>,
}

fn ipc_failure(e: ServiceError) -> IpcFailure {
    let service = match &e {
        ServiceError::OpenOrCreate { name, .. } | ServiceError::Port { name, .. } => name.clone(),
        ServiceError::InvalidName { name, .. } => name.clone(),
        ServiceError::Node { name, .. } => name.clone(),
        ServiceError::InvalidRoot { root, .. } => root.clone(),
        ServiceError::PermissionDenied { name, .. } => name.clone(),
        ServiceError::DamagedNodeCounter { name, .. } => name.clone(),
        ServiceError::IncompatibleVersion { name, .. } => name.clone(),
        ServiceError::IpcDir { env, .. } | ServiceError::IpcPrefix { env, .. } => env.to_string(),
    };
    IpcFailure {
        service,
        detail: e.to_string(),
    }
}

impl Ports {
    fn open(root: &Root, node_name: &str, mode: SignalHandlingMode) -> Result<Ports, ServiceError> {
        let node = services::create_node_with(node_name, mode)?;
        let control = services::control(&node, root)?;
        let mut p = Ports {
            pose: None,
            lps: None,
            status: None,
            belief: None,
            rpc: None,
            control,
            node,
        };
        // Poses and the 1 Hz status are subscribed at once, so that what is published after
        // the connection is buffered for the first read (both services admit 128 clients).
        let fail = |f: IpcFailure| ServiceError::Port {
            name: f.service,
            port: "subscriber",
            detail: f.detail,
        };
        p.pose(root).map_err(fail)?;
        p.status(root).map_err(fail)?;
        Ok(p)
    }

    fn pose(&mut self, root: &Root) -> Result<&TopicSubscriber<PoseEstimateV2>, IpcFailure> {
        if self.pose.is_none() {
            let topic = services::pose_v2(&self.node, root).map_err(ipc_failure)?;
            let port = topic.subscriber(None).map_err(ipc_failure)?;
            self.pose = Some(Sub {
                port,
                _topic: topic,
            });
        }
        Ok(&self.pose.as_ref().expect("made above").port)
    }

    fn lps(&mut self, root: &Root) -> Result<&TopicSubscriber<LpsSegments>, IpcFailure> {
        if self.lps.is_none() {
            let topic = services::lps(&self.node, root).map_err(ipc_failure)?;
            let port = topic.subscriber(Some(1)).map_err(ipc_failure)?;
            self.lps = Some(Sub {
                port,
                _topic: topic,
            });
        }
        Ok(&self.lps.as_ref().expect("made above").port)
    }

    fn status(&mut self, root: &Root) -> Result<&TopicSubscriber<DaemonStatus>, IpcFailure> {
        if self.status.is_none() {
            let topic = services::daemon_status(&self.node, root).map_err(ipc_failure)?;
            let port = topic.subscriber(Some(1)).map_err(ipc_failure)?;
            self.status = Some(Sub {
                port,
                _topic: topic,
            });
        }
        Ok(&self.status.as_ref().expect("made above").port)
    }

    fn belief(&mut self, root: &Root) -> Result<&TopicSubscriber<[f32], BeliefHeader>, IpcFailure> {
        if self.belief.is_none() {
            let topic = services::belief(&self.node, root).map_err(ipc_failure)?;
            let port = topic.subscriber(None).map_err(ipc_failure)?;
            self.belief = Some(Sub {
                port,
                _topic: topic,
            });
        }
        Ok(&self.belief.as_ref().expect("made above").port)
    }

    fn rpc(&mut self) -> Result<&Rpc, IpcFailure> {
        if self.rpc.is_none() {
            let c = &self.control;
            let fail = |port: &str, e: &dyn Debug| IpcFailure {
                service: c.name.clone(),
                detail: format!("cannot create a {port}: {e:?}"),
            };
            let client = c
                .rpc
                .client_builder()
                .create()
                .map_err(|e| fail("client", &e))?;
            let request_notifier = c
                .requests
                .notifier_builder()
                .create()
                .map_err(|e| fail("notifier", &e))?;
            let reply_listener = c
                .replies
                .listener_builder()
                .create()
                .map_err(|e| fail("listener", &e))?;
            self.rpc = Some(Rpc {
                client,
                request_notifier,
                reply_listener,
            });
        }
        Ok(self.rpc.as_ref().expect("made above"))
    }
}

/// map→odom at one time, for a TF broadcaster ([`Client::map_to_odom`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MapToOdom {
    pub transform: Transform2,
    /// The scan's stamp (monotonic ns): the time at which the relation holds.
    pub stamp_ns: u64,
    /// `seq` of the pose it comes from.
    pub pose_seq: u64,
}

/// A connection to the daemon of one root. See the crate documentation.
pub struct Client {
    root: Root,
    node_name: String,
    signal_handling: SignalHandlingMode,
    request_timeout: Duration,
    ports: Option<Ports>,
    last_attempt: Instant,
    last_cleanup: Instant,
    reconnects: u64,
    pose: Option<PoseEstimateV2>,
    /// `now_ns()` when the newest pose was taken out of shared memory (0 = never).
    pose_received_ns: u64,
    pose_unread: bool,
    lps: Option<LpsSegments>,
    status: Option<DaemonStatus>,
    next_request_id: u64,
}

impl Debug for Client {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Client")
            .field("root", &self.root)
            .field("connected", &self.ports.is_some())
            .field("reconnects", &self.reconnects)
            .finish_non_exhaustive()
    }
}

/// Internal: an iceoryx2 failure on a named service.
struct IpcFailure {
    service: String,
    detail: String,
}

impl From<IpcFailure> for ReceiveError {
    fn from(f: IpcFailure) -> Self {
        ReceiveError::Ipc {
            service: f.service,
            detail: f.detail,
        }
    }
}

impl From<IpcFailure> for RequestError {
    fn from(f: IpcFailure) -> Self {
        RequestError::Ipc {
            service: f.service,
            detail: f.detail,
        }
    }
}

/// Drains a subscriber of fixed-size samples, keeping the newest. Returns whether any came.
fn drain_newest<T: Debug + ZeroCopySend + Copy + IceoryxSend + 'static>(
    sub: &TopicSubscriber<T>,
    slot: &mut Option<T>,
) -> Result<bool, IpcFailure> {
    if sub.drain_events() {
        tracing::info!(service = %sub.name, "a publisher of {} died (daemon gone?)", sub.name);
    }
    let mut got = false;
    loop {
        match sub.subscriber.receive() {
            Ok(Some(s)) => {
                *slot = Some(*s.payload());
                got = true;
            }
            Ok(None) => return Ok(got),
            Err(e) => {
                return Err(IpcFailure {
                    service: sub.name.clone(),
                    detail: format!("{e:?}"),
                })
            }
        }
    }
}

enum Wake {
    Woken,
    Interrupted,
    Failed(String),
}

fn wait_on(listener: &Listener<Ipc>, timeout: Duration) -> Wake {
    // Events are only wake-ups: the data is read from the subscriber afterwards.
    match listener.timed_wait(|_| {}, timeout) {
        Ok(_) => Wake::Woken,
        Err(ListenerWaitError::InterruptSignal) => Wake::Interrupted,
        Err(e) => Wake::Failed(format!("{e:?}")),
    }
}

impl Client {
    /// The root this client talks to.
    pub fn root(&self) -> &str {
        self.root.as_str()
    }

    /// How many times the ports were rebuilt after an iceoryx2 error.
    pub fn reconnects(&self) -> u64 {
        self.reconnects
    }

    /// True when a daemon's control server is attached to the root (dead daemons are reaped
    /// first, so a crashed daemon is not reported as present for long).
    pub fn daemon_present(&mut self) -> bool {
        self.maybe_cleanup(true);
        match self.ports() {
            Ok(p) => p.control.rpc.dynamic_config().number_of_servers() > 0,
            Err(_) => false,
        }
    }

    /// Drops every port and builds them again (also done automatically after errors).
    pub fn reconnect(&mut self) -> Result<(), ServiceError> {
        self.ports = None;
        self.last_attempt = Instant::now();
        let p = Ports::open(&self.root, &self.node_name, self.signal_handling)?;
        self.ports = Some(p);
        self.reconnects += 1;
        tracing::info!(root = %self.root, reconnects = self.reconnects, "client ports rebuilt");
        Ok(())
    }

    /// Builds the ports if a failure dropped them (rate-limited by [`RECONNECT_PAUSE`]).
    fn ensure(&mut self) -> Result<(), IpcFailure> {
        if self.ports.is_none() {
            if self.last_attempt.elapsed() < RECONNECT_PAUSE {
                std::thread::sleep(RECONNECT_PAUSE.saturating_sub(self.last_attempt.elapsed()));
            }
            if let Err(e) = self.reconnect() {
                let service = self.root.service_name("*");
                return Err(IpcFailure {
                    service,
                    detail: e.to_string(),
                });
            }
        }
        Ok(())
    }

    /// The ports, built if needed.
    fn ports(&mut self) -> Result<&Ports, IpcFailure> {
        self.ensure()?;
        Ok(self.ports.as_ref().expect("ensure built the ports"))
    }

    /// The ports, built if needed, for making a port on first use.
    fn ports_mut(&mut self) -> Result<&mut Ports, IpcFailure> {
        self.ensure()?;
        Ok(self.ports.as_mut().expect("ensure built the ports"))
    }

    /// Drops the ports after a failure so that the next call rebuilds them.
    fn broken<E: From<IpcFailure>>(&mut self, f: IpcFailure) -> E {
        tracing::warn!(service = %f.service, detail = %f.detail, "iceoryx2 failure; reconnecting");
        self.ports = None;
        self.last_attempt = Instant::now();
        E::from(f)
    }

    /// Reaps dead nodes (e.g. a crashed daemon) at most once per [`CLEANUP_PERIOD`].
    fn maybe_cleanup(&mut self, force: bool) {
        if !force && self.last_cleanup.elapsed() < CLEANUP_PERIOD {
            return;
        }
        self.last_cleanup = Instant::now();
        if let Some(p) = &self.ports {
            let c = p.node.try_cleanup_dead_nodes();
            if c.cleanups > 0 {
                tracing::info!(cleanups = c.cleanups, "reaped dead iceoryx2 nodes");
            }
        }
    }

    /// True once SIGINT/SIGTERM arrived, when iceoryx2 handles signals (see the crate docs):
    /// a signal that comes while the client is not inside a wait is seen here.
    fn termination_requested(&self) -> bool {
        self.signal_handling == SignalHandlingMode::HandleTerminationRequests
            && self
                .ports
                .as_ref()
                .is_some_and(|p| p.node.wait(Duration::ZERO).is_err())
    }

    fn drain_pose(&mut self) -> Result<(), ReceiveError> {
        let res = self.ensure().and_then(|()| {
            let p = self.ports.as_mut().expect("ensured");
            drain_newest(p.pose(&self.root)?, &mut self.pose)
        });
        match res {
            Ok(true) => {
                self.pose_unread = true;
                self.pose_received_ns = shm::now_ns();
                Ok(())
            }
            Ok(false) => Ok(()),
            Err(f) => Err(self.broken(f)),
        }
    }

    /// When the newest pose was received (monotonic ns, the clock of every fuzzyloc stamp):
    /// `received − pose.scan_stamp_ns` is the scan-to-client latency. `None` before any pose.
    pub fn last_pose_received_ns(&self) -> Option<u64> {
        (self.pose_received_ns != 0).then_some(self.pose_received_ns)
    }

    /// The newest pose received so far (from this or an earlier daemon), without waiting.
    /// `None` until the first pose arrives.
    pub fn latest_pose(&mut self) -> Result<Option<PoseEstimateV2>, ReceiveError> {
        self.drain_pose()?;
        self.pose_unread = false;
        Ok(self.pose)
    }

    /// Waits for a pose that this client has not returned yet (from [`Client::latest_pose`] or
    /// an earlier `wait_pose`), at most `timeout`. Sleeps in an iceoryx2 listener: no polling.
    pub fn wait_pose(&mut self, timeout: Duration) -> Result<PoseEstimateV2, ReceiveError> {
        let deadline = Instant::now() + timeout;
        loop {
            self.drain_pose()?;
            if self.pose_unread {
                self.pose_unread = false;
                return Ok(self.pose.expect("unread implies a pose"));
            }
            let now = Instant::now();
            if now >= deadline {
                if self.only_v1_poses() {
                    return Err(ReceiveError::OldDaemon {
                        root: self.root.to_string(),
                    });
                }
                return Err(ReceiveError::Timeout {
                    what: "pose",
                    root: self.root.to_string(),
                    after: timeout,
                });
            }
            if self.termination_requested() {
                return Err(ReceiveError::Interrupted { what: "a pose" });
            }
            self.maybe_cleanup(false);
            // Wake at least once a second to reap dead nodes and notice rebuilt services.
            let slice = (deadline - now).min(CLEANUP_PERIOD);
            let root = self.root.clone();
            let wake = match self
                .ports_mut()
                .and_then(|p| p.pose(&root).map(|s| wait_on(&s.listener, slice)))
            {
                Ok(w) => w,
                Err(f) => return Err(self.broken(f)),
            };
            match wake {
                Wake::Woken => {}
                Wake::Interrupted => return Err(ReceiveError::Interrupted { what: "a pose" }),
                Wake::Failed(detail) => {
                    let service = self.root.service_name("pose");
                    return Err(self.broken(IpcFailure { service, detail }));
                }
            }
        }
    }

    /// True when someone publishes v1 poses on this root and nobody v2 ones: an older daemon.
    fn only_v1_poses(&mut self) -> bool {
        let root = self.root.clone();
        let Ok(p) = self.ports_mut() else {
            return false;
        };
        let v2 = p
            .pose
            .as_ref()
            .map_or(0, |s| s._topic.data.dynamic_config().number_of_publishers());
        v2 == 0 && services::pose_v1_publishers(&p.node, &root).unwrap_or(0) > 0
    }

    /// map→odom (REP-105) of the newest pose, without waiting: the odometry frame in the map
    /// frame, `pose ∘ odom⁻¹`, so that `map_to_odom ∘ odom = pose` for the odometry pose the
    /// estimate was computed against. `None` before the first pose and while the daemon has
    /// no odometry. Broadcast it stamped with [`MapToOdom::stamp_ns`] (the scan's time).
    pub fn map_to_odom(&mut self) -> Result<Option<MapToOdom>, ReceiveError> {
        self.drain_pose()?;
        Ok(self.pose.as_ref().and_then(|p| {
            p.map_to_odom().map(|transform| MapToOdom {
                transform,
                stamp_ns: p.scan_stamp_ns,
                pose_seq: p.seq,
            })
        }))
    }

    /// The newest local perceptual state (segments for viewers), without waiting. The LPS is
    /// subscribed at the first call, which therefore sees only what the daemon publishes next.
    pub fn latest_lps(&mut self) -> Result<Option<LpsSegments>, ReceiveError> {
        let res = self.ensure().and_then(|()| {
            let p = self.ports.as_mut().expect("ensured");
            drain_newest(p.lps(&self.root)?, &mut self.lps)
        });
        res.map_err(|f| self.broken::<ReceiveError>(f))?;
        Ok(self.lps)
    }

    /// The newest status the daemon published on its 1 Hz topic, without a request.
    pub fn latest_status(&mut self) -> Result<Option<DaemonStatus>, ReceiveError> {
        let res = self.ensure().and_then(|()| {
            let p = self.ports.as_mut().expect("ensured");
            drain_newest(p.status(&self.root)?, &mut self.status)
        });
        res.map_err(|f| self.broken::<ReceiveError>(f))?;
        Ok(self.status)
    }

    /// Sends one request and waits for its answer (up to the request timeout).
    fn request(&mut self, mut req: ControlRequest) -> Result<ControlResponse, RequestError> {
        let kind = req.kind().expect("requests are built from a ControlKind");
        if !self.daemon_present() {
            return Err(RequestError::NoDaemon {
                root: self.root.to_string(),
            });
        }
        req.request_id = self.next_request_id;
        self.next_request_id += 1;
        let timeout = self.request_timeout;
        let root = self.root.to_string();
        let service = self.root.service_name("control");
        let fail = |detail: String| IpcFailure {
            service: service.clone(),
            detail,
        };
        let deadline = Instant::now() + timeout;
        let handle_signals = self.signal_handling == SignalHandlingMode::HandleTerminationRequests;
        let result: Result<Result<ControlResponse, RequestError>, IpcFailure> = (|| {
            let p = self.ports.as_mut().expect("daemon_present connected");
            p.rpc()?;
            let p = &*p;
            let rpc = p.rpc.as_ref().expect("made by rpc()");
            let pending = rpc
                .client
                .send_copy(req)
                .map_err(|e| fail(format!("send: {e:?}")))?;
            rpc.request_notifier
                .notify()
                .map_err(|e| fail(format!("notify: {e:?}")))?;
            loop {
                // Responses may come before the wake-up event: look first, then sleep.
                if let Some(resp) = pending.receive().map_err(|e| fail(format!("{e:?}")))? {
                    if resp.request_id == req.request_id {
                        return Ok(Ok(*resp.payload()));
                    }
                    continue;
                }
                let now = Instant::now();
                if now >= deadline {
                    return Ok(Err(RequestError::Timeout {
                        kind,
                        root,
                        after: timeout,
                    }));
                }
                if handle_signals && p.node.wait(Duration::ZERO).is_err() {
                    return Ok(Err(RequestError::Interrupted { kind }));
                }
                match wait_on(&rpc.reply_listener, deadline - now) {
                    Wake::Woken => {}
                    Wake::Interrupted => return Ok(Err(RequestError::Interrupted { kind })),
                    Wake::Failed(d) => return Err(fail(d)),
                }
            }
        })();
        let resp = match result {
            Ok(r) => r?,
            Err(f) => return Err(self.broken(f)),
        };
        if resp.is_accepted() {
            Ok(resp)
        } else {
            Err(RequestError::Refused {
                kind,
                code: resp.reason_code(),
                reason: resp.reason_str().to_string(),
            })
        }
    }

    /// Back to total ignorance: the daemon localizes globally again.
    pub fn relocalize(&mut self) -> Result<ControlReply, RequestError> {
        let resp = self.request(ControlRequest::new(ControlKind::Relocalize, 0))?;
        Ok(ControlReply { response: resp })
    }

    /// Imposes a pose with uncertainty. Refused (with the daemon's reason) outside the map.
    pub fn set_pose(&mut self, pose: &SetPose) -> Result<ControlReply, RequestError> {
        pose.validate()?;
        let req = ControlRequest::set_pose(
            0,
            pose.x_m,
            pose.y_m,
            pose.heading_rad,
            pose.sigma_xy_m,
            pose.sigma_heading_rad,
        );
        Ok(ControlReply {
            response: self.request(req)?,
        })
    }

    /// The daemon's current status (a request: fresher than [`Client::latest_status`]).
    pub fn status(&mut self) -> Result<DaemonStatus, RequestError> {
        Ok(self
            .request(ControlRequest::new(ControlKind::GetStatus, 0))?
            .status)
    }

    /// Asks for a belief snapshot and waits for it (up to the request timeout), then copies it
    /// out of shared memory.
    pub fn belief(&mut self) -> Result<BeliefSnapshot, RequestError> {
        // Throw away what is buffered: only a snapshot taken after the request will do.
        {
            let root = self.root.clone();
            let b = match self.ports_mut().and_then(|p| p.belief(&root)) {
                Ok(b) => b,
                Err(f) => return Err(self.broken(f)),
            };
            let _ = b.drain_events();
            loop {
                match b.subscriber.receive() {
                    Ok(Some(_)) => continue,
                    Ok(None) => break,
                    Err(e) => {
                        let f = IpcFailure {
                            service: b.name.clone(),
                            detail: format!("{e:?}"),
                        };
                        return Err(self.broken(f));
                    }
                }
            }
        }
        let started = Instant::now();
        let resp = self.request(ControlRequest::new(ControlKind::BeliefSnapshot, 0))?;
        let want_seq = resp.belief_seq;
        let timeout = self.request_timeout;
        let deadline = started + timeout;
        let root = self.root.to_string();
        let root_v = self.root.clone();
        loop {
            let b = match self.ports_mut().and_then(|p| p.belief(&root_v)) {
                Ok(b) => b,
                Err(f) => return Err(self.broken(f)),
            };
            let _ = b.drain_events();
            let got = match b.subscriber.receive() {
                Ok(Some(s)) => {
                    let h = *s.user_header();
                    // seq 0 from the daemon means "not numbered": take the first one after.
                    (want_seq == 0 || h.seq >= want_seq).then(|| (h, s.payload().to_vec()))
                }
                Ok(None) => None,
                Err(e) => {
                    let f = IpcFailure {
                        service: b.name.clone(),
                        detail: format!("{e:?}"),
                    };
                    return Err(self.broken(f));
                }
            };
            if let Some((h, data)) = got {
                return BeliefSnapshot::new(h, data);
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(RequestError::Timeout {
                    kind: ControlKind::BeliefSnapshot,
                    root,
                    after: timeout,
                });
            }
            if self.termination_requested() {
                return Err(RequestError::Interrupted {
                    kind: ControlKind::BeliefSnapshot,
                });
            }
            let b = match self.ports_mut().and_then(|p| p.belief(&root_v)) {
                Ok(b) => b,
                Err(f) => return Err(self.broken(f)),
            };
            match wait_on(&b.listener, deadline - now) {
                Wake::Woken => {}
                Wake::Interrupted => {
                    return Err(RequestError::Interrupted {
                        kind: ControlKind::BeliefSnapshot,
                    })
                }
                Wake::Failed(detail) => {
                    let f = IpcFailure {
                        service: b.name.clone(),
                        detail,
                    };
                    return Err(self.broken(f));
                }
            }
        }
    }
}

/// True for a dead notifier event id (exposed for applications that use their own listeners).
pub fn is_notifier_dead_event(id: iceoryx2::prelude::EventId) -> bool {
    id == EVENT_NOTIFIER_DEAD
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unique_root(tag: &str) -> String {
        format!("clienttest-{tag}-{}-{}", std::process::id(), shm::now_ns())
    }

    /// A refusal reads as a sentence: the reason code in brackets when the daemon sent one,
    /// never Rust's `Some(..)` / `None`.
    #[test]
    fn a_refusal_names_its_code_without_option_syntax() {
        let e = RequestError::Refused {
            kind: ControlKind::SetPose,
            code: Some(ReasonCode::OutsideMap),
            reason: "(100, 4) is outside the map".into(),
        };
        assert_eq!(
            e.to_string(),
            "the daemon refused SetPose: (100, 4) is outside the map (OutsideMap)"
        );
        let e = RequestError::Refused {
            kind: ControlKind::Relocalize,
            code: None,
            reason: "busy".into(),
        };
        assert_eq!(e.to_string(), "the daemon refused Relocalize: busy");
    }

    /// The architecture rule: planners link this crate without the algorithm. Checked on the
    /// manifests of this crate and of the one crate it builds on.
    #[test]
    fn never_depends_on_the_core() {
        for (name, manifest) in [
            ("client", include_str!("../Cargo.toml")),
            ("shm-types", include_str!("../../shm-types/Cargo.toml")),
        ] {
            let deps: Vec<&str> = manifest
                .lines()
                .map(str::trim)
                .filter(|l| !l.starts_with('#'))
                .filter(|l| l.starts_with("fuzzyloc-"))
                .collect();
            assert!(
                deps.iter().all(|d| !d.starts_with("fuzzyloc-core")),
                "{name} depends on the core: {deps:?}"
            );
        }
    }

    /// A pose client takes a pose and a status slot, never a belief, LPS or
    /// request slot; those are taken by the first call that needs them.
    #[test]
    fn a_pose_client_takes_no_belief_lps_or_request_slot() {
        let root = unique_root("slots");
        let daemon = FakeDaemon::new(&root);
        // Ten: more than the eight belief slots, which would lock everyone out if pose
        // clients took them.
        let mut clients: Vec<Client> = (0..10)
            .map(|_| ClientBuilder::new(&root).create().unwrap())
            .collect();
        daemon.publish_pose(1, 1.0);
        for c in &mut clients {
            assert!(c.daemon_present());
            assert_eq!(c.wait_pose(Duration::from_secs(5)).unwrap().x_m, 1.0);
        }
        let node = services::create_node("slot-probe").unwrap();
        let r = Root::new(&root).unwrap();
        let belief = services::belief(&node, &r).unwrap();
        let lps = services::lps(&node, &r).unwrap();
        let pose = services::pose_v2(&node, &r).unwrap();
        let control = services::control(&node, &r).unwrap();
        assert_eq!(belief.data.dynamic_config().number_of_subscribers(), 0);
        assert_eq!(lps.data.dynamic_config().number_of_subscribers(), 0);
        assert_eq!(control.rpc.dynamic_config().number_of_clients(), 0);
        assert_eq!(pose.data.dynamic_config().number_of_subscribers(), 10);
        assert!(clients[0].latest_lps().unwrap().is_none());
        assert_eq!(lps.data.dynamic_config().number_of_subscribers(), 1);
    }

    #[test]
    fn invalid_root_is_refused_with_reason() {
        let e = ClientBuilder::new("a/b").create().unwrap_err();
        assert!(matches!(e, ConnectError::InvalidRoot(_)));
        assert!(e.to_string().contains("a/b"), "{e}");
    }

    #[test]
    fn set_pose_is_validated_before_sending() {
        let mut c = ClientBuilder::new(unique_root("val")).create().unwrap();
        for bad in [
            SetPose::new(f64::NAN, 0.0, 0.0),
            SetPose::new(0.0, 0.0, f64::INFINITY),
            SetPose::new(0.0, 0.0, 0.0).sigma_xy_m(0.0),
            SetPose::new(0.0, 0.0, 0.0).sigma_heading_rad(-1.0),
        ] {
            let e = c.set_pose(&bad).unwrap_err();
            assert!(matches!(e, RequestError::InvalidArgument { .. }), "{e}");
        }
    }

    #[test]
    fn without_daemon_requests_say_so_and_waits_time_out() {
        let root = unique_root("nod");
        let mut c = ClientBuilder::new(&root)
            .request_timeout(Duration::from_millis(50))
            .create()
            .unwrap();
        assert!(!c.daemon_present());
        let e = c.status().unwrap_err();
        assert!(matches!(e, RequestError::NoDaemon { .. }), "{e}");
        assert!(e.to_string().contains(&root), "{e}");
        assert!(matches!(c.relocalize(), Err(RequestError::NoDaemon { .. })));
        assert!(matches!(c.belief(), Err(RequestError::NoDaemon { .. })));
        assert_eq!(c.latest_pose().unwrap(), None);
        let e = c.wait_pose(Duration::from_millis(20)).unwrap_err();
        assert!(
            matches!(e, ReceiveError::Timeout { what: "pose", .. }),
            "{e}"
        );
    }

    /// A stand-in daemon in the same process (iceoryx2 works the same within one process):
    /// publishes poses and answers requests, so the client's logic is tested without fuzzylocd.
    struct FakeDaemon {
        pose: services::TopicPublisher<PoseEstimateV2>,
        belief: services::TopicPublisher<[f32], BeliefHeader>,
        server: iceoryx2::port::server::Server<Ipc, ControlRequest, (), ControlResponse, ()>,
        reply: Notifier<Ipc>,
        _control: Control,
        _node: Node<Ipc>,
    }

    impl FakeDaemon {
        fn new(root: &str) -> Self {
            let node = services::create_node("fake-daemon").unwrap();
            let root = Root::new(root).unwrap();
            let pose = services::pose_v2(&node, &root)
                .unwrap()
                .publisher()
                .unwrap();
            let belief = services::belief(&node, &root)
                .unwrap()
                .belief_publisher(2 * 3 * 5)
                .unwrap();
            let control = services::control(&node, &root).unwrap();
            let server = control.rpc.server_builder().create().unwrap();
            let reply = control.replies.notifier_builder().create().unwrap();
            Self {
                pose,
                belief,
                server,
                reply,
                _control: control,
                _node: node,
            }
        }
        fn publish_pose(&self, seq: u64, x_m: f64) {
            let mut p = PoseEstimateV2::default();
            (p.seq, p.x_m) = (seq, x_m);
            self.pose.send_copy(p).unwrap();
        }
        /// Answers every pending request: set-pose outside x < 0 is refused.
        fn serve(&self) -> usize {
            let mut n = 0;
            while let Some(active) = self.server.receive().unwrap() {
                let req = *active.payload();
                let resp = match req.kind() {
                    Some(ControlKind::SetPose) if req.x_m < 0.0 => {
                        ControlResponse::new(&req, ReasonCode::OutsideMap, "x < 0 is outside")
                    }
                    Some(ControlKind::BeliefSnapshot) => {
                        let mut s = self
                            .belief
                            .publisher
                            .loan_slice_uninit(30)
                            .unwrap()
                            .write_from_fn(|i| i as f32);
                        *s.user_header_mut() = BeliefHeader {
                            seq: 7,
                            width: 3,
                            height: 2,
                            n_layers: 5,
                            cell_size_m: 0.5,
                            origin_x_m: 1.0,
                            origin_y_m: 2.0,
                            ..Default::default()
                        };
                        s.send().unwrap();
                        self.belief.notify().unwrap();
                        let mut r = ControlResponse::new(&req, ReasonCode::Ok, "");
                        r.belief_seq = 7;
                        r
                    }
                    _ => {
                        let mut r = ControlResponse::new(&req, ReasonCode::Ok, "done");
                        r.status.scans_seen = 42;
                        r
                    }
                };
                active.send_copy(resp).unwrap();
                self.reply.notify().unwrap();
                n += 1;
            }
            n
        }
    }

    #[test]
    fn the_same_client_hears_a_restarted_daemon_and_survives_a_rebuild() {
        let root = unique_root("restart");
        let mut c = ClientBuilder::new(&root).create().unwrap();
        let first = FakeDaemon::new(&root);
        first.publish_pose(1, 1.0);
        assert_eq!(c.wait_pose(Duration::from_secs(5)).unwrap().x_m, 1.0);
        drop(first);
        assert!(
            !c.daemon_present(),
            "a stopped daemon is not reported present"
        );
        // A new daemon: its sequence numbers restart, the client still hands the pose out.
        let second = FakeDaemon::new(&root);
        assert!(c.daemon_present());
        second.publish_pose(1, 2.0);
        assert_eq!(c.wait_pose(Duration::from_secs(5)).unwrap().x_m, 2.0);
        assert_eq!(c.reconnects(), 0, "no rebuild was needed");
        // An explicit rebuild (what an iceoryx2 error triggers) keeps everything working.
        c.reconnect().unwrap();
        assert_eq!(c.reconnects(), 1);
        second.publish_pose(2, 3.0);
        assert_eq!(c.wait_pose(Duration::from_secs(5)).unwrap().x_m, 3.0);
    }

    #[test]
    fn poses_are_delivered_once_and_newest_first() {
        let root = unique_root("pose");
        let daemon = FakeDaemon::new(&root);
        let mut c = ClientBuilder::new(&root).create().unwrap();
        assert!(c.daemon_present());
        daemon.publish_pose(1, 1.0);
        daemon.publish_pose(2, 2.0);
        let p = c.wait_pose(Duration::from_secs(5)).unwrap();
        assert_eq!(p.seq, 2, "the newest of the buffered poses");
        assert!(c.last_pose_received_ns().unwrap() <= shm::now_ns());
        // Nothing new: wait_pose times out rather than returning the same pose twice.
        assert!(matches!(
            c.wait_pose(Duration::from_millis(20)),
            Err(ReceiveError::Timeout { .. })
        ));
        assert_eq!(c.latest_pose().unwrap().map(|p| p.seq), Some(2));
        daemon.publish_pose(3, 3.0);
        assert_eq!(c.latest_pose().unwrap().map(|p| p.x_m), Some(3.0));
        // latest_pose marked it read.
        assert!(c.wait_pose(Duration::from_millis(20)).is_err());
    }

    /// Map→odom from the newest pose composes with its odometry pose back to
    /// the pose (within 1e-9); no odometry, no map→odom.
    #[test]
    fn map_to_odom_of_the_newest_pose() {
        let root = unique_root("m2o");
        let daemon = FakeDaemon::new(&root);
        let mut c = ClientBuilder::new(&root).create().unwrap();
        assert_eq!(c.map_to_odom().unwrap(), None, "no pose yet");
        daemon.publish_pose(1, 1.0);
        c.wait_pose(Duration::from_secs(5)).unwrap();
        assert_eq!(c.map_to_odom().unwrap(), None, "a pose without odometry");
        let mut p = PoseEstimateV2::default();
        (p.seq, p.scan_stamp_ns) = (2, 777);
        (p.x_m, p.y_m, p.heading_rad) = (4.0, -2.5, 2.8);
        (p.odom_x_m, p.odom_y_m, p.odom_heading_rad, p.odom_valid) = (12.0, 3.0, -7.5, 1);
        daemon.pose.send_copy(p).unwrap();
        let got = c.wait_pose(Duration::from_secs(5)).unwrap();
        let m = c.map_to_odom().unwrap().expect("map→odom");
        assert_eq!((m.stamp_ns, m.pose_seq), (777, 2));
        let back = m.transform.compose(&got.odom_pose().unwrap());
        assert!(
            (back.x_m - 4.0).abs() < 1e-9 && (back.y_m + 2.5).abs() < 1e-9,
            "{back:?}"
        );
        assert!(shm::wrap_angle_rad(back.heading_rad - 2.8).abs() < 1e-9);
    }

    /// A daemon that publishes only v1 poses is named as too old, rather
    /// than the client timing out as if no daemon were there.
    #[test]
    fn an_old_daemon_with_v1_poses_only_is_a_version_error() {
        let root = unique_root("v1only");
        let node = services::create_node("old-daemon").unwrap();
        let r = Root::new(&root).unwrap();
        let v1 = services::pose(&node, &r).unwrap().publisher().unwrap();
        v1.send_copy(PoseEstimate::default()).unwrap();
        let mut c = ClientBuilder::new(&root).create().unwrap();
        let e = c.wait_pose(Duration::from_millis(50)).unwrap_err();
        assert!(matches!(e, ReceiveError::OldDaemon { .. }), "{e}");
        let msg = e.to_string();
        assert!(
            msg.contains("PoseEstimate.v1") && msg.contains("upgrade fuzzylocd"),
            "{msg}"
        );
    }

    #[test]
    fn requests_round_trip_through_a_server() {
        // The fake daemon serves on another thread (its own node and ports: ipc ports are
        // single-threaded).
        let root = unique_root("rpc");
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let (stop_tx, stop_rx) = std::sync::mpsc::channel::<()>();
        let r2 = root.clone();
        let server = std::thread::spawn(move || {
            let d = FakeDaemon::new(&r2);
            ready_tx.send(()).unwrap();
            let mut served = 0;
            while stop_rx.try_recv().is_err() {
                served += d.serve();
                std::thread::sleep(Duration::from_millis(1));
            }
            served
        });
        ready_rx.recv().unwrap();
        let mut c = ClientBuilder::new(&root)
            .request_timeout(Duration::from_secs(10))
            .create()
            .unwrap();
        assert_eq!(c.status().unwrap().scans_seen, 42);
        assert_eq!(c.relocalize().unwrap().reason(), "done");
        c.set_pose(&SetPose::new(1.0, 2.0, 0.3)).unwrap();
        match c.set_pose(&SetPose::new(-1.0, 2.0, 0.3)) {
            Err(RequestError::Refused { kind, code, reason }) => {
                assert_eq!(kind, ControlKind::SetPose);
                assert_eq!(code, Some(ReasonCode::OutsideMap));
                assert_eq!(reason, "x < 0 is outside");
            }
            other => panic!("expected a refusal, got {other:?}"),
        }
        let b = c.belief().unwrap();
        assert_eq!((b.header.width, b.header.height, b.header.seq), (3, 2, 7));
        assert_eq!(b.heights().unwrap(), &[0.0, 1.0, 2.0, 3.0, 4.0, 5.0]);
        assert_eq!(b.layer(shm::BELIEF_LAYER_BIAS).unwrap()[0], 24.0);
        assert_eq!(b.cell_centre(2, 1), (2.0, 2.5));
        stop_tx.send(()).unwrap();
        assert_eq!(server.join().unwrap(), 5);
    }

    #[test]
    fn malformed_snapshots_are_refused() {
        let h = BeliefHeader {
            width: 3,
            height: 2,
            n_layers: 5,
            cell_size_m: 0.1,
            ..Default::default()
        };
        let e = BeliefSnapshot::new(h, vec![0.0; 29]).unwrap_err();
        assert!(
            e.to_string().contains("needs 30 floats, the sample has 29"),
            "{e}"
        );
        let e = BeliefSnapshot::new(
            BeliefHeader {
                cell_size_m: f64::NAN,
                ..h
            },
            vec![0.0; 30],
        );
        assert!(e.is_err());
        assert!(BeliefSnapshot::new(BeliefHeader { n_layers: 0, ..h }, vec![]).is_err());
        assert!(BeliefSnapshot::new(h, vec![0.0; 30]).is_ok());
    }
}
