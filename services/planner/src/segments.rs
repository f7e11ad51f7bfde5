//! Components split at corners into segments (Algorithm 1, lines 13–16), each ordered into a
//! polyline of boundary cells.

use std::collections::{HashSet, VecDeque};

use crate::{boundary::Boundary, corners::Corner, grid::ClassifiedGrid};

/// One side of an object, or a stretch of wall: boundary cells in order along it.
#[derive(Debug, Clone, PartialEq)]
pub struct Segment {
    /// Position in the planner's output (stable for a given map and parameters).
    pub id: u64,
    /// Index of the boundary component it came from.
    pub component: usize,
    /// Grid cell indices along the segment, end to end.
    pub path: Vec<usize>,
    /// Arc length at each path cell, metres from the first.
    pub along_m: Vec<f64>,
    pub length_m: f64,
    /// Map-frame centres of the first and last path cells.
    pub start: tapmap_schemas::Point2,
    pub end: tapmap_schemas::Point2,
}

/// Cuts every component at its corners (boundary cells within `cut_radius_cells` of a corner
/// are removed) and orders each remaining piece of at least `min_cells` cells.
pub fn split(
    grid: &ClassifiedGrid,
    boundary: &Boundary,
    corners: &[Corner],
    cut_radius_cells: i32,
    min_cells: usize,
) -> Vec<Segment> {
    let mut cut: HashSet<usize> = HashSet::new();
    for corner in corners {
        for dy in -cut_radius_cells..=cut_radius_cells {
            for dx in -cut_radius_cells..=cut_radius_cells {
                let (x, y) = (corner.x + dx, corner.y + dy);
                if x >= 0 && y >= 0 && x < grid.width as i32 && y < grid.height as i32 {
                    let cell = grid.index(x, y);
                    if boundary.node(cell).is_some() {
                        cut.insert(cell);
                    }
                }
            }
        }
    }
    let mut segments = Vec::new();
    let mut seen: HashSet<usize> = HashSet::new();
    for (component_index, component) in boundary.components.iter().enumerate() {
        for &start in component {
            if cut.contains(&start) || seen.contains(&start) {
                continue;
            }
            // One piece: the boundary cells reachable from `start` without crossing a cut.
            let mut piece = Vec::new();
            let mut queue = VecDeque::from([start]);
            seen.insert(start);
            while let Some(cell) = queue.pop_front() {
                piece.push(cell);
                for next in boundary.neighbours(cell) {
                    if !cut.contains(&next) && seen.insert(next) {
                        queue.push_back(next);
                    }
                }
            }
            if piece.len() < min_cells {
                continue;
            }
            let members: HashSet<usize> = piece.iter().copied().collect();
            let (far_end, _) = bfs(boundary, &members, piece[0]);
            let (other_end, parents) = bfs(boundary, &members, far_end);
            let mut path = vec![other_end];
            while let Some(&parent) = parents.get(path.last().unwrap_or(&other_end)) {
                path.push(parent);
            }
            let mut along_m = Vec::with_capacity(path.len());
            let mut length = 0.0;
            for (i, cell) in path.iter().enumerate() {
                if i > 0 {
                    let (ax, ay) = grid.coords(path[i - 1]);
                    let (bx, by) = grid.coords(*cell);
                    length += if ax != bx && ay != by {
                        std::f64::consts::SQRT_2
                    } else {
                        1.0
                    } * grid.resolution_m;
                }
                along_m.push(length);
            }
            let centre = |cell: usize| {
                let (x, y) = grid.coords(cell);
                grid.centre(x as f64, y as f64)
            };
            segments.push(Segment {
                id: segments.len() as u64,
                start: centre(path[0]),
                end: centre(path[path.len() - 1]),
                component: component_index,
                path,
                along_m,
                // A segment of one cell still covers one cell's width.
                length_m: length + grid.resolution_m,
            });
        }
    }
    segments
}

/// Breadth-first over `members` from `start`: the last cell reached (a farthest one) and each
/// reached cell's parent.
fn bfs(
    boundary: &Boundary,
    members: &HashSet<usize>,
    start: usize,
) -> (usize, std::collections::HashMap<usize, usize>) {
    let mut parents = std::collections::HashMap::new();
    let mut visited = HashSet::from([start]);
    let mut queue = VecDeque::from([start]);
    let mut last = start;
    while let Some(cell) = queue.pop_front() {
        last = cell;
        for next in boundary.neighbours(cell) {
            if members.contains(&next) && visited.insert(next) {
                parents.insert(next, cell);
                queue.push_back(next);
            }
        }
    }
    (last, parents)
}
