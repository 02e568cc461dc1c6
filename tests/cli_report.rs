//! `wac report` through the binary.

mod common;
use common::{ok, wac};

#[test]
fn report_summarises_a_run_folder() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("ddpg-s2-test");
    std::fs::create_dir_all(&run).unwrap();
    std::fs::write(
        run.join("episodes.csv"),
        "episode,global_step,return,length,terminated,truncated,mean_lambda,wall_seconds\n\
         0,120,-300,120,1,0,0,0.5\n1,1120,9000,1000,0,1,0,4.5\n",
    )
    .unwrap();
    std::fs::write(
        run.join("evals.csv"),
        "global_step,return_mean,return_std,crashes,time_in_band,horizontal_drift\n\
         1000,9500,100,0,0.99,0.8\n",
    )
    .unwrap();
    let out = dir.path().join("rep");
    let o = wac(&[
        "report",
        run.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let stdout = ok(&o);
    let row = stdout.lines().nth(2).unwrap();
    assert!(
        row.starts_with("ddpg-s2-test") && row.contains("1000"),
        "{stdout}"
    );
    for f in [
        "report.md",
        "summary.json",
        "figures/reward.svg",
        "figures/evaluation.svg",
    ] {
        assert!(out.join(f).is_file(), "{f}");
    }
    assert!(
        !out.join("figures/update_time.svg").exists(),
        "no timing.csv, no timing figures"
    );

    let o = wac(&["report", dir.path().join("nope").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("not a run folder") && err.trim_end().lines().count() == 1,
        "{err}"
    );
}

#[test]
fn a_huge_csv_cell_is_not_echoed_whole_in_the_error() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("r");
    std::fs::create_dir_all(&run).unwrap();
    let cell = "x".repeat(5_000_000);
    std::fs::write(
        run.join("episodes.csv"),
        format!(
            "episode,global_step,return,length,terminated,truncated,mean_lambda,wall_seconds\n\
             0,{cell},-300,120,1,0,0,0.5\n"
        ),
    )
    .unwrap();
    let o = wac(&["report", run.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(stderr.len() < 1000, "{} bytes of error", stderr.len());
    assert!(
        stderr.contains("episodes.csv:2") && stderr.contains("(5000000 bytes)"),
        "{stderr}"
    );
}
