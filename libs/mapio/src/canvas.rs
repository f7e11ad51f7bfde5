//! A picture of a grid to draw on in map coordinates: for plans and material maps that a
//! person looks at.

use std::path::Path;

use tapmap_schemas::{OccupancyGrid, Point2};

use crate::{mapserver::write_file, MapIoError};

pub struct Canvas {
    picture: image::RgbImage,
    scale: u32,
    origin: Point2,
    resolution_m: f64,
    grid_height: u32,
}

impl Canvas {
    /// The grid in grey (free white, occupied black, unknown grey, grades in between), scaled up
    /// so that small maps show their markers (at most 1200 px on the long side, at most 8×).
    pub fn new(grid: &OccupancyGrid) -> Self {
        let scale = (1200 / grid.width.max(grid.height).max(1)).clamp(1, 8);
        let mut picture = image::RgbImage::new(grid.width * scale, grid.height * scale);
        for (index, cell) in grid.cells_i8().enumerate() {
            let (column, row) = (index as u32 % grid.width, index as u32 / grid.width);
            let grey = match cell {
                c if c < 0 => 180,
                c if c >= 65 => 0,
                c if c <= 19 => 255,
                c => 255 - (c as u32 * 255 / 100) as u8,
            };
            let top = (grid.height - 1 - row) * scale;
            for y in top..top + scale {
                for x in column * scale..(column + 1) * scale {
                    picture.put_pixel(x, y, image::Rgb([grey; 3]));
                }
            }
        }
        Self {
            picture,
            scale,
            origin: grid.origin.position(),
            resolution_m: grid.resolution_m as f64,
            grid_height: grid.height,
        }
    }

    /// Pixels per grid cell.
    pub fn scale(&self) -> u32 {
        self.scale
    }

    /// Picture pixel (x, y) of a map-frame point.
    fn pixel(&self, point: Point2) -> (f64, f64) {
        let cx = (point.x_m - self.origin.x_m) / self.resolution_m;
        let cy = (point.y_m - self.origin.y_m) / self.resolution_m;
        (
            cx * self.scale as f64,
            (self.grid_height as f64 - cy) * self.scale as f64,
        )
    }

    fn put(&mut self, x: i64, y: i64, color: [u8; 3]) {
        if x >= 0
            && y >= 0
            && (x as u32) < self.picture.width()
            && (y as u32) < self.picture.height()
        {
            self.picture
                .put_pixel(x as u32, y as u32, image::Rgb(color));
        }
    }

    /// Paints grid cell (column, row) and `grow` pixels around it.
    pub fn fill_cell(&mut self, column: u32, row: u32, grow: u32, color: [u8; 3]) {
        let top = (self.grid_height - 1 - row.min(self.grid_height - 1)) * self.scale;
        let left = column * self.scale;
        for y in top as i64 - grow as i64..(top + self.scale + grow) as i64 {
            for x in left as i64 - grow as i64..(left + self.scale + grow) as i64 {
                self.put(x, y, color);
            }
        }
    }

    /// A line `width` pixels wide.
    pub fn line(&mut self, from: Point2, to: Point2, width: u32, color: [u8; 3]) {
        let (x0, y0) = self.pixel(from);
        let (x1, y1) = self.pixel(to);
        let steps = (x1 - x0).abs().max((y1 - y0).abs()).ceil().max(1.0) as i64;
        let half = width as i64 / 2;
        for step in 0..=steps {
            let t = step as f64 / steps as f64;
            let (x, y) = ((x0 + (x1 - x0) * t) as i64, (y0 + (y1 - y0) * t) as i64);
            for dy in -half..=half {
                for dx in -half..=half {
                    self.put(x + dx, y + dy, color);
                }
            }
        }
    }

    /// A disc of `radius` pixels with a black outline (filled) or a ring (not filled).
    pub fn disc(&mut self, at: Point2, radius: u32, color: [u8; 3], filled: bool) {
        let (cx, cy) = self.pixel(at);
        let (cx, cy, r) = (cx as i64, cy as i64, radius as i64);
        for dy in -r - 1..=r + 1 {
            for dx in -r - 1..=r + 1 {
                let d2 = dx * dx + dy * dy;
                if d2 <= r * r {
                    if filled || d2 >= (r - 1) * (r - 1) {
                        self.put(cx + dx, cy + dy, color);
                    }
                } else if d2 <= (r + 1) * (r + 1) {
                    self.put(cx + dx, cy + dy, [0, 0, 0]);
                }
            }
        }
    }

    /// An × of `size` pixels.
    pub fn cross(&mut self, at: Point2, size: u32, color: [u8; 3]) {
        let (cx, cy) = self.pixel(at);
        let (cx, cy) = (cx as i64, cy as i64);
        for d in -(size as i64)..=size as i64 {
            self.put(cx + d, cy + d, color);
            self.put(cx + d, cy - d, color);
        }
    }

    pub fn save(&self, path: &Path) -> Result<(), MapIoError> {
        let mut bytes = std::io::Cursor::new(Vec::new());
        self.picture
            .write_to(&mut bytes, image::ImageFormat::Png)
            .map_err(|source| MapIoError::Image {
                path: path.to_path_buf(),
                source,
            })?;
        write_file(path, bytes.get_ref())
    }
}
