//! What the page shows, as the dashboard holds it, and the changes it streams to pages.
//!
//! A page that connects gets one `snapshot` event (everything: the late joiner's view), then
//! only what changed: new or relabelled `markers`, the `pose`, the `progress` (with the tour),
//! the services `alive`, a new `grid` version (the picture itself is fetched from
//! `/api/grid.png`). Every event carries the state's `version`, so a page can tell order.

use std::collections::{BTreeSet, HashMap};

use serde::Serialize;
use tapmap_schemas::{
    json::hex_color, Material, MaterialMap, MaterialMapUpdate, MaterialObservation,
    MissionProgress, OccupancyGrid, RobotPose,
};

/// One tap on the map, as the page draws it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Marker {
    pub tap_id: String,
    pub seq: u64,
    pub x_m: f64,
    pub y_m: f64,
    pub label: &'static str,
    /// The colour `label` is drawn in, `#rrggbb`.
    pub color: String,
    /// The probability of `label`, 0..1.
    pub confidence: f32,
}

/// The occupancy grid's geometry; the cells come as a picture from `/api/grid.png?v=<version>`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GridInfo {
    pub version: u64,
    pub stamp_ns: u64,
    pub width: u32,
    pub height: u32,
    pub resolution_m: f32,
    pub origin_x_m: f64,
    pub origin_y_m: f64,
    pub origin_yaw_rad: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PoseView {
    pub stamp_ns: u64,
    pub x_m: f64,
    pub y_m: f64,
    pub yaw_rad: f64,
}

/// One class of the legend, in the paper's colour.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LegendEntry {
    pub name: &'static str,
    pub color: String,
}

/// Everything the page shows (what a page gets when it connects).
#[derive(Debug, Clone, Serialize)]
pub struct Snapshot {
    pub version: u64,
    pub robot_id: String,
    /// The key the material map comes from (the robot's mapper, or a site replica).
    pub map_source: String,
    pub map_seq: u64,
    pub markers: Vec<Marker>,
    pub grid: Option<GridInfo>,
    pub pose: Option<PoseView>,
    pub progress: Option<MissionProgress>,
    pub alive: Vec<String>,
    pub legend: Vec<LegendEntry>,
}

/// One change, as sent to pages (`name` is the SSE event name, `data` its JSON).
#[derive(Debug, Clone, PartialEq)]
pub struct PageEvent {
    pub name: &'static str,
    pub data: String,
}

#[derive(Serialize)]
struct MarkersEvent<'a> {
    version: u64,
    map_seq: u64,
    /// When true, the page drops every marker it holds first (the map was replaced).
    reset: bool,
    markers: &'a [Marker],
    /// The whole legend again, when these markers brought a class the page has not seen.
    #[serde(skip_serializing_if = "Option::is_none")]
    legend: Option<Vec<LegendEntry>>,
}

#[derive(Serialize)]
struct Versioned<'a, T: Serialize> {
    version: u64,
    #[serde(flatten)]
    value: &'a T,
}

#[derive(Serialize)]
struct AliveEvent<'a> {
    version: u64,
    alive: &'a [String],
}

/// The detail of one tap (its marker's pop-up).
#[derive(Debug, Clone, Serialize)]
pub struct TapDetail {
    pub tap_id: String,
    pub seq: u64,
    pub label: &'static str,
    pub probabilities: Vec<(&'static str, f32)>,
    pub x_m: f64,
    pub y_m: f64,
    pub tap_yaw_rad: f64,
    pub ground_truth: Option<&'static str>,
    pub model_id: String,
    pub stamp_ns: u64,
}

pub struct DashboardState {
    robot_id: String,
    map_source: String,
    version: u64,
    map_seq: u64,
    markers: Vec<Marker>,
    /// Where each tap's marker is in `markers`.
    marker_index: HashMap<String, usize>,
    observations: HashMap<String, (u64, MaterialObservation)>,
    grid: Option<GridInfo>,
    pose: Option<PoseView>,
    progress: Option<MissionProgress>,
    alive: BTreeSet<String>,
    /// The legend's classes: the paper's eight, then every other class an observation named.
    classes: Vec<Material>,
}

fn marker(seq: u64, observation: &MaterialObservation) -> Marker {
    Marker {
        tap_id: observation.tap_id().to_string(),
        seq,
        x_m: observation.context.tap_point.x_m,
        y_m: observation.context.tap_point.y_m,
        label: observation.label.name(),
        color: hex_color(observation.label),
        confidence: observation.probability(observation.label),
    }
}

/// The legend of `classes`, in their order.
pub fn legend(classes: &[Material]) -> Vec<LegendEntry> {
    classes
        .iter()
        .map(|m| LegendEntry {
            name: m.name(),
            color: hex_color(*m),
        })
        .collect()
}

fn json(value: &impl Serialize) -> String {
    // Only plain structs of numbers and strings are serialised here: this cannot fail.
    serde_json::to_string(value).unwrap_or_else(|err| format!("{{\"error\":\"{err}\"}}"))
}

impl DashboardState {
    pub fn new(robot_id: &str, map_source: &str) -> Self {
        Self {
            robot_id: robot_id.to_string(),
            map_source: map_source.to_string(),
            version: 0,
            map_seq: 0,
            markers: Vec::new(),
            marker_index: HashMap::new(),
            observations: HashMap::new(),
            grid: None,
            pose: None,
            progress: None,
            alive: BTreeSet::new(),
            classes: Material::ALL.to_vec(),
        }
    }

    pub fn snapshot(&self) -> Snapshot {
        Snapshot {
            version: self.version,
            robot_id: self.robot_id.clone(),
            map_source: self.map_source.clone(),
            map_seq: self.map_seq,
            markers: self.markers.clone(),
            grid: self.grid.clone(),
            pose: self.pose.clone(),
            progress: self.progress.clone(),
            alive: self.alive.iter().cloned().collect(),
            legend: legend(&self.classes),
        }
    }

    pub fn snapshot_event(&self) -> PageEvent {
        PageEvent {
            name: "snapshot",
            data: json(&self.snapshot()),
        }
    }

    pub fn map_seq(&self) -> u64 {
        self.map_seq
    }

    pub fn marker_count(&self) -> usize {
        self.markers.len()
    }

    pub fn tap(&self, tap_id: &str) -> Option<TapDetail> {
        let (seq, observation) = self.observations.get(tap_id)?;
        Some(TapDetail {
            tap_id: tap_id.to_string(),
            seq: *seq,
            label: observation.label.name(),
            probabilities: observation
                .class_probabilities()
                .map(|(m, p)| (m.name(), p))
                .collect(),
            x_m: observation.context.tap_point.x_m,
            y_m: observation.context.tap_point.y_m,
            tap_yaw_rad: observation.context.tap_yaw_rad,
            ground_truth: observation.context.ground_truth.map(Material::name),
            model_id: observation.model_id.clone(),
            stamp_ns: observation.stamp_ns,
        })
    }

    /// Takes in the material map as it is now (fetched whole); returns the markers that
    /// changed.
    pub fn apply_map(&mut self, map: &MaterialMap) -> Option<PageEvent> {
        let reset = map.seq < self.map_seq;
        if reset {
            // Another mapper, or one that lost data: start over from what it serves.
            self.markers.clear();
            self.marker_index.clear();
            self.observations.clear();
        }
        let classes_before = self.classes.len();
        let changed: Vec<Marker> = map
            .observations
            .iter()
            .filter_map(|stored| self.take(stored.seq, &stored.observation))
            .collect();
        self.map_seq = map.seq;
        self.markers_event(reset, changed, classes_before)
    }

    /// Takes in one update of the map (the next after what it holds); returns its marker.
    pub fn apply_update(&mut self, update: &MaterialMapUpdate) -> Option<PageEvent> {
        if update.seq <= self.map_seq {
            return None;
        }
        let classes_before = self.classes.len();
        let changed = self.take(update.seq, &update.observation);
        self.map_seq = update.seq;
        self.markers_event(false, changed.into_iter().collect(), classes_before)
    }

    /// Holds one stored observation; its marker if it is new or changed.
    fn take(&mut self, seq: u64, observation: &MaterialObservation) -> Option<Marker> {
        let tap_id = observation.tap_id().as_str();
        if matches!(self.observations.get(tap_id), Some((held, _)) if *held == seq) {
            return None;
        }
        let mut new_classes = false;
        for class in &observation.classes {
            if !self.classes.contains(class) {
                self.classes.push(*class);
                new_classes = true;
            }
        }
        if new_classes {
            self.classes[Material::COUNT..].sort_by_key(|m| m.name());
        }
        let fresh = marker(seq, observation);
        match self.marker_index.get(tap_id) {
            Some(&index) => self.markers[index] = fresh.clone(),
            None => {
                self.marker_index
                    .insert(tap_id.to_string(), self.markers.len());
                self.markers.push(fresh.clone());
            }
        }
        self.observations
            .insert(tap_id.to_string(), (seq, observation.clone()));
        Some(fresh)
    }

    fn markers_event(
        &mut self,
        reset: bool,
        changed: Vec<Marker>,
        classes_before: usize,
    ) -> Option<PageEvent> {
        if changed.is_empty() && !reset {
            return None;
        }
        let legend = (self.classes.len() != classes_before).then(|| legend(&self.classes));
        self.version += 1;
        Some(PageEvent {
            name: "markers",
            data: json(&MarkersEvent {
                version: self.version,
                map_seq: self.map_seq,
                reset,
                markers: if reset { &self.markers } else { &changed },
                legend,
            }),
        })
    }

    /// A new occupancy grid; the page is told its geometry and fetches the picture.
    pub fn set_grid(&mut self, grid: &OccupancyGrid) -> PageEvent {
        self.version += 1;
        let info = GridInfo {
            version: self.version,
            stamp_ns: grid.stamp_ns,
            width: grid.width,
            height: grid.height,
            resolution_m: grid.resolution_m,
            origin_x_m: grid.origin.x_m,
            origin_y_m: grid.origin.y_m,
            origin_yaw_rad: grid.origin.yaw_rad,
        };
        let event = PageEvent {
            name: "grid",
            data: json(&info),
        };
        self.grid = Some(info);
        event
    }

    pub fn set_pose(&mut self, pose: &RobotPose) -> Option<PageEvent> {
        let view = PoseView {
            stamp_ns: pose.stamp_ns,
            x_m: pose.map_from_base_link.x_m,
            y_m: pose.map_from_base_link.y_m,
            yaw_rad: pose.map_from_base_link.yaw_rad,
        };
        if self.pose.as_ref() == Some(&view) {
            return None;
        }
        self.version += 1;
        let event = PageEvent {
            name: "pose",
            data: json(&Versioned {
                version: self.version,
                value: &view,
            }),
        };
        self.pose = Some(view);
        Some(event)
    }

    pub fn set_progress(&mut self, progress: MissionProgress) -> Option<PageEvent> {
        if self.progress.as_ref() == Some(&progress) {
            return None;
        }
        self.version += 1;
        let event = PageEvent {
            name: "progress",
            data: json(&Versioned {
                version: self.version,
                value: &progress,
            }),
        };
        self.progress = Some(progress);
        Some(event)
    }

    /// A service's liveliness token appeared (`alive`) or went (`!alive`).
    pub fn set_alive(&mut self, service: &str, alive: bool) -> Option<PageEvent> {
        let changed = if alive {
            self.alive.insert(service.to_string())
        } else {
            self.alive.remove(service)
        };
        if !changed {
            return None;
        }
        self.version += 1;
        let alive: Vec<String> = self.alive.iter().cloned().collect();
        Some(PageEvent {
            name: "alive",
            data: json(&AliveEvent {
                version: self.version,
                alive: &alive,
            }),
        })
    }
}

#[cfg(test)]
mod tests {
    use tapmap_schemas::{Point2, Pose2D, StoredObservation, TapContext, TapId};

    use super::*;

    fn stored(seq: u64, id: &str, label: Material) -> StoredObservation {
        let mut probabilities = vec![0.0; Material::COUNT];
        probabilities[label.paper_index().unwrap()] = 0.9;
        probabilities[Material::Empty.paper_index().unwrap()] += 0.1;
        StoredObservation {
            seq,
            observation: MaterialObservation {
                stamp_ns: seq,
                context: TapContext {
                    tap_id: TapId::new(id).unwrap(),
                    tap_point: Point2::new(seq as f64, 1.0),
                    tap_yaw_rad: 0.0,
                    map_from_base_link: Pose2D::new(0.0, 0.0, 0.0),
                    segment: None,
                    ground_truth: Some(label),
                },
                classes: Material::ALL.to_vec(),
                probabilities,
                label,
                model_id: "test".into(),
            },
        }
    }

    fn map(observations: Vec<StoredObservation>) -> MaterialMap {
        MaterialMap {
            seq: observations.last().map_or(0, |s| s.seq),
            observations,
            segments: vec![],
        }
    }

    #[test]
    fn only_new_markers_are_sent_after_the_first_map() {
        let mut state = DashboardState::new("r1", "tapmap/r1/material/map");
        let first = map(vec![stored(1, "a", Material::Wood)]);
        let event = state.apply_map(&first).unwrap();
        assert_eq!(event.name, "markers");
        assert!(event.data.contains("\"tap_id\":\"a\""));
        // The same map again changes nothing.
        assert!(state.apply_map(&first).is_none());
        let second = map(vec![
            stored(1, "a", Material::Wood),
            stored(2, "b", Material::Metal),
        ]);
        let event = state.apply_map(&second).unwrap();
        assert!(event.data.contains("\"tap_id\":\"b\""));
        assert!(!event.data.contains("\"tap_id\":\"a\""));
        assert_eq!(state.marker_count(), 2);
        let detail = state.tap("b").unwrap();
        assert_eq!(detail.label, "metal");
        assert_eq!(detail.probabilities.len(), Material::COUNT);
        assert!((detail.probabilities[0].1 - 0.9).abs() < 1e-6);
        // The snapshot holds everything a late joiner needs.
        let snapshot = state.snapshot();
        assert_eq!(snapshot.markers.len(), 2);
        assert_eq!(snapshot.map_seq, 2);
        assert_eq!(snapshot.legend.len(), Material::COUNT);
        assert_eq!(snapshot.legend[0].color, "#87ceeb");
    }

    #[test]
    fn an_update_sends_its_one_marker_and_agrees_with_the_whole_map() {
        let mut by_update = DashboardState::new("r1", "k");
        by_update.apply_map(&map(vec![stored(1, "a", Material::Wood)]));
        let update = |stored: StoredObservation| MaterialMapUpdate {
            seq: stored.seq,
            observation: stored.observation,
            segments: vec![],
        };
        let event = by_update
            .apply_update(&update(stored(2, "b", Material::Metal)))
            .unwrap();
        assert!(event.data.contains("\"tap_id\":\"b\""));
        assert!(!event.data.contains("\"tap_id\":\"a\""));
        assert!(event.data.contains("\"reset\":false"));
        // An update already held (it raced the first fetch) sends nothing.
        assert!(by_update
            .apply_update(&update(stored(2, "b", Material::Metal)))
            .is_none());
        by_update.apply_update(&update(stored(3, "c", Material::Glass)));

        let mut by_map = DashboardState::new("r1", "k");
        by_map.apply_map(&map(vec![
            stored(1, "a", Material::Wood),
            stored(2, "b", Material::Metal),
            stored(3, "c", Material::Glass),
        ]));
        let (a, b) = (by_update.snapshot(), by_map.snapshot());
        assert_eq!(a.markers, b.markers);
        assert_eq!(a.map_seq, 3);
        assert_eq!(b.map_seq, 3);
        assert_eq!(by_update.tap("c").unwrap().label, "glass");
    }

    #[test]
    fn a_map_that_went_backwards_resets_the_page() {
        let mut state = DashboardState::new("r1", "k");
        state.apply_map(&map(vec![
            stored(1, "a", Material::Wood),
            stored(2, "b", Material::Metal),
        ]));
        let event = state
            .apply_map(&map(vec![stored(1, "c", Material::Glass)]))
            .unwrap();
        assert!(event.data.contains("\"reset\":true"));
        assert_eq!(state.marker_count(), 1);
        assert!(state.tap("a").is_none());
    }

    #[test]
    fn unchanged_pose_and_services_send_nothing() {
        let mut state = DashboardState::new("r1", "k");
        let pose = RobotPose {
            stamp_ns: 1,
            map_from_base_link: Pose2D::new(1.0, 2.0, 0.5),
        };
        assert!(state.set_pose(&pose).is_some());
        assert!(state.set_pose(&pose).is_none());
        assert!(state.set_alive("mapper", true).is_some());
        assert!(state.set_alive("mapper", true).is_none());
        let event = state.set_alive("mapper", false).unwrap();
        assert!(event.data.contains("\"alive\":[]"));
        let v = state.snapshot().version;
        assert_eq!(v, 3);
    }
}
