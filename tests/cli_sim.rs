//! `wac sim` through the real binary: PID flight, voltage replay from CSV against an RLSchool
//! recording, exact start states, and one-line errors for malformed input.

use std::path::PathBuf;
mod common;
use common::command as wac;

fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/fixtures/rlschool")
}

#[test]
fn help_lists_only_existing_commands() {
    let out = wac().arg("--help").output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("sim"), "{text}");
}

#[test]
fn pid_flight_writes_the_documented_csv() {
    let out = wac()
        .args(["sim", "--controller", "pid", "--seed", "3", "--steps", "50"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 52);
    let header: Vec<&str> = lines[0].split(',').collect();
    assert_eq!(&header[..4], ["step", "reward", "terminated", "truncated"]);
    assert_eq!(header[4], "b_v_x");
    assert_eq!(header[19], "z");
    assert_eq!(
        &header[20..],
        [
            "pos_x", "pos_y", "pos_z", "vel_x", "vel_y", "vel_z", "cmd0", "cmd1", "cmd2", "cmd3"
        ]
    );
    // Row 0 is the reset: no command yet (NaN in the cmd columns).
    let row0: Vec<f64> = lines[1].split(',').map(|x| x.parse().unwrap()).collect();
    assert!(row0[26..].iter().all(|u| u.is_nan()), "{}", lines[1]);
    // The PID's commands are in the rows after it, within the airframe's range.
    let row1: Vec<f64> = lines[2].split(',').map(|x| x.parse().unwrap()).collect();
    assert!(
        row1[26..].iter().all(|u| (0.1..=15.0).contains(u)),
        "{row1:?}"
    );
    assert_eq!(row0[0], 0.0);
    assert_eq!(row0[1], 0.0);
    assert_eq!(row0[19], 5.0, "height channel starts at 5 m");
    // Same seed, same output.
    let again = wac()
        .args(["sim", "--controller", "pid", "--seed", "3", "--steps", "50"])
        .output()
        .unwrap();
    assert_eq!(again.stdout, text.as_bytes());
}

#[test]
fn replay_matches_an_rlschool_recording() {
    let f: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(fixtures().join("walk_a.json")).unwrap())
            .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("volts.csv");
    let mut text = String::from("m0,m1,m2,m3\n");
    for a in f["actions"].as_array().unwrap() {
        let a: Vec<String> = a
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.to_string())
            .collect();
        text.push_str(&a.join(","));
        text.push('\n');
    }
    std::fs::write(&csv, text).unwrap();
    let v: Vec<String> = f["init_velocity_world"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.to_string())
        .collect();
    let w: Vec<String> = f["init_angular_velocity_body"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.to_string())
        .collect();
    let out_csv = dir.path().join("out.csv");
    let out = wac()
        .arg("sim")
        .arg("--actions")
        .arg(&csv)
        .arg(format!("--init-velocity={}", v.join(",")))
        .arg(format!("--init-rates={}", w.join(",")))
        .arg("--out")
        .arg(&out_csv)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&out_csv).unwrap();
    let rows: Vec<Vec<f64>> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    let n = f["actions"].as_array().unwrap().len();
    assert_eq!(rows.len(), n + 1);
    for k in 0..n {
        let obs = f["obs"][k].as_array().unwrap();
        for i in 0..16 {
            let want = obs[i].as_f64().unwrap();
            assert!((rows[k + 1][4 + i] - want).abs() < 1e-3);
        }
        let pos = f["world_position"][k].as_array().unwrap();
        for i in 0..3 {
            assert!((rows[k + 1][20 + i] - pos[i].as_f64().unwrap()).abs() < 1e-3);
        }
        let done = f["done"][k].as_bool().unwrap();
        assert_eq!(rows[k + 1][2] == 1.0 || rows[k + 1][3] == 1.0, done);
    }
}

#[test]
fn malformed_input_gets_a_one_line_error() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("bad.csv");
    std::fs::write(&csv, "5,5,5,5\n5,5,x,5\n").unwrap();
    let out = wac()
        .arg("sim")
        .arg("--actions")
        .arg(&csv)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("bad.csv:2: column 3"), "{err}");

    let out = wac()
        .args(["sim", "--controller", "pid", "--set", "airframe.mass=-2"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("airframe.mass = -2"), "{err}");

    let out = wac()
        .args(["sim", "--controller", "pid", "--init-velocity", "1,2"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));

    let out = wac()
        .arg("sim")
        .arg("--actions")
        .arg(dir.path().join("missing.csv"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("missing.csv"));
}

#[test]
fn sim_says_on_stderr_when_it_stops_early_or_clips() {
    let out = wac()
        .args(["sim", "--controller", "pid", "--steps", "5000"])
        .output()
        .unwrap();
    assert!(out.status.success());
    assert_eq!(String::from_utf8_lossy(&out.stdout).lines().count(), 1002);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("wac sim: stopped at the episode limit, step 1000 of the 5000 asked for"),
        "{err}"
    );

    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("neg.csv");
    std::fs::write(&csv, "m0,m1,m2,m3\n-5,7,7,7\n7,7,7,7\n").unwrap();
    let out = wac()
        .arg("sim")
        .arg("--actions")
        .arg(&csv)
        .output()
        .unwrap();
    assert!(out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("1 of 2 steps had motor commands outside [0.1, 15] V; they were clipped"),
        "{err}"
    );
    for (name, body) in [
        ("empty.csv", ""),
        ("header.csv", "m0,m1,m2,m3\n"),
        ("semi.csv", "5;5;5;5\n"),
    ] {
        let csv = dir.path().join(name);
        std::fs::write(&csv, body).unwrap();
        let out = wac()
            .arg("sim")
            .arg("--actions")
            .arg(&csv)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{name}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(err.lines().count(), 1, "{name}: {err}");
        assert!(err.contains(name), "{err}");
        assert!(out.stdout.is_empty(), "{name}: no CSV for a refused file");
    }
}
