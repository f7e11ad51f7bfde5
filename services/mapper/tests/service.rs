//! The mapper in-process, over two Zenoh sessions on loopback.

use std::time::Duration;

use tapmap_mapper::MapperArgs;
use tapmap_mapper_client::{
    fetch_map, fetch_observation, send_observation, MapChange, MapFollower,
};
use tapmap_runtime::{
    testing::{loopback_client, loopback_router},
    typed::{self, TypedPublisher},
    CancellationToken, RetryPolicy, RuntimeError, Session,
};
use tapmap_schemas::*;

const WAIT: Duration = Duration::from_secs(20);

fn observation(n: u32, x: f64, label: Material) -> MaterialObservation {
    let mut probabilities = vec![0.0f32; Material::COUNT];
    probabilities[label.paper_index().unwrap()] = 0.9;
    probabilities[Material::Empty.paper_index().unwrap()] = 0.1;
    MaterialObservation {
        stamp_ns: n as u64,
        context: TapContext {
            tap_id: TapId::new(format!("tap-{n:04}")).unwrap(),
            tap_point: Point2::new(x, 0.0),
            tap_yaw_rad: -std::f64::consts::FRAC_PI_2,
            map_from_base_link: Pose2D::new(x, 0.4, -std::f64::consts::FRAC_PI_2),
            segment: Some(SegmentRef {
                segment_id: 1,
                start: Point2::new(0.0, 0.0),
                end: Point2::new(5.0, 0.0),
            }),
            ground_truth: Some(label),
        },
        classes: Material::ALL.to_vec(),
        probabilities,
        label,
        model_id: "test-model".into(),
    }
}

struct Running {
    shutdown: CancellationToken,
    task: tokio::task::JoinHandle<()>,
}

impl Running {
    async fn stop(self) {
        self.shutdown.cancel();
        tokio::time::timeout(WAIT, self.task)
            .await
            .expect("mapper did not stop")
            .unwrap();
    }
}

async fn start_mapper(session: &Session, keys: &Keys, db: std::path::PathBuf) -> Running {
    let shutdown = CancellationToken::new();
    let args = MapperArgs {
        grid_flush_ms: 50,
        ..MapperArgs::with_db(db)
    };
    let task = tokio::spawn({
        let (session, keys, shutdown) = (session.clone(), keys.clone(), shutdown.clone());
        async move {
            tapmap_mapper::run(session, keys, args, shutdown)
                .await
                .unwrap()
        }
    });
    // Ready once its liveliness token is visible.
    let key = keys.alive("mapper").unwrap();
    assert!(
        tapmap_runtime::testing::wait_until_alive(session, &key, WAIT).await,
        "mapper never became alive"
    );
    Running { shutdown, task }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn observations_are_stored_once_served_and_survive_a_restart() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("map.sqlite");
    let (router, endpoint) = loopback_router().await.unwrap();
    let client = loopback_client(&endpoint).await.unwrap();
    let keys = Keys::new("m1").unwrap();
    let mapper = start_mapper(&router, &keys, db.clone()).await;
    let shutdown = CancellationToken::new();
    let policy = RetryPolicy::default();

    let mut follower = MapFollower::start(&client, &keys, WAIT).await.unwrap();
    let first = observation(1, 1.0, Material::Wall);
    let ack = send_observation(&client, &keys, &first, policy, &shutdown)
        .await
        .unwrap();
    assert_eq!((ack.seq, ack.duplicate), (1, false));
    let retry = send_observation(&client, &keys, &first, policy, &shutdown)
        .await
        .unwrap();
    assert_eq!(
        (retry.seq, retry.duplicate),
        (1, true),
        "a retried observation is stored once"
    );
    for (n, x, label) in [(2, 2.0, Material::Wood), (3, 3.0, Material::Wood)] {
        send_observation(&client, &keys, &observation(n, x, label), policy, &shutdown)
            .await
            .unwrap();
    }
    let live = tokio::time::timeout(WAIT, async {
        loop {
            let map = follower.next().await.unwrap();
            if map.seq == 3 {
                return map.clone();
            }
        }
    })
    .await
    .unwrap();
    let served = fetch_map(&client, &keys, WAIT).await.unwrap();
    assert_eq!(live, served, "the live copy equals the served map");
    assert_eq!(served.observations.len(), 3);
    assert_eq!(served.segments.len(), 1);
    let spans: Vec<_> = served.segments[0]
        .spans
        .iter()
        .map(|s| s.material)
        .collect();
    assert_eq!(spans, vec![Material::Wall, Material::Wood]);

    // A query without a payload reads one stored observation back (what the executor does after
    // each tap, instead of fetching the whole map); a tap not stored is refused by name.
    let read = fetch_observation(&client, &keys, first.tap_id(), WAIT)
        .await
        .unwrap();
    assert_eq!(read, first);
    let unknown = fetch_observation(&client, &keys, &TapId::new("never").unwrap(), WAIT).await;
    match unknown {
        Err(RuntimeError::Refused { reason, .. }) => assert!(reason.contains("never"), "{reason}"),
        other => panic!("expected a refusal, got {other:?}"),
    }

    // A wrong key and garbage are refused, and the mapper keeps serving.
    let wrong = typed::query::<_, ObservationAck>(
        &client,
        &keys.observation(&TapId::new("other").unwrap()),
        Some(&first),
        WAIT,
    )
    .await;
    assert!(
        matches!(wrong, Err(RuntimeError::Refused { .. })),
        "{wrong:?}"
    );
    let garbage = client
        .get(keys.observation(&TapId::new("g").unwrap()))
        .payload(vec![9u8, 9, 9])
        .await
        .unwrap();
    let reply = garbage.recv_async().await.unwrap();
    assert!(reply.result().is_err());

    // The occupancy grid and clean audio are stored and served.
    let grid = OccupancyGrid::new(7, 0.05, 3, 1, Pose2D::default(), vec![0, 100, -1]).unwrap();
    let grids = TypedPublisher::declare(&client, &keys.occupancy())
        .await
        .unwrap();
    let clips = TypedPublisher::declare(&client, &keys.audio_clean_all().replace('*', "tap-0001"))
        .await
        .unwrap();
    let clip = CleanClip {
        stamp_ns: 1,
        context: first.context.clone(),
        sample_rate_hz: 22_050,
        samples: Samples::from_f32(&[0.1, -0.2, 0.3]),
        noise_reduction_db: 6.0,
    };
    tokio::time::timeout(WAIT, async {
        loop {
            grids.put(&grid).await.unwrap();
            clips.put(&clip).await.unwrap();
            let got_grid = typed::get::<OccupancyGrid>(&client, &keys.occupancy(), WAIT).await;
            let got_clip =
                typed::get::<CleanClip>(&client, &keys.audio_clean(first.tap_id()), WAIT).await;
            if let (Ok(g), Ok(c)) = (got_grid, got_clip) {
                if g == grid && c == clip {
                    return;
                }
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    })
    .await
    .expect("grid and clip never served");
    let missing = typed::get::<CleanClip>(
        &client,
        &keys.audio_clean(&TapId::new("none").unwrap()),
        WAIT,
    )
    .await;
    assert!(matches!(missing, Err(RuntimeError::Refused { .. })));

    // A restarted mapper serves exactly what it served before.
    mapper.stop().await;
    let mapper = start_mapper(&router, &keys, db.clone()).await;
    let after = fetch_map(&client, &keys, WAIT).await.unwrap();
    assert_eq!(after, served);
    let grid_after = typed::get::<OccupancyGrid>(&client, &keys.occupancy(), WAIT)
        .await
        .unwrap();
    assert_eq!(grid_after, grid);
    let next = send_observation(
        &client,
        &keys,
        &observation(4, 4.0, Material::Glass),
        policy,
        &shutdown,
    )
    .await
    .unwrap();
    assert_eq!(next.seq, 4, "sequence numbers continue across restarts");
    mapper.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_observation_sent_while_the_mapper_is_down_is_stored_when_it_is_back() {
    let dir = tempfile::tempdir().unwrap();
    let (router, endpoint) = loopback_router().await.unwrap();
    let client = loopback_client(&endpoint).await.unwrap();
    let keys = Keys::new("m2").unwrap();
    let shutdown = CancellationToken::new();
    let policy = RetryPolicy {
        attempt_timeout: Duration::from_millis(500),
        ..RetryPolicy::default()
    };
    let sending = tokio::spawn({
        let (client, keys, shutdown) = (client.clone(), keys.clone(), shutdown.clone());
        async move {
            send_observation(
                &client,
                &keys,
                &observation(1, 1.0, Material::Metal),
                policy,
                &shutdown,
            )
            .await
        }
    });
    tokio::time::sleep(Duration::from_millis(800)).await; // the sender is retrying against nobody
    assert!(!sending.is_finished());
    let mapper = start_mapper(&router, &keys, dir.path().join("m.sqlite")).await;
    let ack = tokio::time::timeout(WAIT, sending)
        .await
        .unwrap()
        .unwrap()
        .unwrap();
    assert_eq!(ack.seq, 1);
    assert_eq!(
        fetch_map(&client, &keys, WAIT)
            .await
            .unwrap()
            .observations
            .len(),
        1
    );
    mapper.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_follower_that_sees_a_gap_re_queries() {
    let dir = tempfile::tempdir().unwrap();
    let (router, endpoint) = loopback_router().await.unwrap();
    let client = loopback_client(&endpoint).await.unwrap();
    let keys = Keys::new("m3").unwrap();
    let mapper = start_mapper(&router, &keys, dir.path().join("m.sqlite")).await;
    let shutdown = CancellationToken::new();
    let policy = RetryPolicy::default();
    for n in 1..=3 {
        send_observation(
            &client,
            &keys,
            &observation(n, n as f64, Material::Concrete),
            policy,
            &shutdown,
        )
        .await
        .unwrap();
    }
    let mut follower = MapFollower::start(&client, &keys, WAIT).await.unwrap();
    assert_eq!(follower.map().seq, 3, "a late joiner gets everything");
    // An update far ahead (as if several were lost) forces a re-query of the whole map.
    let bogus = MaterialMapUpdate {
        seq: 10,
        observation: observation(99, 0.5, Material::Glass),
        segments: vec![],
    };
    let updates = TypedPublisher::declare(&client, &keys.material_map())
        .await
        .unwrap();
    updates.put(&bogus).await.unwrap();
    let map = tokio::time::timeout(WAIT, follower.next())
        .await
        .unwrap()
        .unwrap()
        .clone();
    assert_eq!(map.seq, 3);
    assert_eq!(follower.requeries(), 1);
    send_observation(
        &client,
        &keys,
        &observation(4, 4.0, Material::Concrete),
        policy,
        &shutdown,
    )
    .await
    .unwrap();
    let map = tokio::time::timeout(WAIT, follower.next())
        .await
        .unwrap()
        .unwrap()
        .clone();
    assert_eq!(map.seq, 4);
    assert_eq!(map, fetch_map(&client, &keys, WAIT).await.unwrap());
    mapper.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_follower_catches_up_when_the_mapper_comes_back_and_gets_each_update_as_a_delta() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("m.sqlite");
    let (router, endpoint) = loopback_router().await.unwrap();
    let client = loopback_client(&endpoint).await.unwrap();
    let keys = Keys::new("m4").unwrap();
    let shutdown = CancellationToken::new();
    let policy = RetryPolicy::default();

    // Two observations stored while nobody followed, then the mapper goes away.
    let mapper = start_mapper(&router, &keys, db.clone()).await;
    for n in 1..=2 {
        let observation = observation(n, n as f64, Material::Wood);
        send_observation(&client, &keys, &observation, policy, &shutdown)
            .await
            .unwrap();
    }
    mapper.stop().await;

    // A follower that starts with no mapper holds nothing; no update will ever tell it of the
    // two, only the mapper's token coming back.
    let alive = keys.alive("mapper").unwrap();
    let mut follower = MapFollower::start(&client, &keys, Duration::from_secs(2))
        .await
        .unwrap()
        .resync_when_alive(&alive)
        .await
        .unwrap();
    assert_eq!(follower.map().seq, 0);
    let mapper = start_mapper(&router, &keys, db).await;
    let change = tokio::time::timeout(WAIT, follower.next_change())
        .await
        .unwrap()
        .unwrap();
    assert_eq!(change, MapChange::Whole);
    assert_eq!(follower.map().seq, 2);

    // From then on each stored observation comes as its own update.
    let third = observation(3, 3.0, Material::Metal);
    send_observation(&client, &keys, &third, policy, &shutdown)
        .await
        .unwrap();
    let change = tokio::time::timeout(WAIT, follower.next_change())
        .await
        .unwrap()
        .unwrap();
    let MapChange::Update(update) = change else {
        panic!("expected the update, got {change:?}")
    };
    assert_eq!(update.seq, 3);
    assert_eq!(update.observation, third);
    assert_eq!(
        follower.map(),
        &fetch_map(&client, &keys, WAIT).await.unwrap()
    );
    mapper.stop().await;
}

/// A tmpfs of `size` at `path` (needs root, as CI has); None where mounting is not allowed.
fn small_filesystem(path: &std::path::Path, size: &str) -> Option<Unmount> {
    std::fs::create_dir_all(path).unwrap();
    let status = std::process::Command::new("mount")
        .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
        .arg(path)
        .status()
        .ok()?;
    status.success().then(|| Unmount(path.to_path_buf()))
}

struct Unmount(std::path::PathBuf);

impl Drop for Unmount {
    fn drop(&mut self) {
        let _ = std::process::Command::new("umount")
            .arg("-l")
            .arg(&self.0)
            .status();
    }
}

async fn mapper_state(client: &Session, keys: &Keys) -> Option<ServiceStatus> {
    typed::get::<ServiceStatus>(client, &keys.status("mapper").unwrap(), WAIT)
        .await
        .ok()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_full_disk_loses_nothing_and_the_status_says_why() {
    let dir = tempfile::tempdir().unwrap();
    let small = dir.path().join("small");
    let Some(_mounted) = small_filesystem(&small, "512k") else {
        eprintln!("skipped: cannot mount a tmpfs here (needs root, as CI has)");
        return;
    };
    let (router, endpoint) = loopback_router().await.unwrap();
    let client = loopback_client(&endpoint).await.unwrap();
    let keys = Keys::new("full").unwrap();
    let mapper = start_mapper(&router, &keys, small.join("m.sqlite")).await;
    let shutdown = CancellationToken::new();
    let policy = RetryPolicy {
        attempt_timeout: Duration::from_millis(400),
        ..RetryPolicy::default()
    };
    let first = send_observation(
        &client,
        &keys,
        &observation(1, 1.0, Material::Metal),
        policy,
        &shutdown,
    )
    .await
    .unwrap();
    assert_eq!(first.seq, 1);

    // Fill the disk to the last byte.
    let filler = small.join("filler");
    {
        use std::io::Write;
        let mut file = std::fs::File::create(&filler).unwrap();
        let block = vec![0u8; 4096];
        while file.write_all(&block).is_ok() {}
        let _ = file.sync_all();
    }
    let sending = tokio::spawn({
        let (client, keys, shutdown) = (client.clone(), keys.clone(), shutdown.clone());
        async move {
            let mut acks = Vec::new();
            for n in 2..=4 {
                let x = n as f64;
                acks.push(
                    send_observation(
                        &client,
                        &keys,
                        &observation(n, x, Material::Wood),
                        policy,
                        &shutdown,
                    )
                    .await,
                );
            }
            acks
        }
    });
    // The mapper says it cannot write, and why; nothing is acknowledged meanwhile.
    let deadline = tokio::time::Instant::now() + WAIT;
    let degraded = loop {
        match mapper_state(&client, &keys).await {
            Some(status) if status.state == ServiceState::Degraded => break status,
            _ if tokio::time::Instant::now() > deadline => panic!("the mapper never said Degraded"),
            _ => tokio::time::sleep(Duration::from_millis(100)).await,
        }
    };
    assert!(
        degraded.detail.contains("cannot write the database"),
        "{degraded:?}"
    );
    assert!(!sending.is_finished());

    // Space comes back: every observation is stored, once, in order.
    std::fs::remove_file(&filler).unwrap();
    let acks = tokio::time::timeout(WAIT, sending).await.unwrap().unwrap();
    let seqs: Vec<u64> = acks.into_iter().map(|ack| ack.unwrap().seq).collect();
    assert_eq!(seqs, vec![2, 3, 4]);
    let map = fetch_map(&client, &keys, WAIT).await.unwrap();
    assert_eq!(map.observations.len(), 4);
    let deadline = tokio::time::Instant::now() + WAIT;
    while mapper_state(&client, &keys).await.map(|s| s.state) != Some(ServiceState::Ready) {
        assert!(
            tokio::time::Instant::now() < deadline,
            "the mapper stayed Degraded"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    mapper.stop().await;
}

/// Waits until the mapper reports `state`, and gives its status.
async fn wait_for_state(client: &Session, keys: &Keys, state: ServiceState) -> ServiceStatus {
    let deadline = tokio::time::Instant::now() + WAIT;
    loop {
        match mapper_state(client, keys).await {
            Some(status) if status.state == state => return status,
            other => assert!(
                tokio::time::Instant::now() < deadline,
                "the mapper never said {state:?}; last: {other:?}"
            ),
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// One delivery attempt, no retry: what a sender gets while the mapper cannot store.
async fn one_attempt(
    client: &Session,
    keys: &Keys,
    observation: &MaterialObservation,
) -> Result<ObservationAck, RuntimeError> {
    typed::query::<MaterialObservation, ObservationAck>(
        client,
        &keys.observation(observation.tap_id()),
        Some(observation),
        Duration::from_millis(1500),
    )
    .await
}

/// Sends `observations` in the background, each retried until acknowledged.
fn send_in_background(
    client: &Session,
    keys: &Keys,
    observations: Vec<MaterialObservation>,
) -> tokio::task::JoinHandle<Vec<u64>> {
    let (client, keys) = (client.clone(), keys.clone());
    tokio::spawn(async move {
        let policy = RetryPolicy {
            attempt_timeout: Duration::from_millis(400),
            ..RetryPolicy::default()
        };
        let shutdown = CancellationToken::new();
        let mut seqs = Vec::new();
        for observation in &observations {
            let ack = send_observation(&client, &keys, observation, policy, &shutdown).await;
            seqs.push(ack.unwrap().seq);
        }
        seqs
    })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_file_that_is_not_a_database_is_kept_and_taps_wait_until_it_is_moved_aside() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("m.sqlite");
    // A file some other program wrote over the database.
    let damaged: Vec<u8> = (0..20_000u32).map(|i| (i * 31 % 251) as u8).collect();
    std::fs::write(&db, &damaged).unwrap();
    let (router, endpoint) = loopback_router().await.unwrap();
    let client = loopback_client(&endpoint).await.unwrap();
    let keys = Keys::new("damaged").unwrap();
    let mapper = start_mapper(&router, &keys, db.clone()).await;

    // It is alive and says why it stores nothing; an observation gets no acknowledgement.
    let degraded = wait_for_state(&client, &keys, ServiceState::Degraded).await;
    assert!(
        degraded.detail.contains("not a database") && degraded.detail.contains("m.sqlite"),
        "{degraded:?}"
    );
    let first = observation(1, 1.0, Material::Metal);
    assert!(one_attempt(&client, &keys, &first).await.is_err());
    let sending = send_in_background(
        &client,
        &keys,
        vec![first, observation(2, 2.0, Material::Glass)],
    );

    // A person moves the damaged file aside: a new database starts, every tap is stored once.
    let aside = dir.path().join("m.sqlite.damaged");
    std::fs::rename(&db, &aside).unwrap();
    let seqs = tokio::time::timeout(WAIT, sending).await.unwrap().unwrap();
    assert_eq!(seqs, vec![1, 2]);
    assert_eq!(
        fetch_map(&client, &keys, WAIT)
            .await
            .unwrap()
            .observations
            .len(),
        2
    );
    wait_for_state(&client, &keys, ServiceState::Ready).await;
    assert_eq!(
        std::fs::read(&aside).unwrap(),
        damaged,
        "the damaged file was touched"
    );
    mapper.stop().await;
}

/// `path` mounted again at `at`, read-only (needs root, as CI has); None where not allowed.
fn read_only_view(path: &std::path::Path, at: &std::path::Path) -> Option<Unmount> {
    std::fs::create_dir_all(at).unwrap();
    let bind = std::process::Command::new("mount")
        .arg("--bind")
        .arg(path)
        .arg(at)
        .status()
        .ok()?;
    if !bind.success() {
        return None;
    }
    let mounted = Unmount(at.to_path_buf());
    remount(at, "ro").then_some(mounted)
}

fn remount(at: &std::path::Path, mode: &str) -> bool {
    std::process::Command::new("mount")
        .args(["-o", &format!("remount,{mode},bind")])
        .arg(at)
        .status()
        .is_ok_and(|status| status.success())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_read_only_disk_is_said_and_taps_wait_until_it_is_writable_again() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let (router, endpoint) = loopback_router().await.unwrap();
    let client = loopback_client(&endpoint).await.unwrap();
    let keys = Keys::new("readonly").unwrap();
    // A first run stores one tap.
    let mapper = start_mapper(&router, &keys, data.join("m.sqlite")).await;
    let stored = send_in_background(&client, &keys, vec![observation(1, 1.0, Material::Wood)]);
    assert_eq!(
        tokio::time::timeout(WAIT, stored).await.unwrap().unwrap(),
        vec![1]
    );
    mapper.stop().await;

    let view = dir.path().join("view");
    let Some(_mounted) = read_only_view(&data, &view) else {
        eprintln!("skipped: cannot bind-mount read-only here (needs root, as CI has)");
        return;
    };
    let mapper = start_mapper(&router, &keys, view.join("m.sqlite")).await;
    let degraded = wait_for_state(&client, &keys, ServiceState::Degraded).await;
    assert!(degraded.detail.contains("m.sqlite"), "{degraded:?}");
    let second = observation(2, 2.0, Material::Metal);
    assert!(one_attempt(&client, &keys, &second).await.is_err());
    let sending = send_in_background(&client, &keys, vec![second]);

    // Writable again: the waiting tap is stored after the first, once.
    assert!(remount(&view, "rw"), "cannot remount the view writable");
    assert_eq!(
        tokio::time::timeout(WAIT, sending).await.unwrap().unwrap(),
        vec![2]
    );
    wait_for_state(&client, &keys, ServiceState::Ready).await;
    let map = fetch_map(&client, &keys, WAIT).await.unwrap();
    assert_eq!(map.observations.len(), 2);
    mapper.stop().await;
}
