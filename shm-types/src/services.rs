//! The ONE place where fuzzyloc's iceoryx2 services are built, with their QoS.
//!
//! iceoryx2 lets the first creator of a service fix its QoS; a later opener that asks for more
//! fails (`DoesNotSupportRequested…`). Every process therefore opens services only through the
//! functions below. Service names are `fuzzyloc/<root>/<service>`; `<root>` names a robot (or a
//! test) so several can share one machine. Every data service has an event service of the same
//! name: publish-subscribe never wakes anyone, so publishers `send` and then `notify`
//! ([`TopicPublisher::send_copy`] does both).
//!
//! | service | payload | history | max buffer | publishers | subscribers |
//! |---|---|---|---|---|---|
//! | `scan` | [`LaserScan`] | 0 | 4 (overflow drops the oldest) | 4 | 16 |
//! | `odometry` | [`OdometrySample`] | 1 | 64 | 4 | 16 |
//! | `pose` | [`PoseEstimate`] (v1, kept for v1 readers) | 1 | 16 | 2 | [`ClientCapacity`] (default 128) |
//! | `pose_v2` | [`PoseEstimateV2`] | 1 | 16 | 2 | [`ClientCapacity`] (default 128) |
//! | `lps` | [`LpsSegments`] | 1 | 2 | 2 | [`ClientCapacity`] (default 16) |
//! | `belief` | `[f32]` + [`BeliefHeader`] | 1 | 1 | 2 | [`ClientCapacity`] (default 8) |
//! | `truth` | [`Truth`] | 1 | 64 | 4 | 16 |
//! | `hw_status` | [`HwStatus`] | 1 | 4 | 4 | 16 |
//! | `daemon_status` | [`DaemonStatus`] | 1 | 4 | 2 | [`ClientCapacity`] (default 128) |
//! | `control` | [`ControlRequest`] → [`ControlResponse`] | – | – | **1 server** | [`ClientCapacity`] (default 128 clients) |
//!
//! `control` allows a single server: that is the "one daemon per root" lock (a dead daemon's
//! server port is reclaimed by the dead-node cleanup that runs when a node is created).
//! Requests wake the daemon through the `control` event service; the daemon's answers are
//! announced on the `control_reply` event service.
//!
//! **Versions.** A payload's layout change bumps its type name (`fuzzyloc.X.vN`) and gets a
//! service of its own (`pose_v2`), published beside the old one while readers of the old one
//! may exist: an old reader keeps working. Opening a service with another version of its
//! payload is refused by iceoryx2; that is reported as [`ServiceError::IncompatibleVersion`],
//! and a reader that finds only the old service's publishers (an older daemon) can tell so
//! with [`pose_v1_publishers`].
//!
//! **Client-facing services** (`pose`, `pose_v2`, `lps`, `belief`, `daemon_status`, `control`) admit as
//! many clients as their creator's [`ClientCapacity`] says (the daemon's `[clients]` config
//! keys). Their plain functions ([`pose`], …) *join*: they open the existing service without
//! asking for any QoS, so a client fits whatever capacity the daemon chose, and create it with
//! the default capacity only when it does not exist yet. The `*_with` variants open or create
//! with an explicit capacity (the daemon). Each of those services, and its event service, admits
//! `capacity + 16` nodes; `control` admits a node for every client of every kind (a client
//! opens it to see whether a daemon is there, without taking a request slot).
//!
//! **Where iceoryx2 keeps its files.** By default iceoryx2's records and sockets live in
//! `/tmp/iceoryx2/`, a directory any local user may create first (and then own). On a robot,
//! set [`IPC_DIR_ENV`] (`FUZZYLOC_IPC_DIR`) to a directory of the service user's own (the units
//! create `/run/fuzzyloc` with systemd's `RuntimeDirectory=`); every process of the robot, and
//! every client, must be given the same one. [`ipc_config`] checks it before any node is made:
//! it must be a real directory (no symlink) owned by this process's user (or by one of its
//! groups with `rwx`), with no access for others (mode 0700, 0750 or 0770).
//! [`IPC_PREFIX_ENV`] (`FUZZYLOC_IPC_PREFIX`) sets the prefix of iceoryx2's files (its shared
//! memory in `/dev/shm` included, which ignores the root path): processes with different
//! prefixes never see each other, like separate robots on one machine.
//!
//! Otherwise max nodes is 64 for every service, event services allow 32 notifiers and 64 listeners. All
//! event services emit [`EVENT_NOTIFIER_DEAD`] to their listeners when a dead notifier (a crashed
//! publisher process) is cleaned up.

use core::fmt::Debug;
use std::path::Path;
use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe, request_response};

use crate::{
    BeliefHeader, ControlRequest, ControlResponse, DaemonStatus, HwStatus, LaserScan, LpsSegments,
    OdometrySample, PoseEstimate, PoseEstimateV2, Truth,
};

/// The iceoryx2 service variant used by every fuzzyloc process (inter-process, single-threaded
/// ports: keep all ports of a node on one thread).
pub type Ipc = ipc::Service;
/// A publish-subscribe port factory of fuzzyloc.
pub type PubSubFactory<T, H = ()> = publish_subscribe::PortFactory<Ipc, T, H>;
/// An event port factory of fuzzyloc.
pub type EventFactory = event::PortFactory<Ipc>;
/// The control service's port factory.
pub type ControlFactory =
    request_response::PortFactory<Ipc, ControlRequest, (), ControlResponse, ()>;

/// Event id of an ordinary "new sample" notification.
pub const EVENT_SAMPLE: EventId = EventId::new(0);
/// Event id listeners receive when a dead notifier of the service is cleaned up.
pub const EVENT_NOTIFIER_DEAD: EventId = EventId::new(200);

const MAX_NODES: usize = 64;
/// Nodes a client-facing service admits beyond its client capacity (daemon, hw, tools).
const NODE_MARGIN: usize = 16;

/// Largest accepted value of each [`ClientCapacity`] field.
pub const MAX_CLIENT_CAPACITY: usize = 1024;

/// How many clients each client-facing service admits, per kind of client, so that followers
/// of the pose cannot take the slots of `status` and `relocalize`. Fixed by the creator of the
/// services, the daemon.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClientCapacity {
    /// `pose` subscribers (`fuzzyloc pose --follow`, planners). Default 128.
    pub pose_subscribers: usize,
    /// `daemon_status` subscribers. Default 128.
    pub status_subscribers: usize,
    /// `lps` subscribers (viewers). Default 16.
    pub lps_subscribers: usize,
    /// `belief` subscribers (viewers; each holds a large sample). Default 8.
    pub belief_subscribers: usize,
    /// `control` clients (requests: status, relocalize, set-pose, belief). Default 128.
    pub control_clients: usize,
}

impl Default for ClientCapacity {
    fn default() -> Self {
        Self {
            pose_subscribers: 128,
            status_subscribers: 128,
            lps_subscribers: 16,
            belief_subscribers: 8,
            control_clients: 128,
        }
    }
}

impl ClientCapacity {
    /// Every field in `[1, MAX_CLIENT_CAPACITY]`; the error names the field.
    pub fn validate(&self) -> Result<(), (&'static str, usize)> {
        for (name, v) in [
            ("pose_subscribers", self.pose_subscribers),
            ("status_subscribers", self.status_subscribers),
            ("lps_subscribers", self.lps_subscribers),
            ("belief_subscribers", self.belief_subscribers),
            ("control_clients", self.control_clients),
        ] {
            if !(1..=MAX_CLIENT_CAPACITY).contains(&v) {
                return Err((name, v));
            }
        }
        Ok(())
    }
    /// Nodes the `control` service admits: every client of every kind, plus the margin.
    fn control_nodes(&self) -> usize {
        self.pose_subscribers
            + self.status_subscribers
            + self.lps_subscribers
            + self.belief_subscribers
            + self.control_clients
            + NODE_MARGIN
    }
}

/// How a service is opened.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Open {
    /// Open or create with the given QoS (fails if an existing service offers less).
    Require,
    /// Open whatever exists without asking for any QoS; create with the given QoS if absent.
    Join,
}
const EVENT_MAX_NOTIFIERS: usize = 32;
const EVENT_MAX_LISTENERS: usize = 64;
/// Retries for a transient state of iceoryx2 (upstream eclipse-iceoryx/iceoryx2#1578): an open
/// fails while another process cleans the service up.
const OPEN_RETRIES: u32 = 10;
const OPEN_RETRY_PAUSE: Duration = Duration::from_millis(100);

/// Why a service, a port or a node could not be made.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ServiceError {
    #[error("invalid root {root:?}: {reason}")]
    InvalidRoot { root: String, reason: &'static str },
    #[error("invalid service name {name:?}: {detail}")]
    InvalidName { name: String, detail: String },
    #[error("cannot open or create the {pattern} service {name}: {detail}")]
    OpenOrCreate {
        name: String,
        pattern: &'static str,
        detail: String,
    },
    #[error("cannot create a {port} on {name}: {detail}")]
    Port {
        name: String,
        port: &'static str,
        detail: String,
    },
    #[error("cannot create the iceoryx2 node {name:?}: {detail}")]
    Node { name: String, detail: String },
    /// The service exists with another version (type name, size or alignment) of its payload.
    #[error(
        "{name} carries another version of its payload than this program's {type_name}: \
         the publisher and this reader were built from different fuzzyloc releases"
    )]
    IncompatibleVersion {
        name: String,
        type_name: &'static str,
    },
    /// iceoryx2's node counter in `/dev/shm` is damaged: node creation would wait forever.
    #[error(
        "cannot create the iceoryx2 node {name:?}: {reason}; when no fuzzyloc process is \
         running, remove it (it is recreated)"
    )]
    DamagedNodeCounter { name: String, reason: String },
    /// iceoryx2's files belong to another user (they are private to the user that made them).
    #[error("cannot use {name}: permission denied: {reason}")]
    PermissionDenied { name: String, reason: String },
    /// The prefix named by [`IPC_PREFIX_ENV`] is not a usable file-name prefix.
    #[error("{env}={value}: {reason}")]
    IpcPrefix {
        env: &'static str,
        value: String,
        reason: String,
    },
    /// The directory named by [`IPC_DIR_ENV`] is not one this process may trust or use.
    #[error("{env}={path}: {reason}")]
    IpcDir {
        env: &'static str,
        path: String,
        reason: String,
    },
}

/// The environment variable naming the directory of iceoryx2's files (its root path). Unset:
/// iceoryx2's default (`/tmp/iceoryx2/`, or what an iceoryx2 config file says).
pub const IPC_DIR_ENV: &str = "FUZZYLOC_IPC_DIR";

/// Environment variable naming the prefix of iceoryx2's files (default iceoryx2's `iox2_`):
/// 1–32 letters, digits or `_`.
pub const IPC_PREFIX_ENV: &str = "FUZZYLOC_IPC_PREFIX";

/// The prefix of [`IPC_PREFIX_ENV`], checked.
fn ipc_prefix(value: &std::ffi::OsStr) -> Result<iceoryx2::prelude::FileName, ServiceError> {
    let text = value.to_string_lossy();
    let bad = |reason: &str| ServiceError::IpcPrefix {
        env: IPC_PREFIX_ENV,
        value: text.chars().take(40).collect(),
        reason: reason.to_string(),
    };
    if text.is_empty() || text.len() > 32 {
        return Err(bad("must be 1 to 32 characters"));
    }
    if !text.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_') {
        return Err(bad("only letters, digits and '_' are allowed"));
    }
    iceoryx2::prelude::FileName::new(text.as_bytes())
        .map_err(|e| bad(&format!("not a file name iceoryx2 accepts ({e:?})")))
}

/// The iceoryx2 configuration every fuzzyloc node is made with: iceoryx2's global one, with its
/// root path set to the directory of [`IPC_DIR_ENV`] when that is set, after
/// [`check_ipc_dir`] accepted it, and its file prefix set to [`IPC_PREFIX_ENV`] when that is
/// set (checked: 1–32 letters, digits or `_`).
pub fn ipc_config() -> Result<Config, ServiceError> {
    let mut config = Config::global_config().clone();
    if let Some(p) = std::env::var_os(IPC_PREFIX_ENV) {
        config.global.prefix = ipc_prefix(&p)?;
    }
    let Some(dir) = std::env::var_os(IPC_DIR_ENV) else {
        return Ok(config);
    };
    let dir = std::path::PathBuf::from(dir);
    let bad = |reason: String| ServiceError::IpcDir {
        env: IPC_DIR_ENV,
        path: dir.display().to_string(),
        reason,
    };
    check_ipc_dir(&dir).map_err(bad)?;
    let mut text = dir
        .to_str()
        .ok_or_else(|| bad("not UTF-8".into()))?
        .to_string();
    if !text.ends_with('/') {
        text.push('/');
    }
    let root = iceoryx2::prelude::Path::new(text.as_bytes())
        .map_err(|e| bad(format!("not a path iceoryx2 accepts ({e:?})")))?;
    config.global.set_root_path(&root);
    Ok(config)
}

/// Whether `dir` may hold this robot's iceoryx2 files: an absolute path to a directory (not a
/// symlink, which another user could have planted), owned by this process's user or by one of
/// its groups with `rwx` for the group, and with no access for others. The error says what is
/// wrong, with the owner and mode found.
pub fn check_ipc_dir(dir: &Path) -> Result<(), String> {
    use std::os::unix::fs::MetadataExt;
    if !dir.is_absolute() {
        return Err("must be an absolute path".into());
    }
    let m = std::fs::symlink_metadata(dir).map_err(|e| match e.kind() {
        std::io::ErrorKind::NotFound => {
            "no such directory (systemd creates it with RuntimeDirectory=; by hand: \
             install -d -m 0750 DIR)"
                .to_string()
        }
        _ => format!("cannot read it: {e}"),
    })?;
    if m.file_type().is_symlink() {
        return Err("is a symlink: name the directory itself".into());
    }
    if !m.is_dir() {
        return Err("is not a directory".into());
    }
    let mode = m.mode() & 0o7777;
    let found = format!("owner uid {}, gid {}, mode {mode:04o}", m.uid(), m.gid());
    if mode & 0o007 != 0 {
        return Err(format!(
            "{found}: other users have access; use mode 0700, 0750 or 0770 \
             (RuntimeDirectoryMode=)"
        ));
    }
    // SAFETY: geteuid has no preconditions.
    let me = unsafe { libc::geteuid() };
    if m.uid() == me {
        return Ok(());
    }
    if mode & 0o070 == 0o070 && own_groups().contains(&m.gid()) {
        return Ok(());
    }
    Err(format!(
        "{found}: not owned by this process's user (uid {me}) nor writable by one of its groups"
    ))
}

/// The effective and supplementary group ids of this process.
fn own_groups() -> Vec<u32> {
    // SAFETY: getegid has no preconditions.
    let mut out = vec![unsafe { libc::getegid() }];
    // SAFETY: a zero-length call only returns the count.
    let n = unsafe { libc::getgroups(0, std::ptr::null_mut()) };
    if n > 0 {
        let mut g = vec![0 as libc::gid_t; n as usize];
        // SAFETY: `g` has room for `n` ids.
        let got = unsafe { libc::getgroups(n, g.as_mut_ptr()) };
        if got > 0 {
            out.extend(g[..got as usize].iter().copied());
        }
    }
    out
}

/// Why iceoryx2 failed, when the cause is that this process may not use its files: the first
/// of iceoryx2's directories (root, nodes, services) and `/dev/shm` that this process cannot
/// enter and write, with its owner and mode. iceoryx2 itself reports this as `InternalError`.
pub fn permission_problem() -> Option<String> {
    use std::os::unix::fs::MetadataExt;
    let config = ipc_config().unwrap_or_else(|_| Config::global_config().clone());
    let g = &config.global;
    let to_string = |p: &dyn core::fmt::Display| p.to_string();
    let dirs = [
        to_string(g.root_path()),
        to_string(&g.node_dir()),
        to_string(&g.service_dir()),
        "/dev/shm".to_string(),
    ];
    for dir in dirs {
        let Ok(c) = std::ffi::CString::new(dir.clone()) else {
            continue;
        };
        // SAFETY: `c` is a valid NUL-terminated string for the duration of the call.
        let denied = unsafe { libc::access(c.as_ptr(), libc::W_OK | libc::X_OK) } != 0
            && std::io::Error::last_os_error().kind() == std::io::ErrorKind::PermissionDenied;
        if denied {
            let owner = std::fs::metadata(&dir)
                .map(|m| {
                    format!(
                        "owner uid {}, gid {}, mode {:04o}",
                        m.uid(),
                        m.gid(),
                        m.mode() & 0o7777
                    )
                })
                .unwrap_or_else(|_| "owner unknown".into());
            // SAFETY: geteuid has no preconditions.
            let me = unsafe { libc::geteuid() };
            return Some(format!(
                "{dir} ({owner}) is not writable by this process (uid {me}): every fuzzyloc \
                 process of a robot must run as the same user"
            ));
        }
    }
    None
}

/// A failure on `name`, as [`ServiceError::PermissionDenied`] when that is the cause.
fn diagnose(name: &str, e: ServiceError) -> ServiceError {
    let detail = e.to_string();
    if detail.contains("InternalError")
        || detail.contains("InsufficientPermissions")
        || detail.contains("PermissionDenied")
    {
        if let Some(reason) = permission_problem() {
            return ServiceError::PermissionDenied {
                name: name.to_string(),
                reason,
            };
        }
    }
    e
}

/// A validated service root: 1–64 characters of `[A-Za-z0-9_.-]`.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Root(String);

impl Root {
    pub fn new(root: &str) -> Result<Root, ServiceError> {
        let bad = |reason| {
            Err(ServiceError::InvalidRoot {
                root: root.to_string(),
                reason,
            })
        };
        if root.is_empty() {
            return bad("empty");
        }
        if root.len() > 64 {
            return bad("longer than 64 characters");
        }
        if !root
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-' || b == b'.')
        {
            return bad("only letters, digits, '_', '-' and '.' are allowed");
        }
        Ok(Root(root.to_string()))
    }
    pub fn as_str(&self) -> &str {
        &self.0
    }
    /// `fuzzyloc/<root>/<service>`.
    pub fn service_name(&self, service: &str) -> String {
        format!("fuzzyloc/{}/{}", self.0, service)
    }
}

impl core::fmt::Display for Root {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(&self.0)
    }
}

/// Bytes of iceoryx2 0.10's node counter (`<prefix>…<global_mgmt_suffix>` in `/dev/shm`).
const NODE_COUNTER_BYTES: u64 = 16;

/// Why iceoryx2's node counter in `dir` is damaged, if it is: the file exists but is shorter
/// than the counter. It is world-writable (daemon/README.md), and a truncated one makes every
/// node creation wait forever for an initialisation that never comes; checked before creating
/// a node so that every process fails with this message instead of hanging.
pub fn damaged_node_counter(dir: &Path, prefix: &str, suffix: &str) -> Option<String> {
    let path = node_counter_path(dir, prefix, suffix)?;
    // Not followed: a symlink in place of the counter is itself the damage.
    let m = std::fs::symlink_metadata(&path).ok()?;
    if m.is_file() && m.len() < NODE_COUNTER_BYTES {
        return Some(format!(
            "its node counter {} is truncated ({} of {NODE_COUNTER_BYTES} bytes)",
            path.display(),
            m.len()
        ));
    }
    (!m.is_file()).then(|| {
        let kind = if m.is_dir() {
            "directory"
        } else if m.file_type().is_symlink() {
            "symbolic link"
        } else {
            "special file"
        };
        format!(
            "its node counter {} is not a file (a {kind})",
            path.display()
        )
    })
}

/// Whether `file` is the node counter of `prefix`: `<prefix><40 hex digits>_node.<version>
/// <suffix>` (iceoryx2 0.10's name). The hash after the prefix is what keeps prefix `robot1`
/// from taking `robot10`'s counter for its own.
fn is_node_counter(file: &str, prefix: &str, suffix: &str) -> bool {
    let Some(rest) = file.strip_prefix(prefix) else {
        return false;
    };
    rest.ends_with(suffix)
        && rest.len() > 41
        && rest.as_bytes()[..40].iter().all(u8::is_ascii_hexdigit)
        && rest[40..].starts_with("_node.")
}

/// The node counter's path in `dir`, if there is one.
fn node_counter_path(dir: &Path, prefix: &str, suffix: &str) -> Option<std::path::PathBuf> {
    std::fs::read_dir(dir).ok()?.flatten().find_map(|e| {
        let f = e.file_name();
        let f = f.to_str()?;
        is_node_counter(f, prefix, suffix).then(|| e.path())
    })
}

/// Creates a node with the process-wide iceoryx2 configuration. `name` is shown by
/// `iox2 node list` (the daemon uses it to find a live daemon of the same root).
pub fn create_node(name: &str) -> Result<Node<Ipc>, ServiceError> {
    create_node_with(name, SignalHandlingMode::HandleTerminationRequests)
}

/// Like [`create_node`] with an explicit signal handling mode (use `Disabled` when the process
/// handles SIGINT/SIGTERM itself, and then also on its WaitSet).
pub fn create_node_with(name: &str, mode: SignalHandlingMode) -> Result<Node<Ipc>, ServiceError> {
    let err = |detail: String| ServiceError::Node {
        name: name.to_string(),
        detail,
    };
    let node_name = NodeName::new(name).map_err(|e| err(format!("{e:?}")))?;
    let config = ipc_config()?;
    let g = &config.global;
    let prefix = g.prefix.to_string();
    let suffix = g.node.global_mgmt_suffix.to_string();
    if let Some(reason) = damaged_node_counter(Path::new("/dev/shm"), &prefix, &suffix) {
        return Err(ServiceError::DamagedNodeCounter {
            name: name.to_string(),
            reason,
        });
    }
    NodeBuilder::new()
        .config(&config)
        .name(&node_name)
        .signal_handling_mode(mode)
        .create::<Ipc>()
        .map_err(|e| {
            // A counter whose content is garbage (any 16 bytes another user wrote) gives no
            // usable node id: say which file, not only iceoryx2's variant.
            if matches!(
                e,
                iceoryx2::node::NodeCreationFailure::UnableToGenerateUniqueNodeId
            ) {
                if let Some(path) = node_counter_path(Path::new("/dev/shm"), &prefix, &suffix) {
                    return ServiceError::DamagedNodeCounter {
                        name: name.to_string(),
                        reason: format!(
                            "no node id could be drawn from its node counter {} (damaged: \
                             its content was overwritten, or it is unreadable)",
                            path.display()
                        ),
                    };
                }
            }
            diagnose(
                &format!("the iceoryx2 node {name:?}"),
                err(format!("{e:?}")),
            )
        })
}

/// A data service plus its wake-up event service.
#[derive(Debug)]
pub struct Topic<T: Debug + IceoryxSend + ?Sized + 'static, H: Debug + ZeroCopySend = ()> {
    pub name: String,
    pub data: PubSubFactory<T, H>,
    pub event: EventFactory,
}

/// A publisher with its notifier: [`TopicPublisher::send_copy`] sends and wakes subscribers.
#[derive(Debug)]
pub struct TopicPublisher<T: Debug + IceoryxSend + ?Sized + 'static, H: Debug + ZeroCopySend = ()> {
    pub name: String,
    pub publisher: Publisher<Ipc, T, H>,
    pub notifier: Notifier<Ipc>,
}

/// A subscriber with its listener (attach the listener to a WaitSet; always drain it).
#[derive(Debug)]
pub struct TopicSubscriber<T: Debug + IceoryxSend + ?Sized + 'static, H: Debug + ZeroCopySend = ()>
{
    pub name: String,
    pub subscriber: Subscriber<Ipc, T, H>,
    pub listener: Listener<Ipc>,
}

impl<T: Debug + IceoryxSend + ?Sized + 'static, H: Debug + ZeroCopySend> Topic<T, H> {
    /// The event notifier of this topic.
    pub fn notifier(&self) -> Result<Notifier<Ipc>, ServiceError> {
        self.event
            .notifier_builder()
            .default_event_id(EVENT_SAMPLE)
            .create()
            .map_err(|e| self.port_err("notifier", e))
    }
    pub fn listener(&self) -> Result<Listener<Ipc>, ServiceError> {
        self.event
            .listener_builder()
            .create()
            .map_err(|e| self.port_err("listener", e))
    }
    /// A subscriber and its listener. `buffer` is clamped to the service's maximum.
    pub fn subscriber(&self, buffer: Option<usize>) -> Result<TopicSubscriber<T, H>, ServiceError> {
        let mut b = self.data.subscriber_builder();
        if let Some(n) = buffer {
            b = b.buffer_size(n.min(self.data.static_config().subscriber_max_buffer_size()));
        }
        let subscriber = b.create().map_err(|e| self.port_err("subscriber", e))?;
        Ok(TopicSubscriber {
            name: self.name.clone(),
            subscriber,
            listener: self.listener()?,
        })
    }
    fn port_err(&self, port: &'static str, e: impl Debug) -> ServiceError {
        ServiceError::Port {
            name: self.name.clone(),
            port,
            detail: format!("{e:?}"),
        }
    }
}

impl<T: Debug + ZeroCopySend + Copy + 'static, H: Debug + ZeroCopySend + Default> Topic<T, H> {
    /// A publisher of fixed-size samples with its notifier.
    pub fn publisher(&self) -> Result<TopicPublisher<T, H>, ServiceError> {
        let publisher = self
            .data
            .publisher_builder()
            .create()
            .map_err(|e| self.port_err("publisher", e))?;
        Ok(TopicPublisher {
            name: self.name.clone(),
            publisher,
            notifier: self.notifier()?,
        })
    }
}

impl Topic<[f32], BeliefHeader> {
    /// A belief publisher for exactly `n_floats` floats per snapshot (static allocation).
    pub fn belief_publisher(
        &self,
        n_floats: usize,
    ) -> Result<TopicPublisher<[f32], BeliefHeader>, ServiceError> {
        let publisher = self
            .data
            .publisher_builder()
            .initial_max_slice_len(n_floats.max(1))
            .allocation_strategy(AllocationStrategy::Static)
            .create()
            .map_err(|e| self.port_err("publisher", e))?;
        Ok(TopicPublisher {
            name: self.name.clone(),
            publisher,
            notifier: self.notifier()?,
        })
    }
}

/// Why a sample could not be sent.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("cannot {what} on {name}: {detail}")]
pub struct SendError {
    pub name: String,
    pub what: &'static str,
    pub detail: String,
}

impl<T: Debug + ZeroCopySend + Copy + 'static, H: Debug + ZeroCopySend + Default>
    TopicPublisher<T, H>
{
    /// Sends a copy of `value` and notifies the listeners.
    pub fn send_copy(&self, value: T) -> Result<(), SendError> {
        let err = |what, detail: String| SendError {
            name: self.name.clone(),
            what,
            detail,
        };
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| err("loan", format!("{e:?}")))?;
        sample
            .write_payload(value)
            .send()
            .map_err(|e| err("send", format!("{e:?}")))?;
        self.notify()
    }
}

impl<T: Debug + IceoryxSend + ?Sized + 'static, H: Debug + ZeroCopySend> TopicPublisher<T, H> {
    /// Wakes the listeners (call after every send done by hand, e.g. an in-place loan).
    pub fn notify(&self) -> Result<(), SendError> {
        self.notifier.notify().map(|_| ()).map_err(|e| SendError {
            name: self.name.clone(),
            what: "notify",
            detail: format!("{e:?}"),
        })
    }
}

impl<T: Debug + IceoryxSend + ?Sized + 'static, H: Debug + ZeroCopySend> TopicSubscriber<T, H> {
    /// Consumes all pending events of the listener without blocking (must be done on every
    /// WaitSet wake-up, else the WaitSet fires again immediately). Returns whether a dead
    /// notifier was reported.
    pub fn drain_events(&self) -> bool {
        let mut dead = false;
        let _ = self
            .listener
            .try_wait(|ev| dead |= ev.id == EVENT_NOTIFIER_DEAD);
        dead
    }
}

/// Retries the transient open/create failures of iceoryx2 (#1578, racing creators).
fn with_retry<T, E: Debug>(
    name: &str,
    pattern: &'static str,
    mut f: impl FnMut() -> Result<T, E>,
) -> Result<T, ServiceError> {
    const TRANSIENT: [&str; 6] = [
        "SystemInFlux",
        "ServiceInCorruptedState",
        "IsMarkedForDestruction",
        "HangsInCreation",
        "IsBeingCreatedByAnotherInstance",
        "AlreadyExists",
    ];
    let mut attempt = 0;
    loop {
        match f() {
            Ok(v) => return Ok(v),
            Err(e) => {
                let detail = format!("{e:?}");
                attempt += 1;
                if attempt >= OPEN_RETRIES || !TRANSIENT.iter().any(|t| detail.contains(t)) {
                    let e = ServiceError::OpenOrCreate {
                        name: name.to_string(),
                        pattern,
                        detail,
                    };
                    return Err(diagnose(name, e));
                }
                std::thread::sleep(OPEN_RETRY_PAUSE);
            }
        }
    }
}

fn service_name(name: &str) -> Result<ServiceName, ServiceError> {
    ServiceName::new(name).map_err(|e| ServiceError::InvalidName {
        name: name.to_string(),
        detail: format!("{e:?}"),
    })
}

fn event_service(node: &Node<Ipc>, name: &str) -> Result<EventFactory, ServiceError> {
    event_service_sized(
        node,
        name,
        EventSize {
            nodes: MAX_NODES,
            notifiers: EVENT_MAX_NOTIFIERS,
            listeners: EVENT_MAX_LISTENERS,
        },
        Open::Require,
    )
}

/// Capacity of one event service.
#[derive(Debug, Clone, Copy)]
struct EventSize {
    nodes: usize,
    notifiers: usize,
    listeners: usize,
}

fn event_service_sized(
    node: &Node<Ipc>,
    name: &str,
    size: EventSize,
    how: Open,
) -> Result<EventFactory, ServiceError> {
    let sn = service_name(name)?;
    if how == Open::Join {
        if let Ok(f) = node.service_builder(&sn).event().open() {
            return Ok(f);
        }
    }
    with_retry(name, "event", || {
        node.service_builder(&sn)
            .event()
            .max_nodes(size.nodes)
            .max_notifiers(size.notifiers)
            .max_listeners(size.listeners)
            .event_id_max_value(255)
            .notifier_dead_event(EVENT_NOTIFIER_DEAD)
            .open_or_create()
    })
}

/// QoS of one publish-subscribe service.
#[derive(Debug, Clone, Copy)]
struct Qos {
    history: usize,
    buffer: usize,
    borrowed: usize,
    publishers: usize,
    subscribers: usize,
}

fn topic<T: Debug + ZeroCopySend + 'static>(
    node: &Node<Ipc>,
    root: &Root,
    service: &str,
    q: Qos,
) -> Result<Topic<T>, ServiceError> {
    let name = root.service_name(service);
    let sn = service_name(&name)?;
    let data = with_retry(&name, "publish-subscribe", || {
        node.service_builder(&sn)
            .publish_subscribe::<T>()
            .history_size(q.history)
            .subscriber_max_buffer_size(q.buffer)
            .subscriber_max_borrowed_samples(q.borrowed)
            .max_publishers(q.publishers)
            .max_subscribers(q.subscribers)
            .max_nodes(MAX_NODES)
            .enable_safe_overflow(true)
            .open_or_create()
    })?;
    let event = event_service(node, &name)?;
    Ok(Topic { name, data, event })
}

/// A client-facing topic admitting `q.subscribers` subscribers (see the module docs).
fn client_topic<T: Debug + ZeroCopySend + 'static>(
    node: &Node<Ipc>,
    root: &Root,
    service: &str,
    q: Qos,
    how: Open,
) -> Result<Topic<T>, ServiceError> {
    let name = root.service_name(service);
    let sn = service_name(&name)?;
    let nodes = q.subscribers + NODE_MARGIN;
    let size = EventSize {
        nodes,
        notifiers: EVENT_MAX_NOTIFIERS,
        listeners: nodes,
    };
    if how == Open::Join {
        if let Ok(data) = node.service_builder(&sn).publish_subscribe::<T>().open() {
            let event = event_service_sized(node, &name, size, Open::Join)?;
            return Ok(Topic { name, data, event });
        }
    }
    let data = with_retry(&name, "publish-subscribe", || {
        node.service_builder(&sn)
            .publish_subscribe::<T>()
            .history_size(q.history)
            .subscriber_max_buffer_size(q.buffer)
            .subscriber_max_borrowed_samples(q.borrowed)
            .max_publishers(q.publishers)
            .max_subscribers(q.subscribers)
            .max_nodes(nodes)
            .enable_safe_overflow(true)
            .open_or_create()
    })
    .map_err(|e| version_error::<T>(e))?;
    let event = event_service_sized(node, &name, size, Open::Require)?;
    Ok(Topic { name, data, event })
}

/// iceoryx2's "IncompatibleTypes" as the typed [`ServiceError::IncompatibleVersion`].
fn version_error<T: ZeroCopySend>(e: ServiceError) -> ServiceError {
    match e {
        ServiceError::OpenOrCreate { name, detail, .. } if detail.contains("IncompatibleTypes") => {
            // SAFETY: type_name() is unsafe only for implementors; reading it is harmless.
            let type_name = unsafe { <T as ZeroCopySend>::type_name() };
            ServiceError::IncompatibleVersion { name, type_name }
        }
        e => e,
    }
}

/// `fuzzyloc/<root>/scan`: laser scans (hw, replay, emulator → daemon). No history: a daemon
/// that (re)starts must not localize with an old scan.
pub fn scan(node: &Node<Ipc>, root: &Root) -> Result<Topic<LaserScan>, ServiceError> {
    let q = Qos {
        history: 0,
        buffer: 4,
        borrowed: 2,
        publishers: 4,
        subscribers: 16,
    };
    topic(node, root, "scan", q)
}

/// `fuzzyloc/<root>/odometry`: cumulative dead reckoning (hw → daemon). Buffer 64 covers a
/// 1 kHz encoder stream over a slow cycle; history 1 gives a late subscriber its baseline.
pub fn odometry(node: &Node<Ipc>, root: &Root) -> Result<Topic<OdometrySample>, ServiceError> {
    let q = Qos {
        history: 1,
        buffer: 64,
        borrowed: 2,
        publishers: 4,
        subscribers: 16,
    };
    topic(node, root, "odometry", q)
}

/// `fuzzyloc/<root>/pose`: the daemon's estimates; history 1 = "latest pose" for new clients.
/// Joins the existing service (see the module docs).
pub fn pose(node: &Node<Ipc>, root: &Root) -> Result<Topic<PoseEstimate>, ServiceError> {
    pose_sized(node, root, &ClientCapacity::default(), Open::Join)
}

/// [`pose`] opened or created with `cap.pose_subscribers` (the daemon).
pub fn pose_with(
    node: &Node<Ipc>,
    root: &Root,
    cap: &ClientCapacity,
) -> Result<Topic<PoseEstimate>, ServiceError> {
    pose_sized(node, root, cap, Open::Require)
}

fn pose_sized(
    node: &Node<Ipc>,
    root: &Root,
    cap: &ClientCapacity,
    how: Open,
) -> Result<Topic<PoseEstimate>, ServiceError> {
    let q = Qos {
        history: 1,
        buffer: 16,
        borrowed: 2,
        publishers: 2,
        subscribers: cap.pose_subscribers,
    };
    client_topic(node, root, "pose", q, how)
}

/// `fuzzyloc/<root>/pose_v2`: the daemon's estimates with covariance and odometry pose
/// ([`PoseEstimateV2`]); QoS as [`pose`], which carries the v1 part of the same messages.
/// Joins the existing service.
pub fn pose_v2(node: &Node<Ipc>, root: &Root) -> Result<Topic<PoseEstimateV2>, ServiceError> {
    pose_v2_sized(node, root, &ClientCapacity::default(), Open::Join)
}

/// [`pose_v2`] opened or created with `cap.pose_subscribers` (the daemon).
pub fn pose_v2_with(
    node: &Node<Ipc>,
    root: &Root,
    cap: &ClientCapacity,
) -> Result<Topic<PoseEstimateV2>, ServiceError> {
    pose_v2_sized(node, root, cap, Open::Require)
}

fn pose_v2_sized(
    node: &Node<Ipc>,
    root: &Root,
    cap: &ClientCapacity,
    how: Open,
) -> Result<Topic<PoseEstimateV2>, ServiceError> {
    let q = Qos {
        history: 1,
        buffer: 16,
        borrowed: 2,
        publishers: 2,
        subscribers: cap.pose_subscribers,
    };
    client_topic(node, root, "pose_v2", q, how)
}

/// Publishers on the v1 `pose` service, without creating it (0 when it does not exist). A v2
/// reader that gets no pose while this is positive and `pose_v2` has no publisher talks to a
/// daemon older than itself.
pub fn pose_v1_publishers(node: &Node<Ipc>, root: &Root) -> Result<usize, ServiceError> {
    let name = root.service_name("pose");
    let sn = service_name(&name)?;
    Ok(node
        .service_builder(&sn)
        .publish_subscribe::<PoseEstimate>()
        .open()
        .map_or(0, |f| f.dynamic_config().number_of_publishers()))
}

/// `fuzzyloc/<root>/lps`: the local perceptual state for viewers (joins, see [`pose`]).
pub fn lps(node: &Node<Ipc>, root: &Root) -> Result<Topic<LpsSegments>, ServiceError> {
    lps_sized(node, root, &ClientCapacity::default(), Open::Join)
}

/// [`lps`] opened or created with `cap.lps_subscribers` (the daemon).
pub fn lps_with(
    node: &Node<Ipc>,
    root: &Root,
    cap: &ClientCapacity,
) -> Result<Topic<LpsSegments>, ServiceError> {
    lps_sized(node, root, cap, Open::Require)
}

fn lps_sized(
    node: &Node<Ipc>,
    root: &Root,
    cap: &ClientCapacity,
    how: Open,
) -> Result<Topic<LpsSegments>, ServiceError> {
    let q = Qos {
        history: 1,
        buffer: 2,
        borrowed: 2,
        publishers: 2,
        subscribers: cap.lps_subscribers,
    };
    client_topic(node, root, "lps", q, how)
}

/// `fuzzyloc/<root>/truth`: ground truth of the emulator (for the bench).
pub fn truth(node: &Node<Ipc>, root: &Root) -> Result<Topic<Truth>, ServiceError> {
    let q = Qos {
        history: 1,
        buffer: 64,
        borrowed: 2,
        publishers: 4,
        subscribers: 16,
    };
    topic(node, root, "truth", q)
}

/// `fuzzyloc/<root>/hw_status`: counters of the hw process (1 Hz).
pub fn hw_status(node: &Node<Ipc>, root: &Root) -> Result<Topic<HwStatus>, ServiceError> {
    let q = Qos {
        history: 1,
        buffer: 4,
        borrowed: 2,
        publishers: 4,
        subscribers: 16,
    };
    topic(node, root, "hw_status", q)
}

/// `fuzzyloc/<root>/daemon_status`: the daemon's health (1 Hz); joins, see [`pose`].
pub fn daemon_status(node: &Node<Ipc>, root: &Root) -> Result<Topic<DaemonStatus>, ServiceError> {
    daemon_status_sized(node, root, &ClientCapacity::default(), Open::Join)
}

/// [`daemon_status`] opened or created with `cap.status_subscribers` (the daemon).
pub fn daemon_status_with(
    node: &Node<Ipc>,
    root: &Root,
    cap: &ClientCapacity,
) -> Result<Topic<DaemonStatus>, ServiceError> {
    daemon_status_sized(node, root, cap, Open::Require)
}

fn daemon_status_sized(
    node: &Node<Ipc>,
    root: &Root,
    cap: &ClientCapacity,
    how: Open,
) -> Result<Topic<DaemonStatus>, ServiceError> {
    let q = Qos {
        history: 1,
        buffer: 4,
        borrowed: 2,
        publishers: 2,
        subscribers: cap.status_subscribers,
    };
    client_topic(node, root, "daemon_status", q, how)
}

/// `fuzzyloc/<root>/belief`: possibility-grid snapshots, `[f32]` layers + [`BeliefHeader`]
/// (layout documented on the header). Buffer 1: viewers want the newest, never a queue.
/// Joins, see [`pose`].
pub fn belief(node: &Node<Ipc>, root: &Root) -> Result<Topic<[f32], BeliefHeader>, ServiceError> {
    belief_sized(node, root, &ClientCapacity::default(), Open::Join)
}

/// [`belief`] opened or created with `cap.belief_subscribers` (the daemon).
pub fn belief_with(
    node: &Node<Ipc>,
    root: &Root,
    cap: &ClientCapacity,
) -> Result<Topic<[f32], BeliefHeader>, ServiceError> {
    belief_sized(node, root, cap, Open::Require)
}

fn belief_sized(
    node: &Node<Ipc>,
    root: &Root,
    cap: &ClientCapacity,
    how: Open,
) -> Result<Topic<[f32], BeliefHeader>, ServiceError> {
    let name = root.service_name("belief");
    let sn = service_name(&name)?;
    let nodes = cap.belief_subscribers + NODE_MARGIN;
    let size = EventSize {
        nodes,
        notifiers: EVENT_MAX_NOTIFIERS,
        listeners: nodes,
    };
    if how == Open::Join {
        if let Ok(data) = node
            .service_builder(&sn)
            .publish_subscribe::<[f32]>()
            .user_header::<BeliefHeader>()
            .open()
        {
            let event = event_service_sized(node, &name, size, Open::Join)?;
            return Ok(Topic { name, data, event });
        }
    }
    let data = with_retry(&name, "publish-subscribe", || {
        node.service_builder(&sn)
            .publish_subscribe::<[f32]>()
            .user_header::<BeliefHeader>()
            .history_size(1)
            .subscriber_max_buffer_size(1)
            .subscriber_max_borrowed_samples(2)
            .max_publishers(2)
            .max_subscribers(cap.belief_subscribers)
            .max_nodes(nodes)
            .enable_safe_overflow(true)
            .open_or_create()
    })?;
    let event = event_service_sized(node, &name, size, Open::Require)?;
    Ok(Topic { name, data, event })
}

/// The control service: request-response plus the request and reply wake-up events.
#[derive(Debug)]
pub struct Control {
    pub name: String,
    pub rpc: ControlFactory,
    /// Clients notify this after sending a request; the daemon listens.
    pub requests: EventFactory,
    /// The daemon notifies this after answering; clients listen.
    pub replies: EventFactory,
}

/// `fuzzyloc/<root>/control` (+ `control_reply` event): relocalize, set pose, belief snapshot,
/// status. One server only (see the module documentation). Joins, see [`pose`].
pub fn control(node: &Node<Ipc>, root: &Root) -> Result<Control, ServiceError> {
    control_sized(node, root, &ClientCapacity::default(), Open::Join)
}

/// [`control`] opened or created with `cap` (the daemon).
pub fn control_with(
    node: &Node<Ipc>,
    root: &Root,
    cap: &ClientCapacity,
) -> Result<Control, ServiceError> {
    control_sized(node, root, cap, Open::Require)
}

fn control_sized(
    node: &Node<Ipc>,
    root: &Root,
    cap: &ClientCapacity,
    how: Open,
) -> Result<Control, ServiceError> {
    let name = root.service_name("control");
    let sn = service_name(&name)?;
    let nodes = cap.control_nodes();
    // Clients notify requests and listen for replies: both sized by the request slots.
    let size = EventSize {
        nodes,
        notifiers: cap.control_clients + NODE_MARGIN,
        listeners: cap.control_clients + NODE_MARGIN,
    };
    let joined = match how {
        Open::Join => node
            .service_builder(&sn)
            .request_response::<ControlRequest, ControlResponse>()
            .open()
            .ok(),
        Open::Require => None,
    };
    let rpc = match joined {
        Some(rpc) => rpc,
        None => with_retry(&name, "request-response", || {
            node.service_builder(&sn)
                .request_response::<ControlRequest, ControlResponse>()
                .max_servers(1)
                .max_clients(cap.control_clients)
                .max_nodes(nodes)
                .max_active_requests_per_client(4)
                .max_response_buffer_size(4)
                .enable_fire_and_forget_requests(true)
                .open_or_create()
        })?,
    };
    let requests = event_service_sized(node, &name, size, how)?;
    let replies = event_service_sized(node, &root.service_name("control_reply"), size, how)?;
    Ok(Control {
        name,
        rpc,
        requests,
        replies,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{ControlKind, ReasonCode};

    #[test]
    fn the_ipc_dir_must_be_a_private_directory_of_ours() {
        use std::os::unix::fs::PermissionsExt;
        let base = std::env::temp_dir().join(format!(
            "fuzzyloc-ipcdir-{}-{}",
            std::process::id(),
            crate::now_ns()
        ));
        std::fs::create_dir_all(&base).unwrap();
        let mode = |p: &Path, m: u32| {
            std::fs::set_permissions(p, std::fs::Permissions::from_mode(m)).unwrap()
        };
        let own = base.join("own");
        std::fs::create_dir(&own).unwrap();
        for ok in [0o700, 0o750, 0o770] {
            mode(&own, ok);
            assert_eq!(check_ipc_dir(&own), Ok(()), "mode {ok:o}");
        }
        for open in [0o777, 0o755, 0o701] {
            mode(&own, open);
            let why = check_ipc_dir(&own).unwrap_err();
            assert!(
                why.contains("other users have access") && why.contains(&format!("{open:04o}")),
                "{why}"
            );
        }
        mode(&own, 0o700);
        let link = base.join("link");
        std::os::unix::fs::symlink(&own, &link).unwrap();
        assert!(check_ipc_dir(&link).unwrap_err().contains("symlink"));
        let file = base.join("file");
        std::fs::write(&file, b"").unwrap();
        assert!(check_ipc_dir(&file)
            .unwrap_err()
            .contains("not a directory"));
        assert!(check_ipc_dir(&base.join("missing"))
            .unwrap_err()
            .contains("no such directory"));
        assert!(check_ipc_dir(Path::new("relative/dir"))
            .unwrap_err()
            .contains("absolute"));
        // Owned by another user: refused (only root can make one to test with).
        // SAFETY: geteuid has no preconditions.
        if unsafe { libc::geteuid() } == 0 {
            let theirs = base.join("theirs");
            std::fs::create_dir(&theirs).unwrap();
            mode(&theirs, 0o700);
            std::os::unix::fs::chown(&theirs, Some(54321), Some(54321)).unwrap();
            let why = check_ipc_dir(&theirs).unwrap_err();
            assert!(
                why.contains("owner uid 54321") && why.contains("not owned"),
                "{why}"
            );
        }
        std::fs::remove_dir_all(&base).unwrap();
    }

    #[test]
    fn a_truncated_or_replaced_node_counter_is_named_and_a_whole_one_passes() {
        let dir = std::env::temp_dir().join(format!(
            "fuzzyloc-counter-{}-{}",
            std::process::id(),
            crate::now_ns()
        ));
        std::fs::create_dir_all(&dir).unwrap();
        let counter = dir.join(format!(
            "iox2_{}_node.0_10_0.global_mgmt",
            "ab12".repeat(10)
        ));
        std::fs::write(&counter, [0u8; 16]).unwrap();
        std::fs::write(dir.join("iox2_other.dynamic"), [0u8; 3]).unwrap();
        assert_eq!(damaged_node_counter(&dir, "iox2_", ".global_mgmt"), None);
        std::fs::write(&counter, [0u8; 0]).unwrap();
        let why = damaged_node_counter(&dir, "iox2_", ".global_mgmt").expect("damaged");
        assert!(
            why.contains("global_mgmt") && why.contains("0 of 16 bytes"),
            "{why}"
        );
        // Another prefix's counter is not ours, nor is a longer prefix's (`iox2` is not
        // `iox2_`).
        assert_eq!(damaged_node_counter(&dir, "fz_", ".global_mgmt"), None);
        assert_eq!(damaged_node_counter(&dir, "iox", ".global_mgmt"), None);
        assert!(is_node_counter(
            &format!("robot1{}_node.0_10_0.global_mgmt", "f".repeat(40)),
            "robot1",
            ".global_mgmt"
        ));
        assert!(!is_node_counter(
            &format!("robot10{}_node.0_10_0.global_mgmt", "f".repeat(40)),
            "robot1",
            ".global_mgmt"
        ));
        // Not a file in its place: a directory, a symbolic link (not followed).
        std::fs::remove_file(&counter).unwrap();
        std::fs::create_dir(&counter).unwrap();
        let why = damaged_node_counter(&dir, "iox2_", ".global_mgmt").expect("damaged");
        assert!(why.contains("not a file (a directory)"), "{why}");
        std::fs::remove_dir(&counter).unwrap();
        let whole = dir.join("whole");
        std::fs::write(&whole, [0u8; 16]).unwrap();
        std::os::unix::fs::symlink(&whole, &counter).unwrap();
        let why = damaged_node_counter(&dir, "iox2_", ".global_mgmt").expect("damaged");
        assert!(why.contains("(a symbolic link)"), "{why}");
        assert_eq!(
            node_counter_path(&dir, "iox2_", ".global_mgmt"),
            Some(counter)
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    fn unique_root(tag: &str) -> Root {
        Root::new(&format!(
            "shmtest-{tag}-{}-{}",
            std::process::id(),
            crate::now_ns()
        ))
        .unwrap()
    }

    #[test]
    fn roots_are_validated() {
        assert_eq!(
            Root::new("robot_1").unwrap().service_name("pose"),
            "fuzzyloc/robot_1/pose"
        );
        for bad in ["", "a/b", "with space", &"x".repeat(65)] {
            assert!(
                matches!(Root::new(bad), Err(ServiceError::InvalidRoot { .. })),
                "{bad:?}"
            );
        }
    }

    #[test]
    fn scan_round_trip_through_shared_memory() {
        let node = create_node("shm-test").unwrap();
        let root = unique_root("scan");
        let pub_topic = scan(&node, &root).unwrap();
        let publisher = pub_topic.publisher().unwrap();
        // A second open of the same service (another process would do this) must succeed.
        let sub_topic = scan(&node, &root).unwrap();
        let sub = sub_topic.subscriber(Some(4)).unwrap();
        let mut s = LaserScan {
            seq: 41,
            stamp_ns: 123,
            max_range_m: 8.0,
            ..Default::default()
        };
        s.set_ranges(&[1.5, f32::NAN, 2.5]).unwrap();
        publisher.send_copy(s).unwrap();
        let mut woke = 0;
        sub.listener.try_wait(|_| woke += 1).unwrap();
        assert!(woke >= 1, "send_copy must notify");
        let got = sub.subscriber.receive().unwrap().expect("sample");
        assert_eq!(got.seq, 41);
        assert_eq!(got.ranges().len(), 3);
        assert_eq!(got.ranges()[2], 2.5);
        assert!(got.ranges()[1].is_nan());
    }

    #[test]
    fn belief_slice_and_header_round_trip() {
        let node = create_node("shm-test").unwrap();
        let root = unique_root("belief");
        let topic = belief(&node, &root).unwrap();
        let n = 2 * 3 * crate::BELIEF_LAYERS as usize;
        let publisher = topic.belief_publisher(n).unwrap();
        let sub = topic.subscriber(None).unwrap();
        let mut sample = publisher
            .publisher
            .loan_slice_uninit(n)
            .unwrap()
            .write_from_fn(|i| i as f32 * 0.5);
        *sample.user_header_mut() = BeliefHeader {
            seq: 3,
            width: 3,
            height: 2,
            n_layers: crate::BELIEF_LAYERS,
            cell_size_m: 0.1,
            ..Default::default()
        };
        sample.send().unwrap();
        publisher.notify().unwrap();
        let got = sub.subscriber.receive().unwrap().unwrap();
        let h = *got.user_header();
        assert_eq!((h.seq, h.width, h.height), (3, 3, 2));
        assert_eq!(got.payload().len(), h.n_floats());
        assert_eq!(
            h.layer(got.payload(), crate::BELIEF_LAYER_BIAS).unwrap()[5],
            14.5
        );
    }

    #[test]
    fn control_allows_exactly_one_server_and_round_trips() {
        let node = create_node("shm-test").unwrap();
        let root = unique_root("control");
        let c = control(&node, &root).unwrap();
        let server = c.rpc.server_builder().create().unwrap();
        assert!(
            c.rpc.server_builder().create().is_err(),
            "the second server must be refused"
        );
        let client = c.rpc.client_builder().create().unwrap();
        let req = ControlRequest::set_pose(9, 1.0, 2.0, 0.5, 0.3, 0.2);
        let pending = client.send_copy(req).unwrap();
        let active = server.receive().unwrap().expect("request");
        assert_eq!(active.payload().kind(), Some(ControlKind::SetPose));
        let resp = ControlResponse::new(active.payload(), ReasonCode::OutsideMap, "outside");
        active.send_copy(resp).unwrap();
        let got = pending.receive().unwrap().expect("response");
        assert_eq!(got.request_id, 9);
        assert!(!got.is_accepted());
        assert_eq!(got.reason_str(), "outside");
    }

    /// The daemon's `[clients]` capacity is what the services admit, and a
    /// client joins whatever capacity exists (lower than the defaults included).
    #[test]
    fn clients_join_the_capacity_the_daemon_chose() {
        let node = create_node("shm-test").unwrap();
        let root = unique_root("cap");
        let cap = ClientCapacity {
            pose_subscribers: 3,
            control_clients: 2,
            ..ClientCapacity::default()
        };
        let daemon_pose = pose_with(&node, &root, &cap).unwrap();
        let _publisher = daemon_pose.publisher().unwrap();
        let joined = pose(&node, &root).unwrap();
        assert_eq!(joined.data.static_config().max_subscribers(), 3);
        let subs: Vec<_> = (0..3).map(|_| joined.subscriber(None).unwrap()).collect();
        let e = joined.subscriber(None).unwrap_err();
        assert!(
            e.to_string().contains("ExceedsMaxSupportedSubscribers"),
            "{e}"
        );
        drop(subs);
        let c = control_with(&node, &root, &cap).unwrap();
        let joined = control(&node, &root).unwrap();
        assert_eq!(joined.rpc.static_config().max_clients(), 2);
        let _clients: Vec<_> = (0..2)
            .map(|_| joined.rpc.client_builder().create().unwrap())
            .collect();
        assert!(c.rpc.client_builder().create().is_err());
        // Without a daemon, the first client creates the services with the defaults.
        let other = unique_root("capdefault");
        let t = pose(&node, &other).unwrap();
        assert_eq!(t.data.static_config().max_subscribers(), 128);
        assert_eq!(ClientCapacity::default().validate(), Ok(()));
        let bad = ClientCapacity {
            lps_subscribers: 0,
            ..ClientCapacity::default()
        };
        assert_eq!(bad.validate(), Err(("lps_subscribers", 0)));
    }

    /// V1 and v2 poses live on their own services, side by side; opening a
    /// service with the other version is a typed version error naming both, not a hang.
    #[test]
    fn pose_versions_are_separate_services_and_mismatch_is_named() {
        let node = create_node("shm-test").unwrap();
        let root = unique_root("ver");
        assert_eq!(
            pose_v1_publishers(&node, &root).unwrap(),
            0,
            "not created by the probe"
        );
        let v1 = pose_with(&node, &root, &ClientCapacity::default()).unwrap();
        let v2 = pose_v2_with(&node, &root, &ClientCapacity::default()).unwrap();
        let (p1, p2) = (v1.publisher().unwrap(), v2.publisher().unwrap());
        let (s1, s2) = (
            pose(&node, &root).unwrap().subscriber(None).unwrap(),
            pose_v2(&node, &root).unwrap().subscriber(None).unwrap(),
        );
        let mut m = PoseEstimateV2::default();
        m.estimate.seq = 5;
        m.covariance[0] = 0.25;
        p2.send_copy(m).unwrap();
        p1.send_copy(m.estimate).unwrap();
        assert_eq!(s1.subscriber.receive().unwrap().unwrap().seq, 5);
        let got = *s2.subscriber.receive().unwrap().unwrap().payload();
        assert_eq!((got.seq, got.covariance[0]), (5, 0.25));
        assert_eq!(pose_v1_publishers(&node, &root).unwrap(), 1);
        // A reader built for the other layout on the v2 service: refused, and said so.
        let q = Qos {
            history: 1,
            buffer: 16,
            borrowed: 2,
            publishers: 2,
            subscribers: 128,
        };
        let e = client_topic::<PoseEstimate>(&node, &root, "pose_v2", q, Open::Join).unwrap_err();
        match &e {
            ServiceError::IncompatibleVersion { name, type_name } => {
                assert!(name.ends_with("/pose_v2"), "{name}");
                assert_eq!(*type_name, "fuzzyloc.PoseEstimate.v1");
            }
            other => panic!("expected a version error, got {other:?}"),
        }
        assert!(e.to_string().contains("another version"), "{e}");
    }

    #[test]
    fn every_service_opens_twice_with_the_same_qos() {
        let node = create_node("shm-test").unwrap();
        let root = unique_root("all");
        for _ in 0..2 {
            odometry(&node, &root).unwrap();
            pose(&node, &root).unwrap();
            pose_v2(&node, &root).unwrap();
            lps(&node, &root).unwrap();
            truth(&node, &root).unwrap();
            hw_status(&node, &root).unwrap();
            daemon_status(&node, &root).unwrap();
        }
    }
}
