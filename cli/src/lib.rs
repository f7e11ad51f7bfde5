//! The `tapmap` CLI's commands and the launcher that supervises service processes.

pub mod batch;
pub mod channels;
pub mod classify_cmd;
pub mod cli;
pub mod collect_cmd;
pub mod cut_cmd;
#[cfg(feature = "train")]
pub mod eval_cmd;
pub mod features_cmd;
pub mod launcher;
pub mod map_cmd;
pub mod mission_cmd;
pub mod oracle;
pub mod plan_cmd;
pub mod profile;
pub mod record_cmd;
pub mod report;
pub mod services;
pub mod status;
pub mod synth_cmd;
#[cfg(feature = "train")]
pub mod train_cmd;
pub mod unbuilt;
