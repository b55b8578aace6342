//! The IPC side of the daemon: services, the WaitSet loop, publishing, control requests.

use std::time::Duration;

use fuzzyloc_shm::iceoryx2;
use fuzzyloc_shm::services::{self, Control};
use fuzzyloc_shm::{
    now_ns, BeliefHeader, ControlRequest, ControlResponse, DaemonStatus, Ipc, LaserScan,
    LpsSegments, OdometrySample, PoseEstimate, PoseEstimateV2, Root, ServiceError, TopicPublisher,
    TopicSubscriber,
};
use iceoryx2::node::NodeView;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::server::Server;
use iceoryx2::prelude::*;
use iceoryx2::waitset::{WaitSetAttachmentError, WaitSetRunResult};
use tracing::{debug, error, info, warn};

use std::sync::Arc;

use fuzzyloc_core::grid::BuildProgress;
use fuzzyloc_core::localizer::LocalizerBuildError;
use fuzzyloc_core::Localizer;

use crate::belief::{self, GridShape};
use crate::cache::{self, GridCache};
use crate::config::DaemonConfig;
use crate::engine::{Building, Engine};
use crate::state::SavedPose;

/// Why the daemon stopped with an error (exit code 1).
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(
        "another fuzzylocd{} already serves root {root:?}: stop it first, or use another root",
        pid.map(|p| format!(" (pid {p})")).unwrap_or_default()
    )]
    AlreadyRunning { root: String, pid: Option<i64> },
    #[error(transparent)]
    Service(#[from] ServiceError),
    #[error("waitset: {0}")]
    WaitSet(String),
    /// The localizer cannot be built for this configuration (exit code 2).
    #[error("cannot build the localizer: {0}")]
    Build(#[from] LocalizerBuildError),
    #[error("the grid build failed: {0}")]
    BuildThread(String),
}

impl RunError {
    /// The exit code: 2 for a configuration the localizer cannot be built for, else 1.
    pub fn exit_code(&self) -> u8 {
        match self {
            RunError::Build(_) => 2,
            _ => 1,
        }
    }
}

/// The ports that exist from the start, while the grid is still being built: the control
/// server (the single-daemon lock) and the status.
struct EarlyPorts {
    server: Server<Ipc, ControlRequest, (), ControlResponse, ()>,
    control_listener: Listener<Ipc>,
    reply_notifier: Notifier<Ipc>,
    status: TopicPublisher<DaemonStatus>,
    control: Control,
}

/// All ports, made once at start; the WaitSet and its guards borrow them inside [`run`].
struct Ports {
    scans: TopicSubscriber<LaserScan>,
    odometry: TopicSubscriber<OdometrySample>,
    /// v1 (`pose`) for readers built before v2, and v2 (`pose_v2`): the same estimates.
    pose: TopicPublisher<PoseEstimate>,
    pose_v2: TopicPublisher<PoseEstimateV2>,
    lps: TopicPublisher<LpsSegments>,
    status: TopicPublisher<DaemonStatus>,
    belief: Option<(TopicPublisher<[f32], BeliefHeader>, GridShape)>,
    server: Server<Ipc, ControlRequest, (), ControlResponse, ()>,
    control_listener: Listener<Ipc>,
    reply_notifier: Notifier<Ipc>,
    _control: Control,
}

/// The iceoryx2 node name of the daemon serving `root` (seen in `iox2 node list`).
pub fn node_name(root: &Root) -> String {
    format!("fuzzylocd/{root}")
}

/// The pid of another live node named `name`, if there is one.
fn find_live_daemon(node: &Node<Ipc>, name: &str) -> Option<i64> {
    let mut found = None;
    let own = *node.id();
    let _ = Node::<Ipc>::list(node.config(), |state| {
        if let NodeState::Alive(view) = &state {
            if *view.id() != own {
                if let Some(d) = view.details() {
                    if d.name().as_str() == name {
                        found = Some(d.process_id().value() as i64);
                        return CallbackProgression::Stop;
                    }
                }
            }
        }
        CallbackProgression::Continue
    });
    found
}

/// Removes the daemon's own services of `root` by force (iceoryx2 #1584: a crash *during*
/// service creation can leave a service that later opens refuse with `HangsInCreation` or
/// `IncompatibleTypes`). Refuses while a daemon serves the root. The hw services (`scan`,
/// `odometry`) are never touched. Clients of the removed services must reconnect.
pub fn force_clean(root: &Root) -> Result<Vec<String>, RunError> {
    let name = node_name(root);
    let node = services::create_node(&name)?;
    if let Some(pid) = find_live_daemon(&node, &name) {
        return Err(RunError::AlreadyRunning {
            root: root.to_string(),
            pid: Some(pid),
        });
    }
    use MessagingPattern::{Event, PublishSubscribe, RequestResponse};
    let own: [(&str, &[MessagingPattern]); 7] = [
        ("pose", &[PublishSubscribe, Event]),
        ("pose_v2", &[PublishSubscribe, Event]),
        ("lps", &[PublishSubscribe, Event]),
        ("belief", &[PublishSubscribe, Event]),
        ("daemon_status", &[PublishSubscribe, Event]),
        ("control", &[RequestResponse, Event]),
        ("control_reply", &[Event]),
    ];
    let mut removed = Vec::new();
    for (service, patterns) in own {
        let full = root.service_name(service);
        let sn = ServiceName::new(&full).map_err(|e| ServiceError::InvalidName {
            name: full.clone(),
            detail: format!("{e:?}"),
        })?;
        for &p in patterns {
            // SAFETY: iceoryx2 requires that no other process uses the service. No daemon
            // serves this root (checked above) and the operator asked for it (--force-clean).
            match unsafe { node.force_remove_service(&sn, p) } {
                Ok(true) => removed.push(format!("{full} ({p:?})")),
                Ok(false) => {}
                Err(e) => {
                    return Err(RunError::Service(ServiceError::OpenOrCreate {
                        name: full.clone(),
                        pattern: "force-remove",
                        detail: format!("{e:?}"),
                    }))
                }
            }
        }
    }
    Ok(removed)
}

fn open_early_ports(
    node: &Node<Ipc>,
    root: &Root,
    config: &DaemonConfig,
) -> Result<EarlyPorts, RunError> {
    // The control server first: it is the single-daemon lock (max one server per root).
    let cap = &config.clients;
    let control = services::control_with(node, root, cap)?;
    let server = control.rpc.server_builder().create().map_err(|e| {
        let detail = format!("{e:?}");
        if detail.contains("ExceedsMaxSupportedServers") {
            RunError::AlreadyRunning {
                root: root.to_string(),
                pid: None,
            }
        } else {
            RunError::Service(ServiceError::Port {
                name: control.name.clone(),
                port: "server",
                detail,
            })
        }
    })?;
    let port_err = |name: &str, port: &'static str, e: String| ServiceError::Port {
        name: name.to_string(),
        port,
        detail: e,
    };
    let control_listener = control
        .requests
        .listener_builder()
        .create()
        .map_err(|e| port_err(&control.name, "listener", format!("{e:?}")))?;
    let reply_notifier = control
        .replies
        .notifier_builder()
        .create()
        .map_err(|e| port_err(&control.name, "notifier", format!("{e:?}")))?;
    let status = services::daemon_status_with(node, root, cap)?.publisher()?;
    Ok(EarlyPorts {
        server,
        control_listener,
        reply_notifier,
        status,
        control,
    })
}

/// The data ports, which need no localizer: opened while the grid is built (iceoryx2 takes
/// tens of milliseconds per service).
struct DataPorts {
    scans: TopicSubscriber<LaserScan>,
    odometry: TopicSubscriber<OdometrySample>,
    pose: TopicPublisher<PoseEstimate>,
    pose_v2: TopicPublisher<PoseEstimateV2>,
    lps: TopicPublisher<LpsSegments>,
}

fn open_data_ports(
    node: &Node<Ipc>,
    root: &Root,
    config: &DaemonConfig,
) -> Result<DataPorts, RunError> {
    let cap = &config.clients;
    Ok(DataPorts {
        scans: services::scan(node, root)?.subscriber(Some(4))?,
        odometry: services::odometry(node, root)?.subscriber(Some(64))?,
        pose: services::pose_with(node, root, cap)?.publisher()?,
        pose_v2: services::pose_v2_with(node, root, cap)?.publisher()?,
        lps: services::lps_with(node, root, cap)?.publisher()?,
    })
}

/// Every port, once the localizer is built (the belief's size is its grid's).
fn open_ports(
    node: &Node<Ipc>,
    root: &Root,
    engine: &Engine,
    early: EarlyPorts,
    data: DataPorts,
) -> Result<Ports, RunError> {
    let cap = &engine.config.clients;
    let belief = match belief::grid_shape(&engine.localizer) {
        Some(shape) => {
            let p = services::belief_with(node, root, cap)?.belief_publisher(shape.n_floats())?;
            Some((p, shape))
        }
        None => {
            info!("the localizer exposes no grid: belief snapshots are disabled");
            None
        }
    };
    Ok(Ports {
        scans: data.scans,
        odometry: data.odometry,
        pose: data.pose,
        pose_v2: data.pose_v2,
        lps: data.lps,
        status: early.status,
        belief,
        server: early.server,
        control_listener: early.control_listener,
        reply_notifier: early.reply_notifier,
        _control: early.control,
    })
}

/// Builds the localizer (from `cache` when it holds valid parts) on a thread of its own while
/// this one answers status requests and publishes the status, "building" with the progress.
/// The data ports are opened meanwhile. `None` when SIGINT/SIGTERM came first (the build is
/// abandoned with the process; a cache being written is only ever a temporary file until its
/// rename).
fn build_while_serving(
    node: &Node<Ipc>,
    root: &Root,
    early: &EarlyPorts,
    config: &DaemonConfig,
    cache: Option<GridCache>,
    started_ns: u64,
) -> Result<Option<(Localizer, Building, DataPorts)>, RunError> {
    let progress = Arc::new(BuildProgress::new());
    let build = {
        let (config, progress) = (config.clone(), Arc::clone(&progress));
        std::thread::Builder::new()
            .name("grid-build".into())
            .spawn(move || cache::localizer(&config, cache.as_ref(), &progress, true))
            .map_err(|e| RunError::BuildThread(format!("cannot start its thread: {e}")))?
    };
    let mut building = Building::new(config, started_ns);
    let waitset = WaitSetBuilder::new()
        .create::<Ipc>()
        .map_err(|e| RunError::WaitSet(format!("{e:?}")))?;
    let ws_err = |e: WaitSetAttachmentError| RunError::WaitSet(format!("{e:?}"));
    let control_guard = waitset
        .attach_notification(&early.control_listener)
        .map_err(ws_err)?;
    // The build's end is seen on this tick (a thread cannot wake a WaitSet): at most 20 ms late.
    let poll = waitset
        .attach_interval(Duration::from_millis(20))
        .map_err(ws_err)?;
    let tick = waitset
        .attach_interval(Duration::from_secs(1))
        .map_err(ws_err)?;
    let publish = |building: &mut Building| {
        let st = building.status(now_ns(), progress.fraction());
        if let Err(e) = early.status.send_copy(st) {
            warn!("status while building: {e}");
        }
    };
    publish(&mut building);
    let data = open_data_ports(node, root, config)?;
    let result = waitset.wait_and_process(|id| {
        if id.has_event_from(&control_guard) {
            let _ = early.control_listener.try_wait(|_| {});
            answer_while_building(early, &mut building, &progress);
        }
        if id.has_event_from(&tick) {
            publish(&mut building);
        }
        let _ = id.has_event_from(&poll);
        if build.is_finished() {
            CallbackProgression::Stop
        } else {
            CallbackProgression::Continue
        }
    });
    let stopped = match result {
        Ok(r) => matches!(
            r,
            WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt
        ),
        Err(e) => return Err(RunError::WaitSet(format!("{e:?}"))),
    };
    // A signal in the same wake-up as the build's end still stops: iceoryx2 reports it once.
    if stopped || !build.is_finished() {
        info!("stopped while building the grid");
        return Ok(None);
    }
    match build.join() {
        // A cache writer still running goes on beside the serving daemon.
        Ok(Ok(loaded)) => Ok(Some((loaded.localizer, building, data))),
        Ok(Err(e)) => Err(RunError::Build(e)),
        Err(_) => Err(RunError::BuildThread("it panicked".to_string())),
    }
}

/// Answers every pending request while the grid is being built ([`Building::handle_request`]).
fn answer_while_building(early: &EarlyPorts, building: &mut Building, progress: &BuildProgress) {
    serve_pending(&early.server, &early.reply_notifier, |req| {
        let resp = building.handle_request(req, now_ns(), progress.fraction());
        debug!(
            "request {:?} (id {}) while building: {}",
            req.kind(),
            req.request_id,
            resp.reason_str()
        );
        resp
    });
}

/// Answers every pending control request with `answer`, and wakes the clients once per reply.
fn serve_pending(
    server: &Server<Ipc, ControlRequest, (), ControlResponse, ()>,
    reply_notifier: &Notifier<Ipc>,
    mut answer: impl FnMut(&ControlRequest) -> ControlResponse,
) {
    loop {
        let active = match server.receive() {
            Ok(Some(a)) => a,
            Ok(None) => break,
            Err(e) => {
                warn!("control receive: {e:?}");
                break;
            }
        };
        let resp = answer(active.payload());
        if let Err(e) = active.send_copy(resp) {
            warn!("control reply: {e:?}");
        }
        if let Err(e) = reply_notifier.notify() {
            warn!("control reply notify: {e:?}");
        }
    }
}

/// The daemon's node for `root`, after the dead nodes' cleanup; refused while another daemon
/// serves the root. `None` when a stop was requested already.
fn daemon_node(root: &Root) -> Result<Option<Node<Ipc>>, RunError> {
    let name = node_name(root);
    let node = services::create_node(&name)?;
    // iceoryx2 installs its SIGINT/SIGTERM handler on first use: now, so that a stop during the
    // grid build is a clean one (otherwise it would kill the process until the first wait).
    if node.wait(Duration::ZERO).is_err() {
        return Ok(None);
    }
    let cleaned = node.try_cleanup_dead_nodes();
    if cleaned.cleanups > 0 || cleaned.failed_cleanups > 0 {
        info!(
            "cleaned the resources of {} dead node(s) ({} failed)",
            cleaned.cleanups, cleaned.failed_cleanups
        );
    }
    if let Some(pid) = find_live_daemon(&node, &name) {
        return Err(RunError::AlreadyRunning {
            root: root.to_string(),
            pid: Some(pid),
        });
    }
    Ok(Some(node))
}

/// Runs the daemon until SIGINT/SIGTERM (Ok) or a fatal error: takes the root, builds the
/// localizer (answering `status` meanwhile; from `cache` when it can), then serves.
pub fn run(config: DaemonConfig, cache: Option<GridCache>) -> Result<(), RunError> {
    let started_ns = now_ns();
    let root = Root::new(&config.root)?;
    let Some(node) = daemon_node(&root)? else {
        return Ok(());
    };
    let early = open_early_ports(&node, &root, &config)?;
    info!(
        "fuzzylocd on root \"{root}\": building the grid for map {:?} ({} walls)",
        config.map_source,
        config.map.walls.len()
    );
    let Some((localizer, building, data)) =
        build_while_serving(&node, &root, &early, &config, cache, started_ns)?
    else {
        return Ok(());
    };
    let mut engine = Engine::with_localizer(config, localizer, started_ns);
    engine.continue_from(&building);
    let ports = open_ports(&node, &root, &engine, early, data)?;

    start_from_saved(&mut engine);

    info!(
        "fuzzylocd serving root \"{root}\" with map {:?} ({} walls), budget {:.1} ms",
        engine.config.map_source,
        engine.localizer.map().walls.len(),
        engine.config.budget_ns as f64 / 1e6
    );

    let waitset = WaitSetBuilder::new()
        .create::<Ipc>()
        .map_err(|e| RunError::WaitSet(format!("{e:?}")))?;
    let ws_err = |e: WaitSetAttachmentError| RunError::WaitSet(format!("{e:?}"));
    let scan_timeout = Duration::from_millis(engine.config.scan_timeout_ms);
    // Woken at least every 200 ms without scans, so that a stale pose decays in time
    // whatever `scan_timeout_ms` is; the warning still waits for the timeout.
    let scan_guard = waitset
        .attach_deadline(
            &ports.scans.listener,
            scan_timeout.min(Duration::from_millis(200)),
        )
        .map_err(ws_err)?;
    let odom_guard = waitset
        .attach_notification(&ports.odometry.listener)
        .map_err(ws_err)?;
    let control_guard = waitset
        .attach_notification(&ports.control_listener)
        .map_err(ws_err)?;
    let tick = waitset
        .attach_interval(Duration::from_secs(1))
        .map_err(ws_err)?;
    let belief_tick = if engine.config.belief_rate_hz > 0.0 && ports.belief.is_some() {
        let period = Duration::from_secs_f64(1.0 / engine.config.belief_rate_hz);
        Some(waitset.attach_interval(period).map_err(ws_err)?)
    } else {
        None
    };

    let mut fatal: Option<RunError> = None;
    let mut input_silent = false;
    let mut last_belief_pose_seq = 0;
    let mut last_save_ns = now_ns();
    let mut saved_pose: Option<SavedPose> = None;
    let save_period_ns = (engine.config.save_pose_period_s * 1e9) as u64;

    let result = waitset.wait_and_process(|id| {
        let step = (|| -> Result<(), RunError> {
            if id.has_event_from(&odom_guard) {
                if ports.odometry.drain_events() {
                    warn!("an odometry publisher died");
                }
                drain_odometry(&ports, &mut engine);
            }
            if id.has_event_from(&scan_guard) {
                if ports.scans.drain_events() {
                    warn!("a scan publisher died");
                }
                drain_odometry(&ports, &mut engine);
                if on_scans(&ports, &mut engine)? && input_silent {
                    info!("scans are arriving again");
                    input_silent = false;
                }
            } else if id.has_missed_deadline(&scan_guard) {
                let since_ns = engine.last_scan_ns.unwrap_or(engine.started_ns);
                let silent_for = Duration::from_nanos(now_ns().saturating_sub(since_ns));
                if !input_silent && silent_for >= scan_timeout {
                    warn!(
                        "no scan for {} ms: is the hw process running?",
                        scan_timeout.as_millis()
                    );
                    input_silent = true;
                }
                publish_stale_pose(&ports, &mut engine);
            }
            if id.has_event_from(&control_guard) {
                let _ = ports.control_listener.try_wait(|_| {});
                on_requests(&ports, &mut engine)?;
            }
            if let Some(bt) = &belief_tick {
                if id.has_event_from(bt) && engine.last_pose().seq != last_belief_pose_seq {
                    last_belief_pose_seq = engine.last_pose().seq;
                    if let Err(e) = publish_belief(&ports, &mut engine) {
                        warn!("belief snapshot: {e}");
                    }
                }
            }
            if id.has_event_from(&tick) {
                publish_stale_pose(&ports, &mut engine);
                let now = now_ns();
                let st = engine.status(now);
                publish_result(&mut engine, ports.status.send_copy(st));
                let c = node.try_cleanup_dead_nodes();
                if c.cleanups > 0 {
                    info!("cleaned the resources of {} dead node(s)", c.cleanups);
                }
                if now.saturating_sub(last_save_ns) >= save_period_ns {
                    last_save_ns = now;
                    save_state(&engine, &mut saved_pose);
                }
            }
            Ok(())
        })();
        match step {
            Ok(()) => CallbackProgression::Continue,
            Err(e) => {
                fatal = Some(e);
                CallbackProgression::Stop
            }
        }
    });
    save_state(&engine, &mut saved_pose);
    log_stop(&mut engine);
    if let Some(e) = fatal {
        return Err(e);
    }
    match result {
        Ok(r) => {
            debug!("waitset ended: {r:?}");
            Ok(())
        }
        Err(e) => Err(RunError::WaitSet(format!("{e:?}"))),
    }
}

/// With `start_from_state`, starts from the saved pose when it is usable (logged either way).
fn start_from_saved(engine: &mut Engine) {
    if engine.config.start_from_state {
        if let Some(path) = engine.config.state_file.clone() {
            match SavedPose::load(&path) {
                Ok(saved) => match engine.start_from(&saved, crate::state::unix_now_s()) {
                    Ok(()) => info!(
                        "starting from the saved pose ({:.2}, {:.2}, {:.1}°) of {}",
                        saved.x_m,
                        saved.y_m,
                        saved.heading_rad.to_degrees(),
                        path.display()
                    ),
                    Err(e) => warn!("not using the saved pose: {e}; starting from ignorance"),
                },
                Err(e) => warn!("no usable saved pose ({e}); starting from ignorance"),
            }
        }
    }
}

/// The run's summary in the log.
fn log_stop(engine: &mut Engine) {
    let st = engine.status(now_ns());
    info!(
        "stopping: {} scans processed, {} skipped, cycle p50 {:.2} ms p99 {:.2} ms, overhead p99 {:.1} µs, {} overruns",
        st.scans_processed,
        st.scans_skipped,
        st.cycle_p50_ns as f64 / 1e6,
        st.cycle_p99_ns as f64 / 1e6,
        st.overhead_p99_ns as f64 / 1e3,
        st.overruns
    );
}

fn drain_odometry(ports: &Ports, engine: &mut Engine) {
    loop {
        match ports.odometry.subscriber.receive() {
            Ok(Some(s)) => engine.push_odometry(&s),
            Ok(None) => break,
            Err(e) => {
                warn!("odometry receive: {e:?}");
                break;
            }
        }
    }
}

/// Takes every pending scan out, processes the newest. Returns whether a scan was processed.
fn on_scans(ports: &Ports, engine: &mut Engine) -> Result<bool, RunError> {
    let mut newest = None;
    let mut n = 0;
    loop {
        match ports.scans.subscriber.receive() {
            Ok(Some(s)) => {
                n += 1;
                newest = Some(s); // the older sample is released here
            }
            Ok(None) => break,
            Err(e) => {
                warn!("scan receive: {e:?}");
                break;
            }
        }
    }
    let Some(sample) = newest else {
        return Ok(false);
    };
    let received_ns = now_ns();
    engine.note_scans(n, sample.seq);
    let out = engine.process_scan(&sample, received_ns, now_ns);
    drop(sample);
    match out {
        Ok((pose, lps)) => {
            // Stamped at the last moment so clients can split latency into daemon and transport.
            let mut pose = *pose;
            pose.publish_stamp_ns = now_ns();
            let lps = *lps;
            publish_pose(ports, engine, &pose);
            let lps_sent = ports.lps.send_copy(lps);
            publish_result(engine, lps_sent);
        }
        Err(e) => {
            warn!("{e}");
            return Ok(false);
        }
    }
    engine.finish_cycle(received_ns, now_ns());
    Ok(true)
}

/// While no scan arrives, publishes the last pose with its reliability decayed (see
/// [`Engine::stale_pose`]), so that followers do not keep a confident pose.
fn publish_stale_pose(ports: &Ports, engine: &mut Engine) {
    if let Some(mut pose) = engine.stale_pose(now_ns()) {
        pose.publish_stamp_ns = now_ns();
        publish_pose(ports, engine, &pose);
    }
}

/// One estimate on both pose services: v2 first (what current readers wait on), then its v1
/// part, so that v1 readers keep working.
fn publish_pose(ports: &Ports, engine: &mut Engine, pose: &PoseEstimateV2) {
    let v2_sent = ports.pose_v2.send_copy(*pose);
    publish_result(engine, v2_sent);
    let v1_sent = ports.pose.send_copy(pose.estimate);
    publish_result(engine, v1_sent);
}

/// A failed publish (e.g. a subscriber process died mid-connection) is logged and counted, never
/// fatal: the next cycle publishes again and iceoryx2 reconnects. Logged at the 1st, 2nd, 4th,
/// 8th, ... failure so a persistent problem cannot flood the log.
fn publish_result(engine: &mut Engine, r: Result<(), fuzzyloc_shm::services::SendError>) {
    if let Err(e) = r {
        engine.stats.publish_failures += 1;
        let n = engine.stats.publish_failures;
        if n.is_power_of_two() {
            warn!("{e} ({n} publish failures so far)");
        }
    }
}

fn on_requests(ports: &Ports, engine: &mut Engine) -> Result<(), RunError> {
    serve_pending(&ports.server, &ports.reply_notifier, |req| {
        let (mut resp, snapshot) = engine.handle_request(req, now_ns());
        if snapshot {
            match publish_belief(ports, engine) {
                Ok(seq) => resp.belief_seq = seq,
                Err(e) => {
                    resp = ControlResponse::new(req, fuzzyloc_shm::ReasonCode::Internal, &e);
                    resp.status = engine.status(now_ns());
                }
            }
        }
        info!(
            "request {:?} (id {}): {} — {}",
            req.kind(),
            req.request_id,
            if resp.is_accepted() {
                "accepted"
            } else {
                "refused"
            },
            resp.reason_str()
        );
        resp
    });
    Ok(())
}

/// Publishes one belief snapshot; returns its sequence number.
fn publish_belief(ports: &Ports, engine: &mut Engine) -> Result<u64, String> {
    let Some((publisher, shape)) = &ports.belief else {
        return Err("belief snapshots are not available from this localizer".to_string());
    };
    let n = shape.n_floats();
    let mut sample = publisher
        .publisher
        .loan_slice_uninit(n)
        .map_err(|e| format!("{e:?}"))?;
    let pose = *engine.last_pose();
    engine.stats.beliefs_published += 1;
    let seq = engine.stats.beliefs_published;
    let mut header = shape.header();
    header.stamp_ns = pose.scan_stamp_ns;
    header.seq = seq;
    header.pose_seq = pose.seq;
    header.scan_seq = pose.scan_seq;
    *sample.user_header_mut() = header;
    // Zero first (initialises the shm floats without a temporary buffer), then copy the layers.
    let mut sample = sample.write_from_fn(|_| 0.0);
    belief::fill(&engine.localizer, shape, sample.payload_mut());
    sample.send().map_err(|e| format!("{e:?}"))?;
    publisher.notify().map_err(|e| e.to_string())?;
    Ok(seq)
}

fn save_state(engine: &Engine, saved: &mut Option<SavedPose>) {
    let (Some(path), Some(p)) = (&engine.config.state_file, &engine.last_reliable) else {
        return;
    };
    // The time of the pose (its scan), so that a pose no longer confirmed ages in the file.
    let age_s = now_ns().saturating_sub(engine.last_reliable_ns) as f64 * 1e-9;
    let stamped = SavedPose {
        saved_unix_s: crate::state::unix_now_s() - age_s,
        ..p.clone()
    };
    let same = |s: &SavedPose| {
        SavedPose {
            saved_unix_s: 0.0,
            ..s.clone()
        } == *p
            && (s.saved_unix_s - stamped.saved_unix_s).abs() < 0.5
    };
    if saved.as_ref().is_some_and(same) {
        return;
    }
    match stamped.save(path) {
        Ok(()) => *saved = Some(stamped),
        Err(e) => error!("cannot save the pose: {e}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn node_names_carry_the_root() {
        assert_eq!(node_name(&Root::new("r2").unwrap()), "fuzzylocd/r2");
    }

    #[test]
    fn already_running_message_is_clear() {
        let e = RunError::AlreadyRunning {
            root: "r".into(),
            pid: Some(42),
        };
        assert_eq!(
            e.to_string(),
            "another fuzzylocd (pid 42) already serves root \"r\": stop it first, or use another root"
        );
    }
}
