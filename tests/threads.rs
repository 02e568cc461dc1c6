//! Issue 13's training keys and `--threads`: fractional update schedules make exactly the
//! updates they say; the actor delay survives a resume; `wac train --threads 2` gives the same
//! weights bit for bit run to run; `--threads 1` gives those of the library's one-thread
//! default (the determinism of `tests/train.rs`). Two threads sum the weight gradients by batch
//! columns, so they give other bits than one (docs/method.md §2.2); so does TD3.

use std::path::Path;
use std::process::Command;

mod common;

use wac::config::{Config, ConfigBuilder};
use wac::train::{self, TrainOptions};

/// Tiny runs; a batch of 128 so that the kernels split over two threads (parts of 32 columns
/// at least: the pool is used from 64 columns on).
const TINY: [&str; 9] = [
    "train.learning_starts=200",
    "train.batch_size=128",
    "train.buffer_capacity=5000",
    "train.eval_every=400",
    "train.eval_episodes=2",
    "task.episode_steps=300",
    "eval.settle_steps=100",
    "wac.withdraw_step=500",
    "wac.bc_weight=0.5",
];

fn tiny(algo: &str, steps: u64, extra: &[&str]) -> Config {
    let mut b = ConfigBuilder::new();
    b.set(&format!("train.algo={algo}")).unwrap();
    b.set(&format!("train.steps={steps}")).unwrap();
    for s in TINY.iter().chain(extra) {
        b.set(s).unwrap();
    }
    b.build().unwrap()
}

use common::train_quietly as run;

/// Every tensor of the run's latest checkpoint, as bits.
fn weights(dir: &Path) -> Vec<(String, Vec<u32>)> {
    let set = wac::nn::TensorSet::load(&dir.join("checkpoints/latest/model.safetensors")).unwrap();
    set.names()
        .map(|n| {
            let shape = set.shape(n).unwrap().to_vec();
            let v = set.get::<f32>(n, &shape).unwrap();
            (n.to_string(), v.iter().map(|x| x.to_bits()).collect())
        })
        .collect()
}

use common::without_wall_column;

/// Updates the loop makes: `per_round` at every global step g (after the step) with
/// g >= learning_starts and g a multiple of `every`.
fn expected_updates(steps: u64, learning_starts: u64, every: u64, per_round: u64) -> u64 {
    (1..=steps)
        .filter(|g| *g >= learning_starts && g % every == 0)
        .count() as u64
        * per_round
}

#[test]
fn fractional_schedules_make_exactly_the_updates_they_say() {
    for (every, per_round, want) in [(1, 1, 401), (3, 2, 268), (10, 1, 41), (7, 3, 171)] {
        let dir = tempfile::tempdir().unwrap();
        let c = tiny(
            "ddpg",
            600,
            &[
                &format!("train.update_every={every}"),
                &format!("train.updates_per_round={per_round}"),
                "train.batch_size=16",
            ],
        );
        let s = run(&c, dir.path()).summary;
        assert_eq!(expected_updates(600, 200, every, per_round), want);
        assert_eq!(
            s.updates, want,
            "update_every {every}, {per_round} per round"
        );
    }
}

#[test]
fn an_actor_delay_resumes_exactly() {
    let extra = [
        "train.actor_every=3",
        "train.update_every=2",
        "train.batch_size=16",
    ];
    let straight = tempfile::tempdir().unwrap();
    run(&tiny("wac", 900, &extra), straight.path());
    let split = tempfile::tempdir().unwrap();
    // 453 steps: 127 critic updates, so the resume starts between two actor steps.
    run(&tiny("wac", 453, &extra), split.path());
    train::train(
        &tiny("wac", 900, &extra),
        &TrainOptions {
            resume: Some(split.path().to_path_buf()),
            quiet: true,
            ..TrainOptions::default()
        },
    )
    .unwrap();
    assert_eq!(
        without_wall_column(&straight.path().join("episodes.csv")),
        without_wall_column(&split.path().join("episodes.csv"))
    );
    assert_eq!(weights(straight.path()), weights(split.path()));
    // The delay changes the run (it is not ignored).
    let plain = tempfile::tempdir().unwrap();
    run(
        &tiny("wac", 900, &["train.update_every=2", "train.batch_size=16"]),
        plain.path(),
    );
    assert_ne!(weights(straight.path()), weights(plain.path()));
}

/// `wac train` (the real binary) with `--threads` into `dir`.
fn train_bin(dir: &Path, threads: &str) {
    train_algo_bin(dir, "wac", threads, &[]);
}

/// `wac train --algo ALGO` (the real binary), 500 steps, with `--threads` and these `--set`s.
fn train_algo_bin(dir: &Path, algo: &str, threads: &str, extra: &[&str]) {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_wac"));
    cmd.args([
        "train",
        "--algo",
        algo,
        "--steps",
        "500",
        "-q",
        "--no-report",
    ])
    .args(["--threads", threads, "--out"])
    .arg(dir);
    for s in TINY.iter().chain(extra) {
        cmd.args(["--set", s]);
    }
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn one_thread_count_gives_the_same_weights_bit_for_bit() {
    let dirs: Vec<_> = (0..4).map(|_| tempfile::tempdir().unwrap()).collect();
    train_bin(dirs[0].path(), "2");
    train_bin(dirs[1].path(), "2");
    train_bin(dirs[2].path(), "1");
    // The library's default (one thread, no pool): what the determinism test of
    // tests/train.rs runs.
    run(&tiny("wac", 500, &[]), dirs[3].path());
    let w = weights(dirs[0].path());
    assert!(w.len() >= 6, "actor, critic, targets, optimisers");
    let episodes = without_wall_column(&dirs[0].path().join("episodes.csv"));
    assert_eq!(weights(dirs[1].path()), w, "--threads 2 again");
    assert_eq!(
        without_wall_column(&dirs[1].path().join("episodes.csv")),
        episodes,
        "--threads 2 again"
    );
    let one = weights(dirs[2].path());
    assert_eq!(weights(dirs[3].path()), one, "--threads 1 and the library");
    assert_eq!(
        without_wall_column(&dirs[3].path().join("episodes.csv")),
        without_wall_column(&dirs[2].path().join("episodes.csv")),
        "--threads 1 and the library"
    );
    // The batch of 128 splits in two: the gradients round otherwise than on one thread.
    assert_ne!(one, w, "--threads 2 against --threads 1");
}

/// TD3 (twin critics, smoothing noise from the learning stream, the actor delay) gives the
/// same weights run to run on two threads (its pool jobs split the batch of 128), and on one.
#[test]
fn td3_gives_the_same_weights_run_to_run() {
    let dirs: Vec<_> = (0..2).map(|_| tempfile::tempdir().unwrap()).collect();
    let dirs1: Vec<_> = (0..2).map(|_| tempfile::tempdir().unwrap()).collect();
    let delay = ["train.actor_every=2"];
    train_algo_bin(dirs[0].path(), "td3", "2", &delay);
    train_algo_bin(dirs[1].path(), "td3", "2", &delay);
    train_algo_bin(dirs1[0].path(), "td3", "1", &delay);
    train_algo_bin(dirs1[1].path(), "td3", "1", &delay);
    let w = weights(dirs[0].path());
    let names: Vec<&str> = w.iter().map(|(n, _)| n.as_str()).collect();
    assert!(
        names.iter().any(|n| n.starts_with("critic2_target.")),
        "the second critic's target is saved: {names:?}"
    );
    for (a, b, what) in [
        (&dirs[0], &dirs[1], "--threads 2"),
        (&dirs1[0], &dirs1[1], "--threads 1"),
    ] {
        assert_eq!(weights(a.path()), weights(b.path()), "{what} run to run");
        assert_eq!(
            without_wall_column(&a.path().join("learn.csv")),
            without_wall_column(&b.path().join("learn.csv")),
            "{what} run to run"
        );
    }
    assert_ne!(weights(dirs1[0].path()), w, "--threads 1 against 2");
}

/// `wac train --resume` without `--threads` continues on the run's own thread count (3 here,
/// not the machine's default), so it gives the straight run's weights; another count is said;
/// a checkpoint without a recorded count resumes on one thread.
#[test]
fn a_resume_keeps_the_runs_thread_count() {
    let (straight, split) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    train_steps_bin(straight.path(), 600, &["--threads", "3"]);
    train_steps_bin(split.path(), 300, &["--threads", "3"]);
    let out = train_steps_bin(split.path(), 600, &["--resume"]);
    assert!(!out.contains("note:"), "{out}");
    assert_eq!(weights(straight.path()), weights(split.path()));
    // Resumed on one thread: told, and (the batch of 128 no longer split) other weights.
    let other = tempfile::tempdir().unwrap();
    train_steps_bin(other.path(), 300, &["--threads", "3"]);
    let out = train_steps_bin(other.path(), 600, &["--threads", "1", "--resume"]);
    assert!(
        out.contains("was trained on 3 thread(s); on 1 it continues with other numbers"),
        "{out}"
    );
    assert_ne!(weights(straight.path()), weights(other.path()));
    // A checkpoint written before the count was recorded (0) resumes on one thread: every
    // count gave one thread's numbers then.
    let old = tempfile::tempdir().unwrap();
    train_steps_bin(old.path(), 300, &["--threads", "3"]);
    let ckpt = old.path().join("checkpoints/latest");
    let mut st = wac::run_folder::checkpoint::load_state(&ckpt).unwrap();
    assert_eq!(st.threads, 3, "the count is recorded");
    st.threads = 0;
    let text = wac::run_folder::checkpoint::state_text(&st).unwrap();
    std::fs::write(ckpt.join("state.json"), text).unwrap();
    train_steps_bin(old.path(), 600, &["--resume"]);
    let summary = std::fs::read_to_string(old.path().join("summary.json")).unwrap();
    assert!(summary.contains("\"threads\": 1,"), "{summary}");
}

/// `wac train --steps STEPS` with `args` then `dir`: a new WAC run of [`TINY`] into `dir`, or
/// with a last `--resume`, its resume; returns its stderr.
fn train_steps_bin(dir: &Path, steps: u64, args: &[&str]) -> String {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_wac"));
    cmd.args(["train", "--no-report", "--steps"])
        .arg(steps.to_string());
    // A resume takes the run's own config.toml.
    if args.last() != Some(&"--resume") {
        cmd.args(["--algo", "wac"]);
        for s in TINY {
            cmd.args(["--set", s]);
        }
    }
    cmd.args(args);
    if args.last() != Some(&"--resume") {
        cmd.arg("--out");
    }
    let out = cmd.arg(dir).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{err}");
    err
}

#[test]
fn threads_zero_is_refused_naming_the_flag() {
    let out = Command::new(env!("CARGO_BIN_EXE_wac"))
        .args(["train", "--threads", "0", "--steps", "10"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--threads"), "{err}");
}
