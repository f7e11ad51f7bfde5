//! Cost per tap as the map grows: one whole simulated mission (`tapmap mission`, every service
//! a process, as fast as they go) on a generated floor of many rooms, timed tap by tap.
//!
//! The floor is `worlds/make_worlds.py --campus COLS BLOCKS --seed SEED`: BLOCKS corridors with
//! 2 x COLS rooms (furniture and materials drawn per room). The mission's progress lines are
//! read as they come; the bench prints the wall time per tap in windows of taps, and the last
//! window against the first (flat: near 1).
//!
//! `cargo bench -p tapmap --bench mission_curve -- [COLS] [BLOCKS] [GAMMA] [WINDOW] [SEED]`
//! (30 10 1 500 1: about 5 000 taps). Needs python3 (standard library only).

use std::{
    io::{BufRead, BufReader},
    path::Path,
    process::{Command, Stdio},
    time::Instant,
};

fn arg<T: std::str::FromStr>(args: &[String], i: usize, default: T) -> T {
    args.get(i).and_then(|a| a.parse().ok()).unwrap_or(default)
}

/// The taps done in a progress line (`… · taps N done, …`).
fn taps_done(line: &str) -> Option<usize> {
    let (_, after) = line.split_once("taps ")?;
    after.split_once(" done")?.0.trim().parse().ok()
}

fn main() {
    // `cargo bench` passes `--bench`; the figures are ours.
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    let cols: u32 = arg(&args, 0, 30);
    let blocks: u32 = arg(&args, 1, 10);
    let gamma: f64 = arg(&args, 2, 1.0);
    let window: usize = arg::<usize>(&args, 3, 500).max(1);
    let seed: u64 = arg(&args, 4, 1);
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("no temporary folder: {e}"));
    let made = Command::new("python3")
        .arg(root.join("worlds/make_worlds.py"))
        .args(["--campus", &cols.to_string(), &blocks.to_string()])
        .args(["--seed", &seed.to_string()])
        .arg("--out")
        .arg(dir.path())
        .output()
        .unwrap_or_else(|e| panic!("cannot run python3: {e}"));
    assert!(
        made.status.success(),
        "{}",
        String::from_utf8_lossy(&made.stderr)
    );
    let world = dir
        .path()
        .join(format!("campus-{cols}x{blocks}-s{seed}.yaml"));
    let out = dir.path().join("run");
    let started = Instant::now();
    let mut child = Command::new(env!("CARGO_BIN_EXE_tapmap"))
        .arg("mission")
        .arg("--world")
        .arg(&world)
        .args(["--gamma", &gamma.to_string(), "--seed", &seed.to_string()])
        .args(["--no-dashboard", "--no-foxglove", "--timeout-s", "14400"])
        .args(["--max-rounds", "5000"])
        .arg("--out")
        .arg(&out)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot start tapmap mission: {e}"));
    // When each tap count was first reached, in wall seconds from the start.
    let mut reached: Vec<f64> = Vec::new();
    let mut last_lines: Vec<String> = Vec::new();
    if let Some(stderr) = child.stderr.take() {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            if let Some(done) = taps_done(&line) {
                while reached.len() <= done {
                    reached.push(started.elapsed().as_secs_f64());
                }
            }
            last_lines.push(line);
            if last_lines.len() > 8 {
                last_lines.remove(0);
            }
        }
    }
    let status = child.wait().unwrap_or_else(|e| panic!("mission lost: {e}"));
    let wall_s = started.elapsed().as_secs_f64();
    let report: serde_json::Value = std::fs::read_to_string(out.join("report.json"))
        .ok()
        .and_then(|text| serde_json::from_str(&text).ok())
        .unwrap_or_default();
    let taps = reached.len().saturating_sub(1);
    println!(
        "campus {cols} x {blocks} (seed {seed}), γ {gamma} m: {taps} taps in {wall_s:.0} s of wall \
         time ({:.3} s per tap, start-up included); mission {}; sim time {:.0} s; {} m driven",
        wall_s / taps.max(1) as f64,
        if status.success() { "complete" } else { "NOT complete" },
        report["sim_time_s"].as_f64().unwrap_or(f64::NAN),
        report["distance_m"].as_f64().map_or("?".into(), |d| format!("{d:.0}")),
    );
    if !status.success() {
        for line in &last_lines {
            println!("  | {line}");
        }
    }
    println!("{:>13} | {:>14}", "taps", "wall s per tap");
    let mut per_window = Vec::new();
    let mut from = 1;
    while from + window <= taps + 1 {
        let to = (from + window - 1).min(taps);
        let seconds = (reached[to] - reached[from - 1]) / (to - from + 1) as f64;
        per_window.push(seconds);
        println!("{:>6}–{:<6} | {seconds:>14.3}", from, to);
        from += window;
    }
    if let (Some(first), Some(last)) = (per_window.first(), per_window.last()) {
        println!(
            "last window / first window: {:.2} (1 = flat); worst window {:.3} s per tap",
            last / first,
            per_window.iter().cloned().fold(0.0, f64::max)
        );
    }
}
