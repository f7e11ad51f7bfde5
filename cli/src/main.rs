//! `tapmap`: one CLI for the whole system. `tapmap up` runs a deployment profile (a Zenoh router
//! in-process and each service as a child process of this same binary, `tapmap service <name>`),
//! `tapmap status` lists what is alive, `tapmap map …` reads and writes the material map.

use anyhow::Context;
use clap::Parser;
use tapmap::cli::{Cli, Command, MapCommand};

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Status { .. } | Command::Map { .. } => tapmap_runtime::init_tracing_for_command(),
        _ => tapmap_runtime::init_tracing(),
    }
    let runtime = match tokio::runtime::Runtime::new() {
        Ok(runtime) => runtime,
        Err(err) => {
            eprintln!("error: cannot start the async runtime: {err}");
            return std::process::ExitCode::FAILURE;
        }
    };
    match runtime.block_on(dispatch(cli)) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

#[cfg(not(feature = "train"))]
const TRAIN: &str = "burn and linfa";

async fn dispatch(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Up { profile, common } => tapmap::launcher::up(&profile, &common).await,
        Command::Status { json, common } => tapmap::status::print(&common, json).await,
        Command::Plan(args) => tapmap::plan_cmd::run(&args),
        Command::Features(args) => tapmap::features_cmd::run(&args),
        Command::Synth(args) => tapmap::synth_cmd::run(&args),
        #[cfg(feature = "train")]
        Command::Train(args) => tapmap::train_cmd::run(&args),
        #[cfg(feature = "train")]
        Command::Eval(args) => tapmap::eval_cmd::run(&args),
        #[cfg(not(feature = "train"))]
        Command::Train(args) => tapmap::unbuilt::refuse("train", "train", TRAIN, &args.args),
        #[cfg(not(feature = "train"))]
        Command::Eval(args) => tapmap::unbuilt::refuse("eval", "train", TRAIN, &args.args),
        Command::Classify(args) => tapmap::classify_cmd::run(&args),
        Command::Cut(args) => tapmap::cut_cmd::run(&args),
        Command::Collect(args) => tapmap::collect_cmd::run(&args),
        Command::Mission { args, common } => tapmap::mission_cmd::run(&args, &common).await,
        Command::Record { args, common } => tapmap::record_cmd::run(&args, &common).await,
        Command::Report { runs } => tapmap::report::print_table(&runs),
        Command::Map { command, common } => match command {
            MapCommand::Get { json } => tapmap::map_cmd::get(&common, json).await,
            MapCommand::Export { out } => tapmap::map_cmd::export(&common, &out).await,
            MapCommand::Import { file } => tapmap::map_cmd::import(&common, &file).await,
        },
        Command::Service { service, common } => {
            let (session, keys, shutdown) = tapmap_runtime::start(&common)
                .await
                .context("cannot join the Zenoh network")?;
            let result = service.run(session.clone(), keys, shutdown).await;
            session.close().await.ok();
            result
        }
    }
}
