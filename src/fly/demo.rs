//! `wac demo`: `wac fly`, `wac sitl` and an ENGAGE on loopback, in one process, ending with
//! the hover report.
//!
//! Three threads: the flight loop ([`Runner`]), the simulated vehicle ([`Sitl`]) and the
//! operator (the calling thread), which waits `engage_after_s` (the ENGAGE checks need
//! `fly.engage_min_pose_ms` of poses) and sends ENGAGE through [`crate::fly::cmd`], exactly as
//! `wac cmd engage` would. The vehicle ends its run when the report window after ENGAGE is
//! over; then the flight loop is stopped (it releases the vehicle and finishes its log).
//! Both sockets bind ephemeral ports on 127.0.0.1 ([`loopback`]), so a demo never collides
//! with a `wac fly` or `wac sitl` already running on the configured ports.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::time::{Duration, Instant};

use crate::config::{Config, LinkKind};
use crate::error::{Error, Result};
use crate::fly::clock::Clock;
use crate::fly::cmd::{self, Reply, Verdict};
use crate::fly::link::Link;
use crate::fly::protocol::{Cmd, Command, Reason};
use crate::fly::runner::{FlyOptions, FlySummary, Runner};
use crate::fly::sitl::{Sitl, SitlOptions, SitlSummary};
use crate::policy::Policy;

/// How the demo runs.
#[derive(Clone, Debug)]
pub struct DemoOptions {
    /// Hover report window after ENGAGE, s (default `sitl.report_duration_s`).
    pub window_s: Option<f64>,
    /// Simulated seconds per wall second of the vehicle (1: real time).
    pub pace: f64,
    /// Wall time from the start to the ENGAGE, s.
    pub engage_after_s: f64,
    /// The flight log of `wac fly`.
    pub fly_log: Option<PathBuf>,
    /// The ground-truth log of `wac sitl`.
    pub sitl_log: Option<PathBuf>,
}

impl Default for DemoOptions {
    fn default() -> Self {
        DemoOptions {
            window_s: None,
            pace: 1.0,
            engage_after_s: 1.0,
            fly_log: None,
            sitl_log: None,
        }
    }
}

/// What the demo did.
#[derive(Debug)]
pub struct DemoResult {
    /// The vehicle's run, with the hover report.
    pub sitl: SitlSummary,
    /// The flight loop's run.
    pub fly: FlySummary,
    /// The answer to ENGAGE.
    pub engage: Reply,
}

impl DemoResult {
    /// The answer to ENGAGE, the hover report and the loop's numbers, for the terminal.
    pub fn text(&self) -> String {
        let engage = Command {
            cmd: Cmd::Engage,
            param: [0.0; 3],
        };
        let l = &self.fly.engaged_latency;
        let px4 = match &self.sitl.px4 {
            Some(p) => format!(
                "emulated PX4: ActuatorMotors applied {}, outside offboard {}, commands {}, ends in {}\n",
                p.motors_applied,
                p.motors_outside_offboard,
                p.commands,
                crate::fly::px4::msgs::nav_state_name(p.nav_state)
            ),
            None => String::new(),
        };
        let mut t = format!(
            "{}\n{}wac fly: {} cycles ({} engaged), pose arrival to MOTORS sent {}; \
             vehicle: {} steps, flight controller {}\n",
            cmd::describe(&engage, &self.engage),
            self.sitl.report.text(),
            self.fly.cycles,
            self.fly.engaged_cycles,
            l.text(),
            self.sitl.steps,
            self.sitl.fc_mode.name()
        );
        t += &px4;
        if let Some((_, io)) = &self.fly.px4 {
            let l = &io.odometry_to_motors;
            t += &format!(
                "px4 link: odometry arrival to ActuatorMotors published {} \
                 ({} samples), {} problem(s) reported\n",
                l.text(),
                l.count,
                io.problems.len()
            );
        }
        t
    }
}

/// A copy of `config` wired for loopback on ephemeral ports, with both sockets bound:
/// (config, fly's link, sitl's link). `fly.vehicle`, `sitl.fly` and `sitl.bind` name the
/// bound ports; operators are `127.0.0.1`; STATUS goes to the last operator.
pub fn loopback(config: &Config) -> Result<(Config, Link, Link)> {
    let mut c = config.clone();
    c.fly.bind = "127.0.0.1:0".into();
    c.fly.vehicle = "127.0.0.1:1".into();
    c.fly.operators = vec!["127.0.0.1".into()];
    c.fly.status_to = String::new();
    c.sitl.bind = "127.0.0.1:0".into();
    c.sitl.fly = "127.0.0.1:1".into();
    let fly_link = Runner::bind(&c)?;
    let sitl_link = Sitl::bind(&c)?;
    c.fly.bind = fly_link.local_addr().to_string();
    c.fly.vehicle = sitl_link.local_addr().to_string();
    c.sitl.bind = c.fly.vehicle.clone();
    c.sitl.fly = c.fly.bind.clone();
    Ok((c, fly_link, sitl_link))
}

/// When the default push of `wac demo` comes, simulated seconds from the vehicle's start:
/// a few seconds after the ENGAGE (about `engage_after_s * pace` on the vehicle's clock), so
/// that the report shows the controller recover from it. `None` when the configuration
/// already places a gust (`sitl.gust_at_s >= 0`) or the window is too short to show one.
/// The push is the configured `[sitl]` gust (`gust_force_n` for `gust_s`). Not on the PX4
/// link (`--link px4`) yet: how its loop copes with the push is not measured (on the loaded
/// machine of issue 14 that demo landed with and without it, main's binary too).
pub fn default_push_at(config: &Config, opts: &DemoOptions) -> Option<f64> {
    let window_s = opts.window_s.unwrap_or(config.sitl.report_duration_s);
    let after_engage = (0.2 * window_s).min(3.0);
    if config.fly.link == LinkKind::Px4
        || config.sitl.gust_at_s >= 0.0
        || window_s < (2.0 * config.sitl.gust_s + 1.0).max(4.0)
    {
        return None;
    }
    Some(opts.engage_after_s * opts.pace + after_engage)
}

/// Run the demo: `make_policy` builds what `wac fly` flies (on the flight loop's thread);
/// `stop` (SIGINT) ends it early.
pub fn run<F>(
    config: &Config,
    make_policy: F,
    opts: &DemoOptions,
    stop: &(dyn Fn() -> bool + Sync),
) -> Result<DemoResult>
where
    F: FnOnce(&Config) -> Result<Box<dyn Policy>> + Send,
{
    let (mut c, fly_link, sitl_link) = loopback(config)?;
    let px4 = c.fly.link == LinkKind::Px4;
    if px4 {
        // Both DDS participants on loopback, in a namespace of their own, so that a demo
        // never talks to a real PX4's agent (or another demo) on the same domain.
        static DEMOS: AtomicU32 = AtomicU32::new(0);
        c.px4.interface = "127.0.0.1".into();
        c.px4.namespace = format!(
            "wac_demo_{}_{}",
            std::process::id(),
            DEMOS.fetch_add(1, Ordering::Relaxed)
        );
    }
    let clock = Clock::new();
    let fly_addr = fly_link.local_addr();
    let fly_stop = AtomicBool::new(false);
    let sitl_stop = AtomicBool::new(false);
    let window_s = opts.window_s.unwrap_or(c.sitl.report_duration_s);
    // A bound on the vehicle's run, should the ENGAGE never take effect.
    let max_s = (opts.engage_after_s + 2.0) * opts.pace.max(1.0)
        + window_s
        + 5.0
        + if px4 {
            (ENGAGE_RETRY_S + 3.0) * opts.pace.max(1.0)
        } else {
            0.0
        };
    std::thread::scope(|scope| {
        let c = &c;
        let fly = scope.spawn(|| -> Result<FlySummary> {
            let policy = make_policy(c)?;
            let fopts = FlyOptions {
                log: opts.fly_log.clone(),
                target: None,
                clock: Some(clock),
            };
            let runner = Runner::with_link(c, policy, fly_link, fopts)?;
            runner.run(&|| fly_stop.load(Ordering::Relaxed) || stop())
        });
        let sitl = scope.spawn(|| -> Result<SitlSummary> {
            let sopts = SitlOptions {
                window_s: Some(window_s),
                max_s: Some(max_s),
                pace: opts.pace,
                log: opts.sitl_log.clone(),
                clock: Some(clock),
            };
            let stop = || sitl_stop.load(Ordering::Relaxed) || stop();
            if c.fly.link == LinkKind::Px4 {
                drop(sitl_link);
                crate::fly::px4::sitl::Px4Sitl::new(c, sopts)?.run(&stop)
            } else {
                Sitl::with_link(c, sitl_link, sopts)?.run(&stop)
            }
        });
        let retry_s = if px4 { ENGAGE_RETRY_S } else { 0.0 };
        let engage = operator(fly_addr, opts.engage_after_s, retry_s, stop, &sitl_stop);
        let sitl = sitl.join();
        fly_stop.store(true, Ordering::Relaxed);
        let fly = fly.join();
        let join = |what: &str| Error::Other(format!("the {what} thread panicked"));
        let fly = fly.map_err(|_| join("wac fly"))??;
        let sitl = sitl.map_err(|_| join("wac sitl"))??;
        Ok(DemoResult {
            sitl,
            fly,
            engage: engage?,
        })
    })
}

/// Over the PX4 link the demo's operator sends ENGAGE again, for this long after the first,
/// while it is refused because DDS discovery or the vehicle's first status is not there yet
/// (POSE_TIMEOUT, VEHICLE), s.
pub const ENGAGE_RETRY_S: f64 = 5.0;

/// Wait `after_s`, send ENGAGE (again every half second for `retry_s` while refused for
/// POSE_TIMEOUT or VEHICLE); a refused or unanswered ENGAGE stops the vehicle.
fn operator(
    to: std::net::SocketAddr,
    after_s: f64,
    retry_s: f64,
    stop: &(dyn Fn() -> bool + Sync),
    sitl_stop: &AtomicBool,
) -> Result<Reply> {
    let start = Instant::now();
    while start.elapsed().as_secs_f64() < after_s && !stop() {
        std::thread::sleep(Duration::from_millis(10));
    }
    let engage = Command {
        cmd: Cmd::Engage,
        param: [0.0; 3],
    };
    let first = Instant::now();
    let mut reply = cmd::send(to, engage, Duration::from_millis(500));
    while first.elapsed().as_secs_f64() < retry_s && !stop() {
        let again = matches!(&reply, Ok(r) if r.status.is_some_and(|s| {
            s.mode == crate::fly::protocol::Mode::Idle
                && matches!(s.reason, Reason::PoseTimeout | Reason::Vehicle)
        }));
        if !again {
            break;
        }
        std::thread::sleep(Duration::from_millis(500));
        reply = cmd::send(to, engage, Duration::from_millis(500));
    }
    let ok = matches!(&reply, Ok(r) if cmd::verdict(&engage, r.status.as_ref()) == Verdict::Done);
    if !ok {
        sitl_stop.store(true, Ordering::Relaxed);
    }
    reply
}
