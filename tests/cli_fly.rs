//! `wac fly`, `wac cmd`, `wac demo` and `wac report FLIGHT.mcap` through the binary: exit
//! codes, SIGTERM (a final non-ENGAGED MOTORS, a finished log), the demo's files.

use std::net::{SocketAddr, UdpSocket};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use wac::fly::protocol::{MAX_DATAGRAM_LEN, Message, Mode, Motors, Pose, decode, encode};

mod common;
use common::{Reaped, text, wac};

/// A free UDP port on 127.0.0.1 (bound and released).
fn free_addr() -> SocketAddr {
    UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
}

/// A scripted vehicle: POSE every 10 ms to `fly`, every MOTORS kept.
fn vehicle(
    sock: UdpSocket,
    fly: SocketAddr,
    stop: Arc<AtomicBool>,
) -> std::thread::JoinHandle<Vec<Motors>> {
    std::thread::spawn(move || {
        sock.set_read_timeout(Some(Duration::from_millis(10)))
            .unwrap();
        let start = Instant::now();
        let mut got = Vec::new();
        let mut seq = 0;
        let mut buf = [0u8; MAX_DATAGRAM_LEN];
        let mut rx = [0u8; 256];
        let mut next = Instant::now();
        while !stop.load(Ordering::Relaxed) {
            if Instant::now() >= next {
                seq += 1;
                let p = Pose::still(
                    start.elapsed().as_micros() as u64 + 1,
                    [0.0, 0.0, -2.0],
                    0.0,
                );
                let _ = sock.send_to(encode(&Message::Pose(p), seq, 0, &mut buf), fly);
                next += Duration::from_millis(10);
            }
            if let Ok((n, _)) = sock.recv_from(&mut rx)
                && let Ok(d) = decode(&rx[..n])
                && let Message::Motors(m) = d.message
            {
                got.push(m);
            }
        }
        // Whatever is still in flight.
        std::thread::sleep(Duration::from_millis(100));
        while let Ok((n, _)) = sock.recv_from(&mut rx) {
            if let Ok(d) = decode(&rx[..n])
                && let Message::Motors(m) = d.message
            {
                got.push(m);
            }
        }
        got
    })
}

fn wait_exit(child: &mut Child, within: Duration) -> std::process::ExitStatus {
    let end = Instant::now() + within;
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return s;
        }
        if Instant::now() > end {
            let _ = child.kill();
            panic!("wac fly did not exit");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Start `wac fly --controller pid --bind BIND --vehicle VEHICLE EXTRA...`, its output piped
/// (to read when it has exited) or dropped; killed if the test fails before it is waited for.
fn spawn_fly(bind: &str, vehicle: &str, extra: &[&str], piped: bool) -> Reaped {
    let io = || if piped { Stdio::piped() } else { Stdio::null() };
    common::command()
        .args([
            "fly",
            "--controller",
            "pid",
            "--bind",
            bind,
            "--vehicle",
            vehicle,
        ])
        .args(extra)
        .stdout(io())
        .stderr(io())
        .spawn()
        .map(Reaped::new)
        .unwrap()
}

#[test]
fn fly_engaged_by_wac_cmd_then_sigterm_releases_and_finishes_the_log() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("flight.mcap");
    let veh = UdpSocket::bind("127.0.0.1:0").unwrap();
    let veh_addr = veh.local_addr().unwrap();
    let fly = free_addr();
    let extra = ["--operator", "127.0.0.1", "--log", log.to_str().unwrap()];
    let mut child = spawn_fly(&fly.to_string(), &veh_addr.to_string(), &extra, true);
    let stop = Arc::new(AtomicBool::new(false));
    let v = vehicle(veh, fly, Arc::clone(&stop));
    std::thread::sleep(Duration::from_millis(800));
    let to = fly.to_string();
    let o = wac(&["cmd", "engage", "--to", &to]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("mode ENGAGED"), "{}", text(&o));
    std::thread::sleep(Duration::from_millis(300));
    // SIGTERM, as a service manager would send it.
    let k = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(k.success());
    let status = wait_exit(&mut child, Duration::from_secs(10));
    let out = child.into_child().wait_with_output().unwrap();
    assert!(status.success(), "{}", text(&out));
    stop.store(true, Ordering::Relaxed);
    let motors = v.join().unwrap();
    assert!(motors.iter().any(|m| m.mode == Mode::Engaged));
    let last = motors.last().unwrap();
    assert_eq!(last.mode, Mode::Idle, "the final MOTORS is not ENGAGED");
    assert!(last.control.iter().all(|u| u.is_nan()));
    assert!(text(&out).contains("engaged"), "{}", text(&out));
    // The log was finished (renamed from .tmp) and reports.
    assert!(log.exists() && !dir.path().join("flight.mcap.tmp").exists());
    let o = wac(&["report", log.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("from ENGAGE"), "{}", text(&o));
}

#[test]
fn cmd_exit_codes_refused_and_no_reply() {
    // Nobody listening: exit code 3.
    let nobody = free_addr().to_string();
    let o = wac(&["cmd", "kill", "--to", &nobody, "--wait-ms", "100"]);
    assert_eq!(o.status.code(), Some(3), "{}", text(&o));
    assert!(text(&o).contains("no STATUS"), "{}", text(&o));

    // wac fly without a vehicle: ENGAGE is refused (exit 1), KILL is done (exit 0).
    let fly = free_addr();
    let mut child = spawn_fly(&fly.to_string(), &free_addr().to_string(), &[], false);
    let to = fly.to_string();
    let mut o = wac(&["cmd", "engage", "--to", &to]);
    for _ in 0..20 {
        // Until wac fly has bound its socket.
        if o.status.code() != Some(3) {
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
        o = wac(&["cmd", "engage", "--to", &to]);
    }
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(
        text(&o).contains("REFUSED") && text(&o).contains("POSE_TIMEOUT"),
        "{}",
        text(&o)
    );
    let o = wac(&["cmd", "target", "1,2,-3", "--to", &to]);
    assert!(o.status.success(), "{}", text(&o));
    let o = wac(&["cmd", "kill", "--to", &to]);
    assert!(o.status.success(), "{}", text(&o));
    let o = wac(&["cmd", "reset", "--to", &to]);
    assert_eq!(o.status.code(), Some(1), "KILLED is latched: {}", text(&o));
    child.kill().unwrap();
    child.wait().unwrap();
}

#[test]
fn demo_writes_the_report_and_both_logs() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let o = wac(&[
        "demo",
        "--duration",
        "2",
        "--pace",
        "4",
        "--engage-after",
        "0.6",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let t = text(&o);
    assert!(
        t.contains("ENGAGE: done") && t.contains("hover success: yes"),
        "{t}"
    );
    for f in [
        "report.md",
        "report.json",
        "fly.mcap",
        "sitl.mcap",
        "figures/trajectory.svg",
        "figures/height.svg",
        "figures/velocity.svg",
        "figures/attitude.svg",
    ] {
        assert!(out.join(f).exists(), "{f}");
    }
    for log in ["sitl.mcap", "fly.mcap"] {
        let o = wac(&["report", out.join(log).to_str().unwrap()]);
        assert!(o.status.success(), "{}", text(&o));
        assert!(
            text(&o).contains("hover success: yes"),
            "{log}: {}",
            text(&o)
        );
    }
    // Run folders and flight logs do not mix.
    let o = wac(&[
        "report",
        out.join("sitl.mcap").to_str().unwrap(),
        dir.path().to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
}

#[test]
fn fly_needs_a_policy_or_a_controller() {
    let o = wac(&["fly"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    let o = wac(&["fly", "--policy", "/nonexistent", "--controller", "pid"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
}
