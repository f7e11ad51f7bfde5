//! Deployment profiles (`deploy/*.toml`): which router to run and which services to supervise.
//!
//! ```toml
//! robot_id = "robot1"
//!
//! [router]
//! listen = ["tcp/127.0.0.1:7447"]   # where the services (and tapmap status) connect
//! connect = []                      # other routers (a base station connects to the robot)
//! # zenoh_config = "router.json5"   # a file zenohd also accepts; listen/connect override it
//! # services_zenoh_config = "services.json5"  # the services' Zenoh file (their login)
//! # client_of = ["tcp/10.0.0.2:7448"] # no router here: the services are clients of that one
//!
//! [[services]]
//! name = "mapper"
//! restart = "always"                # never | on-failure | always
//! args = ["--db", "run/mapper.sqlite"]
//! [services.backoff]                # all optional
//! initial_ms = 200
//! max_ms = 10000
//! max_restarts = 10                 # give up after this many restarts ...
//! window_s = 60                     # ... within this many seconds
//! ```

use std::{
    path::{Path, PathBuf},
    time::Duration,
};

use anyhow::{bail, Context};
use serde::Deserialize;

use crate::services::ServiceCommand;

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Profile {
    pub robot_id: Option<String>,
    #[serde(default)]
    pub router: RouterSpec,
    #[serde(default)]
    pub services: Vec<ServiceSpec>,
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RouterSpec {
    #[serde(default)]
    pub listen: Vec<String>,
    #[serde(default)]
    pub connect: Vec<String>,
    pub zenoh_config: Option<PathBuf>,
    /// The Zenoh configuration file every service opens its session with (credentials, say);
    /// the launcher sets its mode and endpoint.
    pub services_zenoh_config: Option<PathBuf>,
    /// Run no router: the services are clients of these endpoints (an operator's laptop).
    #[serde(default)]
    pub client_of: Vec<String>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    Never,
    #[default]
    OnFailure,
    Always,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServiceSpec {
    pub name: String,
    #[serde(default)]
    pub restart: RestartPolicy,
    #[serde(default)]
    pub args: Vec<String>,
    #[serde(default)]
    pub backoff: Backoff,
}

#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Backoff {
    pub initial_ms: u64,
    pub max_ms: u64,
    pub max_restarts: u32,
    pub window_s: u64,
}

impl Default for Backoff {
    fn default() -> Self {
        Self {
            initial_ms: 200,
            max_ms: 10_000,
            max_restarts: 10,
            window_s: 60,
        }
    }
}

impl Backoff {
    /// The delay before restart number `consecutive` (1-based) of a run of quick failures.
    pub fn delay(&self, consecutive: u32) -> Duration {
        let factor = 2u64.saturating_pow(consecutive.saturating_sub(1).min(20));
        Duration::from_millis(self.initial_ms.saturating_mul(factor).min(self.max_ms))
    }
}

impl Profile {
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read profile {}", path.display()))?;
        let profile: Profile = toml::from_str(&text)
            .with_context(|| format!("{} is not a valid profile", path.display()))?;
        profile
            .check()
            .with_context(|| format!("profile {}", path.display()))?;
        Ok(profile)
    }

    /// What `load` checks: the router spec, each service named once and known, its args those
    /// its service takes, its backoff sane.
    pub fn check(&self) -> anyhow::Result<()> {
        if !self.router.client_of.is_empty()
            && (!self.router.listen.is_empty()
                || !self.router.connect.is_empty()
                || self.router.zenoh_config.is_some())
        {
            bail!(
                "[router] client_of runs no router: it cannot have listen, connect or zenoh_config"
            );
        }
        let mut seen = std::collections::HashSet::new();
        for service in &self.services {
            if !ServiceCommand::NAMES.contains(&service.name.as_str()) {
                bail!(
                    "unknown service {:?} (known: {})",
                    service.name,
                    ServiceCommand::NAMES.join(", ")
                );
            }
            let command = ServiceCommand::parse(&service.name, &service.args).map_err(|err| {
                anyhow::anyhow!(
                    "service {:?}: its args are not what `tapmap service {}` takes:\n{}",
                    service.name,
                    service.name,
                    err.render()
                )
            })?;
            if let ServiceCommand::RosBridge(bridge) = &command {
                if bridge.ros_version == tapmap_ros_bridge::RosVersion::Ros1
                    && !cfg!(feature = "ros")
                {
                    bail!(
                        "service {:?} speaks ROS 1 here, which is not in this build: it needs \
                         the `ros` feature (roslibrust), left out of the default build to keep \
                         it quick; run `cargo run --release --features ros -- up --profile …` \
                         (a ROS 2 robot needs no feature: `--ros-version 2`)",
                        service.name
                    );
                }
            }
            if !seen.insert(&service.name) {
                bail!("service {:?} is listed twice", service.name);
            }
            if service.backoff.initial_ms == 0
                || service.backoff.max_ms < service.backoff.initial_ms
            {
                bail!(
                    "service {:?}: backoff needs 0 < initial_ms <= max_ms",
                    service.name
                );
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_doubles_up_to_its_cap() {
        let backoff = Backoff::default();
        assert_eq!(backoff.delay(1), Duration::from_millis(200));
        assert_eq!(backoff.delay(2), Duration::from_millis(400));
        assert_eq!(backoff.delay(10), Duration::from_millis(10_000));
        assert_eq!(backoff.delay(1000), Duration::from_millis(10_000));
    }

    #[test]
    fn profiles_are_checked() {
        let ok: Profile = toml::from_str(
            "robot_id = \"r\"\n[[services]]\nname = \"mapper\"\nrestart = \"always\"\n",
        )
        .unwrap();
        assert!(ok.check().is_ok());
        assert_eq!(ok.services[0].restart, RestartPolicy::Always);
        let unknown: Profile = toml::from_str("[[services]]\nname = \"nope\"\n").unwrap();
        assert!(unknown.check().is_err());
        assert!(
            toml::from_str::<Profile>("[[services]]\nname = \"mapper\"\nrestrat = \"x\"\n")
                .is_err()
        );
    }

    #[test]
    fn shipped_profiles_load() {
        let deploy = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy");
        let local = Profile::load(&deploy.join("local.toml")).unwrap();
        assert!(local.services.iter().any(|s| s.name == "mapper"));
        let sim = Profile::load(&deploy.join("sim.toml")).unwrap();
        assert!(sim.services.iter().any(|s| s.name == "executor"));
        let robot = Profile::load(&deploy.join("robot.toml")).unwrap();
        let base = Profile::load(&deploy.join("base-station.toml")).unwrap();
        let operator = Profile::load(&deploy.join("operator.toml")).unwrap();
        assert!(base.services.iter().any(|s| s.name == "dashboard"));
        assert!(!operator.router.client_of.is_empty());
        // The ROS 1 robot's profile needs ROS 1 in the ros-bridge (the `ros` feature), both
        // robot profiles the tap head's ALSA backend (`hardware`).
        for (name, needs_ros1) in [("robot-ros1.toml", true), ("robot-ros2.toml", false)] {
            let ros = Profile::load(&deploy.join(name));
            let has_ros = cfg!(feature = "ros") || !needs_ros1;
            if has_ros && cfg!(feature = "hardware") {
                let ros = ros.unwrap();
                assert!(
                    ros.services.iter().any(|s| s.name == "ros-bridge"),
                    "{name}"
                );
            } else {
                let error = format!("{:#}", ros.unwrap_err());
                let expected = if has_ros { "alsa" } else { "--features ros" };
                assert!(error.contains(expected), "{name}: {error}");
            }
        }
        // Every Zenoh file they name parses as a Zenoh configuration.
        for profile in [&robot, &base, &operator] {
            let files = [
                &profile.router.zenoh_config,
                &profile.router.services_zenoh_config,
            ];
            for file in files.into_iter().flatten() {
                let path = deploy.join("..").join(file);
                zenoh::Config::from_file(&path)
                    .unwrap_or_else(|err| panic!("{}: {err}", path.display()));
            }
        }
    }
}
