//! `tapmap plan`: the planner on a map_server file, as JSON and as a picture.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use serde_json::{json, Value};
use tapmap_planning::{plan, CellClass, ClassifiedGrid, Plan, Thresholds};
use tapmap_schemas::{Material, PlanParams, Point2, Pose2D};

#[derive(Debug, clap::Args)]
pub struct PlanArgs {
    /// A map_server YAML (with its PGM or PNG).
    #[arg(long)]
    pub map: PathBuf,
    /// Spacing of taps along a segment (γ), metres.
    #[arg(long, default_value_t = 1.0)]
    pub gamma: f64,
    /// The robot's pose `x,y[,yaw]` in the map frame (default: the free cell nearest the map's
    /// centre).
    #[arg(long, allow_hyphen_values = true)]
    pub robot: Option<String>,
    /// Minimum boundary component length (σ), cells.
    #[arg(long, default_value_t = 25)]
    pub sigma: u32,
    /// Shi-Tomasi qualityLevel.
    #[arg(long, default_value_t = 0.01)]
    pub corner_quality: f64,
    /// Shi-Tomasi minDistance, metres.
    #[arg(long, default_value_t = 0.2)]
    pub corner_min_distance: f64,
    /// Shi-Tomasi blockSize, cells.
    #[arg(long, default_value_t = 3)]
    pub corner_block_size: u32,
    /// Distance from the boundary to the robot's base when tapping, metres.
    #[arg(long, default_value_t = 0.35)]
    pub standoff: f64,
    /// Tap each segment's real ends too (a robot radius in from them), the taps between spread
    /// evenly, at most γ apart: the layout of the mission's adaptive strategy.
    #[arg(long)]
    pub segment_ends: bool,
    /// Replace the YAML's occupied_thresh (0–1): a map whose walls are grey (anti-aliased by
    /// an image editor) needs a lower one, such as 0.25, for its walls to be tapped.
    #[arg(long)]
    pub occupied_thresh: Option<f64>,
    /// The robot's radius plus its navigation's inflation, metres: approach poses and frontier
    /// goals keep at least this far from obstacles.
    #[arg(long, default_value_t = tapmap_planning::DEFAULT_ROBOT_RADIUS_M)]
    pub robot_radius: f64,
    /// Print JSON (segments, corners, taps, tour, frontiers, goal, timings).
    #[arg(long)]
    pub json: bool,
    /// Draw the plan over the map into this PNG.
    #[arg(long)]
    pub png: Option<PathBuf>,
    /// Write the tour's path-distance matrix (node 0 the robot, then each reachable tap), the
    /// exact matrix (past 300 stops the tour is solved on one through hubs) and the tour found,
    /// as JSON, to compare with another TSP solver.
    #[arg(long)]
    pub tour_matrix: Option<PathBuf>,
}

fn parse_robot(text: &str) -> anyhow::Result<Pose2D> {
    let numbers: Vec<f64> = text
        .split(',')
        .map(|part| part.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("--robot {text:?}: expected x,y or x,y,yaw"))?;
    match numbers.as_slice() {
        [x, y] => Ok(Pose2D::new(*x, *y, 0.0)),
        [x, y, yaw] => Ok(Pose2D::new(*x, *y, *yaw)),
        _ => bail!("--robot {text:?}: expected x,y or x,y,yaw"),
    }
}

/// A pose in the largest free region, at its cell nearest the grid's centre where the robot
/// fits (a robot that was given no pose is most likely where most of the mapped free space is).
fn central_free_pose(grid: &ClassifiedGrid, robot_radius_m: f64) -> Option<Pose2D> {
    let mut label = vec![u32::MAX; grid.len()];
    let mut sizes: Vec<usize> = Vec::new();
    for start in 0..grid.len() {
        if grid.class_at(start) != CellClass::Free || label[start] != u32::MAX {
            continue;
        }
        let region = sizes.len() as u32;
        let mut size = 0;
        let mut queue = std::collections::VecDeque::from([start]);
        label[start] = region;
        while let Some(cell) = queue.pop_front() {
            size += 1;
            let (x, y) = grid.coords(cell);
            for (dx, dy) in tapmap_planning::grid::NEIGHBOURS_8 {
                if grid.class(x + dx, y + dy) == CellClass::Free {
                    let next = grid.index(x + dx, y + dy);
                    if label[next] == u32::MAX {
                        label[next] = region;
                        queue.push_back(next);
                    }
                }
            }
        }
        sizes.push(size);
    }
    let largest = (0..sizes.len()).max_by_key(|r| sizes[*r])? as u32;
    let (cx, cy) = (grid.width as f64 / 2.0, grid.height as f64 / 2.0);
    // Where the robot fits (the navigation's model), if anywhere in the region.
    let fit = tapmap_planning::fit::RobotFit {
        radius_m: robot_radius_m,
        ..Default::default()
    };
    let clearance_m = fit.clearance_m(grid);
    let fits_somewhere =
        (0..grid.len()).any(|i| label[i] == largest && fit.passable(clearance_m[i], false));
    (0..grid.len())
        .filter(|i| label[*i] == largest)
        .filter(|i| !fits_somewhere || fit.passable(clearance_m[*i], false))
        .map(|i| grid.coords(i))
        .min_by(|a, b| {
            let da = (a.0 as f64 - cx).powi(2) + (a.1 as f64 - cy).powi(2);
            let db = (b.0 as f64 - cx).powi(2) + (b.1 as f64 - cy).powi(2);
            da.total_cmp(&db)
        })
        .map(|(x, y)| {
            let p = grid.centre(x as f64, y as f64);
            Pose2D::new(p.x_m, p.y_m, 0.0)
        })
}

pub fn run(args: &PlanArgs) -> anyhow::Result<()> {
    if !(args.gamma.is_finite() && args.gamma > 0.0) {
        bail!("--gamma must be positive");
    }
    if !(args.robot_radius.is_finite() && (0.0..=5.0).contains(&args.robot_radius)) {
        bail!("--robot-radius must be between 0 and 5 metres");
    }
    let grid = tapmap_mapio::load_map_with(&args.map, args.occupied_thresh)?;
    let thresholds = Thresholds::default();
    let classified = ClassifiedGrid::new(&grid, thresholds);
    let robot = match &args.robot {
        Some(text) => parse_robot(text)?,
        None => {
            central_free_pose(&classified, args.robot_radius).context("the map has no free cell")?
        }
    };
    let params = PlanParams {
        gamma_m: args.gamma,
        sigma_cells: args.sigma,
        corner_quality_level: args.corner_quality,
        corner_min_distance_m: args.corner_min_distance,
        corner_block_size: args.corner_block_size,
        standoff_m: args.standoff,
        robot_radius_m: args.robot_radius,
        tap_segment_ends: args.segment_ends,
    };
    let plan = plan(&grid, &params, thresholds, robot, &[], &[]);
    if let Some(png) = &args.png {
        draw(&grid, &plan, robot, png)?;
    }
    if let Some(path) = &args.tour_matrix {
        write_tour_matrix(&plan, &classified.bridged(), robot, path)?;
    }
    let free_cells = classified
        .classes()
        .iter()
        .filter(|c| **c == CellClass::Free)
        .count();
    let segments_m = plan
        .planning
        .segments
        .iter()
        .fold(0.0, |sum, s| sum + s.length_m);
    let free_area_m2 = free_cells as f64 * classified.resolution_m.powi(2);
    if let Some(hint) = few_walls_hint(segments_m, free_area_m2) {
        eprintln!("{}: {hint}", args.map.display());
    }
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&plan_json(&plan, robot))?
        );
    } else {
        let reachable = plan
            .planning
            .taps
            .iter()
            .filter(|t| t.approach.is_some())
            .count();
        println!(
            "{}: {} segments, {} corners, {} taps ({} reachable), tour {:.1} m, {} frontiers, goal {}",
            args.map.display(),
            plan.planning.segments.len(),
            plan.planning.corners.len(),
            plan.planning.taps.len(),
            reachable,
            plan.tour_length_m,
            plan.exploration.frontiers.len(),
            match (plan.exploration.goal, plan.exploration.left().count()) {
                (Some((_, g)), _) => format!("({:.2}, {:.2})", g.x_m, g.y_m),
                (None, 0) => "none: exploration complete".into(),
                (None, left) => format!("none: {left} frontier(s) the robot cannot reach"),
            }
        );
    }
    Ok(())
}

/// A map's free space is rimmed by walls: a square room's boundary is 4 √area long. Segments
/// adding up to less than √area mean that the map's walls are mostly not occupied by its
/// thresholds (grey, anti-aliased walls), and that there is little to tap.
fn few_walls_hint(segments_m: f64, free_area_m2: f64) -> Option<String> {
    (free_area_m2 > 0.0 && segments_m < free_area_m2.sqrt()).then(|| {
        format!(
            "only {segments_m:.1} m of boundary for {free_area_m2:.0} m² of free space: almost no \
             occupied cell touches a free one, so there is little to tap; if the walls are drawn \
             in grey (anti-aliased), lower the wall threshold (--occupied-thresh 0.25)"
        )
    })
}

/// The tour's matrix, the exact one, and the node order found (node 0 the robot, node k the
/// k-th tap with an approach pose).
fn write_tour_matrix(
    plan: &Plan,
    classified: &ClassifiedGrid,
    robot: Pose2D,
    path: &Path,
) -> anyhow::Result<()> {
    let visitable: Vec<usize> = (0..plan.planning.taps.len())
        .filter(|i| plan.planning.taps[*i].approach.is_some())
        .collect();
    let order: Vec<usize> = std::iter::once(0)
        .chain(plan.tour.iter().filter_map(|tap| {
            visitable
                .iter()
                .position(|v| v == tap)
                .map(|position| position + 1)
        }))
        .collect();
    let stops: Vec<Point2> = std::iter::once(robot.position())
        .chain(
            visitable
                .iter()
                .filter_map(|i| plan.planning.taps[*i].approach.map(|a| a.position())),
        )
        .collect();
    let value = json!({
        "distances_m": plan.tour_distances_m,
        "exact_distances_m": tapmap_planning::distances::exact_path_distances(classified, &stops),
        "order": order,
        "tour_length_m": plan.tour_length_m,
    });
    std::fs::write(path, serde_json::to_string(&value)?)
        .with_context(|| format!("writing {}", path.display()))
}

fn pose_json(pose: Pose2D) -> Value {
    json!({ "x": pose.x_m, "y": pose.y_m, "yaw": pose.yaw_rad })
}

/// The JSON scripts may rely on: `taps` (`x`, `y`, `yaw`, `approach`), `tour_length_m`,
/// `frontiers`, `goal` (null when exploration is complete), `timings_ms` (per stage; the
/// corners overlap the reach and the boundary), `tap_points_ms` (wall time of the tap-point
/// stages, classify to taps).
pub fn plan_json(plan: &Plan, robot: Pose2D) -> Value {
    let planning = &plan.planning;
    let resolution_corner = |c: &tapmap_planning::corners::Corner| json!({ "x_cell": c.x, "y_cell": c.y, "response": c.response });
    json!({
        "robot": pose_json(robot),
        "segments": planning.segments.iter().map(|s| json!({
            "id": s.id, "start": [s.start.x_m, s.start.y_m], "end": [s.end.x_m, s.end.y_m],
            "length_m": s.length_m, "cells": s.path.len(),
        })).collect::<Vec<_>>(),
        "corners": planning.corners.iter().map(resolution_corner).collect::<Vec<_>>(),
        "taps": planning.taps.iter().map(|t| json!({
            "x": t.tap_point.x_m, "y": t.tap_point.y_m, "yaw": t.tap_yaw_rad,
            "segment": t.segment, "along_m": t.along_m,
            "approach": t.approach.map(pose_json),
        })).collect::<Vec<_>>(),
        "tour": plan.tour,
        "tour_length_m": plan.tour_length_m,
        "frontiers": plan.exploration.frontiers.iter().map(|f| json!({
            "centroid": [f.centroid.x_m, f.centroid.y_m], "nearest": [f.nearest.x_m, f.nearest.y_m],
            "size_m": f.size_m, "cells": f.cells.len(), "distance_m": f.distance_m, "cost": f.cost,
            "blacklisted": f.blacklisted,
        })).collect::<Vec<_>>(),
        "goal": plan.exploration.goal.map(|(_, g)| pose_json(g)),
        "exploration_complete": plan.exploration.goal.is_none()
            && plan.exploration.left().next().is_none(),
        "frontiers_left": plan.exploration.left().count(),
        "components": planning.components,
        "dropped_components": planning.dropped_components,
        "boundary_cells": planning.boundary_cells,
        "timings_ms": planning.timings_ms.iter().map(|(k, v)| (k.to_string(), json!(v))).collect::<serde_json::Map<_, _>>(),
        "tap_points_ms": planning.wall_ms,
    })
}

/// Segments in alternating colours, corners as red crosses, taps as dots joined to their
/// approach poses, the tour in orange, frontiers in cyan, the goal as a magenta ring.
fn draw(
    grid: &tapmap_schemas::OccupancyGrid,
    plan: &Plan,
    robot: Pose2D,
    path: &Path,
) -> anyhow::Result<()> {
    let mut canvas = tapmap_mapio::Canvas::new(grid);
    let resolution = grid.resolution_m as f64;
    let centre = |x: i32, y: i32| {
        Point2::new(
            grid.origin.x_m + (x as f64 + 0.5) * resolution,
            grid.origin.y_m + (y as f64 + 0.5) * resolution,
        )
    };
    let palette = [
        Material::Metal,
        Material::Plastic,
        Material::Cardboard,
        Material::Wood,
        Material::Glass,
    ];
    let width = grid.width as usize;
    for segment in &plan.planning.segments {
        let color = palette[segment.id as usize % palette.len()].color_rgb();
        for pair in segment.path.windows(2) {
            let a = centre((pair[0] % width) as i32, (pair[0] / width) as i32);
            let b = centre((pair[1] % width) as i32, (pair[1] / width) as i32);
            canvas.line(a, b, canvas.scale().clamp(1, 3), color);
        }
    }
    for frontier in &plan.exploration.frontiers {
        for cell in &frontier.cells {
            canvas.disc(
                centre((*cell % width) as i32, (*cell / width) as i32),
                0,
                [0, 200, 220],
                true,
            );
        }
    }
    let marker = canvas.scale().clamp(2, 4);
    for corner in &plan.planning.corners {
        canvas.cross(centre(corner.x, corner.y), marker + 1, [220, 0, 0]);
    }
    let mut previous = robot.position();
    for index in &plan.tour {
        if let Some(approach) = plan.planning.taps[*index].approach {
            canvas.line(previous, approach.position(), 1, [255, 140, 0]);
            previous = approach.position();
        }
    }
    for tap in &plan.planning.taps {
        match tap.approach {
            Some(approach) => {
                canvas.line(approach.position(), tap.tap_point, 1, [0, 120, 0]);
                canvas.disc(tap.tap_point, marker, [0, 170, 0], true);
            }
            None => canvas.disc(tap.tap_point, marker, [200, 0, 0], false),
        }
    }
    canvas.disc(robot.position(), marker + 2, [30, 30, 255], true);
    if let Some((_, goal)) = plan.exploration.goal {
        canvas.disc(goal.position(), marker + 3, [230, 0, 230], false);
    }
    canvas.save(path)?;
    Ok(())
}
