//! tapmap's messages as Foxglove's schemas: pure functions, one per channel.
//!
//! Frames are REP-103 as everywhere in tapmap: `map` (the SLAM frame) and `base_link` (the
//! robot), z up; everything tapmap draws lies in the z = 0 plane.

use foxglove::messages::{
    line_primitive, packed_element_field::NumericType, Color, CubePrimitive, FrameTransform,
    FrameTransforms, Grid, KeyValuePair, LaserScan as FoxgloveScan, LinePrimitive,
    PackedElementField, Point3, Pose, Quaternion, RawAudio, SceneEntity, SceneUpdate,
    SpherePrimitive, TextPrimitive, Timestamp, Vector2, Vector3,
};
use tapmap_schemas::{
    CleanClip, FusedSegment, LaserScan, Material, MissionProgress, OccupancyGrid, Point2, Pose2D,
    RobotPose, StoredObservation,
};

/// The map frame's name.
pub const MAP_FRAME: &str = "map";
/// The robot's frame.
pub const ROBOT_FRAME: &str = "base_link";

/// Nanoseconds on the robot's clock as a Foxglove timestamp (saturating at 2106).
pub fn timestamp(stamp_ns: u64) -> Timestamp {
    let sec = u32::try_from(stamp_ns / 1_000_000_000).unwrap_or(u32::MAX);
    Timestamp::new(sec, (stamp_ns % 1_000_000_000) as u32)
}

fn yaw_quaternion(yaw_rad: f64) -> Quaternion {
    let half = yaw_rad / 2.0;
    Quaternion {
        x: 0.0,
        y: 0.0,
        z: half.sin(),
        w: half.cos(),
    }
}

fn pose(pose: &Pose2D) -> Pose {
    Pose {
        position: Some(Vector3 {
            x: pose.x_m,
            y: pose.y_m,
            z: 0.0,
        }),
        orientation: Some(yaw_quaternion(pose.yaw_rad)),
    }
}

fn at(point: &Point2, z: f64) -> Pose {
    Pose {
        position: Some(Vector3 {
            x: point.x_m,
            y: point.y_m,
            z,
        }),
        orientation: Some(yaw_quaternion(0.0)),
    }
}

fn point3(point: &Point2) -> Point3 {
    Point3 {
        x: point.x_m,
        y: point.y_m,
        z: 0.0,
    }
}

fn rgb(rgb: [u8; 3], alpha: f64) -> Color {
    Color {
        r: f64::from(rgb[0]) / 255.0,
        g: f64::from(rgb[1]) / 255.0,
        b: f64::from(rgb[2]) / 255.0,
        a: alpha,
    }
}

/// The paper's colour of a class (the empty tap in grey, as on the operator page).
pub fn material_color(material: Material) -> Color {
    rgb(material.color_rgb(), 1.0)
}

fn metadata(pairs: &[(&str, String)]) -> Vec<KeyValuePair> {
    pairs
        .iter()
        .map(|(key, value)| KeyValuePair {
            key: (*key).to_string(),
            value: value.clone(),
        })
        .collect()
}

/// The occupancy grid as a Foxglove grid with one `int8` field, `occupancy`, holding
/// nav_msgs/OccupancyGrid's values (-1 unknown, 0–100 percent occupied): colour it with a
/// colour map in the 3D panel (the shipped layout does).
pub fn grid(grid: &OccupancyGrid) -> Grid {
    Grid {
        timestamp: Some(timestamp(grid.stamp_ns)),
        frame_id: MAP_FRAME.to_string(),
        pose: Some(pose(&grid.origin)),
        column_count: grid.width,
        cell_size: Some(Vector2 {
            x: f64::from(grid.resolution_m),
            y: f64::from(grid.resolution_m),
        }),
        row_stride: grid.width,
        cell_stride: 1,
        fields: vec![PackedElementField {
            name: "occupancy".to_string(),
            offset: 0,
            r#type: NumericType::Int8 as i32,
        }],
        data: foxglove::bytes::Bytes::copy_from_slice(grid.cell_bytes()),
    }
}

/// `map` → `base_link`: where the robot believes it is.
pub fn robot_transform(pose_now: &RobotPose) -> FrameTransforms {
    let p = &pose_now.map_from_base_link;
    FrameTransforms {
        transforms: vec![FrameTransform {
            timestamp: Some(timestamp(pose_now.stamp_ns)),
            parent_frame_id: MAP_FRAME.to_string(),
            child_frame_id: ROBOT_FRAME.to_string(),
            translation: Some(Vector3 {
                x: p.x_m,
                y: p.y_m,
                z: 0.0,
            }),
            rotation: Some(yaw_quaternion(p.yaw_rad)),
        }],
    }
}

/// One LiDAR sweep in `base_link`.
pub fn scan(scan: &LaserScan) -> FoxgloveScan {
    let count = scan.ranges_m.len();
    let start = f64::from(scan.angle_min_rad);
    let end = start + f64::from(scan.angle_increment_rad) * count.saturating_sub(1) as f64;
    FoxgloveScan {
        timestamp: Some(timestamp(scan.stamp_ns)),
        frame_id: ROBOT_FRAME.to_string(),
        pose: Some(pose(&Pose2D::default())),
        start_angle: start,
        end_angle: end,
        ranges: scan.ranges_m.iter().map(|&r| f64::from(r)).collect(),
        intensities: Vec::new(),
    }
}

/// The entity id of a tap's marker: its tap id, so a resend replaces rather than duplicates.
pub fn tap_entity_id(stored: &StoredObservation) -> String {
    format!("tap/{}", stored.observation.tap_id())
}

/// One tap: a sphere in its class's colour at the tap point, the label and probability above
/// it, and what the classifier heard as metadata.
pub fn tap_marker(stored: &StoredObservation, stamp_ns: u64) -> SceneUpdate {
    let o = &stored.observation;
    let c = &o.context;
    let probability = o.probability(o.label);
    let color = material_color(o.label);
    let mut pairs = vec![
        ("tap_id", o.tap_id().to_string()),
        ("seq", stored.seq.to_string()),
        ("label", o.label.name().to_string()),
        ("probability", format!("{probability:.4}")),
        ("model_id", o.model_id.clone()),
        ("robot_x_m", format!("{:.3}", c.map_from_base_link.x_m)),
        ("robot_y_m", format!("{:.3}", c.map_from_base_link.y_m)),
        ("tap_yaw_rad", format!("{:.4}", c.tap_yaw_rad)),
    ];
    if let Some(truth) = c.ground_truth {
        pairs.push(("ground_truth", truth.name().to_string()));
    }
    if let Some(segment) = c.segment {
        pairs.push(("segment_id", segment.segment_id.to_string()));
    }
    SceneUpdate {
        deletions: Vec::new(),
        entities: vec![SceneEntity {
            timestamp: Some(timestamp(stamp_ns)),
            frame_id: MAP_FRAME.to_string(),
            id: tap_entity_id(stored),
            lifetime: None,
            frame_locked: false,
            metadata: metadata(&pairs),
            spheres: vec![SpherePrimitive {
                pose: Some(at(&c.tap_point, 0.0)),
                size: Some(Vector3 {
                    x: 0.15,
                    y: 0.15,
                    z: 0.15,
                }),
                color: Some(color),
            }],
            texts: vec![TextPrimitive {
                pose: Some(at(&c.tap_point, 0.25)),
                billboard: true,
                font_size: 12.0,
                scale_invariant: true,
                color: Some(color),
                text: format!("{} {:.0}%", o.label.name(), probability * 100.0),
            }],
            ..Default::default()
        }],
    }
}

fn along(segment: &FusedSegment, distance_m: f64) -> Point3 {
    point3(&segment.point_at(distance_m))
}

/// The fused segments: each one an entity (`segment/<id>`) whose spans are lines in their
/// material's colour, the segment itself a thin grey line under them.
pub fn segments(segments: &[FusedSegment], stamp_ns: u64) -> SceneUpdate {
    let entities = segments
        .iter()
        .map(|segment| {
            let mut lines = vec![LinePrimitive {
                r#type: line_primitive::Type::LineStrip as i32,
                pose: Some(at(&Point2::default(), 0.0)),
                thickness: 2.0,
                scale_invariant: true,
                points: vec![point3(&segment.start), point3(&segment.end)],
                color: Some(Color {
                    r: 0.5,
                    g: 0.5,
                    b: 0.5,
                    a: 0.6,
                }),
                ..Default::default()
            }];
            lines.extend(segment.spans.iter().map(|span| LinePrimitive {
                r#type: line_primitive::Type::LineStrip as i32,
                pose: Some(at(&Point2::default(), 0.01)),
                thickness: 0.08,
                scale_invariant: false,
                points: vec![along(segment, span.from_m), along(segment, span.to_m)],
                color: Some(material_color(span.material)),
                ..Default::default()
            }));
            let (label, confidence) = segment
                .dominant()
                .map_or(("none".to_string(), String::new()), |(m, c)| {
                    (m.name().to_string(), format!("{c:.3}"))
                });
            SceneEntity {
                timestamp: Some(timestamp(stamp_ns)),
                frame_id: MAP_FRAME.to_string(),
                id: format!("segment/{}", segment.segment_id),
                metadata: metadata(&[
                    ("segment_id", segment.segment_id.to_string()),
                    ("label", label),
                    ("confidence", confidence),
                    ("spans", segment.spans.len().to_string()),
                ]),
                lines,
                ..Default::default()
            }
        })
        .collect();
    SceneUpdate {
        deletions: Vec::new(),
        entities,
    }
}

fn spheres(points: &[Point2], size_m: f64, color: &Color) -> Vec<SpherePrimitive> {
    points
        .iter()
        .map(|p| SpherePrimitive {
            pose: Some(at(p, 0.0)),
            size: Some(Vector3 {
                x: size_m,
                y: size_m,
                z: size_m,
            }),
            color: Some(*color),
        })
        .collect()
}

/// The executor's plan as it stands: `tour` (the tap points still to visit, in order, and the
/// frontier goal), `frontiers` (every frontier left) and `unreachable` (tap points no approach
/// reaches). Each entity is sent whole every time, so an emptied list clears its drawing.
pub fn plan(progress: &MissionProgress) -> SceneUpdate {
    let stamp = Some(timestamp(progress.stamp_ns));
    let tour_color = Color {
        r: 0.1,
        g: 0.7,
        b: 0.9,
        a: 0.9,
    };
    let frontier_color = Color {
        r: 0.95,
        g: 0.6,
        b: 0.1,
        a: 0.8,
    };
    let mut tour = SceneEntity {
        timestamp: stamp,
        frame_id: MAP_FRAME.to_string(),
        id: "tour".to_string(),
        metadata: metadata(&[("tap_points_left", progress.tour_left.len().to_string())]),
        spheres: spheres(&progress.tour_left, 0.08, &tour_color),
        ..Default::default()
    };
    if progress.tour_left.len() > 1 {
        tour.lines.push(LinePrimitive {
            r#type: line_primitive::Type::LineStrip as i32,
            pose: Some(at(&Point2::default(), 0.0)),
            thickness: 2.0,
            scale_invariant: true,
            points: progress.tour_left.iter().map(point3).collect(),
            color: Some(tour_color),
            ..Default::default()
        });
    }
    if let Some(goal) = &progress.frontier_goal {
        tour.cubes.push(CubePrimitive {
            pose: Some(at(goal, 0.0)),
            size: Some(Vector3 {
                x: 0.25,
                y: 0.25,
                z: 0.25,
            }),
            color: Some(frontier_color),
        });
    }
    let frontiers = SceneEntity {
        timestamp: stamp,
        frame_id: MAP_FRAME.to_string(),
        id: "frontiers".to_string(),
        metadata: metadata(&[("frontiers_left", progress.frontiers_left.len().to_string())]),
        spheres: spheres(&progress.frontiers_left, 0.15, &frontier_color),
        ..Default::default()
    };
    let unreachable = SceneEntity {
        timestamp: stamp,
        frame_id: MAP_FRAME.to_string(),
        id: "unreachable".to_string(),
        metadata: metadata(&[(
            "tap_points_unreachable",
            progress.tap_points_unreachable.len().to_string(),
        )]),
        cubes: progress
            .tap_points_unreachable
            .iter()
            .map(|p| CubePrimitive {
                pose: Some(at(p, 0.0)),
                size: Some(Vector3 {
                    x: 0.1,
                    y: 0.1,
                    z: 0.1,
                }),
                color: Some(Color {
                    r: 0.4,
                    g: 0.4,
                    b: 0.4,
                    a: 0.8,
                }),
            })
            .collect(),
        ..Default::default()
    };
    SceneUpdate {
        deletions: Vec::new(),
        entities: vec![tour, frontiers, unreachable],
    }
}

/// A tap's clean (denoised) clip as 16-bit PCM, mono.
pub fn audio(clip: &CleanClip, stamp_ns: u64) -> RawAudio {
    let samples = clip.samples.to_f32();
    let mut data = Vec::with_capacity(samples.len() * 2);
    for sample in samples {
        // NaN becomes 0; the rest is clipped to full scale.
        let value = (sample.clamp(-1.0, 1.0) * f32::from(i16::MAX)) as i16;
        data.extend_from_slice(&value.to_le_bytes());
    }
    RawAudio {
        timestamp: Some(timestamp(stamp_ns)),
        data: data.into(),
        format: "pcm-s16".to_string(),
        sample_rate: clip.sample_rate_hz,
        number_of_channels: 1,
    }
}

#[cfg(test)]
mod tests {
    use tapmap_schemas::{MaterialMap, MaterialObservation, MaterialSpan, TapContext, TapId};

    use super::*;

    fn observation(tap: &str, label: Material) -> StoredObservation {
        let mut probabilities = vec![0.0; Material::COUNT];
        probabilities[label.paper_index().unwrap()] = 0.9;
        StoredObservation {
            seq: 4,
            observation: MaterialObservation {
                stamp_ns: 7,
                context: TapContext {
                    tap_id: TapId::new(tap).unwrap(),
                    tap_point: Point2::new(1.5, -2.0),
                    tap_yaw_rad: 0.5,
                    map_from_base_link: Pose2D::new(1.0, -1.6, 0.5),
                    segment: None,
                    ground_truth: Some(Material::Glass),
                },
                classes: Material::ALL.to_vec(),
                probabilities,
                label,
                model_id: "m".into(),
            },
        }
    }

    #[test]
    fn a_timestamp_keeps_every_nanosecond() {
        let t = timestamp(12_345_678_901);
        assert_eq!((t.sec(), t.nsec()), (12, 345_678_901));
        assert_eq!(timestamp(u64::MAX).sec(), u32::MAX);
    }

    #[test]
    fn the_grid_keeps_the_rows_and_the_origin() {
        let cells = vec![0i8, 100, -1, 50, 0, 0];
        let g = OccupancyGrid::new(
            3_000_000_000,
            0.05,
            3,
            2,
            Pose2D::new(-1.0, 2.0, 0.0),
            cells,
        )
        .unwrap();
        let out = grid(&g);
        assert_eq!(out.column_count, 3);
        assert_eq!(out.row_stride, 3);
        assert_eq!(out.data.len(), 6);
        assert_eq!(out.data[1] as i8, 100);
        assert_eq!(out.data[2] as i8, -1);
        let position = out.pose.unwrap().position.unwrap();
        assert_eq!((position.x, position.y), (-1.0, 2.0));
        assert_eq!(out.timestamp.unwrap().sec(), 3);
    }

    #[test]
    fn a_tap_is_one_entity_in_its_class_colour_with_what_was_heard() {
        let stored = observation("t-0001", Material::Wood);
        let update = tap_marker(&stored, 9);
        assert_eq!(update.entities.len(), 1);
        let entity = &update.entities[0];
        assert_eq!(entity.id, "tap/t-0001");
        assert_eq!(entity.frame_id, MAP_FRAME);
        assert_eq!(
            entity.spheres[0].color,
            Some(material_color(Material::Wood))
        );
        assert!(entity.texts[0].text.starts_with("wood 90%"));
        let get = |key: &str| {
            entity
                .metadata
                .iter()
                .find(|p| p.key == key)
                .map(|p| p.value.clone())
        };
        assert_eq!(get("label").as_deref(), Some("wood"));
        assert_eq!(get("ground_truth").as_deref(), Some("glass"));
        assert_eq!(get("seq").as_deref(), Some("4"));
    }

    #[test]
    fn spans_are_drawn_where_they_lie_along_their_segment() {
        let segment = FusedSegment {
            segment_id: 3,
            start: Point2::new(0.0, 0.0),
            end: Point2::new(4.0, 0.0),
            spans: vec![MaterialSpan {
                from_m: 1.0,
                to_m: 3.0,
                material: Material::Metal,
                confidence: 0.8,
                taps: 2,
            }],
        };
        let update = segments(&[segment], 0);
        let lines = &update.entities[0].lines;
        assert_eq!(lines.len(), 2, "the segment and its one span");
        assert_eq!(lines[1].points[0].x, 1.0);
        assert_eq!(lines[1].points[1].x, 3.0);
        assert_eq!(lines[1].color, Some(material_color(Material::Metal)));
        let _ = MaterialMap::default();
    }

    #[test]
    fn an_emptied_plan_still_sends_its_entities_so_the_drawing_clears() {
        let progress = MissionProgress {
            stamp_ns: 0,
            phase: tapmap_schemas::MissionPhase::Complete,
            counters: Default::default(),
            taps_done: 0,
            taps_left: 0,
            exploration_complete: true,
            detail: String::new(),
            tour_left: Vec::new(),
            frontier_goal: None,
            frontiers_left: Vec::new(),
            tap_points_unreachable: Vec::new(),
        };
        let update = plan(&progress);
        let ids: Vec<&str> = update.entities.iter().map(|e| e.id.as_str()).collect();
        assert_eq!(ids, ["tour", "frontiers", "unreachable"]);
        assert!(update
            .entities
            .iter()
            .all(|e| e.spheres.is_empty() && e.lines.is_empty() && e.cubes.is_empty()));
    }

    #[test]
    fn audio_is_full_scale_16_bit_and_survives_nan() {
        let clip = CleanClip {
            stamp_ns: 0,
            context: observation("t-0002", Material::Metal).observation.context,
            sample_rate_hz: 22_050,
            samples: tapmap_schemas::Samples::from_f32(&[0.0, 1.0, -2.0, f32::NAN]),
            noise_reduction_db: 0.0,
        };
        let out = audio(&clip, 5);
        let values: Vec<i16> = out
            .data
            .chunks(2)
            .map(|b| i16::from_le_bytes([b[0], b[1]]))
            .collect();
        assert_eq!(values, [0, i16::MAX, -i16::MAX, 0]);
        assert_eq!(out.format, "pcm-s16");
        assert_eq!(out.sample_rate, 22_050);
    }
}
