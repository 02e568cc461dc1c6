//! `[fly]` and `[sitl]`: the flight loop's addresses, rates, mode machine and failsafes, and
//! the simulated vehicle with its fault injection.

use std::net::{IpAddr, SocketAddr};

use serde::{Deserialize, Serialize};

use super::{Airframe, Validator};
use crate::error::{Error, Result};

/// Parse a socket address `IP:PORT` of the config (for the accessors after validation).
fn socket_addr(key: &str, text: &str) -> Result<SocketAddr> {
    text.trim().parse().map_err(|_| {
        Error::Config(format!(
            "{key} = \"{text}\": not a socket address IP:PORT (for example 127.0.0.1:14600)"
        ))
    })
}

/// Parse an IP address of the config.
fn ip_addr(key: &str, text: &str) -> Result<IpAddr> {
    text.trim().parse().map_err(|_| {
        Error::Config(format!(
            "{key} = \"{text}\": not an IP address (for example 127.0.0.1)"
        ))
    })
}

/// Record a problem unless `text` is a socket address.
fn check_socket_addr(v: &mut Validator, key: &str, text: &str) {
    v.check(
        key,
        format!("\"{text}\""),
        text.trim().parse::<SocketAddr>().is_ok(),
        "must be a socket address IP:PORT (for example 127.0.0.1:14600)",
    );
}

/// The longest duration a `*_ms` key may hold: one hour (keeps every microsecond count far
/// from overflow).
const MAX_MS: u64 = 3_600_000;

/// `wac fly`: addresses, rates and every threshold of the WACL v1 mode machine and failsafes
/// (docs/protocol.md §4, §6). Durations in ms, angles in degrees, distances in m.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FlyConfig {
    /// The vehicle link: WACL v1 over UDP, or PX4's uXRCE-DDS topics (`[px4]`). Either way
    /// COMMAND and STATUS stay on the operator's UDP socket (`bind`).
    pub link: super::LinkKind,
    /// The one UDP address `wac fly` binds, IP:PORT.
    pub bind: String,
    /// The vehicle (bridge or `wac sitl`), IP:PORT: MOTORS go here, POSE is accepted only from
    /// this IP.
    pub vehicle: String,
    /// IP addresses allowed to send COMMAND.
    pub operators: Vec<String>,
    /// Where STATUS goes, IP:PORT; empty: to the sender of the last accepted COMMAND.
    pub status_to: String,
    /// Control period, ms: a cycle slower than this is an overrun. Must equal
    /// `airframe.control_dt`, the step the policy was trained at.
    pub control_period_ms: u64,
    /// STATUS rate, Hz (STATUS is also sent on every mode change).
    pub status_rate_hz: f64,
    /// Rate at which MOTORS repeats while not ENGAGED and no POSE arrives, Hz (>= 10).
    pub motors_repeat_hz: f64,
    /// No fresh valid POSE for longer than this while ENGAGED: FAILSAFE POSE_TIMEOUT, ms.
    pub pose_timeout_ms: u64,
    /// ENGAGE needs valid poses without a gap longer than `pose_timeout_ms` for this long, ms.
    pub engage_min_pose_ms: u64,
    /// ENGAGE needs the tilt under this, degrees.
    pub engage_max_tilt_deg: f64,
    /// Tilt over this while ENGAGED: FAILSAFE TILT, degrees.
    pub tilt_failsafe_deg: f64,
    /// Tilt over this while ENGAGED: KILLED TILT, degrees.
    pub tilt_kill_deg: f64,
    /// Geofence half-width around the target along each horizontal axis, m.
    pub fence_xy_m: f64,
    /// Geofence half-height around the target, m.
    pub fence_z_m: f64,
    /// This many control cycles in a row slower than the control period: FAILSAFE OVERRUN.
    pub overrun_count: u32,
    /// Largest change of a motor command per cycle while ENGAGED (command range 0..1).
    pub slew_per_cycle: f64,
    /// A POSE whose quaternion norm is further than this from 1 is invalid.
    pub quat_norm_tolerance: f64,
    /// A sender silent for longer than this is treated as new by the sequence filter (its
    /// next message is accepted whatever its seq), ms. At least `pose_timeout_ms`.
    pub seq_forget_ms: u64,
}

impl FlyConfig {
    /// The bind address.
    pub fn bind_addr(&self) -> Result<SocketAddr> {
        socket_addr("fly.bind", &self.bind)
    }

    /// The vehicle's address.
    pub fn vehicle_addr(&self) -> Result<SocketAddr> {
        socket_addr("fly.vehicle", &self.vehicle)
    }

    /// The operators' IP addresses.
    pub fn operator_ips(&self) -> Result<Vec<IpAddr>> {
        self.operators
            .iter()
            .enumerate()
            .map(|(i, s)| ip_addr(&format!("fly.operators[{i}]"), s))
            .collect()
    }

    /// The configured STATUS address, if any.
    pub fn status_addr(&self) -> Result<Option<SocketAddr>> {
        if self.status_to.trim().is_empty() {
            Ok(None)
        } else {
            socket_addr("fly.status_to", &self.status_to).map(Some)
        }
    }

    /// `control_period_ms` in us.
    pub fn control_period_us(&self) -> u64 {
        self.control_period_ms * 1000
    }

    /// `pose_timeout_ms` in us.
    pub fn pose_timeout_us(&self) -> u64 {
        self.pose_timeout_ms * 1000
    }

    /// `engage_min_pose_ms` in us.
    pub fn engage_min_pose_us(&self) -> u64 {
        self.engage_min_pose_ms * 1000
    }

    /// `seq_forget_ms` in us.
    pub fn seq_forget_us(&self) -> u64 {
        self.seq_forget_ms * 1000
    }

    /// The STATUS period, us.
    pub fn status_period_us(&self) -> u64 {
        (1e6 / self.status_rate_hz).round() as u64
    }

    /// The MOTORS repeat period while not ENGAGED, us.
    pub fn motors_repeat_period_us(&self) -> u64 {
        (1e6 / self.motors_repeat_hz).round() as u64
    }

    pub(super) fn validate(&self, v: &mut Validator, airframe: &Airframe) {
        check_socket_addr(v, "fly.bind", &self.bind);
        check_socket_addr(v, "fly.vehicle", &self.vehicle);
        v.check(
            "fly.vehicle",
            format!("\"{}\"", self.vehicle),
            self.vehicle.trim() != self.bind.trim(),
            "must differ from fly.bind",
        );
        v.check(
            "fly.operators",
            format!("{:?}", self.operators),
            !self.operators.is_empty(),
            "must name at least one IP address (else nobody can send KILL)",
        );
        for (i, s) in self.operators.iter().enumerate() {
            v.check(
                &format!("fly.operators[{i}]"),
                format!("\"{s}\""),
                s.trim().parse::<IpAddr>().is_ok(),
                "must be an IP address (for example 127.0.0.1)",
            );
        }
        if !self.status_to.trim().is_empty() {
            check_socket_addr(v, "fly.status_to", &self.status_to);
        }
        let ms = |v: &mut Validator, key: &str, x: u64| {
            v.check(
                key,
                x,
                (1..=MAX_MS).contains(&x),
                format!("must be in [1, {MAX_MS}] ms"),
            );
        };
        ms(v, "fly.control_period_ms", self.control_period_ms);
        let dt_ms = airframe.control_dt * 1000.0;
        v.related(
            "fly.control_period_ms",
            self.control_period_ms,
            (self.control_period_ms as f64 - dt_ms).abs() < 1e-6,
            "the policy's training step, in ms:",
            "airframe.control_dt",
            airframe.control_dt,
        );
        v.positive("fly.status_rate_hz", self.status_rate_hz);
        v.check(
            "fly.status_rate_hz",
            self.status_rate_hz,
            self.status_rate_hz <= 1000.0,
            "must be at most 1000 Hz",
        );
        v.check(
            "fly.motors_repeat_hz",
            self.motors_repeat_hz,
            self.motors_repeat_hz.is_finite()
                && self.motors_repeat_hz >= 10.0
                && self.motors_repeat_hz <= 1000.0,
            "must be in [10, 1000] Hz (the protocol repeats MOTORS at 10 Hz or faster)",
        );
        ms(v, "fly.pose_timeout_ms", self.pose_timeout_ms);
        ms(v, "fly.engage_min_pose_ms", self.engage_min_pose_ms);
        v.positive("fly.engage_max_tilt_deg", self.engage_max_tilt_deg);
        v.related(
            "fly.engage_max_tilt_deg",
            self.engage_max_tilt_deg,
            self.engage_max_tilt_deg < self.tilt_failsafe_deg,
            "below",
            "fly.tilt_failsafe_deg",
            self.tilt_failsafe_deg,
        );
        v.related(
            "fly.tilt_failsafe_deg",
            self.tilt_failsafe_deg,
            self.tilt_failsafe_deg < self.tilt_kill_deg,
            "below",
            "fly.tilt_kill_deg",
            self.tilt_kill_deg,
        );
        v.check(
            "fly.tilt_kill_deg",
            self.tilt_kill_deg,
            self.tilt_kill_deg > 0.0 && self.tilt_kill_deg <= 180.0,
            "must be in (0, 180] degrees",
        );
        v.positive("fly.fence_xy_m", self.fence_xy_m);
        v.positive("fly.fence_z_m", self.fence_z_m);
        v.check(
            "fly.overrun_count",
            self.overrun_count,
            self.overrun_count >= 1,
            "must be at least 1",
        );
        v.check(
            "fly.slew_per_cycle",
            self.slew_per_cycle,
            self.slew_per_cycle > 0.0 && self.slew_per_cycle <= 1.0,
            "must be in (0, 1] (the command range is 0..1)",
        );
        v.check(
            "fly.quat_norm_tolerance",
            self.quat_norm_tolerance,
            self.quat_norm_tolerance > 0.0 && self.quat_norm_tolerance < 1.0,
            "must be in (0, 1)",
        );
        ms(v, "fly.seq_forget_ms", self.seq_forget_ms);
        v.related(
            "fly.seq_forget_ms",
            self.seq_forget_ms,
            self.seq_forget_ms >= self.pose_timeout_ms,
            "at least",
            "fly.pose_timeout_ms",
            self.pose_timeout_ms,
        );
    }
}

/// `wac sitl`: the simulated vehicle of WACL v1 (docs/protocol.md §10) and its fault
/// injection. A time key `*_at_s` counts from the start of the run; a negative one means never.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SitlConfig {
    /// The vehicle address the simulator binds, IP:PORT (`fly.vehicle` of `wac fly`).
    pub bind: String,
    /// Where POSE goes, IP:PORT (`fly.bind` of `wac fly`); MOTORS is accepted only from this
    /// IP.
    pub fly: String,
    /// POSE rate and simulation rate, Hz: must be 1 / `airframe.control_dt`.
    pub rate_hz: f64,
    /// Start height above the ground, m: the vehicle starts there holding position, and that
    /// is the hover target of the report.
    pub start_height_m: f64,
    /// Silence from `wac fly` while engaged for this long: the flight controller lands, ms.
    pub offboard_loss_ms: u64,
    /// Length of the hover report window from ENGAGE, s (the paper: 20 s).
    pub report_duration_s: f64,
    /// Seed of the fault injection's random draws.
    pub seed: u64,
    /// Probability that a datagram (either way) is dropped.
    pub drop_rate: f64,
    /// Extra delay of every datagram, ms.
    pub delay_ms: f64,
    /// Uniform random extra delay on top of `delay_ms`, from 0 to this, ms.
    pub jitter_ms: f64,
    /// Probability that a datagram is sent twice.
    pub duplicate_rate: f64,
    /// Probability that a datagram is held back and sent after the next one.
    pub reorder_rate: f64,
    /// Probability that one random byte of a datagram is corrupted.
    pub corrupt_rate: f64,
    /// The pose stops changing (same values and t_sample_us, new seq) at this time, s.
    pub frozen_pose_at_s: f64,
    /// How long the pose stays frozen, s.
    pub frozen_pose_s: f64,
    /// One POSE carries NaN values at this time, s.
    pub nan_pose_at_s: f64,
    /// The estimator resets (reset_counter + 1) at this time, s.
    pub estimator_reset_at_s: f64,
    /// Outside push on the vehicle, world NED, N.
    pub gust_force_n: [f64; 3],
    /// When the push starts, s.
    pub gust_at_s: f64,
    /// How long the push lasts, s.
    pub gust_s: f64,
    /// The weak motor, PX4 number 1-4 (1 front-right, 2 back-left, 3 front-left,
    /// 4 back-right); 0: none.
    pub weak_motor: u8,
    /// Thrust efficiency of the weak motor, in (0, 1].
    pub weak_motor_efficiency: f64,
}

impl SitlConfig {
    /// The bind address.
    pub fn bind_addr(&self) -> Result<SocketAddr> {
        socket_addr("sitl.bind", &self.bind)
    }

    /// The address of `wac fly`.
    pub fn fly_addr(&self) -> Result<SocketAddr> {
        socket_addr("sitl.fly", &self.fly)
    }

    pub(super) fn validate(&self, v: &mut Validator, airframe: &Airframe) {
        check_socket_addr(v, "sitl.bind", &self.bind);
        check_socket_addr(v, "sitl.fly", &self.fly);
        v.check(
            "sitl.fly",
            format!("\"{}\"", self.fly),
            self.fly.trim() != self.bind.trim(),
            "must differ from sitl.bind",
        );
        let hz = 1.0 / airframe.control_dt;
        v.related(
            "sitl.rate_hz",
            self.rate_hz,
            (self.rate_hz - hz).abs() < 1e-6 * hz,
            "one simulator step per POSE, 1 /",
            "airframe.control_dt",
            airframe.control_dt,
        );
        v.positive("sitl.start_height_m", self.start_height_m);
        v.check(
            "sitl.offboard_loss_ms",
            self.offboard_loss_ms,
            (1..=MAX_MS).contains(&self.offboard_loss_ms),
            format!("must be in [1, {MAX_MS}] ms"),
        );
        v.positive("sitl.report_duration_s", self.report_duration_s);
        for (key, p) in [
            ("sitl.duplicate_rate", self.duplicate_rate),
            ("sitl.reorder_rate", self.reorder_rate),
            ("sitl.corrupt_rate", self.corrupt_rate),
        ] {
            v.range(key, p, 0.0, 1.0);
        }
        // One check, one message (a value above 1 used to be reported twice).
        v.check(
            "sitl.drop_rate",
            self.drop_rate,
            (0.0..1.0).contains(&self.drop_rate),
            "must be in [0, 1) (1 drops every datagram)",
        );
        // Bounded like the other durations: a huge delay used to overflow into no delay.
        for (key, ms) in [
            ("sitl.delay_ms", self.delay_ms),
            ("sitl.jitter_ms", self.jitter_ms),
        ] {
            v.check(
                key,
                super::validate::num(ms),
                ms.is_finite() && (0.0..=MAX_MS as f64).contains(&ms),
                format!("must be in [0, {MAX_MS}] ms"),
            );
        }
        for (key, t) in [
            ("sitl.frozen_pose_at_s", self.frozen_pose_at_s),
            ("sitl.nan_pose_at_s", self.nan_pose_at_s),
            ("sitl.estimator_reset_at_s", self.estimator_reset_at_s),
            ("sitl.gust_at_s", self.gust_at_s),
        ] {
            v.finite(key, t);
        }
        v.positive("sitl.frozen_pose_s", self.frozen_pose_s);
        v.positive("sitl.gust_s", self.gust_s);
        for (i, f) in self.gust_force_n.iter().enumerate() {
            v.finite(&format!("sitl.gust_force_n[{i}]"), *f);
        }
        v.check(
            "sitl.weak_motor",
            self.weak_motor,
            self.weak_motor <= 4,
            "must be a PX4 motor number 1-4, or 0 for none",
        );
        v.check(
            "sitl.weak_motor_efficiency",
            self.weak_motor_efficiency,
            self.weak_motor_efficiency > 0.0 && self.weak_motor_efficiency <= 1.0,
            "must be in (0, 1]",
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Config, ConfigBuilder};

    #[test]
    fn fly_and_sitl_defaults() {
        let c = Config::embedded();
        let f = &c.fly;
        assert_eq!(f.bind_addr().unwrap(), "127.0.0.1:14600".parse().unwrap());
        assert_eq!(
            f.vehicle_addr().unwrap(),
            "127.0.0.1:14601".parse().unwrap()
        );
        assert_eq!(
            f.operator_ips().unwrap(),
            vec![IpAddr::from([127, 0, 0, 1])]
        );
        assert_eq!(f.status_addr().unwrap(), None);
        assert_eq!(f.pose_timeout_us(), 50_000);
        assert_eq!(f.engage_min_pose_us(), 500_000);
        assert_eq!(f.control_period_us(), 10_000);
        assert_eq!(f.status_period_us(), 100_000);
        assert_eq!(f.motors_repeat_period_us(), 100_000);
        assert_eq!((f.tilt_failsafe_deg, f.tilt_kill_deg), (35.0, 60.0));
        assert_eq!((f.fence_xy_m, f.fence_z_m), (3.0, 1.5));
        assert_eq!((f.overrun_count, f.slew_per_cycle), (3, 0.25));
        let s = &c.sitl;
        assert_eq!(s.bind_addr().unwrap(), f.vehicle_addr().unwrap());
        assert_eq!(s.fly_addr().unwrap(), f.bind_addr().unwrap());
        assert_eq!((s.rate_hz, s.start_height_m), (100.0, 2.0));
        assert_eq!((s.offboard_loss_ms, s.report_duration_s), (500, 20.0));

        let mut b = ConfigBuilder::new();
        b.set("fly.status_to=127.0.0.1:14700").unwrap();
        b.set("fly.operators=[\"127.0.0.1\", \"::1\"]").unwrap();
        let c = b.build().unwrap();
        assert_eq!(
            c.fly.status_addr().unwrap(),
            Some("127.0.0.1:14700".parse().unwrap())
        );
        assert_eq!(c.fly.operator_ips().unwrap().len(), 2);
    }

    #[test]
    fn fly_and_sitl_errors_name_origin_key_and_value() {
        let fails = |layer: &str, want: &str| {
            let mut b = ConfigBuilder::new();
            let e = b
                .overlay_str(layer, "f.toml")
                .and_then(|b| b.build())
                .unwrap_err()
                .to_string();
            assert!(e.contains(want), "{layer}: {e}");
        };
        fails(
            "[fly]\ntilt_kill_deg = 30.0\n",
            "embedded defaults: fly.tilt_failsafe_deg = 35: must be below fly.tilt_kill_deg = 30 \
             (from f.toml)",
        );
        fails(
            "[fly]\nengage_max_tilt_deg = 40.0\n",
            "f.toml: fly.engage_max_tilt_deg = 40: must be below fly.tilt_failsafe_deg = 35 \
             (from embedded defaults)",
        );
        fails(
            "[fly]\npose_timeout_ms = 0\n",
            "f.toml: fly.pose_timeout_ms = 0: must be in [1, 3600000] ms",
        );
        fails(
            "[fly]\npose_timeout_ms = 2000\n",
            "fly.seq_forget_ms = 1000: must be at least fly.pose_timeout_ms = 2000 (from f.toml)",
        );
        fails(
            "[fly]\nbind = \"localhost:14600\"\n",
            "f.toml: fly.bind = \"localhost:14600\": must be a socket address IP:PORT",
        );
        fails(
            "[fly]\nvehicle = \"127.0.0.1:14600\"\n",
            "fly.vehicle = \"127.0.0.1:14600\": must differ from fly.bind",
        );
        fails(
            "[fly]\noperators = [\"10.0.0.300\"]\n",
            "f.toml: fly.operators[0] = \"10.0.0.300\": must be an IP address",
        );
        fails(
            "[fly]\noperators = []\n",
            "fly.operators = []: must name at least one",
        );
        fails(
            "[fly]\nstatus_to = \"nowhere\"\n",
            "fly.status_to = \"nowhere\": must be a socket address",
        );
        fails(
            "[fly]\ncontrol_period_ms = 20\n",
            "f.toml: fly.control_period_ms = 20: must be the policy's training step, in ms: \
             airframe.control_dt = 0.01",
        );
        fails(
            "[fly]\nmotors_repeat_hz = 5.0\n",
            "fly.motors_repeat_hz = 5: must be in [10, 1000] Hz",
        );
        fails(
            "[fly]\nslew_per_cycle = 0.0\n",
            "fly.slew_per_cycle = 0: must be in (0, 1]",
        );
        fails(
            "[fly]\noverrun_count = 0\n",
            "fly.overrun_count = 0: must be at least 1",
        );
        fails(
            "[fly]\npose_timeout_ms = 50.5\n",
            "fly.pose_timeout_ms = 50.5: expected an integer",
        );
        fails(
            "[sitl]\nrate_hz = 50.0\n",
            "f.toml: sitl.rate_hz = 50: must be one simulator step per POSE, 1 / \
             airframe.control_dt = 0.01",
        );
        fails(
            "[sitl]\ndrop_rate = 1.5\n",
            "f.toml: sitl.drop_rate = 1.5: must be in [0, 1) (1 drops every datagram)",
        );
        fails(
            "[sitl]\nweak_motor = 5\n",
            "sitl.weak_motor = 5: must be a PX4 motor number 1-4, or 0 for none",
        );
        fails(
            "[sitl]\nweak_motor_efficiency = 0.0\n",
            "sitl.weak_motor_efficiency = 0: must be in (0, 1]",
        );
        fails(
            "[sitl]\njitter_ms = -1.0\n",
            "sitl.jitter_ms = -1: must be in [0, 3600000] ms",
        );
        fails(
            "[sitl]\nfly = \"127.0.0.1:14601\"\n",
            "sitl.fly = \"127.0.0.1:14601\": must differ from sitl.bind",
        );
        fails("[fly]\nbogus = 1\n", "unknown key `fly.bogus`");
    }

    #[test]
    fn drop_rate_is_reported_once_and_link_delays_are_bounded() {
        let error = |set: &str| {
            let mut b = ConfigBuilder::new();
            b.set(set).unwrap();
            b.build().unwrap_err().to_string()
        };
        let e = error("sitl.drop_rate=2");
        assert_eq!(e.matches("must be").count(), 1, "{e}");
        assert!(e.contains("must be in [0, 1)"), "{e}");
        for key in ["sitl.delay_ms", "sitl.jitter_ms"] {
            for v in ["1e20", "-1", "inf"] {
                let e = error(&format!("{key}={v}"));
                assert!(
                    e.contains(key) && e.contains("must be in [0, 3600000] ms"),
                    "{e}"
                );
            }
        }
        let mut b = ConfigBuilder::new();
        b.set("sitl.delay_ms=1e6").unwrap();
        assert_eq!(b.build().unwrap().sitl.delay_ms, 1e6);
    }
}
