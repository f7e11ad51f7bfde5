//! A* over a grid's cells, with its bookkeeping in flat arrays kept from one search to the next.
//!
//! The same search as pathfinding's `astar`, step for step: the same heap, ordered the same way
//! (smallest estimate first, then the larger cost), fed the same pushes in the same order, so it
//! pops the same cells, ties included, and returns the same path. What differs is where a cell's
//! best cost and parent live: pathfinding keeps them in a hash map keyed by the node, which on a
//! large floor was most of the simulated navigation's time (each drive replans every half metre,
//! and a search that fails covers all it can reach). Here they are arrays indexed by cell, kept
//! by the map being searched and marked valid for the current search by a generation number, so
//! a search touches only the cells it reaches and allocates nothing once the arrays have grown
//! to the map.
//!
//! `tests` checks it against pathfinding's `astar` on random grids.

use std::{cmp::Ordering, collections::BinaryHeap, sync::Mutex};

const NO_PARENT: u32 = u32::MAX;

/// A cell's eight neighbours as (dx, dy), in the order the navigation has always tried them
/// (the order decides between paths of equal cost).
pub(crate) const NEIGHBOURS: [(i64, i64); 8] = [
    (1, 0),
    (-1, 0),
    (0, 1),
    (0, -1),
    (1, 1),
    (1, -1),
    (-1, 1),
    (-1, -1),
];

/// A path cost as the search holds it. Searches run in `u32` (a heap entry of 12 bytes
/// instead of 24: the heap's sifting is most of a search's time) and again in `u64` in the
/// rare search whose costs outgrow it; the values, so the comparisons, so the pops, are the
/// same either way.
trait Cost: Copy + Ord + Default {
    fn narrow(value: u64) -> Option<Self>;
    fn widen(self) -> u64;
    fn checked_add(self, other: Self) -> Option<Self>;
}

impl Cost for u32 {
    fn narrow(value: u64) -> Option<Self> {
        u32::try_from(value).ok()
    }

    fn widen(self) -> u64 {
        self as u64
    }

    fn checked_add(self, other: Self) -> Option<Self> {
        u32::checked_add(self, other)
    }
}

impl Cost for u64 {
    fn narrow(value: u64) -> Option<Self> {
        Some(value)
    }

    fn widen(self) -> u64 {
        self
    }

    fn checked_add(self, other: Self) -> Option<Self> {
        u64::checked_add(self, other)
    }
}

/// A heap entry, ordered as pathfinding's `SmallestCostHolder`: the cell does not take part.
struct Holder<C> {
    estimated_cost: C,
    cost: C,
    cell: u32,
}

impl<C: Cost> PartialEq for Holder<C> {
    fn eq(&self, other: &Self) -> bool {
        self.estimated_cost == other.estimated_cost && self.cost == other.cost
    }
}

impl<C: Cost> Eq for Holder<C> {}

impl<C: Cost> PartialOrd for Holder<C> {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl<C: Cost> Ord for Holder<C> {
    fn cmp(&self, other: &Self) -> Ordering {
        other
            .estimated_cost
            .cmp(&self.estimated_cost)
            .then(self.cost.cmp(&other.cost))
    }
}

/// The per-cell costs and the heap of one cost type.
struct Lanes<C> {
    cost: Vec<C>,
    heap: BinaryHeap<Holder<C>>,
}

impl<C> Default for Lanes<C> {
    fn default() -> Self {
        Self {
            cost: Vec::new(),
            heap: BinaryHeap::new(),
        }
    }
}

/// One search's state. A cell's cost and `parent` hold for this search only where its
/// `stamp` equals `generation`.
#[derive(Default)]
struct Scratch {
    stamp: Vec<u32>,
    parent: Vec<u32>,
    generation: u32,
    narrow: Lanes<u32>,
    wide: Lanes<u64>,
}

/// What a search needs of the scratch for cost type `C`.
struct Search<'a, C> {
    stamp: &'a mut Vec<u32>,
    parent: &'a mut Vec<u32>,
    generation: u32,
    lanes: &'a mut Lanes<C>,
}

impl Scratch {
    /// Starts a search over `cells` cells: a new generation, the arrays grown to the map.
    fn begin(&mut self, cells: usize) {
        if self.stamp.len() < cells {
            self.stamp.resize(cells, 0);
            self.parent.resize(cells, NO_PARENT);
        }
        self.generation = self.generation.wrapping_add(1);
        if self.generation == 0 {
            // After 4 billion searches: forget every stamp rather than trust a stale one.
            self.stamp.fill(0);
            self.generation = 1;
        }
    }

    fn narrow(&mut self, cells: usize) -> Search<'_, u32> {
        self.begin(cells);
        Search::new(
            &mut self.stamp,
            &mut self.parent,
            self.generation,
            &mut self.narrow,
            cells,
        )
    }

    fn wide(&mut self, cells: usize) -> Search<'_, u64> {
        self.begin(cells);
        Search::new(
            &mut self.stamp,
            &mut self.parent,
            self.generation,
            &mut self.wide,
            cells,
        )
    }
}

impl<'a, C: Cost> Search<'a, C> {
    fn new(
        stamp: &'a mut Vec<u32>,
        parent: &'a mut Vec<u32>,
        generation: u32,
        lanes: &'a mut Lanes<C>,
        cells: usize,
    ) -> Self {
        if lanes.cost.len() < cells {
            lanes.cost.resize(cells, C::default());
        }
        lanes.heap.clear();
        Self {
            stamp,
            parent,
            generation,
            lanes,
        }
    }

    fn best_cost(&self, cell: usize) -> Option<C> {
        (self.stamp[cell] == self.generation).then(|| self.lanes.cost[cell])
    }

    fn set(&mut self, cell: usize, cost: C, parent: u32) {
        self.stamp[cell] = self.generation;
        self.lanes.cost[cell] = cost;
        self.parent[cell] = parent;
    }
}

/// The arrays a map's searches share, kept by the map they search ([`crate::nav::NavMap`]), so
/// they live as long as it and are as large as it. A copy of the map starts with none; maps
/// compare equal whatever their searches left here.
#[derive(Default)]
pub(crate) struct SearchScratch(Mutex<Scratch>);

impl Clone for SearchScratch {
    fn clone(&self) -> Self {
        Self::default()
    }
}

impl PartialEq for SearchScratch {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

impl std::fmt::Debug for SearchScratch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("SearchScratch")
    }
}

/// The cheapest path from `start` to `goal` (both included) over cells `0..cells`, and its cost.
/// `successors(cell, push)` calls `push(next, step_cost)` for each cell reachable in one step,
/// always in the same order; `heuristic` must not overestimate. `None` if `goal` cannot be
/// reached.
pub(crate) fn astar(
    scratch: &SearchScratch,
    cells: usize,
    start: usize,
    goal: usize,
    mut successors: impl FnMut(usize, &mut dyn FnMut(usize, u64)),
    mut heuristic: impl FnMut(usize) -> u64,
) -> Option<(Vec<usize>, u64)> {
    if start >= cells || goal >= cells || cells > NO_PARENT as usize {
        return None;
    }
    let mut run = |scratch: &mut Scratch| {
        let narrow = scratch.narrow(cells);
        search(narrow, cells, start, goal, &mut successors, &mut heuristic).or_else(|Overflow| {
            let wide = scratch.wide(cells);
            search(wide, cells, start, goal, &mut successors, &mut heuristic)
        })
    };
    let found = match scratch.0.try_lock() {
        Ok(mut scratch) => run(&mut scratch),
        // Another thread is searching the same map (or a search panicked mid-way): this one
        // gets arrays of its own.
        Err(_) => run(&mut Scratch::default()),
    };
    // Even u64 costs overflowed: no path the navigation could use.
    found.unwrap_or(None)
}

/// A cost that does not fit the search's cost type.
struct Overflow;

fn search<C: Cost>(
    mut scratch: Search<'_, C>,
    cells: usize,
    start: usize,
    goal: usize,
    successors: &mut impl FnMut(usize, &mut dyn FnMut(usize, u64)),
    heuristic: &mut impl FnMut(usize) -> u64,
) -> Result<Option<(Vec<usize>, u64)>, Overflow> {
    scratch.set(start, C::default(), NO_PARENT);
    scratch.lanes.heap.push(Holder {
        estimated_cost: C::default(),
        cost: C::default(),
        cell: start as u32,
    });
    let mut found = Vec::with_capacity(8);
    while let Some(Holder { cost, cell, .. }) = scratch.lanes.heap.pop() {
        let cell = cell as usize;
        if cell == goal {
            let mut path = vec![goal];
            let mut at = cell;
            while scratch.parent[at] != NO_PARENT {
                at = scratch.parent[at] as usize;
                path.push(at);
            }
            path.reverse();
            return Ok(Some((path, cost.widen())));
        }
        // A cell pushed again on a cheaper way is popped once per push: only the cheapest
        // counts.
        if scratch.best_cost(cell).is_some_and(|best| cost > best) {
            continue;
        }
        found.clear();
        successors(cell, &mut |next, step| found.push((next, step)));
        for &(next, step) in &found {
            if next >= cells {
                continue;
            }
            let new_cost = C::narrow(step)
                .and_then(|step| cost.checked_add(step))
                .ok_or(Overflow)?;
            if scratch.best_cost(next).is_some_and(|best| best <= new_cost) {
                continue;
            }
            let estimated_cost = C::narrow(heuristic(next))
                .and_then(|estimate| new_cost.checked_add(estimate))
                .ok_or(Overflow)?;
            scratch.set(next, new_cost, cell as u32);
            scratch.lanes.heap.push(Holder {
                estimated_cost,
                cost: new_cost,
                cell: next as u32,
            });
        }
    }
    Ok(None)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{rngs::StdRng, Rng, SeedableRng};

    /// A random grid: blocked cells, and dearer ones (as unknown space is to the navigation).
    fn random_grid(rng: &mut StdRng, width: usize, height: usize) -> Vec<u8> {
        let blocked = rng.gen_range(0.0..0.45);
        let dear = rng.gen_range(0.0..0.4);
        (0..width * height)
            .map(|_| {
                let draw: f64 = rng.r#gen();
                if draw < blocked {
                    2
                } else if draw < blocked + dear {
                    1
                } else {
                    0
                }
            })
            .collect()
    }

    #[test]
    fn finds_the_same_paths_as_pathfindings_astar() {
        let mut rng = StdRng::seed_from_u64(7);
        // One set of arrays for every search, as a map keeps: each search must see nothing of
        // the ones before it.
        let scratch = SearchScratch::default();
        let (mut found, mut refused) = (0, 0);
        for _ in 0..300 {
            let (width, height) = (rng.gen_range(1..40), rng.gen_range(1..40));
            let grid = &random_grid(&mut rng, width, height);
            let start = rng.gen_range(0..width * height);
            let goal = rng.gen_range(0..width * height);
            let neighbours = move |cell: usize| {
                let (x, y) = ((cell % width) as i64, (cell / width) as i64);
                NEIGHBOURS
                    .into_iter()
                    .filter_map(move |(dx, dy): (i64, i64)| {
                        let (nx, ny) = (x + dx, y + dy);
                        if nx < 0 || ny < 0 || nx >= width as i64 || ny >= height as i64 {
                            return None;
                        }
                        let next = ny as usize * width + nx as usize;
                        let step = if dx != 0 && dy != 0 { 14 } else { 10 };
                        match grid[next] {
                            2 => None,
                            1 => Some((next, step * 3)),
                            _ => Some((next, step)),
                        }
                    })
            };
            let heuristic = |cell: usize| {
                let (ax, ay) = (
                    (cell % width).abs_diff(goal % width),
                    (cell / width).abs_diff(goal / width),
                );
                (ax.min(ay) * 14 + (ax.max(ay) - ax.min(ay)) * 10) as u64
            };
            let ours = astar(
                &scratch,
                width * height,
                start,
                goal,
                |cell, push| neighbours(cell).for_each(|(next, step)| push(next, step)),
                heuristic,
            );
            let theirs = pathfinding::directed::astar::astar(
                &start,
                |&cell| neighbours(cell),
                |&cell| heuristic(cell),
                |&cell| cell == goal,
            );
            assert_eq!(ours, theirs, "{width}×{height}, {start} → {goal}");
            if ours.is_some() {
                found += 1;
            } else {
                refused += 1;
            }
        }
        // Both kinds of search were exercised.
        assert!(
            found > 50 && refused > 50,
            "{found} found, {refused} refused"
        );
    }

    #[test]
    fn a_search_after_a_larger_one_sees_nothing_of_it() {
        let scratch = SearchScratch::default();
        let line = |cells: usize| {
            astar(
                &scratch,
                cells,
                0,
                cells - 1,
                |cell, push| {
                    if cell + 1 < cells {
                        push(cell + 1, 1)
                    }
                },
                |cell| (cells - 1 - cell) as u64,
            )
        };
        assert_eq!(
            line(100).map(|(path, cost)| (path.len(), cost)),
            Some((100, 99))
        );
        assert_eq!(line(5), Some(((0..5).collect(), 4)));
        // Costs beyond u32: the search runs again in u64, with the same answer.
        let dear = astar(
            &scratch,
            4,
            0,
            3,
            |cell, push| {
                if cell + 1 < 4 {
                    push(cell + 1, 3_000_000_000)
                }
            },
            |cell| (3 - cell) as u64,
        );
        assert_eq!(dear, Some(((0..4).collect(), 9_000_000_000)));
        assert_eq!(line(5), Some(((0..5).collect(), 4)));
        // Out of range: refused, not a panic.
        assert_eq!(astar(&scratch, 3, 0, 3, |_, _| {}, |_| 0), None);
    }
}
