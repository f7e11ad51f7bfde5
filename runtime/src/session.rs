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

/// Opens the session `args` describe. A client with no router reachable fails here, at once,
/// and says which of two things it was: nothing listens at the router's address
/// ([`RuntimeError::NoRouter`]), or a router is there and refused the session
/// ([`RuntimeError::RouterRefused`]: a wrong or missing login or TLS setting).
pub async fn open_session(args: &CommonArgs) -> Result<zenoh::Session, RuntimeError> {
    let config = zenoh_config(args)?;
    let endpoints = connect_endpoints(&config);
    match zenoh::open(config).await {
        Ok(session) => Ok(session),
        Err(err) if args.mode == Mode::Client && !endpoints.is_empty() => {
            let listening: Vec<String> = endpoints
                .iter()
                .filter(|endpoint| is_listening(endpoint))
                .cloned()
                .collect();
            let config = args
                .zenoh_config
                .as_ref()
                .map_or_else(|| "none".to_string(), |p| p.display().to_string());
            if listening.is_empty() {
                Err(RuntimeError::NoRouter {
                    endpoints: endpoints.join(", "),
                    reason: err.to_string(),
                })
            } else {
                Err(RuntimeError::RouterRefused {
                    endpoints: listening.join(", "),
                    config,
                    reason: err.to_string(),
                })
            }
        }
        Err(err) => Err(RuntimeError::Zenoh(err)),
    }
}

/// The endpoints a configuration connects to (none when it names none).
fn connect_endpoints(config: &zenoh::Config) -> Vec<String> {
    config
        .get_json("connect/endpoints")
        .ok()
        .and_then(|json| serde_json::from_str::<serde_json::Value>(&json).ok())
        .map(|value| match value {
            serde_json::Value::Array(items) => items
                .iter()
                .filter_map(|item| item.as_str().map(str::to_string))
                .collect(),
            // Per-mode endpoints: `{ router: [...], peer: [...], client: [...] }`.
            serde_json::Value::Object(modes) => modes
                .get("client")
                .and_then(|v| v.as_array())
                .map(|items| {
                    items
                        .iter()
                        .filter_map(|item| item.as_str().map(str::to_string))
                        .collect()
                })
                .unwrap_or_default(),
            _ => Vec::new(),
        })
        .unwrap_or_default()
}

/// Whether something accepts TCP connections at a TCP-based endpoint (`tcp/`, `tls/`, `ws/`
/// host:port): the router process is up. Other transports are taken as not listening.
fn is_listening(endpoint: &str) -> bool {
    use std::net::ToSocketAddrs;
    let Some((protocol, rest)) = endpoint.split_once('/') else {
        return false;
    };
    if !matches!(protocol, "tcp" | "tls" | "ws") {
        return false;
    }
    // Strip endpoint metadata (`#iface=…`, `?…`).
    let address = rest.split(['#', '?']).next().unwrap_or(rest);
    let Ok(addresses) = address.to_socket_addrs() else {
        return false;
    };
    addresses.into_iter().any(|address| {
        std::net::TcpStream::connect_timeout(&address, std::time::Duration::from_millis(500))
            .is_ok()
    })
}
