//! Components split at corners into segments (Algorithm 1, lines 13–16), each ordered into a
//! polyline of boundary cells.

use std::collections::VecDeque;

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
    // Per graph node: cut at a corner, already in a piece, and the last piece it belonged to.
    let nodes = boundary.cell_count();
    let mut cut = vec![false; nodes];
    for corner in corners {
        for dy in -cut_radius_cells..=cut_radius_cells {
            for dx in -cut_radius_cells..=cut_radius_cells {
                let (x, y) = (corner.x + dx, corner.y + dy);
                if x >= 0 && y >= 0 && x < grid.width as i32 && y < grid.height as i32 {
                    if let Some(node) = boundary.node_index(grid.index(x, y)) {
                        cut[node as usize] = true;
                    }
                }
            }
        }
    }
    let mut segments = Vec::new();
    let mut seen = vec![false; nodes];
    let mut search = PieceSearch::new(nodes);
    let mut piece_number = 0u32;
    for (component_index, component) in boundary.components.iter().enumerate() {
        let mut pieces: Vec<(u32, Vec<u32>)> = Vec::new();
        for &start_cell in component {
            let Some(start) = boundary.node_index(start_cell) else {
                continue;
            };
            if cut[start as usize] || seen[start as usize] {
                continue;
            }
            // One piece: the boundary cells reachable from `start` without crossing a cut.
            piece_number += 1;
            let mut piece = Vec::new();
            let mut queue = VecDeque::from([start]);
            seen[start as usize] = true;
            while let Some(node) = queue.pop_front() {
                piece.push(node);
                search.piece_of[node as usize] = piece_number;
                for next in boundary.node_neighbours(node) {
                    if !cut[next as usize] && !seen[next as usize] {
                        seen[next as usize] = true;
                        queue.push_back(next);
                    }
                }
            }
            if piece.len() >= min_cells {
                pieces.push((piece_number, piece));
            }
        }
        if pieces.is_empty() {
            // A small object (a bin, a post) whose corners leave no piece: the whole component
            // is one segment, so it still gets its tap.
            piece_number += 1;
            let piece: Vec<u32> = component
                .iter()
                .filter_map(|cell| boundary.node_index(*cell))
                .collect();
            for node in &piece {
                search.piece_of[*node as usize] = piece_number;
            }
            pieces.push((piece_number, piece));
        }
        for (piece_number, piece) in pieces {
            let far_end = search.run(boundary, piece_number, piece[0]);
            let other_end = search.run(boundary, piece_number, far_end);
            let mut path = vec![boundary.cell_of_node(other_end)];
            let mut node = other_end;
            while let Some(parent) = search.parent(node) {
                path.push(boundary.cell_of_node(parent));
                node = parent;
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

/// Breadth-first searches within one piece, with per-node arrays kept between searches.
struct PieceSearch {
    /// The piece number each node last belonged to (0: none yet).
    piece_of: Vec<u32>,
    /// The search number that last reached each node, and the parent it was reached from.
    reached_in: Vec<u32>,
    parent_of: Vec<u32>,
    search_number: u32,
}

impl PieceSearch {
    fn new(nodes: usize) -> Self {
        Self {
            piece_of: vec![0; nodes],
            reached_in: vec![0; nodes],
            parent_of: vec![u32::MAX; nodes],
            search_number: 0,
        }
    }

    /// Breadth-first over piece `piece` from `start`: the last node reached (a farthest one).
    /// Afterwards `parent` walks back from any reached node to `start`.
    fn run(&mut self, boundary: &Boundary, piece: u32, start: u32) -> u32 {
        self.search_number += 1;
        let number = self.search_number;
        self.reached_in[start as usize] = number;
        self.parent_of[start as usize] = u32::MAX;
        let mut queue = VecDeque::from([start]);
        let mut last = start;
        while let Some(node) = queue.pop_front() {
            last = node;
            for next in boundary.node_neighbours(node) {
                let n = next as usize;
                if self.piece_of[n] == piece && self.reached_in[n] != number {
                    self.reached_in[n] = number;
                    self.parent_of[n] = node;
                    queue.push_back(next);
                }
            }
        }
        last
    }

    fn parent(&self, node: u32) -> Option<u32> {
        let parent = self.parent_of[node as usize];
        (parent != u32::MAX).then_some(parent)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{
        boundary::tests::draw,
        corners::{good_features_to_track, CornerParams},
    };

    #[test]
    fn a_small_object_cut_to_nothing_by_its_corners_is_still_one_segment() {
        // A 4 × 4 post in a room: its corners' cuts leave pieces shorter than `min_cells`.
        let mut rows = vec!["..............".to_string(); 12];
        for row in rows.iter_mut().skip(4).take(4) {
            row.replace_range(5..9, "####");
        }
        let rows: Vec<&str> = rows.iter().map(String::as_str).collect();
        let grid = draw(&rows);
        let boundary = Boundary::extract(&grid, 4);
        assert_eq!(boundary.components.len(), 1);
        let corners = good_features_to_track(
            &grid,
            CornerParams {
                quality_level: 0.01,
                min_distance_cells: 2.0,
                block_size: 3,
                max_corners: 0,
            },
        );
        assert_eq!(corners.len(), 4, "{corners:?}");
        let segments = split(&grid, &boundary, &corners, 1, 3);
        assert_eq!(segments.len(), 1, "the whole post, once");
        assert_eq!(segments[0].component, 0);
        assert!(segments[0].path.len() >= 6, "{:?}", segments[0].path);
    }
}
