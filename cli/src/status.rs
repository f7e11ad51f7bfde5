//! `tapmap status`: who is alive (liveliness tokens) and what each reports.

use std::time::Duration;

use serde::Serialize;
use tapmap_runtime::{typed, CommonArgs};
use tapmap_schemas::{Keys, ServiceStatus};

const TIMEOUT: Duration = Duration::from_secs(3);

#[derive(Debug, Serialize)]
pub struct ServiceRow {
    pub name: String,
    pub pid: Option<u32>,
    pub state: Option<String>,
    pub detail: String,
    pub counters: serde_json::Map<String, serde_json::Value>,
}

#[derive(Debug, Serialize)]
pub struct StatusReport {
    pub robot_id: String,
    pub services: Vec<ServiceRow>,
}

/// The services alive for `common`'s robot, with their status reports.
pub async fn collect(
    session: &tapmap_runtime::Session,
    keys: &Keys,
    robot_id: &str,
) -> anyhow::Result<StatusReport> {
    let replies = session
        .liveliness()
        .get(keys.alive_all())
        .timeout(TIMEOUT)
        .await
        .map_err(tapmap_runtime::RuntimeError::Zenoh)?;
    let mut names = Vec::new();
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.result() {
            names.push(Keys::last_segment(sample.key_expr().as_str()).to_string());
        }
    }
    names.sort();
    names.dedup();
    let mut services = Vec::new();
    for name in names {
        let status = match keys.status(&name) {
            Ok(key) => typed::get::<ServiceStatus>(session, &key, TIMEOUT)
                .await
                .ok(),
            Err(_) => None,
        };
        services.push(ServiceRow {
            pid: status.as_ref().map(|s| s.pid),
            state: status.as_ref().map(|s| format!("{:?}", s.state)),
            detail: status
                .as_ref()
                .map(|s| s.detail.clone())
                .unwrap_or_default(),
            counters: status
                .map(|s| {
                    s.counters
                        .into_iter()
                        .map(|c| (c.name, serde_json::Value::from(c.value)))
                        .collect()
                })
                .unwrap_or_default(),
            name,
        });
    }
    Ok(StatusReport {
        robot_id: robot_id.to_string(),
        services,
    })
}

pub async fn print(common: &CommonArgs, json: bool) -> anyhow::Result<()> {
    let keys = common.keys()?;
    // Its error says whether no router listens or a router refused the login.
    let session = tapmap_runtime::open_session(common).await?;
    let report = collect(&session, &keys, &common.robot_id).await?;
    session.close().await.ok();
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    if report.services.is_empty() {
        println!("no tapmap service is alive for robot {}", report.robot_id);
        return Ok(());
    }
    println!("robot {}", report.robot_id);
    println!("{:<14} {:>8}  {:<9} counters", "service", "pid", "state");
    for row in &report.services {
        let counters: Vec<String> = row
            .counters
            .iter()
            .map(|(k, v)| format!("{k}={v}"))
            .collect();
        println!(
            "{:<14} {:>8}  {:<9} {}{}",
            row.name,
            row.pid.map_or("-".into(), |p| p.to_string()),
            row.state.as_deref().unwrap_or("?"),
            counters.join(" "),
            if row.detail.is_empty() {
                String::new()
            } else {
                format!("  ({})", row.detail)
            }
        );
    }
    Ok(())
}
