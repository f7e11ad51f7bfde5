//! Walking a ray through grid cells (Amanatides and Woo's traversal), shared by the LiDAR and
//! the mapper.

use tapmap_schemas::Point2;

/// Calls `visit(column, row, entry_m)` for each cell that a ray from `from` along the unit
/// `direction` passes within `length_m`, in order, the start cell first (entry 0), until
/// `visit` returns false. `entry_m` is how far along the ray it enters the cell.
pub fn traverse(
    origin: Point2,
    res: f64,
    from: Point2,
    direction: Point2,
    length_m: f64,
    mut visit: impl FnMut(i64, i64, f64) -> bool,
) {
    let gx = (from.x_m - origin.x_m) / res;
    let gy = (from.y_m - origin.y_m) / res;
    let (mut x, mut y) = (gx.floor() as i64, gy.floor() as i64);
    let (dx, dy) = (direction.x_m, direction.y_m);
    let step_x: i64 = if dx > 0.0 { 1 } else { -1 };
    let step_y: i64 = if dy > 0.0 { 1 } else { -1 };
    let inv = |d: f64| {
        if d.abs() < 1e-12 {
            f64::INFINITY
        } else {
            1.0 / d.abs()
        }
    };
    let (delta_x, delta_y) = (inv(dx), inv(dy));
    // Distance (in cells) to the first vertical and the first horizontal cell edge.
    // (An axis the ray runs parallel to is never crossed: infinity, not 0 * infinity.)
    let first = |g: f64, cell: i64, d: f64, delta: f64| {
        if delta.is_infinite() {
            f64::INFINITY
        } else if d > 0.0 {
            (cell as f64 + 1.0 - g) * delta
        } else {
            (g - cell as f64) * delta
        }
    };
    let mut t_x = first(gx, x, dx, delta_x);
    let mut t_y = first(gy, y, dy, delta_y);
    let max_cells = length_m / res;
    if !visit(x, y, 0.0) {
        return;
    }
    loop {
        let t = if t_x < t_y {
            x += step_x;
            let t = t_x;
            t_x += delta_x;
            t
        } else {
            y += step_y;
            let t = t_y;
            t_y += delta_y;
            t
        };
        if !t.is_finite() || t > max_cells || !visit(x, y, t * res) {
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn traversal_visits_each_crossed_cell_once() {
        let mut cells = Vec::new();
        traverse(
            Point2::new(0.0, 0.0),
            1.0,
            Point2::new(0.5, 0.5),
            Point2::new(1.0, 0.0),
            3.2,
            |x, y, _| {
                cells.push((x, y));
                true
            },
        );
        assert_eq!(cells, vec![(0, 0), (1, 0), (2, 0), (3, 0)]);
        // Along a grid line: still only the cells of its own row.
        let mut cells = Vec::new();
        traverse(
            Point2::new(0.0, 0.0),
            1.0,
            Point2::new(0.5, 2.0),
            Point2::new(1.0, 0.0),
            2.0,
            |x, y, _| {
                cells.push((x, y));
                true
            },
        );
        assert_eq!(cells, vec![(0, 2), (1, 2), (2, 2)]);
    }
}
