//! The mapper: tapmap's system of record for the material map.
//!
//! * Every material observation is committed to SQLite ([`store`]) before it is acknowledged;
//!   writes are idempotent by tap id. Senders deliver observations as queries on
//!   `material/observation/<tap_id>` and retry until the acknowledgement comes
//!   ([`tapmap_mapper_client::send_observation`]), so an observation sent while the mapper is
//!   down is stored once it is back.
//! * The whole map is served on the `material/map` queryable (late joiners get everything) and
//!   each change is published there as a [`MaterialMapUpdate`] with a gap-free sequence number;
//!   [`tapmap_mapper_client::MapFollower`] re-queries when it sees a gap.
//! * Observations are fused into per-segment labels ([`fusion`]).
//! * The latest occupancy grid and each tap's clean audio are stored too, and served on
//!   `map/occupancy` and `audio/clean/<tap_id>`.

pub mod fusion;
mod replica;
pub mod store;

use std::{
    path::PathBuf,
    sync::{Arc, Mutex},
    time::Duration,
};

use tapmap_runtime::{
    typed::{TypedPublisher, TypedQuery, TypedQueryable, TypedSubscriber},
    wall_clock_ns, CancellationToken, RuntimeError, Session, StatusReporter,
};
use tapmap_schemas::{
    CleanClip, Keys, MaterialMapUpdate, MaterialObservation, ObservationAck, OccupancyGrid,
    ServiceState, StoredObservation, TapId,
};

pub use store::{Store, StoreError};

/// The service's name: its liveliness token is `alive/mapper`.
pub const SERVICE: &str = tapmap_schemas::services::MAPPER;

#[derive(Debug, thiserror::Error)]
pub enum MapperError {
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    #[error("database task failed: {0}")]
    Join(#[from] tokio::task::JoinError),
}

/// The mapper's command-line options (beside the shared `CommonArgs`).
#[derive(Debug, Clone, clap::Args)]
pub struct MapperArgs {
    /// The SQLite database holding the material map (created if missing).
    #[arg(long, default_value = "tapmap-mapper.sqlite")]
    pub db: PathBuf,
    /// Write the latest occupancy grid to the database at most this often (ms); the last one is
    /// always written on shutdown.
    #[arg(long, default_value_t = 1000)]
    pub grid_flush_ms: u64,
    /// How close (m) two planned segments must lie to be fused as one boundary.
    #[arg(long, default_value_t = fusion::DEFAULT_TOLERANCE_M)]
    pub fusion_tolerance_m: f64,
    /// Run as a site's replica of the robot's mapper (a base station's copy that survives the
    /// link dropping): follow the robot's material map into this database and serve it on
    /// `replica/<SITE>/material/map` (and the clips and grid under `replica/<SITE>/`).
    #[arg(long, value_name = "SITE")]
    pub replica_site: Option<String>,
    /// A replica fetches the robot's whole map this often (ms) to catch up after a link loss.
    #[arg(long, default_value_t = 2000)]
    pub resync_ms: u64,
}

impl MapperArgs {
    pub fn with_db(db: PathBuf) -> Self {
        Self {
            db,
            grid_flush_ms: 1000,
            fusion_tolerance_m: fusion::DEFAULT_TOLERANCE_M,
            replica_site: None,
            resync_ms: 2000,
        }
    }
}

pub(crate) type SharedStore = Arc<Mutex<Store>>;

/// Runs a blocking database call off the async threads.
async fn with_store<T: Send + 'static>(
    store: &SharedStore,
    work: impl FnOnce(&mut Store) -> Result<T, StoreError> + Send + 'static,
) -> Result<T, MapperError> {
    let store = Arc::clone(store);
    let result = tokio::task::spawn_blocking(move || {
        let mut guard = store
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        work(&mut guard)
    })
    .await?;
    Ok(result?)
}

/// How often a database that cannot be used is tried again.
const REOPEN_EVERY: Duration = Duration::from_secs(2);

async fn open_store(db: PathBuf) -> Result<SharedStore, MapperError> {
    let store = tokio::task::spawn_blocking(move || Store::open(&db)).await??;
    Ok(Arc::new(Mutex::new(store)))
}

/// An error and its causes, as one line.
fn error_chain(err: &dyn std::error::Error) -> String {
    std::iter::successors(Some(err), |e| e.source())
        .map(|e| e.to_string())
        .collect::<Vec<_>>()
        .join(": ")
}

/// Runs `attempt` (open the database, read it) until it works. While it cannot (a file that is
/// not a database or is damaged, a read-only disk, a folder it cannot create), the service is
/// alive as `service` and `Degraded` with the reason, says it once, acknowledges nothing (so
/// every sender keeps its observations and retries) and tries again every [`REOPEN_EVERY`]: a
/// disk remounted writable, or a damaged file moved aside (a new database is then started; the
/// old file is never touched), is picked up without a restart. Gives the value and the status
/// reporter it started, if it had to (the service goes on with it); `None`: shut down meanwhile.
async fn until_usable<T, F, Fut>(
    session: &Session,
    keys: &Keys,
    service: &str,
    db: &std::path::Path,
    shutdown: &CancellationToken,
    mut attempt: F,
) -> Result<Option<(T, Option<StatusReporter>)>, MapperError>
where
    F: FnMut() -> Fut,
    Fut: std::future::Future<Output = Result<T, MapperError>>,
{
    let mut degraded: Option<(StatusReporter, String)> = None;
    loop {
        let reason = match attempt().await {
            Ok(value) => {
                let Some((status, reason)) = degraded else {
                    return Ok(Some((value, None)));
                };
                tracing::info!(
                    "the database {} can be used now (it could not: {reason})",
                    db.display()
                );
                return Ok(Some((value, Some(status))));
            }
            Err(MapperError::Store(err)) => error_chain(&err),
            Err(other) => return Err(other),
        };
        let said = degraded.as_ref().map(|(_, said)| said.as_str());
        if said != Some(reason.as_str()) {
            tracing::error!(
                "cannot use the database {}: {reason}; no observation is acknowledged until it \
                 can be (their senders keep them and retry). Trying again every {} s; a damaged \
                 file moved aside makes a new database start",
                db.display(),
                REOPEN_EVERY.as_secs()
            );
            let status = match degraded.take() {
                Some((status, _)) => status,
                None => StatusReporter::start(session, keys, service).await?,
            };
            status
                .set_state(
                    ServiceState::Degraded,
                    format!(
                        "cannot use the database {}: {reason}; observations are not acknowledged, so their senders retry",
                        db.display()
                    ),
                )
                .await;
            status.publish().await;
            degraded = Some((status, reason));
        }
        tokio::select! {
            _ = shutdown.cancelled() => return Ok(None),
            _ = tokio::time::sleep(REOPEN_EVERY) => {}
        }
    }
}

struct Mapper {
    args: MapperArgs,
    store: SharedStore,
    map: fusion::LiveMap,
    grid: Option<OccupancyGrid>,
    grid_dirty: bool,
    updates: TypedPublisher<MaterialMapUpdate>,
    duplicates: u64,
    clips: u64,
    /// Why the database cannot be written now (disk full, read-only), while it cannot.
    write_failure: Option<String>,
    /// What the start's integrity check found wrong (empty: nothing).
    integrity_problems: Vec<String>,
}

/// Serves the material map until `shutdown` fires.
pub async fn run(
    session: Session,
    keys: Keys,
    args: MapperArgs,
    shutdown: CancellationToken,
) -> Result<(), MapperError> {
    if let Some(site) = args.replica_site.clone() {
        let service = format!("replica-{site}");
        let opened = until_usable(&session, &keys, &service, &args.db, &shutdown, || {
            open_store(args.db.clone())
        })
        .await?;
        let Some((store, status)) = opened else {
            return Ok(());
        };
        return replica::run(session, keys, args, site, store, status, shutdown).await;
    }
    let opened = until_usable(&session, &keys, SERVICE, &args.db, &shutdown, || async {
        let store = open_store(args.db.clone()).await?;
        let (map, grid, clips) = load(&store, args.fusion_tolerance_m).await?;
        Ok((store, map, grid, clips))
    })
    .await?;
    let Some(((store, map, grid, clips), status)) = opened else {
        return Ok(());
    };
    let integrity_problems = with_store(&store, |store| store.integrity_problems()).await?;
    if integrity_problems.is_empty() {
        tracing::info!("database integrity check of {}: ok", args.db.display());
    } else {
        tracing::error!(
            "database integrity check of {}: {} problem(s), first: {}",
            args.db.display(),
            integrity_problems.len(),
            integrity_problems[0]
        );
    }
    tracing::info!(
        "material map at {}: {} observations, {} segments, {} clips, grid {}",
        args.db.display(),
        map.map().observations.len(),
        map.map().segments.len(),
        clips,
        grid.as_ref().map_or("none".to_string(), |g| format!(
            "{} x {}",
            g.width, g.height
        ))
    );

    let updates = TypedPublisher::declare(&session, &keys.material_map()).await?;
    let map_queries = TypedQueryable::declare(&session, &keys.material_map()).await?;
    let observation_queries = TypedQueryable::declare(&session, &keys.observation_all()).await?;
    let grids =
        TypedSubscriber::<OccupancyGrid>::declare_latest(&session, &keys.occupancy()).await?;
    let grid_queries = TypedQueryable::declare(&session, &keys.occupancy()).await?;
    let clean_clips =
        TypedSubscriber::<CleanClip>::declare(&session, &keys.audio_clean_all()).await?;
    let clip_queries = TypedQueryable::declare(&session, &keys.audio_clean_all()).await?;

    let mut mapper = Mapper {
        args,
        store,
        map,
        grid,
        grid_dirty: false,
        updates,
        duplicates: 0,
        clips,
        write_failure: None,
        integrity_problems,
    };
    let status = match status {
        Some(status) => status,
        None => StatusReporter::start(&session, &keys, SERVICE).await?,
    };
    mapper.report(&status);
    mapper.report_health(&status).await;
    status.publish().await;

    let mut flush =
        tapmap_runtime::ticker(Duration::from_millis(mapper.args.grid_flush_ms.max(10)));
    loop {
        tokio::select! {
            _ = shutdown.cancelled() => break,
            Some(query) = observation_queries.recv() => {
                let failing = mapper.write_failure.is_some();
                mapper.on_observation(query).await;
                mapper.report(&status);
                mapper.health_if_changed(&status, failing).await;
            }
            Some(query) = map_queries.recv() => {
                if let Err(err) = query.reply(mapper.map.map()).await {
                    tracing::warn!("material map reply failed: {err}");
                }
            }
            Some(received) = grids.recv() => {
                mapper.grid = Some(received.message);
                mapper.grid_dirty = true;
            }
            Some(query) = grid_queries.recv() => mapper.on_grid_query(query).await,
            Some(received) = clean_clips.recv() => {
                let failing = mapper.write_failure.is_some();
                mapper.on_clean_clip(received.message).await;
                mapper.report(&status);
                mapper.health_if_changed(&status, failing).await;
            }
            Some(query) = clip_queries.recv() => {
                let failing = mapper.write_failure.is_some();
                mapper.on_clip_query(query).await;
                mapper.report(&status);
                mapper.health_if_changed(&status, failing).await;
            }
            _ = flush.tick() => {
                mapper.flush_grid().await;
                status.publish().await;
            }
            else => break,
        }
    }
    status
        .set_state(ServiceState::Stopping, "shutting down")
        .await;
    mapper.flush_grid().await;
    tracing::info!("mapper stopped at seq {}", mapper.map.map().seq);
    Ok(())
}

impl Mapper {
    /// Reports health again when a write began or stopped failing (`failing`: before it).
    async fn health_if_changed(&self, status: &StatusReporter, failing: bool) {
        if failing != self.write_failure.is_some() {
            self.report_health(status).await;
            status.publish().await;
        }
    }

    /// `Degraded` with the reason while the database cannot be written or failed its check at
    /// start; `Ready` otherwise.
    async fn report_health(&self, status: &StatusReporter) {
        match (&self.write_failure, self.integrity_problems.first()) {
            (Some(reason), _) => {
                status
                    .set_state(
                        ServiceState::Degraded,
                        format!(
                            "cannot write the database ({reason}): observations are not acknowledged, so their senders retry"
                        ),
                    )
                    .await
            }
            (None, Some(first)) => {
                status
                    .set_state(
                        ServiceState::Degraded,
                        format!(
                            "the database failed its integrity check at start ({} problem(s), first: {first})",
                            self.integrity_problems.len()
                        ),
                    )
                    .await
            }
            (None, None) => status.set_state(ServiceState::Ready, "").await,
        }
    }

    fn report(&self, status: &StatusReporter) {
        let map = self.map.map();
        status.set_counter("observations", map.observations.len() as u64);
        status.set_counter("seq", map.seq);
        status.set_counter("segments", map.segments.len() as u64);
        status.set_counter("duplicates", self.duplicates);
        status.set_counter("clean_clips", self.clips);
    }

    async fn on_observation(&mut self, query: TypedQuery) {
        if !query.has_payload() {
            // No payload: a read of the one observation the key names.
            self.answer_observation(&query).await;
            return;
        }
        let Some(observation) = query
            .payload_or_refuse::<MaterialObservation>("observation")
            .await
        else {
            return;
        };
        let key_tap_id = Keys::last_segment(query.key());
        if key_tap_id != observation.tap_id().as_str() {
            let reason = format!(
                "observation of tap {} sent on the key of tap {key_tap_id}",
                observation.tap_id()
            );
            tracing::warn!("refused an observation: {reason}");
            query.refuse_or_log(&reason).await;
            return;
        }
        let to_store = observation.clone();
        let stored = match with_store(&self.store, move |store| {
            store.insert_observation(&to_store, wall_clock_ns())
        })
        .await
        {
            Ok(stored) => stored,
            Err(err) => {
                // No reply (a refusal would be final for the sender): it times out and
                // retries, by which time the disk may be back. Said once per failing spell.
                let reason = err.to_string();
                if self.write_failure.as_deref() != Some(reason.as_str()) {
                    tracing::error!(
                        "cannot store observation {}: {reason}; not acknowledging observations until the database can be written",
                        observation.tap_id()
                    );
                }
                self.write_failure = Some(reason);
                return;
            }
        };
        // A duplicate wrote nothing, so only a new row says the disk takes writes again.
        if !stored.duplicate {
            if let Some(reason) = self.write_failure.take() {
                tracing::info!("the database can be written again (it could not: {reason})");
            }
        }
        if stored.duplicate {
            self.duplicates += 1;
            tracing::debug!(
                "observation {} already stored (seq {})",
                observation.tap_id(),
                stored.seq
            );
        } else {
            self.insert(stored.seq, observation.clone()).await;
        }
        let ack = ObservationAck {
            tap_id: observation.tap_id().clone(),
            seq: stored.seq,
            duplicate: stored.duplicate,
        };
        if let Err(err) = query.reply(&ack).await {
            tracing::debug!(
                "ack for {} not sent ({err}); the sender will retry",
                ack.tap_id
            );
        }
    }

    /// Adds a freshly stored observation to the in-memory map and publishes the update: only
    /// the observation's own segment is fused again, so the cost does not grow with the map.
    async fn insert(&mut self, seq: u64, observation: MaterialObservation) {
        if seq != self.map.map().seq + 1 {
            // Only this process writes the database, so this means a bug; recover by reloading.
            tracing::error!(
                "stored seq {seq} does not follow {}; reloading the map",
                self.map.map().seq
            );
            if let Ok(observations) = with_store(&self.store, |store| store.observations()).await {
                self.map = fusion::LiveMap::new(observations, self.args.fusion_tolerance_m);
            }
            return;
        }
        let changed = self.map.push(StoredObservation {
            seq,
            observation: observation.clone(),
        });
        let update = MaterialMapUpdate {
            seq,
            observation,
            segments: changed,
        };
        if let Err(err) = self.updates.put(&update).await {
            // Subscribers that miss it see a gap at the next update and re-query.
            tracing::warn!("map update {seq} not published: {err}");
        }
    }

    /// Answers a read of `material/observation/<tap_id>` with the stored observation.
    async fn answer_observation(&self, query: &TypedQuery) {
        let tap_id = match TapId::new(Keys::last_segment(query.key())) {
            Ok(tap_id) => tap_id,
            Err(err) => {
                query.refuse_or_log(&err.to_string()).await;
                return;
            }
        };
        match self.map.observation(&tap_id) {
            Some(stored) => {
                if let Err(err) = query.reply(&stored.observation).await {
                    tracing::debug!("observation {tap_id} reply failed: {err}");
                }
            }
            None => {
                query
                    .refuse_or_log(&format!("no observation stored for tap {tap_id}"))
                    .await
            }
        }
    }

    async fn on_grid_query(&self, query: TypedQuery) {
        let result = match &self.grid {
            Some(grid) => query.reply(grid).await,
            None => query.refuse("the mapper holds no occupancy grid yet").await,
        };
        if let Err(err) = result {
            tracing::warn!("occupancy reply failed: {err}");
        }
    }

    async fn flush_grid(&mut self) {
        if !self.grid_dirty {
            return;
        }
        let Some(grid) = self.grid.clone() else {
            return;
        };
        match with_store(&self.store, move |store| store.store_grid(&grid)).await {
            Ok(()) => self.grid_dirty = false,
            Err(err) => tracing::error!("cannot store the occupancy grid: {err}"),
        }
    }

    /// A clip published on `audio/clean/<tap_id>` (the denoiser delivers it first, so this is
    /// usually a copy already stored).
    async fn on_clean_clip(&mut self, clip: CleanClip) {
        let _ = self.store_clip(clip).await;
    }

    /// Stores a clean clip once: `Some(true)` when new, `Some(false)` when already held, `None`
    /// when the database cannot be written (said once per failing spell, as for observations).
    async fn store_clip(&mut self, clip: CleanClip) -> Option<bool> {
        let tap_id = clip.context.tap_id.clone();
        match with_store(&self.store, move |store| store.store_clean_clip(&clip)).await {
            Ok(true) => {
                self.clips += 1;
                if let Some(reason) = self.write_failure.take() {
                    tracing::info!("the database can be written again (it could not: {reason})");
                }
                Some(true)
            }
            Ok(false) => {
                tracing::debug!("clean clip {tap_id} already stored");
                Some(false)
            }
            Err(err) => {
                let reason = err.to_string();
                if self.write_failure.as_deref() != Some(reason.as_str()) {
                    tracing::error!(
                        "cannot store clean clip {tap_id}: {reason}; not acknowledging clips until the database can be written"
                    );
                }
                self.write_failure = Some(reason);
                None
            }
        }
    }

    /// A query on `audio/clean/<tap_id>`: with a clip as its payload, a delivery (answered once
    /// the clip is stored; left unanswered when it cannot be, so the sender tries again);
    /// without, a read.
    async fn on_clip_query(&mut self, query: TypedQuery) {
        if !query.has_payload() {
            answer_clip_query(&self.store, query).await;
            return;
        }
        let Some(clip) = query.payload_or_refuse::<CleanClip>("clean clip").await else {
            return;
        };
        let tap_id = clip.context.tap_id.clone();
        if Keys::last_segment(query.key()) != tap_id.as_str() {
            query
                .refuse_or_log(&format!(
                    "the clip of tap {tap_id} was sent on {}",
                    query.key()
                ))
                .await;
            return;
        }
        // Unanswered when it cannot be stored, so the denoiser sends it again.
        let Some(stored) = self.store_clip(clip).await else {
            return;
        };
        let ack = ObservationAck {
            tap_id,
            // A clip has no place in the map's sequence.
            seq: 0,
            duplicate: !stored,
        };
        if let Err(err) = query.reply(&ack).await {
            tracing::debug!("clip acknowledgement not sent: {err}");
        }
    }
}

/// The map, the latest grid and the clip count a database holds (at start).
pub(crate) async fn load(
    store: &SharedStore,
    fusion_tolerance_m: f64,
) -> Result<(fusion::LiveMap, Option<OccupancyGrid>, u64), MapperError> {
    let (observations, grid, clips) = with_store(store, |store| {
        Ok((
            store.observations()?,
            store.latest_grid()?,
            store.clean_clip_count()?,
        ))
    })
    .await?;
    Ok((
        fusion::LiveMap::new(observations, fusion_tolerance_m),
        grid,
        clips,
    ))
}

/// Answers a query on `…/audio/clean/<tap_id>` from the database.
pub(crate) async fn answer_clip_query(store: &SharedStore, query: TypedQuery) {
    let tap_id = match TapId::new(Keys::last_segment(query.key())) {
        Ok(tap_id) => tap_id,
        Err(err) => {
            query.refuse_or_log(&err.to_string()).await;
            return;
        }
    };
    let wanted = tap_id.clone();
    match with_store(store, move |store| store.clean_clip(&wanted)).await {
        Ok(Some(clip)) => {
            if let Err(err) = query.reply(&clip).await {
                tracing::warn!("clip reply failed: {err}");
            }
        }
        Ok(None) => {
            query
                .refuse_or_log(&format!("no clean audio stored for tap {tap_id}"))
                .await
        }
        Err(err) => {
            tracing::error!("cannot read clip {tap_id}: {err}");
            query.refuse_or_log("the database failed").await;
        }
    }
}
