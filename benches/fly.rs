//! The flight loop's latency: from a POSE datagram's arrival to the MOTORS datagram leaving.
//!
//! 1. `paced`: `wac fly` (the real [`Runner`], nominal PID, ENGAGED, flight log on) on its own
//!    thread; a vehicle socket sends POSE at 100 Hz over loopback for `WAC_FLY_BENCH_POSES`
//!    poses (default 1000, 10 s). Reported: the loop's own measurement (pose arrival in user
//!    space to MOTORS sent, the STATUS `last_loop_us`), p50 and p99, and the vehicle's round
//!    trip (POSE sent to MOTORS received, which adds both loopback traversals and the
//!    wake-ups), p50 and p99. Target: loop p99 under 200 us.
//! 2. criterion `fly/cycle`: one control cycle on the calling thread ([`Runner::on_pose`]:
//!    supervisor, observation, PID, shaping, encode, send), log off.
//! 3. criterion `fly/round_trip`: POSE sent to MOTORS received, back to back (not paced).

use std::net::UdpSocket;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use criterion::Criterion;
use std::hint::black_box;
use wac::config::Config;
use wac::fly::clock::{Clock, LatencyHistogram};
use wac::fly::protocol::{Cmd, Command, MAX_DATAGRAM_LEN, Message, Mode, Pose, decode, encode};
use wac::fly::runner::{FlyOptions, FlySummary, Runner};
use wac::policy::PidPolicy;

fn pose(clock: &Clock, k: u32) -> Pose {
    Pose {
        velocity: [0.0, 0.05, 0.0],
        ..Pose::still(clock.now_us(), [0.01 * (k % 5) as f32, 0.0, -2.0], 0.0)
    }
}

/// A running `wac fly`, engaged, and the vehicle socket talking to it.
struct Flying {
    vehicle: UdpSocket,
    fly: std::net::SocketAddr,
    clock: Clock,
    stop: Arc<AtomicBool>,
    handle: std::thread::JoinHandle<FlySummary>,
    seq: u32,
}

impl Flying {
    fn start(log: Option<std::path::PathBuf>) -> Flying {
        let vehicle = UdpSocket::bind("127.0.0.1:0").unwrap();
        vehicle
            .set_read_timeout(Some(Duration::from_secs(1)))
            .unwrap();
        let mut c = Config::embedded();
        c.fly.bind = "127.0.0.1:0".into();
        c.fly.vehicle = vehicle.local_addr().unwrap().to_string();
        // Criterion pauses between phases: no pose timeout while it analyses.
        c.fly.pose_timeout_ms = 60_000;
        c.fly.seq_forget_ms = 60_000;
        c.fly.engage_min_pose_ms = 50;
        let link = Runner::bind(&c).unwrap();
        let fly = link.local_addr();
        let clock = Clock::new();
        let stop = Arc::new(AtomicBool::new(false));
        let s = Arc::clone(&stop);
        let handle = std::thread::spawn(move || {
            let opts = FlyOptions {
                log,
                target: None,
                clock: Some(clock),
            };
            Runner::with_link(&c, Box::new(PidPolicy::nominal(&c)), link, opts)
                .unwrap()
                .run(&|| s.load(Ordering::Relaxed))
                .unwrap()
        });
        let mut f = Flying {
            vehicle,
            fly,
            clock,
            stop,
            handle,
            seq: 0,
        };
        for _ in 0..10 {
            f.round_trip();
            std::thread::sleep(Duration::from_millis(10));
        }
        let op = UdpSocket::bind("127.0.0.1:0").unwrap();
        let mut buf = [0u8; MAX_DATAGRAM_LEN];
        let engage = Message::Command(Command {
            cmd: Cmd::Engage,
            param: [0.0; 3],
        });
        op.send_to(encode(&engage, 1, 0, &mut buf), fly).unwrap();
        let mut rx = [0u8; 256];
        let (n, _) = op.recv_from(&mut rx).unwrap();
        match decode(&rx[..n]).map(|d| d.message) {
            Ok(Message::Status(s)) if s.mode == Mode::Engaged => {}
            other => panic!("ENGAGE: {other:?}"),
        }
        f
    }

    /// POSE out, its MOTORS back: the round trip, us, and the mode it carried.
    fn round_trip(&mut self) -> (u64, Mode) {
        self.seq += 1;
        let mut buf = [0u8; MAX_DATAGRAM_LEN];
        let mut rx = [0u8; 256];
        let b = encode(
            &Message::Pose(pose(&self.clock, self.seq)),
            self.seq,
            0,
            &mut buf,
        );
        let t0 = Instant::now();
        self.vehicle.send_to(b, self.fly).unwrap();
        loop {
            let (n, _) = self.vehicle.recv_from(&mut rx).expect("a MOTORS");
            if let Ok(d) = decode(&rx[..n])
                && let Message::Motors(m) = d.message
                && m.pose_seq == self.seq
            {
                return (t0.elapsed().as_micros() as u64, m.mode);
            }
        }
    }

    fn finish(self) -> FlySummary {
        self.stop.store(true, Ordering::Relaxed);
        self.handle.join().unwrap()
    }
}

fn paced() {
    let n: u32 = std::env::var("WAC_FLY_BENCH_POSES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1000);
    if n == 0 {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let mut f = Flying::start(Some(dir.path().join("bench.mcap")));
    let mut rtt = LatencyHistogram::new();
    let start = Instant::now();
    for k in 0..n {
        let due = start + Duration::from_millis(10) * k;
        if let Some(w) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(w);
        }
        let (us, mode) = f.round_trip();
        assert_eq!(mode, Mode::Engaged);
        rtt.record(us);
    }
    let s = f.finish();
    let l = s.engaged_latency;
    let r = rtt.summary();
    println!(
        "fly/paced_100hz: {n} poses over loopback, log on\n  \
         loop (pose arrival -> MOTORS sent): p50 {} us, p99 {} us, max {} us, mean {:.1} us ({} cycles)\n  \
         vehicle round trip (POSE sent -> MOTORS received): p50 {} us, p99 {} us, max {} us\n  \
         log: {} messages, {} dropped",
        l.p50_us,
        l.p99_us,
        l.max_us,
        l.mean_us,
        l.count,
        r.p50_us,
        r.p99_us,
        r.max_us,
        s.log.as_ref().map_or(0, |g| g.messages),
        s.log.as_ref().map_or(0, |g| g.dropped),
    );
}

fn bench(c: &mut Criterion) {
    // One cycle on this thread: the runner's hot function, sending to a socket nobody reads
    // (the kernel drops what overflows).
    let sink = UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut cfg = Config::embedded();
    cfg.fly.bind = "127.0.0.1:0".into();
    cfg.fly.vehicle = sink.local_addr().unwrap().to_string();
    cfg.fly.pose_timeout_ms = 1000;
    cfg.fly.engage_min_pose_ms = 1;
    let mut runner = Runner::with_link(
        &cfg,
        Box::new(PidPolicy::nominal(&cfg)),
        Runner::bind(&cfg).unwrap(),
        FlyOptions::default(),
    )
    .unwrap();
    let clock = runner.clock();
    let from = sink.local_addr().unwrap();
    let mut k = 0u32;
    for _ in 0..5 {
        k += 1;
        runner.on_pose(clock.now_us(), k, &pose(&clock, k));
        std::thread::sleep(Duration::from_millis(1));
    }
    let engage = Command {
        cmd: Cmd::Engage,
        param: [0.0; 3],
    };
    runner.on_command(clock.now_us(), from, 1, &engage);
    assert_eq!(runner.supervisor().mode(), Mode::Engaged);
    c.bench_function("fly/cycle", |b| {
        b.iter(|| {
            k += 1;
            let p = pose(&clock, k);
            runner.on_pose(clock.now_us(), k, black_box(&p));
        })
    });
    assert_eq!(runner.supervisor().mode(), Mode::Engaged);

    let mut f = Flying::start(None);
    let mut not_engaged = 0u64;
    c.bench_function("fly/round_trip", |b| {
        b.iter(|| {
            let (us, mode) = f.round_trip();
            not_engaged += u64::from(mode != Mode::Engaged);
            black_box(us)
        })
    });
    assert_eq!(not_engaged, 0, "every round trip answered ENGAGED");
    f.finish();
}

fn main() {
    paced();
    let mut c = Criterion::default().configure_from_args();
    bench(&mut c);
    c.final_summary();
}
