//! The `tapmap` CLI's commands and the launcher that supervises service processes.

pub mod cli;
pub mod features_cmd;
pub mod launcher;
pub mod map_cmd;
pub mod plan_cmd;
pub mod profile;
pub mod status;
pub mod synth_cmd;
