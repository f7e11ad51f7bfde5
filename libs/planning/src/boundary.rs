//! Boundary cells, the boundary graph, and its connected components (Algorithm 1, lines 6–12).

use petgraph::{
    graph::{NodeIndex, UnGraph},
    unionfind::UnionFind,
};

use crate::grid::{CellClass, ClassifiedGrid};

/// No node: the cell is not on the boundary.
const NONE: u32 = u32::MAX;

/// The boundary of a grid: every occupied cell with a free 8-neighbour, as a graph whose edges
/// join 8-neighbouring boundary cells.
pub struct Boundary {
    /// Node weights are grid cell indices.
    pub graph: UnGraph<usize, ()>,
    /// Grid cell index -> node index + 1 (0 off the boundary).
    node_of_cell: Vec<u32>,
    /// Connected components with at least σ cells, each a list of grid cell indices, in a
    /// deterministic order (by their smallest cell index).
    pub components: Vec<Vec<usize>>,
    /// Components dropped for being shorter than σ.
    pub dropped_components: usize,
}

impl Boundary {
    pub fn extract(grid: &ClassifiedGrid, sigma_cells: usize) -> Self {
        let mut graph = UnGraph::<usize, ()>::default();
        // Zeroed memory comes lazily from the OS: only pages holding boundary cells are touched.
        let mut node_of_cell = vec![0u32; grid.len()];
        let (width, height) = (grid.width as i32, grid.height as i32);
        // Row by row, so nodes come in cell order.
        let classes = grid.classes();
        let row = width as usize;
        for y in 0..height {
            for x in 0..width {
                let index = grid.index(x, y);
                if classes[index] != CellClass::Occupied {
                    continue;
                }
                let interior = x > 0 && y > 0 && x + 1 < width && y + 1 < height;
                let touches_free = if interior {
                    // Neighbours by index offset, no bounds checks needed.
                    [
                        index - row - 1,
                        index - row,
                        index - row + 1,
                        index - 1,
                        index + 1,
                        index + row - 1,
                        index + row,
                        index + row + 1,
                    ]
                    .iter()
                    .any(|n| classes[*n] == CellClass::Free)
                } else {
                    grid.has_neighbour(x, y, CellClass::Free)
                };
                if touches_free {
                    node_of_cell[index] = graph.add_node(index).index() as u32 + 1;
                }
            }
        }
        // Each edge once: to the right, and to the three neighbours in the next row.
        let mut sets = UnionFind::<u32>::new(graph.node_count());
        for node in graph.node_indices().collect::<Vec<_>>() {
            let index = graph[node];
            let (x, y) = (
                (index % grid.width as usize) as i32,
                (index / grid.width as usize) as i32,
            );
            for (dx, dy) in [(1, 0), (-1, 1), (0, 1), (1, 1)] {
                let (nx, ny) = (x + dx, y + dy);
                if nx < 0 || ny < 0 || nx >= width || ny >= height {
                    continue;
                }
                if let Some(other) = node_of_cell[grid.index(nx, ny)].checked_sub(1) {
                    graph.add_edge(node, NodeIndex::new(other as usize), ());
                    sets.union(node.index() as u32, other);
                }
            }
        }
        // Connected components: nodes are in cell order, so each component's cells come sorted
        // and components are numbered by their smallest cell.
        let mut component_of_root = vec![NONE; graph.node_count()];
        let mut components: Vec<Vec<usize>> = Vec::new();
        for node in graph.node_indices() {
            let root = sets.find_mut(node.index() as u32) as usize;
            if component_of_root[root] == NONE {
                component_of_root[root] = components.len() as u32;
                components.push(Vec::new());
            }
            components[component_of_root[root] as usize].push(graph[node]);
        }
        let total = components.len();
        components.retain(|cells| cells.len() >= sigma_cells);
        Self {
            dropped_components: total - components.len(),
            graph,
            node_of_cell,
            components,
        }
    }

    /// The graph node of a boundary cell.
    pub fn node(&self, cell: usize) -> Option<NodeIndex> {
        match self.node_of_cell.get(cell) {
            Some(&node) if node != 0 => Some(NodeIndex::new(node as usize - 1)),
            _ => None,
        }
    }

    /// Boundary cells adjacent (8-connected) to a boundary cell.
    pub fn neighbours(&self, cell: usize) -> impl Iterator<Item = usize> + '_ {
        self.node(cell)
            .into_iter()
            .flat_map(move |node| self.graph.neighbors(node).map(move |n| self.graph[n]))
    }

    /// The grid cell of graph node `node`.
    pub fn cell_of_node(&self, node: u32) -> usize {
        self.graph[NodeIndex::new(node as usize)]
    }

    /// The graph node of a boundary cell, as a plain index (for per-node arrays).
    pub fn node_index(&self, cell: usize) -> Option<u32> {
        self.node(cell).map(|node| node.index() as u32)
    }

    /// Graph nodes adjacent to graph node `node`.
    pub fn node_neighbours(&self, node: u32) -> impl Iterator<Item = u32> + '_ {
        self.graph
            .neighbors(NodeIndex::new(node as usize))
            .map(|n| n.index() as u32)
    }

    pub fn cell_count(&self) -> usize {
        self.graph.node_count()
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::grid::Thresholds;
    use tapmap_schemas::{OccupancyGrid, Pose2D};

    /// Builds a grid from rows drawn top row first: '#' occupied, '.' free, '?' unknown.
    pub(crate) fn draw(rows: &[&str]) -> ClassifiedGrid {
        let height = rows.len() as u32;
        let width = rows[0].len() as u32;
        let mut cells = vec![-1i8; (width * height) as usize];
        for (row_from_top, row) in rows.iter().enumerate() {
            let y = height as usize - 1 - row_from_top;
            for (x, c) in row.chars().enumerate() {
                cells[y * width as usize + x] = match c {
                    '#' => 100,
                    '.' => 0,
                    _ => -1,
                };
            }
        }
        let grid = OccupancyGrid::new(0, 0.1, width, height, Pose2D::default(), cells).unwrap();
        ClassifiedGrid::new(&grid, Thresholds::default())
    }

    #[test]
    fn boundary_cells_touch_free_space_and_short_components_drop() {
        let grid = draw(&[
            "##########",
            "#........#",
            "#...#....#",
            "#........#",
            "##########",
        ]);
        let boundary = Boundary::extract(&grid, 1);
        // The room's wall (its corners see a free cell diagonally) and the one-cell obstacle.
        assert_eq!(boundary.components.len(), 2);
        assert_eq!(boundary.components[0].len(), 10 + 10 + 3 + 3);
        assert_eq!(boundary.components[1].len(), 1);
        let sigma = Boundary::extract(&grid, 2);
        assert_eq!(sigma.components.len(), 1);
        assert_eq!(sigma.dropped_components, 1);
    }

    #[test]
    fn occupied_next_to_unknown_only_is_not_boundary() {
        let grid = draw(&["????", "?##?", "....", "...."]);
        let boundary = Boundary::extract(&grid, 1);
        assert_eq!(boundary.cell_count(), 2);
        let grid = draw(&["????", "?##?", "????"]);
        assert_eq!(Boundary::extract(&grid, 1).cell_count(), 0);
    }
}
