//! One run folder, one process: while `wac train` writes a run folder, a second `wac train`
//! into it (a new run, or `--resume`) is refused with one line naming the holder's pid, and
//! the first run's files are untouched; once the holder is gone (even by SIGKILL) the folder
//! can be resumed.

mod common;

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn train(extra: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_wac"));
    c.args(["train", "-q", "--no-report"]);
    c.args(extra);
    // A resume takes the run's own config.toml.
    let sets = [
        "train.learning_starts=100",
        "train.batch_size=16",
        "train.eval_every=100",
        "train.eval_episodes=1",
    ];
    for s in sets.iter().filter(|_| !extra.contains(&"--resume")) {
        c.args(["--set", s]);
    }
    c.stdout(Stdio::piped()).stderr(Stdio::piped());
    c
}

fn wait_for(path: &Path, child: &mut Child) {
    let t0 = Instant::now();
    while !path.is_file() {
        assert!(child.try_wait().unwrap().is_none(), "the run ended early");
        assert!(t0.elapsed() < Duration::from_secs(120), "never appeared");
        std::thread::sleep(Duration::from_millis(10));
    }
}

#[test]
fn a_second_process_is_refused_naming_the_holder_and_the_lock_dies_with_it() {
    let root = tempfile::tempdir().unwrap();
    let dir = root.path().join("same");
    let d = dir.to_str().unwrap();
    let mut first = train(&["--steps", "100000000", "--out", d])
        .spawn()
        .unwrap();
    wait_for(&dir.join("checkpoints/latest/state.json"), &mut first);
    let pid = first.id();
    let config_before = std::fs::read_to_string(dir.join("config.toml")).unwrap();

    for args in [
        vec!["--steps", "20000", "--seed", "1", "--out", d],
        vec!["--steps", "20000", "--resume", d],
    ] {
        let out = train(&args).output().unwrap();
        let text = common::text(&out);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {text}");
        assert_eq!(text.trim().lines().count(), 1, "one line: {text}");
        assert!(
            text.contains(&format!("in use by process {pid}")),
            "{args:?}: {text}"
        );
    }
    assert!(first.try_wait().unwrap().is_none(), "the first run goes on");
    assert_eq!(
        std::fs::read_to_string(dir.join("config.toml")).unwrap(),
        config_before,
        "the second process wrote nothing"
    );

    // SIGKILL: the kernel drops the lock with the process; the folder resumes.
    first.kill().unwrap();
    first.wait().unwrap();
    let out = train(&["--resume", d, "--steps", "1"]).output().unwrap();
    assert!(out.status.success(), "{}", common::text(&out));
}
