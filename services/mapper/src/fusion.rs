//! Fuses point observations into per-boundary-segment material labels.
//!
//! Each observation carries the boundary segment it was planned on. Segments from successive
//! plans describe the same wall with slightly different endpoints (the map grows, Algorithm 1
//! extends segments), so the mapper groups them by geometry: a segment joins a group when both
//! its ends lie within `tolerance_m` of the group's line and it overlaps (or touches) the group's
//! extent; the group then grows to cover it. Group ids are the mapper's own, assigned in storage
//! order, so a restarted mapper fuses to exactly the same segments.
//!
//! Along a group, taps are ordered by position and consecutive taps with the same label form a
//! span; a label change puts the boundary half-way between the two taps. This is what finds a
//! door flush with a wall: one straight segment, three spans. Empty taps say nothing about the
//! material and are left out of spans. A span's confidence is the mean probability its taps gave
//! its material.

use std::collections::HashMap;

use tapmap_schemas::{FusedSegment, MaterialMap, MaterialSpan, Point2, StoredObservation, TapId};

/// How close (metres) a segment must lie to a group's line to be the same boundary.
pub const DEFAULT_TOLERANCE_M: f64 = 0.15;

#[derive(Debug, Clone)]
struct Group {
    origin: Point2,
    /// Unit direction of the line.
    direction: Point2,
    /// Extent along the line, metres from `origin`.
    from_m: f64,
    to_m: f64,
    /// (position along the line, index into the observations).
    taps: Vec<(f64, usize)>,
}

impl Group {
    fn along(&self, point: Point2) -> f64 {
        (point.x_m - self.origin.x_m) * self.direction.x_m
            + (point.y_m - self.origin.y_m) * self.direction.y_m
    }

    fn across(&self, point: Point2) -> f64 {
        ((point.x_m - self.origin.x_m) * self.direction.y_m
            - (point.y_m - self.origin.y_m) * self.direction.x_m)
            .abs()
    }

    fn point_at(&self, along_m: f64) -> Point2 {
        Point2::new(
            self.origin.x_m + self.direction.x_m * along_m,
            self.origin.y_m + self.direction.y_m * along_m,
        )
    }
}

/// Fuses every observation that names a segment; observations are taken in storage order.
pub fn fuse(observations: &[StoredObservation], tolerance_m: f64) -> Vec<FusedSegment> {
    let mut fusion = Fusion::new(tolerance_m);
    for (index, stored) in observations.iter().enumerate() {
        fusion.add(index, stored);
    }
    fusion.segments(observations)
}

/// The fusion state, kept between observations so that a new one costs only its own group:
/// which group an observation joins depends only on the observations before it, so adding
/// them one by one gives exactly what [`fuse`] gives for all of them at once.
#[derive(Debug, Clone)]
pub struct Fusion {
    tolerance_m: f64,
    groups: Vec<Group>,
}

impl Fusion {
    pub fn new(tolerance_m: f64) -> Self {
        Self {
            tolerance_m,
            groups: Vec::new(),
        }
    }

    /// Takes in the observation at `index` of the map's observations (the next in storage
    /// order). Returns the index of the group it joined or started (the segment at that index
    /// of [`Fusion::segments`]), or `None` when it names no segment.
    pub fn add(&mut self, index: usize, stored: &StoredObservation) -> Option<usize> {
        let tolerance_m = self.tolerance_m;
        let context = &stored.observation.context;
        let segment = context.segment?;
        let found = self.groups.iter().position(|group| {
            let (a, b) = (group.along(segment.start), group.along(segment.end));
            group.across(segment.start) <= tolerance_m
                && group.across(segment.end) <= tolerance_m
                && a.min(b) <= group.to_m + tolerance_m
                && a.max(b) >= group.from_m - tolerance_m
        });
        let group_index = match found {
            Some(group_index) => {
                let group = &mut self.groups[group_index];
                let (a, b) = (group.along(segment.start), group.along(segment.end));
                group.from_m = group.from_m.min(a.min(b));
                group.to_m = group.to_m.max(a.max(b));
                group_index
            }
            None => {
                let length = segment.start.distance_to(&segment.end);
                // A degenerate segment (one cell) gets an arbitrary direction; it still groups.
                let direction = if length > 1e-9 {
                    Point2::new(
                        (segment.end.x_m - segment.start.x_m) / length,
                        (segment.end.y_m - segment.start.y_m) / length,
                    )
                } else {
                    Point2::new(1.0, 0.0)
                };
                self.groups.push(Group {
                    origin: segment.start,
                    direction,
                    from_m: 0.0,
                    to_m: length,
                    taps: Vec::new(),
                });
                self.groups.len() - 1
            }
        };
        let group = &mut self.groups[group_index];
        let along = group
            .along(context.tap_point)
            .clamp(group.from_m, group.to_m);
        group.taps.push((along, index));
        Some(group_index)
    }

    /// The fused segment of group `group_index` (`observations`: the map's, as added).
    pub fn segment(
        &self,
        group_index: usize,
        observations: &[StoredObservation],
    ) -> Option<FusedSegment> {
        let group = self.groups.get(group_index)?;
        Some(spans_of(group_index as u64 + 1, group, observations))
    }

    /// Every fused segment, in group order.
    pub fn segments(&self, observations: &[StoredObservation]) -> Vec<FusedSegment> {
        self.groups
            .iter()
            .enumerate()
            .map(|(group_index, group)| spans_of(group_index as u64 + 1, group, observations))
            .collect()
    }
}

/// The material map as a mapper holds it in memory: the observations, their fused segments,
/// and what it takes to add one more at a cost that does not grow with the map (its group's
/// segment is fused again, nothing else; its tap id is found by hash).
#[derive(Debug, Clone)]
pub struct LiveMap {
    map: MaterialMap,
    fusion: Fusion,
    index_of_tap: HashMap<TapId, usize>,
}

impl LiveMap {
    /// The map of `observations` (in storage order; `seq` is the last one's).
    pub fn new(observations: Vec<StoredObservation>, tolerance_m: f64) -> Self {
        let mut fusion = Fusion::new(tolerance_m);
        let mut index_of_tap = HashMap::with_capacity(observations.len());
        for (index, stored) in observations.iter().enumerate() {
            fusion.add(index, stored);
            index_of_tap
                .entry(stored.observation.tap_id().clone())
                .or_insert(index);
        }
        let map = MaterialMap {
            seq: observations.last().map_or(0, |last| last.seq),
            segments: fusion.segments(&observations),
            observations,
        };
        Self {
            map,
            fusion,
            index_of_tap,
        }
    }

    pub fn map(&self) -> &MaterialMap {
        &self.map
    }

    /// The stored observation of tap `tap_id`, if the map holds it.
    pub fn observation(&self, tap_id: &TapId) -> Option<&StoredObservation> {
        self.index_of_tap
            .get(tap_id)
            .and_then(|index| self.map.observations.get(*index))
    }

    /// Adds a freshly stored observation (its `seq` becomes the map's) and returns the segments
    /// it changed: the one of its group, if that differs from before.
    pub fn push(&mut self, stored: StoredObservation) -> Vec<FusedSegment> {
        let index = self.map.observations.len();
        self.map.seq = stored.seq;
        self.index_of_tap
            .entry(stored.observation.tap_id().clone())
            .or_insert(index);
        let group = self.fusion.add(index, &stored);
        self.map.observations.push(stored);
        let Some(group) = group else {
            return Vec::new();
        };
        let Some(segment) = self.fusion.segment(group, &self.map.observations) else {
            return Vec::new();
        };
        match self.map.segments.get_mut(group) {
            Some(old) if *old == segment => Vec::new(),
            Some(old) => {
                *old = segment.clone();
                vec![segment]
            }
            None => {
                self.map.segments.push(segment.clone());
                vec![segment]
            }
        }
    }
}

fn spans_of(segment_id: u64, group: &Group, observations: &[StoredObservation]) -> FusedSegment {
    // Taps may fall outside the extent they were clamped against before the group grew.
    let mut taps: Vec<(f64, &StoredObservation)> = group
        .taps
        .iter()
        .filter_map(|(along, index)| {
            let stored = observations.get(*index)?;
            Some((along.clamp(group.from_m, group.to_m), stored))
        })
        .filter(|(_, stored)| stored.observation.label.is_material())
        .collect();
    taps.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.seq.cmp(&b.1.seq)));

    let mut spans: Vec<MaterialSpan> = Vec::new();
    let mut previous_along = group.from_m;
    for (along, stored) in taps {
        let observation = &stored.observation;
        let probability = observation.probability(observation.label);
        match spans.last_mut() {
            Some(span) if span.material == observation.label => {
                let taps = span.taps as f32;
                span.confidence = (span.confidence * taps + probability) / (taps + 1.0);
                span.taps += 1;
            }
            Some(span) => {
                let boundary = (previous_along + along) / 2.0;
                span.to_m = boundary;
                spans.push(MaterialSpan {
                    from_m: boundary,
                    to_m: group.to_m,
                    material: observation.label,
                    confidence: probability,
                    taps: 1,
                });
            }
            None => spans.push(MaterialSpan {
                from_m: group.from_m,
                to_m: group.to_m,
                material: observation.label,
                confidence: probability,
                taps: 1,
            }),
        }
        previous_along = along;
    }
    // Express spans from the segment's own start.
    for span in &mut spans {
        span.from_m -= group.from_m;
        span.to_m -= group.from_m;
    }
    FusedSegment {
        segment_id,
        start: group.point_at(group.from_m),
        end: group.point_at(group.to_m),
        spans,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tapmap_schemas::{Material, MaterialObservation, Pose2D, SegmentRef, TapContext, TapId};

    fn tap(
        seq: u64,
        x: f64,
        y: f64,
        label: Material,
        segment: ((f64, f64), (f64, f64)),
    ) -> StoredObservation {
        let mut probabilities = vec![0.02f32; Material::COUNT];
        probabilities[label.paper_index().unwrap()] = 0.86;
        StoredObservation {
            seq,
            observation: MaterialObservation {
                stamp_ns: seq,
                context: TapContext {
                    tap_id: TapId::new(format!("t{seq}")).unwrap(),
                    tap_point: Point2::new(x, y),
                    tap_yaw_rad: 0.0,
                    map_from_base_link: Pose2D::new(x, y - 0.4, 1.57),
                    segment: Some(SegmentRef {
                        segment_id: 99,
                        start: Point2::new(segment.0 .0, segment.0 .1),
                        end: Point2::new(segment.1 .0, segment.1 .1),
                    }),
                    ground_truth: None,
                },
                classes: Material::ALL.to_vec(),
                probabilities,
                label,
                model_id: "test".into(),
            },
        }
    }

    #[test]
    fn a_door_flush_with_a_wall_is_three_spans_of_one_segment() {
        let wall = ((0.0, 0.0), (6.0, 0.0));
        let observations = vec![
            tap(1, 0.5, 0.0, Material::Wall, wall),
            tap(2, 1.5, 0.0, Material::Wall, wall),
            tap(3, 2.5, 0.0, Material::Wood, wall),
            tap(4, 3.5, 0.0, Material::Wood, wall),
            tap(5, 4.5, 0.0, Material::Wall, wall),
        ];
        let segments = fuse(&observations, DEFAULT_TOLERANCE_M);
        assert_eq!(segments.len(), 1);
        let spans = &segments[0].spans;
        let materials: Vec<_> = spans.iter().map(|s| s.material).collect();
        assert_eq!(
            materials,
            vec![Material::Wall, Material::Wood, Material::Wall]
        );
        assert!((spans[0].to_m - 2.0).abs() < 1e-9);
        assert!((spans[1].to_m - 4.0).abs() < 1e-9);
        assert!((spans[2].to_m - 6.0).abs() < 1e-9);
        assert_eq!(spans[1].taps, 2);
        assert!((spans[1].confidence - 0.86).abs() < 1e-6);
        assert_eq!(segments[0].dominant().map(|d| d.0), Some(Material::Wall));
    }

    #[test]
    fn a_grown_segment_from_a_later_plan_joins_its_group() {
        let observations = vec![
            tap(1, 0.5, 0.0, Material::Concrete, ((0.0, 0.0), (2.0, 0.0))),
            // The next plan saw more of the wall, with a slightly different line.
            tap(2, 3.5, 0.05, Material::Concrete, ((0.1, 0.04), (4.0, 0.05))),
            // A box side elsewhere.
            tap(3, 1.0, 2.0, Material::Cardboard, ((1.0, 1.5), (1.0, 2.5))),
        ];
        let segments = fuse(&observations, DEFAULT_TOLERANCE_M);
        assert_eq!(segments.len(), 2);
        assert!(
            (segments[0].end.x_m - 4.0).abs() < 0.06,
            "{:?}",
            segments[0]
        );
        assert_eq!(segments[0].spans.len(), 1);
        assert_eq!(segments[0].spans[0].taps, 2);
        assert_eq!(segments[1].spans[0].material, Material::Cardboard);
    }

    #[test]
    fn empty_taps_do_not_label_and_parallel_walls_stay_apart() {
        let observations = vec![
            tap(1, 1.0, 0.0, Material::Empty, ((0.0, 0.0), (2.0, 0.0))),
            tap(2, 1.0, 1.0, Material::Metal, ((0.0, 1.0), (2.0, 1.0))),
        ];
        let segments = fuse(&observations, DEFAULT_TOLERANCE_M);
        assert_eq!(segments.len(), 2);
        assert!(segments[0].spans.is_empty());
        assert_eq!(segments[0].dominant(), None);
        assert_eq!(segments[1].spans[0].material, Material::Metal);
    }

    #[test]
    fn a_live_map_fed_one_by_one_equals_fusing_all_at_once() {
        // Walls along x and y, segments that grow from plan to plan, labels that change.
        let materials = [
            Material::Wall,
            Material::Wood,
            Material::Glass,
            Material::Empty,
            Material::Metal,
        ];
        let mut observations = Vec::new();
        let mut live = LiveMap::new(Vec::new(), DEFAULT_TOLERANCE_M);
        let mut before: Vec<FusedSegment> = Vec::new();
        for k in 0..300u64 {
            let wall = (k % 7) as f64 * 1.5;
            let along = (k % 23) as f64 * 0.4;
            let grown = along + 0.5 + (k % 3) as f64;
            let (x, y, segment) = if k % 2 == 0 {
                (
                    along,
                    wall,
                    ((0.0, wall), (grown, wall + 0.01 * (k % 5) as f64)),
                )
            } else {
                (wall, along, ((wall, 0.0), (wall, grown)))
            };
            let stored = tap(k + 1, x, y, materials[(k as usize * 7 / 5) % 5], segment);
            let changed = live.push(stored.clone());
            observations.push(stored);
            let all_at_once = fuse(&observations, DEFAULT_TOLERANCE_M);
            assert_eq!(live.map().segments, all_at_once, "after {} taps", k + 1);
            // What changed is exactly what differs from the segments before this tap.
            let differs: Vec<&FusedSegment> = all_at_once
                .iter()
                .filter(|segment| !before.contains(segment))
                .collect();
            assert_eq!(changed.iter().collect::<Vec<_>>(), differs);
            before = all_at_once;
            assert_eq!(live.map().seq, k + 1);
        }
        let tap_id = TapId::new("t42").unwrap();
        assert_eq!(live.observation(&tap_id).map(|s| s.seq), Some(42));
        assert!(live.observation(&TapId::new("t999").unwrap()).is_none());
        let reloaded = LiveMap::new(observations, DEFAULT_TOLERANCE_M);
        assert_eq!(reloaded.map(), live.map());
    }
}
