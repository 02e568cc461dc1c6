//! The flight loop of `wac fly` over loopback UDP: a scripted vehicle and operator talk to the
//! real [`Runner`] on its own thread, one test per failsafe row and mode transition.
//!
//! Tests that are not about the pose timeout raise `fly.pose_timeout_ms` to 250 ms and lower
//! `fly.engage_min_pose_ms` to 150 ms, so a scripted vehicle that is descheduled for a while on
//! a loaded machine does not trip a timeout the test is not looking at; the timeout test keeps
//! the defaults.

use std::net::{SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use wac::config::Config;
use wac::fly::clock::Clock;
use wac::fly::cmd::{self, Verdict};
use wac::fly::flight_log::TOPICS;
use wac::fly::protocol::{
    Cmd, Command, Header, MAX_DATAGRAM_LEN, Message, Mode, Motors, Pose, Reason, Status,
    VALID_VELOCITY, decode, encode,
};
use wac::fly::runner::{FlyOptions, FlySummary, Runner};
use wac::policy::{PidPolicy, Policy};
use wac::task::{Action, Obs};

/// Where the scripted vehicle hovers: 2 m up (NED).
const HERE: [f32; 3] = [0.0, 0.0, -2.0];

struct Harness {
    fly: SocketAddr,
    vehicle: UdpSocket,
    operator: UdpSocket,
    clock: Clock,
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<wac::Result<FlySummary>>>,
    pose_seq: u32,
    cmd_seq: u32,
    reset_counter: u8,
}

fn relaxed() -> Config {
    let mut c = Config::embedded();
    c.fly.pose_timeout_ms = 250;
    c.fly.engage_min_pose_ms = 150;
    c
}

fn bind(ip: &str) -> Option<UdpSocket> {
    match UdpSocket::bind((ip, 0)) {
        Ok(s) => Some(s),
        Err(e) => {
            eprintln!("skipping: cannot bind {ip}: {e}");
            None
        }
    }
}

impl Harness {
    /// Start the loop with `policy`; the vehicle and the operator on 127.0.0.1.
    fn start(
        config: Config,
        policy: impl FnOnce(&Config) -> Box<dyn Policy> + Send + 'static,
    ) -> Harness {
        Self::start_on(config, policy, "127.0.0.1", "127.0.0.1", None).unwrap()
    }

    fn start_on(
        mut config: Config,
        policy: impl FnOnce(&Config) -> Box<dyn Policy> + Send + 'static,
        vehicle_ip: &str,
        operator_ip: &str,
        log: Option<std::path::PathBuf>,
    ) -> Option<Harness> {
        let vehicle = bind(vehicle_ip)?;
        let operator = bind(operator_ip)?;
        config.fly.bind = "127.0.0.1:0".into();
        config.fly.vehicle = vehicle.local_addr().unwrap().to_string();
        config.fly.operators = vec![operator_ip.into()];
        let link = Runner::bind(&config).unwrap();
        let fly = link.local_addr();
        let clock = Clock::new();
        let stop = Arc::new(AtomicBool::new(false));
        let s = Arc::clone(&stop);
        let handle = std::thread::spawn(move || {
            let p = policy(&config);
            let opts = FlyOptions {
                log,
                target: None,
                clock: Some(clock),
            };
            Runner::with_link(&config, p, link, opts)?.run(&|| s.load(Ordering::Relaxed))
        });
        for s in [&vehicle, &operator] {
            s.set_read_timeout(Some(Duration::from_millis(5))).unwrap();
        }
        Some(Harness {
            fly,
            vehicle,
            operator,
            clock,
            stop,
            handle: Some(handle),
            pose_seq: 0,
            cmd_seq: 0,
            reset_counter: 0,
        })
    }

    fn finish(&mut self) -> FlySummary {
        self.stop.store(true, Ordering::Relaxed);
        self.handle.take().unwrap().join().unwrap().unwrap()
    }

    fn pose_at(&self, p: [f32; 3], roll_deg: f64) -> Pose {
        Pose {
            reset_counter: self.reset_counter,
            ..Pose::still(self.clock.now_us(), p, roll_deg)
        }
    }

    /// Send one POSE; returns its seq.
    fn send_pose(&mut self, p: &Pose) -> u32 {
        self.pose_seq += 1;
        let mut buf = [0u8; MAX_DATAGRAM_LEN];
        let b = encode(
            &Message::Pose(*p),
            self.pose_seq,
            self.clock.now_us(),
            &mut buf,
        );
        self.vehicle.send_to(b, self.fly).unwrap();
        self.pose_seq
    }

    /// Every MOTORS waiting on the vehicle socket (waiting up to `wait` for the first).
    fn motors(&self, wait: Duration) -> Vec<(Header, Motors)> {
        let mut out = Vec::new();
        let end = Instant::now() + wait;
        let mut buf = [0u8; 256];
        loop {
            match self.vehicle.recv_from(&mut buf) {
                Ok((n, _)) => {
                    if let Ok(d) = decode(&buf[..n])
                        && let Message::Motors(m) = d.message
                    {
                        out.push((d.header, m));
                    }
                }
                Err(_) if !out.is_empty() || Instant::now() >= end => return out,
                Err(_) => {}
            }
        }
    }

    /// The MOTORS answering pose `seq` (waiting up to 2 s).
    fn answer(&self, seq: u32) -> Motors {
        self.answer_with_header(seq).1
    }

    /// The MOTORS answering pose `seq` and its header (waiting up to 2 s).
    fn answer_with_header(&self, seq: u32) -> (Header, Motors) {
        let end = Instant::now() + Duration::from_secs(2);
        while Instant::now() < end {
            for (h, m) in self.motors(Duration::from_millis(20)) {
                if m.pose_seq == seq {
                    return (h, m);
                }
            }
        }
        panic!("no MOTORS answered pose {seq}");
    }

    /// Valid level poses at `p` every 10 ms for `ms`; returns the last seq.
    fn feed(&mut self, p: [f32; 3], ms: u64) -> u32 {
        let end = Instant::now() + Duration::from_millis(ms);
        let mut seq = 0;
        while Instant::now() < end {
            let _ = self.motors(Duration::ZERO);
            let pose = self.pose_at(p, 0.0);
            seq = self.send_pose(&pose);
            std::thread::sleep(Duration::from_millis(10));
        }
        seq
    }

    /// Send a COMMAND from the operator and return the first STATUS after it.
    fn command(&mut self, cmd: Cmd, param: [f32; 3]) -> Status {
        self.cmd_seq += 1;
        let mut buf = [0u8; MAX_DATAGRAM_LEN];
        let b = encode(
            &Message::Command(Command { cmd, param }),
            self.cmd_seq,
            self.clock.now_us(),
            &mut buf,
        );
        // Drop STATUS sent before this command.
        self.drain_status();
        self.operator.send_to(b, self.fly).unwrap();
        self.status(Duration::from_secs(2))
            .expect("a STATUS answers the COMMAND")
    }

    fn drain_status(&self) {
        let mut buf = [0u8; 256];
        self.operator.set_nonblocking(true).unwrap();
        while self.operator.recv_from(&mut buf).is_ok() {}
        self.operator.set_nonblocking(false).unwrap();
    }

    fn status(&self, wait: Duration) -> Option<Status> {
        let end = Instant::now() + wait;
        let mut buf = [0u8; 256];
        while Instant::now() < end {
            if let Ok((n, _)) = self.operator.recv_from(&mut buf)
                && let Ok(d) = decode(&buf[..n])
                && let Message::Status(s) = d.message
            {
                return Some(s);
            }
        }
        None
    }

    /// Poses for the ENGAGE checks, then ENGAGE.
    fn engage(&mut self) {
        self.feed(HERE, 250);
        let st = self.command(Cmd::Engage, [0.0; 3]);
        assert_eq!(
            (st.mode, st.reason),
            (Mode::Engaged, Reason::None),
            "{st:?}"
        );
        assert_eq!(st.target, HERE);
    }

    /// Send `pose` and expect its answer to trip `mode`/`reason`; then STATUS says so.
    fn expect_trip(&mut self, pose: Pose, mode: Mode, reason: Reason) {
        self.drain_status();
        let seq = self.send_pose(&pose);
        let m = self.answer(seq);
        assert_eq!((m.mode, m.reason), (mode, reason));
        assert!(m.control.iter().all(|u| u.is_nan()));
        let st = self
            .status(Duration::from_secs(2))
            .expect("STATUS on the mode change");
        assert_eq!((st.mode, st.reason), (mode, reason));
    }
}

fn pid(c: &Config) -> Box<dyn Policy> {
    Box::new(PidPolicy::nominal(c))
}

/// A policy that returns NaN volts.
struct NanPolicy;

impl Policy for NanPolicy {
    fn name(&self) -> &str {
        "nan"
    }
    fn reset(&mut self) {}
    fn act(&mut self, _obs: &Obs) -> Action {
        [5.0, f64::NAN, 5.0, 5.0]
    }
}

/// The PID, 12 ms slow per cycle.
struct SlowPolicy(PidPolicy);

impl Policy for SlowPolicy {
    fn name(&self) -> &str {
        "slow"
    }
    fn reset(&mut self) {
        self.0.reset();
    }
    fn act(&mut self, obs: &Obs) -> Action {
        std::thread::sleep(Duration::from_millis(12));
        self.0.act(obs)
    }
}

#[test]
fn pose_timeout_is_noticed_by_the_timer_within_20_ms_then_motors_repeat() {
    // The protocol's defaults: 50 ms timeout, 500 ms of poses to engage.
    let mut h = Harness::start(Config::embedded(), pid);
    h.feed(HERE, 600);
    let st = h.command(Cmd::Engage, [0.0; 3]);
    assert_eq!(st.mode, Mode::Engaged, "{st:?}");
    // The loop's send time of the answer to the last pose, on the shared clock: the pose
    // arrived a few microseconds before it, so the timeout is crossed at most 50 ms after it.
    let mut last_answer_us = 0;
    for _ in 0..5 {
        let p = h.pose_at(HERE, 0.0);
        let seq = h.send_pose(&p);
        let (hdr, m) = h.answer_with_header(seq);
        assert_eq!(m.mode, Mode::Engaged);
        last_answer_us = hdr.t_send_us;
        std::thread::sleep(Duration::from_millis(10));
    }
    // Silence. The first FAILSAFE MOTORS carries the loop's send time on the same clock, so
    // the measurement does not depend on when this thread reads it.
    let end = Instant::now() + Duration::from_secs(2);
    let mut first = None;
    while first.is_none() && Instant::now() < end {
        first = h
            .motors(Duration::from_millis(20))
            .into_iter()
            .find(|(_, m)| m.mode == Mode::Failsafe);
    }
    let (hdr, m) = first.expect("a FAILSAFE MOTORS");
    assert_eq!(m.reason, Reason::PoseTimeout);
    assert_eq!(
        (m.pose_seq, m.t_sample_us),
        (0, 0),
        "sent by the timer, answering no pose"
    );
    let after_us = hdr.t_send_us - last_answer_us;
    eprintln!("first FAILSAFE MOTORS {after_us} us after the last pose was answered");
    // Crossed 50 ms after the last pose arrived; the MOTORS must leave within 20 ms of that.
    assert!(
        (49_000..=70_000).contains(&after_us),
        "FAILSAFE MOTORS {after_us} us after the last pose was answered"
    );
    // Not ENGAGED: MOTORS repeats at 10 Hz or faster with no pose arriving.
    let start = Instant::now();
    let mut times = vec![hdr.t_send_us];
    while start.elapsed() < Duration::from_millis(450) {
        for (hh, m) in h.motors(Duration::from_millis(20)) {
            assert_eq!(m.mode, Mode::Failsafe);
            times.push(hh.t_send_us);
        }
    }
    assert!(times.len() >= 4, "{times:?}");
    let s = h.finish();
    assert_eq!(s.transitions.len(), 2);
    assert_eq!(s.transitions[1].reason, Reason::PoseTimeout);
    let noticed = s.transitions[1].at_us - last_answer_us;
    assert!(
        (49_000..=70_000).contains(&noticed),
        "noticed {noticed} us after the last answer"
    );
}

#[test]
fn every_pose_is_answered_with_its_seq_and_hover_commands() {
    let mut h = Harness::start(relaxed(), pid);
    // While IDLE too: NaN controls, mode IDLE.
    let p = h.pose_at(HERE, 0.0);
    let seq = h.send_pose(&p);
    let m = h.answer(seq);
    assert_eq!((m.mode, m.t_sample_us), (Mode::Idle, p.t_sample_us));
    assert!(m.control.iter().all(|u| u.is_nan()));
    h.engage();
    let c = Config::embedded();
    let hover = (c.airframe.hover_voltage() - c.airframe.voltage_min)
        / (c.airframe.voltage_max - c.airframe.voltage_min);
    for _ in 0..20 {
        let p = h.pose_at(HERE, 0.0);
        let seq = h.send_pose(&p);
        let m = h.answer(seq);
        assert_eq!(
            (m.mode, m.reason, m.t_sample_us),
            (Mode::Engaged, Reason::None, p.t_sample_us)
        );
        for u in m.control {
            assert!(
                (f64::from(u) - hover).abs() < 0.02,
                "{:?} vs {hover}",
                m.control
            );
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let s = h.finish();
    assert!(s.engaged_cycles >= 20);
    // Ctrl-C while ENGAGED releases: the last transition is to IDLE.
    assert_eq!(s.final_mode, Mode::Engaged);
    assert_eq!(s.transitions.last().unwrap().to, Mode::Idle);
}

#[test]
fn invalid_pose_trips_failsafe() {
    for spoil in [
        |p: &mut Pose| p.valid &= !VALID_VELOCITY,
        |p: &mut Pose| p.position[1] = f32::NAN,
        |p: &mut Pose| p.angular_velocity[2] = f32::INFINITY,
    ] {
        let mut h = Harness::start(relaxed(), pid);
        h.engage();
        let mut p = h.pose_at(HERE, 0.0);
        spoil(&mut p);
        h.expect_trip(p, Mode::Failsafe, Reason::PoseInvalid);
        h.finish();
    }
}

#[test]
fn estimator_reset_trips_failsafe() {
    let mut h = Harness::start(relaxed(), pid);
    h.engage();
    h.reset_counter = 1;
    let p = h.pose_at(HERE, 0.0);
    h.expect_trip(p, Mode::Failsafe, Reason::EstimatorReset);
    h.finish();
}

#[test]
fn tilt_trips_failsafe_and_extreme_tilt_kills() {
    let mut h = Harness::start(relaxed(), pid);
    h.engage();
    let p = h.pose_at(HERE, 34.0);
    let seq = h.send_pose(&p);
    assert_eq!(h.answer(seq).mode, Mode::Engaged, "34 deg is under 35");
    let p = h.pose_at(HERE, 36.0);
    h.expect_trip(p, Mode::Failsafe, Reason::Tilt);
    h.finish();

    let mut h = Harness::start(relaxed(), pid);
    h.engage();
    let p = h.pose_at(HERE, 61.0);
    h.expect_trip(p, Mode::Killed, Reason::Tilt);
    h.finish();
}

#[test]
fn geofence_trips_failsafe() {
    let mut h = Harness::start(relaxed(), pid);
    h.engage();
    let p = h.pose_at([2.9, 0.0, -2.0], 0.0);
    let seq = h.send_pose(&p);
    assert_eq!(h.answer(seq).mode, Mode::Engaged, "inside the 3 m fence");
    let p = h.pose_at([0.0, 0.0, -3.6], 0.0);
    h.expect_trip(p, Mode::Failsafe, Reason::Geofence);
    h.finish();
}

#[test]
fn non_finite_policy_output_trips_failsafe() {
    let mut h = Harness::start(relaxed(), |_| Box::new(NanPolicy));
    h.engage();
    let p = h.pose_at(HERE, 0.0);
    h.expect_trip(p, Mode::Failsafe, Reason::PolicyOutput);
    h.finish();
}

#[test]
fn slow_cycles_trip_overrun() {
    let mut h = Harness::start(relaxed(), |c| Box::new(SlowPolicy(PidPolicy::nominal(c))));
    h.engage();
    let mut modes = Vec::new();
    for _ in 0..3 {
        let p = h.pose_at(HERE, 0.0);
        let seq = h.send_pose(&p);
        modes.push(h.answer(seq).mode);
    }
    // The third slow cycle's MOTORS still says ENGAGED; the overrun is found after it was
    // sent, and a FAILSAFE MOTORS follows at once.
    assert_eq!(modes, [Mode::Engaged; 3]);
    let m = h.motors(Duration::from_secs(1));
    assert!(
        m.iter()
            .any(|(_, m)| (m.mode, m.reason) == (Mode::Failsafe, Reason::Overrun)),
        "{m:?}"
    );
    let s = h.finish();
    assert_eq!(s.transitions.last().unwrap().reason, Reason::Overrun);
}

#[test]
fn kill_is_latched_against_every_other_command() {
    let mut h = Harness::start(relaxed(), pid);
    h.engage();
    let st = h.command(Cmd::Kill, [0.0; 3]);
    assert_eq!((st.mode, st.reason), (Mode::Killed, Reason::OperatorKill));
    let seq = h.feed(HERE, 60);
    assert_eq!(h.answer(seq).mode, Mode::Killed);
    for c in [Cmd::Reset, Cmd::Engage, Cmd::Release] {
        let st = h.command(c, [0.0; 3]);
        assert_eq!(
            (st.mode, st.reason),
            (Mode::Killed, Reason::OperatorKill),
            "{c}"
        );
    }
    // The final MOTORS on shutdown still says KILLED.
    let s = h.finish();
    assert_eq!(s.final_mode, Mode::Killed);
    let last = h.motors(Duration::from_millis(200));
    assert_eq!(last.last().unwrap().1.mode, Mode::Killed);
}

#[test]
fn release_returns_to_idle_and_engage_again() {
    let mut h = Harness::start(relaxed(), pid);
    h.engage();
    let st = h.command(Cmd::Release, [0.0; 3]);
    assert_eq!((st.mode, st.reason), (Mode::Idle, Reason::None));
    let seq = h.feed(HERE, 30);
    let m = h.answer(seq);
    assert_eq!(m.mode, Mode::Idle);
    assert!(m.control.iter().all(|u| u.is_nan()));
    h.engage();
    h.finish();
}

#[test]
fn failsafe_is_latched_until_reset() {
    let mut h = Harness::start(relaxed(), pid);
    h.engage();
    h.reset_counter = 3;
    let p = h.pose_at(HERE, 0.0);
    h.expect_trip(p, Mode::Failsafe, Reason::EstimatorReset);
    h.feed(HERE, 200);
    let st = h.command(Cmd::Engage, [0.0; 3]);
    assert_eq!(
        (st.mode, st.reason),
        (Mode::Failsafe, Reason::EstimatorReset),
        "refused"
    );
    let st = h.command(Cmd::Reset, [0.0; 3]);
    assert_eq!((st.mode, st.reason), (Mode::Idle, Reason::None));
    // The run of poses after the reset is long enough: engages again.
    h.engage();
    h.finish();
}

#[test]
fn refused_engage_and_set_target_through_wac_cmd() {
    let mut h = Harness::start(relaxed(), pid);
    // No pose yet: refused, and `wac cmd`'s verdict says so.
    let engage = Command {
        cmd: Cmd::Engage,
        param: [0.0; 3],
    };
    let r = cmd::send(h.fly, engage, Duration::from_secs(2)).unwrap();
    let st = r.status.expect("a STATUS");
    assert_eq!((st.mode, st.reason), (Mode::Idle, Reason::PoseTimeout));
    assert!(matches!(
        cmd::verdict(&engage, Some(&st)),
        Verdict::Refused(_)
    ));
    let target = Command {
        cmd: Cmd::SetTarget,
        param: [1.0, 0.0, -2.5],
    };
    let r = cmd::send(h.fly, target, Duration::from_secs(2)).unwrap();
    assert_eq!(cmd::verdict(&target, r.status.as_ref()), Verdict::Done);
    h.finish();
}

#[test]
fn status_goes_to_the_last_operator_at_10_hz() {
    let mut h = Harness::start(relaxed(), pid);
    h.command(Cmd::Reset, [0.0; 3]);
    let start = Instant::now();
    let mut n = 0;
    while start.elapsed() < Duration::from_millis(550) {
        if h.status(Duration::from_millis(50)).is_some() {
            n += 1;
        }
    }
    assert!((4..=8).contains(&n), "{n} STATUS in 550 ms");
    h.finish();
}

#[test]
fn foreign_senders_are_counted_never_obeyed() {
    // The vehicle is 127.0.0.2, the operator 127.0.0.3; 127.0.0.1 is a stranger.
    let Some(mut h) = Harness::start_on(relaxed(), pid, "127.0.0.2", "127.0.0.3", None) else {
        return;
    };
    let Some(stranger) = bind("127.0.0.1") else {
        return;
    };
    h.engage();
    let mut buf = [0u8; MAX_DATAGRAM_LEN];
    let kill = Message::Command(Command {
        cmd: Cmd::Kill,
        param: [0.0; 3],
    });
    // A stranger's KILL and POSE, the vehicle's KILL, the operator's POSE.
    stranger
        .send_to(encode(&kill, 1, 0, &mut buf), h.fly)
        .unwrap();
    let far = h.pose_at([0.0, 0.0, -9.0], 0.0);
    stranger
        .send_to(encode(&Message::Pose(far), 1, 0, &mut buf), h.fly)
        .unwrap();
    h.vehicle
        .send_to(encode(&kill, 1, 0, &mut buf), h.fly)
        .unwrap();
    h.operator
        .send_to(encode(&Message::Pose(far), 1, 0, &mut buf), h.fly)
        .unwrap();
    // Still ENGAGED, answering the real vehicle.
    let seq = h.feed(HERE, 60);
    assert_eq!(h.answer(seq).mode, Mode::Engaged);
    let st = h.command(Cmd::SetTarget, HERE);
    assert_eq!(st.mode, Mode::Engaged);
    assert_eq!(st.rx_foreign, 4, "{st:?}");
    let s = h.finish();
    assert_eq!(s.counters.rx_foreign, 4);
    assert!(!s.transitions.iter().any(|t| t.to == Mode::Killed));
}

#[test]
fn flight_log_holds_every_topic_and_the_mode_changes() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("fly.mcap");
    let mut h =
        Harness::start_on(relaxed(), pid, "127.0.0.1", "127.0.0.1", Some(path.clone())).unwrap();
    h.engage();
    // Long enough for a few periodic STATUS and link records.
    h.feed(HERE, 350);
    h.reset_counter = 1;
    let p = h.pose_at(HERE, 0.0);
    h.expect_trip(p, Mode::Failsafe, Reason::EstimatorReset);
    let s = h.finish();
    let log = s.log.expect("a log");
    assert_eq!(log.dropped, 0);
    // Every topic of the log's own list (docs/protocol.md §9 names them), and no other.
    for topic in TOPICS {
        assert!(
            log.per_topic.get(topic).copied().unwrap_or(0) > 0,
            "{topic}: {log:?}"
        );
    }
    assert!(
        log.per_topic.keys().all(|t| TOPICS.contains(&t.as_str())),
        "{log:?}"
    );
    // The hover report of the logged flight.
    let r = wac::fly::flight_report::report_mcap(&path, &Config::embedded()).unwrap();
    assert!(r.from_engage);
    assert!(
        r.alarms()
            .iter()
            .any(|e| e.what.contains("ESTIMATOR_RESET")),
        "{:?}",
        r.events
    );
}
