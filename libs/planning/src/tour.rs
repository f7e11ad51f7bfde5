//! The order of the taps: an open tour from the robot through every approach pose, by path
//! length through free space (not straight lines through walls; [`crate::distances`]).
//!
//! The tour is built nearest-neighbour first, then improved by 2-opt and Or-opt moves until
//! neither finds a shorter one, then by an iterated local search. `tools/plan_speed.py
//! --tour-only` compares it with LKH-3.

/// Length of the open path `order` (node indices) under `distances`.
pub fn length(distances: &[Vec<f64>], order: &[usize]) -> f64 {
    // fold from +0.0: an empty sum of f64 is -0.0, which prints as "-0.0 m"
    order
        .windows(2)
        .fold(0.0, |total, w| total + distances[w[0]][w[1]])
}

/// Candidate moves per node: each node's nearest neighbours by path distance.
const NEIGHBOURS: usize = 10;

/// Kicks of the iterated local search per stop (at least `MIN_KICKS` in all).
const KICKS_PER_STOP: usize = 4;
const MIN_KICKS: usize = 2000;

/// Cut points of a local kick lie within this many positions of each other.
const KICK_SPAN: usize = 30;

/// Up to this many stops every kick cuts anywhere.
const ALL_KICKS_GLOBAL_UP_TO: usize = 300;

/// An open tour over nodes 0..n starting at node 0 (the robot): nearest neighbour, then 2-opt
/// and Or-opt on neighbour lists with don't-look bits to a local optimum, then an iterated local
/// search (double-bridge kicks, some with a side reversed, each repaired by the same local
/// search around its cuts and kept only when the path got shorter). Deterministic. Returns the node order, starting with 0.
pub fn solve(distances: &[Vec<f64>]) -> Vec<usize> {
    let n = distances.len();
    if n <= 2 {
        return (0..n).collect();
    }
    let neighbours = neighbour_lists(distances);
    let matrix = Matrix::new(distances);
    let mut path = Path::new(&matrix, nearest_neighbour(distances));
    let mut queue = WorkQueue::full(n);
    path.local_search(&neighbours, &mut queue);
    if n <= 4 {
        return path.order;
    }
    path.length_m = length(distances, &path.order);
    path.dirty = (usize::MAX, 0);
    let mut best_length = path.length_m;
    let mut best_order = path.order.clone();
    let mut seed = 0x9E37_79B9_7F4A_7C15u64;
    let mut random = move |bound: usize| {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed % bound.max(1) as u64) as usize
    };
    let kicks = (KICKS_PER_STOP * n).max(MIN_KICKS);
    // On short paths every kick cuts anywhere; on long ones every fourth, since repairing a
    // kick that cuts anywhere costs the local search more the longer the path.
    let global_every = if n <= ALL_KICKS_GLOBAL_UP_TO { 1 } else { 4 };
    let span = KICK_SPAN.min((n - 1) / 3).max(1);
    for kick in 0..kicks {
        // Double bridge on positions 1..n: A B C D -> A C B D, B and C now and then reversed.
        // Kicks that cut anywhere make the changes of order no short move reaches (a cluster of
        // stops visited elsewhere, two wings visited in the other order); on long paths most
        // kicks keep B and C short, a local change the local search repairs around.
        let (a, b, c) = if kick % global_every == global_every - 1 {
            let mut cuts = [1 + random(n - 1), 1 + random(n - 1), 1 + random(n)];
            cuts.sort_unstable();
            (cuts[0], cuts[1], cuts[2])
        } else {
            let a = 1 + random(n - 1);
            let b = a + 1 + random(span);
            (a, b, b + 1 + random(span))
        };
        if a >= b || b >= c || c > n {
            continue;
        }
        path.double_bridge(a, b, c, kick % 3 == 1, kick % 5 == 2);
        let middle = a + c - b;
        for position in [a - 1, a, middle - 1, middle, c - 1, c] {
            if let Some(&node) = path.order.get(position) {
                queue.push(node);
            }
        }
        path.local_search(&neighbours, &mut queue);
        if path.length_m + 1e-9 < best_length {
            best_length = path.length_m;
            path.keep(&mut best_order);
        } else {
            path.reset(&best_order, best_length);
        }
    }
    best_order
}

/// The tour nearest neighbour first, from node 0.
fn nearest_neighbour(distances: &[Vec<f64>]) -> Vec<usize> {
    let n = distances.len();
    let mut order = Vec::with_capacity(n);
    order.push(0usize);
    let mut left: Vec<usize> = (1..n).collect();
    while !left.is_empty() {
        let last = order[order.len() - 1];
        let pick = (0..left.len())
            .min_by(|a, b| distances[last][left[*a]].total_cmp(&distances[last][left[*b]]))
            .unwrap_or(0);
        order.push(left.swap_remove(pick));
    }
    order
}

/// Each node's `NEIGHBOURS` nearest other nodes, nearest first.
fn neighbour_lists(distances: &[Vec<f64>]) -> Vec<Vec<usize>> {
    let n = distances.len();
    let k = NEIGHBOURS.min(n - 1);
    (0..n)
        .map(|a| {
            let row = &distances[a];
            let by_distance = |x: &usize, y: &usize| row[*x].total_cmp(&row[*y]).then(x.cmp(y));
            let mut others: Vec<usize> = (0..n).filter(|b| *b != a).collect();
            if k < others.len() {
                others.select_nth_unstable_by(k, by_distance);
                others.truncate(k);
            }
            others.sort_unstable_by(by_distance);
            others
        })
        .collect()
}

/// The nodes whose neighbourhood may hold an improving move (don't-look bits as a queue).
struct WorkQueue {
    queued: Vec<bool>,
    nodes: std::collections::VecDeque<usize>,
}

impl WorkQueue {
    fn full(n: usize) -> Self {
        Self {
            queued: vec![true; n],
            nodes: (0..n).collect(),
        }
    }

    fn push(&mut self, node: usize) {
        if !self.queued[node] {
            self.queued[node] = true;
            self.nodes.push_back(node);
        }
    }

    fn pop(&mut self) -> Option<usize> {
        let node = self.nodes.pop_front()?;
        self.queued[node] = false;
        Some(node)
    }
}

/// A square distance matrix in one flat block, row by row: one lookup is one load, not two
/// (the solver's inner loops are little else).
struct Matrix {
    n: usize,
    cells: Vec<f64>,
}

impl Matrix {
    fn new(distances: &[Vec<f64>]) -> Self {
        let n = distances.len();
        let mut cells = Vec::with_capacity(n * n);
        for row in distances {
            cells.extend((0..n).map(|b| row.get(b).copied().unwrap_or(f64::INFINITY)));
        }
        Self { n, cells }
    }
}

impl std::ops::Index<usize> for Matrix {
    type Output = [f64];

    /// Row `a`.
    fn index(&self, a: usize) -> &[f64] {
        &self.cells[a * self.n..(a + 1) * self.n]
    }
}

/// An open path with a fixed first node, as an order and each node's position in it.
struct Path<'a> {
    d: &'a Matrix,
    order: Vec<usize>,
    position: Vec<usize>,
    /// The positions changed since the last `keep` or `reset` (empty when `dirty.0 > dirty.1`).
    dirty: (usize, usize),
    /// The path's length, kept up to date move by move.
    length_m: f64,
}

/// An improving move found for one node.
enum Move {
    /// Reverse the positions `from..=to`.
    Reverse { from: usize, to: usize },
    /// Move the `run` stops from position `from` to just after position `after`, reversed or not.
    Shift {
        from: usize,
        run: usize,
        after: usize,
        reversed: bool,
    },
}

impl<'a> Path<'a> {
    fn new(d: &'a Matrix, order: Vec<usize>) -> Self {
        let mut position = vec![0; order.len()];
        for (at, node) in order.iter().enumerate() {
            position[*node] = at;
        }
        let length_m = order.windows(2).map(|w| d[w[0]][w[1]]).sum();
        Self {
            d,
            order,
            position,
            dirty: (usize::MAX, 0),
            length_m,
        }
    }

    /// Takes the changes since the last `keep` or `reset` into `best`.
    fn keep(&mut self, best: &mut [usize]) {
        let (from, to) = self.dirty;
        if from <= to {
            best[from..=to].copy_from_slice(&self.order[from..=to]);
        }
        self.dirty = (usize::MAX, 0);
    }

    /// Undoes the changes since the last `keep` or `reset`: `best` is the path as it was then,
    /// `length_m` its length.
    fn reset(&mut self, best: &[usize], length_m: f64) {
        let (from, to) = self.dirty;
        if from <= to {
            self.order[from..=to].copy_from_slice(&best[from..=to]);
            for at in from..=to {
                self.position[self.order[at]] = at;
            }
        }
        self.dirty = (usize::MAX, 0);
        self.length_m = length_m;
    }

    fn at(&self, position: usize) -> Option<usize> {
        self.order.get(position).copied()
    }

    /// Distance from node `a` to `b`; to past the end of the path (`None`) costs nothing.
    fn cost(&self, a: usize, b: Option<usize>) -> f64 {
        b.map_or(0.0, |b| self.d[a][b])
    }

    fn renumber(&mut self, from: usize, to: usize) {
        let to = to.min(self.order.len() - 1);
        for at in from..=to {
            self.position[self.order[at]] = at;
        }
        self.dirty = (self.dirty.0.min(from), self.dirty.1.max(to));
    }

    fn apply(&mut self, change: &Move) {
        match *change {
            Move::Reverse { from, to } => {
                self.order[from..=to].reverse();
                self.renumber(from, to);
            }
            Move::Shift {
                from,
                run,
                after,
                reversed,
            } => {
                let (start, end) = if after >= from + run {
                    self.order[from..=after].rotate_left(run);
                    (from, after)
                } else {
                    self.order[after + 1..from + run].rotate_right(run);
                    (after + 1, from + run - 1)
                };
                if reversed {
                    let first = if after >= from + run {
                        after + 1 - run
                    } else {
                        after + 1
                    };
                    self.order[first..first + run].reverse();
                }
                self.renumber(start, end);
            }
        }
    }

    /// A B C D → A C B D on the positions `[a, b)` (B) and `[b, c)` (C), with B and C each
    /// reversed or not (the double bridge, and the 3-opt reconnections that reverse).
    fn double_bridge(&mut self, a: usize, b: usize, c: usize, reverse_b: bool, reverse_c: bool) {
        let ends = |first: usize, last: usize, reversed: bool| {
            if reversed {
                (last, first)
            } else {
                (first, last)
            }
        };
        let (before_a, first_b, last_b) = (self.order[a - 1], self.order[a], self.order[b - 1]);
        let (first_c, last_c, after) = (self.order[b], self.order[c - 1], self.at(c));
        let (new_first_b, new_last_b) = ends(first_b, last_b, reverse_b);
        let (new_first_c, new_last_c) = ends(first_c, last_c, reverse_c);
        self.length_m += self.d[before_a][new_first_c]
            + self.d[new_last_c][new_first_b]
            + self.cost(new_last_b, after)
            - self.d[before_a][first_b]
            - self.d[last_b][first_c]
            - self.cost(last_c, after);
        self.order[a..c].rotate_left(b - a);
        // Now C is at [a, a + (c - b)) and B after it.
        let middle = a + c - b;
        if reverse_c {
            self.order[a..middle].reverse();
        }
        if reverse_b {
            self.order[middle..c].reverse();
        }
        self.renumber(a, c - 1);
    }

    /// Applies improving moves around the queued nodes until none is left.
    fn local_search(&mut self, neighbours: &[Vec<usize>], queue: &mut WorkQueue) {
        while let Some(node) = queue.pop() {
            if let Some((gain, change)) = self.improving_move(node, neighbours) {
                self.length_m -= gain;
                // The nodes whose edges change are worth another look.
                // The positions (the first `count` of them), without a heap allocation.
                let (positions, count) = match change {
                    Move::Reverse { from, to } => {
                        ([from.saturating_sub(1), from, to, to + 1, 0, 0], 4)
                    }
                    Move::Shift {
                        from, run, after, ..
                    } => (
                        [from - 1, from, from + run - 1, from + run, after, after + 1],
                        6,
                    ),
                };
                let touched: [Option<usize>; 6] =
                    std::array::from_fn(|k| (k < count).then(|| self.at(positions[k])).flatten());
                self.apply(&change);
                for node in touched.into_iter().flatten() {
                    queue.push(node);
                }
                queue.push(node);
            }
        }
    }

    /// The best improving 2-opt or Or-opt move that makes `node` adjacent to one of its
    /// neighbours, if any.
    fn improving_move(&self, node: usize, neighbours: &[Vec<usize>]) -> Option<(f64, Move)> {
        const EPS: f64 = 1e-9;
        let mut best: Option<(f64, Move)> = None;
        let mut offer = |gain: f64, change: Move| {
            if gain > EPS && best.as_ref().is_none_or(|(g, _)| gain > *g) {
                best = Some((gain, change));
            }
        };
        let d = self.d;
        let pos_a = self.position[node];
        for &other in &neighbours[node] {
            let pos_c = self.position[other];
            let (p, q) = if pos_a < pos_c {
                (pos_a, pos_c)
            } else {
                (pos_c, pos_a)
            };
            let (first, second) = (self.order[p], self.order[q]);
            let close = d[first][second];
            // 2-opt, successor side: (p, p+1) and (q, q+1) become (p, q) and (p+1, q+1).
            if q > p + 1 {
                let (after_p, after_q) = (self.order[p + 1], self.at(q + 1));
                let gain = d[first][after_p] + self.cost(second, after_q)
                    - close
                    - self.cost(after_p, after_q);
                offer(gain, Move::Reverse { from: p + 1, to: q });
            }
            // 2-opt, predecessor side: (p-1, p) and (q-1, q) become (p-1, q-1) and (p, q).
            if p >= 1 && q > p + 1 {
                let (before_p, before_q) = (self.order[p - 1], self.order[q - 1]);
                let gain = d[before_p][first] + d[before_q][second] - d[before_p][before_q] - close;
                offer(gain, Move::Reverse { from: p, to: q - 1 });
            }
        }
        // Or-opt: a run of 1-3 stops that starts or ends at `node`, moved next to a neighbour
        // of one of its ends.
        let n = self.order.len();
        for run in 1..=3usize {
            for from in [pos_a, (pos_a + 1).saturating_sub(run)] {
                if from == 0 || from + run > n || (run == 1 && from != pos_a) {
                    continue;
                }
                let (head, tail) = (self.order[from], self.order[from + run - 1]);
                let before = self.order[from - 1];
                let after = self.at(from + run);
                let removal = d[before][head] + self.cost(tail, after) - self.cost(before, after);
                if removal <= EPS {
                    continue;
                }
                for (end, other_end) in [(head, tail), (tail, head)] {
                    for &other in &neighbours[end] {
                        let pos_c = self.position[other];
                        if (from..from + run).contains(&pos_c) {
                            continue;
                        }
                        // `end` next to `other`: after it (other, end ... other_end, next) or
                        // before it (previous, other_end ... end, other).
                        for after_position in [Some(pos_c), pos_c.checked_sub(1)] {
                            let Some(u_at) = after_position else {
                                continue;
                            };
                            if (from - 1..from + run).contains(&u_at) {
                                continue;
                            }
                            let u = self.order[u_at];
                            let v = self.at(u_at + 1);
                            let (x, y) = if u_at == pos_c {
                                (end, other_end)
                            } else {
                                (other_end, end)
                            };
                            let insertion = d[u][x] + self.cost(y, v) - self.cost(u, v);
                            offer(
                                removal - insertion,
                                Move::Shift {
                                    from,
                                    run,
                                    after: u_at,
                                    reversed: x != head,
                                },
                            );
                        }
                    }
                }
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tapmap_schemas::Point2;

    /// The optimal open tour from node 0 (Held-Karp), for checking the heuristic.
    fn optimal(d: &[Vec<f64>]) -> f64 {
        let n = d.len();
        let full = 1usize << n;
        let mut best = vec![vec![f64::INFINITY; n]; full];
        best[1][0] = 0.0;
        for mask in 1..full {
            if mask & 1 == 0 {
                continue;
            }
            for last in 0..n {
                let here = best[mask][last];
                if !here.is_finite() || mask & (1 << last) == 0 {
                    continue;
                }
                for next in 0..n {
                    if mask & (1 << next) == 0 {
                        let to = mask | (1 << next);
                        best[to][next] = best[to][next].min(here + d[last][next]);
                    }
                }
            }
        }
        best[full - 1].iter().copied().fold(f64::INFINITY, f64::min)
    }

    #[test]
    fn large_tours_are_permutations_from_the_robot_and_beat_nearest_neighbour() {
        // Rooms of clustered stops, one cluster behind a wall (its distances ten times the
        // straight line, as `path_distances` gives unreachable pairs).
        let mut seed = 777u64;
        let mut random = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed % 10_000) as f64 / 10_000.0
        };
        let points: Vec<(Point2, bool)> = (0..400)
            .map(|k| {
                let room = (k % 8) as f64;
                let point = Point2::new(room * 6.0 + random() * 4.0, random() * 4.0);
                (point, k % 8 == 5)
            })
            .collect();
        let d: Vec<Vec<f64>> = points
            .iter()
            .map(|(a, a_behind)| {
                points
                    .iter()
                    .map(|(b, b_behind)| {
                        let straight = a.distance_to(b);
                        if a_behind == b_behind {
                            straight
                        } else {
                            straight * 10.0
                        }
                    })
                    .collect()
            })
            .collect();
        let order = solve(&d);
        assert_eq!(order[0], 0);
        let mut sorted = order.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (0..d.len()).collect::<Vec<_>>());
        let greedy = length(&d, &nearest_neighbour(&d));
        let solved = length(&d, &order);
        println!("nearest neighbour {greedy:.1} m, solved {solved:.1} m");
        assert!(solved < 0.9 * greedy, "{solved} against {greedy}");
        // The cluster behind the wall is entered once and left at most once.
        let crossings = order
            .windows(2)
            .filter(|w| points[w[0]].1 != points[w[1]].1)
            .count();
        assert!(crossings <= 2, "{crossings} crossings");
        // Deterministic: the same matrix, the same tour.
        assert_eq!(solve(&d), order);
    }

    #[test]
    fn the_heuristic_is_within_5_percent_of_optimal_on_random_instances() {
        let mut seed = 12345u64;
        let mut random = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed % 10_000) as f64 / 1000.0
        };
        let mut worst: f64 = 1.0;
        for _ in 0..40 {
            let points: Vec<Point2> = (0..11).map(|_| Point2::new(random(), random())).collect();
            let d: Vec<Vec<f64>> = points
                .iter()
                .map(|a| points.iter().map(|b| a.distance_to(b)).collect())
                .collect();
            let order = solve(&d);
            assert_eq!(order[0], 0);
            let mut sorted = order.clone();
            sorted.sort_unstable();
            assert_eq!(sorted, (0..11).collect::<Vec<_>>());
            worst = worst.max(length(&d, &order) / optimal(&d));
        }
        println!("worst ratio to the optimal open tour over 40 instances: {worst:.4}");
        assert!(worst <= 1.05, "worst ratio to optimal {worst}");
    }
}
