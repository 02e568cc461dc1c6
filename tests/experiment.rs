//! `wac experiment` end to end through the binary, with tiny budgets: a 2-algorithm, 2-seed
//! experiment whose summary is checked against the run folders it was built from; `--merge`
//! of those run folders reproducing it (and grouping a relabelled copy apart); a failing run
//! reported while the others go on; and Ctrl-C giving a partial summary that `--resume`
//! completes.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use serde_json::Value;

/// Tiny training and evaluation budgets (an overlay; `[experiment]` is added per test).
const TINY: &str = r#"
[train]
learning_starts = 150
batch_size = 32
buffer_capacity = 5000
eval_every = 500
eval_episodes = 2

[task]
episode_steps = 200

[eval]
episodes = 2
steps = 300
settle_steps = 100
success_fraction = 0.0   # hover success = no crash, so some seeds reach it in 2000 steps
mcap_episodes = 0
"#;

mod common;
use common::{ok, wac};

fn json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

/// A fresh folder under the test target's temporary folder.
fn scratch(name: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The tiny experiment, run once for the tests that read it: its folder.
fn tiny_experiment() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let root = scratch("experiment-tiny");
        let file = root.join("tiny.toml");
        let text = format!(
            "{TINY}\n[experiment]\nalgos = [\"ddpg\", \"wac\"]\nseeds = 2\nsteps = 2000\njobs = 2\n\
             ablation = []\nbootstrap_resamples = 2000\n"
        );
        std::fs::write(&file, text).unwrap();
        let dir = root.join("exp");
        let stdout = ok(&wac(&["experiment", p(&file), "--out", p(&dir)]));
        for run in ["ddpg-s0", "ddpg-s1", "wac-s0", "wac-s1"] {
            assert!(stdout.contains(&format!("{run} finished")), "{stdout}");
        }
        dir
    })
}

/// The numbers of a run folder, read from its CSV files (not from its summary.json).
struct FromCsv {
    episodes: usize,
    crashes: usize,
    first_success: Option<u64>,
}

fn from_csv(run: &Path) -> FromCsv {
    let rows = |f: &str| -> Vec<Vec<String>> {
        std::fs::read_to_string(run.join(f))
            .unwrap()
            .lines()
            .skip(1)
            .map(|l| l.split(',').map(String::from).collect())
            .collect()
    };
    let ep = rows("episodes.csv");
    let ev = rows("evals.csv");
    FromCsv {
        episodes: ep.len(),
        // episode,global_step,return,length,terminated,...
        crashes: ep.iter().filter(|r| r[4] == "1").count(),
        // global_step,...,hover_success (column 8),wall_seconds
        first_success: ev
            .iter()
            .find(|r| r[8] == "1")
            .map(|r| r[0].parse().unwrap()),
    }
}

fn mean(xs: &[f64]) -> f64 {
    xs.iter().sum::<f64>() / xs.len() as f64
}

fn close(a: &Value, b: f64) -> bool {
    a.as_f64()
        .is_some_and(|a| (a - b).abs() <= 1e-9 * b.abs().max(1.0))
}

#[test]
fn tiny_experiment_summary_matches_its_run_folders() {
    let dir = tiny_experiment();
    for f in [
        "experiment.toml",
        "commands.txt",
        "summary.md",
        "summary.json",
    ] {
        assert!(dir.join(f).is_file(), "{f}");
    }
    let s = json(&dir.join("summary.json"));
    assert_eq!(s["format"], "wac-experiment-summary");
    assert_eq!(
        (s["partial"].clone(), s["evaluated"].clone()),
        (false.into(), true.into())
    );
    let groups = s["groups"].as_array().unwrap();
    let names: Vec<&str> = groups.iter().map(|g| g["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["ddpg", "wac"]);

    let mut episodes_of = std::collections::HashMap::new();
    for g in groups {
        let name = g["name"].as_str().unwrap();
        assert_eq!(g["seeds"], serde_json::json!([0, 1]));
        let runs: Vec<PathBuf> = (0..2)
            .map(|k| dir.join("runs").join(format!("{name}-s{k}")))
            .collect();
        let csv: Vec<FromCsv> = runs.iter().map(|r| from_csv(r)).collect();
        for (r, c) in runs.iter().zip(&csv) {
            // The run folder's own summary agrees with its CSV files.
            let rs = json(&r.join("summary.json"));
            assert_eq!(rs["episodes"].as_u64(), Some(c.episodes as u64));
            assert_eq!(rs["crashes"].as_u64(), Some(c.crashes as u64));
            assert_eq!(rs["first_success"]["step"].as_u64(), c.first_success);
            assert_eq!(rs["steps"].as_u64(), Some(2000));
            // It was launched as planned.
            let cfg = std::fs::read_to_string(r.join("config.toml")).unwrap();
            assert!(cfg.contains(&format!("algo = \"{name}\"")), "{cfg}");
            assert!(cfg.contains("label = \"\""), "{cfg}");
        }
        let eps: Vec<f64> = csv.iter().map(|c| c.episodes as f64).collect();
        let crashes: Vec<f64> = csv.iter().map(|c| c.crashes as f64).collect();
        let t = &g["training"];
        assert!(close(&t["episodes"]["mean"], mean(&eps)), "{name}: {t}");
        assert!(close(
            &t["episodes"]["min"],
            eps.iter().copied().fold(f64::MAX, f64::min)
        ));
        assert!(close(
            &t["episodes"]["max"],
            eps.iter().copied().fold(0.0, f64::max)
        ));
        assert!(close(&t["crashes"]["mean"], mean(&crashes)), "{name}: {t}");
        let ci = t["episodes"]["ci"].as_array().unwrap();
        assert!(ci[0].as_f64().unwrap() <= mean(&eps) && mean(&eps) <= ci[1].as_f64().unwrap());

        // First success: seeds that reached it are counted, their steps averaged.
        let reached: Vec<f64> = csv
            .iter()
            .filter_map(|c| c.first_success.map(|x| x as f64))
            .collect();
        let f = &g["first_success"];
        assert_eq!(f["reached"]["k"].as_u64(), Some(reached.len() as u64));
        assert_eq!(f["reached"]["n"].as_u64(), Some(2));
        if reached.is_empty() {
            assert!(f["steps"].is_null(), "{f}");
        } else {
            assert!(close(&f["steps"]["mean"], mean(&reached)), "{f}");
        }
        let bound: Vec<f64> = csv
            .iter()
            .map(|c| c.first_success.unwrap_or(2000) as f64)
            .collect();
        assert!(close(&f["steps_lower_bound"], mean(&bound)), "{f}");

        // Every final policy and best checkpoint was evaluated on the same 2 episodes.
        assert_eq!(g["final_hover_success"]["n"].as_u64(), Some(2));
        assert_eq!(g["final_policy"]["mean_abs_x"]["n"].as_u64(), Some(2));
        assert_eq!(g["best_hover_success"]["n"].as_u64(), Some(2));
        episodes_of.insert(name.to_string(), eps);
    }
    let runs = s["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 4);
    for r in runs {
        assert_eq!(r["status"], "complete", "{r}");
        assert_eq!(r["final_eval"]["episodes"].as_u64(), Some(2), "{r}");
        assert_eq!(
            r["time_per_10k_source"], "summary.json",
            "runs shorter than 10,000 steps"
        );
    }
    assert_eq!(s["pid"]["episodes"].as_u64(), Some(2));
    assert_eq!(
        s["pid"]["crashes"].as_u64(),
        Some(0),
        "the nominal PID hovers"
    );

    // The paper's ratio: mean WAC episodes / mean DDPG episodes.
    let ratio = s["ratios"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["numerator"] == "wac" && r["denominator"] == "ddpg")
        .unwrap();
    let want = mean(&episodes_of["wac"]) / mean(&episodes_of["ddpg"]);
    assert!(close(&ratio["value"], want), "{ratio} vs {want}");
    assert_eq!(ratio["paper"].as_f64(), Some(0.8));
    let md = std::fs::read_to_string(dir.join("summary.md")).unwrap();
    assert!(
        md.contains(&format!("| `wac` / `ddpg` | {want:.3} |")),
        "{md}"
    );

    // Figures: every one is well-formed SVG, the curves have one series per algorithm.
    for f in [
        "fig06_return",
        "fig07_length",
        "fig08_episodes",
        "fig11_deviation",
        "fig13_training_time",
        "fig14_time_per_10k",
        "fig15_update_time",
    ] {
        let svg = std::fs::read_to_string(dir.join(format!("figures/{f}.svg"))).unwrap();
        let doc = roxmltree::Document::parse(&svg).unwrap();
        let series: Vec<&str> = doc
            .descendants()
            .filter(|n| n.attribute("class") == Some("series"))
            .filter_map(|n| n.attribute("data-name"))
            .collect();
        if [
            "fig06_return",
            "fig07_length",
            "fig08_episodes",
            "fig13_training_time",
        ]
        .contains(&f)
        {
            assert_eq!(series, ["ddpg", "wac"], "{f}");
        } else if f == "fig11_deviation" {
            assert_eq!(&series[..3], ["ddpg", "wac", "nominal PID"], "{f}");
        }
        assert!(md.contains(&format!("figures/{f}.svg")), "{f}");
    }
    // Every command line is recorded.
    let commands = std::fs::read_to_string(dir.join("commands.txt")).unwrap();
    assert_eq!(commands.lines().count(), 4);
    assert!(commands.contains("train --out"));
}

/// The parts of a summary that must not depend on how it was built.
fn comparable(s: &Value) -> Value {
    serde_json::json!({
        "groups": s["groups"],
        "ratios": s["ratios"],
        "claims": s["claims"],
        "runs": s["runs"],
        "pid": s["pid"],
        "eval": s["eval"],
        "bootstrap": s["bootstrap"],
    })
}

#[test]
fn merge_of_the_run_folders_reproduces_the_summary() {
    let dir = tiny_experiment();
    let root = scratch("experiment-merge");
    let original = json(&dir.join("summary.json"));

    // The folder of run folders, with the run folders' own configuration for the evaluation.
    let merged = root.join("merged");
    ok(&wac(&[
        "experiment",
        "-q",
        "--merge",
        p(&dir.join("runs")),
        "--out",
        p(&merged),
    ]));
    let m = json(&merged.join("summary.json"));
    assert_eq!(comparable(&m), comparable(&original));
    assert!(
        merged.join("summary.md").is_file() && merged.join("figures/fig06_return.svg").is_file()
    );

    // Each run folder named, in another order: the same.
    let runs = dir.join("runs");
    let listed = root.join("listed");
    let mut args = vec![
        "experiment".to_string(),
        "-q".into(),
        "--out".into(),
        p(&listed).into(),
    ];
    args.push("--merge".into());
    for r in ["wac-s1", "ddpg-s0", "wac-s0", "ddpg-s1"] {
        args.push(p(&runs.join(r)).into());
    }
    let a: Vec<&str> = args.iter().map(String::as_str).collect();
    ok(&wac(&a));
    assert_eq!(
        comparable(&json(&listed.join("summary.json"))),
        comparable(&original)
    );

    // A run made elsewhere with a label is its own group; the others stay as they were.
    let elsewhere = root.join("elsewhere/wac-variant-s1");
    copy_dir(&runs.join("wac-s1"), &elsewhere);
    let cfg = elsewhere.join("config.toml");
    let text = std::fs::read_to_string(&cfg).unwrap();
    std::fs::write(
        &cfg,
        text.replace("label = \"\"", "label = \"wac-variant\""),
    )
    .unwrap();
    let with = root.join("with-variant");
    ok(&wac(&[
        "experiment",
        "-q",
        "--merge",
        p(&runs),
        p(&elsewhere),
        "--out",
        p(&with),
    ]));
    let w = json(&with.join("summary.json"));
    let names: Vec<&str> = w["groups"]
        .as_array()
        .unwrap()
        .iter()
        .map(|g| g["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["ddpg", "wac", "wac-variant"]);
    assert_eq!(w["groups"][0], original["groups"][0]);
    assert_eq!(w["groups"][2]["seeds"], serde_json::json!([1]));

    // Not a run folder: an error that says so.
    let out = wac(&["experiment", "--merge", p(&root.join("nothing-here"))]);
    assert!(!out.status.success());
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let dst = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &dst);
        } else {
            std::fs::copy(e.path(), dst).unwrap();
        }
    }
}

#[test]
fn a_failing_run_is_reported_and_the_others_finish() {
    let root = scratch("experiment-failure");
    let file = root.join("boom.toml");
    // Rewards beyond the float range make the first TD targets infinite: that run diverges.
    let text = format!(
        "{TINY}\n[experiment]\nalgos = [\"ddpg\"]\nseeds = 1\nsteps = 600\njobs = 2\n\
         pid_reference = false\n\n[[experiment.ablation]]\nname = \"boom\"\nalgo = \"ddpg\"\n\
         set = [\"train.reward_scale=1e38\"]\n"
    );
    std::fs::write(&file, text).unwrap();
    let dir = root.join("exp");
    let out = wac(&["experiment", p(&file), "--out", p(&dir)]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(1), "{stdout}");
    assert!(stdout.contains("boom-s0 FAILED"), "{stdout}");
    assert!(stdout.contains("ddpg-s0 finished"), "{stdout}");
    let stderr = std::fs::read_to_string(dir.join("logs/boom-s0.stderr")).unwrap();
    assert!(stderr.contains("diverged"), "{stderr}");
    let s = json(&dir.join("summary.json"));
    let run = |n: &str| {
        s["runs"]
            .as_array()
            .unwrap()
            .iter()
            .find(|r| r["name"] == n)
            .cloned()
            .unwrap()
    };
    assert_eq!(run("boom-s0")["status"], "failed");
    assert!(
        run("boom-s0")["note"]
            .as_str()
            .unwrap()
            .contains("diverged")
    );
    assert_eq!(run("ddpg-s0")["status"], "complete");
    assert_eq!(s["groups"][1]["name"], "boom");
    assert_eq!(s["groups"][1]["seeds"], serde_json::json!([]));
    assert_eq!(s["groups"][1]["excluded"], serde_json::json!(["boom-s0"]));
    assert!(s["pid"].is_null());
}

#[test]
fn ctrl_c_writes_a_partial_summary_and_resume_completes_it() {
    let root = scratch("experiment-interrupt");
    let file = root.join("long.toml");
    let text = format!(
        "{TINY}\n[experiment]\nalgos = [\"ddpg\"]\nseed_list = [0, 1]\nsteps = 100000000\n\
         jobs = 1\nablation = []\n"
    )
    .replace("eval_every = 500", "eval_every = 100000000");
    std::fs::write(&file, text).unwrap();
    let dir = root.join("exp");
    let child = common::command()
        .args(["experiment", p(&file), "--out", p(&dir)])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .map(common::Reaped::new)
        .unwrap();
    let first = dir.join("runs/ddpg-s0");
    let t0 = std::time::Instant::now();
    while !first.join("episodes.csv").is_file() {
        assert!(t0.elapsed().as_secs() < 60, "the first run never started");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    std::thread::sleep(std::time::Duration::from_millis(500));
    // Interrupt the experiment only: it forwards the interrupt to its run.
    let pid = child.id().to_string();
    assert!(
        Command::new("kill")
            .args(["-INT", &pid])
            .status()
            .unwrap()
            .success()
    );
    let out = child.into_child().wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(130), "{stdout}");
    assert!(stdout.contains("ddpg-s0 interrupted"), "{stdout}");
    let s = json(&dir.join("summary.json"));
    assert_eq!(
        (s["partial"].clone(), s["evaluated"].clone()),
        (true.into(), false.into())
    );
    assert_eq!(s["runs"][0]["status"], "incomplete");
    assert_eq!(s["runs"][1]["status"], "not-started");
    assert!(
        !dir.join("runs/ddpg-s1").exists(),
        "no run starts after the interrupt"
    );
    let run = json(&first.join("summary.json"));
    assert_eq!(run["interrupted"], true);
    let stopped = run["steps"].as_u64().unwrap();
    assert!(first.join("checkpoints/latest/state.json").is_file());

    // Shorten the plan, then resume: the interrupted run continues, the other starts.
    let exp = dir.join("experiment.toml");
    let mut t: toml::Table = toml::from_str(&std::fs::read_to_string(&exp).unwrap()).unwrap();
    let target = stopped + 300;
    t["experiment"]["steps"] = toml::Value::Integer(target as i64);
    std::fs::write(&exp, toml::to_string(&t).unwrap()).unwrap();
    let stdout = ok(&wac(&["experiment", "--resume", p(&dir)]));
    assert!(stdout.contains("started ddpg-s0 (resumed)"), "{stdout}");
    assert!(stdout.contains("started ddpg-s1\n"), "{stdout}");
    let s = json(&dir.join("summary.json"));
    assert_eq!(
        (s["partial"].clone(), s["evaluated"].clone()),
        (false.into(), true.into())
    );
    for r in s["runs"].as_array().unwrap() {
        assert_eq!(r["status"], "complete", "{r}");
        assert_eq!(r["steps"].as_u64(), Some(target));
    }
    // A finished experiment resumed again trains nothing.
    let stdout = ok(&wac(&["experiment", "--resume", p(&dir)]));
    assert!(stdout.contains("(2 already complete)"), "{stdout}");
    assert!(!stdout.contains("started"), "{stdout}");
}
