//! The float64 golden vectors of docs/model.md §14 (G1-G8 and the unit checks),
//! to 1e-9 (absolute for |x| <= 1, relative above), and physics checks of our own: the hover
//! voltage holds a spun-up vehicle still, free fall at the minimum voltage, equal voltages give
//! no rotation, the torque sign map, and the open-loop sag of docs/model.md §10.

use wac::config::{Config, ConfigBuilder};
use wac::sim::{Quadrotor, V3};
use wac::task::{HoverTask, Obs, Step};

fn close(got: f64, want: f64, tol: f64) -> bool {
    let scale = want.abs().max(1.0);
    (got - want).abs() <= tol * scale
}

fn assert_close(what: &str, got: f64, want: f64, tol: f64) {
    assert!(
        close(got, want, tol),
        "{what}: got {got:.15e}, want {want:.15e}"
    );
}

fn config(f32_actions: bool) -> Config {
    let mut b = ConfigBuilder::new();
    b.set(&format!("task.f32_actions={f32_actions}")).unwrap();
    b.build().unwrap()
}

/// Reset with (v0, w0), hold `u` for `n` control steps; returns the task and the last step.
fn hold(u: [f64; 4], n: usize, v0: [f64; 3], w0: [f64; 3], f32_actions: bool) -> (HoverTask, Step) {
    let mut t = HoverTask::new(&config(f32_actions));
    t.reset_with(V3::from(v0), V3::from(w0));
    let mut last = None;
    for _ in 0..n {
        let s = t.step(&u).unwrap();
        last = Some(s);
        if s.done() {
            break;
        }
    }
    (t, last.unwrap())
}

struct Symmetric {
    name: &'static str,
    u: f64,
    n: usize,
    reward: f64,
    power: f64,
    w: f64,
    b_v_z: f64,
    b_z: Option<f64>,
    height: f64,
}

#[test]
fn symmetric_golden_vectors() {
    let cases = [
        Symmetric {
            name: "G1",
            u: 5.0,
            n: 1,
            reward: 9.90213650695,
            power: 472.943704029,
            w: 15.8662293456,
            b_v_z: -0.0978634930464,
            b_z: Some(-4.89639117097e-4),
            height: 4.99951036088,
        },
        Symmetric {
            name: "G2",
            u: 5.0,
            n: 10,
            reward: 9.10730461313,
            power: 286.193551206,
            w: 124.092114666,
            b_v_z: -0.892695386869,
            b_z: Some(-0.0466341653278),
            height: 4.95336583467,
        },
        Symmetric {
            name: "G3",
            u: 5.0,
            n: 100,
            reward: -1.38499827271,
            power: 13.1317903231,
            w: 282.337504949,
            b_v_z: -1.27872332868,
            b_z: Some(-1.4749570408),
            height: 3.5250429592,
        },
        Symmetric {
            name: "G5",
            u: 15.0,
            n: 100,
            reward: -24.7705163106,
            power: 48.8088180272,
            w: 860.492142517,
            b_v_z: 16.1508201699,
            b_z: Some(9.63160796042),
            height: 14.6316079604,
        },
        Symmetric {
            name: "15V x10",
            u: 15.0,
            n: 10,
            reward: 9.71938925873,
            power: 2545.47499461,
            w: 378.20086863,
            b_v_z: -0.28061074127,
            b_z: None,
            height: 4.970165134441,
        },
    ];
    for c in cases {
        let (t, s) = hold([c.u; 4], c.n, [0.0; 3], [0.0; 3], true);
        let st = &t.quad.state;
        assert_close(&format!("{} reward", c.name), s.reward, c.reward, 1e-9);
        assert_close(&format!("{} power", c.name), st.power, c.power, 1e-9);
        for w in st.rotor {
            assert_close(&format!("{} rotor", c.name), w, c.w, 1e-9);
        }
        assert_close(&format!("{} b_v_z", c.name), s.obs[2], c.b_v_z, 1e-9);
        if let Some(bz) = c.b_z {
            assert_close(&format!("{} b_z", c.name), s.obs[5], bz, 1e-9);
        }
        assert_close(&format!("{} height", c.name), s.obs[15], c.height, 1e-9);
        // Every other channel is zero, and acc_z reads -9.8.
        for i in [0, 1, 3, 4, 6, 7, 9, 10, 11, 12, 13, 14] {
            assert!(
                s.obs[i].abs() < 1e-9,
                "{} channel {i} = {}",
                c.name,
                s.obs[i]
            );
        }
        assert_close(&format!("{} acc_z", c.name), s.obs[8], -9.8, 1e-9);
    }
}

struct Asymmetric {
    name: &'static str,
    u: [f64; 4],
    n: usize,
    v0: [f64; 3],
    w0: [f64; 3],
    reward: f64,
    power: f64,
    w: [f64; 4],
    obs: Obs,
    ortho: f64,
}

#[test]
fn asymmetric_golden_vectors() {
    let cases = [
        Asymmetric {
            name: "G4",
            u: [6.0, 5.0, 4.0, 5.0],
            n: 10,
            v0: [0.0; 3],
            w0: [0.0; 3],
            reward: 8.96112794327,
            power: 291.816532343,
            w: [149.502990062, 124.092114666, 98.6812392696, 124.092114666],
            obs: [
                -0.00264710848418,
                -0.00264710848418,
                -0.89117201789,
                -1.34693510348e-4,
                -1.34693510348e-4,
                -0.0465922102379,
                -0.0280557893505,
                -0.0280557893505,
                -9.7999179657,
                0.104434028905,
                -0.104434028905,
                0.0,
                -0.00286284005953,
                0.00286285179131,
                -4.01045706223e-6,
                4.95340739226,
            ],
            ortho: 3.5e-7,
        },
        Asymmetric {
            name: "G6",
            u: [6.0, 5.0, 4.0, 5.0],
            n: 50,
            v0: [1.0, -0.5, 0.3],
            w0: [0.5, -1.0, 2.0],
            reward: -3.19865867476,
            power: 39.525575118,
            w: [322.116250279, 267.366469719, 212.616689159, 267.366469719],
            obs: [
                -0.749085042399,
                -1.46681331892,
                -1.13202838728,
                -0.0170525629546,
                -0.597238126126,
                -0.458935143854,
                -4.04668340966,
                -2.57950018351,
                -8.54121748069,
                1.19398676039,
                -1.20088748693,
                0.395618752203,
                -0.425632414566,
                0.293755089289,
                0.440344627142,
                4.43520503372,
            ],
            ortho: 9.28e-4,
        },
        Asymmetric {
            name: "G7",
            u: [4.983; 4],
            n: 300,
            v0: [0.8, 0.6, -0.4],
            w0: [1.5, -2.0, 3.0],
            reward: -5.09023055103,
            power: 11.5600377682,
            w: [282.239549342; 4],
            obs: [
                -2.42704392866,
                1.23726296026,
                -0.00287969793863,
                -3.94517305866,
                1.74277423818,
                -2.76328767701,
                -1.80814798057,
                0.940809699043,
                -9.58462585876,
                3.70233464349e-4,
                -4.93644619132e-4,
                0.149078889355,
                -0.185936795395,
                -0.0976058710517,
                1.39162987535,
                1.40064328209,
            ],
            ortho: 1.43e-3,
        },
    ];
    for c in cases {
        // f32 rounding of the action on: G7's 4.983 V becomes 4.982999801635742 as specified.
        let (t, s) = hold(c.u, c.n, c.v0, c.w0, true);
        let st = &t.quad.state;
        assert_close(&format!("{} reward", c.name), s.reward, c.reward, 1e-9);
        assert_close(&format!("{} power", c.name), st.power, c.power, 1e-9);
        for i in 0..4 {
            assert_close(&format!("{} rotor {i}", c.name), st.rotor[i], c.w[i], 1e-9);
        }
        for i in 0..16 {
            assert_close(&format!("{} obs[{i}]", c.name), s.obs[i], c.obs[i], 1e-9);
        }
        let e = st.orthonormality_error();
        assert!(
            (e - c.ortho).abs() < 0.01 * c.ortho,
            "{} |R^T R - I| = {e:e}",
            c.name
        );
    }
}

#[test]
fn g8_free_fall_and_unit_checks() {
    // 0.1 V exactly (not rounded to f32): the crash comes on step 119.
    let (t, s) = hold([0.1; 4], 200, [0.0; 3], [0.0; 3], false);
    assert_eq!(t.t(), 119);
    assert!(s.terminated && !s.truncated);
    assert_close("G8 height", s.obs[15], -0.043438049682, 1e-9);
    assert_close("G8 reward", s.reward, -11.06825193, 1e-8);
    assert!((t.quad.state.v.z + 6.5225).abs() < 1e-4);
    assert!((t.quad.state.rotor[0] + 0.9603).abs() < 1e-4);

    // [6, 5, 4, 5] for one step.
    let (t, s) = hold([6.0, 5.0, 4.0, 5.0], 1, [0.0; 3], [0.0; 3], true);
    let want = [19.115225287, 15.866229346, 12.617233404, 15.866229346];
    for (got, want) in t.quad.state.rotor.iter().zip(want) {
        assert_close("unit rotor", *got, want, 1e-9);
    }
    assert_close("unit reward", s.reward, 9.901896006, 1e-9);
}

#[test]
fn open_loop_hover_voltage_sags() {
    // Section 10: holding 4.982686 V from rest settles near 1.594 m, v_z about -0.006 m/s.
    let (t, s) = hold([4.982686; 4], 1000, [0.0; 3], [0.0; 3], true);
    assert!(s.truncated && !s.terminated);
    assert!((s.obs[15] - 1.594).abs() < 2e-3, "height {}", s.obs[15]);
    assert!(
        (t.quad.state.v.z + 0.006).abs() < 1e-3,
        "v_z {}",
        t.quad.state.v.z
    );
}

#[test]
fn hover_voltage_holds_a_spun_up_vehicle_still() {
    let c = Config::embedded();
    let a = &c.airframe;
    let w_h = (a.mass * a.gravity / (4.0 * a.thrust_coeffs[0])).sqrt();
    let mut q = Quadrotor::new(a);
    q.state.rotor = [w_h; 4];
    let u = a.hover_voltage();
    for _ in 0..1000 {
        q.step(&[u; 4]).unwrap();
    }
    let s = &q.state;
    assert!(
        s.p.norm() < 1e-9 && s.v.norm() < 1e-9,
        "p {:?} v {:?}",
        s.p,
        s.v
    );
    assert_eq!(s.omega, V3::zeros());
    for w in s.rotor {
        assert!((w - w_h).abs() < 1e-9);
    }
    // Hover power: 4 U_h M_m / phi = 11.559 W.
    assert!((s.power - 11.559).abs() < 1e-3, "{}", s.power);
}

#[test]
fn free_fall_starts_at_minus_g() {
    let c = Config::embedded();
    let mut q = Quadrotor::new(&c.airframe);
    q.step(&[0.1; 4]).unwrap();
    assert!(
        (q.state.v.z + c.airframe.gravity * 0.01).abs() < 1e-4,
        "{}",
        q.state.v.z
    );
    assert_eq!(q.state.omega, V3::zeros());
}

#[test]
fn equal_voltages_give_no_rotation() {
    let c = Config::embedded();
    for u in [0.1, 3.0, 4.98, 7.55, 15.0] {
        let mut q = Quadrotor::new(&c.airframe);
        for _ in 0..100 {
            q.step(&[u; 4]).unwrap();
        }
        assert_eq!(q.state.omega, V3::zeros(), "{u} V");
        assert_eq!(q.state.r, wac::sim::M3::identity(), "{u} V");
        assert_eq!(q.state.p.x, 0.0);
        assert_eq!(q.state.p.y, 0.0);
    }
}

#[test]
fn torque_sign_map() {
    // Raising rotor i: 0 -> +tau_x -tau_y, 1 -> +x +y, 2 -> -x +y, 3 -> -x -y; yaw reaction
    // signs (-1, +1, -1, +1) while the rotor speeds up.
    let c = Config::embedded();
    let expect = [
        (1.0, -1.0, -1.0),
        (1.0, 1.0, 1.0),
        (-1.0, 1.0, -1.0),
        (-1.0, -1.0, 1.0),
    ];
    for (i, (sx, sy, sz)) in expect.iter().enumerate() {
        let mut q = Quadrotor::new(&c.airframe);
        let mut u = [5.0; 4];
        u[i] = 6.0;
        q.step(&u).unwrap();
        let w = q.state.omega;
        assert_eq!(w.x.signum(), *sx, "rotor {i} roll");
        assert_eq!(w.y.signum(), *sy, "rotor {i} pitch");
        assert_eq!(w.z.signum(), *sz, "rotor {i} yaw");
    }
    // [6, 4, 6, 4] from rest: the yaw rate peaks near -1.33 rad/s around step 23, then decays.
    let mut q = Quadrotor::new(&c.airframe);
    let (mut peak, mut at) = (0.0f64, 0);
    for k in 1..=100 {
        q.step(&[6.0, 4.0, 6.0, 4.0]).unwrap();
        if q.state.omega.z < peak {
            peak = q.state.omega.z;
            at = k;
        }
    }
    assert!(
        (peak + 1.33).abs() < 0.01 && (20..=26).contains(&at),
        "peak {peak} at {at}"
    );
    assert!(q.state.omega.z.abs() < peak.abs());
}
