//! Worlds: a map_server-style YAML naming a PNG whose colours are materials.
//!
//! ```yaml
//! image: hallway.png          # relative to this file
//! resolution: 0.05            # metres per pixel
//! origin: [0.0, 0.0, 0.0]     # map-frame pose of the picture's lower-left corner
//! start: [1.0, 2.5, 0.0]      # where the robot starts: x, y, yaw
//! other_material: concrete    # what black ("other obstacle") pixels sound like
//! objects:                    # optional: per-object properties that change the sound
//!   - name: cabinet-1
//!     box: [4.0, 0.2, 5.0, 0.8]   # x_min, y_min, x_max, y_max in metres
//!     size: 1.3                   # 1 = the data set's typical object
//! ```
//!
//! Pixels: white is free, black is an obstacle of `other_material`, and the paper's palette
//! (Fig. 6) names the seven materials: metal sky blue, plastic green, concrete red, glass purple,
//! cardboard blue, wall (hardboard) yellow, wood brown. Colours within a small distance of a
//! palette colour count as it (image editors smooth edges); anything else is an error that names
//! the pixel, so a mistyped colour is caught when the world is loaded, not during a mission.

use std::path::{Path, PathBuf};

use serde::Deserialize;
use tapmap_schemas::{Material, Point2, Pose2D};

pub use tapmap_planning::fit::solid_distance;

use crate::raster::traverse;

#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    #[error("cannot read {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path} is not a world file: {reason}")]
    Yaml { path: PathBuf, reason: String },
    #[error("{path}: cannot decode the picture: {reason}")]
    Image { path: PathBuf, reason: String },
    #[error("{path}: {reason}")]
    Invalid { path: PathBuf, reason: String },
}

/// What one cell of the world is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Cell {
    Free,
    Solid(Material),
}

impl Cell {
    pub fn is_solid(self) -> bool {
        matches!(self, Cell::Solid(_))
    }
}

/// Properties of one object, from the world file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldObject {
    pub name: String,
    /// x_min, y_min, x_max, y_max, metres.
    #[serde(rename = "box")]
    pub bounds: [f64; 4],
    #[serde(default = "one")]
    pub size: f32,
}

fn one() -> f32 {
    1.0
}

impl WorldObject {
    pub fn contains(&self, point: Point2, margin_m: f64) -> bool {
        let [x0, y0, x1, y1] = self.bounds;
        point.x_m >= x0 - margin_m
            && point.x_m <= x1 + margin_m
            && point.y_m >= y0 - margin_m
            && point.y_m <= y1 + margin_m
    }

    /// Where along the object's longer side `point` lies, 0..1.
    pub fn position_of(&self, point: Point2) -> f32 {
        let [x0, y0, x1, y1] = self.bounds;
        let along = if x1 - x0 >= y1 - y0 {
            (point.x_m - x0) / (x1 - x0).max(1e-6)
        } else {
            (point.y_m - y0) / (y1 - y0).max(1e-6)
        };
        along.clamp(0.0, 1.0) as f32
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct WorldFile {
    image: PathBuf,
    resolution: f64,
    origin: Vec<f64>,
    start: Vec<f64>,
    #[serde(default)]
    other_material: Option<String>,
    #[serde(default)]
    objects: Vec<WorldObject>,
    #[serde(default)]
    description: Option<String>,
}

/// A loaded world: cells row-major from the lower-left corner (row 0 at the bottom, as in an
/// occupancy grid).
#[derive(Debug, Clone)]
pub struct World {
    pub name: String,
    pub description: String,
    pub resolution_m: f64,
    pub origin: Point2,
    pub width: u32,
    pub height: u32,
    cells: Vec<Cell>,
    pub start: Pose2D,
    pub objects: Vec<WorldObject>,
}

/// Directions tried from each standing place when looking for what can be tapped.
const REACH_DIRECTIONS: usize = 72;

/// How far (RGB distance) a pixel may be from a palette colour and still be it.
const COLOUR_TOLERANCE: i32 = 48;

fn classify_pixel(rgb: [u8; 3], other: Material) -> Option<Cell> {
    let distance = |c: [u8; 3]| -> i32 {
        (0..3)
            .map(|i| (rgb[i] as i32 - c[i] as i32).pow(2))
            .sum::<i32>()
    };
    let mut best: Option<(i32, Cell)> = None;
    let mut consider = |colour: [u8; 3], cell: Cell| {
        let d = distance(colour);
        if best.is_none_or(|(b, _)| d < b) {
            best = Some((d, cell));
        }
    };
    consider([255, 255, 255], Cell::Free);
    consider([0, 0, 0], Cell::Solid(other));
    for material in Material::ALL.into_iter().filter(|m| m.is_material()) {
        consider(material.color_rgb(), Cell::Solid(material));
    }
    best.filter(|(d, _)| *d <= COLOUR_TOLERANCE * COLOUR_TOLERANCE)
        .map(|(_, cell)| cell)
}

impl World {
    /// Where a ray from `from` along `yaw_rad` first enters a solid cell (exact traversal of
    /// the cells, Amanatides and Woo): the distance and the cell's coordinates. `None` when
    /// nothing solid lies within `max_m` (or the ray leaves the world, whose outside counts as
    /// empty).
    pub fn cast(&self, from: Point2, yaw_rad: f64, max_m: f64) -> Option<(f64, (i64, i64))> {
        let direction = Point2::new(yaw_rad.cos(), yaw_rad.sin());
        let mut found = None;
        traverse(
            self.origin,
            self.resolution_m,
            from,
            direction,
            max_m,
            |x, y, entry_m| match self.cell(x, y) {
                Some(Cell::Solid(_)) => {
                    found = Some((entry_m, (x, y)));
                    false
                }
                Some(Cell::Free) => true,
                None => false,
            },
        );
        found
    }

    pub fn load(yaml_path: &Path) -> Result<Self, WorldError> {
        let text = std::fs::read_to_string(yaml_path).map_err(|source| WorldError::Io {
            path: yaml_path.to_owned(),
            source,
        })?;
        let file: WorldFile = serde_yaml_ng::from_str(&text).map_err(|err| WorldError::Yaml {
            path: yaml_path.to_owned(),
            reason: err.to_string(),
        })?;
        let invalid = |reason: String| WorldError::Invalid {
            path: yaml_path.to_owned(),
            reason,
        };
        if !(file.resolution.is_finite() && file.resolution > 0.0 && file.resolution <= 1.0) {
            return Err(invalid(format!(
                "resolution must be in (0, 1] m, got {}",
                file.resolution
            )));
        }
        let origin = match file.origin.as_slice() {
            [x, y] | [x, y, _] if x.is_finite() && y.is_finite() => Point2::new(*x, *y),
            _ => return Err(invalid("origin must be [x, y] or [x, y, yaw]".into())),
        };
        if file.origin.get(2).is_some_and(|yaw| *yaw != 0.0) {
            return Err(invalid("a rotated origin is not supported".into()));
        }
        let start = match file.start.as_slice() {
            [x, y] => Pose2D::new(*x, *y, 0.0),
            [x, y, yaw] => Pose2D::new(*x, *y, *yaw),
            _ => return Err(invalid("start must be [x, y] or [x, y, yaw]".into())),
        };
        let other = match &file.other_material {
            None => Material::Concrete,
            Some(name) => Material::paper_class(name)
                .filter(|m| m.is_material())
                .ok_or_else(|| invalid(format!("other_material {name:?} is not a material")))?,
        };
        let image_path = yaml_path
            .parent()
            .unwrap_or(Path::new("."))
            .join(&file.image);
        // Bounded: the header's size is checked before the picture is decoded.
        let picture = tapmap_mapio::read_picture(&image_path)
            .map_err(|err| WorldError::Image {
                path: image_path.clone(),
                // The path is said once, by this error.
                reason: match err {
                    tapmap_mapio::MapIoError::Invalid { reason, .. } => reason,
                    tapmap_mapio::MapIoError::Image { source, .. } => source.to_string(),
                    tapmap_mapio::MapIoError::Io { source, .. } => source.to_string(),
                    other => other.to_string(),
                },
            })?
            .to_rgb8();
        let (width, height) = picture.dimensions();
        if width < 8 || height < 8 || width as u64 * height as u64 > 64_000_000 {
            return Err(invalid(format!(
                "the picture is {width} x {height}; a world needs 8 x 8 to 64 M pixels"
            )));
        }
        let mut cells = vec![Cell::Free; width as usize * height as usize];
        let mut bad: Option<(u32, u32, [u8; 3])> = None;
        let mut bad_count = 0usize;
        for (x, y, pixel) in picture.enumerate_pixels() {
            let row = height - 1 - y;
            match classify_pixel(pixel.0, other) {
                Some(cell) => cells[row as usize * width as usize + x as usize] = cell,
                None => {
                    bad_count += 1;
                    bad.get_or_insert((x, y, pixel.0));
                }
            }
        }
        if let Some((x, y, [r, g, b])) = bad {
            return Err(WorldError::Invalid {
                path: image_path,
                reason: format!(
                    "{bad_count} pixels are not a palette colour, the first at column {x}, row \
                     {y} (#{r:02x}{g:02x}{b:02x}); use white (free), black (other obstacle) or a \
                     material's colour"
                ),
            });
        }
        for object in &file.objects {
            let [x0, y0, x1, y1] = object.bounds;
            if !(x0 < x1 && y0 < y1 && object.size.is_finite() && object.size > 0.0) {
                return Err(invalid(format!(
                    "object {:?} needs box [x_min, y_min, x_max, y_max] and size > 0",
                    object.name
                )));
            }
        }
        let world = World {
            name: yaml_path
                .file_stem()
                .and_then(|s| s.to_str())
                .unwrap_or("world")
                .to_string(),
            description: file.description.unwrap_or_default(),
            resolution_m: file.resolution,
            origin,
            width,
            height,
            cells,
            start,
            objects: file.objects,
        };
        match world.cell_at(start.position()) {
            Some(Cell::Free) => Ok(world),
            Some(Cell::Solid(_)) => Err(invalid(format!(
                "the start ({}, {}) is inside an obstacle",
                start.x_m, start.y_m
            ))),
            None => Err(invalid(format!(
                "the start ({}, {}) is outside the picture",
                start.x_m, start.y_m
            ))),
        }
    }

    /// A world from cells (row 0 at the bottom), for tests and generated worlds.
    pub fn from_cells(
        name: &str,
        resolution_m: f64,
        width: u32,
        height: u32,
        cells: Vec<Cell>,
        start: Pose2D,
    ) -> Self {
        assert_eq!(cells.len(), width as usize * height as usize);
        World {
            name: name.into(),
            description: String::new(),
            resolution_m,
            origin: Point2::new(0.0, 0.0),
            width,
            height,
            cells,
            start,
            objects: Vec::new(),
        }
    }

    /// A `width` x `height` cell room with one-cell walls of `material`, for tests and probes.
    pub fn walled_room(
        resolution_m: f64,
        width: u32,
        height: u32,
        material: Material,
        start: Pose2D,
    ) -> Self {
        let mut cells = vec![Cell::Free; width as usize * height as usize];
        for (i, cell) in cells.iter_mut().enumerate() {
            let (x, y) = (i as u32 % width, i as u32 / width);
            if x == 0 || y == 0 || x == width - 1 || y == height - 1 {
                *cell = Cell::Solid(material);
            }
        }
        Self::from_cells("room", resolution_m, width, height, cells, start)
    }

    /// Makes one cell solid (or free), for building worlds in code.
    pub fn set(&mut self, x: u32, y: u32, cell: Cell) {
        if x < self.width && y < self.height {
            self.cells[(y * self.width + x) as usize] = cell;
        }
    }

    pub fn cell(&self, x: i64, y: i64) -> Option<Cell> {
        if x < 0 || y < 0 || x >= self.width as i64 || y >= self.height as i64 {
            return None;
        }
        Some(self.cells[y as usize * self.width as usize + x as usize])
    }

    /// The cell containing `point`; `None` outside the world.
    pub fn cell_at(&self, point: Point2) -> Option<Cell> {
        let (x, y) = self.cell_coords(point);
        self.cell(x, y)
    }

    /// Column and row of the cell containing `point` (may lie outside the world).
    pub fn cell_coords(&self, point: Point2) -> (i64, i64) {
        (
            ((point.x_m - self.origin.x_m) / self.resolution_m).floor() as i64,
            ((point.y_m - self.origin.y_m) / self.resolution_m).floor() as i64,
        )
    }

    pub fn cells(&self) -> &[Cell] {
        &self.cells
    }

    /// The world as a map that knew everything: free cells 0, solid cells 100 (what a perfect
    /// SLAM would end with). The yardstick a mission is measured against plans on it.
    pub fn true_grid(&self) -> tapmap_schemas::OccupancyGrid {
        let mut grid = tapmap_schemas::OccupancyGrid::unknown(
            0,
            self.resolution_m as f32,
            self.width,
            self.height,
            Pose2D::new(self.origin.x_m, self.origin.y_m, 0.0),
        );
        for (i, cell) in self.cells.iter().enumerate() {
            let value = if cell.is_solid() { 100 } else { 0 };
            grid.set_cell(i as u32 % self.width, i as u32 / self.width, value);
        }
        grid
    }

    pub fn width_m(&self) -> f64 {
        self.width as f64 * self.resolution_m
    }

    pub fn height_m(&self) -> f64 {
        self.height as f64 * self.resolution_m
    }

    /// The object whose box holds `point` (within a cell), if any.
    pub fn object_at(&self, point: Point2) -> Option<&WorldObject> {
        self.objects
            .iter()
            .find(|o| o.contains(point, self.resolution_m))
    }

    /// Materials that appear in the world.
    pub fn materials_present(&self) -> Vec<Material> {
        let mut seen: Vec<Material> = Vec::new();
        for cell in &self.cells {
            if let Cell::Solid(material) = cell {
                if !seen.contains(material) {
                    seen.push(*material);
                }
            }
        }
        seen.sort();
        seen
    }

    /// Materials a robot of `robot_radius_m` starting at `start` can tap: from some pose it can
    /// reach, a straight line of at most `reach_m` meets the material before anything else.
    pub fn materials_reachable(&self, robot_radius_m: f64, reach_m: f64) -> Vec<Material> {
        let clearance = self.clearance_m();
        let w = self.width as i64;
        let standable = |x: i64, y: i64| -> bool {
            self.cell(x, y) == Some(Cell::Free) && clearance[(y * w + x) as usize] > robot_radius_m
        };
        let (sx, sy) = self.cell_coords(self.start.position());
        let mut seen = vec![false; self.cells.len()];
        let mut stack = Vec::new();
        if standable(sx, sy) {
            seen[(sy * w + sx) as usize] = true;
            stack.push((sx, sy));
        }
        let mut found: Vec<Material> = Vec::new();
        while let Some((x, y)) = stack.pop() {
            if clearance[(y * w + x) as usize] <= reach_m + self.resolution_m {
                // What a tap from here could hit: the first solid cell along each direction
                // (an obstacle in between hides what lies behind it).
                let centre = Point2::new(
                    self.origin.x_m + (x as f64 + 0.5) * self.resolution_m,
                    self.origin.y_m + (y as f64 + 0.5) * self.resolution_m,
                );
                for k in 0..REACH_DIRECTIONS {
                    let yaw = k as f64 * std::f64::consts::TAU / REACH_DIRECTIONS as f64;
                    if let Some((_, (hx, hy))) = self.cast(centre, yaw, reach_m) {
                        if let Some(Cell::Solid(material)) = self.cell(hx, hy) {
                            if !found.contains(&material) {
                                found.push(material);
                            }
                        }
                    }
                }
            }
            for (dx, dy) in [(1, 0), (-1, 0), (0, 1), (0, -1)] {
                let (nx, ny) = (x + dx, y + dy);
                if standable(nx, ny) && !seen[(ny * w + nx) as usize] {
                    seen[(ny * w + nx) as usize] = true;
                    stack.push((nx, ny));
                }
            }
        }
        found.sort();
        found
    }

    /// Distance from each cell's centre to the nearest solid cell's centre, metres (a brute
    /// force within a window, enough for robot-sized clearances).
    pub fn clearance_m(&self) -> Vec<f64> {
        solid_distance(
            self.width,
            self.height,
            self.resolution_m,
            |i| self.cells[i].is_solid(),
            1.0,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn palette_colours_and_near_misses_are_read_others_refused() {
        let other = Material::Concrete;
        assert_eq!(classify_pixel([255, 255, 255], other), Some(Cell::Free));
        assert_eq!(
            classify_pixel([0, 0, 0], other),
            Some(Cell::Solid(Material::Concrete))
        );
        assert_eq!(
            classify_pixel([135, 206, 235], other),
            Some(Cell::Solid(Material::Metal))
        );
        assert_eq!(
            classify_pixel([250, 210, 10], other),
            Some(Cell::Solid(Material::Wall))
        );
        assert_eq!(classify_pixel([255, 128, 255], other), None);
    }

    fn write_world(dir: &Path, pixels: &[(u32, u32, [u8; 3])], extra: &str) -> PathBuf {
        let mut picture = image::RgbImage::from_pixel(20, 10, image::Rgb([255, 255, 255]));
        for (x, y, rgb) in pixels {
            picture.put_pixel(*x, *y, image::Rgb(*rgb));
        }
        picture.save(dir.join("w.png")).unwrap();
        let yaml = dir.join("w.yaml");
        std::fs::write(
            &yaml,
            format!(
                "image: w.png\nresolution: 0.1\norigin: [0, 0, 0]\nstart: [0.55, 0.55, 0]\n{extra}"
            ),
        )
        .unwrap();
        yaml
    }

    #[test]
    fn rows_are_flipped_so_row_zero_is_the_bottom() {
        let dir = tempfile::tempdir().unwrap();
        // Picture row 0 is the top: world row 9.
        let yaml = write_world(dir.path(), &[(3, 0, [237, 28, 36])], "");
        let world = World::load(&yaml).unwrap();
        assert_eq!(world.cell(3, 9), Some(Cell::Solid(Material::Concrete)));
        assert_eq!(
            world.cell_at(Point2::new(0.35, 0.95)),
            Some(Cell::Solid(Material::Concrete))
        );
        assert_eq!(world.materials_present(), vec![Material::Concrete]);
    }

    #[test]
    fn bad_worlds_say_what_is_wrong() {
        let dir = tempfile::tempdir().unwrap();
        let yaml = write_world(dir.path(), &[(2, 2, [255, 0, 255])], "");
        let err = World::load(&yaml).unwrap_err().to_string();
        assert!(
            err.contains("column 2, row 2") && err.contains("#ff00ff"),
            "{err}"
        );
        let yaml = write_world(dir.path(), &[(5, 4, [0, 0, 0])], "");
        // start (0.55, 0.55) is column 5, world row 5 = picture row 4.
        let err = World::load(&yaml).unwrap_err().to_string();
        assert!(err.contains("inside an obstacle"), "{err}");
        let yaml = write_world(dir.path(), &[], "other_material: unobtainium\n");
        let err = World::load(&yaml).unwrap_err().to_string();
        assert!(err.contains("unobtainium"), "{err}");
        std::fs::write(dir.path().join("x.yaml"), "image: [").unwrap();
        assert!(World::load(&dir.path().join("x.yaml")).is_err());
    }

    #[test]
    fn reachable_materials_exclude_what_the_robot_cannot_get_near() {
        // A 4 m x 2 m room of wall; a metal block in the open; a glass block walled in.
        let (w, h) = (40u32, 20u32);
        let mut cells = vec![Cell::Free; (w * h) as usize];
        let mut set = |x: u32, y: u32, c: Cell| cells[(y * w + x) as usize] = c;
        for x in 0..w {
            set(x, 0, Cell::Solid(Material::Wall));
            set(x, h - 1, Cell::Solid(Material::Wall));
        }
        for y in 0..h {
            set(0, y, Cell::Solid(Material::Wall));
            set(w - 1, y, Cell::Solid(Material::Wall));
            set(30, y, Cell::Solid(Material::Wall));
        }
        set(15, 10, Cell::Solid(Material::Metal));
        set(35, 10, Cell::Solid(Material::Glass));
        let world = World::from_cells("t", 0.1, w, h, cells, Pose2D::new(0.55, 0.55, 0.0));
        assert_eq!(
            world.materials_present(),
            vec![Material::Metal, Material::Glass, Material::Wall]
        );
        assert_eq!(
            world.materials_reachable(0.2, 0.5),
            vec![Material::Metal, Material::Wall]
        );
    }
}
