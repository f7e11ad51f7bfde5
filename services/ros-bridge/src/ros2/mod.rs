//! ROS 2 over rmw_zenoh: tapmap joins a ROS 2 robot's graph as a node of its own (liveliness
//! tokens, attachments, transient-local topics as rmw_zenoh keeps them) and reads its map, tf
//! and LiDAR. No ROS 2 install on tapmap's side.

pub mod graph;
pub mod material;
pub mod msgs;
pub mod nav2;
mod node;
mod publish;
pub mod wire;

pub(crate) use node::run;
pub use node::{accept, grid_from_ros2, SampleError, HASH_NOT_SUPPORTED};
