//! A control cycle of `wac fly` over the PX4 link allocates nothing on the control thread: a
//! counting global allocator (per thread) watches [`Runner::turn`] take VehicleOdometry from
//! the DDS I/O thread and hand ActuatorMotors and the proof of life back, IDLE and ENGAGED,
//! with the flight log on and STATUS going out at 10 Hz. The emulated PX4 (`wac sitl --link
//! px4`) flies on a thread of its own; it, the DDS I/O thread (rustdds allocates) and the log's
//! threads are not the control thread and are not counted.

use std::net::UdpSocket;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use wac::config::{Config, LinkKind};
use wac::fly::clock::Clock;
use wac::fly::protocol::{Cmd, Command, MAX_DATAGRAM_LEN, Message, Mode, encode};
use wac::fly::px4::sitl::Px4Sitl;
use wac::fly::runner::{FlyOptions, Runner};
use wac::fly::sitl::SitlOptions;
use wac::policy::PidPolicy;

#[path = "common/counting.rs"]
mod counting;
use counting::allocations;

#[test]
fn a_px4_control_cycle_allocates_nothing_on_the_control_thread() {
    let dir = tempfile::tempdir().unwrap();
    let operator = UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut c = Config::embedded();
    c.fly.link = LinkKind::Px4;
    c.fly.bind = "127.0.0.1:0".into();
    c.px4.namespace = format!("alloc{}", std::process::id());
    c.px4.domain_id = 3;
    let clock = Clock::new();
    let stop = AtomicBool::new(false);
    std::thread::scope(|s| {
        let vehicle = s.spawn(|| {
            let opts = SitlOptions {
                window_s: Some(30.0),
                max_s: Some(30.0),
                clock: Some(clock),
                ..Default::default()
            };
            Px4Sitl::new(&c, opts)
                .unwrap()
                .run(&|| stop.load(Ordering::Relaxed))
                .unwrap()
        });
        let opts = FlyOptions {
            log: Some(dir.path().join("fly.mcap")),
            target: None,
            clock: Some(clock),
        };
        let mut runner = Runner::with_link(
            &c,
            Box::new(PidPolicy::nominal(&c)),
            Runner::bind(&c).unwrap(),
            opts,
        )
        .unwrap();
        let fly = runner.local_addr();
        let run_for = |runner: &mut Runner, secs: f64, count: bool| -> (u64, u64) {
            let (mut n, mut turns) = (0, 0);
            let end = Instant::now() + Duration::from_secs_f64(secs);
            while Instant::now() < end {
                if count {
                    n += allocations(|| runner.turn(20_000).unwrap()).1;
                } else {
                    runner.turn(20_000).unwrap();
                }
                turns += 1;
            }
            (n, turns)
        };
        // Discovery and the first status (uncounted), then IDLE cycles.
        run_for(&mut runner, 2.0, false);
        let (idle, _) = run_for(&mut runner, 1.0, true);
        let mut buf = [0u8; MAX_DATAGRAM_LEN];
        let engage = Command {
            cmd: Cmd::Engage,
            param: [0.0; 3],
        };
        operator
            .send_to(encode(&Message::Command(engage), 1, 0, &mut buf), fly)
            .unwrap();
        let end = Instant::now() + Duration::from_secs(8);
        while runner.supervisor().mode() != Mode::Engaged && Instant::now() < end {
            runner.turn(20_000).unwrap();
        }
        assert_eq!(
            runner.supervisor().mode(),
            Mode::Engaged,
            "{:?}",
            runner.supervisor().reason()
        );
        run_for(&mut runner, 0.3, false);
        let rx0 = runner.counters().rx_pose_ok();
        let (engaged, turns) = run_for(&mut runner, 2.0, true);
        assert_eq!(runner.supervisor().mode(), Mode::Engaged);
        let poses = runner.counters().rx_pose_ok() - rx0;
        assert!(
            poses >= 100,
            "{poses} odometry samples in 2 s ({turns} turns)"
        );
        assert_eq!(
            (idle, engaged),
            (0, 0),
            "allocations in IDLE and ENGAGED cycles"
        );
        let s = runner.shutdown("stop").unwrap();
        stop.store(true, Ordering::Relaxed);
        let v = vehicle.join().unwrap();
        let (pc, _) = s.px4.unwrap();
        assert!(pc.tx_motors >= 100, "{pc:?}");
        assert_eq!(v.px4.unwrap().motors_outside_offboard, 0);
        assert!(s.log.unwrap().per_topic["/fly/status"] > 5);
    });
}
