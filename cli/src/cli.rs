use std::path::PathBuf;

use clap::{Parser, Subcommand};
use tapmap_runtime::CommonArgs;

/// tapmap: map what a building is made of by tapping on it.
///
/// Every command talks Zenoh; by default it joins the router at tcp/127.0.0.1:7447 (the one
/// `tapmap up` starts) as a client, for robot `robot1`. See the README for deployments.
#[derive(Debug, Parser)]
#[command(name = "tapmap", version, about, long_about)]
pub struct Cli {
    #[command(flatten)]
    pub common: CommonArgs,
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
    },
    /// List the services that are alive (from their liveliness tokens) and what they report.
    Status {
        /// Print JSON for scripts.
        #[arg(long)]
        json: bool,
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
    /// Read, export or import the material map held by the mapper.
    #[command(subcommand)]
    Map(MapCommand),
    /// Run a whole simulated mission (the paper's Algorithm 1 on a simulated robot) and write a
    /// run folder: the material map, every tap with its audio, and a Table I report.
    Mission(crate::mission_cmd::MissionArgs),
    /// Print Table I for one or more run folders (their report.json), e.g. runs/*.
    Report {
        /// Run folders or report.json files.
        #[arg(required = true)]
        runs: Vec<PathBuf>,
    },
    /// Run one service in this process (what `tapmap up` starts as child processes).
    #[command(subcommand)]
    Service(crate::services::ServiceCommand),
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
