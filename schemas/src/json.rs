//! JSON views of messages whose serde form is awkward for a script: the material map as
//! `tapmap map get --json` prints it (names for classes, probabilities by class name, segments
//! with their dominant label). Other messages are JSON as serde names their fields
//! ([`Message::to_json`](crate::Message::to_json)).

use serde_json::{json, Map, Value};

use crate::{Material, MaterialMap};

/// The material map for scripts: `seq`, `counts`, `observations`, `segments`.
pub fn material_map_json(map: &MaterialMap) -> Value {
    let observations: Vec<Value> = map
        .observations
        .iter()
        .map(|stored| {
            let o = &stored.observation;
            let c = &o.context;
            let probabilities: Map<String, Value> = o
                .class_probabilities()
                .map(|(m, p)| (m.name().to_string(), json!(p)))
                .collect();
            json!({
                "seq": stored.seq,
                "tap_id": o.tap_id().as_str(),
                "label": o.label.name(),
                "x": c.tap_point.x_m,
                "y": c.tap_point.y_m,
                "yaw": c.tap_yaw_rad,
                "robot_pose": [c.map_from_base_link.x_m, c.map_from_base_link.y_m, c.map_from_base_link.yaw_rad],
                "ground_truth": c.ground_truth.map(|m| m.name()),
                "segment_id": c.segment.map(|s| s.segment_id),
                "probabilities": probabilities,
                "model_id": o.model_id,
                "stamp_ns": o.stamp_ns,
            })
        })
        .collect();
    let segments: Vec<Value> = map
        .segments
        .iter()
        .map(|s| {
            let dominant = s.dominant();
            json!({
                "segment_id": s.segment_id,
                "start": [s.start.x_m, s.start.y_m],
                "end": [s.end.x_m, s.end.y_m],
                "label": dominant.map(|d| d.0.name()),
                "confidence": dominant.map(|d| d.1),
                "spans": s.spans.iter().map(|span| json!({
                    "from_m": span.from_m, "to_m": span.to_m, "material": span.material.name(),
                    "confidence": span.confidence, "taps": span.taps,
                })).collect::<Vec<_>>(),
            })
        })
        .collect();
    let counts: Map<String, Value> = map
        .counts()
        .into_iter()
        .map(|(m, count)| (m.name().to_string(), json!(count)))
        .collect();
    let classes: Vec<Value> = map
        .classes()
        .into_iter()
        .map(|m| json!({ "name": m.name(), "color": hex_color(m) }))
        .collect();
    json!({
        "seq": map.seq,
        "counts": counts,
        "classes": classes,
        "observations": observations,
        "segments": segments,
    })
}

/// A class's colour as `#rrggbb`.
pub fn hex_color(material: Material) -> String {
    let [r, g, b] = material.color_rgb();
    format!("#{r:02x}{g:02x}{b:02x}")
}

#[cfg(test)]
mod tests {
    use crate::{
        Message, MissionCounters, MissionPhase, MissionProgress, OccupancyGrid, Point2, Pose2D,
    };

    use super::*;

    #[test]
    fn a_grid_reads_as_nav_msgs_values() {
        let grid =
            OccupancyGrid::new(5, 0.05, 2, 2, Pose2D::default(), vec![-1, 0, 100, 50]).unwrap();
        let json = grid.to_json();
        assert_eq!(json["data"], json!([-1, 0, 100, 50]));
        assert_eq!(json["width"], 2);
        assert_eq!(json["origin"]["x_m"], 0.0);
    }

    #[test]
    fn an_empty_map_counts_every_class_by_name() {
        let json = MaterialMap::default().to_json();
        assert_eq!(json["seq"], 0);
        for material in Material::ALL {
            assert_eq!(json["counts"][material.name()], 0);
        }
        assert_eq!(json["observations"], json!([]));
    }

    #[test]
    fn other_messages_are_their_serde_fields() {
        let progress = MissionProgress {
            stamp_ns: 9,
            phase: MissionPhase::Exploring,
            counters: MissionCounters::default(),
            taps_done: 3,
            taps_left: 1,
            exploration_complete: false,
            detail: "x".into(),
            tour_left: vec![Point2 { x_m: 1.0, y_m: 2.0 }],
            frontier_goal: None,
            frontiers_left: Vec::new(),
            tap_points_unreachable: Vec::new(),
        };
        let json = progress.to_json();
        assert_eq!(json["phase"], "Exploring");
        assert_eq!(json["taps_done"], 3);
        assert_eq!(json["tour_left"][0]["y_m"], 2.0);
    }
}
