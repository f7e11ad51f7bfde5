//! Import/export against the real ROS map_server maps in `../shared/maps/`.

use std::path::{Path, PathBuf};

use tapmap_mapio::*;
use tapmap_schemas::{OccupancyGrid, Pose2D};

fn shared_maps() -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/maps");
    let mut maps: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|err| {
            panic!(
                "{}: {err} (shared/ must sit beside the checkout)",
                dir.display()
            )
        })
        .filter_map(|entry| entry.ok().map(|e| e.path()))
        .filter(|path| path.extension().is_some_and(|ext| ext == "yaml"))
        .collect();
    maps.sort();
    assert!(
        maps.len() >= 5,
        "expected the five shared maps, found {maps:?}"
    );
    maps
}

#[test]
fn every_shared_map_round_trips_cell_for_cell() {
    let out = tempfile::tempdir().unwrap();
    for yaml in shared_maps() {
        let grid = load_map(&yaml).unwrap_or_else(|err| panic!("{}: {err}", yaml.display()));
        let counts = grid.cells_i8().fold([0usize; 3], |mut c, v| {
            c[match v {
                -1 => 0,
                0 => 1,
                _ => 2,
            }] += 1;
            c
        });
        assert!(
            counts[1] > 0 && counts[2] > 0,
            "{}: no free or no occupied cells",
            yaml.display()
        );
        let name = yaml.file_name().unwrap();
        let saved = out.path().join(name);
        save_map(&grid, &saved, SaveThresholds::default()).unwrap();
        let back = load_map(&saved).unwrap();
        assert_eq!(back.width, grid.width);
        assert_eq!(back.height, grid.height);
        assert_eq!(back.resolution_m, grid.resolution_m);
        assert!((back.origin.x_m - grid.origin.x_m).abs() < 1e-6);
        assert!((back.origin.y_m - grid.origin.y_m).abs() < 1e-6);
        assert!(
            back.cell_bytes() == grid.cell_bytes(),
            "{}: cells differ after export + import",
            yaml.display()
        );
    }
}

#[test]
fn the_tb3_map_matches_its_published_statistics() {
    // SOURCES.csv: 384 x 384, free 0.054, occupied 0.006, unknown 0.941.
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/maps");
    let grid = load_map(&dir.join("tb3_world_gmapping.yaml")).unwrap();
    assert_eq!((grid.width, grid.height), (384, 384));
    let n = grid.cell_count() as f64;
    let frac = |pred: fn(i8) -> bool| grid.cells_i8().filter(|v| pred(*v)).count() as f64 / n;
    assert!((frac(|v| v == 0) - 0.054).abs() < 0.002);
    assert!((frac(|v| v == 100) - 0.006).abs() < 0.002);
    assert!((frac(|v| v == -1) - 0.941).abs() < 0.002);
    assert_eq!(grid.origin, Pose2D::new(-10.0, -10.0, 0.0));
}

#[test]
fn rows_are_flipped_like_map_server() {
    let out = tempfile::tempdir().unwrap();
    // Picture (top row first): occupied, then free. The grid's row 0 is the bottom: free.
    std::fs::write(out.path().join("m.pgm"), b"P5\n2 2\n255\n\x00\x00\xfe\xfe").unwrap();
    std::fs::write(
        out.path().join("m.yaml"),
        "image: m.pgm\nresolution: 0.1\norigin: [1, 2, 0]\nnegate: false\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
    )
    .unwrap();
    let grid = load_map(&out.path().join("m.yaml")).unwrap();
    assert_eq!(grid.cell(0, 0), Some(0));
    assert_eq!(grid.cell(1, 1), Some(100));
}

#[test]
fn bad_files_give_clear_errors() {
    let out = tempfile::tempdir().unwrap();
    let dir = out.path();
    let missing = load_map(&dir.join("nope.yaml")).unwrap_err();
    assert!(missing.to_string().contains("nope.yaml"), "{missing}");

    std::fs::write(dir.join("bad.yaml"), "image: [unclosed").unwrap();
    assert!(matches!(
        load_map(&dir.join("bad.yaml")),
        Err(MapIoError::Yaml { .. })
    ));

    std::fs::write(
        dir.join("noimg.yaml"),
        "image: gone.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n",
    )
    .unwrap();
    assert!(matches!(
        load_map(&dir.join("noimg.yaml")),
        Err(MapIoError::Io { .. })
    ));

    std::fs::write(dir.join("corrupt.pgm"), b"P5\n100 100\n255\n\x00").unwrap();
    std::fs::write(
        dir.join("corrupt.yaml"),
        "image: corrupt.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n",
    )
    .unwrap();
    assert!(matches!(
        load_map(&dir.join("corrupt.yaml")),
        Err(MapIoError::Image { .. })
    ));

    std::fs::write(dir.join("ok.pgm"), b"P5\n1 1\n255\n\x00").unwrap();
    std::fs::write(
        dir.join("res.yaml"),
        "image: ok.pgm\nresolution: -1\norigin: [0, 0, 0]\n",
    )
    .unwrap();
    assert!(matches!(
        load_map(&dir.join("res.yaml")),
        Err(MapIoError::Invalid { .. })
    ));
    std::fs::write(dir.join("thr.yaml"), "image: ok.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nfree_thresh: 0.9\noccupied_thresh: 0.1\n").unwrap();
    assert!(matches!(
        load_map(&dir.join("thr.yaml")),
        Err(MapIoError::Invalid { .. })
    ));
}

#[test]
fn graded_cells_export_by_threshold() {
    let grid = OccupancyGrid::new(0, 0.05, 4, 1, Pose2D::default(), vec![0, 10, 50, 90]).unwrap();
    let out = tempfile::tempdir().unwrap();
    let yaml = out.path().join("g.yaml");
    save_map(&grid, &yaml, SaveThresholds::default()).unwrap();
    let back = load_map(&yaml).unwrap();
    assert_eq!(back.cells_i8().collect::<Vec<_>>(), vec![0, 0, -1, 100]);
}

/// Spans are drawn on the walls: a segment along a wall paints its boundary cells; one whose
/// ends lie on opposite walls paints those walls, not the room between them.
#[test]
fn spans_are_drawn_on_boundary_cells_not_across_rooms() {
    use tapmap_schemas::*;
    // 3 m × 2 m at 0.05 m: two-cell walls along the bottom and the top, free between.
    let (width, height) = (60u32, 40u32);
    let cells: Vec<i8> = (0..width * height)
        .map(|i| match i / width {
            0 | 1 | 38 | 39 => 100,
            _ => 0,
        })
        .collect();
    let grid = OccupancyGrid::new(0, 0.05, width, height, Pose2D::default(), cells).unwrap();
    let span = |from_m: f64, to_m: f64, material: Material| MaterialSpan {
        from_m,
        to_m,
        material,
        confidence: 0.9,
        taps: 1,
    };
    let map = MaterialMap {
        seq: 1,
        observations: vec![],
        segments: vec![
            FusedSegment {
                segment_id: 1,
                start: Point2::new(0.525, 0.075),
                end: Point2::new(0.525, 1.925),
                spans: vec![span(0.0, 1.85, Material::Metal)],
            },
            FusedSegment {
                segment_id: 2,
                start: Point2::new(1.0, 0.07),
                end: Point2::new(2.9, 0.08),
                spans: vec![
                    span(0.0, 1.0, Material::Wall),
                    span(1.0, 1.9, Material::Glass),
                ],
            },
        ],
    };
    let layer = material_layer(&grid, &map);
    // Points in the middle of cells (the f32 resolution puts cell edges a hair off 0.05 k).
    let at = |x: f64, y: f64| layer[(y / 0.05) as usize * width as usize + (x / 0.05) as usize];
    let code = |m: Material| m.paper_index().unwrap() as u8 + 1;
    assert_eq!(at(1.5, 0.075), code(Material::Wall));
    assert_eq!(at(2.5, 0.075), code(Material::Glass));
    assert_eq!(at(0.525, 1.925), code(Material::Metal), "the far wall");
    assert_eq!(at(0.525, 0.075), code(Material::Metal), "the near wall");
    for y in [0.3, 0.7, 1.0, 1.5] {
        assert_eq!(at(0.525, y), 0, "nothing drawn across the room at y = {y}");
    }
    assert_eq!(at(1.5, 0.025), 0, "the wall's far side is not its boundary");
}

#[test]
fn the_material_layer_marks_spans_and_taps_in_palette_order() {
    use tapmap_schemas::*;
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/maps");
    let grid = load_map(&dir.join("tb3_world_gmapping.yaml")).unwrap();
    let tap = |n: u32, x: f64, y: f64, label: Material| {
        let mut probabilities = vec![0.0f32; Material::COUNT];
        probabilities[label.paper_index().unwrap()] = 1.0;
        StoredObservation {
            seq: n as u64,
            observation: MaterialObservation {
                stamp_ns: 0,
                context: TapContext {
                    tap_id: TapId::new(format!("t{n}")).unwrap(),
                    tap_point: Point2::new(x, y),
                    tap_yaw_rad: 0.0,
                    map_from_base_link: Pose2D::new(x - 0.3, y, 0.0),
                    segment: None,
                    ground_truth: None,
                },
                classes: Material::ALL.to_vec(),
                probabilities,
                label,
                model_id: "t".into(),
            },
        }
    };
    let map = MaterialMap {
        seq: 3,
        observations: vec![
            tap(1, 1.0, 0.5, Material::Wood),
            tap(2, -1.0, -0.5, Material::Metal),
            tap(3, 0.0, 1.5, Material::Empty),
        ],
        segments: vec![FusedSegment {
            segment_id: 1,
            start: Point2::new(-1.5, -1.8),
            end: Point2::new(1.5, -1.8),
            spans: vec![
                MaterialSpan {
                    from_m: 0.0,
                    to_m: 1.0,
                    material: Material::Wall,
                    confidence: 0.9,
                    taps: 1,
                },
                MaterialSpan {
                    from_m: 1.0,
                    to_m: 3.0,
                    material: Material::Glass,
                    confidence: 0.8,
                    taps: 2,
                },
            ],
        }],
    };
    let layer = material_layer(&grid, &map);
    // Cell of a map point: origin (-10, -10), 0.05 m cells (the f32 resolution, as on the wire).
    let resolution = grid.resolution_m as f64;
    let at = |x: f64, y: f64| {
        let (c, r) = (
            ((x + 10.0) / resolution) as usize,
            ((y + 10.0) / resolution) as usize,
        );
        layer[r * grid.width as usize + c]
    };
    assert_eq!(
        at(1.0, 0.5),
        Material::Wood.paper_index().unwrap() as u8 + 1
    );
    assert_eq!(
        at(-1.0, -0.5),
        Material::Metal.paper_index().unwrap() as u8 + 1
    );
    assert_eq!(at(0.0, 1.5), 0, "empty taps do not paint the layer");
    assert_eq!(at(5.0, 5.0), 0);

    // TAPMAP_TEST_OUT keeps the pictures for a person to look at.
    let kept = std::env::var_os("TAPMAP_TEST_OUT").map(PathBuf::from);
    let scratch = tempfile::tempdir().unwrap();
    let out = kept.unwrap_or_else(|| scratch.path().to_path_buf());
    save_material_layer(&grid, &map, &out.join("materials.yaml")).unwrap();
    save_overlay(&grid, &map, &out.join("overlay.png")).unwrap();
    let png = image::open(out.join("materials.png")).unwrap();
    assert_eq!((png.width(), png.height()), (grid.width, grid.height));
    let yaml = std::fs::read_to_string(out.join("materials.yaml")).unwrap();
    assert!(
        yaml.contains("{index: 1, name: metal, color: [135, 206, 235]}"),
        "{yaml}"
    );
}
