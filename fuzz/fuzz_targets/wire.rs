//! Every message kind's decoder on the same bytes: none may panic, hang or allocate beyond
//! the input's size (libFuzzer's `-rss_limit_mb` and `-malloc_limit_mb` enforce the bound).
//! A message that decodes must survive a round trip (compared as bytes, so a NaN a message
//! allows compares equal to itself).
#![no_main]

use libfuzzer_sys::fuzz_target;
use tapmap_schemas::*;

fn check<M: Message>(bytes: &[u8]) {
    if let Ok(message) = decode::<M>(bytes) {
        let again = encode(&message);
        let round = decode::<M>(&again).expect("a re-encoded message decodes");
        assert_eq!(encode(&round), again);
    }
}

fuzz_target!(|bytes: &[u8]| {
    check::<OccupancyGrid>(bytes);
    check::<RobotPose>(bytes);
    check::<NavGoal>(bytes);
    check::<NavStatus>(bytes);
    check::<NavCancel>(bytes);
    check::<TapRequest>(bytes);
    check::<RawClip>(bytes);
    check::<CleanClip>(bytes);
    check::<MaterialObservation>(bytes);
    check::<ObservationAck>(bytes);
    check::<MaterialMap>(bytes);
    check::<MaterialMapUpdate>(bytes);
    check::<PlanRequest>(bytes);
    check::<TapPlan>(bytes);
    check::<ServiceStatus>(bytes);
    check::<LaserScan>(bytes);
    check::<TapContact>(bytes);
    check::<SimState>(bytes);
    check::<MissionProgress>(bytes);
});
