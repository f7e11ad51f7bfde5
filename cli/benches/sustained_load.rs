//! Sustained load through the deployment's three hops (robot router ← base-station router ←
//! operator client, with the shipped logins and access rules, on loopback): a SIDE × SIDE
//! occupancy grid published on the robot once a second (the mapper stores it; the operator
//! subscribes to it) and taps at RATE a second delivered to the mapper (each retried until
//! stored), whose map updates the operator follows, for SECONDS.
//!
//! It prints what was lost (grids and taps, at the operator and in the mapper's database), the
//! latency percentiles (grid publish → operator, tap → stored, tap → operator's update) and this
//! process's resident memory each minute: both routers, the mapper and the operator all live in
//! it. Memory is flat when the last minute's figure is within the bound printed beside it.
//!
//! `cargo bench -p tapmap --bench sustained_load -- [SECONDS] [SIDE] [RATE]` (600 4000 10)

use std::{
    collections::HashMap,
    sync::{Arc, Mutex},
    time::Duration,
};

#[path = "topology/mod.rs"]
mod topology;

use tapmap_mapper_client::{fetch_map, send_observation};
use tapmap_runtime::{
    typed::{TypedPublisher, TypedSubscriber},
    wall_clock_ns, RetryPolicy,
};
use tapmap_schemas::{Keys, MaterialMapUpdate, OccupancyGrid, Pose2D};
use tokio::time::Instant;
use topology::{observation, summary};

/// Resident memory of this process (MiB), from /proc.
fn rss_mib() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find_map(|line| line.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        .map_or(f64::NAN, |kib| kib / 1024.0)
}

/// A SIDE × SIDE grid with free rooms and walls, stamped now.
fn grid(side: u32, round: u64) -> OccupancyGrid {
    let cells: Vec<i8> = (0..side as usize * side as usize)
        .map(|i| {
            let (x, y) = (i % side as usize, i / side as usize);
            match (x % 97, y % 89) {
                (0, _) | (_, 0) => 100,
                _ if (x + y + round as usize).is_multiple_of(1013) => -1,
                _ => 0,
            }
        })
        .collect();
    OccupancyGrid::new(
        wall_clock_ns(),
        0.05,
        side,
        side,
        Pose2D::new(-10.0, -10.0, 0.0),
        cells,
    )
    .expect("grid")
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    let numbers: Vec<u64> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let seconds = numbers.first().copied().unwrap_or(600);
    let side = numbers.get(1).copied().unwrap_or(4000) as u32;
    let rate = numbers.get(2).copied().unwrap_or(10).max(1);
    // Kept to the end: it holds the routers.
    let hops = topology::open().await;
    let (robot, operator) = (hops.robot.clone(), hops.operator.clone());
    let keys = Keys::new("robot1").expect("keys");
    let mapper = topology::start_mapper(&robot, &keys);
    let shutdown = mapper.shutdown.clone();
    let updates = TypedSubscriber::<MaterialMapUpdate>::declare(&operator, &keys.material_map())
        .await
        .expect("operator follows the map");
    let grids = TypedSubscriber::<OccupancyGrid>::declare(&operator, &keys.occupancy())
        .await
        .expect("operator subscribes to the grid");
    let grid_publisher = TypedPublisher::<OccupancyGrid>::declare(&robot, &keys.occupancy())
        .await
        .expect("grid publisher");

    // Warm up until both subscriptions have crossed the routers.
    let policy = RetryPolicy::default();
    let warm_taps = topology::warm_up(&robot, &keys, &updates, &shutdown).await;
    loop {
        grid_publisher
            .put(&grid(64, 0))
            .await
            .expect("warm-up grid");
        if tokio::time::timeout(Duration::from_millis(500), grids.recv())
            .await
            .is_ok()
        {
            break;
        }
    }
    while tokio::time::timeout(Duration::from_millis(300), grids.recv())
        .await
        .is_ok()
    {}
    println!(
        "sustained load: {seconds} s, a {side} x {side} grid each second, {rate} taps a second, \
         robot router → base-station router → operator client"
    );

    let sent_at: Arc<Mutex<HashMap<String, Instant>>> = Arc::default();
    let heard = tokio::spawn({
        let sent_at = Arc::clone(&sent_at);
        async move {
            let mut latencies = Vec::new();
            while let Some(update) = updates.recv().await {
                let id = update.message.observation.tap_id().as_str().to_string();
                let sent = sent_at
                    .lock()
                    .unwrap_or_else(|p| p.into_inner())
                    .remove(&id);
                if let Some(sent) = sent {
                    latencies.push(sent.elapsed());
                }
            }
            latencies
        }
    });
    let grids_heard = tokio::spawn(async move {
        let mut latencies = Vec::new();
        let mut last_stamp = 0;
        let mut out_of_order = 0u64;
        while let Some(received) = grids.recv().await {
            let stamp = received.message.stamp_ns;
            latencies.push(Duration::from_nanos(wall_clock_ns().saturating_sub(stamp)));
            if stamp <= last_stamp {
                out_of_order += 1;
            }
            last_stamp = stamp;
        }
        (latencies, out_of_order)
    });

    let start = Instant::now();
    let end = start + Duration::from_secs(seconds);
    let mut grid_tick = tokio::time::interval(Duration::from_secs(1));
    let mut tap_tick = tokio::time::interval(Duration::from_micros(1_000_000 / rate));
    let mut memory_tick = tokio::time::interval(Duration::from_secs(60));
    let mut acks = Vec::new();
    let mut grids_sent = 0u64;
    let mut taps_sent = 0usize;
    let mut memory = vec![(0u64, rss_mib())];
    println!("t {:>4} s  RSS {:>7.1} MiB", 0, memory[0].1);
    memory_tick.tick().await;
    while Instant::now() < end {
        tokio::select! {
            _ = grid_tick.tick() => {
                let grid = grid(side, grids_sent);
                grid_publisher.put(&grid).await.expect("grid publish");
                grids_sent += 1;
            }
            _ = tap_tick.tick() => {
                let observation = observation(warm_taps + taps_sent);
                taps_sent += 1;
                let (robot, keys, shutdown) = (robot.clone(), keys.clone(), shutdown.clone());
                sent_at
                    .lock()
                    .unwrap_or_else(|p| p.into_inner())
                    .insert(observation.tap_id().as_str().to_string(), Instant::now());
                acks.push(tokio::spawn(async move {
                    let sent = Instant::now();
                    send_observation(&robot, &keys, &observation, policy, &shutdown)
                        .await
                        .map(|_| sent.elapsed())
                }));
            }
            _ = memory_tick.tick() => {
                let t = start.elapsed().as_secs();
                memory.push((t, rss_mib()));
                println!("t {t:>4} s  RSS {:>7.1} MiB", rss_mib());
            }
        }
    }
    let mut to_ack = Vec::new();
    let mut unacked = 0;
    for ack in acks {
        match tokio::time::timeout(Duration::from_secs(30), ack).await {
            Ok(Ok(Ok(latency))) => to_ack.push(latency),
            _ => unacked += 1,
        }
    }
    // Whatever is still on its way gets a few seconds, then the operator's side is closed.
    let settle = Instant::now();
    while settle.elapsed() < Duration::from_secs(10)
        && !sent_at.lock().unwrap_or_else(|p| p.into_inner()).is_empty()
    {
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    tokio::time::sleep(Duration::from_secs(2)).await;
    let stored = fetch_map(&operator, &keys, Duration::from_secs(60))
        .await
        .map(|map| map.observations.len())
        .unwrap_or(0);
    drop(hops);
    operator.close().await.ok();
    let to_operator = heard.await.unwrap_or_default();
    let (grid_latency, out_of_order) = grids_heard.await.unwrap_or_default();
    let final_rss = rss_mib();
    memory.push((start.elapsed().as_secs(), final_rss));

    println!(
        "grids: {grids_sent} published, {} at the operator ({} lost, {out_of_order} out of order)",
        grid_latency.len(),
        grids_sent as i64 - grid_latency.len() as i64
    );
    println!(
        "taps: {taps_sent} sent, {} stored and acknowledged ({unacked} not), {} updates at the \
         operator ({} lost); the mapper holds {stored} observations ({} expected)",
        to_ack.len(),
        to_operator.len(),
        taps_sent - to_operator.len().min(taps_sent),
        taps_sent + warm_taps
    );
    summary("grid publish → operator", grid_latency);
    summary("tap → stored (mapper's ack)", to_ack);
    summary("tap → update at the operator", to_operator);
    let first_minute = memory
        .iter()
        .find(|(t, _)| *t >= 60)
        .map_or(memory[0].1, |(_, rss)| *rss);
    let peak = memory.iter().map(|(_, rss)| *rss).fold(0.0, f64::max);
    println!(
        "RSS: {first_minute:.1} MiB after the first minute, peak {peak:.1} MiB, {final_rss:.1} MiB \
         at the end: end / first minute {:.2}× (flat: ≤ 1.25×)",
        final_rss / first_minute
    );
    shutdown.cancel();
    let _ = mapper.task.await;
}
