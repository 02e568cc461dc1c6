//! Replays every RLSchool recording in `WAC_RLSCHOOL_FIXTURES` (default
//! `../shared/fixtures/rlschool`) through the hover task and checks loose parity
//! (docs/model.md §11): every observation value within 1e-4 of RLSchool's over
//! the first 100 steps and within 1e-3 over the whole trajectory, rewards within 1e-3, the
//! episode ending on the same step. New recordings dropped into the folder are picked up.

use std::path::PathBuf;

use serde_json::Value;
use wac::config::Config;
use wac::sim::V3;
use wac::task::{HoverTask, OBS_NAMES};

fn fixture_dir() -> PathBuf {
    match std::env::var_os("WAC_RLSCHOOL_FIXTURES") {
        Some(d) => PathBuf::from(d),
        None => PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/fixtures/rlschool"),
    }
}

fn vec_f64(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect()
}

fn v3(v: &Value) -> V3 {
    let a = vec_f64(v);
    V3::new(a[0], a[1], a[2])
}

#[test]
fn every_recording_matches_rlschool() {
    let dir = fixture_dir();
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("fixture folder {}: {e}", dir.display()))
        .map(|e| e.expect("dir entry").path())
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    files.sort();
    assert!(!files.is_empty(), "no recordings in {}", dir.display());
    let config = Config::embedded();
    let mut report = Vec::new();
    for path in &files {
        let text = std::fs::read_to_string(path).expect("read fixture");
        let f: Value = serde_json::from_str(&text).expect("fixture JSON");
        let names: Vec<&str> = f["obs_names"]
            .as_array()
            .expect("obs_names")
            .iter()
            .map(|x| x.as_str().expect("name"))
            .collect();
        assert_eq!(names, OBS_NAMES, "{}: observation order", path.display());

        let mut task = HoverTask::new(&config);
        let obs0 = task.reset_with(
            v3(&f["init_velocity_world"]),
            v3(&f["init_angular_velocity_body"]),
        );
        for (a, b) in obs0.iter().zip(vec_f64(&f["obs0"])) {
            assert!(
                (a - b).abs() < 1e-6,
                "{}: reset observation",
                path.display()
            );
        }
        let actions = f["actions"].as_array().expect("actions");
        let (mut err100, mut err_all, mut err_r, mut err_pos) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        let n = actions.len();
        for k in 0..n {
            let a = vec_f64(&actions[k]);
            let step = task.step(&[a[0], a[1], a[2], a[3]]).expect("finite action");
            let want = vec_f64(&f["obs"][k]);
            for (i, (x, y)) in step.obs.iter().zip(&want).enumerate() {
                let e = (x - y).abs();
                if k < 100 {
                    assert!(
                        e < 1e-4,
                        "{}: step {} {}: {x} vs {y}",
                        path.display(),
                        k + 1,
                        OBS_NAMES[i]
                    );
                    err100 = err100.max(e);
                }
                assert!(
                    e < 1e-3,
                    "{}: step {} {}: {x} vs {y}",
                    path.display(),
                    k + 1,
                    OBS_NAMES[i]
                );
                err_all = err_all.max(e);
            }
            let r = f["reward"][k].as_f64().expect("reward");
            assert!(
                (step.reward - r).abs() < 1e-3,
                "{}: step {} reward {} vs {r}",
                path.display(),
                k + 1,
                step.reward
            );
            err_r = err_r.max((step.reward - r).abs());
            let pos = v3(&f["world_position"][k]);
            err_pos = err_pos.max((task.quad.state.p - pos).abs().max());
            let done = f["done"][k].as_bool().expect("done");
            assert_eq!(
                step.done(),
                done,
                "{}: episode end at step {}",
                path.display(),
                k + 1
            );
            if done {
                assert_eq!(
                    k + 1,
                    n,
                    "{}: recording continues after done",
                    path.display()
                );
            }
        }
        report.push(format!(
            "{}: {n} steps, max |obs err| {err100:.2e} (first 100) {err_all:.2e} (all), reward {err_r:.2e}, position {err_pos:.2e}",
            path.file_name().unwrap_or_default().to_string_lossy()
        ));
    }
    for line in report {
        println!("{line}");
    }
}
