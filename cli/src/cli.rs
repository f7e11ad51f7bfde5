use std::path::PathBuf;

use clap::{Parser, Subcommand};
use tapmap_runtime::CommonArgs;

/// tapmap: map what a building is made of by tapping on it.
///
/// The commands that talk to services (`up`, `status`, `map`, `mission`, `record`, `service`)
/// take the Zenoh options (`--connect`, `--mode`, `--robot-id`, ...): by default they join the
/// router at tcp/127.0.0.1:7447 (the one `tapmap up` starts) as a client, for robot `robot1`.
/// The offline ones (`plan`, `features`, `synth`, `train`, `eval`, `classify`, `report`) need
/// no network. See the README for deployments.
#[derive(Debug, Parser)]
#[command(name = "tapmap", version, about, long_about)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run a deployment profile: an in-process Zenoh router plus the profile's services as
    /// supervised child processes (restarted per their policy). Ctrl-C stops everything.
    Up {
        /// The profile, e.g. deploy/local.toml.
        #[arg(long)]
        profile: PathBuf,
        #[command(flatten)]
        common: CommonArgs,
    },
    /// List the services that are alive (from their liveliness tokens) and what they report.
    Status {
        /// Print JSON for scripts.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        common: CommonArgs,
    },
    /// Plan on a map_server map: tap points (boundaries, corners, segments, γ spacing), the tour
    /// through them, and the next frontier. Needs no running service.
    Plan(crate::plan_cmd::PlanArgs),
    /// The 40 × 45 MFCC of a WAV clip, as the classifier computes it (librosa's values).
    Features(crate::features_cmd::FeaturesArgs),
    /// Write a synthetic data set of tap recordings: DIR/<class>/*.wav (stereo: front, rear).
    Synth(crate::synth_cmd::SynthArgs),
    /// Train the paper's CNN on DIR/<class>/*.wav and write it as ONNX (CPU, reproducible).
    #[cfg(feature = "train")]
    Train(crate::train_cmd::TrainArgs),
    /// Train the paper's CNN (needs a build with `--features train`).
    #[cfg(not(feature = "train"))]
    Train(crate::unbuilt::NotBuiltArgs),
    /// Score a model (and the SVM baseline) on labelled recordings: accuracy, precision,
    /// recall, confusion matrix.
    #[cfg(feature = "train")]
    Eval(crate::eval_cmd::EvalArgs),
    /// Score a model and the SVM baseline (needs a build with `--features train`).
    #[cfg(not(feature = "train"))]
    Eval(crate::unbuilt::NotBuiltArgs),
    /// Classify recordings with a model (default: the shipped one).
    Classify(crate::classify_cmd::ClassifyArgs),
    /// Cut a long recording of tapping one surface into one clip per tap: DIR/<label>/*.wav,
    /// with a picture of the waveform and the cuts.
    Cut(crate::cut_cmd::CutArgs),
    /// Record a labelled data set with the tap head: fire, record both microphones, write
    /// DIR/<label>/*.wav, --count times (ALSA + GPIO/serial on a robot; simulated or replay).
    Collect(crate::collect_cmd::CollectArgs),
    /// Read, export or import the material map held by the mapper.
    Map {
        #[command(subcommand)]
        command: MapCommand,
        #[command(flatten)]
        common: CommonArgs,
    },
    /// Run a whole simulated mission (the paper's Algorithm 1 on a simulated robot) and write a
    /// run folder: the material map, every tap with its audio, a Table I report, and
    /// mission.mcap (open it in Foxglove).
    Mission {
        #[command(flatten)]
        args: crate::mission_cmd::MissionArgs,
        #[command(flatten)]
        common: CommonArgs,
    },
    /// Record a running deployment into an MCAP file (the Foxglove channels: map, pose, scan,
    /// taps, segments, plan, audio, progress) until Ctrl-C or --duration-s.
    Record {
        #[command(flatten)]
        args: crate::record_cmd::RecordArgs,
        #[command(flatten)]
        common: CommonArgs,
    },
    /// Print Table I for one or more run folders (their report.json), e.g. runs/*.
    Report {
        /// Run folders or report.json files.
        #[arg(required = true)]
        runs: Vec<PathBuf>,
    },
    /// Run one service in this process (what `tapmap up` starts as child processes).
    Service {
        #[command(subcommand)]
        service: crate::services::ServiceCommand,
        #[command(flatten)]
        common: CommonArgs,
    },
}

#[derive(Debug, Subcommand)]
pub enum MapCommand {
    /// Print the live material map: observations, fused segment labels, taps per material.
    Get {
        #[arg(long)]
        json: bool,
    },
    /// Write the occupancy grid (map_server YAML + PGM), the material layer (YAML + indexed PNG
    /// with a `classes:` table), an overlay picture, and the map as JSON, into a folder.
    Export {
        #[arg(long)]
        out: PathBuf,
    },
    /// Load a map_server map (trinary, scale or raw; negate) as the occupancy grid.
    Import { file: PathBuf },
}

#[cfg(test)]
mod tests {
    use clap::CommandFactory;

    use super::*;

    #[test]
    fn only_the_commands_that_talk_to_services_show_the_zenoh_options() {
        let mut cli = Cli::command();
        let top = cli.render_long_help().to_string();
        assert!(!top.contains("--connect <"), "{top}");
        let mut seen = Vec::new();
        for command in cli.get_subcommands_mut() {
            let name = command.get_name().to_string();
            let help = command.render_long_help().to_string();
            let networked = matches!(
                name.as_str(),
                "up" | "status" | "map" | "mission" | "record" | "service"
            );
            assert_eq!(
                help.contains("--connect <") && help.contains("--robot-id <"),
                networked,
                "tapmap {name} --help:\n{help}"
            );
            seen.push(name);
        }
        for offline in [
            "cut", "plan", "features", "synth", "train", "eval", "classify", "report",
        ] {
            assert!(seen.iter().any(|s| s == offline), "no {offline} command");
        }
    }

    #[test]
    fn the_zenoh_options_go_after_the_command_and_reach_its_subcommands() {
        let cli = Cli::try_parse_from([
            "tapmap",
            "map",
            "get",
            "--json",
            "--connect",
            "tcp/127.0.0.1:9",
        ])
        .unwrap();
        let Command::Map { common, .. } = cli.command else {
            panic!("not map")
        };
        assert_eq!(common.connect, ["tcp/127.0.0.1:9"]);
        assert!(Cli::try_parse_from(["tapmap", "plan", "--connect", "tcp/127.0.0.1:9"]).is_err());
    }
}
