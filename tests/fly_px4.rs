//! The PX4 link end to end on one machine: `wac demo --link px4` (wac fly and the emulated
//! PX4 of `wac sitl --link px4`, both on rustdds over loopback) hovers the PID 20 s at 2 m
//! with no failsafe, the flight report is read back from fly.mcap, and the emulated PX4 saw no
//! ActuatorMotors outside offboard. In real time (`--pace 1`), as on a vehicle: at `--pace 4`
//! on this shared 2-core machine under load 11 a 50 ms stall somewhere in the demo's eight
//! threads (two rustdds participants) tripped POSE_TIMEOUT in 2 of 6 runs (see docs/px4.md).

mod common;

use common::{text, wac};

#[test]
fn px4_demo_hovers_the_pid_20_s_at_2_m_and_the_log_reads_back() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    // A DDS domain and namespace of this run's own: another PX4 demo on the machine (a second
    // checkout's tests) would otherwise be heard on loopback and trip the failsafes.
    let domain = format!("px4.domain_id={}", 200 + std::process::id() % 30);
    let namespace = format!("px4.namespace=\"demo{}\"", std::process::id());
    let o = wac(&[
        "demo",
        "--set",
        &domain,
        "--set",
        &namespace,
        "--link",
        "px4",
        "--duration",
        "20",
        "--pace",
        "1",
        "--engage-after",
        "0.6",
        "--out",
        out.to_str().unwrap(),
    ]);
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    assert!(t.contains("ENGAGE: done: mode ENGAGED"), "{t}");
    assert!(
        t.contains("failsafes, kills, landings                none"),
        "{t}"
    );
    assert!(t.contains("hover success: yes"), "{t}");
    assert!(t.contains("20.0 s of 20.0 s"), "{t}");
    assert!(t.contains("outside offboard 0"), "{t}");
    let o = wac(&["report", out.join("fly.mcap").to_str().unwrap()]);
    let r = text(&o);
    assert!(o.status.success(), "{r}");
    assert!(r.contains("hover success: yes"), "{r}");
}

#[test]
fn sitl_refuses_the_wacl_only_faults_on_the_px4_link() {
    let o = wac(&[
        "sitl",
        "--link",
        "px4",
        "--no-log",
        "--set",
        "sitl.corrupt_rate=0.1",
    ]);
    assert!(!o.status.success());
    assert!(
        text(&o).contains("sitl.corrupt_rate = 0.1: applies to WACL datagrams only"),
        "{}",
        text(&o)
    );
}
