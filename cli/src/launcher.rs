//! `tapmap up`: an in-process Zenoh router and the profile's services as supervised children.
//!
//! Each child is this same binary (`tapmap service <name>`), so `cargo run` alone is enough.
//! Children get SIGTERM if the launcher dies (PR_SET_PDEATHSIG), and on Ctrl-C the launcher
//! sends each SIGTERM, waits for it to stop cleanly, and kills what is left.

use std::{
    collections::VecDeque,
    path::Path,
    process::ExitStatus,
    time::{Duration, Instant},
};

use anyhow::Context;
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use tapmap_runtime::{shutdown_on_signals, CancellationToken, CommonArgs, Mode};
use tokio::process::{Child, Command};

use crate::profile::{Profile, RestartPolicy, ServiceSpec};

/// How long a child has to stop after SIGTERM before it is killed.
const STOP_GRACE: Duration = Duration::from_secs(5);
/// A child that ran this long before failing resets the backoff.
const HEALTHY_RUN: Duration = Duration::from_secs(10);

pub async fn up(profile_path: &Path, common: &CommonArgs) -> anyhow::Result<()> {
    let profile = Profile::load(profile_path)?;
    run_profile(
        profile,
        common,
        shutdown_on_signals(),
        LaunchOptions::default(),
    )
    .await
}

/// How the launcher runs its children beyond what the profile says.
#[derive(Debug, Clone, Default)]
pub struct LaunchOptions {
    /// Write each service's output to `<log_dir>/<service>.log` instead of the terminal.
    pub log_dir: Option<std::path::PathBuf>,
}

/// Runs a profile's router and services until `shutdown` fires (or a service cannot be kept
/// running).
pub async fn run_profile(
    profile: Profile,
    common: &CommonArgs,
    shutdown: CancellationToken,
    options: LaunchOptions,
) -> anyhow::Result<()> {
    let robot_id = profile
        .robot_id
        .clone()
        .unwrap_or_else(|| common.robot_id.clone());
    tapmap_schemas::Keys::new(&robot_id).context("robot id")?;
    // An operator's laptop runs no router: its services are clients of the base station's.
    let client_of = if profile.router.client_of.is_empty() {
        None
    } else if !common.connect.is_empty() {
        Some(common.connect.clone())
    } else {
        Some(profile.router.client_of.clone())
    };
    let mut router = None;
    let service_endpoints = match client_of {
        Some(endpoints) => {
            tracing::info!(
                "no router here; services are clients of {}",
                endpoints.join(", ")
            );
            endpoints
        }
        None => {
            let listen = if !common.listen.is_empty() {
                common.listen.clone()
            } else if !profile.router.listen.is_empty() {
                profile.router.listen.clone()
            } else {
                vec!["tcp/127.0.0.1:7447".to_string()]
            };
            let connect = if !common.connect.is_empty() {
                common.connect.clone()
            } else {
                profile.router.connect.clone()
            };
            let router_args = CommonArgs {
                robot_id: robot_id.clone(),
                mode: Mode::Router,
                connect: connect.clone(),
                listen: listen.clone(),
                zenoh_config: profile.router.zenoh_config.clone(),
                multicast_scouting: common.multicast_scouting,
            };
            router = Some(
                tapmap_runtime::open_session(&router_args)
                    .await
                    .with_context(|| {
                        format!("cannot start the Zenoh router on {}", listen.join(", "))
                    })?,
            );
            tracing::info!(
                "router listening on {} for robot {robot_id}{}",
                listen.join(", "),
                if connect.is_empty() {
                    String::new()
                } else {
                    format!(", connecting to {}", connect.join(", "))
                }
            );
            vec![local_endpoint(&listen[0])]
        }
    };

    let child_args = CommonArgs {
        robot_id,
        mode: Mode::Client,
        connect: service_endpoints,
        listen: vec![],
        zenoh_config: profile.router.services_zenoh_config.clone(),
        multicast_scouting: false,
    };
    let exe = std::env::current_exe().context("cannot find the tapmap executable")?;
    let mut supervisors = tokio::task::JoinSet::new();
    for spec in profile.services.clone() {
        let mut argv = vec!["service".to_string(), spec.name.clone()];
        argv.extend(child_args.to_flags());
        argv.extend(spec.args.clone());
        let log = options
            .log_dir
            .as_ref()
            .map(|dir| dir.join(format!("{}.log", spec.name)));
        supervisors.spawn(supervise(exe.clone(), argv, spec, log, shutdown.clone()));
    }
    let mut failed = false;
    while let Some(result) = supervisors.join_next().await {
        match result {
            Ok(Ok(())) => {}
            Ok(Err(err)) => {
                tracing::error!("{err:#}");
                failed = true;
            }
            Err(err) => {
                tracing::error!("supervisor crashed: {err}");
                failed = true;
            }
        }
    }
    if let Some(router) = router {
        router.close().await.ok();
    }
    if failed && !shutdown.is_cancelled() {
        anyhow::bail!("a service could not be kept running");
    }
    Ok(())
}

/// The address a local child dials to reach a router listening on `endpoint`.
fn local_endpoint(endpoint: &str) -> String {
    endpoint
        .replace("/0.0.0.0:", "/127.0.0.1:")
        .replace("/[::]:", "/[::1]:")
}

async fn supervise(
    exe: std::path::PathBuf,
    argv: Vec<String>,
    spec: ServiceSpec,
    log: Option<std::path::PathBuf>,
    shutdown: CancellationToken,
) -> anyhow::Result<()> {
    let name = spec.name.as_str();
    let mut restarts: VecDeque<Instant> = VecDeque::new();
    let mut quick_failures = 0u32;
    loop {
        let started = Instant::now();
        let mut child =
            spawn(&exe, &argv, log.as_deref()).with_context(|| format!("cannot start {name}"))?;
        tracing::info!("started {name} (pid {})", child.id().unwrap_or(0));
        let status = tokio::select! {
            status = child.wait() => status.with_context(|| format!("waiting for {name}"))?,
            _ = shutdown.cancelled() => {
                stop(name, &mut child).await;
                return Ok(());
            }
        };
        let failed = !status.success();
        let restart = match spec.restart {
            RestartPolicy::Never => false,
            RestartPolicy::OnFailure => failed,
            RestartPolicy::Always => true,
        };
        log_exit(name, status, restart);
        if !restart {
            return if failed {
                Err(anyhow::anyhow!(
                    "{name} failed ({status}) and is not restarted"
                ))
            } else {
                Ok(())
            };
        }
        let now = Instant::now();
        let window = Duration::from_secs(spec.backoff.window_s);
        while restarts
            .front()
            .is_some_and(|t| now.duration_since(*t) > window)
        {
            restarts.pop_front();
        }
        if restarts.len() as u32 >= spec.backoff.max_restarts {
            anyhow::bail!(
                "{name} restarted {} times within {} s; giving up",
                restarts.len(),
                spec.backoff.window_s
            );
        }
        restarts.push_back(now);
        quick_failures = if started.elapsed() >= HEALTHY_RUN {
            1
        } else {
            quick_failures + 1
        };
        let delay = spec.backoff.delay(quick_failures);
        tokio::select! {
            _ = tokio::time::sleep(delay) => {}
            _ = shutdown.cancelled() => return Ok(()),
        }
    }
}

fn spawn(exe: &Path, argv: &[String], log: Option<&Path>) -> std::io::Result<Child> {
    let mut command = Command::new(exe);
    if let Some(log) = log {
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(log)?;
        command.stdout(file.try_clone()?).stderr(file);
    }
    // Its own process group: a terminal's Ctrl-C reaches only the launcher, which then stops
    // the children itself (and does not mistake their exit for a failure to restart).
    command.args(argv).kill_on_drop(true).process_group(0);
    // SAFETY: the closure runs in the forked child before exec and calls only prctl(2), which
    // is async-signal-safe.
    unsafe {
        command.pre_exec(|| {
            nix::sys::prctl::set_pdeathsig(Signal::SIGTERM).map_err(std::io::Error::from)
        });
    }
    command.spawn()
}

fn log_exit(name: &str, status: ExitStatus, restart: bool) {
    let then = if restart { "; restarting" } else { "" };
    if status.success() {
        tracing::info!("{name} exited{then}");
    } else {
        tracing::warn!("{name} failed ({status}){then}");
    }
}

/// SIGTERM, a grace period, then SIGKILL.
async fn stop(name: &str, child: &mut Child) {
    if let Some(pid) = child.id() {
        let _ = kill(Pid::from_raw(pid as i32), Signal::SIGTERM);
        match tokio::time::timeout(STOP_GRACE, child.wait()).await {
            Ok(Ok(status)) => {
                tracing::info!("{name} stopped ({status})");
                return;
            }
            Ok(Err(err)) => tracing::warn!("waiting for {name}: {err}"),
            Err(_) => tracing::warn!("{name} did not stop within {STOP_GRACE:?}; killing it"),
        }
    }
    let _ = child.kill().await;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::profile::Backoff;

    #[test]
    fn wildcard_listeners_are_dialled_on_loopback() {
        assert_eq!(local_endpoint("tcp/0.0.0.0:7447"), "tcp/127.0.0.1:7447");
        assert_eq!(local_endpoint("tcp/127.0.0.1:9"), "tcp/127.0.0.1:9");
    }

    /// A service that is a shell script appending a line to `log` and exiting with `code`.
    fn script(log: &Path, code: i32) -> (std::path::PathBuf, Vec<String>) {
        (
            "/bin/sh".into(),
            vec![
                "-c".into(),
                format!("echo run >> {}; exit {code}", log.display()),
            ],
        )
    }

    fn spec(restart: RestartPolicy, max_restarts: u32) -> ServiceSpec {
        ServiceSpec {
            name: "probe".into(),
            restart,
            args: vec![],
            backoff: Backoff {
                initial_ms: 10,
                max_ms: 40,
                max_restarts,
                window_s: 60,
            },
        }
    }

    fn runs(log: &Path) -> usize {
        std::fs::read_to_string(log).map_or(0, |text| text.lines().count())
    }

    #[tokio::test]
    async fn a_crash_looping_service_is_given_up_after_max_restarts() {
        let dir = tempfile::tempdir().unwrap();
        let log = dir.path().join("runs");
        let (exe, argv) = script(&log, 3);
        let result = supervise(
            exe,
            argv,
            spec(RestartPolicy::OnFailure, 3),
            None,
            CancellationToken::new(),
        )
        .await;
        let err = result.unwrap_err().to_string();
        assert!(err.contains("restarted 3 times"), "{err}");
        assert_eq!(runs(&log), 4, "the first run and three restarts");
    }

    #[tokio::test]
    async fn policies_decide_what_is_restarted() {
        let dir = tempfile::tempdir().unwrap();
        // on-failure: a clean exit is final.
        let log = dir.path().join("clean");
        let (exe, argv) = script(&log, 0);
        supervise(
            exe,
            argv,
            spec(RestartPolicy::OnFailure, 5),
            None,
            CancellationToken::new(),
        )
        .await
        .unwrap();
        assert_eq!(runs(&log), 1);
        // never: a failure is reported, not retried.
        let log = dir.path().join("never");
        let (exe, argv) = script(&log, 1);
        let result = supervise(
            exe,
            argv,
            spec(RestartPolicy::Never, 5),
            None,
            CancellationToken::new(),
        )
        .await;
        assert!(result.is_err());
        assert_eq!(runs(&log), 1);
        // always: even clean exits are restarted (until the cap).
        let log = dir.path().join("always");
        let (exe, argv) = script(&log, 0);
        let result = supervise(
            exe,
            argv,
            spec(RestartPolicy::Always, 2),
            None,
            CancellationToken::new(),
        )
        .await;
        assert!(result.is_err());
        assert_eq!(runs(&log), 3);
    }

    #[tokio::test]
    async fn shutdown_stops_a_running_child() {
        let dir = tempfile::tempdir().unwrap();
        let started = dir.path().join("started");
        let argv = vec![
            "-c".to_string(),
            format!("touch {}; exec sleep 600", started.display()),
        ];
        let shutdown = CancellationToken::new();
        let task = tokio::spawn(supervise(
            "/bin/sh".into(),
            argv,
            spec(RestartPolicy::Always, 5),
            None,
            shutdown.clone(),
        ));
        tokio::time::timeout(Duration::from_secs(30), async {
            while !started.exists() {
                tokio::time::sleep(Duration::from_millis(10)).await;
            }
        })
        .await
        .expect("the child never started");
        shutdown.cancel();
        // SIGTERM ends `sleep` at once, well within the grace period.
        let stopped = Instant::now();
        tokio::time::timeout(Duration::from_secs(30), task)
            .await
            .unwrap()
            .unwrap()
            .unwrap();
        assert!(stopped.elapsed() < STOP_GRACE, "the child needed SIGKILL");
    }
}
