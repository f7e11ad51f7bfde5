use std::path::PathBuf;

/// How a session joins the Zenoh network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Default)]
pub enum Mode {
    /// Connects to a router and goes through it (the default for services).
    #[default]
    Client,
    /// Talks directly to other peers it connects to or scouts.
    Peer,
    /// Routes for others (an embedded zenohd).
    Router,
}

impl Mode {
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Client => "client",
            Mode::Peer => "peer",
            Mode::Router => "router",
        }
    }
}

/// The command-line arguments every tapmap service (and the CLI) takes.
#[derive(Debug, Clone, clap::Args)]
pub struct CommonArgs {
    /// The robot whose keys this process uses (`tapmap/<robot-id>/…`).
    #[arg(long, env = "TAPMAP_ROBOT_ID", default_value = "robot1", global = true)]
    pub robot_id: String,

    /// Zenoh session mode.
    #[arg(long, value_enum, env = "TAPMAP_MODE", default_value_t = Mode::Client, global = true)]
    pub mode: Mode,

    /// Endpoints to connect to, e.g. `tcp/127.0.0.1:7447` (repeatable). Without this and
    /// without a config file, a client connects to `tcp/127.0.0.1:7447`.
    #[arg(long, env = "TAPMAP_CONNECT", value_delimiter = ',', global = true)]
    pub connect: Vec<String>,

    /// Endpoints to listen on, e.g. `tcp/127.0.0.1:7447` (repeatable).
    #[arg(long, env = "TAPMAP_LISTEN", value_delimiter = ',', global = true)]
    pub listen: Vec<String>,

    /// A Zenoh configuration file (JSON5, the format zenohd takes); flags given here override it.
    #[arg(long, env = "TAPMAP_ZENOH_CONFIG", global = true)]
    pub zenoh_config: Option<PathBuf>,

    /// Turn on multicast scouting (off by default: tapmap connects to explicit endpoints).
    #[arg(long, global = true)]
    pub multicast_scouting: bool,
}

/// The router tapmap connects to when told nothing else.
pub const DEFAULT_ROUTER_ENDPOINT: &str = "tcp/127.0.0.1:7447";

impl CommonArgs {
    /// Arguments for a client of the router at `endpoint`, robot `robot_id`.
    pub fn client_of(endpoint: &str, robot_id: &str) -> Self {
        Self {
            robot_id: robot_id.to_string(),
            mode: Mode::Client,
            connect: vec![endpoint.to_string()],
            listen: vec![],
            zenoh_config: None,
            multicast_scouting: false,
        }
    }

    /// The same arguments as command-line flags, for starting a child process.
    pub fn to_flags(&self) -> Vec<String> {
        let mut flags = vec![
            "--robot-id".to_string(),
            self.robot_id.clone(),
            "--mode".to_string(),
            self.mode.as_str().to_string(),
        ];
        for endpoint in &self.connect {
            flags.push("--connect".into());
            flags.push(endpoint.clone());
        }
        for endpoint in &self.listen {
            flags.push("--listen".into());
            flags.push(endpoint.clone());
        }
        if let Some(path) = &self.zenoh_config {
            flags.push("--zenoh-config".into());
            flags.push(path.display().to_string());
        }
        if self.multicast_scouting {
            flags.push("--multicast-scouting".into());
        }
        flags
    }

    /// The robot's keys.
    pub fn keys(&self) -> Result<tapmap_schemas::Keys, tapmap_schemas::KeyError> {
        tapmap_schemas::Keys::new(&self.robot_id)
    }
}
