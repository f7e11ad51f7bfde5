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

use tapmap_schemas::{FusedSegment, MaterialSpan, Point2, StoredObservation};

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
    let mut groups: Vec<Group> = Vec::new();
    for (index, stored) in observations.iter().enumerate() {
        let context = &stored.observation.context;
        let Some(segment) = context.segment else {
            continue;
        };
        let found = groups.iter().position(|group| {
            let (a, b) = (group.along(segment.start), group.along(segment.end));
            group.across(segment.start) <= tolerance_m
                && group.across(segment.end) <= tolerance_m
                && a.min(b) <= group.to_m + tolerance_m
                && a.max(b) >= group.from_m - tolerance_m
        });
        let group_index = match found {
            Some(group_index) => {
                let group = &mut groups[group_index];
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
                groups.push(Group {
                    origin: segment.start,
                    direction,
                    from_m: 0.0,
                    to_m: length,
                    taps: Vec::new(),
                });
                groups.len() - 1
            }
        };
        let group = &mut groups[group_index];
        let along = group
            .along(context.tap_point)
            .clamp(group.from_m, group.to_m);
        group.taps.push((along, index));
    }
    groups
        .into_iter()
        .enumerate()
        .map(|(group_index, group)| spans_of(group_index as u64 + 1, group, observations))
        .collect()
}

fn spans_of(segment_id: u64, mut group: Group, observations: &[StoredObservation]) -> FusedSegment {
    // Taps may fall outside the extent they were clamped against before the group grew.
    for tap in &mut group.taps {
        tap.0 = tap.0.clamp(group.from_m, group.to_m);
    }
    let mut taps: Vec<(f64, &StoredObservation)> = group
        .taps
        .iter()
        .map(|(along, index)| (*along, &observations[*index]))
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

/// The segments of `after` that differ from `before` (new or changed).
pub fn changed(before: &[FusedSegment], after: &[FusedSegment]) -> Vec<FusedSegment> {
    after
        .iter()
        .filter(|segment| {
            before
                .iter()
                .find(|old| old.segment_id == segment.segment_id)
                != Some(*segment)
        })
        .cloned()
        .collect()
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
        probabilities[label.index()] = 0.86;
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
    fn changed_reports_only_new_or_different_segments() {
        let wall = ((0.0, 0.0), (6.0, 0.0));
        let first = fuse(
            &[tap(1, 0.5, 0.0, Material::Wall, wall)],
            DEFAULT_TOLERANCE_M,
        );
        let observations = vec![
            tap(1, 0.5, 0.0, Material::Wall, wall),
            tap(2, 1.0, 3.0, Material::Glass, ((0.0, 3.0), (2.0, 3.0))),
        ];
        let second = fuse(&observations, DEFAULT_TOLERANCE_M);
        let diff = changed(&first, &second);
        assert_eq!(diff.len(), 1);
        assert_eq!(diff[0].segment_id, 2);
    }
}
