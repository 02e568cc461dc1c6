//! Training end to end, with tiny budgets: a smoke run per algorithm (finite losses, every
//! run-folder file with its columns, a loadable checkpoint), determinism (one seed, identical
//! files), an exact resume (a run stopped and resumed equals a straight run), Ctrl-C through
//! the real binary, and divergence stopping with an error.

use std::path::{Path, PathBuf};
use std::process::Command;

mod common;

use wac::config::{Config, ConfigBuilder};
use wac::train::{self, TrainOptions};

fn tiny(algo: &str, steps: u64, extra: &[&str]) -> Config {
    let mut b = ConfigBuilder::new();
    for s in [
        format!("train.algo={algo}"),
        format!("train.steps={steps}"),
        "train.learning_starts=150".into(),
        "train.batch_size=32".into(),
        "train.buffer_capacity=5000".into(),
        "train.eval_every=300".into(),
        "train.eval_episodes=2".into(),
        "wac.withdraw_step=500".into(),
        "wac.bc_weight=0.5".into(),
        "wac.finetune=true".into(),
        // The gain net's fine-tuning reads the 16 sensor values only.
        "observation.layout=rlschool".into(),
    ] {
        b.set(&s).unwrap();
    }
    for s in extra {
        b.set(s).unwrap();
    }
    b.build().unwrap()
}

/// Every tensor of the two runs' latest checkpoints is equal bit for bit.
fn same_weights(a: &Path, b: &Path) -> bool {
    let load = |d: &Path| {
        wac::nn::TensorSet::load(&d.join("checkpoints/latest/model.safetensors")).unwrap()
    };
    let (x, y) = (load(a), load(b));
    let names: Vec<&str> = x.names().collect();
    assert_eq!(names, y.names().collect::<Vec<_>>());
    names.iter().all(|n| {
        let shape = x.shape(n).unwrap().to_vec();
        let (p, q) = (
            x.get::<f32>(n, &shape).unwrap(),
            y.get::<f32>(n, &shape).unwrap(),
        );
        p.iter().zip(&q).all(|(u, v)| u.to_bits() == v.to_bits())
    })
}

use common::train_quietly as run;

fn csv(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap().split(',').map(String::from).collect();
    let rows = lines
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    (header, rows)
}

use common::without_wall_column;

#[test]
fn smoke_every_algorithm() {
    for algo in ["qac", "ddpg", "wac", "td3"] {
        let dir = tempfile::tempdir().unwrap();
        // Short episodes, so that some end within 600 steps (the hover map's untrained actor
        // hovers rather than crashes).
        let config = tiny(algo, 600, &["task.episode_steps=300"]);
        let out = run(&config, dir.path());
        let s = &out.summary;
        assert_eq!((s.algo.as_str(), s.steps), (algo, 600));
        assert!(s.updates >= 400, "{algo}: {} updates", s.updates);
        assert!(s.episodes >= 1);
        for f in [
            "config.toml",
            "episodes.csv",
            "evals.csv",
            "learn.csv",
            "timing.csv",
            "summary.json",
            "checkpoints/latest/model.safetensors",
            "checkpoints/latest/state.json",
            "checkpoints/best/model.safetensors",
        ] {
            assert!(dir.path().join(f).is_file(), "{algo}: {f}");
        }
        // The replay log: one segment per checkpoint (300 and 600).
        let segs = std::fs::read_dir(dir.path().join("checkpoints/replay")).unwrap();
        assert_eq!(segs.count(), 2, "{algo}: replay segments");
        let (h, rows) = csv(&dir.path().join("episodes.csv"));
        assert_eq!(
            h,
            [
                "episode",
                "global_step",
                "return",
                "length",
                "terminated",
                "truncated",
                "mean_lambda",
                "wall_seconds"
            ]
        );
        for r in &rows {
            assert_eq!(r.len(), h.len());
            let lambda: f64 = r[6].parse().unwrap();
            assert!(
                (algo == "wac" && lambda > 0.0) || lambda == 0.0,
                "{algo}: lambda {lambda}"
            );
        }
        let (h, rows) = csv(&dir.path().join("evals.csv"));
        assert_eq!(
            &h[..6],
            [
                "global_step",
                "return_mean",
                "return_std",
                "crashes",
                "time_in_band",
                "horizontal_drift"
            ]
        );
        assert_eq!(rows.len(), 2, "{algo}: evaluations at 300 and 600");
        let (h, rows) = csv(&dir.path().join("learn.csv"));
        let ci = h.iter().position(|c| c == "critic_loss").unwrap();
        for r in &rows {
            let l: f64 = r[ci].parse().unwrap();
            assert!(l.is_finite(), "{algo}: critic loss {l}");
        }
        let (h, _) = csv(&dir.path().join("timing.csv"));
        assert_eq!(
            &h[..4],
            [
                "steps",
                "wall_seconds_per_10k",
                "update_mean_us",
                "update_p99_us"
            ]
        );
        // The checkpoint loads as a policy, alone.
        let mut p = wac::run_folder::checkpoint::load_policy(dir.path()).unwrap();
        let u = p.act(&[0.0; 16]);
        assert!(u.iter().all(|x| x.is_finite()));
        // The resolved config in the run folder reproduces the run's config.
        let mut b = ConfigBuilder::new();
        b.overlay_file(&dir.path().join("config.toml")).unwrap();
        assert_eq!(b.build().unwrap(), config);
    }
}

#[test]
fn one_seed_gives_identical_files() {
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let c = tiny("wac", 700, &[]);
    run(&c, a.path());
    run(&c, b.path());
    for f in ["episodes.csv", "evals.csv"] {
        assert_eq!(
            without_wall_column(&a.path().join(f)),
            without_wall_column(&b.path().join(f)),
            "{f}"
        );
    }
    let read = |d: &Path| std::fs::read(d.join("learn.csv")).unwrap();
    assert_eq!(read(a.path()), read(b.path()), "learn.csv byte for byte");
    assert!(same_weights(a.path(), b.path()), "weights bit for bit");
    // Another seed gives another run.
    let d = tempfile::tempdir().unwrap();
    run(&tiny("wac", 700, &["train.seed=1"]), d.path());
    assert_ne!(
        without_wall_column(&a.path().join("episodes.csv")),
        without_wall_column(&d.path().join("episodes.csv"))
    );
}

#[test]
fn a_resumed_run_equals_a_straight_run() {
    let straight = tempfile::tempdir().unwrap();
    run(&tiny("wac", 900, &[]), straight.path());

    let split = tempfile::tempdir().unwrap();
    // 450 steps ends mid-episode; the final checkpoint carries the episode and the replay.
    run(&tiny("wac", 450, &[]), split.path());
    let out = train::train(
        &tiny("wac", 900, &[]),
        &TrainOptions {
            resume: Some(split.path().to_path_buf()),
            quiet: true,
            ..TrainOptions::default()
        },
    )
    .unwrap();
    assert_eq!(out.summary.steps, 900);
    assert_eq!(
        without_wall_column(&straight.path().join("episodes.csv")),
        without_wall_column(&split.path().join("episodes.csv"))
    );
    assert!(
        same_weights(straight.path(), split.path()),
        "weights bit for bit"
    );
}

#[test]
fn an_existing_run_folder_is_not_overwritten() {
    let dir = tempfile::tempdir().unwrap();
    run(&tiny("ddpg", 300, &[]), dir.path());
    let e = train::train(
        &tiny("ddpg", 300, &[]),
        &TrainOptions {
            out: Some(dir.path().to_path_buf()),
            quiet: true,
            ..TrainOptions::default()
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("already holds a run"), "{e}");
}

#[test]
fn divergence_stops_with_an_error_and_keeps_the_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    // Rewards scaled beyond the float range make the first TD targets infinite.
    let c = tiny(
        "ddpg",
        20_000,
        &["train.reward_scale=1e38", "train.eval_every=100"],
    );
    let e = train::train(
        &c,
        &TrainOptions {
            out: Some(dir.path().to_path_buf()),
            quiet: true,
            ..TrainOptions::default()
        },
    )
    .unwrap_err();
    let msg = e.to_string();
    assert!(msg.starts_with("diverged: "), "{msg}");
    assert!(msg.contains("step "), "{msg}");
    assert!(
        dir.path()
            .join("checkpoints/latest/model.safetensors")
            .is_file()
    );
}

fn wac_bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_wac"))
}

#[test]
fn ctrl_c_saves_a_checkpoint_and_resume_continues() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("run");
    let child = Command::new(wac_bin())
        .args([
            "train",
            "--algo",
            "ddpg",
            "--steps",
            "100000000",
            "-q",
            "--out",
        ])
        .arg(&run_dir)
        .args([
            "--set",
            "train.learning_starts=100",
            "--set",
            "train.batch_size=16",
            "--set",
            "train.eval_every=100000000",
        ])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Wait until the run has started (its folder and first logs exist), then interrupt.
    let t0 = std::time::Instant::now();
    while !run_dir.join("episodes.csv").is_file() {
        assert!(t0.elapsed().as_secs() < 60, "training never started");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    std::thread::sleep(std::time::Duration::from_millis(500));
    let pid = child.id().to_string();
    let status = Command::new("kill").args(["-INT", &pid]).status().unwrap();
    assert!(status.success());
    let out = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(130), "{stdout}");
    assert!(stdout.contains("interrupted: checkpoint saved"), "{stdout}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run_dir.join("summary.json")).unwrap())
            .unwrap();
    assert_eq!(summary["interrupted"], true);
    let stopped = summary["steps"].as_u64().unwrap();
    assert!(stopped > 0);
    assert!(
        std::fs::read_dir(run_dir.join("checkpoints/replay"))
            .unwrap()
            .count()
            >= 1,
        "the replay is logged"
    );

    // Resume and go 200 steps further.
    let target = stopped + 200;
    let out = Command::new(wac_bin())
        .args(["train", "-q", "--no-report", "--resume"])
        .arg(&run_dir)
        .args(["--steps", &target.to_string()])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run_dir.join("summary.json")).unwrap())
            .unwrap();
    assert_eq!(summary["steps"].as_u64(), Some(target));
    assert_eq!(summary["interrupted"], false);
}
