//! Helpers shared by the integration tests that run the `wac` binary.
#![allow(dead_code)]

use std::process::{Command, Output};

/// The `wac` binary of this build, as a command to add arguments to.
pub fn command() -> Command {
    Command::new(env!("CARGO_BIN_EXE_wac"))
}

/// Run the `wac` binary with `args` and wait for it.
pub fn wac(args: &[&str]) -> Output {
    command().args(args).output().expect("the wac binary runs")
}

/// The standard output of a run that must have succeeded (else fail with both streams).
pub fn ok(o: &Output) -> String {
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        o.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    stdout
}

/// Standard output and standard error of a finished command, as text.
pub fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// Train `config` in this process (the library's loop), quietly, into the run folder `dir`.
pub fn train_quietly(
    config: &wac::config::Config,
    dir: &std::path::Path,
) -> wac::train::TrainOutcome {
    wac::train::train(
        config,
        &wac::train::TrainOptions {
            out: Some(dir.to_path_buf()),
            quiet: true,
            ..wac::train::TrainOptions::default()
        },
    )
    .unwrap()
}

/// The file without its last column (wall-clock time, which no seed can fix).
pub fn without_wall_column(path: &std::path::Path) -> String {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| l.rsplit_once(',').map_or(l, |(a, _)| a).to_string() + "\n")
        .collect()
}

/// A spawned `wac` process that is killed and reaped when the guard is dropped, so a failing
/// test (a panic between spawn and wait) leaves no process running behind it (a `wac fly`
/// would run forever). [`Reaped::into_child`] takes the process back to wait for it normally.
pub struct Reaped(Option<std::process::Child>);

impl Reaped {
    pub fn new(child: std::process::Child) -> Self {
        Reaped(Some(child))
    }

    /// The process, no longer killed on drop.
    pub fn into_child(mut self) -> std::process::Child {
        self.0.take().expect("the child is held until into_child")
    }
}

impl std::ops::Deref for Reaped {
    type Target = std::process::Child;
    fn deref(&self) -> &Self::Target {
        self.0.as_ref().expect("the child is held until into_child")
    }
}

impl std::ops::DerefMut for Reaped {
    fn deref_mut(&mut self) -> &mut Self::Target {
        self.0.as_mut().expect("the child is held until into_child")
    }
}

impl Drop for Reaped {
    fn drop(&mut self) {
        if let Some(c) = self.0.as_mut() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}
