//! The end-to-end tests: several services or real processes at once (the `tapmap` binary, a
//! Zenoh router, ROS 1, a browser). They are one test binary, so the whole CLI with every
//! service is linked once for all of them; each module is one area (see its own header).
//! `cargo test -p tapmap --test e2e mission::` runs one area. The ROS 1 robot and the training
//! commands need the CLI's `ros` and `train` features, which `./test` turns on.

mod common;

mod access_control;
#[cfg(feature = "train")]
mod custom_classes;
mod dashboard_browser;
mod features_cli;
mod foxglove_live;
mod launcher;
mod layers;
mod link_loss;
mod mission;
mod pipeline;
mod plan_cli;
mod planner_service;
#[cfg(feature = "ros")]
mod robot_ros1;
mod robot_ros2;
#[cfg(feature = "train")]
mod train_cli;
