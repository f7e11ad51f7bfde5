use crate::{args::DEFAULT_ROUTER_ENDPOINT, CommonArgs, Mode, RuntimeError};

/// The Zenoh configuration `args` describe: the file if given, then the flags on top.
pub fn zenoh_config(args: &CommonArgs) -> Result<zenoh::Config, RuntimeError> {
    let mut config = match &args.zenoh_config {
        Some(path) => zenoh::Config::from_file(path)
            .map_err(|err| RuntimeError::Config(format!("{}: {err}", path.display())))?,
        None => zenoh::Config::default(),
    };
    let mut set = |key: &str, value: String| {
        config
            .insert_json5(key, &value)
            .map_err(|err| RuntimeError::Config(format!("{key} = {value}: {err}")))
    };
    set("mode", json_string(args.mode.as_str()))?;
    let connect =
        if args.connect.is_empty() && args.zenoh_config.is_none() && args.mode != Mode::Router {
            vec![DEFAULT_ROUTER_ENDPOINT.to_string()]
        } else {
            args.connect.clone()
        };
    if !connect.is_empty() {
        set("connect/endpoints", json_list(&connect))?;
    }
    if !args.listen.is_empty() {
        set("listen/endpoints", json_list(&args.listen))?;
    }
    if args.zenoh_config.is_none() || args.multicast_scouting {
        set(
            "scouting/multicast/enabled",
            args.multicast_scouting.to_string(),
        )?;
    }
    Ok(config)
}

fn json_string(value: &str) -> String {
    serde_json::Value::String(value.to_string()).to_string()
}

fn json_list(values: &[String]) -> String {
    serde_json::Value::from(values.to_vec()).to_string()
}

/// Opens the session `args` describe. A client with no router reachable fails here, at once.
pub async fn open_session(args: &CommonArgs) -> Result<zenoh::Session, RuntimeError> {
    let config = zenoh_config(args)?;
    zenoh::open(config).await.map_err(RuntimeError::Zenoh)
}
