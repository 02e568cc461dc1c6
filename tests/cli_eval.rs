//! `wac eval` through the binary: arguments, exit codes, output files.

mod common;
use common::{ok, wac};

#[test]
fn eval_flies_the_pid_and_writes_the_report() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("rep");
    let o = wac(&[
        "eval",
        "--pid",
        "--episodes",
        "2",
        "--steps",
        "400",
        "--seed",
        "3",
        "--scenario",
        "impulse",
        "--out",
        out.to_str().unwrap(),
    ]);
    let stdout = ok(&o);
    assert!(
        stdout.contains("scenario impulse, 2 episodes x 400 steps"),
        "{stdout}"
    );
    assert!(
        stdout
            .lines()
            .any(|l| l.starts_with("crashes") && l.ends_with("0/2")),
        "{stdout}"
    );
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(json["scenario"], "impulse");
    assert_eq!(json["options"]["episodes"], 2);
    assert_eq!(json["options"]["seed"], 3);
    assert_eq!(json["models"][0]["name"], "pid");
    assert_eq!(json["models"][0]["episodes"][0]["steps"], 400);
    for f in [
        "report.md",
        "eval.mcap",
        "figures/trajectory.svg",
        "figures/disturbance.svg",
    ] {
        assert!(out.join(f).is_file(), "{f}");
    }
}

#[test]
fn eval_errors_are_one_line_with_the_right_exit_code() {
    let cases: [(&[&str], &str, i32); 4] = [
        (&["eval", "--pid", "runs/x"], "runs/x: not a checkpoint", 1),
        (&["eval"], "give MODEL paths or --pid", 2),
        (&["eval", "--pid", "--steps", "100"], "--steps 100", 2),
        (
            &["eval", "--pid", "--set", "eval.gust.rise=9"],
            "eval.gust.rise = 9",
            2,
        ),
    ];
    for (args, want, code) in cases {
        let o = wac(args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(code), "{args:?}: {err}");
        assert!(
            err.starts_with("wac: error: ") && err.contains(want),
            "{args:?}: {err}"
        );
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    }
    let o = wac(&["eval", "--pid", "--scenario", "storm"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("unknown scenario `storm`"));
}
