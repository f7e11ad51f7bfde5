//! Zenoh in, Foxglove channels out: the subscriptions, the channels, the replay to late
//! WebSocket subscribers, and the sinks (server and MCAP file).

use std::{
    collections::{BTreeMap, BTreeSet},
    fs::File,
    io::BufWriter,
    sync::Arc,
    time::Duration,
};

use foxglove::{
    messages::{FrameTransforms, Grid, LaserScan as FoxgloveScan, RawAudio, SceneUpdate},
    websocket::{Capability, ChannelView, Client, ServerListener},
    Channel, Context, McapCompression, McapWriteOptions, McapWriter, McapWriterHandle,
    PartialMetadata, RawChannel, Schema, SinkId, WebSocketServerHandle,
};
use tapmap_mapper_client::{MapChange, MapFollower};
use tapmap_runtime::{
    typed::{self, TypedSubscriber},
    CancellationToken, RuntimeError, Session, StatusReporter,
};
use tapmap_schemas::{
    CleanClip, Keys, LaserScan, MaterialMap, Message, MissionProgress, OccupancyGrid, RobotPose,
    TapId,
};
use tokio::sync::mpsc;

use crate::{scene, FoxgloveArgs, FoxgloveError};

pub const TOPIC_MAP: &str = "/map";
pub const TOPIC_TF: &str = "/tf";
pub const TOPIC_SCAN: &str = "/scan";
pub const TOPIC_TAPS: &str = "/taps";
pub const TOPIC_SEGMENTS: &str = "/segments";
pub const TOPIC_PLAN: &str = "/plan";
pub const TOPIC_AUDIO: &str = "/audio";
pub const TOPIC_PROGRESS: &str = "/mission/progress";

/// Every channel, as a recording holds them.
pub const TOPICS: [&str; 8] = [
    TOPIC_MAP,
    TOPIC_TF,
    TOPIC_SCAN,
    TOPIC_TAPS,
    TOPIC_SEGMENTS,
    TOPIC_PLAN,
    TOPIC_AUDIO,
    TOPIC_PROGRESS,
];

/// The JSON schema of `/mission/progress` (MissionProgress as `?format=json` gives it).
const PROGRESS_SCHEMA: &str = r#"{
  "title": "tapmap.MissionProgress",
  "type": "object",
  "properties": {
    "stamp_ns": {"type": "integer"},
    "phase": {"type": "string"},
    "rounds": {"type": "integer"},
    "nav_failures": {"type": "integer"},
    "taps_done": {"type": "integer"},
    "taps_left": {"type": "integer"},
    "exploration_complete": {"type": "boolean"},
    "detail": {"type": "string"},
    "tour_left": {"type": "array"},
    "frontier_goal": {},
    "frontiers_left": {"type": "array"},
    "tap_points_unreachable": {"type": "array"}
  }
}"#;

/// How often clips that never came live are asked of the mapper, and how many times each.
const CLIP_FETCH_EVERY: Duration = Duration::from_secs(2);
const CLIP_FETCH_TRIES: u32 = 5;

struct Channels {
    map: Channel<Grid>,
    tf: Channel<FrameTransforms>,
    scan: Channel<FoxgloveScan>,
    taps: Channel<SceneUpdate>,
    segments: Channel<SceneUpdate>,
    plan: Channel<SceneUpdate>,
    audio: Channel<RawAudio>,
    progress: Arc<RawChannel>,
}

impl Channels {
    fn new(context: &Arc<Context>) -> Result<Self, FoxgloveError> {
        let progress = context
            .channel_builder(TOPIC_PROGRESS)
            .message_encoding("json")
            .schema(Schema::new(
                "tapmap.MissionProgress",
                "jsonschema",
                PROGRESS_SCHEMA.as_bytes().to_vec(),
            ))
            .build_raw()
            .map_err(|err| {
                FoxgloveError::Args(format!("cannot declare {TOPIC_PROGRESS}: {err}"))
            })?;
        Ok(Self {
            map: context.channel_builder(TOPIC_MAP).build(),
            tf: context.channel_builder(TOPIC_TF).build(),
            scan: context.channel_builder(TOPIC_SCAN).build(),
            taps: context.channel_builder(TOPIC_TAPS).build(),
            segments: context.channel_builder(TOPIC_SEGMENTS).build(),
            plan: context.channel_builder(TOPIC_PLAN).build(),
            audio: context.channel_builder(TOPIC_AUDIO).build(),
            progress,
        })
    }
}

/// Tells the recorder which client subscribed to which topic, so it can replay that topic's
/// latest state to it.
struct ReplayOnSubscribe(mpsc::UnboundedSender<(SinkId, String)>);

impl ServerListener for ReplayOnSubscribe {
    fn on_subscribe(&self, client: Client, channel: ChannelView) {
        if let Some(sink) = client.sink_id() {
            // The recorder gone means shutting down: nothing to replay.
            let _ = self.0.send((sink, channel.topic().to_string()));
        }
    }
}

/// What the latest message of each stateful topic was, for replay to a late subscriber.
#[derive(Default)]
struct Latest {
    grid: Option<Grid>,
    tf: Option<FrameTransforms>,
    plan: Option<SceneUpdate>,
    progress: Option<Vec<u8>>,
    /// Every tap's marker, by tap id.
    taps: BTreeMap<TapId, SceneUpdate>,
}

/// Follows the robot and logs it on the Foxglove channels.
pub struct Recorder {
    /// The channels' context: channels are closed when it is dropped.
    _context: Arc<Context>,
    session: Session,
    keys: Keys,
    channels: Channels,
    server: Option<WebSocketServerHandle>,
    mcap: Option<McapWriterHandle<BufWriter<File>>>,
    mcap_path: Option<std::path::PathBuf>,
    replays: mpsc::UnboundedReceiver<(SinkId, String)>,
    grids: TypedSubscriber<OccupancyGrid>,
    poses: TypedSubscriber<RobotPose>,
    scans: TypedSubscriber<LaserScan>,
    progress: TypedSubscriber<MissionProgress>,
    clips: TypedSubscriber<CleanClip>,
    follower: MapFollower,
    latest: Latest,
    /// The robot's clock: the newest stamp seen on anything the robot sends.
    clock_ns: u64,
    grid_period_ns: u64,
    scan_period_ns: u64,
    last_grid_ns: Option<u64>,
    pending_grid: Option<OccupancyGrid>,
    last_scan_ns: Option<u64>,
    /// Taps whose clip was logged, and those still waiting for one (with tries left).
    clips_logged: BTreeSet<TapId>,
    clips_missing: BTreeMap<TapId, u32>,
}

fn seconds_ns(seconds: f64) -> u64 {
    (seconds * 1e9) as u64
}

impl Recorder {
    /// Subscribes to the robot, then opens the sinks (the server, the MCAP file).
    pub async fn start(
        session: &Session,
        keys: &Keys,
        args: &FoxgloveArgs,
    ) -> Result<Self, FoxgloveError> {
        let grids = TypedSubscriber::declare_latest(session, &keys.occupancy()).await?;
        let poses = TypedSubscriber::declare(session, &keys.pose()).await?;
        let scans = TypedSubscriber::declare(session, &keys.scan()).await?;
        let progress = TypedSubscriber::declare(session, &keys.mission_progress()).await?;
        let clips = TypedSubscriber::declare(session, &keys.audio_clean_all()).await?;
        let follower = MapFollower::start(session, keys, Duration::from_secs(5))
            .await?
            .resync_every(Duration::from_secs(10))
            .resync_when_alive(
                &keys
                    .alive(tapmap_schemas::services::MAPPER)
                    .map_err(RuntimeError::from)?,
            )
            .await?;

        let context = Context::new();
        let channels = Channels::new(&context)?;
        let (replay_tx, replays) = mpsc::unbounded_channel();
        let server = match args.no_server {
            true => None,
            false => match context
                .websocket_server()
                .name(format!("tapmap {}", keys.robot_id()))
                .bind(args.ws_listen.ip().to_string(), args.ws_listen.port())
                .capabilities([Capability::Time])
                .listener(Arc::new(ReplayOnSubscribe(replay_tx)))
                .start()
                .await
            {
                Ok(server) => Some(server),
                Err(err) => {
                    let error = FoxgloveError::Serve {
                        addr: args.ws_listen,
                        reason: err.to_string(),
                    };
                    // Recording goes on without the live view; with nothing to record, fail.
                    if args.mcap.is_none() {
                        return Err(error);
                    }
                    tracing::error!("{error}; recording only");
                    None
                }
            },
        };
        let mcap = match &args.mcap {
            None => None,
            Some(path) => {
                if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
                    std::fs::create_dir_all(parent).map_err(|err| FoxgloveError::Mcap {
                        path: path.clone(),
                        reason: format!("cannot create its folder: {err}"),
                    })?;
                }
                let options = McapWriteOptions::default().compression(Some(McapCompression::Lz4));
                let handle = McapWriter::with_options(options)
                    .context(&context)
                    .create_new_buffered_file(path)
                    .map_err(|err| FoxgloveError::Mcap {
                        path: path.clone(),
                        reason: err.to_string(),
                    })?;
                let info = BTreeMap::from([
                    ("robot_id".to_string(), keys.robot_id().to_string()),
                    (
                        "writer".to_string(),
                        format!("tapmap {}", env!("CARGO_PKG_VERSION")),
                    ),
                ]);
                if let Err(err) = handle.write_metadata("tapmap", info) {
                    tracing::warn!("cannot write the recording's metadata: {err}");
                }
                Some(handle)
            }
        };
        let mut recorder = Self {
            _context: context,
            session: session.clone(),
            keys: keys.clone(),
            channels,
            server,
            mcap,
            mcap_path: args.mcap.clone(),
            replays,
            grids,
            poses,
            scans,
            progress,
            clips,
            follower,
            latest: Latest::default(),
            clock_ns: 0,
            grid_period_ns: seconds_ns(args.grid_period_s),
            scan_period_ns: seconds_ns(args.scan_period_s),
            last_grid_ns: None,
            pending_grid: None,
            last_scan_ns: None,
            clips_logged: BTreeSet::new(),
            clips_missing: BTreeMap::new(),
        };
        // What the mapper already holds (a late start, a restart) goes in first.
        recorder.take_map(None);
        if let Ok(grid) =
            typed::get::<OccupancyGrid>(session, &keys.occupancy(), Duration::from_secs(2)).await
        {
            recorder.take_grid(grid);
        }
        if let Ok(now) =
            typed::get::<MissionProgress>(session, &keys.mission_progress(), Duration::from_secs(2))
                .await
        {
            recorder.take_progress(&now);
        }
        Ok(recorder)
    }

    /// The WebSocket server's port, when it serves.
    pub fn port(&self) -> Option<u16> {
        self.server.as_ref().map(WebSocketServerHandle::port)
    }

    fn tick_clock(&mut self, stamp_ns: u64) {
        if stamp_ns > self.clock_ns {
            self.clock_ns = stamp_ns;
            if let Some(server) = &self.server {
                server.broadcast_time(stamp_ns);
            }
        }
    }

    fn take_grid(&mut self, grid: OccupancyGrid) {
        self.tick_clock(grid.stamp_ns);
        let due = self
            .last_grid_ns
            .is_none_or(|last| grid.stamp_ns >= last.saturating_add(self.grid_period_ns));
        if due {
            self.log_grid(&grid);
        } else {
            self.pending_grid = Some(grid);
        }
    }

    fn log_grid(&mut self, grid: &OccupancyGrid) {
        let message = scene::grid(grid);
        self.channels.map.log_with_time(&message, grid.stamp_ns);
        self.last_grid_ns = Some(grid.stamp_ns);
        self.pending_grid = None;
        self.latest.grid = Some(message);
    }

    fn take_pose(&mut self, pose: &RobotPose) {
        self.tick_clock(pose.stamp_ns);
        let message = scene::robot_transform(pose);
        self.channels.tf.log_with_time(&message, pose.stamp_ns);
        self.latest.tf = Some(message);
        // A grid held back by the period goes out once the clock has passed it.
        if let (Some(grid), Some(last)) = (&self.pending_grid, self.last_grid_ns) {
            if self.clock_ns >= last.saturating_add(self.grid_period_ns) {
                let grid = grid.clone();
                self.log_grid(&grid);
            }
        }
    }

    fn take_scan(&mut self, scan: &LaserScan) {
        self.tick_clock(scan.stamp_ns);
        let due = self
            .last_scan_ns
            .is_none_or(|last| scan.stamp_ns >= last.saturating_add(self.scan_period_ns));
        if due {
            self.channels
                .scan
                .log_with_time(&scene::scan(scan), scan.stamp_ns);
            self.last_scan_ns = Some(scan.stamp_ns);
        }
    }

    fn take_progress(&mut self, progress: &MissionProgress) {
        self.tick_clock(progress.stamp_ns);
        let json = progress.to_json().to_string().into_bytes();
        self.channels
            .progress
            .log_with_meta(&json, PartialMetadata::with_log_time(progress.stamp_ns));
        let plan = scene::plan(progress);
        self.channels.plan.log_with_time(&plan, progress.stamp_ns);
        self.latest.progress = Some(json);
        self.latest.plan = Some(plan);
    }

    fn take_clip(&mut self, clip: &CleanClip) {
        let tap = clip.context.tap_id.clone();
        if self.clips_logged.contains(&tap) {
            return;
        }
        self.channels
            .audio
            .log_with_time(&scene::audio(clip, self.clock_ns), self.clock_ns);
        self.clips_missing.remove(&tap);
        self.clips_logged.insert(tap);
    }

    /// Logs what changed in the material map: the new tap's marker and the segments it
    /// changed, or, after a whole new map, every marker not yet logged (and deletions of
    /// those the map no longer holds) and all segments.
    fn take_map(&mut self, change: Option<&MapChange>) {
        let stamp = self.clock_ns;
        match change {
            Some(MapChange::Update(update)) => {
                let stored = tapmap_schemas::StoredObservation {
                    seq: update.seq,
                    observation: update.observation.clone(),
                };
                self.log_tap(&stored);
                if !update.segments.is_empty() {
                    self.channels
                        .segments
                        .log_with_time(&scene::segments(&update.segments, stamp), stamp);
                }
            }
            Some(MapChange::Whole) | None => {
                let map: &MaterialMap = self.follower.map();
                let held: BTreeSet<TapId> = map
                    .observations
                    .iter()
                    .map(|s| s.observation.tap_id().clone())
                    .collect();
                let new: Vec<_> = map
                    .observations
                    .iter()
                    .filter(|s| !self.latest.taps.contains_key(s.observation.tap_id()))
                    .cloned()
                    .collect();
                let segments = scene::segments(&map.segments, stamp);
                let gone: Vec<TapId> = self
                    .latest
                    .taps
                    .keys()
                    .filter(|tap| !held.contains(*tap))
                    .cloned()
                    .collect();
                for stored in &new {
                    self.log_tap(stored);
                }
                if !gone.is_empty() {
                    let deletions = gone
                        .iter()
                        .map(|tap| foxglove::messages::SceneEntityDeletion {
                            timestamp: Some(scene::timestamp(stamp)),
                            r#type: foxglove::messages::scene_entity_deletion::Type::MatchingId
                                as i32,
                            id: format!("tap/{tap}"),
                        })
                        .collect();
                    self.channels.taps.log_with_time(
                        &SceneUpdate {
                            deletions,
                            entities: Vec::new(),
                        },
                        stamp,
                    );
                    for tap in gone {
                        self.latest.taps.remove(&tap);
                    }
                }
                if !segments.entities.is_empty() {
                    self.channels.segments.log_with_time(&segments, stamp);
                }
            }
        }
    }

    fn log_tap(&mut self, stored: &tapmap_schemas::StoredObservation) {
        let tap = stored.observation.tap_id().clone();
        if self.latest.taps.contains_key(&tap) {
            return;
        }
        let marker = scene::tap_marker(stored, self.clock_ns);
        self.channels.taps.log_with_time(&marker, self.clock_ns);
        self.latest.taps.insert(tap.clone(), marker);
        if !self.clips_logged.contains(&tap) {
            self.clips_missing.entry(tap).or_insert(CLIP_FETCH_TRIES);
        }
    }

    /// Asks the mapper for the clips of taps whose clip never came live (it was sent before
    /// this service started, or while it restarted).
    async fn fetch_missing_clips(&mut self) {
        let waiting: Vec<TapId> = self.clips_missing.keys().cloned().collect();
        for tap in waiting {
            let key = self.keys.audio_clean(&tap);
            match typed::get::<CleanClip>(&self.session, &key, Duration::from_secs(2)).await {
                Ok(clip) => self.take_clip(&clip),
                Err(err) => {
                    let tries = self.clips_missing.entry(tap.clone()).or_insert(1);
                    *tries = tries.saturating_sub(1);
                    if *tries == 0 {
                        tracing::warn!("tap {tap} has no clip to record: {err}");
                        self.clips_missing.remove(&tap);
                    }
                }
            }
        }
    }

    /// Sends `topic`'s latest state to one late subscriber.
    fn replay(&self, sink: SinkId, topic: &str) {
        let to = Some(sink);
        match topic {
            TOPIC_MAP => {
                if let Some(grid) = &self.latest.grid {
                    self.channels.map.log_to_sink(grid, to);
                }
            }
            TOPIC_TF => {
                if let Some(tf) = &self.latest.tf {
                    self.channels.tf.log_to_sink(tf, to);
                }
            }
            TOPIC_PLAN => {
                if let Some(plan) = &self.latest.plan {
                    self.channels.plan.log_to_sink(plan, to);
                }
            }
            TOPIC_PROGRESS => {
                if let Some(json) = &self.latest.progress {
                    self.channels.progress.log_to_sink(json, to);
                }
            }
            TOPIC_TAPS => {
                let entities = self
                    .latest
                    .taps
                    .values()
                    .flat_map(|update| update.entities.iter().cloned())
                    .collect::<Vec<_>>();
                if !entities.is_empty() {
                    let all = SceneUpdate {
                        deletions: Vec::new(),
                        entities,
                    };
                    self.channels.taps.log_to_sink(&all, to);
                }
            }
            TOPIC_SEGMENTS => {
                let segments = scene::segments(&self.follower.map().segments, self.clock_ns);
                if !segments.entities.is_empty() {
                    self.channels.segments.log_to_sink(&segments, to);
                }
            }
            _ => {}
        }
    }

    /// Runs until `shutdown` fires or the session closes.
    pub async fn follow(
        &mut self,
        status: Option<&StatusReporter>,
        shutdown: &CancellationToken,
    ) -> Result<(), FoxgloveError> {
        let mut clip_fetch = tapmap_runtime::ticker(CLIP_FETCH_EVERY);
        let mut report = tapmap_runtime::ticker(Duration::from_secs(5));
        loop {
            tokio::select! {
                _ = shutdown.cancelled() => break,
                event = self.follower.event() => {
                    let Some(event) = event else { break };
                    if let Some(change) = self.follower.handle(event).await {
                        self.take_map(Some(&change));
                    }
                }
                Some(received) = self.grids.recv() => self.take_grid(received.message),
                Some(received) = self.poses.recv() => self.take_pose(&received.message),
                Some(received) = self.scans.recv() => self.take_scan(&received.message),
                Some(received) = self.progress.recv() => self.take_progress(&received.message),
                Some(received) = self.clips.recv() => self.take_clip(&received.message),
                Some((sink, topic)) = self.replays.recv() => self.replay(sink, &topic),
                _ = clip_fetch.tick() => {
                    if !self.clips_missing.is_empty() {
                        self.fetch_missing_clips().await;
                    }
                }
                _ = report.tick() => {
                    let Some(status) = status else { continue };
                    status.set_counter("taps", self.latest.taps.len() as u64);
                    status.set_counter("clips", self.clips_logged.len() as u64);
                    if let Some(server) = &self.server {
                        status.set_counter("clients", server.client_count() as u64);
                    }
                    status.publish().await;
                }
                else => break,
            }
        }
        Ok(())
    }

    /// Logs the grid the period held back, closes the MCAP file (its summary and index) and
    /// stops the server.
    pub async fn finish(mut self) -> Result<(), FoxgloveError> {
        if let Some(grid) = self.pending_grid.take() {
            self.log_grid(&grid);
        }
        let mut result = Ok(());
        if let Some(handle) = self.mcap.take() {
            if let Err(err) = handle.close() {
                result = Err(FoxgloveError::Mcap {
                    path: self.mcap_path.clone().unwrap_or_default(),
                    reason: err.to_string(),
                });
            }
        }
        if let Some(server) = self.server.take() {
            server.stop().wait().await;
        }
        result
    }
}
