//! Shi-Tomasi corners with OpenCV's `goodFeaturesToTrack` response and selection.
//!
//! The image is the occupied mask (255 occupied, 0 otherwise). As in OpenCV:
//! `cornerMinEigenVal` (3×3 Sobel scaled by 1 / (4 · blockSize · 255), a non-normalised
//! blockSize box filter of the gradient products, both with BORDER_REFLECT_101, the smaller
//! eigenvalue of the 2×2 structure tensor), values at or below `qualityLevel · max` set to zero,
//! 3×3 local maxima off the image border, sorted by response (ties: later cell first), then
//! greedily thinned to `minDistance`.
//!
//! It is computed only where it can be non-zero: within a few cells of an edge of the mask.
//! Elsewhere every gradient in reach is zero, so the result is the same as over the whole image.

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

/// The scaled 3×3 Sobel gradient of the occupied mask, as OpenCV's cornerMinEigenVal takes it
/// (scale 1 / (4 · blockSize · 255), BORDER_REFLECT_101).
fn gradient_fn(grid: &ClassifiedGrid) -> impl Fn(i32, i32, u32) -> (f32, f32) + '_ {
    let (width, height) = (grid.width as i32, grid.height as i32);
    let intensity = move |x: i32, y: i32| -> f32 {
        let (x, y) = (reflect101(x, width), reflect101(y, height));
        if grid.class(x, y) == CellClass::Occupied {
            255.0
        } else {
            0.0
        }
    };
    move |x: i32, y: i32, block_size: u32| -> (f32, f32) {
        let scale = 1.0 / (4.0 * block_size.max(1) as f64 * 255.0) as f32;
        let dx = (intensity(x + 1, y - 1) + 2.0 * intensity(x + 1, y) + intensity(x + 1, y + 1))
            - (intensity(x - 1, y - 1) + 2.0 * intensity(x - 1, y) + intensity(x - 1, y + 1));
        let dy = (intensity(x - 1, y + 1) + 2.0 * intensity(x, y + 1) + intensity(x + 1, y + 1))
            - (intensity(x - 1, y - 1) + 2.0 * intensity(x, y - 1) + intensity(x + 1, y - 1));
        (dx * scale, dy * scale)
    }
}

/// The smaller eigenvalue of the structure tensor from its block sums, as OpenCV computes it.
fn eigen_from_sums(a: f32, b: f32, c: f32) -> f32 {
    let (a, c) = (a * 0.5, c * 0.5);
    (a + c) - ((a - c) * (a - c) + b * b).sqrt()
}

/// OpenCV's `cornerMinEigenVal` (3×3 Sobel) of the occupied mask at cell (x, y).
pub fn min_eigen_value(grid: &ClassifiedGrid, block_size: u32, x: i32, y: i32) -> f32 {
    let (width, height) = (grid.width as i32, grid.height as i32);
    let gradient = gradient_fn(grid);
    let (block_from, block_to) = block_range(block_size.max(1) as i32);
    let (mut a, mut b, mut c) = (0.0f32, 0.0f32, 0.0f32);
    for by in block_from..=block_to {
        for bx in block_from..=block_to {
            let (gx, gy) = gradient(
                reflect101(x + bx, width),
                reflect101(y + by, height),
                block_size,
            );
            a += gx * gx;
            b += gx * gy;
            c += gy * gy;
        }
    }
    eigen_from_sums(a, b, c)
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
    let (block_from, block_to) = block_range(params.block_size.max(1) as i32);
    // Cells where the response may be non-zero. A gradient is non-zero only within one cell of
    // an edge cell (an occupied cell with a non-occupied neighbour), so a block sum only within
    // 1 + the block's radius. Outside, the response is zero, which is also what the 3×3
    // local-max test reads there.
    let reach = 1 + block_from.abs().max(block_to);
    let mut active = vec![false; grid.len()];
    let mut active_cells = Vec::new();
    for index in 0..grid.len() {
        let (x, y) = grid.coords(index);
        let occupied = grid.class_at(index) == CellClass::Occupied;
        // An edge of the mask: an occupied cell with a non-occupied neighbour (or vice versa,
        // which is always within one cell of such an occupied cell).
        if !occupied
            || !crate::grid::NEIGHBOURS_8.iter().any(|(dx, dy)| {
                let (nx, ny) = (reflect101(x + dx, width), reflect101(y + dy, height));
                grid.class(nx, ny) != CellClass::Occupied
            })
        {
            continue;
        }
        for ny in (y - reach).max(0)..=(y + reach).min(height - 1) {
            for nx in (x - reach).max(0)..=(x + reach).min(width - 1) {
                let cell = grid.index(nx, ny);
                if !active[cell] {
                    active[cell] = true;
                    active_cells.push(cell);
                }
            }
        }
    }
    // Gradients once per cell that a block sum reads (the active cells' block neighbourhoods),
    // then the block sums from them: each gradient is read by blockSize² cells.
    let mut gradient_x = vec![0.0f32; grid.len()];
    let mut gradient_y = vec![0.0f32; grid.len()];
    let mut has_gradient = vec![false; grid.len()];
    let gradient_of = gradient_fn(grid);
    let mut response = vec![0.0f32; grid.len()];
    let mut max_response = 0.0f32;
    for &cell in &active_cells {
        let (x, y) = grid.coords(cell);
        let (mut a, mut b, mut c) = (0.0f32, 0.0f32, 0.0f32);
        for by in block_from..=block_to {
            for bx in block_from..=block_to {
                let (gx, gy) = (reflect101(x + bx, width), reflect101(y + by, height));
                let at = grid.index(gx, gy);
                if !has_gradient[at] {
                    let (dx, dy) = gradient_of(gx, gy, params.block_size);
                    gradient_x[at] = dx;
                    gradient_y[at] = dy;
                    has_gradient[at] = true;
                }
                let (dx, dy) = (gradient_x[at], gradient_y[at]);
                a += dx * dx;
                b += dx * dy;
                c += dy * dy;
            }
        }
        let value = eigen_from_sums(a, b, c);
        response[cell] = value;
        max_response = max_response.max(value);
    }
    let threshold = (max_response as f64 * params.quality_level) as f32;
    // Responses are compared on a grid of 1e-5 of the maximum: OpenCV's float rounding differs
    // from ours in the last bits, and symmetric corners it computes as exact ties (then taken
    // in reverse cell order) come out here a few ulps apart.
    let step = (max_response as f64 * 1e-5).max(f64::MIN_POSITIVE);
    let level = |value: f32| -> i64 {
        if value > threshold {
            (value as f64 / step).round() as i64
        } else {
            0
        }
    };

    let mut candidates: Vec<(i64, usize)> = Vec::new();
    for &cell in &active_cells {
        let (x, y) = grid.coords(cell);
        if x < 1 || y < 1 || x >= width - 1 || y >= height - 1 {
            continue;
        }
        let value = level(response[cell]);
        if value == 0 {
            continue;
        }
        let is_max = crate::grid::NEIGHBOURS_8
            .iter()
            .all(|(dx, dy)| level(response[grid.index(x + dx, y + dy)]) <= value);
        if is_max {
            candidates.push((value, cell));
        }
    }
    candidates.sort_unstable_by(|a, b| b.0.cmp(&a.0).then(b.1.cmp(&a.1)));

    // minDistance as OpenCV applies it: accepted corners kept in buckets of that size, so a
    // candidate is checked against the 3×3 buckets around it only.
    let mut corners: Vec<Corner> = Vec::new();
    let min_distance = params.min_distance_cells;
    let min_distance_sq = min_distance * min_distance;
    let bucket = min_distance.max(1.0);
    let bucket_of = |x: i32, y: i32| ((x as f64 / bucket) as i64, (y as f64 / bucket) as i64);
    let mut buckets: std::collections::HashMap<(i64, i64), Vec<(i32, i32)>> =
        std::collections::HashMap::new();
    for (_, cell) in candidates {
        let (x, y) = grid.coords(cell);
        let value = response[cell];
        if min_distance_sq > 0.0 {
            let (bx, by) = bucket_of(x, y);
            let too_close = (bx - 1..=bx + 1).any(|nx| {
                (by - 1..=by + 1).any(|ny| {
                    buckets.get(&(nx, ny)).is_some_and(|list| {
                        list.iter().any(|(cx, cy)| {
                            let (dx, dy) = ((cx - x) as f64, (cy - y) as f64);
                            dx * dx + dy * dy < min_distance_sq
                        })
                    })
                })
            });
            if too_close {
                continue;
            }
            buckets.entry((bx, by)).or_default().push((x, y));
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::boundary::tests::draw;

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
