//! Output paths that are not regular files (issue: `--out /dev/null` destroyed /dev/null).
//!
//! For `wac sim --out`, `wac fly --log`, `wac sitl --log`, `wac eval --out` and a run folder
//! given as a symlink: a FIFO is written in place (and read on the other end), a character
//! device made with mknod (only where the test runs as root) stays a device, a symlink stays a
//! link and its target receives the data, and `-` is standard output.

mod common;

use std::fs;
use std::io::Read;
use std::os::unix::fs::FileTypeExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Stdio};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use common::{text, wac};

const MCAP_MAGIC: &[u8] = b"\x89MCAP0\r\n";

fn cpath(p: &Path) -> std::ffi::CString {
    std::ffi::CString::new(p.to_str().unwrap()).unwrap()
}

fn mkfifo(p: &Path) {
    assert_eq!(
        unsafe { libc::mkfifo(cpath(p).as_ptr(), 0o600) },
        0,
        "mkfifo"
    );
}

/// A null device like /dev/null (major 1, minor 3) at `p`, if this process may make one.
fn mknod_null(p: &Path) -> bool {
    if unsafe { libc::geteuid() } != 0 {
        eprintln!("not root: the character-device case is skipped");
        return false;
    }
    let dev = libc::makedev(1, 3);
    let r = unsafe { libc::mknod(cpath(p).as_ptr(), libc::S_IFCHR | 0o666, dev) };
    if r != 0 {
        eprintln!("mknod refused here: the character-device case is skipped");
    }
    r == 0
}

fn kind(p: &Path) -> fs::FileType {
    fs::symlink_metadata(p).unwrap().file_type()
}

/// Everything written into the FIFO at `p`, read on a thread (the writer blocks until then).
fn drain(p: &Path) -> JoinHandle<Vec<u8>> {
    let p = p.to_path_buf();
    std::thread::spawn(move || {
        let mut v = Vec::new();
        fs::File::open(p).unwrap().read_to_end(&mut v).unwrap();
        v
    })
}

/// Unblock a [`drain`] reader whose writer never came (a failed run), so the test reports the
/// failure instead of hanging.
fn release(p: &Path) {
    use std::os::unix::fs::OpenOptionsExt;
    let _ = fs::OpenOptions::new()
        .write(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(p);
}

/// Run `wac ARGS` while a reader drains the FIFO `fifo`; a failed run releases the reader.
fn wac_into_fifo(args: &[String], fifo: &Path) -> std::process::Output {
    let o = wac(&args.iter().map(String::as_str).collect::<Vec<_>>());
    if !o.status.success() {
        release(fifo);
        panic!("{}", text(&o));
    }
    o
}

fn free_addr() -> String {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .to_string()
}

/// Start `wac ARGS`, let it run `for_s`, then SIGTERM it and wait; returns its output.
fn run_then_sigterm(args: &[String], for_s: f64) -> std::process::Output {
    let child: Child = common::command()
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs_f64(for_s));
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let start = Instant::now();
    let out = child.wait_with_output().unwrap();
    assert!(
        start.elapsed() < Duration::from_secs(20),
        "exits after SIGTERM"
    );
    out
}

fn sim_args(out: &Path) -> Vec<String> {
    ["sim", "--controller", "pid", "--steps", "20", "--out"]
        .iter()
        .map(|s| s.to_string())
        .chain([out.display().to_string()])
        .collect()
}

#[test]
fn sim_out_fifo_is_streamed_and_stays_a_fifo() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("pipe");
    mkfifo(&p);
    let reader = drain(&p);
    wac_into_fifo(&sim_args(&p), &p);
    let csv = String::from_utf8(reader.join().unwrap()).unwrap();
    assert!(csv.starts_with("step,reward,"), "{csv}");
    assert_eq!(csv.lines().count(), 22, "header, row 0 and 20 steps");
    assert!(kind(&p).is_fifo());
    assert_eq!(
        fs::read_dir(dir.path()).unwrap().count(),
        1,
        "nothing beside it"
    );
}

#[test]
fn sim_out_character_device_stays_a_device() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("nt");
    if !mknod_null(&p) {
        return;
    }
    let args = sim_args(&p);
    let o = wac(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(o.status.success(), "{}", text(&o));
    assert!(kind(&p).is_char_device(), "still a character device");
    assert_eq!(
        fs::read_dir(dir.path()).unwrap().count(),
        1,
        "nothing beside it"
    );
}

#[test]
fn sim_out_dash_is_standard_output() {
    let o = wac(&["sim", "--controller", "pid", "--steps", "5", "--out", "-"]);
    assert!(o.status.success(), "{}", text(&o));
    let csv = String::from_utf8_lossy(&o.stdout);
    assert!(csv.starts_with("step,reward,"), "{csv}");
    assert_eq!(csv.lines().count(), 7);
    assert!(!Path::new("-").exists(), "no file named -");
}

#[test]
fn sim_out_symlink_writes_its_target_and_stays_a_link() {
    let dir = tempfile::tempdir().unwrap();
    let target = dir.path().join("real.csv");
    let link = dir.path().join("link.csv");
    std::os::unix::fs::symlink(&target, &link).unwrap();
    let args = sim_args(&link);
    let o = wac(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(o.status.success(), "{}", text(&o));
    assert!(kind(&link).is_symlink());
    assert_eq!(fs::read_to_string(&target).unwrap().lines().count(), 22);
}

#[test]
fn sim_out_directory_is_an_error_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let args = sim_args(dir.path());
    let o = wac(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(!o.status.success());
    let t = text(&o);
    assert!(t.contains(&dir.path().display().to_string()), "{t}");
    assert!(t.contains("is a directory"), "{t}");
    assert_eq!(t.lines().count(), 1, "one line: {t}");
}

fn fly_args(log: &Path) -> Vec<String> {
    let mut v: Vec<String> = ["fly", "--controller", "pid", "--bind"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    v.extend([free_addr(), "--vehicle".into(), free_addr(), "--log".into()]);
    v.push(log.display().to_string());
    v
}

fn sitl_args(log: &Path) -> Vec<String> {
    let mut v: Vec<String> = vec!["sitl".into(), "--bind".into(), free_addr()];
    v.extend(["--fly".into(), free_addr(), "--log".into()]);
    v.push(log.display().to_string());
    v
}

/// `wac fly` / `wac sitl` logging into a FIFO for a second, then SIGTERM: the reader gets a
/// whole MCAP file (magic at both ends) and the FIFO is still a FIFO.
fn log_into_fifo(args: impl Fn(&Path) -> Vec<String>) {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("log.mcap");
    mkfifo(&p);
    let reader = drain(&p);
    let o = run_then_sigterm(&args(&p), 1.0);
    release(&p);
    let bytes = reader.join().unwrap();
    assert!(bytes.starts_with(MCAP_MAGIC), "{}", text(&o));
    assert!(bytes.ends_with(MCAP_MAGIC), "a finished log: {}", text(&o));
    assert!(kind(&p).is_fifo());
    assert_eq!(
        fs::read_dir(dir.path()).unwrap().count(),
        1,
        "nothing beside it"
    );
}

/// The same into a null device made with mknod (root only).
fn log_into_device(args: impl Fn(&Path) -> Vec<String>) {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("nt");
    if !mknod_null(&p) {
        return;
    }
    let o = run_then_sigterm(&args(&p), 1.0);
    assert!(text(&o).contains("nt"), "{}", text(&o));
    assert!(kind(&p).is_char_device(), "still a character device");
    assert_eq!(
        fs::read_dir(dir.path()).unwrap().count(),
        1,
        "nothing beside it"
    );
}

#[test]
fn fly_log_fifo_is_streamed_and_stays_a_fifo() {
    log_into_fifo(fly_args);
}

#[test]
fn fly_log_character_device_stays_a_device() {
    log_into_device(fly_args);
}

#[test]
fn sitl_log_fifo_is_streamed_and_stays_a_fifo() {
    log_into_fifo(sitl_args);
}

#[test]
fn sitl_log_character_device_stays_a_device() {
    log_into_device(sitl_args);
}

#[test]
fn fly_log_dash_is_standard_output_and_the_summary_goes_to_stderr() {
    let o = run_then_sigterm(&fly_args(Path::new("-")), 1.0);
    assert!(o.stdout.starts_with(MCAP_MAGIC), "{}", text(&o));
    assert!(o.stdout.ends_with(MCAP_MAGIC));
    assert!(String::from_utf8_lossy(&o.stderr).contains("wac fly"));
}

fn eval_args(out: &Path) -> Vec<String> {
    [
        "eval",
        "--pid",
        "--episodes",
        "1",
        "--steps",
        "250",
        "--out",
    ]
    .iter()
    .map(|s| s.to_string())
    .chain([out.display().to_string()])
    .collect()
}

#[test]
fn eval_out_symlinked_folder_and_a_fifo_inside_it() {
    let dir = tempfile::tempdir().unwrap();
    let real = dir.path().join("real");
    fs::create_dir(&real).unwrap();
    let link = dir.path().join("report");
    std::os::unix::fs::symlink(&real, &link).unwrap();
    // A FIFO where report.md goes: streamed to, not replaced.
    let md = real.join("report.md");
    mkfifo(&md);
    let reader = drain(&md);
    wac_into_fifo(&eval_args(&link), &md);
    let report = String::from_utf8(reader.join().unwrap()).unwrap();
    assert!(report.contains("pid"), "{report}");
    assert!(kind(&link).is_symlink(), "the folder link stays a link");
    assert!(kind(&md).is_fifo());
    assert!(real.join("report.json").is_file());
    assert!(real.join("eval.mcap").is_file());
}

#[test]
fn eval_out_fifo_is_an_error_and_stays_a_fifo() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("pipe");
    mkfifo(&p);
    let args = eval_args(&p);
    let o = wac(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(!o.status.success());
    let t = text(&o);
    assert!(t.contains("is a FIFO, a folder is expected"), "{t}");
    assert!(kind(&p).is_fifo());
}

#[test]
fn checkpoints_into_a_run_folder_given_as_a_symlink() {
    let dir = tempfile::tempdir().unwrap();
    let real = dir.path().join("real-run");
    fs::create_dir(&real).unwrap();
    let link: PathBuf = dir.path().join("run");
    std::os::unix::fs::symlink(&real, &link).unwrap();
    let o = wac(&[
        "train",
        "-q",
        "--no-report",
        "--steps",
        "400",
        "--out",
        link.to_str().unwrap(),
        "--set",
        "train.learning_starts=150",
        "--set",
        "train.batch_size=32",
        "--set",
        "train.eval_every=200",
        "--set",
        "train.eval_episodes=1",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(kind(&link).is_symlink(), "the run folder link stays a link");
    for f in [
        "latest/model.safetensors",
        "latest/state.json",
        "best/model.safetensors",
    ] {
        assert!(real.join("checkpoints").join(f).is_file(), "{f}");
    }
    assert!(real.join("summary.json").is_file());
}
