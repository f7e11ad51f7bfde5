//! A mission's report in the form of the paper's Table I: taps correct/total per material,
//! overall accuracy, materials found of those present, empty taps, distance, mission time.

use std::{collections::BTreeMap, path::Path};

use anyhow::Context;
use serde::{Deserialize, Serialize};
use tapmap_schemas::{Material, MaterialMap, MissionCounters, MissionProgress, Point2};

use crate::oracle::{boundary_error, coverage, located_changes, BoundaryError, Oracle};

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Score {
    pub correct: u32,
    pub total: u32,
}

/// `report.json`. The fields named in the mission issue are stable for scripts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    pub world: String,
    pub gamma_m: f64,
    pub strategy: String,
    pub seed: u64,
    pub noise: f64,
    /// No frontier was left at the end (none unreachable, none given up).
    pub exploration_complete: bool,
    /// How the mission ended, in words (the executor's last progress detail).
    #[serde(default)]
    pub ending: String,
    /// Frontiers left at the end that the robot could not reach or gave up: `[x, y]` metres.
    #[serde(default)]
    pub frontiers_left: Vec<[f64; 2]>,
    /// Tap points given up: `[x, y]` metres.
    #[serde(default)]
    pub tap_points_unreachable: Vec<[f64; 2]>,
    pub materials_present: Vec<String>,
    /// Present and standing where the robot can get within tapping reach.
    pub materials_reachable: Vec<String>,
    /// Materials with at least one tap labelled correctly.
    pub materials_found: Vec<String>,
    pub taps_total: u32,
    pub taps_correct: u32,
    /// Taps whose tip met nothing (the ground truth is empty).
    pub taps_empty: u32,
    /// Taps the (simulated) solenoid fired: equal to `taps_total` when no tap was lost or
    /// done twice.
    pub taps_fired: u64,
    /// taps_correct / taps_total, empty taps included (they are a class the CNN must tell).
    pub accuracy: f64,
    /// Correct and total taps per ground-truth class (every class, empty included).
    pub per_material: BTreeMap<String, Score>,
    /// Taps per label the model gave, by class name (a model of other classes than the
    /// paper's shows its own names here; its `accuracy` against the sim's truth is then 0).
    #[serde(default)]
    pub labels: BTreeMap<String, u32>,
    pub sim_time_s: f64,
    pub wall_time_s: f64,
    pub distance_m: f64,
    /// How far the robot turned in all, radians (turning in place costs time the known-map
    /// yardstick does not count).
    #[serde(default)]
    pub rotation_rad: f64,
    /// The yardstick: the planner run once on the world's true map from the start pose, its
    /// tour at the robot's speed plus one tap's time per tap point (`cli/src/oracle.rs`). Zero
    /// where the run had no known map to compare with.
    #[serde(default)]
    pub oracle_time_s: f64,
    /// The known-map plan's tour length from the start pose.
    #[serde(default)]
    pub oracle_distance_m: f64,
    /// Tap points of the known-map plan (those whose approach pose the robot can reach).
    #[serde(default)]
    pub oracle_taps: u32,
    /// sim_time_s / oracle_time_s: 1 is as fast as a robot that knew the building.
    #[serde(default)]
    pub time_ratio: f64,
    /// Share of the known-map tap points with a mission tap within γ/2.
    #[serde(default)]
    pub coverage: f64,
    /// For each material change along a boundary the known-map plan taps, the distance to the
    /// nearest change the mission located (the midpoint of a tap and its nearest other tap,
    /// within 1.5 γ, that heard another material): mean and max. Null when there was nothing
    /// to locate or nothing was located.
    #[serde(default)]
    pub boundary_error_m: Option<BoundaryError>,
    /// The executor's counters (written beside the other fields in report.json).
    #[serde(flatten)]
    pub counters: MissionCounters,
    pub model_id: String,
}

/// What the mission knew besides the map.
pub struct RunFacts<'a> {
    pub world: &'a str,
    pub gamma_m: f64,
    pub strategy: &'a str,
    pub seed: u64,
    pub noise: f64,
    pub materials_present: &'a [Material],
    pub materials_reachable: &'a [Material],
    pub progress: Option<&'a MissionProgress>,
    pub sim_time_s: f64,
    pub wall_time_s: f64,
    pub distance_m: f64,
    pub rotation_rad: f64,
    pub taps_fired: u64,
    pub oracle: Option<&'a Oracle>,
}

fn xy(points: &[Point2]) -> Vec<[f64; 2]> {
    points.iter().map(|p| [p.x_m, p.y_m]).collect()
}

fn names(materials: &[Material]) -> Vec<String> {
    materials.iter().map(|m| m.name().to_string()).collect()
}

impl Report {
    pub fn new(map: &MaterialMap, facts: &RunFacts) -> Self {
        let mut per_material: BTreeMap<String, Score> = BTreeMap::new();
        let (mut total, mut correct, mut empty) = (0u32, 0u32, 0u32);
        let mut found: Vec<Material> = Vec::new();
        for stored in &map.observations {
            let observation = &stored.observation;
            let Some(truth) = observation.context.ground_truth else {
                continue;
            };
            total += 1;
            let score = per_material.entry(truth.name().to_string()).or_default();
            score.total += 1;
            if truth == Material::Empty {
                empty += 1;
            }
            if observation.label == truth {
                score.correct += 1;
                correct += 1;
                if truth.is_material() && !found.contains(&truth) {
                    found.push(truth);
                }
            }
        }
        found.sort();
        let model_id = map
            .observations
            .first()
            .map(|s| s.observation.model_id.clone())
            .unwrap_or_default();
        let progress = facts.progress;
        // Where each tap was made and what it heard.
        let heard: Vec<(Point2, Material)> = map
            .observations
            .iter()
            .map(|s| (s.observation.context.tap_point, s.observation.label))
            .collect();
        let tapped: Vec<Point2> = heard.iter().map(|(point, _)| *point).collect();
        let oracle = facts.oracle;
        Self {
            world: facts.world.to_string(),
            gamma_m: facts.gamma_m,
            strategy: facts.strategy.to_string(),
            seed: facts.seed,
            noise: facts.noise,
            exploration_complete: progress.is_some_and(|p| p.exploration_complete),
            ending: progress.map_or_else(String::new, |p| p.detail.clone()),
            frontiers_left: progress.map_or_else(Vec::new, |p| xy(&p.frontiers_left)),
            tap_points_unreachable: progress
                .map_or_else(Vec::new, |p| xy(&p.tap_points_unreachable)),
            materials_present: names(facts.materials_present),
            materials_reachable: names(facts.materials_reachable),
            materials_found: names(&found),
            taps_total: total,
            taps_correct: correct,
            taps_empty: empty,
            taps_fired: facts.taps_fired,
            accuracy: if total == 0 {
                0.0
            } else {
                correct as f64 / total as f64
            },
            per_material,
            labels: map
                .counts()
                .into_iter()
                .filter(|(_, count)| *count > 0)
                .map(|(m, count)| (m.name().to_string(), count))
                .collect(),
            sim_time_s: facts.sim_time_s,
            wall_time_s: facts.wall_time_s,
            distance_m: facts.distance_m,
            rotation_rad: facts.rotation_rad,
            oracle_time_s: oracle.map_or(0.0, |o| o.time_s),
            oracle_distance_m: oracle.map_or(0.0, |o| o.distance_m),
            oracle_taps: oracle.map_or(0, |o| o.tap_points.len() as u32),
            time_ratio: oracle
                .filter(|o| o.time_s > 0.0)
                .map_or(0.0, |o| facts.sim_time_s / o.time_s),
            coverage: oracle.map_or(0.0, |o| {
                coverage(&o.tap_points, &tapped, facts.gamma_m / 2.0)
            }),
            boundary_error_m: oracle.and_then(|o| {
                boundary_error(&o.changes, &located_changes(&heard, 1.5 * facts.gamma_m))
            }),
            counters: progress.map_or_else(MissionCounters::default, |p| p.counters),
            model_id,
        }
    }

    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        serde_json::from_str(&text).with_context(|| format!("{} is not a report", path.display()))
    }

    /// One row of Table I: `x` for classes not in the world.
    fn row(&self) -> String {
        let cells: Vec<String> = TABLE_CLASSES
            .iter()
            .map(|m| match self.per_material.get(m.name()) {
                Some(score) => format!("{}/{}", score.correct, score.total),
                None if self.materials_present.iter().any(|p| p == m.name()) => "0/0".into(),
                None => "x".into(),
            })
            .collect();
        format!(
            "| {} | {} | {} | {} | {} | {:.2} | {}/{} | {:.0} | {:.1} | {:.0} | {:.2} | {:.2} | {} | {:.1} |",
            self.world,
            self.gamma_m,
            self.strategy,
            cells.join(" | "),
            self.taps_total,
            self.accuracy,
            self.materials_found.len(),
            self.materials_present.len(),
            self.sim_time_s,
            self.distance_m,
            self.oracle_time_s,
            self.time_ratio,
            self.coverage,
            match self.boundary_error_m {
                Some(e) => format!("{:.2} / {:.2}", e.mean_m, e.max_m),
                None => "–".into(),
            },
            self.wall_time_s,
        )
    }

    pub fn to_markdown(&self) -> String {
        let mut text = format!(
            "# Mission report: {} with γ = {} m ({})\n\n",
            self.world, self.gamma_m, self.strategy
        );
        text.push_str(&table(std::slice::from_ref(self)));
        text.push_str(&format!(
            "\n- Exploration complete: {}\n- Materials present: {}\n- Materials reachable: {}\n\
             - Materials found (a tap labelled correctly): {}\n- Labels heard: {}\n- Taps: {} ({} correct, {} empty \
             taps, {} retried, {} added by bisection, {} points given up)\n- Distance driven: {:.1} m, turned {:.0} rad; \
             simulated mission time {:.0} s; wall time {:.1} s\n- Rounds: {}; frontiers visited {}, given \
             up {}; failed drives {}\n- Against the known map (the plan on the world's true \
             map): {} tap points, tour {:.1} m, {:.0} s; this mission took {:.2}× that time and \
             tapped within γ/2 of {:.0} % of its tap points\n- Material changes along tapped \
             boundaries: {}\n- Model: {}; seed {}, noise × {}\n",
            if self.exploration_complete {
                "yes".to_string()
            } else {
                format!("no ({})", self.ending)
            },
            self.materials_present.join(", "),
            self.materials_reachable.join(", "),
            self.materials_found.join(", "),
            self.labels
                .iter()
                .map(|(name, count)| format!("{name} {count}"))
                .collect::<Vec<_>>()
                .join(", "),
            self.taps_total,
            self.taps_correct,
            self.taps_empty,
            self.counters.taps_retried,
            self.counters.taps_bisected,
            self.counters.taps_skipped,
            self.distance_m,
            self.rotation_rad,
            self.sim_time_s,
            self.wall_time_s,
            self.counters.rounds,
            self.counters.frontiers_visited,
            self.counters.frontiers_blacklisted,
            self.counters.nav_failures,
            self.oracle_taps,
            self.oracle_distance_m,
            self.oracle_time_s,
            self.time_ratio,
            self.coverage * 100.0,
            match self.boundary_error_m {
                Some(e) => format!(
                    "{} in the world, located within {:.2} m on average, {:.2} m at worst",
                    e.changes, e.mean_m, e.max_m
                ),
                None => "none to locate, or none located".into(),
            },
            self.model_id,
            self.seed,
            self.noise,
        ));
        text
    }
}

/// `tapmap report RUN...`: Table I of the runs, in the order given.
pub fn print_table(runs: &[std::path::PathBuf]) -> anyhow::Result<()> {
    let reports = runs
        .iter()
        .map(|run| {
            let path = if run.is_dir() {
                run.join("report.json")
            } else {
                run.clone()
            };
            Report::load(&path)
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    print!("{}", table(&reports));
    Ok(())
}

/// The paper's column order, then glass and the empty taps.
const TABLE_CLASSES: [Material; 8] = [
    Material::Metal,
    Material::Wood,
    Material::Cardboard,
    Material::Plastic,
    Material::Concrete,
    Material::Wall,
    Material::Glass,
    Material::Empty,
];

/// Table I for several runs.
pub fn table(reports: &[Report]) -> String {
    let header: Vec<&str> = TABLE_CLASSES.iter().map(|m| m.name()).collect();
    let mut text = format!(
        "| world | γ (m) | strategy | {} | taps | accuracy | found/present | sim time (s) | distance (m) | known-map time (s) | time ratio | coverage | change error, mean / max (m) | wall time (s) |\n",
        header.join(" | ")
    );
    text.push_str(&format!("|{}\n", "---|".repeat(header.len() + 12)));
    for report in reports {
        text.push_str(&report.row());
        text.push('\n');
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;
    use tapmap_schemas::{
        MaterialObservation, Point2, Pose2D, StoredObservation, TapContext, TapId,
    };

    fn stored(seq: u64, truth: Material, label: Material) -> StoredObservation {
        let mut probabilities = vec![0.0; Material::COUNT];
        probabilities[label.paper_index().unwrap()] = 1.0;
        StoredObservation {
            seq,
            observation: MaterialObservation {
                stamp_ns: 0,
                context: TapContext {
                    tap_id: TapId::new(format!("t{seq}")).unwrap(),
                    tap_point: Point2::new(0.0, 0.0),
                    tap_yaw_rad: 0.0,
                    map_from_base_link: Pose2D::default(),
                    segment: None,
                    ground_truth: Some(truth),
                },
                classes: Material::ALL.to_vec(),
                probabilities,
                label,
                model_id: "m".into(),
            },
        }
    }

    #[test]
    fn the_report_scores_taps_against_the_truth() {
        let map = MaterialMap {
            seq: 4,
            observations: vec![
                stored(1, Material::Metal, Material::Metal),
                stored(2, Material::Metal, Material::Wood),
                stored(3, Material::Empty, Material::Empty),
                stored(4, Material::Wood, Material::Metal),
            ],
            segments: vec![],
        };
        let present = [Material::Metal, Material::Wood, Material::Wall];
        let report = Report::new(
            &map,
            &RunFacts {
                world: "w",
                gamma_m: 1.0,
                strategy: "uniform",
                seed: 1,
                noise: 1.0,
                materials_present: &present,
                materials_reachable: &present,
                progress: None,
                sim_time_s: 10.0,
                wall_time_s: 1.0,
                distance_m: 3.0,
                rotation_rad: 1.0,
                taps_fired: 4,
                oracle: Some(&Oracle {
                    time_s: 5.0,
                    distance_m: 2.0,
                    tap_points: vec![Point2::new(0.2, 0.0), Point2::new(5.0, 5.0)],
                    changes: vec![],
                }),
            },
        );
        assert_eq!(report.oracle_taps, 2);
        assert_eq!(report.time_ratio, 2.0);
        assert_eq!(
            report.coverage, 0.5,
            "one of two known-map points tapped within γ/2"
        );
        assert_eq!(report.taps_total, 4);
        assert_eq!(report.taps_correct, 2);
        assert_eq!(report.taps_empty, 1);
        assert_eq!(report.accuracy, 0.5);
        assert_eq!(report.materials_found, vec!["metal"]);
        assert_eq!(
            report.per_material["metal"],
            Score {
                correct: 1,
                total: 2
            }
        );
        let markdown = report.to_markdown();
        // Metal 1/2, wood 0/1, cardboard absent, wall present but never tapped.
        assert!(
            markdown.contains(
                "| w | 1 | uniform | 1/2 | 0/1 | x | x | x | 0/0 | x | 1/1 | 4 | 0.50 | 1/3 |"
            ),
            "{markdown}"
        );
    }
}
