//! The nominal PID flies the hover task: from 100 seeded random kicks (the kicks of
//! `wac sim --controller pid --seed 0..99`), 1000 steps each, no crash in any, and averaged over
//! steps 200-1000 of all episodes, |z - target| under 0.1 m and the horizontal distance from the
//! start point under 0.5 m.

use wac::config::Config;
use wac::policy::{PidPolicy, Policy};
use wac::seeding;
use wac::task::HoverTask;

#[test]
fn nominal_pid_hovers_from_100_random_kicks() {
    let config = Config::embedded();
    let mut task = HoverTask::new(&config);
    let mut pid = PidPolicy::nominal(&config);
    let (mut crashes, mut n, mut dz, mut dxy, mut ret) = (0, 0usize, 0.0, 0.0, 0.0);
    let mut worst_dxy: f64 = 0.0;
    for seed in 0..100 {
        let mut obs = task.reset(&mut seeding::stream(seed, "sim-kick"));
        pid.reset();
        loop {
            let s = task.step(&pid.act(&obs)).expect("finite PID output");
            ret += s.reward;
            obs = s.obs;
            if task.t() >= 200 {
                let p = task.quad.state.p;
                dz += (task.height() - config.task.target_height).abs();
                let h = p.x.hypot(p.y);
                dxy += h;
                worst_dxy = worst_dxy.max(h);
                n += 1;
            }
            if s.terminated {
                crashes += 1;
            }
            if s.done() {
                break;
            }
        }
    }
    let (dz, dxy) = (dz / n as f64, dxy / n as f64);
    println!(
        "nominal PID, 100 episodes: crashes {crashes}, mean return {:.1}, steps 200-1000: mean |z - target| {dz:.4} m, mean horizontal distance {dxy:.4} m (max {worst_dxy:.3} m)",
        ret / 100.0
    );
    assert_eq!(crashes, 0);
    assert!(dz < 0.1, "mean |z - target| {dz}");
    assert!(dxy < 0.5, "mean horizontal distance {dxy}");
}
