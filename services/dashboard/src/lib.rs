//! The dashboard: the operator's live page of the material map.
//!
//! It follows the robot over Zenoh (the material map, the occupancy grid, the pose, the
//! mission's progress and tour, the services' liveliness) and serves a page (`dashboards/`,
//! embedded in the binary) that shows them live: a page that connects gets everything once,
//! then only what changed, as server-sent events. When the link to the robot drops, the page
//! keeps what it has; when the link returns, the dashboard fetches the whole map again (on the
//! map source's liveliness token, and every few seconds) and the page catches up.
//!
//! At a base station, `--replica-site` makes it follow the site's replica of the map (which
//! outlives the link, and a restart of the dashboard) instead of the robot's mapper.

mod http;
pub mod state;

use std::{
    net::SocketAddr,
    sync::{Arc, Mutex, MutexGuard},
    time::{Duration, Instant},
};

use tapmap_mapper_client::{MapChange, MapFollower};
use tapmap_runtime::{
    typed::{self, TypedSubscriber},
    CancellationToken, RuntimeError, Session, StatusReporter,
};
use tapmap_schemas::{Keys, MaterialMap, MissionProgress, OccupancyGrid, RobotPose, ServiceState};
use tokio::sync::broadcast;
use zenoh::sample::SampleKind;

use crate::state::{DashboardState, PageEvent, Snapshot, TapDetail};

/// The service's name: its liveliness token is `alive/dashboard`.
pub const SERVICE: &str = tapmap_schemas::services::DASHBOARD;

#[derive(Debug, thiserror::Error)]
pub enum DashboardError {
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    #[error("cannot serve the page on {addr}: {source}")]
    Bind {
        addr: SocketAddr,
        source: std::io::Error,
    },
    #[error("the page server failed: {0}")]
    Serve(std::io::Error),
}

/// The dashboard's command-line options (beside the shared `CommonArgs`).
#[derive(Debug, Clone, clap::Args)]
pub struct DashboardArgs {
    /// Where the page is served (loopback by default; use 0.0.0.0:PORT to serve a LAN).
    #[arg(long, default_value = "127.0.0.1:8090")]
    pub http_listen: SocketAddr,
    /// Follow this site's replica of the material map (`mapper --replica-site`) instead of the
    /// robot's mapper.
    #[arg(long, value_name = "SITE")]
    pub replica_site: Option<String>,
    /// The grid picture is sent to pages at most this often (ms): a 4000 × 4000 map is 16 MB.
    #[arg(long, default_value_t = 1000)]
    pub grid_every_ms: u64,
    /// Poses are sent to pages at most this often (ms).
    #[arg(long, default_value_t = 100)]
    pub pose_every_ms: u64,
    /// The whole map is fetched again this often (ms), to catch up after a link loss.
    #[arg(long, default_value_t = 5000)]
    pub resync_ms: u64,
}

/// The state shared by the Zenoh side and every page: changes are made and broadcast under one
/// lock, so a page that subscribes gets a snapshot and exactly the changes after it.
pub(crate) struct Hub {
    state: Mutex<DashboardState>,
    grid: Mutex<Option<(Arc<OccupancyGrid>, Option<axum::body::Bytes>)>>,
    events: broadcast::Sender<PageEvent>,
}

impl Hub {
    fn new(state: DashboardState) -> Self {
        let (events, _) = broadcast::channel(256);
        Self {
            state: Mutex::new(state),
            grid: Mutex::new(None),
            events,
        }
    }

    fn lock(&self) -> MutexGuard<'_, DashboardState> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn change(&self, change: impl FnOnce(&mut DashboardState) -> Option<PageEvent>) {
        let mut state = self.lock();
        if let Some(event) = change(&mut state) {
            // No page connected is not an error.
            let _ = self.events.send(event);
        }
    }

    pub(crate) fn subscribe(&self) -> (PageEvent, broadcast::Receiver<PageEvent>) {
        let state = self.lock();
        (state.snapshot_event(), self.events.subscribe())
    }

    pub(crate) fn snapshot(&self) -> Snapshot {
        self.lock().snapshot()
    }

    pub(crate) fn snapshot_event(&self) -> PageEvent {
        self.lock().snapshot_event()
    }

    pub(crate) fn tap(&self, tap_id: &str) -> Option<TapDetail> {
        self.lock().tap(tap_id)
    }

    /// Takes in what changed in the followed map (`map`, as it is now): one marker for an
    /// update, the markers that differ after a whole new map.
    fn take_map_change(&self, change: &MapChange, map: &MaterialMap) {
        match change {
            MapChange::Update(update) => self.change(|state| state.apply_update(update)),
            MapChange::Whole => self.change(|state| state.apply_map(map)),
        }
    }

    fn set_grid(&self, grid: OccupancyGrid) {
        let grid = Arc::new(grid);
        // The picture is swapped before pages hear of the new version, so they fetch this one.
        *self.grid.lock().unwrap_or_else(|p| p.into_inner()) = Some((Arc::clone(&grid), None));
        self.change(|state| Some(state.set_grid(&grid)));
    }

    /// The current grid as a PNG, encoded once per grid version.
    pub(crate) fn grid_png(&self) -> Option<axum::body::Bytes> {
        let mut slot = self.grid.lock().unwrap_or_else(|p| p.into_inner());
        let (grid, png) = slot.as_mut()?;
        if png.is_none() {
            match http::encode_grid_png(grid) {
                Ok(bytes) => *png = Some(bytes.into()),
                Err(err) => {
                    tracing::warn!("cannot draw the grid: {err}");
                    return None;
                }
            }
        }
        png.clone()
    }
}

/// Follows the robot and serves the page until `shutdown` fires.
pub async fn run(
    session: Session,
    keys: Keys,
    args: DashboardArgs,
    shutdown: CancellationToken,
) -> Result<(), DashboardError> {
    let (map_key, map_service, grid_key) = match &args.replica_site {
        Some(site) => (
            keys.replica_material_map(site)
                .map_err(RuntimeError::from)?,
            format!("replica-{site}"),
            keys.replica_occupancy(site).map_err(RuntimeError::from)?,
        ),
        None => (
            keys.material_map(),
            tapmap_schemas::services::MAPPER.to_string(),
            keys.occupancy(),
        ),
    };
    let hub = Arc::new(Hub::new(DashboardState::new(keys.robot_id(), &map_key)));

    let listener = tokio::net::TcpListener::bind(args.http_listen)
        .await
        .map_err(|source| DashboardError::Bind {
            addr: args.http_listen,
            source,
        })?;
    let local = listener.local_addr().map_err(DashboardError::Serve)?;
    let mut clip_sources = Vec::new();
    if let Some(site) = &args.replica_site {
        clip_sources.push(http::ClipSource::Replica(site.clone()));
    }
    clip_sources.push(http::ClipSource::Robot);
    let app = http::App {
        hub: Arc::clone(&hub),
        session: session.clone(),
        keys: keys.clone(),
        clip_sources,
        shutdown: shutdown.clone(),
    };
    let server_shutdown = shutdown.clone();
    let server = tokio::spawn(async move {
        axum::serve(listener, http::router(app))
            .with_graceful_shutdown(async move { server_shutdown.cancelled().await })
            .await
    });
    tracing::info!("operator page at http://{local}/ (map from {map_key})");

    let status = StatusReporter::start(&session, &keys, SERVICE).await?;
    status
        .set_state(ServiceState::Ready, format!("http://{local}/"))
        .await;

    let follow = follow(
        &session,
        &keys,
        &args,
        &hub,
        &map_key,
        &map_service,
        &grid_key,
        &status,
        &shutdown,
    );
    let result = follow.await;
    shutdown.cancel();
    status
        .set_state(ServiceState::Stopping, "shutting down")
        .await;
    match server.await {
        Ok(Ok(())) => {}
        Ok(Err(err)) => return Err(DashboardError::Serve(err)),
        Err(err) => tracing::error!("page server task failed: {err}"),
    }
    result
}

#[allow(clippy::too_many_arguments)]
async fn follow(
    session: &Session,
    keys: &Keys,
    args: &DashboardArgs,
    hub: &Hub,
    map_key: &str,
    map_service: &str,
    grid_key: &str,
    status: &StatusReporter,
    shutdown: &CancellationToken,
) -> Result<(), DashboardError> {
    let grids =
        TypedSubscriber::<OccupancyGrid>::declare_latest(session, &keys.occupancy()).await?;
    let poses = TypedSubscriber::<RobotPose>::declare_latest(session, &keys.pose()).await?;
    let progress =
        TypedSubscriber::<MissionProgress>::declare(session, &keys.mission_progress()).await?;
    let alive = session
        .liveliness()
        .declare_subscriber(keys.alive_all())
        .history(true)
        .await
        .map_err(RuntimeError::from)?;
    let mut follower = MapFollower::start_on(session, map_key, Duration::from_secs(5))
        .await?
        .resync_every(Duration::from_millis(args.resync_ms.max(100)))
        .resync_when_alive(&keys.alive(map_service).map_err(RuntimeError::from)?)
        .await?;
    hub.change(|state| state.apply_map(follower.map()));
    if let Ok(grid) = http::fetch_grid(session, grid_key).await {
        hub.set_grid(grid);
    }
    if let Ok(now) =
        typed::get::<MissionProgress>(session, &keys.mission_progress(), Duration::from_secs(2))
            .await
    {
        hub.change(|state| state.set_progress(now));
    }

    let mut pending_grid: Option<OccupancyGrid> = None;
    let mut pending_pose: Option<RobotPose> = None;
    let mut last_grid = Instant::now() - Duration::from_secs(3600);
    let mut last_pose = Instant::now() - Duration::from_secs(3600);
    let mut tick = tapmap_runtime::ticker(Duration::from_millis(50));
    let mut report = tapmap_runtime::ticker(Duration::from_millis(args.resync_ms.max(100)));
    loop {
        tokio::select! {
            _ = shutdown.cancelled() => break,
            event = follower.event() => {
                let Some(event) = event else { break };
                if let Some(change) = follower.handle(event).await {
                    hub.take_map_change(&change, follower.map());
                    status.set_counter("markers", hub.lock().marker_count() as u64);
                }
            }
            Some(received) = grids.recv() => pending_grid = Some(received.message),
            Some(received) = poses.recv() => pending_pose = Some(received.message),
            Some(received) = progress.recv() => hub.change(|state| state.set_progress(received.message)),
            Ok(sample) = alive.recv_async() => {
                let service = Keys::last_segment(sample.key_expr().as_str()).to_string();
                let up = sample.kind() == SampleKind::Put;
                hub.change(|state| state.set_alive(&service, up));
            }
            _ = tick.tick() => {
                if pending_pose.is_some()
                    && last_pose.elapsed() >= Duration::from_millis(args.pose_every_ms)
                {
                    if let Some(pose) = pending_pose.take() {
                        hub.change(|state| state.set_pose(&pose));
                        last_pose = Instant::now();
                    }
                }
                if pending_grid.is_some()
                    && last_grid.elapsed() >= Duration::from_millis(args.grid_every_ms)
                {
                    if let Some(grid) = pending_grid.take() {
                        hub.set_grid(grid);
                        last_grid = Instant::now();
                    }
                }
            }
            _ = report.tick() => {
                status.set_counter("markers", hub.lock().marker_count() as u64);
                status.set_counter("map_seq", hub.lock().map_seq());
                status.publish().await;
            }
            else => break,
        }
    }
    Ok(())
}
