use std::path::Path;

use tapmap_schemas::{Material, MaterialMap, OccupancyGrid, Point2};

use crate::{
    mapserver::{flip_rows, image_beside, write_file},
    Canvas, MapIoError,
};

/// Index 0 of the material layer: no material known in that cell.
const NONE_INDEX: u8 = 0;

/// The most classes a layer holds: palette indices 1 to 255.
pub const MAX_LAYER_CLASSES: usize = 255;

/// The classes of the material layer, in palette order from index 1: the paper's eight, then the
/// map's other classes by name ([`MaterialMap::classes`]), at most [`MAX_LAYER_CLASSES`].
pub fn layer_classes(map: &MaterialMap) -> Vec<Material> {
    let mut classes = map.classes();
    classes.truncate(MAX_LAYER_CLASSES);
    classes
}

fn index_of(classes: &[Material], material: Material) -> Option<u8> {
    classes
        .iter()
        .position(|class| *class == material)
        .map(|index| index as u8 + 1)
}

/// Grid cell of a map-frame point, if it lies on the grid.
fn cell_of(grid: &OccupancyGrid, point: Point2) -> Option<(u32, u32)> {
    let (sin, cos) = (-grid.origin.yaw_rad).sin_cos();
    let (dx, dy) = (point.x_m - grid.origin.x_m, point.y_m - grid.origin.y_m);
    let (local_x, local_y) = (dx * cos - dy * sin, dx * sin + dy * cos);
    let resolution = grid.resolution_m as f64;
    let (column, row) = (
        (local_x / resolution).floor(),
        (local_y / resolution).floor(),
    );
    if column < 0.0 || row < 0.0 || column >= grid.width as f64 || row >= grid.height as f64 {
        return None;
    }
    Some((column as u32, row as u32))
}

/// How far a point of a fused span may be from the wall it is drawn on, metres.
const SNAP_M: f64 = 0.15;
/// Occupancy at or above this is a wall (map_server's 0.65).
const OCCUPIED_MIN: i8 = 65;
/// Occupancy below this is free space (map_server's 0.196).
const FREE_BELOW: i8 = 20;

/// The material layer on the grid's cells (row-major, row 0 at the bottom like the grid):
/// 0 where nothing is known, 1 + the class's place in [`layer_classes`] along each fused span,
/// and at each tap.
///
/// Spans are drawn on the map's boundary cells (occupied, with a free 8-neighbour): each point
/// along a span's straight line is moved to the boundary cell nearest it within `SNAP_M`, and
/// points with none are left out. A segment whose ends lie on different walls (its line crosses
/// a room) is so drawn on its walls, not across the room.
pub fn material_layer(grid: &OccupancyGrid, map: &MaterialMap) -> Vec<u8> {
    let classes = layer_classes(map);
    let width = grid.width as usize;
    let mut layer = vec![NONE_INDEX; width * grid.height as usize];
    let value_at = |column: i64, row: i64| -> Option<i8> {
        (column >= 0 && row >= 0)
            .then(|| grid.cell(column as u32, row as u32))
            .flatten()
    };
    let is_boundary = |column: i64, row: i64| -> bool {
        value_at(column, row).is_some_and(|v| v >= OCCUPIED_MIN)
            && (-1..=1).any(|dy| {
                (-1..=1).any(|dx| {
                    value_at(column + dx, row + dy).is_some_and(|v| (0..FREE_BELOW).contains(&v))
                })
            })
    };
    let resolution = grid.resolution_m as f64;
    let snap_cells = (SNAP_M / resolution).ceil() as i64;
    // The boundary cell nearest `point` within SNAP_M.
    let snap = |point: Point2| -> Option<(u32, u32)> {
        let (column, row) = cell_of(grid, point)?;
        let (column, row) = (column as i64, row as i64);
        let mut best: Option<(i64, (i64, i64))> = None;
        for dy in -snap_cells..=snap_cells {
            for dx in -snap_cells..=snap_cells {
                let d = dx * dx + dy * dy;
                if (d as f64) * resolution * resolution > SNAP_M * SNAP_M
                    || best.is_some_and(|(b, _)| b <= d)
                {
                    continue;
                }
                if is_boundary(column + dx, row + dy) {
                    best = Some((d, (column + dx, row + dy)));
                }
            }
        }
        best.map(|(_, (c, r))| (c as u32, r as u32))
    };
    let step_m = resolution / 2.0;
    for segment in &map.segments {
        let length_m = segment.start.distance_to(&segment.end);
        if length_m <= 0.0 {
            continue;
        }
        let direction = Point2::new(
            (segment.end.x_m - segment.start.x_m) / length_m,
            (segment.end.y_m - segment.start.y_m) / length_m,
        );
        for span in segment.spans.iter().filter(|s| s.material.is_material()) {
            let Some(index) = index_of(&classes, span.material) else {
                continue;
            };
            let steps = ((span.to_m - span.from_m).max(0.0) / step_m).ceil() as usize;
            for step in 0..=steps {
                let along = (span.from_m + step as f64 * step_m).min(span.to_m);
                let point = Point2::new(
                    segment.start.x_m + direction.x_m * along,
                    segment.start.y_m + direction.y_m * along,
                );
                if let Some((column, row)) = snap(point) {
                    layer[row as usize * width + column as usize] = index;
                }
            }
        }
    }
    for stored in &map.observations {
        let observation = &stored.observation;
        if !observation.label.is_material() {
            continue;
        }
        let index = index_of(&classes, observation.label);
        if let (Some(index), Some((column, row))) =
            (index, cell_of(grid, observation.context.tap_point))
        {
            layer[row as usize * width + column as usize] = index;
        }
    }
    layer
}

/// Writes the material layer as an indexed PNG plus a YAML naming each index (`classes:`), on
/// the occupancy grid's geometry (same resolution, origin and size; rows flipped like map_saver).
pub fn save_material_layer(
    grid: &OccupancyGrid,
    map: &MaterialMap,
    yaml_path: &Path,
) -> Result<(), MapIoError> {
    let (png_name, png_path) = image_beside(yaml_path, "png")?;
    let classes = map.classes();
    if classes.len() > MAX_LAYER_CLASSES {
        return Err(MapIoError::invalid(
            yaml_path,
            format!(
                "the map holds {} classes; a material layer has room for {MAX_LAYER_CLASSES}",
                classes.len()
            ),
        ));
    }
    let layer = material_layer(grid, map);
    let flipped = flip_rows(&layer, grid.width as usize, grid.height as usize);
    let mut palette = vec![255u8, 255, 255];
    for material in &classes {
        palette.extend_from_slice(&material.color_rgb());
    }
    let mut bytes = Vec::new();
    {
        let mut encoder = png::Encoder::new(&mut bytes, grid.width, grid.height);
        encoder.set_color(png::ColorType::Indexed);
        encoder.set_depth(png::BitDepth::Eight);
        encoder.set_palette(palette);
        let png_error = |source| MapIoError::PngEncode {
            path: png_path.clone(),
            source,
        };
        let mut writer = encoder.write_header().map_err(png_error)?;
        writer.write_image_data(&flipped).map_err(png_error)?;
        writer.finish().map_err(png_error)?;
    }
    write_file(&png_path, &bytes)?;

    let mut yaml = format!(
        "# tapmap material layer: each pixel's palette index names its material (0: none).\nimage: {png_name}\nresolution: {:.6}\norigin: [{:.6}, {:.6}, {:.6}]\nmode: raw\nclasses:\n  - {{index: 0, name: none, color: [255, 255, 255]}}\n",
        grid.resolution_m, grid.origin.x_m, grid.origin.y_m, grid.origin.yaw_rad
    );
    for (index, material) in classes.iter().enumerate() {
        let [r, g, b] = material.color_rgb();
        yaml.push_str(&format!(
            "  - {{index: {}, name: {}, color: [{r}, {g}, {b}]}}\n",
            index + 1,
            yaml_string(material.name())
        ));
    }
    yaml.push_str("taps:\n");
    for (material, count) in map.counts() {
        yaml.push_str(&format!("  {}: {count}\n", yaml_string(material.name())));
    }
    write_file(yaml_path, yaml.as_bytes())
}

/// A picture for people: the occupancy grid in grey (free white, occupied black, unknown grey),
/// material spans in the paper's colours, taps as dots (empty taps as grey rings). Small maps are
/// scaled up so a marker is visible.
pub fn save_overlay(
    grid: &OccupancyGrid,
    map: &MaterialMap,
    png_path: &Path,
) -> Result<(), MapIoError> {
    let mut canvas = Canvas::new(grid);
    let scale = canvas.scale();
    let classes = layer_classes(map);
    let layer = material_layer(grid, map);
    for (index, value) in layer.iter().enumerate() {
        let Some(material) = (*value as usize)
            .checked_sub(1)
            .and_then(|i| classes.get(i))
        else {
            continue;
        };
        let (column, row) = (index as u32 % grid.width, index as u32 / grid.width);
        canvas.fill_cell(column, row, scale, material.color_rgb());
    }
    let marker = (3 * scale).max(3);
    for stored in &map.observations {
        let observation = &stored.observation;
        let label = observation.label;
        canvas.disc(
            observation.context.tap_point,
            marker,
            label.color_rgb(),
            label.is_material(),
        );
    }
    canvas.save(png_path)
}

/// A class name as a YAML scalar that reads back as the same string (quoted where needed).
fn yaml_string(name: &str) -> String {
    serde_yaml_ng::to_string(name)
        .map(|text| text.trim_end().to_string())
        .unwrap_or_else(|_| format!("{name:?}"))
}
