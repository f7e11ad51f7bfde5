//! `tapmap map get | export | import`.

use std::{path::Path, time::Duration};

use anyhow::{bail, Context};
use serde_json::Value;
use tapmap_mapper_client::fetch_map;
use tapmap_runtime::{typed, CommonArgs, RuntimeError, Session};
use tapmap_schemas::{Keys, MaterialMap, Message, OccupancyGrid};

const TIMEOUT: Duration = Duration::from_secs(10);

async fn connect(common: &CommonArgs) -> anyhow::Result<(Session, Keys)> {
    let keys = common.keys()?;
    // Its error says whether no router listens or a router refused the login.
    let session = tapmap_runtime::open_session(common).await?;
    Ok((session, keys))
}

/// The material map as JSON for scripts: `seq`, `counts`, `observations`, `segments` (the
/// same view the mapper answers `material/map?format=json` with).
pub fn map_json(map: &MaterialMap) -> Value {
    map.to_json()
}

pub async fn get(common: &CommonArgs, json: bool) -> anyhow::Result<()> {
    let (session, keys) = connect(common).await?;
    let map = fetch_map(&session, &keys, TIMEOUT)
        .await
        .context("cannot get the material map")?;
    session.close().await.ok();
    if json {
        println!("{}", serde_json::to_string_pretty(&map_json(&map))?);
        return Ok(());
    }
    println!(
        "material map of robot {} at seq {}: {} taps",
        common.robot_id,
        map.seq,
        map.observations.len()
    );
    for (material, count) in map.counts() {
        if count > 0 {
            println!("  {:<10} {count:>5} taps", material.name());
        }
    }
    for segment in &map.segments {
        let spans: Vec<String> = segment
            .spans
            .iter()
            .map(|s| {
                format!(
                    "{} {:.1}-{:.1} m ({:.0} %)",
                    s.material,
                    s.from_m,
                    s.to_m,
                    s.confidence * 100.0
                )
            })
            .collect();
        println!(
            "  segment {:>3} ({:.2}, {:.2}) -> ({:.2}, {:.2}): {}",
            segment.segment_id,
            segment.start.x_m,
            segment.start.y_m,
            segment.end.x_m,
            segment.end.y_m,
            if spans.is_empty() {
                "only empty taps".to_string()
            } else {
                spans.join(", ")
            }
        );
    }
    Ok(())
}

pub async fn export(common: &CommonArgs, out: &Path) -> anyhow::Result<()> {
    let (session, keys) = connect(common).await?;
    let map = fetch_map(&session, &keys, TIMEOUT)
        .await
        .context("cannot get the material map")?;
    let grid = match typed::get::<OccupancyGrid>(&session, &keys.occupancy(), TIMEOUT).await {
        Ok(grid) => grid,
        Err(RuntimeError::Refused { reason, .. }) => {
            bail!("{reason}: nothing to export the material layer onto (try `tapmap map import`)")
        }
        Err(err) => return Err(err).context("cannot get the occupancy grid"),
    };
    session.close().await.ok();
    write_export(&grid, &map, out)?;
    println!(
        "exported {} x {} cells and {} taps to {} (occupancy.yaml/.pgm, materials.yaml/.png, overlay.png, material_map.json)",
        grid.width,
        grid.height,
        map.observations.len(),
        out.display()
    );
    Ok(())
}

/// Writes the occupancy grid (map_server YAML + PGM), the material layer (YAML + indexed PNG),
/// the overlay picture and the map as JSON into `out`.
pub fn write_export(grid: &OccupancyGrid, map: &MaterialMap, out: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    tapmap_mapio::save_map(grid, &out.join("occupancy.yaml"), Default::default())?;
    tapmap_mapio::save_material_layer(grid, map, &out.join("materials.yaml"))?;
    tapmap_mapio::save_overlay(grid, map, &out.join("overlay.png"))?;
    std::fs::write(
        out.join("material_map.json"),
        serde_json::to_string_pretty(&map_json(map))?,
    )
    .with_context(|| format!("cannot write {}", out.display()))?;
    Ok(())
}

pub async fn import(common: &CommonArgs, file: &Path) -> anyhow::Result<()> {
    let mut grid = tapmap_mapio::load_map(file)?;
    grid.stamp_ns = tapmap_runtime::wall_clock_ns();
    let (session, keys) = connect(common).await?;
    typed::put(&session, &keys.occupancy(), &grid).await?;
    // Confirm by reading it back from the mapper, the system of record.
    let deadline = tokio::time::Instant::now() + TIMEOUT;
    loop {
        match typed::get::<OccupancyGrid>(&session, &keys.occupancy(), Duration::from_secs(2)).await
        {
            Ok(stored) if stored.stamp_ns == grid.stamp_ns => break,
            Ok(_)
            | Err(RuntimeError::Refused { .. })
            | Err(RuntimeError::NoReply { .. })
            | Err(RuntimeError::QueryFailed { .. }) => {}
            Err(err) => return Err(err.into()),
        }
        if tokio::time::Instant::now() >= deadline {
            bail!(
                "the mapper did not confirm the imported grid within {TIMEOUT:?} (is it running?)"
            );
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    session.close().await.ok();
    println!(
        "imported {} ({} x {} cells at {} m)",
        file.display(),
        grid.width,
        grid.height,
        grid.resolution_m
    );
    Ok(())
}
