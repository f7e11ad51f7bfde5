use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use tapmap_schemas::{OccupancyGrid, Pose2D, CELL_UNKNOWN};

use crate::MapIoError;

/// How pixel values become occupancy values (map_server's `mode`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MapMode {
    /// Occupied, free or unknown by the two thresholds.
    #[default]
    Trinary,
    /// Between the thresholds, occupancy scales linearly (1..99); transparent pixels are unknown.
    Scale,
    /// The pixel value is the occupancy value (0..100, 255 unknown).
    Raw,
}

/// The fields of a map_server YAML.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapMetadata {
    pub image: PathBuf,
    pub resolution: f64,
    pub origin: Vec<f64>,
    #[serde(default, deserialize_with = "bool_or_int")]
    pub negate: bool,
    #[serde(default = "default_occupied")]
    pub occupied_thresh: f64,
    #[serde(default = "default_free")]
    pub free_thresh: f64,
    #[serde(default)]
    pub mode: MapMode,
}

fn default_occupied() -> f64 {
    0.65
}

fn default_free() -> f64 {
    0.196
}

/// map_server writes `negate: 0`; some hand-written maps say `negate: false`.
fn bool_or_int<'de, D: serde::Deserializer<'de>>(deserializer: D) -> Result<bool, D::Error> {
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum BoolOrInt {
        Bool(bool),
        Int(i64),
    }
    Ok(match BoolOrInt::deserialize(deserializer)? {
        BoolOrInt::Bool(value) => value,
        BoolOrInt::Int(value) => value != 0,
    })
}

impl MapMetadata {
    fn validate(&self, path: &Path) -> Result<Pose2D, MapIoError> {
        if !(self.resolution.is_finite() && self.resolution > 0.0) {
            return Err(MapIoError::invalid(
                path,
                format!("resolution must be positive, got {}", self.resolution),
            ));
        }
        if !(0.0..=1.0).contains(&self.free_thresh)
            || !(0.0..=1.0).contains(&self.occupied_thresh)
            || self.free_thresh >= self.occupied_thresh
        {
            return Err(MapIoError::invalid(
                path,
                format!(
                    "thresholds must satisfy 0 <= free_thresh ({}) < occupied_thresh ({}) <= 1",
                    self.free_thresh, self.occupied_thresh
                ),
            ));
        }
        match self.origin.as_slice() {
            [x, y] => Ok(Pose2D::new(*x, *y, 0.0)),
            [x, y, yaw] => Ok(Pose2D::new(*x, *y, *yaw)),
            other => Err(MapIoError::invalid(
                path,
                format!("origin must be [x, y, yaw], got {} numbers", other.len()),
            )),
        }
        .and_then(|origin| {
            if origin.x_m.is_finite() && origin.y_m.is_finite() && origin.yaw_rad.is_finite() {
                Ok(origin)
            } else {
                Err(MapIoError::invalid(path, "origin is not finite"))
            }
        })
    }
}

/// Loads a map_server map (YAML plus the image it names, relative to the YAML's folder).
pub fn load_map(yaml_path: &Path) -> Result<OccupancyGrid, MapIoError> {
    load_map_with(yaml_path, None)
}

/// [`load_map`] with the YAML's `occupied_thresh` replaced: a map whose walls were drawn in
/// grey (an image editor's anti-aliasing) needs a lower one for its walls to count.
pub fn load_map_with(
    yaml_path: &Path,
    occupied_thresh: Option<f64>,
) -> Result<OccupancyGrid, MapIoError> {
    let text = std::fs::read_to_string(yaml_path).map_err(|err| MapIoError::io(yaml_path, err))?;
    let mut metadata: MapMetadata =
        serde_yaml_ng::from_str(&text).map_err(|source| MapIoError::Yaml {
            path: yaml_path.to_path_buf(),
            source,
        })?;
    if let Some(threshold) = occupied_thresh {
        metadata.occupied_thresh = threshold;
    }
    let origin = metadata.validate(yaml_path)?;
    let image_path = match yaml_path.parent() {
        Some(dir) if metadata.image.is_relative() => dir.join(&metadata.image),
        _ => metadata.image.clone(),
    };
    let picture = crate::read_picture(&image_path)?;
    let (width, height) = (picture.width(), picture.height());
    let mut cells = vec![CELL_UNKNOWN; width as usize * height as usize];
    let mut put = |column: u32, image_row: u32, average: f64, alpha: f64| {
        let value = pixel_to_cell(average, alpha, &metadata).ok_or_else(|| {
            MapIoError::invalid(
                &image_path,
                format!(
                    "raw-mode pixel {average} at ({column}, {image_row}) is not an occupancy value"
                ),
            )
        })?;
        let grid_row = height - 1 - image_row;
        cells[grid_row as usize * width as usize + column as usize] = value;
        Ok::<(), MapIoError>(())
    };
    if let image::DynamicImage::ImageLuma8(grey) = &picture {
        // The common case (map_saver's PGM, grey PNGs), without an RGBA copy.
        for (column, image_row, pixel) in grey.enumerate_pixels() {
            put(column, image_row, pixel.0[0] as f64, 1.0)?;
        }
    } else {
        let has_alpha = picture.color().has_alpha();
        let rgba = picture.to_rgba8();
        drop(picture);
        for (column, image_row, pixel) in rgba.enumerate_pixels() {
            let [r, g, b, a] = pixel.0;
            // map_server averages the colour channels (not alpha).
            let average = (r as f64 + g as f64 + b as f64) / 3.0;
            let alpha = if has_alpha { a as f64 / 255.0 } else { 1.0 };
            put(column, image_row, average, alpha)?;
        }
    }
    OccupancyGrid::new(0, metadata.resolution as f32, width, height, origin, cells)
        .map_err(|err| MapIoError::invalid(yaml_path, err.to_string()))
}

/// One pixel to one cell, as ROS 1's map_server image_loader does it.
fn pixel_to_cell(average: f64, alpha: f64, metadata: &MapMetadata) -> Option<i8> {
    if metadata.mode == MapMode::Raw {
        let value = average.round() as i64;
        return match value {
            0..=100 => Some(value as i8),
            255 => Some(CELL_UNKNOWN),
            _ => None,
        };
    }
    let occupancy = if metadata.negate {
        average / 255.0
    } else {
        (255.0 - average) / 255.0
    };
    Some(if occupancy > metadata.occupied_thresh {
        100
    } else if occupancy < metadata.free_thresh {
        0
    } else if metadata.mode == MapMode::Trinary || alpha < 1.0 {
        CELL_UNKNOWN
    } else {
        let ratio =
            (occupancy - metadata.free_thresh) / (metadata.occupied_thresh - metadata.free_thresh);
        (1.0 + 98.0 * ratio).round() as i8
    })
}

/// The cut-offs map_saver uses to write a grid: a cell at or below `free_max` is free (254), one
/// at or above `occupied_min` is occupied (0), everything else (unknown, and grades in between)
/// is 205. The YAML written beside the picture names the matching thresholds so the file loads
/// back to the same trinary cells.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SaveThresholds {
    pub free_max: i8,
    pub occupied_min: i8,
}

impl Default for SaveThresholds {
    /// The thresholds of the YAML that [`save_map`] writes (free below 19.6 %, occupied above
    /// 65 %), so a saved map loads back to the same trinary cells. (map_saver's own defaults,
    /// only 0 free and only 100 occupied, would turn graded SLAM cells into unknown.)
    fn default() -> Self {
        Self {
            free_max: 19,
            occupied_min: 66,
        }
    }
}

/// Writes `grid` as map_server YAML + PGM (`<stem>.pgm` beside `yaml_path`).
pub fn save_map(
    grid: &OccupancyGrid,
    yaml_path: &Path,
    thresholds: SaveThresholds,
) -> Result<(), MapIoError> {
    let (pgm_name, pgm_path) = image_beside(yaml_path, "pgm")?;
    let pixels: Vec<u8> = grid
        .cells_i8()
        .map(|cell| {
            if cell < 0 {
                205
            } else if cell <= thresholds.free_max {
                254
            } else if cell >= thresholds.occupied_min {
                0
            } else {
                205
            }
        })
        .collect();
    let (width, height) = (grid.width, grid.height);
    let mut pgm = format!(
        "P5\n# CREATOR: tapmap {:.3} m/pix\n{width} {height}\n255\n",
        grid.resolution_m
    )
    .into_bytes();
    pgm.extend_from_slice(&flip_rows(&pixels, width as usize, height as usize));
    write_file(&pgm_path, &pgm)?;
    let yaml = format!(
        "image: {pgm_name}\nresolution: {:.6}\norigin: [{:.6}, {:.6}, {:.6}]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
        grid.resolution_m, grid.origin.x_m, grid.origin.y_m, grid.origin.yaw_rad
    );
    write_file(yaml_path, yaml.as_bytes())
}

/// The name and path of the image that goes beside a map YAML: `<stem>.<extension>`.
pub(crate) fn image_beside(
    yaml_path: &Path,
    extension: &str,
) -> Result<(String, PathBuf), MapIoError> {
    let stem = yaml_path
        .file_stem()
        .and_then(|s| s.to_str())
        .ok_or_else(|| MapIoError::invalid(yaml_path, "the YAML path has no file name"))?;
    let name = format!("{stem}.{extension}");
    let path = yaml_path.with_file_name(&name);
    Ok((name, path))
}

/// Grid rows (row 0 at the bottom) to picture rows (row 0 at the top), or back.
pub(crate) fn flip_rows(cells: &[u8], width: usize, height: usize) -> Vec<u8> {
    let mut flipped = Vec::with_capacity(cells.len());
    for row in (0..height).rev() {
        flipped.extend_from_slice(&cells[row * width..(row + 1) * width]);
    }
    flipped
}

/// Writes a file through a temporary sibling and a rename, so a crash never leaves half a map.
pub(crate) fn write_file(path: &Path, bytes: &[u8]) -> Result<(), MapIoError> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|err| MapIoError::io(dir, err))?;
    }
    let mut temporary = path.as_os_str().to_owned();
    temporary.push(".partial");
    let temporary = PathBuf::from(temporary);
    std::fs::write(&temporary, bytes).map_err(|err| MapIoError::io(&temporary, err))?;
    std::fs::rename(&temporary, path).map_err(|err| MapIoError::io(path, err))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn metadata(mode: MapMode, negate: bool) -> MapMetadata {
        MapMetadata {
            image: "x.pgm".into(),
            resolution: 0.05,
            origin: vec![0.0, 0.0, 0.0],
            negate,
            occupied_thresh: 0.65,
            free_thresh: 0.196,
            mode,
        }
    }

    #[test]
    fn trinary_pixels() {
        let m = metadata(MapMode::Trinary, false);
        assert_eq!(pixel_to_cell(254.0, 1.0, &m), Some(0));
        assert_eq!(pixel_to_cell(0.0, 1.0, &m), Some(100));
        assert_eq!(pixel_to_cell(205.0, 1.0, &m), Some(-1));
        let negated = metadata(MapMode::Trinary, true);
        assert_eq!(pixel_to_cell(254.0, 1.0, &negated), Some(100));
        assert_eq!(pixel_to_cell(0.0, 1.0, &negated), Some(0));
    }

    #[test]
    fn scale_pixels_are_graded() {
        let m = metadata(MapMode::Scale, false);
        // occupancy 0.5 lies between the thresholds.
        let value = pixel_to_cell(127.5, 1.0, &m).unwrap();
        assert!((1..99).contains(&value), "{value}");
        assert_eq!(
            pixel_to_cell(127.5, 0.5, &m),
            Some(-1),
            "transparent is unknown"
        );
    }

    #[test]
    fn raw_pixels_are_values() {
        let m = metadata(MapMode::Raw, false);
        assert_eq!(pixel_to_cell(42.0, 1.0, &m), Some(42));
        assert_eq!(pixel_to_cell(255.0, 1.0, &m), Some(-1));
        assert_eq!(pixel_to_cell(150.0, 1.0, &m), None);
    }
}
