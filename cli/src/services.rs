//! The service registry: every service's name, arguments and `run`, in one list. The `tapmap
//! service <name>` subcommands, the names a profile may use, the check of a profile's
//! arguments, and the profiles `tapmap mission` writes all come from it.
//!
//! Each service crate exports, at its root, `SERVICE` (its name, from
//! `tapmap_schemas::services`), its clap arguments type and
//! `run(session, keys, args, shutdown)`.

use anyhow::Context;
use clap::{Args, FromArgMatches, Subcommand};
use tapmap_runtime::{CancellationToken, CommonArgs, Session};
use tapmap_schemas::Keys;

macro_rules! registry {
    ($($(#[doc = $doc:literal])* $(#[cfg($cfg:meta)])? $variant:ident => $krate:ident :: $args:ident;)*) => {
        /// Run one service in this process (what `tapmap up` starts as child processes).
        #[derive(Debug, Subcommand)]
        pub enum ServiceCommand {
            $(
                $(#[doc = $doc])*
                $(#[cfg($cfg)])?
                #[command(name = $krate::SERVICE)]
                // Boxed: the arguments of some services are large (the ros-bridge's).
                $variant(Box<$krate::$args>),
            )*
        }

        impl ServiceCommand {
            /// Every service's name, as `tapmap service` and profiles spell it.
            pub const NAMES: &'static [&'static str] = &[$($(#[cfg($cfg)])? $krate::SERVICE),*];

            /// The service this command runs.
            pub fn name(&self) -> &'static str {
                match self {
                    $($(#[cfg($cfg)])? Self::$variant(_) => $krate::SERVICE,)*
                }
            }

            /// Runs the service until `shutdown` fires or it fails.
            pub async fn run(
                self,
                session: Session,
                keys: Keys,
                shutdown: CancellationToken,
            ) -> anyhow::Result<()> {
                let name = self.name();
                match self {
                    $(
                        $(#[cfg($cfg)])?
                        Self::$variant(args) => $krate::run(session, keys, *args, shutdown)
                            .await
                            .with_context(|| format!("{name} failed")),
                    )*
                }
            }
        }
    };
}

registry! {
    /// The material map's system of record.
    Mapper => tapmap_mapper::MapperArgs;
    /// Tap plans and frontiers on query (stateless).
    Planner => tapmap_planner::PlannerArgs;
    /// The tap head: fires, records both microphones, delivers the clip to the denoiser.
    AudioCapture => tapmap_audio_capture::CaptureArgs;
    /// NLMS noise cancelling of each tap's clip, with the rear microphone as reference.
    Denoiser => tapmap_denoiser::DenoiserArgs;
    /// MFCC and the CNN: one material observation per tap, delivered to the mapper.
    Classifier => tapmap_classifier::ClassifierArgs;
    /// The simulated robot: world, LiDAR, occupancy mapping, navigation, the tapper.
    Sim => tapmap_sim::SimArgs;
    /// The mission: Algorithm 1's loop of planning, touring, tapping and exploring.
    Executor => tapmap_executor::ExecutorArgs;
    /// The operator's live page of the material map (HTTP, server-sent events).
    Dashboard => tapmap_dashboard::DashboardArgs;
    /// The mission in Foxglove: a Foxglove WebSocket server, and an MCAP recording.
    Foxglove => tapmap_foxglove::FoxgloveArgs;
    /// A real robot in place of the sim: a ROS 2 node over rmw_zenoh (slam_toolbox, Nav2), or
    /// ROS 1 (GMapping, move_base; the `ros` feature). The map and tf, the LiDAR, the goals.
    RosBridge => tapmap_ros_bridge::RosBridgeArgs;
}

impl ServiceCommand {
    /// Parses `tapmap service <name> <args…>` as the child process will, so a profile with a
    /// wrong flag is refused when it is loaded rather than when its service starts.
    pub fn parse(name: &str, args: &[String]) -> Result<Self, clap::Error> {
        // The launcher puts the shared options after the name too.
        let command = CommonArgs::augment_args(Self::augment_subcommands(
            clap::Command::new("service")
                .bin_name("tapmap service")
                .no_binary_name(true),
        ));
        let words = std::iter::once(name).chain(args.iter().map(String::as_str));
        let matches = command.try_get_matches_from(words)?;
        Self::from_arg_matches(&matches)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_service_is_registered_once() {
        let mut names = ServiceCommand::NAMES.to_vec();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), ServiceCommand::NAMES.len());
        assert_eq!(names.len(), 10);
        let command = ServiceCommand::augment_subcommands(clap::Command::new("service"));
        let subcommands: Vec<&str> = command.get_subcommands().map(|c| c.get_name()).collect();
        assert_eq!(subcommands, ServiceCommand::NAMES);
        let parsed = ServiceCommand::parse("planner", &[]).unwrap();
        assert_eq!(parsed.name(), "planner");
    }

    #[test]
    fn arguments_are_checked_by_the_service_parser() {
        let args = |words: &[&str]| words.iter().map(|w| w.to_string()).collect::<Vec<_>>();
        assert!(ServiceCommand::parse("executor", &args(&["--gamma", "0.5"])).is_ok());
        assert!(ServiceCommand::parse("executor", &args(&["--gama", "0.5"])).is_err());
        assert!(ServiceCommand::parse("mapper", &args(&["--gamma", "0.5"])).is_err());
        assert!(ServiceCommand::parse("nope", &[]).is_err());
        let common = args(&["--connect", "tcp/127.0.0.1:7447", "--db", "x.sqlite"]);
        assert!(ServiceCommand::parse("mapper", &common).is_ok());
    }
}
