//! Shi-Tomasi against OpenCV: vectors made by `tests/data/make_corner_vectors.py` with
//! opencv-python's goodFeaturesToTrack and cornerMinEigenVal (regenerate with the script; it
//! needs `pip install opencv-python-headless numpy`).

use tapmap_planning::{
    corners::{good_features_to_track, CornerParams},
    ClassifiedGrid, Thresholds,
};
use tapmap_schemas::{OccupancyGrid, Pose2D};

fn grid_from_rows(rows: &[String]) -> ClassifiedGrid {
    let (width, height) = (rows[0].len() as u32, rows.len() as u32);
    // Drawing row i is grid row i.
    let cells = rows
        .iter()
        .flat_map(|row| row.chars().map(|c| if c == '#' { 100i8 } else { 0 }))
        .collect();
    let grid = OccupancyGrid::new(0, 0.05, width, height, Pose2D::default(), cells).unwrap();
    ClassifiedGrid::new(&grid, Thresholds::default())
}

#[test]
fn corners_and_responses_match_opencv() {
    let text = include_str!("data/corner_vectors.json");
    let vectors: serde_json::Value = serde_json::from_str(text).unwrap();
    for case in vectors["cases"].as_array().unwrap() {
        let name = case["name"].as_str().unwrap();
        let rows: Vec<String> = case["rows"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r.as_str().unwrap().to_string())
            .collect();
        let grid = grid_from_rows(&rows);
        let params = CornerParams {
            quality_level: case["quality_level"].as_f64().unwrap(),
            min_distance_cells: case["min_distance"].as_f64().unwrap(),
            block_size: case["block_size"].as_u64().unwrap() as u32,
            max_corners: 0,
        };
        let ours: Vec<(i64, i64)> = good_features_to_track(&grid, params)
            .iter()
            .map(|c| (c.x as i64, c.y as i64))
            .collect();
        let theirs: Vec<(i64, i64)> = case["corners"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| (c[0].as_i64().unwrap(), c[1].as_i64().unwrap()))
            .collect();
        // The same corners. Their order may differ where OpenCV's responses differ only by float
        // rounding (a few 1e-8 apart): OpenCV sorts by those last bits, tapmap treats them as
        // ties (see corners.rs).
        let (mut ours_sorted, mut theirs_sorted) = (ours.clone(), theirs.clone());
        ours_sorted.sort_unstable();
        theirs_sorted.sort_unstable();
        assert_eq!(
            ours_sorted, theirs_sorted,
            "{name}: corners differ from OpenCV's"
        );
        let responses = tapmap_planning::corners::min_eigen_values(&grid, params.block_size);
        for sample in case["response_samples"].as_array().unwrap() {
            let (x, y) = (
                sample[0].as_i64().unwrap() as i32,
                sample[1].as_i64().unwrap() as i32,
            );
            let expected = sample[2].as_f64().unwrap();
            let got = responses[grid.index(x, y)] as f64;
            assert!(
                (got - expected).abs() <= 1e-5 + 1e-4 * expected.abs(),
                "{name}: response at ({x}, {y}) is {got}, OpenCV {expected}"
            );
        }
    }
}
