//! The wire format: golden bytes, round trips, and every way decode must refuse input.

use proptest::prelude::*;
use tapmap_schemas::*;

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn bytes(hex: &str) -> Vec<u8> {
    (0..hex.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&hex[i..i + 2], 16).unwrap())
        .collect()
}

fn sample_context() -> TapContext {
    TapContext {
        tap_id: TapId::new("m1-0003").unwrap(),
        tap_point: Point2::new(1.5, -0.25),
        tap_yaw_rad: 1.0,
        map_from_base_link: Pose2D::new(1.5, -0.75, 1.0),
        segment: Some(SegmentRef {
            segment_id: 7,
            start: Point2::new(0.0, 0.0),
            end: Point2::new(2.0, 0.0),
        }),
        ground_truth: Some(Material::Wood),
    }
}

fn sample_observation() -> MaterialObservation {
    MaterialObservation {
        stamp_ns: 42,
        context: sample_context(),
        classes: Material::ALL.to_vec(),
        probabilities: vec![0.0, 0.75, 0.0, 0.125, 0.0, 0.0, 0.125, 0.0],
        label: Material::Wood,
        model_id: "cnn-1".into(),
    }
}

fn sample_plan_request() -> PlanRequest {
    PlanRequest {
        map_from_base_link: Pose2D::new(1.5, -0.75, 1.0),
        params: PlanParams {
            tap_segment_ends: true,
            ..PlanParams::default()
        },
        blacklist: vec![Point2::new(0.5, 0.0)],
    }
}

fn sample_grid() -> OccupancyGrid {
    OccupancyGrid::new(
        5,
        0.05,
        3,
        2,
        Pose2D::new(-1.0, 2.0, 0.0),
        vec![-1, 0, 100, 50, 0, -1],
    )
    .unwrap()
}

/// A wire change must be deliberate: these bytes may only change together with WIRE_VERSION.
#[test]
fn golden_bytes() {
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        ("grid", encode(&sample_grid()), GOLDEN_GRID),
        (
            "observation",
            encode(&sample_observation()),
            GOLDEN_OBSERVATION,
        ),
        (
            "nav status",
            encode(&NavStatus {
                goal_id: 300,
                stamp_ns: 1,
                state: NavState::Aborted,
                detail: "blocked".into(),
            }),
            GOLDEN_NAV_STATUS,
        ),
        (
            "raw clip",
            encode(&RawClip {
                stamp_ns: 9,
                context: sample_context(),
                sample_rate_hz: 22_050,
                front: Samples::from_f32(&[0.5, -1.0]),
                rear: Samples::from_f32(&[0.0, 0.25]),
            }),
            GOLDEN_RAW_CLIP,
        ),
        (
            "ack",
            encode(&ObservationAck {
                tap_id: TapId::new("t1").unwrap(),
                seq: 128,
                duplicate: true,
            }),
            GOLDEN_ACK,
        ),
        (
            "plan request",
            encode(&sample_plan_request()),
            GOLDEN_PLAN_REQUEST,
        ),
    ];
    let mut failures = Vec::new();
    for (name, bytes, golden) in cases {
        if hex(&bytes) != golden {
            failures.push(format!("{name}: got {}", hex(&bytes)));
        }
    }
    assert!(
        failures.is_empty(),
        "wire bytes changed:\n{}",
        failures.join("\n")
    );
}

/// Version 2's bytes of the same messages (before observations named their classes): still read,
/// and read as the same messages.
#[test]
fn version_2_bytes_still_read() {
    assert_eq!(
        decode::<OccupancyGrid>(&bytes(V2_GRID)).unwrap(),
        sample_grid()
    );
    assert_eq!(
        decode::<MaterialObservation>(&bytes(V2_OBSERVATION)).unwrap(),
        sample_observation()
    );
    assert_eq!(
        decode::<NavStatus>(&bytes(V2_NAV_STATUS)).unwrap(),
        decode::<NavStatus>(&bytes(GOLDEN_NAV_STATUS)).unwrap()
    );
    let clip = decode::<RawClip>(&bytes(V2_RAW_CLIP)).unwrap();
    assert_eq!(clip.context.ground_truth, Some(Material::Wood));
    assert_eq!(clip, decode::<RawClip>(&bytes(GOLDEN_RAW_CLIP)).unwrap());
    assert_eq!(
        decode::<ObservationAck>(&bytes(V2_ACK)).unwrap(),
        decode::<ObservationAck>(&bytes(GOLDEN_ACK)).unwrap()
    );
    // A version-2 map and update (as an old mapper stored and sent them) read with the paper's
    // eight classes.
    let mut v2_map = vec![2u8, MessageKind::MaterialMap as u8, 5, 1, 5];
    v2_map.extend_from_slice(&bytes(V2_OBSERVATION)[2..]);
    v2_map.push(0);
    let map = decode::<MaterialMap>(&v2_map).unwrap();
    assert_eq!(map.seq, 5);
    assert_eq!(map.observations[0].observation, sample_observation());
    let mut v2_update = vec![2u8, MessageKind::MaterialMapUpdate as u8, 5];
    v2_update.extend_from_slice(&bytes(V2_OBSERVATION)[2..]);
    v2_update.push(0);
    let update = decode::<MaterialMapUpdate>(&v2_update).unwrap();
    assert_eq!(update.observation.classes, Material::ALL.to_vec());
    // Version 2 with this version's layout is refused, not misread.
    let mut mixed = encode(&sample_observation());
    mixed[0] = 2;
    assert!(decode::<MaterialObservation>(&mixed).is_err());
}

/// Version 3's bytes (classes by name, plans without `tap_segment_ends`): still read, as the
/// same messages; its plans read as the paper's uniform taps.
#[test]
fn version_3_bytes_still_read() {
    assert_eq!(
        decode::<OccupancyGrid>(&bytes(V3_GRID)).unwrap(),
        sample_grid()
    );
    assert_eq!(
        decode::<MaterialObservation>(&bytes(V3_OBSERVATION)).unwrap(),
        sample_observation()
    );
    assert_eq!(
        decode::<RawClip>(&bytes(V3_RAW_CLIP)).unwrap(),
        decode::<RawClip>(&bytes(GOLDEN_RAW_CLIP)).unwrap()
    );
    for (v3, now) in [(V3_NAV_STATUS, GOLDEN_NAV_STATUS), (V3_ACK, GOLDEN_ACK)] {
        assert_eq!(bytes(v3)[1..], bytes(now)[1..]);
    }
    // A version-3 plan request: this version's bytes less the last field of its parameters.
    let mut request = sample_plan_request();
    request.params.tap_segment_ends = false;
    let mut v3_request = encode(&request);
    v3_request[0] = 3;
    let params_end = v3_request.len() - 1 - 16 - 1;
    assert_eq!(v3_request.remove(params_end), 0, "the flag's byte");
    assert_eq!(decode::<PlanRequest>(&v3_request).unwrap(), request);
    // A version-3 plan, as an older planner answers.
    let plan = TapPlan {
        map_stamp_ns: 3,
        params: request.params,
        taps: vec![PlannedTap {
            tap_point: Point2::new(1.0, 0.0),
            tap_yaw_rad: -1.5,
            approach: Pose2D::new(1.0, 0.35, -1.5),
            segment: SegmentRef {
                segment_id: 2,
                start: Point2::new(0.0, 0.0),
                end: Point2::new(2.0, 0.0),
            },
        }],
        tour: vec![0],
        tour_length_m: 0.0,
        frontier_goal: None,
        exploration_complete: true,
        frontiers_left: vec![],
    };
    let mut v3_plan = encode(&plan);
    v3_plan[0] = 3;
    // map_stamp_ns (1 byte), then the parameters: 5 f64, 2 varints of one byte, the flag.
    let flag_at = 2 + 1 + 5 * 8 + 2;
    assert_eq!(v3_plan.remove(flag_at), 0, "the flag's byte");
    assert_eq!(decode::<TapPlan>(&v3_plan).unwrap(), plan);
    // This version's layout under version 3's number is refused, not misread.
    let mut mixed = encode(&sample_plan_request());
    mixed[0] = 3;
    assert!(decode::<PlanRequest>(&mixed).is_err());
}

#[test]
fn observations_of_a_model_with_its_own_classes_round_trip() {
    let ceramic = Material::named("ceramic").unwrap();
    let marble = Material::named("marble").unwrap();
    let observation = MaterialObservation {
        stamp_ns: 5,
        context: sample_context(),
        classes: vec![ceramic, marble, Material::Wood],
        probabilities: vec![0.7, 0.2, 0.1],
        label: ceramic,
        model_id: "custom".into(),
    };
    let back = decode::<MaterialObservation>(&encode(&observation)).unwrap();
    assert_eq!(back, observation);
    assert_eq!(back.label.name(), "ceramic");
    assert!((back.probability(marble) - 0.2).abs() < 1e-6);
    assert_eq!(back.probability(Material::Metal), 0.0);
    // The label must be one of the classes; classes are listed once.
    let mut bad = observation.clone();
    bad.label = Material::Glass;
    assert!(matches!(
        decode::<MaterialObservation>(&encode(&bad)),
        Err(DecodeError::Invalid { .. })
    ));
    let mut twice = observation.clone();
    twice.classes[1] = ceramic;
    assert!(decode::<MaterialObservation>(&encode(&twice)).is_err());
    // Colours: the paper's palette, and a stable one of its own for another class.
    assert_eq!(Material::Metal.color_rgb(), [135, 206, 235]);
    assert_eq!(
        ceramic.color_rgb(),
        [54, 217, 96],
        "a class's colour must not change between versions: exports and pages rely on it"
    );
    assert_ne!(ceramic.color_rgb(), marble.color_rgb());
    // Hues spread out: twenty names take at least ten clearly different colours.
    let mut hues: Vec<[u8; 3]> = (0..20)
        .map(|k| Material::named(&format!("class{k}")).unwrap().color_rgb())
        .collect();
    hues.sort();
    hues.dedup_by(|a, b| a.iter().zip(b.iter()).all(|(x, y)| x.abs_diff(*y) < 24));
    assert!(hues.len() >= 10, "{hues:?}");
    // Names: the paper's eight in any case, others as given; nonsense refused.
    assert_eq!(Material::named("Metal").unwrap(), Material::Metal);
    assert!(Material::named("").is_err());
    assert!(Material::named(" tile").is_err());
    assert!(Material::named(&"x".repeat(65)).is_err());
    // The map counts and lists them after the paper's eight.
    let mut map = MaterialMap::default();
    assert!(map.apply(&MaterialMapUpdate {
        seq: 1,
        observation,
        segments: vec![],
    }));
    let counts = map.counts();
    assert_eq!(counts.len(), Material::COUNT + 1);
    assert_eq!(counts[Material::COUNT], (ceramic, 1));
    let classes = map.classes();
    assert_eq!(&classes[Material::COUNT..], &[ceramic, marble]);
    let json = map.to_json();
    assert_eq!(json["counts"]["ceramic"], 1);
    assert_eq!(json["observations"][0]["label"], "ceramic");
    assert!(json["observations"][0]["probabilities"]["marble"].is_number());
}

const V2_GRID: &str =
    "020105cdcc4c3d0302000000000000f0bf0000000000000040000000000000000006ff00643200ff";
const V2_OBSERVATION: &str =
    "02092a076d312d30303033000000000000f83f000000000000d0bf000000000000f03f000000000000f83f000000000000e8bf000000000000f03f01070000000000000000000000000000000000000000000000400000000000000000010108000000000000403f000000000000003e00000000000000000000003e000000000105636e6e2d31";
const V2_NAV_STATUS: &str = "0204ac02010307626c6f636b6564";
const V2_RAW_CLIP: &str =
    "020709076d312d30303033000000000000f83f000000000000d0bf000000000000f03f000000000000f83f000000000000e8bf000000000000f03f010700000000000000000000000000000000000000000000004000000000000000000101a2ac01080000003f000080bf08000000000000803e";
const V2_ACK: &str = "020a027431800101";

const V3_GRID: &str =
    "030105cdcc4c3d0302000000000000f0bf0000000000000040000000000000000006ff00643200ff";
const V3_OBSERVATION: &str =
    "03092a076d312d30303033000000000000f83f000000000000d0bf000000000000f03f000000000000f83f000000000000e8bf000000000000f03f010700000000000000000000000000000000000000000000004000000000000000000104776f6f6408056d6574616c04776f6f6405676c61737307706c61737469630963617264626f61726408636f6e63726574650477616c6c05656d70747908000000000000403f000000000000003e00000000000000000000003e0000000004776f6f6405636e6e2d31";
const V3_NAV_STATUS: &str = "0304ac02010307626c6f636b6564";
const V3_RAW_CLIP: &str =
    "030709076d312d30303033000000000000f83f000000000000d0bf000000000000f03f000000000000f83f000000000000e8bf000000000000f03f010700000000000000000000000000000000000000000000004000000000000000000104776f6f64a2ac01080000003f000080bf08000000000000803e";
const V3_ACK: &str = "030a027431800101";

const GOLDEN_GRID: &str =
    "040105cdcc4c3d0302000000000000f0bf0000000000000040000000000000000006ff00643200ff";
const GOLDEN_OBSERVATION: &str =
    "04092a076d312d30303033000000000000f83f000000000000d0bf000000000000f03f000000000000f83f000000000000e8bf000000000000f03f010700000000000000000000000000000000000000000000004000000000000000000104776f6f6408056d6574616c04776f6f6405676c61737307706c61737469630963617264626f61726408636f6e63726574650477616c6c05656d70747908000000000000403f000000000000003e00000000000000000000003e0000000004776f6f6405636e6e2d31";
const GOLDEN_NAV_STATUS: &str = "0404ac02010307626c6f636b6564";
const GOLDEN_RAW_CLIP: &str =
    "040709076d312d30303033000000000000f83f000000000000d0bf000000000000f03f000000000000f83f000000000000e8bf000000000000f03f010700000000000000000000000000000000000000000000004000000000000000000104776f6f64a2ac01080000003f000080bf08000000000000803e";
const GOLDEN_ACK: &str = "040a027431800101";
const GOLDEN_PLAN_REQUEST: &str =
    "040d000000000000f83f000000000000e8bf000000000000f03f000000000000f03f197b14ae47e17a843f9a9999999999c93f03666666666666d63f9a9999999999c93f0101000000000000e03f0000000000000000";

#[test]
fn envelope_starts_with_version_and_kind() {
    let bytes = encode(&sample_grid());
    assert_eq!(bytes[0], WIRE_VERSION);
    assert_eq!(bytes[1], MessageKind::OccupancyGrid as u8);
}

#[test]
fn every_truncation_is_an_error_not_a_panic() {
    let bytes = encode(&sample_observation());
    for len in 0..bytes.len() {
        let result = decode::<MaterialObservation>(&bytes[..len]);
        assert!(
            result.is_err(),
            "decoded from {len} of {} bytes",
            bytes.len()
        );
    }
    assert!(matches!(
        decode::<MaterialObservation>(&bytes[..bytes.len() - 1]),
        Err(DecodeError::Truncated(_))
    ));
    assert!(matches!(
        decode::<MaterialObservation>(&[]),
        Err(DecodeError::Truncated(_))
    ));
}

#[test]
fn trailing_bytes_are_refused() {
    let mut bytes = encode(&sample_grid());
    bytes.push(0);
    assert_eq!(
        decode::<OccupancyGrid>(&bytes),
        Err(DecodeError::TrailingBytes {
            kind: MessageKind::OccupancyGrid,
            count: 1
        })
    );
}

#[test]
fn other_versions_are_refused() {
    let mut bytes = encode(&sample_grid());
    bytes[0] = WIRE_VERSION + 1;
    assert_eq!(
        decode::<OccupancyGrid>(&bytes),
        Err(DecodeError::UnknownVersion {
            found: WIRE_VERSION + 1
        })
    );
    bytes[0] = OLDEST_READABLE_WIRE_VERSION - 1;
    assert!(matches!(
        decode::<OccupancyGrid>(&bytes),
        Err(DecodeError::UnknownVersion { .. })
    ));
}

#[test]
fn the_wrong_kind_is_refused() {
    let bytes = encode(&sample_grid());
    assert_eq!(
        decode::<MaterialMap>(&bytes),
        Err(DecodeError::WrongKind {
            expected: MessageKind::MaterialMap,
            found: MessageKind::OccupancyGrid
        })
    );
    let mut bytes = bytes;
    bytes[1] = 250;
    assert_eq!(
        decode::<OccupancyGrid>(&bytes),
        Err(DecodeError::UnknownKind { found: 250 })
    );
}

#[test]
fn parsed_but_invalid_messages_are_refused() {
    // A grid whose cell count does not match its size: edit width in a valid encoding.
    let mut grid = sample_grid();
    grid.width = 4;
    assert!(matches!(
        decode::<OccupancyGrid>(&encode(&grid)),
        Err(DecodeError::Invalid { .. })
    ));
    // Probabilities of the wrong length.
    let mut observation = sample_observation();
    observation.probabilities.pop();
    assert!(matches!(
        decode::<MaterialObservation>(&encode(&observation)),
        Err(DecodeError::Invalid { .. })
    ));
    // A non-finite pose.
    let pose = RobotPose {
        stamp_ns: 0,
        map_from_base_link: Pose2D::new(f64::NAN, 0.0, 0.0),
    };
    assert!(decode::<RobotPose>(&encode(&pose)).is_err());
    // Clips whose channels are out of sync.
    let clip = RawClip {
        stamp_ns: 0,
        context: sample_context(),
        sample_rate_hz: 22_050,
        front: Samples::from_f32(&[0.0; 3]),
        rear: Samples::from_f32(&[0.0; 2]),
    };
    assert!(decode::<RawClip>(&encode(&clip)).is_err());
}

#[test]
fn out_of_range_cells_are_refused() {
    assert!(OccupancyGrid::new(0, 0.05, 1, 1, Pose2D::default(), vec![101]).is_err());
    assert!(OccupancyGrid::new(0, 0.05, 1, 1, Pose2D::default(), vec![-2]).is_err());
    assert!(OccupancyGrid::new(0, 0.0, 1, 1, Pose2D::default(), vec![0]).is_err());
}

#[test]
fn material_map_applies_updates_in_order_and_reports_gaps() {
    let mut map = MaterialMap::default();
    let update = |seq| MaterialMapUpdate {
        seq,
        observation: sample_observation(),
        segments: vec![],
    };
    assert!(map.apply(&update(1)));
    assert!(
        map.apply(&update(1)),
        "a repeated update is ignored, not a gap"
    );
    assert_eq!(map.observations.len(), 1);
    assert!(!map.apply(&update(3)), "a gap must be reported");
    assert_eq!(map.seq, 1);
    assert!(map.apply(&update(2)));
    assert_eq!(map.count_of(Material::Wood), 2);
    assert_eq!(
        map.counts()[Material::Wood.paper_index().unwrap()],
        (Material::Wood, 2)
    );
}

fn arb_pose() -> impl Strategy<Value = Pose2D> {
    (-1e4f64..1e4, -1e4f64..1e4, -3.2f64..3.2).prop_map(|(x, y, yaw)| Pose2D::new(x, y, yaw))
}

fn arb_material() -> impl Strategy<Value = Material> {
    (0usize..Material::COUNT).prop_map(|i| Material::ALL[i])
}

fn arb_context() -> impl Strategy<Value = TapContext> {
    (
        "[a-z0-9_.-]{1,64}",
        arb_pose(),
        arb_pose(),
        proptest::option::of((any::<u64>(), arb_pose(), arb_pose())),
        proptest::option::of(arb_material()),
    )
        .prop_filter("not a dot name", |(id, ..)| id != "." && id != "..")
        .prop_map(|(id, point, robot, segment, truth)| TapContext {
            tap_id: TapId::new(id).unwrap(),
            tap_point: point.position(),
            tap_yaw_rad: point.yaw_rad,
            map_from_base_link: robot,
            segment: segment.map(|(segment_id, a, b)| SegmentRef {
                segment_id,
                start: a.position(),
                end: b.position(),
            }),
            ground_truth: truth,
        })
}

proptest! {
    #[test]
    fn grids_round_trip(
        width in 0u32..40,
        height in 0u32..40,
        seed in any::<u64>(),
        stamp in any::<u64>(),
        origin in arb_pose(),
    ) {
        let cells: Vec<i8> = (0..width as u64 * height as u64)
            .map(|i| ((i.wrapping_mul(seed | 1) >> 3) % 102) as i8 - 1)
            .collect();
        let grid = OccupancyGrid::new(stamp, 0.05, width, height, origin, cells).unwrap();
        prop_assert_eq!(decode::<OccupancyGrid>(&encode(&grid)).unwrap(), grid);
    }

    #[test]
    fn observations_round_trip(
        context in arb_context(),
        probs in proptest::collection::vec(0.0f32..=1.0, Material::COUNT),
        label in arb_material(),
        stamp in any::<u64>(),
        model in "[ -~]{0,40}",
    ) {
        let observation = MaterialObservation {
            stamp_ns: stamp, context, classes: Material::ALL.to_vec(), probabilities: probs, label, model_id: model,
        };
        prop_assert_eq!(decode::<MaterialObservation>(&encode(&observation)).unwrap(), observation);
    }

    #[test]
    fn clips_round_trip(context in arb_context(), samples in proptest::collection::vec(-1.0f32..1.0, 0..300)) {
        let clip = RawClip {
            stamp_ns: 1,
            context,
            sample_rate_hz: 22_050,
            front: Samples::from_f32(&samples),
            rear: Samples::from_f32(&samples),
        };
        let back = decode::<RawClip>(&encode(&clip)).unwrap();
        prop_assert_eq!(back.front.to_f32(), samples);
        prop_assert_eq!(back, clip);
    }

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..200)) {
        let _ = decode::<OccupancyGrid>(&bytes);
        let _ = decode::<MaterialObservation>(&bytes);
        let _ = decode::<MaterialMap>(&bytes);
        let _ = decode::<TapPlan>(&bytes);
        let _ = decode::<ServiceStatus>(&bytes);
    }

    #[test]
    fn corrupted_encodings_never_panic(context in arb_context(), flip in any::<usize>(), value in any::<u8>()) {
        let observation = MaterialObservation {
            stamp_ns: 3, context, classes: Material::ALL.to_vec(), probabilities: vec![0.125; 8], label: Material::Metal, model_id: "m".into(),
        };
        let mut bytes = encode(&observation);
        let at = flip % bytes.len();
        bytes[at] = value;
        let _ = decode::<MaterialObservation>(&bytes);
    }
}

#[test]
fn sim_and_mission_messages_round_trip_and_are_checked() {
    let scan = LaserScan {
        stamp_ns: 9,
        angle_min_rad: -std::f32::consts::PI,
        angle_increment_rad: std::f32::consts::FRAC_PI_2,
        range_min_m: 0.05,
        range_max_m: 8.0,
        ranges_m: vec![1.0, f32::INFINITY, 2.5, 0.5],
    };
    assert_eq!(decode::<LaserScan>(&encode(&scan)).unwrap(), scan);
    // Beam 2 points straight ahead.
    assert_eq!(scan.range_ahead(0.1), Some(2.5));
    // Beam 3 (0.5 m to the left) ends nearest to a point 0.6 m left and 0.1 m ahead; none ends
    // within 0.2 m of a point 1 m to the right (beam 1 has no return).
    let (bearing, range) = scan.return_nearest((0.1, 0.6), 0.2).unwrap();
    assert!((bearing - std::f32::consts::FRAC_PI_2).abs() < 1e-6 && range == 0.5);
    assert_eq!(scan.return_nearest((0.0, -1.0), 0.2), None);
    let bad = LaserScan {
        range_max_m: 0.0,
        ..scan.clone()
    };
    assert!(matches!(
        decode::<LaserScan>(&encode(&bad)),
        Err(DecodeError::Invalid { .. })
    ));

    let contact = TapContact {
        stamp_ns: 3,
        tap_id: TapId::new("m1-12_34").unwrap(),
        hit: Some(ContactHit {
            material: Material::Wood,
            object: "door".into(),
            size: 1.4,
            position: 0.5,
            depth_m: 0.007,
        }),
        true_map_from_base_link: Pose2D::new(1.0, 2.0, 0.5),
    };
    assert_eq!(decode::<TapContact>(&encode(&contact)).unwrap(), contact);
    let mut bad = contact.clone();
    if let Some(hit) = bad.hit.as_mut() {
        hit.position = 2.0;
    }
    assert!(decode::<TapContact>(&encode(&bad)).is_err());

    let progress = MissionProgress {
        stamp_ns: 1,
        phase: MissionPhase::Tapping,
        counters: MissionCounters {
            rounds: 2,
            taps_retried: 1,
            frontiers_visited: 1,
            ..MissionCounters::default()
        },
        taps_done: 3,
        taps_left: 4,
        exploration_complete: false,
        detail: "tap point".into(),
        tour_left: vec![Point2::new(1.0, 2.0), Point2::new(3.0, 4.0)],
        frontier_goal: None,
        frontiers_left: Vec::new(),
        tap_points_unreachable: Vec::new(),
    };
    assert_eq!(
        decode::<MissionProgress>(&encode(&progress)).unwrap(),
        progress
    );
    // A progress report is not a sim state.
    assert!(matches!(
        decode::<SimState>(&encode(&progress)),
        Err(DecodeError::WrongKind { .. })
    ));
}

/// MissionProgress holds its counters as one `MissionCounters`, but goes on the wire (and to
/// JSON, for the operator page) flat, byte for byte as it did before.
#[test]
fn mission_progress_keeps_its_flat_layout() {
    let progress = MissionProgress {
        stamp_ns: 5,
        phase: MissionPhase::Exploring,
        counters: MissionCounters {
            rounds: 1,
            taps_skipped: 4,
            taps_retried: 5,
            taps_bisected: 6,
            nav_failures: 7,
            frontiers_visited: 8,
            frontiers_blacklisted: 9,
        },
        taps_done: 2,
        taps_left: 3,
        exploration_complete: false,
        detail: "d".into(),
        tour_left: vec![Point2::new(1.0, 2.0)],
        frontier_goal: Some(Point2::new(3.0, 4.0)),
        frontiers_left: vec![Point2::new(5.0, 6.0)],
        tap_points_unreachable: Vec::new(),
    };
    assert_eq!(
        hex(&encode(&progress)),
        "0413050201020304050607080900016401000000000000f03f000000000000004001000000000000084000\
         00000000001040010000000000001440000000000000184000"
    );
    let json = serde_json::to_value(&progress).unwrap();
    assert_eq!(json["round"], 1);
    assert_eq!(json["taps_skipped"], 4);
    assert_eq!(json["frontiers_blacklisted"], 9);
    assert!(json.get("counters").is_none());
}

/// Found by `fuzz/run.sh` (target `wire`): a tap plan whose γ is NaN decoded as valid.
#[test]
fn fuzz_regression_a_plan_with_a_nan_gamma_is_refused() {
    let crash: [u8; 62] = [
        // the fuzzer's input and one byte more
        2, 14, 0, 0, 8, 255, 255, 255, 255, 255, 255, 255, 255, 255, 0, 0, 0, 2, 4, 0, 2, 9, 42, 2,
        9, 42, 7, 109, 49, 45, 48, 48, 48, 51, 0, 0, 0, 0, 0, 0, 255, 42, 255, 255, 255, 255, 191,
        0, 0, 0, 0, 0, 0, 240, 63, 0, 0, 0, 0, 0, 0, 0,
    ];
    // The fuzzer's 61 bytes decode whole, and are refused for the NaN.
    match decode::<TapPlan>(&crash[..61]) {
        Err(DecodeError::Invalid { source, .. }) => {
            assert!(source.to_string().contains("gamma_m"), "{source}")
        }
        other => panic!("{other:?}"),
    }
}
