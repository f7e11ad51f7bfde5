//! A site's replica of the material map (a base station's copy that outlives the robot's link).
//!
//! It follows the robot's `material/map` with a [`MapFollower`] and writes every observation it
//! learns into its own SQLite store (idempotent by tap id, in the robot's order, so its sequence
//! numbers are the robot's), with the tap's clean clip and the latest occupancy grid. It serves
//! the same things under `replica/<site>/…`: the map (queryable and live updates), the clips,
//! the grid. When the link drops it keeps serving what it holds; when the robot's mapper is seen
//! again (its liveliness token) and every few seconds, it fetches the whole map to catch up, so
//! nothing missed while the link was down stays missing.

use std::{collections::HashSet, time::Duration};

use tapmap_mapper_client::{MapChange, MapFollower};
use tapmap_runtime::{
    typed::{self, TypedPublisher, TypedQueryable, TypedSubscriber},
    wall_clock_ns, CancellationToken, RuntimeError, Session, StatusReporter,
};
use tapmap_schemas::{
    CleanClip, Keys, MaterialMap, MaterialMapUpdate, OccupancyGrid, ServiceState,
    StoredObservation, TapId,
};

use crate::{fusion, with_store, MapperArgs, MapperError, SharedStore};

/// How long a query to the robot may take before the replica gives up on it for now.
const FETCH_TIMEOUT: Duration = Duration::from_secs(3);

struct Replica {
    session: Session,
    keys: Keys,
    store: SharedStore,
    map: fusion::LiveMap,
    /// The taps `map` holds.
    held: HashSet<TapId>,
    updates: TypedPublisher<MaterialMapUpdate>,
    grid: Option<OccupancyGrid>,
    grid_dirty: bool,
    clips: u64,
    /// Taps whose clean clip could not be fetched yet (retried at each resync).
    clips_missing: Vec<TapId>,
}

/// Mirrors the robot's material map for `site` until `shutdown` fires.
pub(crate) async fn run(
    session: Session,
    keys: Keys,
    args: MapperArgs,
    site: String,
    store: SharedStore,
    status: Option<StatusReporter>,
    shutdown: CancellationToken,
) -> Result<(), MapperError> {
    let map_key = keys
        .replica_material_map(&site)
        .map_err(RuntimeError::from)?;
    let (map, grid, clips) = crate::load(&store, args.fusion_tolerance_m).await?;
    tracing::info!(
        "replica {site} at {}: {} observations held",
        args.db.display(),
        map.map().observations.len()
    );

    let updates = TypedPublisher::declare(&session, &map_key).await?;
    let map_queries = TypedQueryable::declare(&session, &map_key).await?;
    let clip_queries = TypedQueryable::declare(
        &session,
        &keys
            .replica_audio_clean_all(&site)
            .map_err(RuntimeError::from)?,
    )
    .await?;
    let grid_queries = TypedQueryable::declare(
        &session,
        &keys.replica_occupancy(&site).map_err(RuntimeError::from)?,
    )
    .await?;
    let grids =
        TypedSubscriber::<OccupancyGrid>::declare_latest(&session, &keys.occupancy()).await?;
    let live_clips =
        TypedSubscriber::<CleanClip>::declare(&session, &keys.audio_clean_all()).await?;
    let resync_every = Duration::from_millis(args.resync_ms.max(100));
    let mut follower = MapFollower::start_on(&session, &keys.material_map(), FETCH_TIMEOUT)
        .await?
        .resync_every(resync_every)
        .resync_when_alive(&keys.alive(crate::SERVICE).map_err(RuntimeError::from)?)
        .await?;
    let held = map
        .map()
        .observations
        .iter()
        .map(|stored| stored.observation.tap_id().clone())
        .collect();

    let mut replica = Replica {
        session: session.clone(),
        keys: keys.clone(),
        store,
        map,
        held,
        updates,
        grid,
        grid_dirty: false,
        clips,
        clips_missing: Vec::new(),
    };
    let status = match status {
        Some(status) => status,
        None => StatusReporter::start(&session, &keys, &format!("replica-{site}")).await?,
    };
    replica.absorb(follower.map()).await;
    replica.report(&status);
    status.set_state(ServiceState::Ready, "replicating").await;

    let mut housekeeping = tapmap_runtime::ticker(resync_every);
    loop {
        tokio::select! {
            _ = shutdown.cancelled() => break,
            event = follower.event() => {
                let Some(event) = event else { break };
                if let Some(change) = follower.handle(event).await {
                    replica.take_map_change(change, follower.map()).await;
                    replica.report(&status);
                }
            }
            _ = housekeeping.tick() => {
                // What could not be stored before (a database error) is taken again from the
                // copy the follower holds; what is held already is passed over.
                replica.absorb(follower.map()).await;
                replica.fetch_missing_clips().await;
                replica.flush_grid().await;
                replica.report(&status);
                status.publish().await;
            }
            Some(query) = map_queries.recv() => {
                if let Err(err) = query.reply(replica.map.map()).await {
                    tracing::warn!("replica map reply failed: {err}");
                }
            }
            Some(query) = clip_queries.recv() => replica.on_clip_query(query).await,
            Some(query) = grid_queries.recv() => {
                let result = match &replica.grid {
                    Some(grid) => query.reply(grid).await,
                    None => query.refuse("the replica holds no occupancy grid yet").await,
                };
                if let Err(err) = result {
                    tracing::debug!("replica grid reply failed: {err}");
                }
            }
            Some(received) = grids.recv() => {
                replica.grid = Some(received.message);
                replica.grid_dirty = true;
            }
            Some(received) = live_clips.recv() => replica.store_clip(received.message).await,
            else => break,
        }
    }
    status
        .set_state(ServiceState::Stopping, "shutting down")
        .await;
    replica.flush_grid().await;
    tracing::info!("replica {site} stopped at seq {}", replica.map.map().seq);
    Ok(())
}

impl Replica {
    fn report(&self, status: &StatusReporter) {
        status.set_counter("observations", self.map.map().observations.len() as u64);
        status.set_counter("seq", self.map.map().seq);
        status.set_counter("clean_clips", self.clips);
        status.set_counter("clips_missing", self.clips_missing.len() as u64);
    }

    /// Takes in what changed in the robot's map (`robot_map`, as it is now): the one new
    /// observation of an update, or whatever it does not hold of a whole new map.
    async fn take_map_change(&mut self, change: MapChange, robot_map: &MaterialMap) {
        match change {
            MapChange::Update(update) => {
                let update = *update;
                let stored = StoredObservation {
                    seq: update.seq,
                    observation: update.observation,
                };
                self.absorb_one(stored).await;
            }
            MapChange::Whole => self.absorb(robot_map).await,
        }
    }

    /// Stores and publishes every observation of `source` this replica does not hold yet.
    async fn absorb(&mut self, source: &MaterialMap) {
        for stored in &source.observations {
            if !self.held.contains(stored.observation.tap_id())
                && !self.absorb_one(stored.clone()).await
            {
                return;
            }
        }
    }

    /// Stores and publishes one observation unless it is held already; false when it could not
    /// be stored (it stays not held, so a later resync tries again).
    async fn absorb_one(&mut self, stored: StoredObservation) -> bool {
        let tap_id = stored.observation.tap_id().clone();
        if self.held.contains(&tap_id) {
            return true;
        }
        let observation = stored.observation.clone();
        let result = with_store(&self.store, move |store| {
            store.insert_observation(&observation, wall_clock_ns())
        })
        .await;
        let saved = match result {
            Ok(saved) => saved,
            Err(err) => {
                tracing::error!("replica cannot store observation {tap_id}: {err}");
                return false;
            }
        };
        self.held.insert(tap_id.clone());
        if saved.duplicate {
            return true;
        }
        if saved.seq != stored.seq {
            tracing::warn!(
                "replica seq {} for tap {tap_id}, the robot's is {} (this database holds \
                 another history)",
                saved.seq,
                stored.seq
            );
        }
        let changed = self.map.push(StoredObservation {
            seq: saved.seq,
            observation: stored.observation.clone(),
        });
        let update = MaterialMapUpdate {
            seq: saved.seq,
            observation: stored.observation,
            segments: changed,
        };
        if let Err(err) = self.updates.put(&update).await {
            tracing::warn!("replica update {} not published: {err}", update.seq);
        }
        self.fetch_clip(tap_id).await;
        true
    }

    /// Fetches a tap's clean clip from the robot's mapper unless it is already stored.
    async fn fetch_clip(&mut self, tap_id: TapId) {
        let wanted = tap_id.clone();
        match with_store(&self.store, move |store| store.clean_clip(&wanted)).await {
            Ok(Some(_)) => return,
            Ok(None) => {}
            Err(err) => {
                tracing::error!("replica cannot read clip {tap_id}: {err}");
                return;
            }
        }
        match typed::get::<CleanClip>(
            &self.session,
            &self.keys.audio_clean(&tap_id),
            FETCH_TIMEOUT,
        )
        .await
        {
            Ok(clip) => self.store_clip(clip).await,
            Err(err) => {
                tracing::debug!("clip {tap_id} not fetched yet: {err}");
                if !self.clips_missing.contains(&tap_id) {
                    self.clips_missing.push(tap_id);
                }
            }
        }
    }

    async fn fetch_missing_clips(&mut self) {
        for tap_id in std::mem::take(&mut self.clips_missing) {
            self.fetch_clip(tap_id).await;
        }
    }

    async fn store_clip(&mut self, clip: CleanClip) {
        let tap_id = clip.context.tap_id.clone();
        self.clips_missing.retain(|missing| *missing != tap_id);
        match with_store(&self.store, move |store| store.store_clean_clip(&clip)).await {
            Ok(true) => self.clips += 1,
            Ok(false) => {}
            Err(err) => tracing::error!("replica cannot store clean clip {tap_id}: {err}"),
        }
    }

    /// Writes the latest grid (at most once per resync, however often grids arrive).
    async fn flush_grid(&mut self) {
        let Some(grid) = self.grid.clone().filter(|_| self.grid_dirty) else {
            return;
        };
        match with_store(&self.store, move |store| store.store_grid(&grid)).await {
            Ok(()) => self.grid_dirty = false,
            Err(err) => tracing::error!("replica cannot store the occupancy grid: {err}"),
        }
    }

    async fn on_clip_query(&self, query: typed::TypedQuery) {
        crate::answer_clip_query(&self.store, query).await;
    }
}
