//! Points bucketed in square cells, to find those near a point without looking at every one:
//! the plan asks, for every boundary cell or tap point, which earlier taps lie near it, and the
//! earlier taps grow with the mission.

use std::collections::HashMap;

use tapmap_schemas::Point2;

/// Indices of points, bucketed by `cell_m` squares.
pub struct NearPoints {
    cell_m: f64,
    buckets: HashMap<(i64, i64), Vec<usize>>,
}

impl NearPoints {
    /// `points` bucketed in squares of `cell_m` (at least a millimetre).
    pub fn new(points: impl IntoIterator<Item = Point2>, cell_m: f64) -> Self {
        let cell_m = if cell_m.is_finite() {
            cell_m.max(1e-3)
        } else {
            1.0
        };
        let mut buckets: HashMap<(i64, i64), Vec<usize>> = HashMap::new();
        for (i, p) in points.into_iter().enumerate() {
            buckets.entry(Self::key(p, cell_m)).or_default().push(i);
        }
        Self { cell_m, buckets }
    }

    fn key(p: Point2, cell_m: f64) -> (i64, i64) {
        (
            (p.x_m / cell_m).floor() as i64,
            (p.y_m / cell_m).floor() as i64,
        )
    }

    /// Every index whose point may lie within `radius_m` of `p` (a superset: the caller checks
    /// the distance), in no particular order.
    pub fn around(&self, p: Point2, radius_m: f64) -> impl Iterator<Item = usize> + '_ {
        let (x0, y0) = Self::key(Point2::new(p.x_m - radius_m, p.y_m - radius_m), self.cell_m);
        let (x1, y1) = Self::key(Point2::new(p.x_m + radius_m, p.y_m + radius_m), self.cell_m);
        (y0..=y1)
            .flat_map(move |y| (x0..=x1).map(move |x| (x, y)))
            .filter_map(|key| self.buckets.get(&key))
            .flatten()
            .copied()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_point_within_the_radius_is_found() {
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state % 10_000) as f64 / 100.0 - 50.0
        };
        let points: Vec<Point2> = (0..2000).map(|_| Point2::new(next(), next())).collect();
        for cell_m in [0.3, 1.0, 7.5] {
            let near = NearPoints::new(points.iter().copied(), cell_m);
            for _ in 0..200 {
                let (p, r) = (Point2::new(next(), next()), (next() + 50.0) / 20.0);
                let mut found: Vec<usize> = near
                    .around(p, r)
                    .filter(|i| points[*i].distance_to(&p) <= r)
                    .collect();
                found.sort_unstable();
                let all: Vec<usize> = (0..points.len())
                    .filter(|i| points[*i].distance_to(&p) <= r)
                    .collect();
                assert_eq!(found, all);
            }
        }
    }
}
