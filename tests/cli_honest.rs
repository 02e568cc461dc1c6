//! Regression tests of issue 14, "said wrong, or not said": every message names what exists
//! and what happened, through the library and the binary.

use std::path::PathBuf;

use wac::config::{Config, ConfigBuilder};
use wac::train::{self, TrainOptions};

mod common;
use common::{text, wac};

fn config(sets: &[&str]) -> Config {
    let mut b = ConfigBuilder::new();
    for s in sets {
        b.set(s).unwrap();
    }
    b.build().unwrap()
}

#[test]
fn divergence_before_the_first_checkpoint_names_no_missing_folder() {
    let dir = tempfile::tempdir().unwrap();
    // Rewards scaled beyond the float range make the first TD targets infinite, long before
    // the first checkpoint at eval_every.
    let c = config(&[
        "train.algo=ddpg",
        "train.steps=20000",
        "train.learning_starts=150",
        "train.batch_size=16",
        "train.buffer_capacity=5000",
        "train.eval_every=20000",
        "train.reward_scale=1e38",
    ]);
    let e = train::train(
        &c,
        &TrainOptions {
            out: Some(dir.path().to_path_buf()),
            quiet: true,
            ..TrainOptions::default()
        },
    )
    .unwrap_err()
    .to_string();
    assert!(e.starts_with("diverged: "), "{e}");
    assert!(!dir.path().join("checkpoints/latest").exists());
    assert!(
        !e.contains("checkpoints/latest") && e.contains("no checkpoint was saved before it"),
        "{e}"
    );
}

#[test]
fn demo_without_a_flight_reports_no_success_and_fails() {
    // A link delay of 1000 s: no POSE reaches wac fly in time, so ENGAGE is refused and the
    // vehicle's own flight controller holds it. That is no hover of the policy.
    let o = wac(&[
        "demo",
        "--set",
        "sitl.delay_ms=1e6",
        "--pace",
        "4",
        "--duration",
        "1",
        "--engage-after",
        "0.6",
    ]);
    let t = text(&o);
    assert_eq!(o.status.code(), Some(1), "{t}");
    assert!(!t.contains("hover success: yes"), "{t}");
    assert!(
        t.contains("hover success: no, never engaged") && t.contains("the policy never flew"),
        "{t}"
    );
    // A delay beyond any flight is refused before anything starts (it used to mean none).
    let o = wac(&["demo", "--set", "sitl.delay_ms=1e20"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        text(&o).contains("sitl.delay_ms = 1e20: must be in [0, 3600000] ms"),
        "{}",
        text(&o)
    );
}

#[test]
fn the_default_demo_pushes_the_vehicle_and_the_report_shows_the_recovery() {
    let o = wac(&[
        "demo",
        "--pace",
        "2",
        "--duration",
        "5",
        "--engage-after",
        "0.6",
    ]);
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    assert!(
        t.contains("a push of [2.0, 0.0, 0.0] N (NED) for 0.5 s"),
        "{t}"
    );
    let row = |name: &str| {
        t.lines()
            .find(|l| l.trim_start().starts_with(name))
            .unwrap_or_else(|| panic!("no row {name}: {t}"))
            .to_string()
    };
    assert!(row("gust").contains("recovered"), "{t}");
    // The push moved it: the largest x offset is not zero.
    let x = row("x offset");
    let max: f64 = x.rsplit('/').next().unwrap().trim().parse().unwrap();
    assert!(max > 0.01, "{x}");
    // --no-push: the PID holds the hover point, no gust.
    let o = wac(&[
        "demo",
        "--pace",
        "2",
        "--duration",
        "5",
        "--engage-after",
        "0.6",
        "--no-push",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(!text(&o).contains("gust"), "{}", text(&o));
}

/// A tiny trained run folder in `dir/run` (a few hundred steps: a checkpoint, not a pilot).
fn tiny_run(dir: &std::path::Path) -> PathBuf {
    let run = dir.join("run");
    let o = wac(&[
        "train",
        "--algo",
        "ddpg",
        "--steps",
        "300",
        "-q",
        "--no-report",
        "--out",
        run.to_str().unwrap(),
        "--set",
        "train.learning_starts=100",
        "--set",
        "train.batch_size=16",
        "--set",
        "train.eval_every=300",
        "--set",
        "train.eval_episodes=1",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    run
}

#[test]
fn a_weights_file_of_any_name_loads_and_eval_names_the_keys_it_ignores() {
    let dir = tempfile::tempdir().unwrap();
    let run = tiny_run(dir.path());
    let file = dir.path().join("x.safetensors");
    std::fs::copy(run.join("checkpoints/latest/model.safetensors"), &file).unwrap();
    let o = wac(&[
        "eval",
        file.to_str().unwrap(),
        "--episodes",
        "1",
        "--steps",
        "300",
    ]);
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    assert!(!t.contains("model.safetensors"), "{t}");
    assert!(!t.contains("ignored"), "nothing was set: {t}");
    // wac fly loads it the same way (PolicyArgs::load).
    let config = ConfigBuilder::new().build().unwrap();
    assert!(wac::run_folder::checkpoint::load_policy_for(&file, &config).is_ok());
    // Keys that shape the network or the action map cannot apply to a trained policy.
    let o = wac(&[
        "eval",
        run.to_str().unwrap(),
        "--episodes",
        "1",
        "--steps",
        "300",
        "--set",
        "network.activation=relu",
        "--set",
        "task.action_map=parl",
    ]);
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    let note: Vec<&str> = t.lines().filter(|l| l.contains("ignored")).collect();
    assert_eq!(note.len(), 1, "{t}");
    assert!(
        note[0].contains("network.activation, task.action_map ignored"),
        "{t}"
    );
}

#[test]
fn eval_refuses_more_steps_than_it_can_keep() {
    let o = wac(&["eval", "--pid", "--steps", "100000000"]);
    let t = text(&o);
    assert_eq!(o.status.code(), Some(2), "{t}");
    assert!(
        t.contains("over its 1 GiB limit") && t.lines().count() == 1,
        "{t}"
    );
}

#[test]
fn a_truncated_or_damaged_flight_log_gets_a_warning_and_random_bytes_a_clear_message() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let o = wac(&[
        "demo",
        "--pace",
        "4",
        "--duration",
        "2",
        "--engage-after",
        "0.6",
        "--out",
        out.to_str().unwrap(),
    ]);
    // Only the log matters here: whether the ENGAGE made it (on a loaded machine the flight
    // loop can miss its POSE deadline) does not change what a damaged file must say.
    assert!(out.join("sitl.mcap").is_file(), "{}", text(&o));
    let report = |p: &std::path::Path| {
        let o = wac(&[
            "report",
            p.to_str().unwrap(),
            "--set",
            "sitl.report_duration_s=2",
        ]);
        (o.status.code(), text(&o))
    };
    let whole = std::fs::read(out.join("sitl.mcap")).unwrap();
    let (code, t) = report(&out.join("sitl.mcap"));
    assert_eq!(code, Some(0), "{t}");
    assert!(!t.contains("truncated") && !t.contains("damaged"), "{t}");

    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &whole[..whole.len() / 2]).unwrap();
    let (code, t) = report(&cut);
    assert_eq!(code, Some(0), "{t}");
    assert!(t.contains("warning: the log is truncated"), "{t}");

    // Flip bits in the middle of the file: records fail their checks or their JSON.
    let mut flipped = whole.clone();
    let mid = flipped.len() / 2;
    for b in &mut flipped[mid..mid + 64] {
        *b ^= 0x10;
    }
    let bad = dir.path().join("flipped.mcap");
    std::fs::write(&bad, &flipped).unwrap();
    let (_, t) = report(&bad);
    assert!(
        t.contains("warning: the log is truncated") || t.contains("damaged and were skipped"),
        "{t}"
    );

    let junk = dir.path().join("junk.mcap");
    std::fs::write(&junk, [0x5au8; 4096]).unwrap();
    let (code, t) = report(&junk);
    assert_eq!(code, Some(2), "{t}");
    assert!(t.contains("junk.mcap: not an MCAP file"), "{t}");
    assert!(!t.contains("not a run folder"), "{t}");
}
