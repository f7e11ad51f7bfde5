//! `tapmap mission`: the whole paper on a laptop. Starts every service (the simulated robot
//! included) as a supervised child process on a private loopback router, shows the mission's
//! progress, and writes a run folder:
//!
//! ```text
//! <out>/report.md, report.json     Table I of this run
//! <out>/map/                       occupancy.yaml/.pgm, materials.yaml/.png, overlay.png, JSON
//! <out>/taps/taps.csv              every tap: pose, tap point, label, truth, probability
//! <out>/taps/<tap_id>.wav          every tap's clean (denoised) clip
//! <out>/mission.mcap               the whole mission on the sim clock (open it in Foxglove)
//! <out>/mapper.sqlite              the mapper's database
//! <out>/executor.json(.journal)    the executor's state and tap journal
//! <out>/logs/<service>.log         each service's log
//! ```

use std::{
    io::IsTerminal,
    path::{Path, PathBuf},
    time::{Duration, Instant},
};

use anyhow::{bail, Context};
use tapmap_mapper_client::fetch_map;
use tapmap_runtime::{
    typed::{self, TypedSubscriber},
    CancellationToken, CommonArgs, Session,
};
use tapmap_schemas::{
    CleanClip, Keys, Material, MaterialMap, MissionPhase, MissionProgress, OccupancyGrid, SimState,
};

use crate::{
    launcher::{run_profile, LaunchOptions},
    profile::{Backoff, Profile, RestartPolicy, RouterSpec, ServiceSpec},
    report::{Report, RunFacts},
};

#[derive(Debug, Clone, clap::Args)]
pub struct MissionArgs {
    /// The world to explore (a YAML naming a material-coloured PNG; see worlds/README.md).
    #[arg(long, default_value = "worlds/hallway.yaml")]
    pub world: PathBuf,
    /// Spacing of taps along a segment (the paper's γ), metres.
    #[arg(long, default_value_t = 1.0)]
    pub gamma: f64,
    /// How tap points are chosen: the paper's uniform γ, or adaptive (γ, then bisection where
    /// neighbouring taps heard different materials).
    #[arg(long, value_enum, default_value = "uniform")]
    pub strategy: tapmap_executor::Strategy,
    /// The adaptive strategy bisects until neighbouring taps are this close, metres.
    #[arg(long, default_value_t = 0.25)]
    pub min_gap_m: f64,
    /// Seed of the simulation (sensor noise, localisation error, tapping sound).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Scale of every noise (LiDAR, localisation, robot and room noise at the microphones):
    /// 1 is like the paper's robot, 0 a perfect one.
    #[arg(long, default_value_t = 1.0)]
    pub noise: f64,
    /// The run folder (default: runs/<world>-g<gamma>-s<seed>[-adaptive]). A previous run folder there
    /// is replaced; any other non-empty folder is refused.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Simulated seconds per wall second (0: as fast as the services keep up).
    #[arg(long, default_value_t = 0.0)]
    pub real_time_factor: f64,
    /// Give up after this long (wall clock), seconds.
    #[arg(long, default_value_t = 1800)]
    pub timeout_s: u64,
    /// Give up after this many plan rounds (the executor's `--max-rounds`; a floor of hundreds
    /// of rooms needs more than the default).
    #[arg(long, default_value_t = 400)]
    pub max_rounds: u32,
    /// Print report.json to stdout at the end.
    #[arg(long)]
    pub json: bool,
    /// Where the live operator page is served (if the port is taken, a free one is used).
    #[arg(long, default_value = "127.0.0.1:8090")]
    pub dashboard: std::net::SocketAddr,
    /// Serve no operator page.
    #[arg(long)]
    pub no_dashboard: bool,
    /// Where Foxglove connects live (ws://HOST:PORT; if the port is taken, a free one is used).
    #[arg(long, default_value = "127.0.0.1:8765")]
    pub foxglove: std::net::SocketAddr,
    /// Serve nothing to Foxglove live (mission.mcap is written all the same).
    #[arg(long)]
    pub no_foxglove: bool,
    /// The classifier's model (an ONNX file from `tapmap train`, with any class names); default:
    /// the shipped model of the paper's eight classes.
    #[arg(long)]
    pub model: Option<PathBuf>,
}

/// Files that mark a folder as a previous run folder (safe to replace).
const RUN_MARKERS: [&str; 3] = ["report.json", "mapper.sqlite", "executor.json"];

fn prepare_out(out: &Path) -> anyhow::Result<()> {
    if out.exists() {
        let mut entries = std::fs::read_dir(out)
            .with_context(|| format!("cannot read {}", out.display()))?
            .peekable();
        if entries.peek().is_some() {
            if !RUN_MARKERS.iter().any(|m| out.join(m).exists()) {
                bail!(
                    "{} is not empty and is not a run folder; choose another --out",
                    out.display()
                );
            }
            std::fs::remove_dir_all(out)
                .with_context(|| format!("cannot clear the old run in {}", out.display()))?;
        }
    }
    for sub in ["", "map", "taps", "logs"] {
        std::fs::create_dir_all(out.join(sub))
            .with_context(|| format!("cannot create {}", out.join(sub).display()))?;
    }
    Ok(())
}

/// The model's absolute path, once it has loaded and its classes are usable, so that a bad
/// model is told before the mission starts rather than in the classifier's log.
fn check_model(model: &Path) -> anyhow::Result<PathBuf> {
    let model = std::fs::canonicalize(model)
        .with_context(|| format!("cannot find the model {}", model.display()))?;
    let loaded = tapmap_classifier::ClassifierArgs {
        model: Some(model.clone()),
        ..Default::default()
    }
    .load_model()
    .with_context(|| format!("cannot load the model {}", model.display()))?;
    tapmap_classifier::material_order(loaded.classes())
        .map_err(anyhow::Error::msg)
        .with_context(|| format!("the model {} cannot classify taps", model.display()))?;
    Ok(model)
}

/// `wanted` if it can be bound now, else (or for port 0) a free port on the same address.
fn serve_address(wanted: std::net::SocketAddr, what: &str) -> anyhow::Result<std::net::SocketAddr> {
    if wanted.port() != 0 && std::net::TcpListener::bind(wanted).is_ok() {
        return Ok(wanted);
    }
    let listener = std::net::TcpListener::bind((wanted.ip(), 0))
        .with_context(|| format!("cannot serve {what} on {}", wanted.ip()))?;
    let chosen = listener.local_addr()?;
    if wanted.port() != 0 {
        eprintln!("mission: {wanted} is taken; {what} uses {chosen}");
    }
    Ok(chosen)
}

/// Where the mission serves: the operator page and Foxglove's WebSocket (None: not served).
#[derive(Debug, Clone, Copy, Default)]
pub struct Served {
    pub dashboard: Option<std::net::SocketAddr>,
    pub foxglove: Option<std::net::SocketAddr>,
}

fn free_loopback_port() -> anyhow::Result<u16> {
    tapmap_runtime::free_loopback_port()
        .context("cannot find a free loopback port for the mission's router")
}

fn service(name: &str, args: Vec<String>) -> ServiceSpec {
    ServiceSpec {
        name: name.to_string(),
        restart: RestartPolicy::Always,
        args,
        backoff: Backoff {
            initial_ms: 100,
            max_ms: 2000,
            max_restarts: 20,
            window_s: 60,
        },
    }
}

/// The profile a mission runs: every service, the sim as the robot.
pub fn mission_profile(
    args: &MissionArgs,
    world: &Path,
    out: &Path,
    robot_id: &str,
    endpoint: &str,
    served: Served,
) -> Profile {
    let path = |p: &Path| p.display().to_string();
    let synth = tapmap_audio::SynthParams::default();
    let s = |v: &dyn ToString| v.to_string();
    let mut services = vec![
        service(
            tapmap_mapper::SERVICE,
            vec!["--db".into(), path(&out.join("mapper.sqlite"))],
        ),
        service(tapmap_planner::SERVICE, vec![]),
        service(
            tapmap_sim::SERVICE,
            vec![
                "--world".into(),
                path(world),
                "--seed".into(),
                s(&args.seed),
                "--noise".into(),
                s(&args.noise),
                "--real-time-factor".into(),
                s(&args.real_time_factor),
                // The robot survives a restart of its sim: pose, map, clock, odometry, taps.
                "--state".into(),
                path(&out.join("sim.state")),
            ],
        ),
        service(
            tapmap_audio_capture::SERVICE,
            vec![
                "--backend".into(),
                "simulated".into(),
                "--seed".into(),
                s(&args.seed),
                "--motor-rms".into(),
                s(&(synth.motor_rms as f64 * args.noise)),
                "--ambient-rms".into(),
                s(&(synth.ambient_rms as f64 * args.noise)),
            ],
        ),
        service(tapmap_denoiser::SERVICE, vec![]),
        service(
            tapmap_classifier::SERVICE,
            args.model
                .iter()
                .flat_map(|model| ["--model".to_string(), path(model)])
                .collect(),
        ),
        service(
            tapmap_executor::SERVICE,
            vec![
                "--gamma".into(),
                s(&args.gamma),
                "--strategy".into(),
                args.strategy.name().into(),
                "--min-gap-m".into(),
                s(&args.min_gap_m),
                "--max-rounds".into(),
                s(&args.max_rounds),
                "--state".into(),
                path(&out.join("executor.json")),
            ],
        ),
    ];
    if let Some(addr) = served.dashboard {
        services.push(service(
            tapmap_dashboard::SERVICE,
            vec!["--http-listen".into(), addr.to_string()],
        ));
    }
    let mut foxglove = vec!["--mcap".into(), path(&out.join("mission.mcap"))];
    match served.foxglove {
        Some(addr) => foxglove.extend(["--ws-listen".into(), addr.to_string()]),
        None => foxglove.push("--no-server".into()),
    }
    services.push(service(tapmap_foxglove::SERVICE, foxglove));
    Profile {
        robot_id: Some(robot_id.to_string()),
        router: RouterSpec {
            listen: vec![endpoint.to_string()],
            connect: vec![],
            zenoh_config: None,
            services_zenoh_config: None,
            client_of: vec![],
        },
        services,
    }
}

async fn connect(endpoint: &str, robot_id: &str, deadline: Instant) -> anyhow::Result<Session> {
    let common = CommonArgs::client_of(endpoint, robot_id);
    loop {
        match tapmap_runtime::open_session(&common).await {
            Ok(session) => return Ok(session),
            Err(err) if Instant::now() >= deadline => {
                return Err(err).context("cannot join the mission's router")
            }
            Err(_) => tokio::time::sleep(Duration::from_millis(100)).await,
        }
    }
}

pub async fn run(args: &MissionArgs, common: &CommonArgs) -> anyhow::Result<()> {
    let started = Instant::now();
    let world_path = std::fs::canonicalize(&args.world)
        .with_context(|| format!("cannot find the world {}", args.world.display()))?;
    let world = tapmap_simulation::World::load(&world_path)?;
    if !(args.gamma.is_finite() && args.gamma > 0.0) {
        bail!("--gamma must be a positive number of metres");
    }
    let out = args.out.clone().unwrap_or_else(|| {
        let strategy = match args.strategy {
            tapmap_executor::Strategy::Uniform => String::new(),
            other => format!("-{}", other.name()),
        };
        PathBuf::from("runs").join(format!(
            "{}-g{}-s{}{strategy}",
            world.name, args.gamma, args.seed
        ))
    });
    prepare_out(&out)?;
    let out = std::fs::canonicalize(&out)?;
    let present = world.materials_present();
    let reachable = world.materials_reachable(0.2, 0.6);
    let oracle =
        crate::oracle::known_map_plan(&world, args.gamma, tapmap_executor::DEFAULT_STANDOFF_M);
    let endpoint = match common.listen.first() {
        Some(endpoint) => endpoint.clone(),
        None => format!("tcp/127.0.0.1:{}", free_loopback_port()?),
    };
    let robot_id = common.robot_id.clone();
    let keys = Keys::new(&robot_id)?;
    let served = Served {
        dashboard: match args.no_dashboard {
            true => None,
            false => Some(serve_address(args.dashboard, "the operator page")?),
        },
        foxglove: match args.no_foxglove {
            true => None,
            false => Some(serve_address(args.foxglove, "Foxglove's WebSocket")?),
        },
    };
    let mut args = args.clone();
    if let Some(model) = &args.model {
        args.model = Some(check_model(model)?);
    }
    let args = &args;
    let profile = mission_profile(args, &world_path, &out, &robot_id, &endpoint, served);
    profile.check().context("the mission's own profile")?;
    eprintln!(
        "mission: {} ({:.0} m x {:.0} m; {}) with γ = {} m, seed {}, noise × {}; run folder {}",
        world.name,
        world.width_m(),
        world.height_m(),
        present
            .iter()
            .map(|m| m.name())
            .collect::<Vec<_>>()
            .join(", "),
        args.gamma,
        args.seed,
        args.noise,
        out.display()
    );
    eprintln!(
        "mission: on the true map the plan has {} tap points and a {:.1} m tour: {:.0} s for a \
         robot that knew the building",
        oracle.tap_points.len(),
        oracle.distance_m,
        oracle.time_s
    );
    if let Some(addr) = served.dashboard {
        eprintln!("mission: live operator page at http://{addr}/");
    }
    if let Some(addr) = served.foxglove {
        eprintln!(
            "mission: live in Foxglove at ws://{addr} (layout: dashboards/foxglove/tapmap-layout.json)"
        );
    }

    let signals = tapmap_runtime::shutdown_on_signals();
    let stop_services = signals.child_token();
    // Cancelled when the launcher returns early (a service it could not keep running).
    let services_gone = CancellationToken::new();
    let launcher = {
        let (common, stop, gone) = (common.clone(), stop_services.clone(), services_gone.clone());
        let options = LaunchOptions {
            log_dir: Some(out.join("logs")),
        };
        tokio::spawn(async move {
            let result = run_profile(profile, &common, stop, options).await;
            gone.cancel();
            result
        })
    };
    let result = async {
        let session = connect(
            &endpoint,
            &robot_id,
            Instant::now() + Duration::from_secs(60),
        )
        .await?;
        let progress = follow(&session, &keys, args, &signals, &services_gone, started).await;
        let run = match &progress {
            Ok(_) => finish(&session, &keys).await,
            Err(_) => Err(anyhow::anyhow!("the mission did not finish")),
        };
        session.close().await.ok();
        Ok::<_, anyhow::Error>((progress?, run?))
    }
    .await;
    stop_services.cancel();
    match launcher.await {
        Ok(Ok(())) => {}
        Ok(Err(err)) => tracing::warn!("stopping the services: {err:#}"),
        Err(err) => tracing::warn!("the launcher crashed: {err}"),
    }
    let (progress, run) = result?;
    write_run(&out, &run)?;
    let sim = run.sim.as_ref();
    let report = Report::new(
        &run.map,
        &RunFacts {
            world: &world.name,
            gamma_m: args.gamma,
            strategy: args.strategy.name(),
            seed: args.seed,
            noise: args.noise,
            materials_present: &present,
            materials_reachable: &reachable,
            progress: Some(&progress),
            sim_time_s: sim.map_or(0.0, |s| s.sim_time_ns as f64 / 1e9),
            wall_time_s: started.elapsed().as_secs_f64(),
            distance_m: sim.map_or(0.0, |s| s.distance_m),
            rotation_rad: sim.map_or(0.0, |s| s.rotation_rad),
            taps_fired: sim.map_or(0, |s| s.taps),
            oracle: Some(&oracle),
        },
    );
    std::fs::write(
        out.join("report.json"),
        serde_json::to_string_pretty(&report)?,
    )?;
    std::fs::write(out.join("report.md"), report.to_markdown())?;
    eprintln!("\n{}", report.to_markdown());
    eprintln!("run folder: {}", out.display());
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    }
    if progress.phase != MissionPhase::Complete {
        bail!(
            "the mission ended {:?}: {}",
            progress.phase,
            progress.detail
        );
    }
    Ok(())
}

/// Follows the executor's progress until the mission ends; prints it as it goes.
async fn follow(
    session: &Session,
    keys: &Keys,
    args: &MissionArgs,
    signals: &CancellationToken,
    services_gone: &CancellationToken,
    started: Instant,
) -> anyhow::Result<MissionProgress> {
    let updates =
        TypedSubscriber::<MissionProgress>::declare(session, &keys.mission_progress()).await?;
    let bar = std::io::stderr().is_terminal().then(|| {
        let bar = indicatif::ProgressBar::new_spinner();
        bar.enable_steady_tick(Duration::from_millis(200));
        bar
    });
    let mut poll = tokio::time::interval(Duration::from_secs(1));
    let mut last_line = String::new();
    let deadline = started + Duration::from_secs(args.timeout_s);
    loop {
        let progress = tokio::select! {
            _ = signals.cancelled() => bail!("interrupted"),
            _ = services_gone.cancelled() => {
                bail!("a service could not be kept running (see the logs/ of the run folder)")
            }
            Some(received) = updates.recv() => Some(received.message),
            _ = poll.tick() => {
                if Instant::now() >= deadline {
                    bail!("the mission did not finish within {} s", args.timeout_s);
                }
                typed::get::<MissionProgress>(session, &keys.mission_progress(), Duration::from_secs(2)).await.ok()
            }
        };
        let Some(progress) = progress else { continue };
        let line = format!(
            "round {:>3} · {:<9} · taps {} done, {} left · frontiers {} · {}",
            progress.counters.rounds,
            format!("{:?}", progress.phase).to_lowercase(),
            progress.taps_done,
            progress.taps_left,
            progress.counters.frontiers_visited,
            progress.detail
        );
        if line != last_line {
            match &bar {
                Some(bar) => bar.set_message(line.clone()),
                None => eprintln!("{line}"),
            }
            last_line = line;
        }
        if progress.phase.is_final() {
            if let Some(bar) = bar {
                bar.finish_and_clear();
            }
            return Ok(progress);
        }
    }
}

/// What the mission left behind, read while the services still run.
struct Final {
    map: MaterialMap,
    grid: OccupancyGrid,
    sim: Option<SimState>,
    clips: Vec<CleanClip>,
}

async fn finish(session: &Session, keys: &Keys) -> anyhow::Result<Final> {
    let timeout = Duration::from_secs(10);
    let map = fetch_map(session, keys, timeout)
        .await
        .context("cannot get the final material map")?;
    let grid = typed::get::<OccupancyGrid>(session, &keys.occupancy(), timeout)
        .await
        .context("cannot get the final occupancy grid")?;
    let sim = typed::get::<SimState>(session, &keys.sim_state(), timeout)
        .await
        .map_err(|err| tracing::warn!("no sim state: {err}"))
        .ok();
    let mut clips = Vec::new();
    for stored in &map.observations {
        let id = stored.observation.tap_id();
        match typed::get::<CleanClip>(session, &keys.audio_clean(id), timeout).await {
            Ok(clip) => clips.push(clip),
            Err(err) => tracing::warn!("no clean clip for tap {id}: {err}"),
        }
    }
    Ok(Final {
        map,
        grid,
        sim,
        clips,
    })
}

fn write_run(out: &Path, run: &Final) -> anyhow::Result<()> {
    let map = &run.map;
    crate::map_cmd::write_export(&run.grid, map, &out.join("map"))?;
    let mut csv = String::from(
        "seq,tap_id,tap_x_m,tap_y_m,tap_yaw_rad,robot_x_m,robot_y_m,robot_yaw_rad,label,probability,ground_truth,correct,segment_id\n",
    );
    for stored in &map.observations {
        let o = &stored.observation;
        let c = &o.context;
        csv.push_str(&format!(
            "{},{},{:.3},{:.3},{:.4},{:.3},{:.3},{:.4},{},{:.4},{},{},{}\n",
            stored.seq,
            c.tap_id,
            c.tap_point.x_m,
            c.tap_point.y_m,
            c.tap_yaw_rad,
            c.map_from_base_link.x_m,
            c.map_from_base_link.y_m,
            c.map_from_base_link.yaw_rad,
            o.label,
            o.probability(o.label),
            c.ground_truth.map_or("", Material::name),
            c.ground_truth
                .map_or(String::new(), |t| (t == o.label).to_string()),
            c.segment
                .map_or(String::new(), |s| s.segment_id.to_string()),
        ));
    }
    std::fs::write(out.join("taps/taps.csv"), csv)?;
    for clip in &run.clips {
        let path = out
            .join("taps")
            .join(format!("{}.wav", clip.context.tap_id));
        let wav = tapmap_audio::Clip {
            sample_rate_hz: clip.sample_rate_hz,
            channels: vec![clip.samples.to_f32()],
        };
        tapmap_audio::write_wav(&path, &wav)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::*;
    use crate::services::ServiceCommand;

    #[derive(Parser)]
    struct Wrapper {
        #[command(flatten)]
        mission: MissionArgs,
    }

    #[test]
    fn the_mission_profile_names_each_service_with_args_it_takes() {
        let args =
            Wrapper::parse_from(["mission", "--gamma", "0.5", "--strategy", "adaptive"]).mission;
        let served = Served {
            dashboard: Some("127.0.0.1:8090".parse().unwrap()),
            foxglove: None,
        };
        let profile = mission_profile(
            &args,
            Path::new("/w/world.yaml"),
            Path::new("/runs/x"),
            "robot1",
            "tcp/127.0.0.1:7447",
            served,
        );
        profile.check().unwrap();
        assert_eq!(profile.services.len(), 9);
        let executor = ServiceCommand::parse(
            tapmap_executor::SERVICE,
            &profile
                .services
                .iter()
                .find(|s| s.name == tapmap_executor::SERVICE)
                .unwrap()
                .args,
        )
        .unwrap();
        let ServiceCommand::Executor(executor) = executor else {
            panic!("not the executor's args")
        };
        assert_eq!(executor.gamma_m, 0.5);
        assert_eq!(executor.strategy, tapmap_executor::Strategy::Adaptive);
    }
}
