//! Tests of the evaluation: the PID baseline, the scenarios, the report files.

use super::*;
use crate::config::ConfigBuilder;
use crate::policy::PidPolicy;
use crate::sim::V3;
use crate::task::{Action, Obs};

/// A policy under another name (so two rows can be told apart).
struct Named<P>(P, &'static str);

impl<P: Policy> Policy for Named<P> {
    fn name(&self) -> &str {
        self.1
    }
    fn reset(&mut self) {
        self.0.reset();
    }
    fn act(&mut self, obs: &Obs) -> Action {
        self.0.act(obs)
    }
}

/// The PID, remembering every observation it was given.
struct Recording {
    pid: PidPolicy,
    seen: Vec<Obs>,
}

impl Policy for Recording {
    fn name(&self) -> &str {
        "recording"
    }
    fn reset(&mut self) {
        self.pid.reset();
        self.seen.clear();
    }
    fn act(&mut self, obs: &Obs) -> Action {
        self.seen.push(*obs);
        self.pid.act(obs)
    }
}

fn config(sets: &[&str]) -> Config {
    let mut b = ConfigBuilder::new();
    for s in sets {
        b.set(s).unwrap();
    }
    b.build().unwrap()
}

fn opts(_: &Config, scenario: Scenario, episodes: usize, steps: usize) -> EvalOptions {
    EvalOptions {
        episodes,
        steps,
        seed: 7,
        scenario,
    }
}

fn fly(c: &Config, o: &EvalOptions, episode: usize) -> (Trajectory, EpisodeScenario) {
    let mut pid = PidPolicy::nominal(c);
    rollout(c, &mut pid, o, episode).unwrap()
}

#[test]
fn pid_baseline_hovers_on_the_seeded_episodes() {
    // 100 episodes take about 0.1 s in release and 9 s in debug: 20 in debug.
    let episodes = if cfg!(debug_assertions) { 20 } else { 100 };
    let c = Config::embedded();
    let o = EvalOptions {
        episodes,
        ..EvalOptions::from_config(&c)
    };
    let mut pid = PidPolicy::nominal(&c);
    let r = evaluate_policy(&c, &mut pid, &o, "pid").unwrap();
    let m = &r.metrics;
    assert_eq!(m.episodes, episodes);
    assert_eq!(m.crashes, 0);
    assert!(m.hover_success, "{m:?}");
    assert!(m.steady.deviation.z.mean_abs < 0.1, "{m:?}");
    assert!(m.steady.mean_horizontal_distance < 0.5, "{m:?}");
    assert!(m.time_in_band > 0.99, "{m:?}");
    // About 93% of the return ceiling (docs/method.md §5.2: about 10,100 of 10,884).
    assert!(m.mean_return > 9_500.0 && m.mean_return < 10_884.0, "{m:?}");
    // Every episode settled after its kick.
    assert_eq!(r.recovery.recovered, episodes, "{:?}", r.recovery);
}

#[test]
fn episodes_are_seeded_and_the_same_for_every_model() {
    let c = Config::embedded();
    let o = opts(&c, Scenario::Nominal, 3, 250);
    let (a, _) = fly(&c, &o, 1);
    let (b, _) = fly(&c, &o, 1);
    assert_eq!(a, b);
    let (other, _) = fly(&c, &o, 2);
    assert_ne!(a.samples[0].vel, other.samples[0].vel);
    // The start kick is that of the episode's seed, whatever the model.
    let task = crate::task::HoverTask::new(&c);
    let (v0, _) = task.draw_kick(&mut seeding::stream(episode_seed(7, 1), "kick"));
    assert_eq!(a.samples[0].vel, <[f64; 3]>::from(v0));
    let mut models: Vec<Box<dyn Policy>> = vec![
        Box::new(PidPolicy::nominal(&c)),
        Box::new(PidPolicy::nominal(&c)),
    ];
    let r = evaluate_models(&c, &mut models, &o).unwrap();
    assert_eq!(r.models[0].name, "pid");
    assert_eq!(r.models[1].name, "pid#2");
    assert_eq!(r.models[0].trajectories, r.models[1].trajectories);
    assert_eq!(r.models[0].trajectories[1], a);
    // A different master seed gives different episodes.
    let o2 = EvalOptions { seed: 8, ..o };
    assert_ne!(fly(&c, &o2, 1).0.samples[0].vel, a.samples[0].vel);
}

#[test]
fn every_scenario_is_reproducible_from_its_seed() {
    let c = Config::embedded();
    for s in Scenario::ALL {
        let o = opts(&c, s, 2, 400);
        let (a, sa) = fly(&c, &o, 0);
        let (b, sb) = fly(&c, &o, 0);
        assert_eq!(a, b, "{s}");
        assert_eq!(sa.onset(), sb.onset());
        assert_eq!(sa.airframe(), sb.airframe());
        let (n, _) = fly(&c, &opts(&c, Scenario::Nominal, 2, 400), 0);
        if s == Scenario::Nominal {
            assert_eq!(a, n);
        } else {
            assert_ne!(a.samples, n.samples, "{s} changes the flight");
        }
    }
}

#[test]
fn gust_follows_its_envelope() {
    let c = config(&[
        "eval.gust.start=1.0",
        "eval.gust.duration=1.0",
        "eval.gust.rise=0.2",
        "eval.gust.turbulence=0.0",
        "eval.gust.force=2",
    ]);
    let dt = c.airframe.control_dt;
    let sc = EpisodeScenario::new(&c, Scenario::Gust, 11, 300);
    assert_eq!((sc.onset(), sc.recovery_from()), (100, 200));
    let f = |k: usize| sc.disturbance(k).force_world;
    // Step k runs from (k - 1) dt: zero before 1 s, ramping, 2 N from 1.2 s to 1.8 s, zero from 2 s.
    assert_eq!(f(100), V3::zeros());
    assert_eq!(f(101), V3::zeros()); // the ramp starts at 0
    assert!((f(111).norm() - 1.0).abs() < 1e-9, "half-way up the ramp");
    for k in 122..=180 {
        assert!((f(k).norm() - 2.0).abs() < 1e-12);
        assert_eq!(f(k).z, 0.0);
        assert_eq!(f(k).normalize(), f(150).normalize());
    }
    assert!((f(191).norm() - 1.0).abs() < 1e-9, "half-way down");
    for k in (201..=300).chain(1..=100) {
        assert_eq!(f(k), V3::zeros(), "step {k}");
    }
    assert_eq!(sc.disturbance(150).thrust_scale, [1.0; 4]);
    assert!((gust_mid_check(dt) - 0.5).abs() < 1e-12);
    // The direction is drawn per episode.
    let other = EpisodeScenario::new(&c, Scenario::Gust, 12, 300);
    assert!((other.disturbance(150).force_world - f(150)).norm() > 1e-3);

    // Turbulence: a varying force inside the window only, with about the configured spread.
    let c = config(&["eval.gust.turbulence=0.3", "eval.gust.force=0"]);
    let sc = EpisodeScenario::new(&c, Scenario::Gust, 3, 1000);
    let inside: Vec<f64> = (360..=550)
        .map(|k| sc.disturbance(k).force_world.z)
        .collect();
    let sd = (inside.iter().map(|x| x * x).sum::<f64>() / inside.len() as f64).sqrt();
    assert!(sd > 0.1 && sd < 0.6, "{sd}");
    assert_eq!(sc.disturbance(300).force_world, V3::zeros());
    assert_eq!(sc.disturbance(601).force_world, V3::zeros());

    // In flight the vehicle drifts downwind during the gust.
    let c = config(&["eval.gust.turbulence=0.0"]);
    let o = opts(&c, Scenario::Gust, 1, 600);
    let (t, sc) = fly(&c, &o, 0);
    let dir = sc.disturbance(450).force_world.normalize();
    let p = |k: usize| V3::from(t.samples[k].pos);
    let (n, _) = fly(&c, &opts(&c, Scenario::Nominal, 1, 600), 0);
    let pn = |k: usize| V3::from(n.samples[k].pos);
    assert_eq!(p(300), pn(300), "no wind before the gust");
    assert!((p(500) - pn(500)).dot(&dir) > 0.05, "pushed downwind");
    assert!((V3::from(t.samples[450].force) - dir).norm() < 1e-12);
}

fn gust_mid_check(dt: f64) -> f64 {
    scenario::gust_envelope(1.0 + 10.0 * dt, 1.0, 1.0, 0.2)
}

#[test]
fn impulse_gives_its_momentum() {
    let c = Config::embedded();
    let dt = c.airframe.control_dt;
    let sc = EpisodeScenario::new(&c, Scenario::Impulse, 5, 1000);
    assert_eq!((sc.onset(), sc.recovery_from()), (300, 305));
    let pushed: Vec<usize> = (1..=1000)
        .filter(|k| sc.disturbance(*k).force_world != V3::zeros())
        .collect();
    assert_eq!(pushed, (301..=305).collect::<Vec<_>>());
    let total: V3 = (1..=1000).map(|k| sc.disturbance(k).force_world * dt).sum();
    assert!((total.norm() - 0.5).abs() < 1e-12);

    // The vehicle's velocity changes by impulse / mass (1 m/s) over the push.
    let o = opts(&c, Scenario::Impulse, 1, 400);
    let (t, sc) = fly(&c, &o, 0);
    let (n, _) = fly(&c, &opts(&c, Scenario::Nominal, 1, 400), 0);
    let dv = V3::from(t.samples[305].vel) - V3::from(n.samples[305].vel);
    let want: V3 = (1..=400)
        .map(|k| sc.disturbance(k).force_world * dt)
        .sum::<V3>()
        / c.airframe.mass;
    assert!((dv - want).norm() < 0.1 * want.norm(), "{dv} vs {want}");
    assert_eq!(t.samples[..=300], n.samples[..=300]);
}

#[test]
fn payload_adds_mass_off_centre_and_the_pid_pays_for_it() {
    let c = Config::embedded();
    let sc = EpisodeScenario::new(&c, Scenario::Payload, 9, 1000);
    let a = sc.airframe();
    assert!((a.mass - 0.6).abs() < 1e-12);
    let cog = V3::from(a.cog_offset);
    assert!((cog.norm() - 0.1 * 0.02 / 0.6).abs() < 1e-12 && cog.z == 0.0);
    assert_eq!((sc.onset(), sc.recovery_from()), (0, 0));
    for k in [1, 500, 1000] {
        assert_eq!(sc.disturbance(k), crate::sim::Disturbance::default());
    }
    // The controller is not told: it holds height by raising every voltage towards the heavier
    // vehicle's hover voltage, about 0.46 V more.
    let o = opts(&c, Scenario::Payload, 1, 1000);
    let (t, _) = fly(&c, &o, 0);
    let mean_u = |t: &Trajectory| {
        t.samples[600..]
            .iter()
            .map(|s| s.volts.iter().sum::<f64>() / 4.0)
            .sum::<f64>()
            / (t.samples.len() - 600) as f64
    };
    let (n, _) = fly(&c, &opts(&c, Scenario::Nominal, 1, 1000), 0);
    let heavy = a.hover_voltage() - c.airframe.hover_voltage();
    let extra = mean_u(&t) - mean_u(&n);
    assert!((extra - heavy).abs() < 0.1, "{extra} vs {heavy}");
}

#[test]
fn weak_motor_weakens_one_rotor_from_its_start() {
    let c = config(&["eval.weak_motor.motor=2", "eval.weak_motor.scale=0.7"]);
    let sc = EpisodeScenario::new(&c, Scenario::WeakMotor, 1, 1000);
    assert_eq!((sc.onset(), sc.weak_motor()), (300, Some(2)));
    assert_eq!(sc.recovery_from(), 300);
    assert_eq!(sc.disturbance(300).thrust_scale, [1.0; 4]);
    assert_eq!(sc.disturbance(301).thrust_scale, [1.0, 1.0, 0.7, 1.0]);
    assert_eq!(sc.disturbance(301).force_world, V3::zeros());
    // Drawn per episode when motor = -1.
    let c = Config::embedded();
    let drawn: std::collections::BTreeSet<usize> = (0..40)
        .filter_map(|s| EpisodeScenario::new(&c, Scenario::WeakMotor, s, 1000).weak_motor())
        .collect();
    assert_eq!(drawn.len(), 4);
    // The PID drives the weak rotor harder than the others after the onset.
    let o = opts(&c, Scenario::WeakMotor, 1, 700);
    let (t, sc) = fly(&c, &o, 0);
    let weak = sc.weak_motor().unwrap();
    let mean = |i: usize| t.samples[500..].iter().map(|s| s.volts[i]).sum::<f64>() / 201.0;
    for i in (0..4).filter(|i| *i != weak) {
        assert!(mean(weak) > mean(i) + 0.2, "{} vs {}", mean(weak), mean(i));
    }
}

#[test]
fn sensor_noise_is_on_what_the_policy_sees_only() {
    let c = Config::embedded();
    let mut sc = EpisodeScenario::new(&c, Scenario::SensorNoise, 4, 1000);
    let o = [1.0; 16];
    let draws: Vec<Obs> = (0..4000).map(|_| sc.observe(&o)).collect();
    let sd = |i: usize| {
        (draws.iter().map(|d| (d[i] - 1.0).powi(2)).sum::<f64>() / draws.len() as f64).sqrt()
    };
    let n = &c.eval.sensor_noise;
    for (i, want) in [
        (0, n.velocity),
        (4, n.position),
        (8, n.accel),
        (10, n.gyro),
        (13, n.angle),
        (15, n.height),
    ] {
        assert!(
            (sd(i) / want - 1.0).abs() < 0.08,
            "channel {i}: {} vs {want}",
            sd(i)
        );
    }
    assert_eq!(sc.disturbance(10), crate::sim::Disturbance::default());

    // In a rollout, the policy's height reading is off by the noise; the recorded one is true.
    let run = |s: Scenario| {
        let mut p = Recording {
            pid: PidPolicy::nominal(&c),
            seen: Vec::new(),
        };
        let (t, _) = rollout(&c, &mut p, &opts(&c, s, 1, 1000), 0).unwrap();
        let err: Vec<f64> = p
            .seen
            .iter()
            .zip(&t.samples)
            .map(|(o, s)| o[15] - s.height)
            .collect();
        (t, err)
    };
    let (_, clean) = run(Scenario::Nominal);
    assert!(clean.iter().all(|e| e.abs() < 1e-12));
    let (t, err) = run(Scenario::SensorNoise);
    let rms = (err.iter().map(|e| e * e).sum::<f64>() / err.len() as f64).sqrt();
    assert!((rms / n.height - 1.0).abs() < 0.1, "{rms}");
    assert!(!t.crashed());
}

#[test]
fn options_are_checked() {
    let c = Config::embedded();
    let base = EvalOptions::from_config(&c);
    let e = EvalOptions { steps: 150, ..base }
        .check(&c)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("--steps 150") && e.contains("settle_steps"),
        "{e}"
    );
    let e = EvalOptions {
        steps: 300,
        scenario: Scenario::Gust,
        ..base
    }
    .check(&c)
    .unwrap_err()
    .to_string();
    assert!(e.contains("eval.gust.start = 3 s"), "{e}");
    assert!(
        EvalOptions {
            episodes: 0,
            ..base
        }
        .check(&c)
        .is_err()
    );
    let mut none: Vec<Box<dyn Policy>> = Vec::new();
    assert!(evaluate_models(&c, &mut none, &base).is_err());

    let mut b = ConfigBuilder::new();
    b.set("eval.gust.rise=2").unwrap();
    b.set("eval.weak_motor.motor=4").unwrap();
    b.set("eval.settle_steps=1000").unwrap();
    let e = b.build().unwrap_err().to_string();
    assert!(
        e.contains("--set eval.gust.rise=2: eval.gust.rise = 2"),
        "{e}"
    );
    assert!(e.contains("eval.weak_motor.motor = 4"), "{e}");
    assert!(
        e.contains("eval.settle_steps = 1000: must be below eval.steps"),
        "{e}"
    );
    let mut b = ConfigBuilder::new();
    b.set("eval.scenario=tornado").unwrap();
    assert!(b.build().unwrap_err().to_string().contains("tornado"));
    assert_eq!("weak-motor".parse::<Scenario>(), Ok(Scenario::WeakMotor));
    assert!(
        "x".parse::<Scenario>()
            .unwrap_err()
            .contains("sensor-noise")
    );
}

#[test]
fn a_policy_that_outputs_nan_is_an_error_naming_it() {
    struct Nan;
    impl Policy for Nan {
        fn name(&self) -> &str {
            "nan"
        }
        fn reset(&mut self) {}
        fn act(&mut self, _: &Obs) -> Action {
            [f64::NAN; 4]
        }
    }
    let c = Config::embedded();
    let e = rollout(&c, &mut Nan, &opts(&c, Scenario::Nominal, 1, 300), 0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("model `nan`, episode 0, step 1"), "{e}");
}

#[test]
fn report_files_figures_and_log_are_complete() {
    let c = config(&[
        "eval.gust.turbulence=0.1",
        "eval.gust.duration=0.5",
        "eval.gust.rise=0.1",
    ]);
    let o = opts(&c, Scenario::Gust, 2, 400);
    let mut models: Vec<Box<dyn Policy>> = vec![
        Box::new(PidPolicy::nominal(&c)),
        Box::new(Named(
            PidPolicy::nominal(&config(&["pid.kp_xy=0.1"])),
            "soft pid",
        )),
    ];
    let report = evaluate_models(&c, &mut models, &o).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let w = write_report(dir.path(), &report).unwrap();

    // Figures: valid SVG, every panel with one series per model.
    let names = ["pid".to_string(), "soft pid".to_string()];
    for (fig, panels) in [
        ("trajectory.svg", 2),
        ("displacement.svg", 3),
        ("velocity.svg", 3),
        ("attitude.svg", 2),
        ("deviation.svg", 2),
    ] {
        let svg = std::fs::read_to_string(dir.path().join("figures").join(fig)).unwrap();
        let got = crate::plot::tests::series_names(&svg);
        assert_eq!(got.len(), panels, "{fig}");
        for p in got {
            assert_eq!(p, names, "{fig}");
        }
    }
    let svg = std::fs::read_to_string(dir.path().join("figures/disturbance.svg")).unwrap();
    assert_eq!(
        crate::plot::tests::series_names(&svg),
        vec![vec!["F_x".to_string(), "F_y".into(), "F_z".into()]]
    );

    // The log: every channel with its schema and one message per sample.
    let log = crate::mcap_log::tests::read_back(&dir.path().join("eval.mcap"));
    let per_model = 2 * 401;
    let want = [
        ("/episodes", "wac.EpisodeEvent", 2 * 2 * 2),
        ("/tf", "foxglove.FrameTransform", 2 * per_model),
        ("/pid/pose", "foxglove.PoseInFrame", per_model),
        ("/pid/state", "wac.VehicleState", per_model),
        ("/soft-pid/pose", "foxglove.PoseInFrame", per_model),
        ("/soft-pid/state", "wac.VehicleState", per_model),
    ];
    assert_eq!(log.len(), want.len(), "{log:?}");
    for (topic, schema, n) in want {
        assert_eq!(
            log[topic],
            (schema.to_string(), "jsonschema".to_string(), n as u64)
        );
    }
    assert_eq!(
        w.mcap.as_ref().map(|s| s.messages),
        Some(8 + 6 * per_model as u64)
    );

    // report.json and report.md.
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("report.json")).unwrap()).unwrap();
    assert_eq!(json["scenario"], "gust");
    assert_eq!(json["models"][1]["name"], "soft pid");
    assert_eq!(json["models"][0]["metrics"]["crashes"], 0);
    assert_eq!(
        json["models"][0]["episodes"].as_array().map(Vec::len),
        Some(2)
    );
    assert!(json["models"][0].get("trajectories").is_none());
    let md = std::fs::read_to_string(dir.path().join("report.md")).unwrap();
    assert!(md.contains("| metric | pid | soft pid |"), "{md}");
    assert!(md.contains("recovery, timed from 3.50 s"), "{md}");
    assert_eq!(json["models"][0]["recovery"]["onset_s"], 3.0);
    assert!(md.contains("![trajectory.svg](figures/trajectory.svg)"));
    let leftovers: Vec<_> = walk(dir.path())
        .into_iter()
        .filter(|p| p.extension().is_some_and(|e| e == "tmp"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    assert_eq!(w.files.len(), 6 + 3);

    // The terminal table: one column per model, a row per metric.
    let t = output::table(&report);
    let header = t.lines().nth(2).unwrap();
    assert!(header.contains("pid") && header.contains("soft pid"), "{t}");
    assert!(t.contains("crashes") && t.contains("0/2"), "{t}");
}

fn walk(dir: &std::path::Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            out.extend(walk(&p));
        } else {
            out.push(p);
        }
    }
    out
}

#[test]
fn eval_memory_is_capped_at_one_gib() {
    let c = config(&[]);
    // The issue's `wac eval --steps 100000000`: refused before anything is flown.
    let huge = opts(&c, Scenario::Nominal, 10, 100_000_000);
    let e = huge.check(&c).unwrap_err().to_string();
    assert!(
        e.contains("--steps 100000000 x --episodes 10")
            && e.contains("over its 1 GiB limit")
            && e.contains("fewer --steps or --episodes"),
        "{e}"
    );
    assert!(!e.contains('\n'), "{e}");
    // The most a model may keep passes; one more episode does not.
    let per = std::mem::size_of::<Sample>() as u64;
    let steps = (MAX_KEPT_BYTES / per) as usize - 1;
    let at_limit = opts(&c, Scenario::Nominal, 1, steps);
    assert!(at_limit.kept_bytes(1) <= u128::from(MAX_KEPT_BYTES));
    assert!(at_limit.check(&c).is_ok());
    assert!(opts(&c, Scenario::Nominal, 2, steps).check(&c).is_err());
    // The limit holds for all models together: two models at half the limit each fail.
    let half = opts(&c, Scenario::Nominal, 1, steps / 2 + 1);
    assert!(half.check(&c).is_ok());
    let mut models: Vec<Box<dyn Policy>> = vec![
        Box::new(PidPolicy::nominal(&c)),
        Box::new(PidPolicy::nominal(&c)),
    ];
    let e = evaluate_models(&c, &mut models, &half)
        .unwrap_err()
        .to_string();
    assert!(e.contains("x 2 model(s)"), "{e}");
}

#[test]
fn eval_names_the_network_and_action_map_keys_it_ignores() {
    let trained = config(&[]);
    // Nothing set: nothing to say.
    assert!(ignored_keys(&config(&[]), &trained).is_empty());
    let c = config(&[
        "network.activation=relu",
        "network.actor_hidden=[8]",
        "task.action_map=parl",
        "task.band=0.3",
    ]);
    assert_eq!(
        ignored_keys(&c, &trained),
        [
            "network.actor_hidden",
            "network.activation",
            "task.action_map"
        ]
    );
    // A key set to what the policy was trained with is not ignored.
    let relu = config(&["network.activation=relu"]);
    assert!(ignored_keys(&relu, &relu).is_empty());
}
