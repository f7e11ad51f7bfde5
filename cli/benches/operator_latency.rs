//! Tap → marker latency at a remote operator: from the classifier handing an observation to the
//! mapper on the robot, to the map update arriving at an operator's session that is a client of
//! the base station's router (robot router ← base-station router ← operator, with the shipped
//! logins and access rules of deploy/zenoh/, on loopback). The recording window (1 s of audio)
//! and the classifier's own time are outside it. The baseline, measured in the same run, is a
//! plain publish of a message of the same size over the same two hops: the difference is what
//! the mapper adds (the SQLite commit, fusion, the update).
//!
//! `cargo bench -p tapmap --bench operator_latency` (prints its figures; `-- N` sets the taps)

use std::time::Duration;

#[path = "topology/mod.rs"]
mod topology;

use tapmap_mapper_client::send_observation;
use tapmap_runtime::{
    typed::{TypedPublisher, TypedSubscriber},
    RetryPolicy,
};
use tapmap_schemas::{encode, Keys, MaterialMapUpdate};
use tokio::time::Instant;
use topology::{observation, summary};

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    let taps: usize = std::env::args()
        .skip(1)
        .find_map(|a| a.parse().ok())
        .unwrap_or(200);
    // Kept to the end: it holds the routers.
    let hops = topology::open().await;
    let (robot, operator) = (hops.robot.clone(), hops.operator.clone());

    let keys = Keys::new("robot1").expect("keys");
    let mapper = topology::start_mapper(&robot, &keys);
    let shutdown = mapper.shutdown.clone();
    let updates = TypedSubscriber::<MaterialMapUpdate>::declare(&operator, &keys.material_map())
        .await
        .expect("operator subscribes");

    // Warm up until the operator hears the mapper (the subscription has crossed both routers).
    let policy = RetryPolicy::default();
    let n = topology::warm_up(&robot, &keys, &updates, &shutdown).await;

    // Baseline: a plain publish of a map update's size over the same hops.
    let sample_update = encode(&MaterialMapUpdate {
        seq: 1,
        observation: observation(0),
        segments: vec![],
    });
    let probe_key = format!("{}/bench/probe", keys.all().trim_end_matches("/**"));
    let probe_sub = TypedSubscriber::<MaterialMapUpdate>::declare(&operator, &probe_key)
        .await
        .expect("probe subscriber");
    let probe_pub = TypedPublisher::<MaterialMapUpdate>::declare(&robot, &probe_key)
        .await
        .expect("probe publisher");
    let mut baseline = Vec::new();
    let mut warmed = false;
    for i in 0..taps + 20 {
        let message = MaterialMapUpdate {
            seq: i as u64 + 1,
            observation: observation(i),
            segments: vec![],
        };
        let start = Instant::now();
        probe_pub.put(&message).await.expect("probe put");
        match tokio::time::timeout(Duration::from_secs(2), probe_sub.recv()).await {
            Ok(Some(_)) => {
                if warmed {
                    baseline.push(start.elapsed());
                }
                warmed = warmed || i >= 20;
            }
            // Before the first arrives, the subscription may still be crossing the routers.
            _ if warmed => println!("probe {i} lost"),
            _ => {}
        }
    }

    // Tap → marker: the observation delivered to the mapper until its update is at the operator.
    let mut to_operator = Vec::new();
    let mut to_ack = Vec::new();
    for i in 0..taps {
        let observation = observation(n + i);
        let tap_id = observation.tap_id().clone();
        let start = Instant::now();
        let sent = send_observation(&robot, &keys, &observation, policy, &shutdown);
        let heard = async {
            loop {
                match updates.recv().await {
                    Some(update) if update.message.observation.tap_id() == &tap_id => {
                        return start.elapsed()
                    }
                    Some(_) => continue,
                    None => panic!("operator session closed"),
                }
            }
        };
        let (ack, heard) = tokio::join!(
            async {
                sent.await.expect("observation stored");
                start.elapsed()
            },
            tokio::time::timeout(Duration::from_secs(5), heard)
        );
        to_ack.push(ack);
        to_operator.push(heard.expect("the operator hears every tap"));
    }

    println!(
        "operator latency over robot router → base-station router → operator client \
         ({taps} taps, {} bytes per update)",
        sample_update.len()
    );
    let base = summary("baseline: plain publish, same hops", baseline);
    summary("mapper ack at the classifier (stored)", to_ack);
    let tap = summary("tap → marker at the operator", to_operator);
    println!(
        "ratio tap → marker / baseline (medians): {:.1}×",
        tap / base
    );
    shutdown.cancel();
    let _ = mapper.task.await;
}
