//! A control cycle of `wac fly` allocates nothing: a counting global allocator (per thread)
//! watches [`Runner::turn`] handle POSE after POSE, IDLE and ENGAGED, with the flight log on
//! and STATUS going out at 10 Hz. The log's own threads allocate (they build JSON); they are
//! not the control thread and are not counted.

use std::net::UdpSocket;
use std::time::Duration;

use wac::config::Config;
use wac::fly::clock::Clock;
use wac::fly::protocol::{Cmd, Command, MAX_DATAGRAM_LEN, Message, Mode, Pose, decode, encode};
use wac::fly::runner::{FlyOptions, Runner};
use wac::policy::PidPolicy;

#[path = "common/counting.rs"]
mod counting;
use counting::allocations;

#[test]
fn a_control_cycle_allocates_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let vehicle = UdpSocket::bind("127.0.0.1:0").unwrap();
    let operator = UdpSocket::bind("127.0.0.1:0").unwrap();
    vehicle.set_nonblocking(true).unwrap();
    let mut c = Config::embedded();
    c.fly.bind = "127.0.0.1:0".into();
    c.fly.vehicle = vehicle.local_addr().unwrap().to_string();
    c.fly.engage_min_pose_ms = 100;
    c.fly.pose_timeout_ms = 1000;
    let clock = Clock::new();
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
    let mut seq = 0u32;
    let mut cycle = |runner: &mut Runner, count: bool| -> u64 {
        let mut buf = [0u8; MAX_DATAGRAM_LEN];
        let mut rx = [0u8; 256];
        seq += 1;
        let pose = Pose {
            velocity: [0.0, 0.1, 0.0],
            ..Pose::still(
                clock.now_us(),
                [0.01 * f32::from(seq as u16 % 7), 0.0, -2.0],
                0.0,
            )
        };
        let b = encode(&Message::Pose(pose), seq, clock.now_us(), &mut buf);
        vehicle.send_to(b, fly).unwrap();
        let n = if count {
            allocations(|| runner.turn(100_000).unwrap()).1
        } else {
            runner.turn(100_000).unwrap();
            0
        };
        while vehicle.recv_from(&mut rx).is_ok() {}
        std::thread::sleep(Duration::from_millis(2));
        n
    };
    // Warm up while IDLE (first sends, first log records), then count IDLE cycles.
    for _ in 0..80 {
        cycle(&mut runner, false);
    }
    let idle: u64 = (0..50).map(|_| cycle(&mut runner, true)).sum();
    // ENGAGE from the operator (so STATUS goes out at 10 Hz from now on).
    let mut buf = [0u8; MAX_DATAGRAM_LEN];
    let mut rx = [0u8; 256];
    let engage = Command {
        cmd: Cmd::Engage,
        param: [0.0; 3],
    };
    operator
        .send_to(encode(&Message::Command(engage), 1, 0, &mut buf), fly)
        .unwrap();
    runner.turn(100_000).unwrap();
    assert_eq!(runner.supervisor().mode(), Mode::Engaged);
    let (n, _) = operator.recv_from(&mut rx).unwrap();
    assert!(decode(&rx[..n]).is_ok());
    for _ in 0..20 {
        cycle(&mut runner, false);
    }
    let engaged: u64 = (0..300).map(|_| cycle(&mut runner, true)).sum();
    assert_eq!(runner.supervisor().mode(), Mode::Engaged);
    assert!(runner.counters().rx_pose_ok() >= 450);
    assert_eq!(
        (idle, engaged),
        (0, 0),
        "allocations in IDLE and ENGAGED cycles"
    );
    let s = runner.shutdown("stop").unwrap();
    let log = s.log.unwrap();
    assert_eq!(log.dropped, 0);
    assert!(
        log.per_topic["/fly/status"] > 5,
        "STATUS went out during the counted cycles"
    );
}
