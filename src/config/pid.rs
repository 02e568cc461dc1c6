//! `[pid]`: the nominal gains and limits of the cascaded hover PID.
//!
//! The eight gains are one type, [`PidGains`] (`crate::pid::Gains`), which the controller takes
//! on every call; `[pid]` holds them flattened beside the fixed limits, so the file keeps its
//! flat keys (`pid.kp_z`, ...) and the gains are written once.

use serde::{Deserialize, Serialize};

use super::Validator;

/// The gains of the cascaded hover PID: the nominal ones of `[pid]`, or those a watcher's gain
/// network scales each step (`crate::pid::Gains` is this type).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PidGains {
    /// Altitude P, V/m.
    pub kp_z: f64,
    /// Altitude I, V/(m s).
    pub ki_z: f64,
    /// Altitude D, V/(m/s).
    pub kd_z: f64,
    /// Attitude P, V/rad.
    pub kp_att: f64,
    /// Attitude D, V/(rad/s).
    pub kd_att: f64,
    /// Position P, rad/m.
    pub kp_xy: f64,
    /// Position I, rad/(m s).
    pub ki_xy: f64,
    /// Position D, rad/(m/s).
    pub kd_xy: f64,
}

/// Nominal gains and limits of the cascaded hover PID (docs/method.md §5.1, §5.2).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PidConfig {
    /// The nominal gains (`pid.kp_z` ... `pid.kd_xy`).
    #[serde(flatten)]
    pub gains: PidGains,
    /// Limit of the commanded tilt, rad.
    pub tilt_max: f64,
    /// Anti-windup clamp of every integrator, m s.
    pub integral_max: f64,
    /// Floor of cos(roll) cos(pitch) in the tilt compensation.
    pub tilt_comp_floor: f64,
    /// Yaw-rate damping, command per rad/s (0: yaw not controlled, the paper's PID).
    pub kd_yaw: f64,
}

impl PidConfig {
    pub(super) fn validate(&self, v: &mut Validator) {
        let g = &self.gains;
        for (k, x) in [
            ("pid.kp_z", g.kp_z),
            ("pid.ki_z", g.ki_z),
            ("pid.kd_z", g.kd_z),
            ("pid.kp_att", g.kp_att),
            ("pid.kd_att", g.kd_att),
            ("pid.kp_xy", g.kp_xy),
            ("pid.ki_xy", g.ki_xy),
            ("pid.kd_xy", g.kd_xy),
        ] {
            v.nonneg(k, x);
        }
        v.check(
            "pid.tilt_max",
            self.tilt_max,
            self.tilt_max > 0.0 && self.tilt_max < std::f64::consts::FRAC_PI_2,
            "must be in (0, pi/2) rad",
        );
        v.nonneg("pid.integral_max", self.integral_max);
        v.nonneg("pid.kd_yaw", self.kd_yaw);
        v.check(
            "pid.tilt_comp_floor",
            self.tilt_comp_floor,
            self.tilt_comp_floor > 0.0 && self.tilt_comp_floor <= 1.0,
            "must be in (0, 1]",
        );
    }
}

#[cfg(test)]
mod tests {
    use crate::config::{Config, ConfigBuilder};

    #[test]
    fn gains_keep_their_flat_keys() {
        let c = Config::embedded();
        assert_eq!((c.pid.gains.kp_z, c.pid.gains.kd_xy), (2.0, 0.3));
        let text = c.to_toml().unwrap();
        let pid = text.split("[pid]\n").nth(1).unwrap();
        let keys: Vec<&str> = pid
            .lines()
            .take_while(|l| !l.starts_with('['))
            .filter_map(|l| l.split(" = ").next())
            .filter(|k| !k.is_empty())
            .collect();
        assert_eq!(
            keys,
            [
                "kp_z",
                "ki_z",
                "kd_z",
                "kp_att",
                "kd_att",
                "kp_xy",
                "ki_xy",
                "kd_xy",
                "tilt_max",
                "integral_max",
                "tilt_comp_floor",
                "kd_yaw"
            ]
        );
        let mut b = ConfigBuilder::new();
        b.set("pid.kd_att=0.4").unwrap();
        assert_eq!(b.build().unwrap().pid.gains.kd_att, 0.4);
    }

    #[test]
    fn unknown_pid_keys_are_refused() {
        let mut b = ConfigBuilder::new();
        let e = b.set("pid.kp_q=1").unwrap_err().to_string();
        assert!(e.contains("unknown key `pid.kp_q`"), "{e}");
        // Deserialising the section by itself refuses it too.
        let mut t: toml::Table = toml::from_str(&Config::embedded().to_toml().unwrap()).unwrap();
        let same: Config = toml::Value::Table(t.clone()).try_into().unwrap();
        assert_eq!(same, Config::embedded());
        let pid = t.get_mut("pid").and_then(|p| p.as_table_mut()).unwrap();
        pid.insert("kp_q".into(), toml::Value::Float(1.0));
        let r: Result<Config, _> = toml::Value::Table(t).try_into();
        let e = r.unwrap_err().to_string();
        assert!(e.contains("kp_q"), "{e}");
    }
}
