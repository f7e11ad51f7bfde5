//! Tap points along segments (Algorithm 1, lines 18–25), their yaw, and approach poses.

use tapmap_schemas::{Point2, Pose2D};

use crate::{
    grid::{CellClass, ClassifiedGrid, NEIGHBOURS_8},
    near::NearPoints,
    paths::DistanceField,
    segments::Segment,
};

/// How far (m) a tapped point may lie from a segment's boundary cells and still count on it.
pub const ANCHOR_TOLERANCE_M: f64 = 0.25;

/// A planned point closer than this many γ to a tap already made is covered by it.
pub const COVERED_FRACTION: f64 = 0.6;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TapParams {
    /// Spacing of taps along a segment (γ).
    pub gamma_m: f64,
    /// Distance from the boundary to the robot's base when tapping.
    pub standoff_m: f64,
    /// Where the robot fits ([`crate::fit`], the model the navigation shares): approach poses
    /// stand only where it does.
    pub fit: crate::fit::RobotFit,
    /// Tap each segment's real ends too ([`ends_first_offsets`]; the adaptive strategy).
    pub segment_ends: bool,
}

/// A planned tap.
#[derive(Debug, Clone, PartialEq)]
pub struct TapPoint {
    pub segment: u64,
    /// Arc length along the segment, metres.
    pub along_m: f64,
    /// The boundary surface point to tap.
    pub tap_point: Point2,
    /// Heading that faces the boundary, perpendicular to it.
    pub tap_yaw_rad: f64,
    /// Where the base stands; `None` when no reachable free pose was found.
    pub approach: Option<Pose2D>,
}

/// Where along a segment of `length_m` the taps go: its midpoint below 1.5 γ, otherwise
/// points γ apart, centred on the segment.
pub fn tap_offsets(length_m: f64, gamma_m: f64) -> Vec<f64> {
    if length_m < 1.5 * gamma_m {
        return vec![length_m / 2.0];
    }
    let count = (length_m / gamma_m).round().max(1.0) as usize;
    let first = (length_m - (count - 1) as f64 * gamma_m) / 2.0;
    (0..count).map(|i| first + i as f64 * gamma_m).collect()
}

/// Where to tap a segment that already holds taps at `anchors` (arc positions, sorted): the
/// continuation γ apart outwards from the outermost ones, and the gaps between them filled
/// evenly when they are at least 1.5 γ (Algorithm 1's extended map: only what is new).
pub fn extension_offsets(length_m: f64, gamma_m: f64, anchors: &[f64]) -> Vec<f64> {
    let (Some(&first), Some(&last)) = (anchors.first(), anchors.last()) else {
        return tap_offsets(length_m, gamma_m);
    };
    let mut offsets = Vec::new();
    let mut along = first - gamma_m;
    while along >= 0.0 {
        offsets.push(along);
        along -= gamma_m;
    }
    offsets.reverse();
    for pair in anchors.windows(2) {
        let gap = pair[1] - pair[0];
        if gap >= 1.5 * gamma_m {
            let count = (gap / gamma_m).round() as usize;
            let step = gap / count as f64;
            offsets.extend((1..count).map(|k| pair[0] + k as f64 * step));
        }
    }
    let mut along = last + gamma_m;
    while along <= length_m {
        offsets.push(along);
        along += gamma_m;
    }
    offsets
}

/// The ends of a segment worth a tap of their own: how far in from them to tap, and which of the
/// two are real ends (a corner, a wall's end) rather than where the map stops.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ends {
    pub inset_m: f64,
    pub start: bool,
    pub end: bool,
}

/// The ends-first layout of a segment with no taps yet: a tap `inset_m` in from each real end and
/// the rest between them spread evenly, at most γ apart (from a real end γ apart towards one that
/// runs into unknown). A segment too short for two end taps γ/2 apart gets its midpoint, and one
/// with no real end the paper's centred layout, as [`tap_offsets`].
pub fn ends_first_offsets(length_m: f64, gamma_m: f64, ends: Ends) -> Vec<f64> {
    let inset = ends.inset_m;
    let span = length_m - 2.0 * inset;
    if !room_for_ends(length_m, gamma_m, inset) || !(ends.start || ends.end) {
        return tap_offsets(length_m, gamma_m);
    }
    match (ends.start, ends.end) {
        (true, true) => {
            // Never sparser than γ: a door as wide as γ cannot hide between two taps.
            let count = (span / gamma_m - 1e-9).ceil().max(1.0) as usize;
            let step = span / count as f64;
            (0..=count).map(|k| inset + k as f64 * step).collect()
        }
        (true, false) => (0..)
            .map(|k| inset + k as f64 * gamma_m)
            .take_while(|along| *along <= length_m)
            .collect(),
        _ => {
            let mut offsets: Vec<f64> = (0..)
                .map(|k| length_m - inset - k as f64 * gamma_m)
                .take_while(|along| *along >= 0.0)
                .collect();
            offsets.reverse();
            offsets
        }
    }
}

/// Whether a segment of `length_m` has room for two end taps `inset_m` in, γ/2 apart or more.
fn room_for_ends(length_m: f64, gamma_m: f64, inset_m: f64) -> bool {
    length_m - 2.0 * inset_m >= gamma_m / 2.0
}

/// Where to tap a segment that holds taps at `anchors` (sorted), ends first: the
/// [`extension_offsets`], with a tap `inset_m` in from each real end that no anchor lies within
/// γ/2 of, which takes the place of any new point between it and the end (so no two taps are
/// farther apart than the continuation's γ). A tap already made near an end covers it as it
/// covers any point: the map's segments are cut a little differently from round to round, and
/// their ends move with the cuts.
pub fn ends_first_extension(length_m: f64, gamma_m: f64, anchors: &[f64], ends: Ends) -> Vec<f64> {
    if anchors.is_empty() {
        return ends_first_offsets(length_m, gamma_m, ends);
    }
    let mut offsets = extension_offsets(length_m, gamma_m, anchors);
    if !room_for_ends(length_m, gamma_m, ends.inset_m) {
        return offsets;
    }
    for (real, at_start, target) in [
        (ends.start, true, ends.inset_m),
        (ends.end, false, length_m - ends.inset_m),
    ] {
        if real && anchors.iter().all(|a| (a - target).abs() >= gamma_m / 2.0) {
            // A new point between the end's tap and the end gives way to it.
            let beyond = |o: f64| if at_start { o < target } else { o > target };
            offsets.retain(|o| !beyond(*o));
            offsets.push(target);
        }
    }
    offsets.sort_by(f64::total_cmp);
    offsets
}

/// Which ends of `segment` are real: no free cell within `inset_m` of the end borders unknown
/// (known free space that stops short there means the boundary runs on unseen, or a corner
/// found where the map stops; the unknown inside a wall, behind it, touches no free cell). A
/// closed loop (its ends side by side) has no end.
pub fn real_ends(grid: &ClassifiedGrid, segment: &Segment, inset_m: f64) -> Ends {
    let none = Ends {
        inset_m,
        start: false,
        end: false,
    };
    let (Some(&first), Some(&last)) = (segment.path.first(), segment.path.last()) else {
        return none;
    };
    if segment.start.distance_to(&segment.end) < 2.5 * grid.resolution_m {
        return none;
    }
    let reach = (inset_m / grid.resolution_m).ceil().max(1.0) as i32;
    let real = |cell: usize| {
        let (x, y) = grid.coords(cell);
        for dy in -reach..=reach {
            for dx in -reach..=reach {
                if dx * dx + dy * dy > reach * reach
                    || grid.class(x + dx, y + dy) != CellClass::Free
                {
                    continue;
                }
                let borders_unknown = [(1, 0), (-1, 0), (0, 1), (0, -1)]
                    .iter()
                    .any(|(ex, ey)| grid.class(x + dx + ex, y + dy + ey) == CellClass::Unknown);
                if borders_unknown {
                    return false;
                }
            }
        }
        true
    };
    Ends {
        inset_m,
        start: real(first),
        end: real(last),
    }
}

/// Arc positions of already-tapped points on each segment: a point belongs to the segment whose
/// boundary cell is nearest, if within `tolerance_m`.
pub fn anchors(
    grid: &ClassifiedGrid,
    segments: &[Segment],
    tapped: &[Point2],
    tolerance_m: f64,
) -> Vec<Vec<f64>> {
    let mut anchors = vec![Vec::new(); segments.len()];
    // Every boundary cell, in segment and path order, bucketed: a tap is compared with the
    // cells near it only, in that same order (so ties go as they would over all of them).
    let cells: Vec<(usize, Point2, f64)> = segments
        .iter()
        .enumerate()
        .flat_map(|(s, segment)| {
            segment
                .path
                .iter()
                .zip(&segment.along_m)
                .map(move |(cell, along)| {
                    let (x, y) = grid.coords(*cell);
                    (s, grid.centre(x as f64, y as f64), *along)
                })
        })
        .collect();
    let near = NearPoints::new(cells.iter().map(|(_, p, _)| *p), tolerance_m);
    let mut candidates = Vec::new();
    for point in tapped {
        candidates.clear();
        candidates.extend(near.around(*point, tolerance_m));
        candidates.sort_unstable();
        let mut best: Option<(f64, usize, f64)> = None;
        for &(s, centre, along) in candidates.iter().map(|i| &cells[*i]) {
            let d = centre.distance_to(point);
            if d <= tolerance_m && best.is_none_or(|b| d < b.0) {
                best = Some((d, s, along));
            }
        }
        if let Some((_, s, along)) = best {
            anchors[s].push(along);
        }
    }
    for list in &mut anchors {
        list.sort_by(f64::total_cmp);
    }
    anchors
}

/// Places taps on every segment, skipping what `tapped` (points already tapped) covers. With
/// `reachable` (a search from the robot), approach poses must be reached by it.
pub fn place(
    grid: &ClassifiedGrid,
    segments: &[Segment],
    params: TapParams,
    reachable: Option<&DistanceField>,
    clearance_m: &[f64],
    tapped: &[Point2],
) -> Vec<TapPoint> {
    let anchors = anchors(
        grid,
        segments,
        tapped,
        ANCHOR_TOLERANCE_M.max(grid.resolution_m * 2.0),
    );
    let covered_m = COVERED_FRACTION * params.gamma_m;
    let near_tapped = NearPoints::new(tapped.iter().copied(), covered_m);
    let mut taps = Vec::new();
    // The ends-first layout taps this far in from an end: where the robot's side clears a wall
    // that meets the tapped one at a corner.
    let inset_m = params.fit.radius_m + grid.resolution_m;
    for (segment, anchors) in segments.iter().zip(&anchors) {
        let layout = if params.segment_ends {
            let ends = real_ends(grid, segment, inset_m);
            ends_first_extension(segment.length_m, params.gamma_m, anchors, ends)
        } else {
            extension_offsets(segment.length_m, params.gamma_m, anchors)
        };
        for along in layout {
            let index = segment
                .along_m
                .iter()
                .position(|a| *a >= along - grid.resolution_m / 2.0)
                .unwrap_or(segment.path.len() - 1);
            let (tangent, normal) = frame(grid, segment, index);
            let (x, y) = grid.coords(segment.path[index]);
            let centre = grid.centre(x as f64, y as f64);
            let surface = offset(centre, normal, grid.resolution_m / 2.0);
            // A tap already made nearby covers this point, whatever segment it was planned on:
            // as the map grows, the same boundary is cut into segments differently, and a
            // piece that holds no anchor of its own would otherwise be tapped again.
            if near_tapped
                .around(surface, covered_m)
                .any(|t| tapped[t].distance_to(&surface) < covered_m)
            {
                continue;
            }
            let (tap_point, approach) = approach_pose(
                grid,
                surface,
                tangent,
                normal,
                params,
                reachable,
                clearance_m,
            )
            .map_or((surface, None), |(p, a)| (p, Some(a)));
            taps.push(TapPoint {
                segment: segment.id,
                along_m: along,
                tap_point,
                tap_yaw_rad: (-normal.y_m).atan2(-normal.x_m),
                approach,
            });
        }
    }
    taps
}

fn offset(point: Point2, direction: Point2, distance: f64) -> Point2 {
    Point2::new(
        point.x_m + direction.x_m * distance,
        point.y_m + direction.y_m * distance,
    )
}

/// Unit tangent along the segment at path index `i`, and the unit normal pointing into free
/// space.
fn frame(grid: &ClassifiedGrid, segment: &Segment, i: usize) -> (Point2, Point2) {
    const SPAN: usize = 3;
    let (ax, ay) = grid.coords(segment.path[i.saturating_sub(SPAN)]);
    let (bx, by) = grid.coords(segment.path[(i + SPAN).min(segment.path.len() - 1)]);
    let (cx, cy) = grid.coords(segment.path[i]);
    // The free side: the mean direction to free neighbours of the cell.
    let (mut fx, mut fy) = (0.0, 0.0);
    for (dx, dy) in NEIGHBOURS_8 {
        if grid.class(cx + dx, cy + dy) == CellClass::Free {
            fx += dx as f64;
            fy += dy as f64;
        }
    }
    let (tx, ty) = ((bx - ax) as f64, (by - ay) as f64);
    let tangent_length = tx.hypot(ty);
    if tangent_length < 1e-9 {
        let free_length = fx.hypot(fy).max(1e-9);
        let normal = Point2::new(fx / free_length, fy / free_length);
        return (Point2::new(-normal.y_m, normal.x_m), normal);
    }
    let tangent = Point2::new(tx / tangent_length, ty / tangent_length);
    let mut normal = Point2::new(-tangent.y_m, tangent.x_m);
    if normal.x_m * fx + normal.y_m * fy < 0.0 {
        normal = Point2::new(-normal.x_m, -normal.y_m);
    }
    (tangent, normal)
}

/// The first pose (standoff × {1, 1.25, 1.5, 0.8}, shifted along the boundary by 0, ±2, ±4
/// cells) that is free, clear of obstacles by the robot radius (the clearance of [`crate::fit`]) and reachable. Returns the
/// (possibly shifted) tap point with it.
fn approach_pose(
    grid: &ClassifiedGrid,
    surface: Point2,
    tangent: Point2,
    normal: Point2,
    params: TapParams,
    reachable: Option<&DistanceField>,
    clearance_m: &[f64],
) -> Option<(Point2, Pose2D)> {
    let yaw = (-normal.y_m).atan2(-normal.x_m);
    for factor in [1.0, 1.25, 1.5, 0.8] {
        for shift_cells in [0.0, 2.0, -2.0, 4.0, -4.0] {
            let tap_point = offset(surface, tangent, shift_cells * grid.resolution_m);
            let base = offset(tap_point, normal, params.standoff_m * factor);
            let Some((x, y)) = grid.cell_of(base) else {
                continue;
            };
            if grid.class(x, y) != CellClass::Free {
                continue;
            }
            if let Some(reachable) = reachable {
                if !reachable.reached(grid.index(x, y)) {
                    continue;
                }
            }
            if params.fit.passable(clearance_m[grid.index(x, y)], false) {
                return Some((tap_point, Pose2D::new(base.x_m, base.y_m, yaw)));
            }
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn short_segments_get_their_midpoint_long_ones_gamma_spacing() {
        assert_eq!(tap_offsets(1.4, 1.0), vec![0.7]);
        assert_eq!(tap_offsets(3.0, 1.0), vec![0.5, 1.5, 2.5]);
        let offsets = tap_offsets(10.2, 2.0);
        assert_eq!(offsets.len(), 5);
        for pair in offsets.windows(2) {
            assert!((pair[1] - pair[0] - 2.0).abs() < 1e-9);
        }
        assert!((offsets[0] - (10.2 - offsets[4])).abs() < 1e-9, "centred");
    }

    #[test]
    fn a_grown_segment_is_tapped_only_where_it_is_new() {
        // Tapped at 0.5 and 1.5 m when it was 2 m long; now it is 5 m.
        assert_eq!(
            extension_offsets(5.0, 1.0, &[0.5, 1.5]),
            vec![2.5, 3.5, 4.5]
        );
        // A gap of 3 m between two taps gets two more; short gaps none.
        assert_eq!(extension_offsets(4.0, 1.0, &[0.5, 3.5]), vec![1.5, 2.5]);
        assert_eq!(extension_offsets(2.0, 1.0, &[0.6, 1.6]), Vec::<f64>::new());
        // Growth at the start too.
        assert_eq!(extension_offsets(3.0, 1.0, &[2.5]), vec![0.5, 1.5]);
        assert_eq!(extension_offsets(3.0, 1.0, &[]), tap_offsets(3.0, 1.0));
    }

    fn close(got: &[f64], want: &[f64]) -> bool {
        got.len() == want.len() && got.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-9)
    }

    #[test]
    fn ends_first_taps_in_from_each_real_end_and_evenly_between() {
        let both = Ends {
            inset_m: 0.25,
            start: true,
            end: true,
        };
        // 3.5 m: ends at 0.25 and 3.25, the 3 m between in three steps.
        let got = ends_first_offsets(3.5, 1.0, both);
        assert!(close(&got, &[0.25, 1.25, 2.25, 3.25]), "{got:?}");
        // 1.0 m: just the two ends; 0.6 m, too short for two taps γ/2 apart: the midpoint.
        assert!(close(&ends_first_offsets(1.0, 1.0, both), &[0.25, 0.75]));
        assert!(close(&ends_first_offsets(0.6, 1.0, both), &[0.3]));
        // One real end: from it γ apart towards where the map stops; none: the paper's layout.
        let start_only = Ends { end: false, ..both };
        let got = ends_first_offsets(2.6, 1.0, start_only);
        assert!(close(&got, &[0.25, 1.25, 2.25]), "{got:?}");
        let end_only = Ends {
            start: false,
            ..both
        };
        let got = ends_first_offsets(2.6, 1.0, end_only);
        assert!(close(&got, &[0.35, 1.35, 2.35]), "{got:?}");
        let neither = Ends {
            start: false,
            end: false,
            ..both
        };
        assert_eq!(ends_first_offsets(3.0, 1.0, neither), tap_offsets(3.0, 1.0));
    }

    #[test]
    fn a_grown_segment_gets_its_new_real_end_tapped() {
        let both = Ends {
            inset_m: 0.25,
            start: true,
            end: true,
        };
        // Tapped at 0.25 and 1.25 when it ran into unknown at 1.5 m; now 4.1 m and ending in
        // a corner: the continuation γ apart, and the end's tap, which a new point between it
        // and the end gives way to.
        let got = ends_first_extension(4.1, 1.0, &[0.25, 1.25], both);
        assert!(close(&got, &[2.25, 3.25, 3.85]), "{got:?}");
        let got = ends_first_extension(4.3, 1.0, &[0.25, 1.25], both);
        assert!(close(&got, &[2.25, 3.25, 4.05]), "{got:?}");
        // No taps yet: the ends-first layout.
        assert!(close(
            &ends_first_extension(3.5, 1.0, &[], both),
            &ends_first_offsets(3.5, 1.0, both)
        ));
        // An end that is not real gets the plain continuation.
        let start_only = Ends { end: false, ..both };
        assert_eq!(
            ends_first_extension(4.1, 1.0, &[0.25, 1.25], start_only),
            extension_offsets(4.1, 1.0, &[0.25, 1.25])
        );
    }
}
