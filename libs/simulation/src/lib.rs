//! The simulated robot, the embedded default that stands in for GMapping, the ROS navigation
//! stack and the robot's hardware, so a whole mission runs on a laptop.
//!
//! * [`world`]: worlds drawn as pictures whose colours are materials, with per-object
//!   properties, and the materials a robot can reach in them.
//! * [`lidar`]: a 2D LiDAR by exact ray casting, with range noise.
//! * [`slam`]: log-odds occupancy mapping into GMapping's −1/0/100 grid, at the pose the robot
//!   believes (localisation error blurs the map as it would on a robot).
//! * [`nav`]: A* on the map built so far, kept clear by the robot's radius, pulled straight.
//! * [`simulation`]: the robot itself: true pose and estimate, driving on a simulated clock, and
//!   the solenoid tapper (a tap hits what lies within its 15 mm stroke, or is empty).
//!
//! The `tapmap-sim` service runs all of it on the keys the ros-bridge uses on a real robot.

mod grid_astar;
pub mod lidar;
pub mod nav;
mod raster;
pub mod simulation;
pub mod slam;
pub mod world;

pub use world::World;
