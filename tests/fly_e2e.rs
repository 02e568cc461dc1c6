//! `wac sitl` + `wac fly` + an operator, end to end over loopback UDP in one process: the
//! real flight loop flies the nominal PID on the simulated vehicle.
//!
//! The vehicle runs four times as fast as real time (`pace` 4) except under link faults, where
//! the jitter is a wall-clock quantity and real time keeps it honest. `wac fly` always runs on
//! the wall clock with the protocol's default thresholds. The operator engages after 600 ms of
//! wall time, about 2.4 s of simulated time at pace 4; faults are set from 4 s on.

use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use wac::config::Config;
use wac::eval::metrics::Recovery;
use wac::fly::clock::Clock;
use wac::fly::cmd::{self, Verdict};
use wac::fly::demo::loopback;
use wac::fly::protocol::{Cmd, Command, Mode, Reason};
use wac::fly::runner::{FlyOptions, FlySummary, Runner};
use wac::fly::sitl::{FcMode, Sitl, SitlOptions, SitlSummary};
use wac::policy::PidPolicy;

/// Run the vehicle (report window `window_s` after ENGAGE) and the flight loop; `operator`
/// runs on the test thread with the address of `wac fly`.
fn fly_and_sitl(
    config: Config,
    pace: f64,
    window_s: f64,
    operator: impl FnOnce(SocketAddr),
) -> (SitlSummary, FlySummary) {
    let (c, fly_link, sitl_link) = loopback(&config).unwrap();
    let fly_addr = fly_link.local_addr();
    let clock = Clock::new();
    let stop_fly = AtomicBool::new(false);
    let stop_sitl = AtomicBool::new(false);
    std::thread::scope(|s| {
        // If the operator panics (a refused command), stop both loops so that the scope's joins
        // return and the test fails instead of hanging.
        let _stop_on_panic = StopOnDrop(&stop_fly, &stop_sitl);
        let c = &c;
        let fly = s.spawn(|| {
            let opts = FlyOptions {
                clock: Some(clock),
                ..FlyOptions::default()
            };
            Runner::with_link(c, Box::new(PidPolicy::nominal(c)), fly_link, opts)
                .unwrap()
                .run(&|| stop_fly.load(Ordering::Relaxed))
                .unwrap()
        });
        let sitl = s.spawn(|| {
            let opts = SitlOptions {
                window_s: Some(window_s),
                max_s: Some(60.0),
                pace,
                log: None,
                clock: Some(clock),
            };
            Sitl::with_link(c, sitl_link, opts)
                .unwrap()
                .run(&|| stop_sitl.load(Ordering::Relaxed))
                .unwrap()
        });
        operator(fly_addr);
        let sitl = sitl.join().unwrap();
        stop_fly.store(true, Ordering::Relaxed);
        (sitl, fly.join().unwrap())
    })
}

/// Sets both stop flags when dropped: on the normal path after both loops are joined, on a
/// panic of the operator during unwinding.
struct StopOnDrop<'a>(&'a AtomicBool, &'a AtomicBool);

impl Drop for StopOnDrop<'_> {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Relaxed);
        self.1.store(true, Ordering::Relaxed);
    }
}

fn send(to: SocketAddr, cmd: Cmd) {
    let c = Command {
        cmd,
        param: [0.0; 3],
    };
    let r = cmd::send(to, c, Duration::from_secs(2)).unwrap();
    assert_eq!(
        cmd::verdict(&c, r.status.as_ref()),
        Verdict::Done,
        "{}",
        cmd::describe(&c, &r)
    );
}

/// ENGAGE once the checks can pass (600 ms of poses).
fn engage(to: SocketAddr) {
    std::thread::sleep(Duration::from_millis(600));
    send(to, Cmd::Engage);
}

fn reasons(f: &FlySummary) -> Vec<(Mode, Reason)> {
    f.transitions.iter().map(|t| (t.to, t.reason)).collect()
}

#[test]
fn hovers_with_no_failsafe() {
    let (s, f) = fly_and_sitl(Config::embedded(), 4.0, 3.0, engage);
    let r = &s.report;
    assert!(r.clean_hover(), "{}", r.text());
    assert!((r.duration_s - 3.0).abs() < 0.02, "{}", r.text());
    assert!(r.metrics.steady.deviation.z.max_abs < 0.05, "{}", r.text());
    assert_eq!(s.fc_mode, FcMode::Offboard);
    // ENGAGED, then released at shutdown; nothing else.
    assert_eq!(
        reasons(&f),
        [(Mode::Engaged, Reason::None), (Mode::Idle, Reason::None)]
    );
    assert!(f.engaged_cycles >= 290, "{}", f.engaged_cycles);
}

#[test]
fn hovers_through_loss_jitter_duplicates_reordering_and_corruption() {
    let mut c = Config::embedded();
    c.sitl.drop_rate = 0.1;
    c.sitl.jitter_ms = 5.0;
    c.sitl.duplicate_rate = 0.05;
    c.sitl.reorder_rate = 0.05;
    c.sitl.corrupt_rate = 0.02;
    c.sitl.seed = 7;
    let (s, f) = fly_and_sitl(c, 1.0, 2.5, engage);
    let r = &s.report;
    assert!(r.clean_hover(), "{}", r.text());
    assert_eq!(s.fc_mode, FcMode::Offboard);
    assert_eq!(
        reasons(&f),
        [(Mode::Engaged, Reason::None), (Mode::Idle, Reason::None)]
    );
    let (fs, lc) = (s.faults, f.counters);
    assert!(fs.dropped_out > 0 && fs.dropped_in > 0, "{fs:?}");
    assert!(
        fs.duplicated > 0 && fs.reordered > 0 && fs.corrupted > 0,
        "{fs:?}"
    );
    // wac fly saw them: duplicates and late ones as stale, corrupted ones rejected.
    assert!(lc.rx_stale > 0 && lc.rx_rejected > 0, "{lc:?}");
}

#[test]
fn a_gust_is_recovered() {
    let mut c = Config::embedded();
    c.sitl.gust_force_n = [2.0, 1.0, 0.0];
    c.sitl.gust_at_s = 4.0;
    c.sitl.gust_s = 0.5;
    let (s, f) = fly_and_sitl(c, 4.0, 5.0, engage);
    let r = &s.report;
    assert!(
        r.alarms().is_empty() && r.metrics.crashes == 0,
        "{}",
        r.text()
    );
    assert!(
        matches!(r.recovery, Some(Recovery::Recovered { .. })),
        "{}",
        r.text()
    );
    assert!(r.metrics.full.deviation.x.max_abs > 0.05, "the gust pushed");
    assert_eq!(reasons(&f)[0], (Mode::Engaged, Reason::None));
    assert_eq!(f.transitions.len(), 2);
}

/// A fault at 4 s: `wac fly` trips `reason`, the vehicle (1 m up, to land sooner) lands on
/// its own.
fn lands_after(fault: impl FnOnce(&mut Config), reason: Reason) {
    let mut c = Config::embedded();
    c.sitl.start_height_m = 1.0;
    fault(&mut c);
    let (s, f) = fly_and_sitl(c, 4.0, 5.0, engage);
    assert_eq!(
        reasons(&f)[..2],
        [(Mode::Engaged, Reason::None), (Mode::Failsafe, reason)],
        "{:?}",
        s.events
    );
    assert_eq!(s.fc_mode, FcMode::Landed, "{:?}", s.events);
    assert_eq!(s.report.metrics.crashes, 0);
    assert!(!s.report.alarms().is_empty());
}

#[test]
fn estimator_reset_fails_safe_and_the_vehicle_lands() {
    lands_after(
        |c| c.sitl.estimator_reset_at_s = 4.0,
        Reason::EstimatorReset,
    );
}

#[test]
fn frozen_pose_times_out_and_the_vehicle_lands() {
    lands_after(|c| c.sitl.frozen_pose_at_s = 4.0, Reason::PoseTimeout);
}

#[test]
fn nan_pose_fails_safe_and_the_vehicle_lands() {
    lands_after(|c| c.sitl.nan_pose_at_s = 4.0, Reason::PoseInvalid);
}

#[test]
fn release_hands_back_to_position_hold_and_kill_stops_the_motors() {
    let (s, f) = fly_and_sitl(Config::embedded(), 4.0, 2.0, |to| {
        engage(to);
        std::thread::sleep(Duration::from_millis(300));
        send(to, Cmd::Release);
    });
    assert_eq!(s.fc_mode, FcMode::Hold, "{:?}", s.events);
    assert!(s.report.clean_hover(), "{}", s.report.text());
    assert_eq!(
        reasons(&f),
        [(Mode::Engaged, Reason::None), (Mode::Idle, Reason::None)]
    );

    let (s, f) = fly_and_sitl(Config::embedded(), 4.0, 2.0, |to| {
        engage(to);
        std::thread::sleep(Duration::from_millis(300));
        send(to, Cmd::Kill);
    });
    assert_eq!(s.fc_mode, FcMode::Crashed, "it falls: {:?}", s.events);
    assert!(s.events.iter().any(|e| e.detail.contains("STOPPED")));
    assert_eq!(reasons(&f)[1], (Mode::Killed, Reason::OperatorKill));
}
