//! What a newer map shows that an older one did not, near a place: the boundary cells (as
//! [`crate::boundary`] has them, on the grid classified and bridged as the planner does) that
//! are new. A tour planned on the older map knows nothing of them; enough of them near where the
//! robot has been tapping say that the tour is worth planning again before it leaves.

use tapmap_schemas::{OccupancyGrid, Point2, Pose2D};

use crate::grid::{ClassifiedGrid, Thresholds};

/// A map-frame rectangle, metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Window {
    pub min: Point2,
    pub max: Point2,
}

impl Window {
    /// The smallest window holding `points`, grown by `margin_m` on every side; `None` for no
    /// points.
    pub fn around(points: impl IntoIterator<Item = Point2>, margin_m: f64) -> Option<Self> {
        let mut points = points.into_iter();
        let first = points.next()?;
        let (mut min, mut max) = (first, first);
        for point in points {
            min = Point2::new(min.x_m.min(point.x_m), min.y_m.min(point.y_m));
            max = Point2::new(max.x_m.max(point.x_m), max.y_m.max(point.y_m));
        }
        Some(Self {
            min: Point2::new(min.x_m - margin_m, min.y_m - margin_m),
            max: Point2::new(max.x_m + margin_m, max.y_m + margin_m),
        })
    }
}

/// The cells of `grid` inside `window` (clipped to the grid) and one more on every side, so
/// that bridging and the boundary test see their neighbours: classified and bridged as the
/// planner classifies the whole grid. `None` when the window misses the grid.
fn classified_window(
    grid: &OccupancyGrid,
    thresholds: Thresholds,
    window: Window,
) -> Option<ClassifiedGrid> {
    let resolution_m = grid.resolution_m as f64;
    if resolution_m <= 0.0 || grid.width == 0 || grid.height == 0 {
        return None;
    }
    let to_cell = |metres: f64, origin: f64| ((metres - origin) / resolution_m).floor();
    let clip = |cell: f64, size: u32| cell.clamp(0.0, size as f64 - 1.0) as u32;
    let (x0, x1) = (
        to_cell(window.min.x_m, grid.origin.x_m) - 2.0,
        to_cell(window.max.x_m, grid.origin.x_m) + 2.0,
    );
    let (y0, y1) = (
        to_cell(window.min.y_m, grid.origin.y_m) - 2.0,
        to_cell(window.max.y_m, grid.origin.y_m) + 2.0,
    );
    if x1 < 0.0 || y1 < 0.0 || x0 >= grid.width as f64 || y0 >= grid.height as f64 {
        return None;
    }
    let (x0, x1) = (clip(x0, grid.width), clip(x1, grid.width));
    let (y0, y1) = (clip(y0, grid.height), clip(y1, grid.height));
    let (width, height) = (x1 - x0 + 1, y1 - y0 + 1);
    let bytes = grid.cell_bytes();
    let mut cells = Vec::with_capacity(width as usize * height as usize);
    for y in y0..=y1 {
        let start = (y as usize) * grid.width as usize + x0 as usize;
        cells.extend(
            bytes[start..start + width as usize]
                .iter()
                .map(|b| *b as i8),
        );
    }
    let origin = Pose2D::new(
        grid.origin.x_m + x0 as f64 * resolution_m,
        grid.origin.y_m + y0 as f64 * resolution_m,
        0.0,
    );
    let cropped = OccupancyGrid::new(
        grid.stamp_ns,
        grid.resolution_m,
        width,
        height,
        origin,
        cells,
    )
    .ok()?;
    Some(ClassifiedGrid::new(&cropped, thresholds).bridged())
}

/// How many boundary cells `after` has inside `window` where `before` had none (the cell of
/// `before` holding the same map-frame point is not a boundary cell, or lies off its grid).
/// The two grids may differ in size, origin and resolution (a SLAM that grew its map).
pub fn new_boundary_cells(
    before: &OccupancyGrid,
    after: &OccupancyGrid,
    thresholds: Thresholds,
    window: Window,
) -> usize {
    let Some(now) = classified_window(after, thresholds, window) else {
        return 0;
    };
    let then = classified_window(before, thresholds, window);
    let mut count = 0;
    // The crop's outer cells lie outside the window (or on the grid's own edge, where there
    // is nothing beyond): their neighbours are all there.
    for y in 0..now.height as i32 {
        for x in 0..now.width as i32 {
            let centre = now.centre(x as f64, y as f64);
            if centre.x_m < window.min.x_m
                || centre.x_m > window.max.x_m
                || centre.y_m < window.min.y_m
                || centre.y_m > window.max.y_m
                || !now.is_boundary(x, y)
            {
                continue;
            }
            let was = then.as_ref().and_then(|then| {
                then.cell_of(centre)
                    .map(|(bx, by)| then.is_boundary(bx, by))
            });
            if was != Some(true) {
                count += 1;
            }
        }
    }
    count
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 10 m × 6 m room at 0.05 m: free inside, walls on every side, unknown right of
    /// `seen_to_m` (walls there unseen too).
    fn room(seen_to_m: f64, origin_x_m: f64) -> OccupancyGrid {
        let (width, height) = (200u32, 120u32);
        let mut cells = vec![-1i8; (width * height) as usize];
        for y in 0..height {
            for x in 0..width {
                let x_m = origin_x_m + (x as f64 + 0.5) * 0.05;
                if x_m > seen_to_m {
                    continue;
                }
                let wall = x == 0 || y == 0 || x == width - 1 || y == height - 1;
                cells[(y * width + x) as usize] = if wall { 100 } else { 0 };
            }
        }
        OccupancyGrid::new(
            0,
            0.05,
            width,
            height,
            Pose2D::new(origin_x_m, 0.0, 0.0),
            cells,
        )
        .unwrap()
    }

    fn everywhere() -> Window {
        Window {
            min: Point2::new(-100.0, -100.0),
            max: Point2::new(100.0, 100.0),
        }
    }

    #[test]
    fn the_same_map_shows_nothing_new() {
        let map = room(5.0, 0.0);
        assert_eq!(
            new_boundary_cells(&map, &map, Thresholds::default(), everywhere()),
            0
        );
    }

    #[test]
    fn walls_seen_since_are_counted_inside_the_window_only() {
        let (before, after) = (room(5.0, 0.0), room(20.0, 0.0));
        // From x = 5 m on, the top and bottom walls (5 m each, 100 cells) and the far wall
        // (118 cells between them, its corners counted with the long walls) are new.
        let all = new_boundary_cells(&before, &after, Thresholds::default(), everywhere());
        assert!((300..=330).contains(&all), "{all}");
        // A window on the left half sees none of it; one over x 7–8 m sees 2 × 20 cells.
        let left = Window {
            min: Point2::new(0.0, 0.0),
            max: Point2::new(4.5, 6.0),
        };
        assert_eq!(
            new_boundary_cells(&before, &after, Thresholds::default(), left),
            0
        );
        let strip = Window {
            min: Point2::new(7.0, -1.0),
            max: Point2::new(8.0, 7.0),
        };
        let cells = new_boundary_cells(&before, &after, Thresholds::default(), strip);
        assert!((38..=42).contains(&cells), "{cells}");
        // The other way round, only the two cells bridging each long wall's end to the
        // unknown beyond it (they read as wall) are new: walls lost are not walls to tap.
        let lost = new_boundary_cells(&after, &before, Thresholds::default(), everywhere());
        assert!(lost <= 4, "{lost}");
    }

    #[test]
    fn grids_of_different_extent_are_compared_by_position() {
        // The same room, the newer grid shifted by 2 m (a SLAM that grew its map leftwards):
        // cells at the same place are compared, so only what lies beyond the older grid's
        // edge (its unknown margin included) is new.
        let before = room(100.0, 0.0);
        let shifted = room(100.0, -2.0);
        let cells = new_boundary_cells(&before, &shifted, Thresholds::default(), everywhere());
        // New: the shifted room's left wall (x = -2 m, 120 cells), its long walls from -2 m to
        // 0 m (2 × 39) and its right wall at 8 m, on what was the older room's floor (118).
        // The older room's walls right of 8 m and at x = 0 are gone, not new.
        assert!((305..=325).contains(&cells), "{cells}");
    }
}
