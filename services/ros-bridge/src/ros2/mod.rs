//! ROS 2 over rmw_zenoh (readiness): the map and the robot's pose, from a ROS 2 robot whose
//! nodes run rmw_zenoh. Goals to Nav2 are not bridged yet.

pub mod msgs;
mod node;
pub mod wire;

pub use node::grid_from_ros2;
pub(crate) use node::run;
