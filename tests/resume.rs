//! A run that was stopped, however it was stopped, resumes into the very run that was not:
//! SIGKILL (and SIGTERM, SIGINT) at random instants of short runs, then `--resume`, compared
//! with the uninterrupted run (episodes, evaluations and learn.csv row for row, weights bit for
//! bit); a disk that fills up at every kind of write (the `WAC_FAIL_WRITES_AFTER` fail point)
//! leaves no leftovers and resumes the same way; an edited `state.json` is refused with a
//! one-line reason.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// A tiny run: 1,200 steps (a learn.csv row at 1,000, after the resumes), a checkpoint every
/// 100, a ring of 300 transitions (so segments wrap over and are pruned), one evaluation
/// episode.
const STEPS: &str = "1200";
const SETS: [&str; 10] = [
    "train.learning_starts=150",
    "train.batch_size=32",
    "train.buffer_capacity=300",
    "train.eval_every=100",
    "train.eval_episodes=1",
    "wac.withdraw_step=500",
    "wac.bc_weight=0.5",
    "wac.finetune=true",
    "observation.layout=rlschool", // the gain net's fine-tuning reads 16 values only
    "train.algo=wac",
];

fn train_cmd(dir: &Path, resume: bool) -> Command {
    train_to(dir, resume, STEPS)
}

fn train_to(dir: &Path, resume: bool, steps: &str) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_wac"));
    c.args(["train", "-q", "--no-report", "--steps", steps]);
    c.arg(if resume { "--resume" } else { "--out" }).arg(dir);
    // A resume takes the run's own config.toml.
    for s in SETS.iter().filter(|_| !resume) {
        c.args(["--set", s]);
    }
    c.stdout(Stdio::piped()).stderr(Stdio::piped());
    c
}

fn output(c: &mut Command) -> Output {
    c.output().expect("the wac binary runs")
}

/// The file's lines without their last column (wall-clock time, which no seed can fix).
fn without_wall(path: &Path) -> Vec<String> {
    std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .lines()
        .map(|l| l.rsplit_once(',').map_or(l, |(a, _)| a).to_string())
        .collect()
}

/// Every tensor of the two checkpoint folders, bit for bit.
fn same_tensors(a: &Path, b: &Path) -> bool {
    let load = |d: &Path| wac::nn::TensorSet::load(&d.join("model.safetensors")).unwrap();
    let (x, y) = (load(a), load(b));
    let names: Vec<&str> = x.names().collect();
    names == y.names().collect::<Vec<_>>()
        && names.iter().all(|n| {
            let shape = x.shape(n).unwrap().to_vec();
            let p = x.get::<f32>(n, &shape).unwrap();
            let q = y.get::<f32>(n, &shape).unwrap();
            p.len() == q.len() && p.iter().zip(&q).all(|(u, v)| u.to_bits() == v.to_bits())
        })
}

/// The run in `got` is the run in `want`: same episodes, evaluations, learn.csv, weights.
fn assert_same_run(want: &Path, got: &Path, what: &str) {
    for f in ["episodes.csv", "evals.csv"] {
        assert_eq!(
            without_wall(&want.join(f)),
            without_wall(&got.join(f)),
            "{what}: {f}"
        );
    }
    let read = |d: &Path| std::fs::read_to_string(d.join("learn.csv")).unwrap();
    assert_eq!(read(want), read(got), "{what}: learn.csv byte for byte");
    for ckpt in ["checkpoints/latest", "checkpoints/best"] {
        assert!(
            same_tensors(&want.join(ckpt), &got.join(ckpt)),
            "{what}: {ckpt} bit for bit"
        );
    }
    let summary = |d: &Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(d.join("summary.json")).unwrap()).unwrap()
    };
    let (a, b) = (summary(want), summary(got));
    for k in [
        "steps",
        "episodes",
        "crashes",
        "updates",
        "evaluations",
        "best",
    ] {
        assert_eq!(a[k], b[k], "{what}: summary {k}");
    }
}

/// Every file and folder under `dir` a crash or a failure may have left behind.
fn leftovers(dir: &Path) -> Vec<PathBuf> {
    let mut found = Vec::new();
    let mut todo = vec![dir.to_path_buf()];
    while let Some(d) = todo.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if name.contains(".new") || name.contains(".old") || name.contains(".tmp") {
                found.push(e.path());
            }
            if name == "COMMIT" {
                found.push(e.path());
            }
            if e.file_type().unwrap().is_dir() {
                todo.push(e.path());
            }
        }
    }
    found
}

/// The uninterrupted run, and how long it took.
fn straight(root: &Path) -> (PathBuf, Duration) {
    let dir = root.join("straight");
    let t0 = Instant::now();
    let out = output(&mut train_cmd(&dir, false));
    assert!(out.status.success(), "{}", common::text(&out));
    (dir, t0.elapsed())
}

/// A small deterministic generator for the kill instants (xorshift).
struct Draw(u64);
impl Draw {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Resume `dir` to the end of the run.
fn resume_to_end(dir: &Path, what: &str) {
    let out = output(&mut train_cmd(dir, true));
    let text = common::text(&out);
    assert!(out.status.success(), "{what}: resume failed: {text}");
}

#[test]
fn sigkill_at_random_instants_then_resume_gives_the_uninterrupted_run() {
    let root = tempfile::tempdir().unwrap();
    let (want, took) = straight(root.path());
    let mut draw = Draw(0x9e37_79b9_7f4a_7c15);
    // Signals: mostly SIGKILL (nothing runs after it), also SIGTERM and SIGINT (a checkpoint
    // at the interrupt), and once a kill of the resumed run too.
    let signals = ["KILL", "KILL", "TERM", "KILL", "INT", "KILL", "KILL"];
    let mut resumed = 0;
    for (i, sig) in signals.iter().enumerate() {
        let dir = root.path().join(format!("k{i}"));
        let mut child = train_cmd(&dir, false).spawn().unwrap();
        // Once the run has started, at a random instant of its expected duration.
        let t0 = Instant::now();
        while !dir.join("episodes.csv").is_file() && t0.elapsed() < Duration::from_secs(60) {
            std::thread::sleep(Duration::from_millis(5));
        }
        std::thread::sleep(took.mul_f64(0.9 * draw.next()));
        let pid = child.id().to_string();
        Command::new("kill")
            .args([&format!("-{sig}"), &pid])
            .status()
            .unwrap();
        let status = child.wait().unwrap();
        if status.success() {
            // It finished before the signal: nothing to resume, and it is the same run.
            assert_same_run(&want, &dir, &format!("run {i} (not stopped)"));
            continue;
        }
        assert!(
            leftovers(&dir).is_empty() || *sig == "KILL",
            "{sig}: {:?}",
            leftovers(&dir)
        );
        if !dir.join("checkpoints/latest/state.json").is_file() {
            // Stopped before its first checkpoint: said so, and a fresh start is allowed.
            let out = output(&mut train_cmd(&dir, true));
            let text = common::text(&out);
            assert!(!out.status.success());
            assert!(text.contains("no checkpoint to resume from"), "{text}");
            let out = output(&mut train_cmd(&dir, false));
            assert!(out.status.success(), "{}", common::text(&out));
            assert_same_run(&want, &dir, &format!("run {i} (restarted)"));
            continue;
        }
        if i == 3 {
            // Kill the resumed run as well, soon after it starts.
            let mut again = train_cmd(&dir, true).spawn().unwrap();
            std::thread::sleep(took.mul_f64(0.3 * draw.next()));
            let _ = again.kill();
            let _ = again.wait();
        }
        resume_to_end(&dir, &format!("run {i} ({sig})"));
        assert!(leftovers(&dir).is_empty(), "{:?}", leftovers(&dir));
        assert_same_run(&want, &dir, &format!("run {i} ({sig})"));
        resumed += 1;
    }
    assert!(resumed >= 3, "only {resumed} runs were stopped mid-way");
}

#[test]
fn a_disk_that_fills_up_leaves_no_leftovers_and_the_run_resumes() {
    let root = tempfile::tempdir().unwrap();
    let (want, _) = straight(root.path());
    // The Nth write fails and every later one, as on a full disk: early (config, headers),
    // in the rows, and inside checkpoint commits (segments, staged folders, the marker).
    let mut draw = Draw(0x2545_f491_4f6c_dd1d);
    let mut points: Vec<u64> = vec![0, 3, 9, 17];
    points.extend((0..6).map(|_| 20 + (draw.next() * 180.0) as u64));
    let mut failed = 0;
    for n in points {
        let dir = root.path().join(format!("full{n}"));
        let out = output(train_cmd(&dir, false).env("WAC_FAIL_WRITES_AFTER", n.to_string()));
        let text = common::text(&out);
        if out.status.success() {
            // The run needed fewer writes than that.
            assert_same_run(&want, &dir, &format!("no failure at write {n}"));
            continue;
        }
        failed += 1;
        assert!(
            text.contains("No space left on device"),
            "write {n}: {text}"
        );
        assert_eq!(text.trim().lines().count(), 1, "one line: {text}");
        assert!(
            leftovers(&dir).is_empty(),
            "write {n}: {:?}",
            leftovers(&dir)
        );
        if dir.join("checkpoints/latest/state.json").is_file() {
            resume_to_end(&dir, &format!("write {n}"));
        } else {
            let out = output(&mut train_cmd(&dir, false));
            assert!(out.status.success(), "write {n}: {}", common::text(&out));
        }
        assert_same_run(&want, &dir, &format!("full disk at write {n}"));
    }
    assert!(failed >= 7, "only {failed} runs met the full disk");
}

#[test]
fn leftovers_of_an_interrupted_commit_are_cleaned_and_a_marked_commit_finished() {
    let root = tempfile::tempdir().unwrap();
    let (want, _) = straight(root.path());
    // A run stopped at step 400 (its own end), then the pieces a crash in the next commit
    // would leave: an unmarked staged folder, a temporary, an uncommitted segment.
    let dir = root.path().join("r");
    assert!(output(&mut train_to(&dir, false, "400")).status.success());
    let ck = dir.join("checkpoints");
    std::fs::create_dir_all(ck.join(".latest.new")).unwrap();
    std::fs::write(ck.join(".latest.new/state.json"), "{").unwrap();
    std::fs::create_dir_all(ck.join(".best.new12345")).unwrap();
    std::fs::write(dir.join("episodes.csv.tmp4242"), "x").unwrap();
    std::fs::write(ck.join("replay/000000000400-000000000500.safetensors"), "x").unwrap();
    resume_to_end(&dir, "unmarked leftovers");
    assert!(leftovers(&dir).is_empty(), "{:?}", leftovers(&dir));
    assert_same_run(&want, &dir, "after cleaning leftovers");

    // A crash after the commit point, between putting `best` and `latest` in place: the
    // marker is there, `latest` moved aside and the new one still staged. The next start
    // finishes the commit: best and latest agree.
    let dir = root.path().join("m");
    assert!(output(&mut train_to(&dir, false, "400")).status.success());
    let ck = dir.join("checkpoints");
    copy_dir(&ck.join("latest"), &ck.join(".latest.new"));
    std::fs::rename(ck.join("latest"), ck.join(".latest.old")).unwrap();
    std::fs::write(ck.join("COMMIT"), "400\n").unwrap();
    resume_to_end(&dir, "marked commit");
    assert!(leftovers(&dir).is_empty(), "{:?}", leftovers(&dir));
    assert_same_run(&want, &dir, "after finishing a marked commit");
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap().flatten() {
        std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
    }
}

/// `state.json` of `dir`'s latest checkpoint, edited by `edit` (on the parsed state) and
/// written back with a valid checksum (a careful editor), or as raw text (`raw`).
fn edit_state(dir: &Path, edit: impl FnOnce(&mut wac::run_folder::checkpoint::TrainState)) {
    use wac::run_folder::checkpoint;
    let ckpt = dir.join("checkpoints/latest");
    let mut st = checkpoint::load_state(&ckpt).unwrap();
    edit(&mut st);
    let text = checkpoint::state_text(&st).unwrap();
    std::fs::write(ckpt.join("state.json"), text).unwrap();
}

#[test]
fn an_edited_state_json_is_refused_with_a_one_line_reason() {
    let root = tempfile::tempdir().unwrap();
    let dir = root.path().join("r");
    assert!(output(&mut train_to(&dir, false, "200")).status.success());
    let path = dir.join("checkpoints/latest/state.json");
    let original = std::fs::read_to_string(&path).unwrap();
    let refused = |why: &str| {
        let out = output(&mut train_to(&dir, true, "300"));
        let text = common::text(&out);
        assert!(!out.status.success(), "{why}: {text}");
        assert_eq!(text.trim().lines().count(), 1, "{why}: one line: {text}");
        assert!(text.contains("state.json"), "{why}: {text}");
        assert!(text.contains(why), "{why}: {text}");
        std::fs::write(&path, &original).unwrap();
    };
    // Edited by hand: the checksum no longer matches.
    std::fs::write(
        &path,
        original.replacen("\"episodes\": ", "\"episodes\": 1", 1),
    )
    .unwrap();
    refused("does not match the contents");
    std::fs::write(&path, original.replacen("\"checksum\"", "\"sum\"", 1)).unwrap();
    refused("no checksum");
    // Edited with the checksum recomputed: the ranges still catch it.
    edit_state(&dir, |s| s.algo = "bogus".into());
    refused("algo = \"bogus\" but the weights are of `wac`");
    edit_state(&dir, |s| s.algo = "ddpg".into());
    refused("algo = \"ddpg\" but the weights are of `wac`");
    edit_state(&dir, |s| s.episodes = u64::MAX);
    refused("episodes = 18446744073709551615 exceeds 200");
    edit_state(&dir, |s| s.global_step = u64::MAX);
    refused("global_step = 18446744073709551615 but the weights were saved at step 200");
    edit_state(&dir, |s| s.crashes = s.episodes + 1);
    refused("crashes =");
    edit_state(&dir, |s| s.wall_seconds = -1.0);
    refused("wall_seconds = -1 is not a finite time");
    edit_state(&dir, |s| s.replay_logged = 10_000);
    refused("replay_logged = 10000 exceeds");
    edit_state(&dir, |s| s.seed = 7);
    refused("seed = 7 but the run's configuration has train.seed = 0");
    edit_state(&dir, |s| {
        if let Some(e) = s.episode.as_mut() {
            e.obs.pop();
        }
    });
    refused("the episode in progress");
    // The original still resumes.
    let out = output(&mut train_to(&dir, true, "300"));
    assert!(out.status.success(), "{}", common::text(&out));
    // So does a checkpoint of an older wac, without the motor delay line, of this airframe
    // without a delay: there is nothing in the line to restore.
    edit_state(&dir, |s| {
        if let Some(e) = s.episode.as_mut() {
            e.sim.motor_delay = None;
        }
    });
    let text = std::fs::read_to_string(dir.join("checkpoints/latest/state.json")).unwrap();
    assert!(!text.contains("motor_delay"), "as an older wac wrote it");
    let out = output(&mut train_to(&dir, true, "400"));
    assert!(out.status.success(), "{}", common::text(&out));
}

/// A tmpfs of `size` mounted at a fresh folder, unmounted when dropped; `None` where this
/// process may not mount (not root, or no mount permission in the container).
struct Tmpfs(PathBuf);
impl Tmpfs {
    fn mount(at: PathBuf, size: &str) -> Option<Tmpfs> {
        std::fs::create_dir_all(&at).ok()?;
        let ok = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(&at)
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        ok.then_some(Tmpfs(at))
    }
    fn resize(&self, size: &str) {
        let s = Command::new("mount")
            .args(["-o", &format!("remount,size={size}")])
            .arg(&self.0)
            .status()
            .unwrap();
        assert!(s.success());
    }
}
impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

#[test]
fn a_full_tmpfs_leaves_no_leftovers_and_the_run_resumes_once_there_is_room() {
    let root = tempfile::tempdir().unwrap();
    // Room for one committed checkpoint pair (two ~360 KB models) and its staged copies, not
    // for the staged pair of the next commit beside the committed one.
    let Some(fs) = Tmpfs::mount(root.path().join("mnt"), "1200k") else {
        eprintln!("cannot mount a tmpfs here: the injected-failure test covers a full disk");
        return;
    };
    let (want, _) = straight(root.path());
    let dir = fs.0.join("run");
    let out = output(&mut train_cmd(&dir, false));
    let text = common::text(&out);
    assert!(!out.status.success(), "the disk never filled: {text}");
    assert!(text.contains("No space left on device"), "{text}");
    assert_eq!(text.trim().lines().count(), 1, "one line: {text}");
    assert!(leftovers(&dir).is_empty(), "{:?}", leftovers(&dir));
    assert!(dir.join("checkpoints/latest/state.json").is_file());
    // The user makes room; the run resumes into the uninterrupted run.
    fs.resize("64m");
    resume_to_end(&dir, "after the disk filled");
    assert_same_run(&want, &dir, "after a full tmpfs");
}

/// A run of every learner-side option that adds state (the extended observation's integrals
/// and previous action, the teacher that stays, a randomized scenario's noise stream) ended
/// and then extended with `--resume --steps` is the run trained straight to the end. (Found
/// by the degradation check of issue 10: a run of the extended layout could not be resumed.)
#[test]
fn a_run_of_the_extended_layout_with_randomized_scenarios_resumes_exactly() {
    let extra = [
        "observation.layout=extended",
        "task.action_map=hover",
        "wac.bc_floor=0.25",
        "wac.finetune=false", // the gain net's fine-tuning reads 16-value observations only
        "train.randomize.scenarios=[\"sensor-noise\", \"gust\", \"payload\"]",
    ];
    let root = tempfile::tempdir().unwrap();
    stopped_at_700_and_extended(&extra, root.path());
    assert_same_run(
        &root.path().join("straight"),
        &root.path().join("extended"),
        "ended at 700, extended to 1200",
    );
}

/// Trains `root/straight` to STEPS, and `root/extended` to 700 steps then `--resume` to
/// STEPS, both with the common SETS plus `extra`.
fn stopped_at_700_and_extended(extra: &[&str], root: &Path) {
    let args: Vec<&str> = extra.iter().flat_map(|s| ["--set", s]).collect();
    stopped_and_extended(&args, root, |_| ());
}

/// Trains `root/straight` to STEPS, and `root/extended` to 700 steps, then hands its folder
/// to `at_stop` and `--resume`s it to STEPS; both new runs get the common SETS plus the
/// command-line arguments `args`.
fn stopped_and_extended(args: &[&str], root: &Path, at_stop: impl FnOnce(&Path)) {
    let run = |dir: &Path, resume: bool, steps: &str| {
        let mut c = train_to(dir, resume, steps);
        if !resume {
            c.args(args);
        }
        let out = output(&mut c);
        assert!(out.status.success(), "{}", common::text(&out));
    };
    let (want, got) = (root.join("straight"), root.join("extended"));
    run(&want, false, STEPS);
    run(&got, false, "700");
    at_stop(&got);
    run(&got, true, STEPS);
}

/// A run on an airframe with motor lag and a pure motor delay (Iris: rotor lags of 12.5 ms up
/// and 25 ms down, plus `airframe.throttle.delay = 0.015`, 15 sub-steps: the first five
/// sub-steps of a control step take the command of two steps before, the next ten that of the
/// step before) ended mid-episode and extended with `--resume --steps` is the run trained
/// straight to the end: the rotors' lag state and the commands still in the delay line are in
/// the checkpoint. The same checkpoint as an older wac wrote it (no delay line) is refused
/// with one line, and the run still resumes once the file is put back.
#[test]
fn a_run_with_motor_lag_and_delay_resumes_exactly_mid_episode() {
    let args = [
        "--airframe",
        "iris",
        "--set",
        "airframe.throttle.delay=0.015",
    ];
    let root = tempfile::tempdir().unwrap();
    stopped_and_extended(&args, root.path(), |dir| {
        let st = wac::run_folder::checkpoint::load_state(&dir.join("checkpoints/latest")).unwrap();
        let e = st.episode.expect("an episode in progress");
        assert!(
            e.t > 20,
            "stopped mid-episode, not at its start: t = {}",
            e.t
        );
        assert!(
            e.sim.rotor.iter().any(|d| *d > 0.05 && *d < 0.95),
            "the rotors are spinning: {:?}",
            e.sim.rotor
        );
        let past = e.sim.motor_delay.expect("the delay line is saved");
        assert_eq!(past.len(), 2, "the delay reads two past commands");
        assert!(past.iter().flatten().all(|u| (0.0..=1.0).contains(u)));
        let path = dir.join("checkpoints/latest/state.json");
        let original = std::fs::read_to_string(&path).unwrap();
        edit_state(dir, |s| {
            if let Some(e) = s.episode.as_mut() {
                e.sim.motor_delay = None;
            }
        });
        assert!(
            !std::fs::read_to_string(&path)
                .unwrap()
                .contains("motor_delay")
        );
        let out = output(&mut train_cmd(dir, true));
        let text = common::text(&out);
        assert!(!out.status.success(), "{text}");
        assert_eq!(text.trim().lines().count(), 1, "one line: {text}");
        for part in [
            "state.json",
            "no motor delay line",
            "airframe.throttle.delay = 0.015",
        ] {
            assert!(text.contains(part), "{part}: {text}");
        }
        std::fs::write(&path, original).unwrap();
    });
    let (want, got) = (root.path().join("straight"), root.path().join("extended"));
    let config = std::fs::read_to_string(want.join("config.toml")).unwrap();
    assert!(config.contains("delay = 0.015"), "{config}");
    assert_same_run(&want, &got, "lag and delay, ended at 700, extended to 1200");
}

/// A TD3 run (twin critics, the smoothing noise drawn from the learning stream, the policy
/// delay of 2) ended between two actor steps and extended with `--resume --steps` is the run
/// trained straight to the end: the second critic, its target and its Adam state are in the
/// checkpoint, and so is the delay's phase.
#[test]
fn a_td3_run_resumes_exactly() {
    let extra = ["train.algo=td3", "train.actor_every=2"];
    let root = tempfile::tempdir().unwrap();
    // 700 steps: updates at steps 150-700, 551 of them, so the next one steps the actor.
    stopped_at_700_and_extended(&extra, root.path());
    let (want, got) = (root.path().join("straight"), root.path().join("extended"));
    let model =
        wac::nn::TensorSet::load(&want.join("checkpoints/latest/model.safetensors")).unwrap();
    assert!(model.names().any(|n| n.starts_with("critic2_adam.")));
    assert_same_run(&want, &got, "td3 ended at 700, extended to 1200");
}
