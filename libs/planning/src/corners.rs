//! Shi-Tomasi corners with OpenCV's `goodFeaturesToTrack` response and selection.
//!
//! The image is the occupied mask (255 occupied, 0 otherwise). As in OpenCV:
//! `cornerMinEigenVal` (3×3 Sobel scaled by 1 / (4 · blockSize · 255), a non-normalised
//! blockSize box filter of the gradient products, both with BORDER_REFLECT_101, the smaller
//! eigenvalue of the 2×2 structure tensor), values at or below `qualityLevel · max` set to zero,
//! 3×3 local maxima off the image border, sorted by response (ties: later cell first), then
//! greedily thinned to `minDistance`.
//!
//! It is computed row by row over the whole mask, skipping chunks of columns with no mask edge
//! within reach (there the response is zero, as OpenCV computes it).

use crate::grid::{CellClass, ClassifiedGrid};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CornerParams {
    pub quality_level: f64,
    /// Minimum distance between corners, cells.
    pub min_distance_cells: f64,
    pub block_size: u32,
    /// 0: no limit.
    pub max_corners: usize,
}

/// A corner: cell coordinates and its response.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Corner {
    pub x: i32,
    pub y: i32,
    pub response: f32,
}

fn reflect101(i: i32, n: i32) -> i32 {
    if n == 1 {
        return 0;
    }
    let mut i = i;
    loop {
        if i < 0 {
            i = -i;
        } else if i >= n {
            i = 2 * n - 2 - i;
        } else {
            return i;
        }
    }
}

/// The smaller eigenvalue of the structure tensor from its block sums, as OpenCV computes it.
fn eigen_from_sums(a: f32, b: f32, c: f32) -> f32 {
    let (a, c) = (a * 0.5, c * 0.5);
    (a + c) - ((a - c) * (a - c) + b * b).sqrt()
}

/// OpenCV's `cornerMinEigenVal` (3×3 Sobel) of the occupied mask: one response per cell,
/// row-major, as [`good_features_to_track`] computes it.
pub fn min_eigen_values(grid: &ClassifiedGrid, block_size: u32) -> Vec<f32> {
    if grid.width < 3 || grid.height < 3 {
        return vec![0.0; grid.len()];
    }
    min_eigen_image(grid, block_size).values
}

/// The box filter's extent around its anchor (OpenCV anchors at ksize / 2).
fn block_range(block: i32) -> (i32, i32) {
    (-(block / 2), block - 1 - block / 2)
}

pub fn good_features_to_track(grid: &ClassifiedGrid, params: CornerParams) -> Vec<Corner> {
    let (width, height) = (grid.width as i32, grid.height as i32);
    if width < 3 || height < 3 {
        return Vec::new();
    }
    let image = min_eigen_image(grid, params.block_size);
    let (response, max_response) = (&image.values, image.max);
    let threshold = (max_response as f64 * params.quality_level) as f32;
    // Responses are compared on a grid of 1e-5 of the maximum: OpenCV's float rounding differs
    // from ours in the last bits, and symmetric corners it computes as exact ties (then taken
    // in reverse cell order) come out here a few ulps apart.
    let level_step = (max_response as f64 * 1e-5).max(f64::MIN_POSITIVE);
    let per_level = 1.0 / level_step;
    // In f32, and 10 % larger: f32 rounding of `raw + level_step` (an ulp of the maximum is
    // ~6e-8 of it, the step 1e-5) can then never make the rejection below wrong.
    let level_step = (level_step * 1.1) as f32;
    let level = |value: f32| -> i64 {
        if value > threshold {
            // Rounded to nearest (values are positive; `round` is a libm call on x86-64).
            (value as f64 * per_level + 0.5) as i64
        } else {
            0
        }
    };

    // 3×3 local maxima off the image border, among the cells above the threshold.
    let row = width as usize;
    let mut candidates: Vec<(i64, usize)> = Vec::new();
    for &cell in &image.non_zero {
        let cell = cell as usize;
        let (x, y) = (cell % row, cell / row);
        if response[cell] <= threshold || x < 1 || y < 1 || x + 1 >= row || y + 1 >= height as usize
        {
            continue;
        }
        let raw = response[cell];
        let neighbour_of = |(dx, dy): &(i32, i32)| {
            (cell as isize + *dy as isize * row as isize + *dx as isize) as usize
        };
        // A neighbour more than one level above is above on the level grid too: a cheap
        // rejection before the exact comparison.
        if crate::grid::NEIGHBOURS_8
            .iter()
            .any(|d| response[neighbour_of(d)] > raw + level_step)
        {
            continue;
        }
        let value = level(raw);
        let is_max = crate::grid::NEIGHBOURS_8
            .iter()
            .all(|d| level(response[neighbour_of(d)]) <= value);
        if is_max {
            candidates.push((value, cell));
        }
    }
    candidates.sort_unstable_by(|a, b| b.0.cmp(&a.0).then(b.1.cmp(&a.1)));

    // minDistance as OpenCV applies it: accepted corners kept in a grid of buckets of that
    // size, so a candidate is checked against the 3×3 buckets around it only. Each bucket is a
    // linked list through `next` (heads store corner index + 1; 0 is empty).
    let mut corners: Vec<Corner> = Vec::new();
    let min_distance = params.min_distance_cells;
    let min_distance_sq = min_distance * min_distance;
    let bucket = min_distance.max(1.0);
    let buckets_x = (width as f64 / bucket) as usize + 1;
    let buckets_y = (height as f64 / bucket) as usize + 1;
    let bucket_of = |x: i32, y: i32| {
        (
            ((x as f64 / bucket) as usize).min(buckets_x - 1),
            ((y as f64 / bucket) as usize).min(buckets_y - 1),
        )
    };
    let mut heads = if min_distance_sq > 0.0 {
        vec![0u32; buckets_x * buckets_y]
    } else {
        Vec::new()
    };
    let mut next: Vec<u32> = Vec::new();
    for (_, cell) in candidates {
        let (x, y) = grid.coords(cell);
        let value = response[cell];
        if min_distance_sq > 0.0 {
            let (bx, by) = bucket_of(x, y);
            let mut too_close = false;
            'search: for ny in by.saturating_sub(1)..=(by + 1).min(buckets_y - 1) {
                for nx in bx.saturating_sub(1)..=(bx + 1).min(buckets_x - 1) {
                    let mut at = heads[ny * buckets_x + nx];
                    while at != 0 {
                        let other = &corners[at as usize - 1];
                        let (dx, dy) = ((other.x - x) as f64, (other.y - y) as f64);
                        if dx * dx + dy * dy < min_distance_sq {
                            too_close = true;
                            break 'search;
                        }
                        at = next[at as usize - 1];
                    }
                }
            }
            if too_close {
                continue;
            }
            let head = &mut heads[by * buckets_x + bx];
            next.push(*head);
            *head = corners.len() as u32 + 1;
        }
        corners.push(Corner {
            x,
            y,
            response: value,
        });
        if params.max_corners > 0 && corners.len() >= params.max_corners {
            break;
        }
    }
    corners
}

/// `cornerMinEigenVal` of the whole occupied mask, row by row: the Sobel gradients of the rows a
/// block reads, their products summed along the row (the box filter's row pass, as OpenCV's
/// separable boxFilter does it), then down the block's rows, then the eigenvalue. Chunks of a
/// row whose reach holds no mask edge are left zero without any arithmetic.
fn min_eigen_image(grid: &ClassifiedGrid, block_size: u32) -> EigenImage {
    let (width, height) = (grid.width as usize, grid.height as usize);
    let block = block_size.max(1) as usize;
    let (block_from, block_to) = block_range(block as i32);
    let scale = 1.0 / (4.0 * block as f64 * 255.0) as f32;
    let reflect_x = |x: i32| reflect101(x, width as i32) as usize;
    let reflect_y = |y: i32| reflect101(y, height as i32) as usize;
    // The mask (1 occupied, 0 not) with a one-cell BORDER_REFLECT_101 frame, for the Sobel.
    let padded_width = width + 2;
    let mut mask = vec![0u8; padded_width * (height + 2)];
    for (padded_y, target) in mask.chunks_exact_mut(padded_width).enumerate() {
        let y = reflect_y(padded_y as i32 - 1);
        let source = &grid.classes()[y * width..(y + 1) * width];
        for (t, c) in target[1..=width].iter_mut().zip(source) {
            *t = (*c == CellClass::Occupied) as u8;
        }
        target[0] = target[reflect_x(-1) + 1];
        target[width + 1] = target[reflect_x(width as i32) + 1];
    }
    // Work goes by chunks of columns: a chunk of a response row can be non-zero only if the
    // mask within the response's reach (Sobel 1 + the block) around it holds both values.
    const CHUNK: usize = 64;
    let before = block_from.unsigned_abs() as usize;
    let after = block_to as usize;
    let reach = 1 + before.max(after);
    let chunks = width.div_ceil(CHUNK);
    let chunk_columns = |chunk: usize| chunk * CHUNK..((chunk + 1) * CHUNK).min(width);
    // Per padded mask row and chunk: the mask's min and max over the chunk's columns ± reach.
    let mut row_range = vec![(1u8, 0u8); (height + 2) * chunks];
    for (padded_y, row) in mask.chunks_exact(padded_width).enumerate() {
        for chunk in 0..chunks {
            let columns = chunk_columns(chunk);
            let from = (columns.start + 1).saturating_sub(reach);
            let to = (columns.end + 1 + reach).min(padded_width);
            let values = &row[from..to];
            let low = values.iter().copied().min().unwrap_or(0);
            let high = values.iter().copied().max().unwrap_or(0);
            row_range[padded_y * chunks + chunk] = (low, high);
        }
    }
    let active = |y: usize, chunk: usize| {
        let from = (y + 1).saturating_sub(reach);
        let to = (y + 1 + reach).min(height + 1);
        let (mut low, mut high) = (1u8, 0u8);
        for padded_y in from..=to {
            let (l, h) = row_range[padded_y * chunks + chunk];
            low = low.min(l);
            high = high.max(h);
        }
        low != high
    };

    // Row sums of the gradient products (xx, xy, yy) of image row `y` over one chunk's columns.
    let gradient_at = |y: usize, x: i32| -> (f32, f32) {
        let x = reflect_x(x);
        let top = &mask[y * padded_width + x..][..3];
        let middle = &mask[(y + 1) * padded_width + x..][..3];
        let bottom = &mask[(y + 2) * padded_width + x..][..3];
        let dx = (top[2] as i32 + 2 * middle[2] as i32 + bottom[2] as i32)
            - (top[0] as i32 + 2 * middle[0] as i32 + bottom[0] as i32);
        let dy = (bottom[0] as i32 + 2 * bottom[1] as i32 + bottom[2] as i32)
            - (top[0] as i32 + 2 * top[1] as i32 + top[2] as i32);
        ((dx * 255) as f32 * scale, (dy * 255) as f32 * scale)
    };
    let span_max = CHUNK + block - 1;
    let (mut gradient_x, mut gradient_y) = (vec![0.0f32; span_max], vec![0.0f32; span_max]);
    let mut products = [
        vec![0.0f32; span_max],
        vec![0.0f32; span_max],
        vec![0.0f32; span_max],
    ];
    let mut chunk_row_sums = |y: usize, chunk: usize, sums: &mut [Vec<f32>; 3]| {
        let columns = chunk_columns(chunk);
        let span = columns.len() + block - 1;
        let first = columns.start as i32 - before as i32;
        if first >= 0 && first as usize + span <= width {
            // Inside the image: straight slices of the three mask rows (this loop vectorises).
            let from = first as usize;
            let top = &mask[y * padded_width + from..][..span + 2];
            let middle = &mask[(y + 1) * padded_width + from..][..span + 2];
            let bottom = &mask[(y + 2) * padded_width + from..][..span + 2];
            for i in 0..span {
                let dx = (top[i + 2] as i32 + 2 * middle[i + 2] as i32 + bottom[i + 2] as i32)
                    - (top[i] as i32 + 2 * middle[i] as i32 + bottom[i] as i32);
                let dy = (bottom[i] as i32 + 2 * bottom[i + 1] as i32 + bottom[i + 2] as i32)
                    - (top[i] as i32 + 2 * top[i + 1] as i32 + top[i + 2] as i32);
                gradient_x[i] = (dx * 255) as f32 * scale;
                gradient_y[i] = (dy * 255) as f32 * scale;
            }
        } else {
            for i in 0..span {
                (gradient_x[i], gradient_y[i]) = gradient_at(y, first + i as i32);
            }
        }
        let [xx, xy, yy] = &mut products;
        for i in 0..span {
            let (gx, gy) = (gradient_x[i], gradient_y[i]);
            xx[i] = gx * gx;
            xy[i] = gx * gy;
            yy[i] = gy * gy;
        }
        for (product, sum) in products.iter().zip(sums.iter_mut()) {
            let sum = &mut sum[columns.clone()];
            sum.copy_from_slice(&product[..sum.len()]);
            for offset in 1..block {
                for (s, p) in sum.iter_mut().zip(&product[offset..]) {
                    *s += p;
                }
            }
        }
    };

    // A ring of row sums: the distinct rows of one block window always fit in block + 1 slots;
    // each slot remembers which of its row's chunks it holds.
    let slots = block + 1;
    let mut ring: Vec<RowSums> = (0..slots)
        .map(|_| RowSums {
            row: None,
            done: vec![false; chunks],
            sums: [
                vec![0.0f32; width],
                vec![0.0f32; width],
                vec![0.0f32; width],
            ],
        })
        .collect();
    let mut response = EigenImage {
        values: vec![0.0f32; width * height],
        non_zero: Vec::new(),
        max: 0.0,
    };
    let mut column_sums = [
        vec![0.0f32; CHUNK],
        vec![0.0f32; CHUNK],
        vec![0.0f32; CHUNK],
    ];
    for y in 0..height {
        for chunk in 0..chunks {
            if !active(y, chunk) {
                continue;
            }
            let columns = chunk_columns(chunk);
            let n = columns.len();
            for sums in column_sums.iter_mut() {
                sums[..n].fill(0.0);
            }
            for by in block_from..=block_to {
                let r = reflect_y(y as i32 + by);
                let slot = &mut ring[r % slots];
                if slot.row != Some(r) {
                    slot.row = Some(r);
                    slot.done.fill(false);
                }
                if !slot.done[chunk] {
                    chunk_row_sums(r, chunk, &mut slot.sums);
                    slot.done[chunk] = true;
                }
                for (total, row) in column_sums.iter_mut().zip(slot.sums.iter()) {
                    for (t, v) in total[..n].iter_mut().zip(&row[columns.clone()]) {
                        *t += v;
                    }
                }
            }
            let [a, b, c] = &column_sums;
            for (i, x) in columns.enumerate() {
                let value = eigen_from_sums(a[i], b[i], c[i]);
                if value > 0.0 {
                    let cell = y * width + x;
                    response.values[cell] = value;
                    response.non_zero.push(cell as u32);
                    response.max = response.max.max(value);
                }
            }
        }
    }
    response
}

/// One image row's box-filter row sums, for the chunks marked done.
struct RowSums {
    row: Option<usize>,
    done: Vec<bool>,
    sums: [Vec<f32>; 3],
}

/// The response image, the cells where it is above zero, and its maximum.
struct EigenImage {
    values: Vec<f32>,
    non_zero: Vec<u32>,
    max: f32,
}

/// How far around a corner [`turning`] looks at the boundary, metres.
pub const TURN_RADIUS_M: f64 = 0.5;
/// The least spread of the boundary around a kept corner ([`turning`]): the smaller over the
/// larger eigenvalue of its cells' covariance. Over [`TURN_RADIUS_M`] at 5 cm cells an L of two
/// equal arms has 0.25, arms turning by 60° about 0.09, by 45° 0.05, by 30° 0.02, a straight
/// line 0 (with a cell of jag on it, 0.01); so a corner is kept where the boundary turns by
/// more than about 35°. (0.05 kept fewer: over the shipped worlds and five seeds it cut the
/// time ratio as much, but lost coverage and complete missions.)
pub const MIN_TURN_SPREAD: f64 = 0.03;

/// The corners where the boundary turns: of `corners`, those whose boundary cells within
/// `radius_m` do not lie along one line (their spread, [`MIN_TURN_SPREAD`], is at least
/// `min_spread`).
///
/// On a map a SLAM built, a wall's face is a staircase of cells (localisation error, a LiDAR
/// grazing it), and every step of it is as much a corner to Shi-Tomasi's 3 × 3 window as a
/// room's corner is: a mission's map of hallway gave 138 corners and 70 segments (34 split only
/// at the corners kept here) where the true map has 4 corners, and a segment under 1.5 γ gets a
/// tap of its own however close the next one is. Looked at over half a metre, a straight wall
/// is a line whatever its steps.
pub fn turning(
    grid: &ClassifiedGrid,
    is_boundary: impl Fn(usize) -> bool,
    corners: &[Corner],
    radius_m: f64,
    min_spread: f64,
) -> Vec<Corner> {
    let r = (radius_m / grid.resolution_m).round().max(1.0) as i32;
    corners
        .iter()
        .filter(|corner| {
            let (mut n, mut sx, mut sy, mut sxx, mut syy, mut sxy) =
                (0.0f64, 0.0, 0.0, 0.0, 0.0, 0.0);
            for dy in -r..=r {
                for dx in -r..=r {
                    let (x, y) = (corner.x + dx, corner.y + dy);
                    if dx * dx + dy * dy > r * r
                        || x < 0
                        || y < 0
                        || x >= grid.width as i32
                        || y >= grid.height as i32
                        || !is_boundary(grid.index(x, y))
                    {
                        continue;
                    }
                    let (fx, fy) = (dx as f64, dy as f64);
                    n += 1.0;
                    sx += fx;
                    sy += fy;
                    sxx += fx * fx;
                    syy += fy * fy;
                    sxy += fx * fy;
                }
            }
            if n < 3.0 {
                // Too little boundary to tell: keep it, as Shi-Tomasi found it.
                return true;
            }
            let (mx, my) = (sx / n, sy / n);
            let (cxx, cyy, cxy) = (sxx / n - mx * mx, syy / n - my * my, sxy / n - mx * my);
            let half_trace = (cxx + cyy) / 2.0;
            let root = (((cxx - cyy) / 2.0).powi(2) + cxy * cxy).sqrt();
            let (small, large) = (half_trace - root, half_trace + root);
            large > 0.0 && small >= min_spread * large
        })
        .copied()
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::boundary::tests::draw;

    #[test]
    fn only_corners_where_the_boundary_turns_are_kept() {
        // A room whose floor-side wall's face steps up a cell at x 12 and again at x 22 (a
        // SLAM's staircase along a wall it grazed): Shi-Tomasi finds the steps as it finds the
        // room's corners; looked at over half a metre that wall is a line, a corner is not.
        let mut rows = vec!["#".repeat(34)];
        rows.extend(std::iter::repeat_n(format!("#{}#", ".".repeat(32)), 7));
        rows.push(format!("#{}{}", ".".repeat(21), "#".repeat(12)));
        rows.push(format!("#{}{}", ".".repeat(11), "#".repeat(22)));
        rows.push("#".repeat(34));
        rows.push("#".repeat(34));
        let grid = draw(&rows.iter().map(String::as_str).collect::<Vec<_>>());
        let boundary = crate::boundary::Boundary::extract(&grid, 1);
        let found = good_features_to_track(&grid, params());
        let kept = turning(
            &grid,
            |cell| boundary.node(cell).is_some(),
            &found,
            TURN_RADIUS_M,
            MIN_TURN_SPREAD,
        );
        let near = |corners: &[Corner], x: i32, y: i32| {
            corners
                .iter()
                .any(|c| (c.x - x).abs() <= 1 && (c.y - y).abs() <= 1)
        };
        // Shi-Tomasi has the steps...
        for (x, y) in [(12, 2), (22, 3)] {
            assert!(near(&found, x, y), "a step at ({x}, {y}): {found:?}");
            // ...which are not where the boundary turns.
            assert!(!near(&kept, x, y), "the step at ({x}, {y}): {kept:?}");
        }
        // The room's corners are.
        for (x, y) in [(1, 10), (32, 10), (1, 2), (32, 4)] {
            assert!(near(&found, x, y), "({x}, {y}): {found:?}");
            assert!(
                near(&kept, x, y),
                "the room's corner at ({x}, {y}): {kept:?}"
            );
        }
    }

    fn params() -> CornerParams {
        CornerParams {
            quality_level: 0.01,
            min_distance_cells: 3.0,
            block_size: 3,
            max_corners: 0,
        }
    }

    #[test]
    fn a_box_has_four_corners_near_its_vertices() {
        let grid = draw(&[
            "................",
            "................",
            "....######......",
            "....######......",
            "....######......",
            "....######......",
            "................",
            "................",
        ]);
        let corners = good_features_to_track(&grid, params());
        assert_eq!(corners.len(), 4, "{corners:?}");
        // Box cells x 4..=9, y 2..=5 (rows counted from the bottom).
        for (vx, vy) in [(4, 2), (9, 2), (4, 5), (9, 5)] {
            assert!(
                corners
                    .iter()
                    .any(|c| (c.x - vx).abs() <= 1 && (c.y - vy).abs() <= 1),
                "no corner near ({vx}, {vy}): {corners:?}"
            );
        }
    }

    #[test]
    fn a_straight_wall_has_corners_only_at_its_ends() {
        let grid = draw(&[
            "........................",
            "........................",
            "########################",
            "########################",
            "........................",
        ]);
        let corners = good_features_to_track(&grid, params());
        assert!(
            corners.is_empty(),
            "a wall through the image has no corner: {corners:?}"
        );
    }

    #[test]
    fn reflect101_mirrors_without_repeating_the_edge() {
        assert_eq!(reflect101(-1, 5), 1);
        assert_eq!(reflect101(5, 5), 3);
        assert_eq!(reflect101(2, 5), 2);
    }
}
