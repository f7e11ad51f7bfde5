//! The name of every tapmap service. A service's liveliness token is `alive/<name>` and its
//! status `status/<name>` (built by [`Keys`](crate::Keys)); the name is also its
//! `tapmap service <name>` subcommand and a profile's `name = "…"`. The CLI's service registry
//! binds each name to its service's arguments and `run`.

pub const MAPPER: &str = "mapper";
pub const PLANNER: &str = "planner";
pub const AUDIO_CAPTURE: &str = "audio-capture";
pub const DENOISER: &str = "denoiser";
pub const CLASSIFIER: &str = "classifier";
pub const SIM: &str = "sim";
pub const EXECUTOR: &str = "executor";
pub const DASHBOARD: &str = "dashboard";
pub const ROS_BRIDGE: &str = "ros-bridge";
pub const FOXGLOVE: &str = "foxglove";
