//! map_server files to and from tapmap occupancy grids, and the material layer on top.
//!
//! * [`load_map`] reads a map_server YAML and its PGM/PNG exactly as ROS 1's map_server does
//!   (modes `trinary`, `scale` and `raw`, `negate`, both thresholds, rows flipped so that grid row
//!   0 is the bottom of the picture).
//! * [`save_map`] writes map_saver's conventions: free 254, occupied 0, unknown 205, rows flipped,
//!   with a YAML that loads it back.
//! * [`save_material_layer`] writes the material map as an indexed PNG with a YAML whose
//!   `classes:` table names each index, and [`save_overlay`] a picture of both for people.

mod canvas;
mod error;
mod mapserver;
mod material;
mod picture;

pub use canvas::Canvas;
pub use error::MapIoError;
pub use mapserver::{load_map, load_map_with, save_map, MapMetadata, MapMode, SaveThresholds};
pub use material::{material_layer, save_material_layer, save_overlay};
pub use picture::{read_picture, MAX_PICTURE_BYTES, MAX_PICTURE_PIXELS};
