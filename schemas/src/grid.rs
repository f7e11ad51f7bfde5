use serde::{Deserialize, Serialize};

use crate::{
    codec::{Message, MessageKind},
    InvalidMessage, Pose2D,
};

/// The value nav_msgs/OccupancyGrid uses for a cell nobody has seen.
pub const CELL_UNKNOWN: i8 = -1;

/// A nav_msgs/OccupancyGrid: `-1` unknown, `0..=100` probability of occupancy in percent.
///
/// Cells are row-major starting at `origin` (the map-frame pose of cell (0, 0)'s corner), x along
/// a row, y across rows, exactly as ROS lays them out. They are carried as raw bytes
/// (`serde_bytes`), each byte an `i8` reinterpreted: a 4000 × 4000 grid is one 16 MB copy, not 16
/// million varints. Read them through [`OccupancyGrid::cell`] or [`OccupancyGrid::cells_i8`];
/// never test `== 0` for free space (graded maps exist): threshold instead.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OccupancyGrid {
    /// Time of the map, nanoseconds on the mission clock.
    pub stamp_ns: u64,
    /// Edge length of one cell, metres.
    pub resolution_m: f32,
    pub width: u32,
    pub height: u32,
    /// Map-frame pose of the corner of cell (0, 0).
    pub origin: Pose2D,
    #[serde(with = "serde_bytes")]
    cells: Vec<u8>,
}

impl OccupancyGrid {
    /// Builds a grid from `i8` cells; fails when the count does not match `width * height`.
    pub fn new(
        stamp_ns: u64,
        resolution_m: f32,
        width: u32,
        height: u32,
        origin: Pose2D,
        cells: Vec<i8>,
    ) -> Result<Self, InvalidMessage> {
        let grid = Self {
            stamp_ns,
            resolution_m,
            width,
            height,
            origin,
            // i8 -> u8 is a bit-for-bit reinterpretation.
            cells: cells.into_iter().map(|cell| cell as u8).collect(),
        };
        grid.validate()?;
        Ok(grid)
    }

    /// A grid of `width * height` unknown cells.
    pub fn unknown(
        stamp_ns: u64,
        resolution_m: f32,
        width: u32,
        height: u32,
        origin: Pose2D,
    ) -> Self {
        Self {
            stamp_ns,
            resolution_m,
            width,
            height,
            origin,
            cells: vec![CELL_UNKNOWN as u8; width as usize * height as usize],
        }
    }

    /// The cell at column `x`, row `y`, or `None` outside the grid.
    pub fn cell(&self, x: u32, y: u32) -> Option<i8> {
        if x >= self.width || y >= self.height {
            return None;
        }
        self.cells
            .get(y as usize * self.width as usize + x as usize)
            .map(|byte| *byte as i8)
    }

    /// Sets one cell; ignores coordinates outside the grid and clamps values to -1..=100.
    pub fn set_cell(&mut self, x: u32, y: u32, value: i8) {
        if x < self.width && y < self.height {
            let index = y as usize * self.width as usize + x as usize;
            self.cells[index] = value.clamp(CELL_UNKNOWN, 100) as u8;
        }
    }

    /// Every cell as `i8`, row-major.
    pub fn cells_i8(&self) -> impl ExactSizeIterator<Item = i8> + '_ {
        self.cells.iter().map(|byte| *byte as i8)
    }

    /// The cells' raw bytes (each an `i8`), row-major.
    pub fn cell_bytes(&self) -> &[u8] {
        &self.cells
    }

    pub fn cell_count(&self) -> usize {
        self.cells.len()
    }
}

impl Message for OccupancyGrid {
    const KIND: MessageKind = MessageKind::OccupancyGrid;

    /// As nav_msgs/OccupancyGrid reads: `data` holds the cells row by row, -1 unknown and
    /// 0–100 percent occupied.
    fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "stamp_ns": self.stamp_ns,
            "resolution_m": self.resolution_m,
            "width": self.width,
            "height": self.height,
            "origin": self.origin,
            "data": self.cells_i8().collect::<Vec<i8>>(),
        })
    }

    fn validate(&self) -> Result<(), InvalidMessage> {
        let expected = self.width as u64 * self.height as u64;
        if self.cells.len() as u64 != expected {
            return Err(InvalidMessage::new(format!(
                "{} cells for a {} x {} grid (expected {expected})",
                self.cells.len(),
                self.width,
                self.height
            )));
        }
        if !(self.resolution_m.is_finite() && self.resolution_m > 0.0) {
            return Err(InvalidMessage::new(format!(
                "resolution_m must be positive and finite, got {}",
                self.resolution_m
            )));
        }
        self.origin.validate("origin")?;
        // -1 is 0xFF; 0..=100 are themselves. Anything else is not an occupancy value. The
        // branch-free fold vectorises (a 4000 x 4000 grid checks in about a millisecond); the
        // offending cell is looked for only when there is one.
        let is_bad = |b: u8| (b > 100) & (b != 0xFF);
        if self.cells.iter().fold(false, |any, &b| any | is_bad(b)) {
            let bad = self
                .cells
                .iter()
                .find(|&&b| is_bad(b))
                .copied()
                .unwrap_or(0);
            return Err(InvalidMessage::new(format!(
                "cell value {} is outside -1..=100",
                bad as i8
            )));
        }
        Ok(())
    }
}

/// Where the robot is: the transform map ← base_link, as SLAM (or the sim) estimates it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RobotPose {
    pub stamp_ns: u64,
    pub map_from_base_link: Pose2D,
}

impl Message for RobotPose {
    const KIND: MessageKind = MessageKind::RobotPose;

    fn validate(&self) -> Result<(), InvalidMessage> {
        self.map_from_base_link.validate("map_from_base_link")
    }
}
