//! The networks against PyTorch, in f64: every golden file of the four kinds in the folder
//! named by `WAC_NN_FIXTURES` (default `../shared/fixtures/nn`). Files are picked by name:
//! `mlp*.json`, `critic*.json`, `adam*.json`, `ddpg_update*.json`, so new golden files of the
//! same kinds are tested without code changes. Every number must agree within 1e-6 relative
//! (1e-9 absolute near zero).
//!
//! Layout of the files: weights `W[out][in]`, rows of batch matrices are samples (transposed
//! here into one sample per column). The critic's activation is the file's `activation` (or
//! `critic_activation`) entry, ReLU when absent, as in the shared README.

use std::path::PathBuf;

use nalgebra::DMatrix;
use serde_json::Value;

use wac::nn::{
    Activation, Adam, AdamConfig, Critic, CriticGrads, CriticSpec, Mlp, MlpSpec, Network,
};
use wac::rl::ac::{ActorCritic, Minibatch};

const REL: f64 = 1e-6;
const ABS: f64 = 1e-9;

fn fixture_dir() -> PathBuf {
    match std::env::var_os("WAC_NN_FIXTURES") {
        Some(d) => PathBuf::from(d),
        None => PathBuf::from(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../shared/fixtures/nn"
        )),
    }
}

/// Every file of `kind` (by name prefix), parsed. Fails if there is none.
fn fixtures(kind: &str) -> Vec<(String, Value)> {
    let dir = fixture_dir();
    let mut out = Vec::new();
    let entries = std::fs::read_dir(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
    for e in entries {
        let path = e.expect("directory entry").path();
        let name = path
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or("")
            .to_string();
        if !name.ends_with(".json") || !name.starts_with(kind) {
            continue;
        }
        let text = std::fs::read_to_string(&path).expect("readable fixture");
        out.push((name, serde_json::from_str(&text).expect("valid JSON")));
    }
    out.sort_by(|a, b| a.0.cmp(&b.0));
    assert!(!out.is_empty(), "no {kind}*.json in {}", dir.display());
    out
}

fn num(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// Any nested array of numbers, flattened in reading order (row-major).
fn flat(v: &Value) -> Vec<f64> {
    match v {
        Value::Array(a) => a.iter().flat_map(flat).collect(),
        other => vec![num(other)],
    }
}

/// A batch given as rows of samples, as features x n.
fn samples(v: &Value) -> DMatrix<f64> {
    let rows = v.as_array().expect("rows");
    let n = rows.len();
    let f = rows[0].as_array().expect("row").len();
    DMatrix::from_fn(f, n, |i, j| num(&rows[j][i]))
}

/// Check `got` against `want` element by element.
fn close(what: &str, got: &[f64], want: &[f64]) {
    assert_eq!(
        got.len(),
        want.len(),
        "{what}: {} values, expected {}",
        got.len(),
        want.len()
    );
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        let tol = (REL * w.abs()).max(ABS);
        assert!(
            (g - w).abs() <= tol,
            "{what}[{i}]: got {g:e}, expected {w:e} (diff {:e})",
            (g - w).abs()
        );
    }
}

/// A batch matrix (features x n) as sample rows, flattened, to compare with a file's rows.
fn rows_of(m: &DMatrix<f64>) -> Vec<f64> {
    m.as_slice().to_vec()
}

fn activations(v: &Value) -> Vec<Activation> {
    v.as_array()
        .expect("activation list")
        .iter()
        .map(|a| Activation::parse(a.as_str().expect("name")).expect("known activation"))
        .collect()
}

fn sizes(v: &Value) -> Vec<usize> {
    v.as_array()
        .expect("sizes")
        .iter()
        .map(|s| s.as_u64().expect("size") as usize)
        .collect()
}

/// An MLP from `{weights, biases}`.
fn mlp_from(spec: MlpSpec, v: &Value) -> Mlp<f64> {
    let mut net = Mlp::zeros(spec);
    let (w, b) = (
        v["weights"].as_array().expect("weights"),
        v["biases"].as_array().expect("biases"),
    );
    for l in 0..w.len() {
        net.weight_mut(l).copy_from_slice(&flat(&w[l]));
        net.bias_mut(l).copy_from_slice(&flat(&b[l]));
    }
    net
}

fn check_mlp(what: &str, net: &Mlp<f64>, v: &Value) {
    let (w, b) = (
        v["weights"].as_array().expect("weights"),
        v["biases"].as_array().expect("biases"),
    );
    assert_eq!(w.len(), net.spec().depth(), "{what}: layer count");
    for l in 0..w.len() {
        close(
            &format!("{what}.layers.{l}.weight"),
            net.weight(l),
            &flat(&w[l]),
        );
        close(
            &format!("{what}.layers.{l}.bias"),
            net.bias(l),
            &flat(&b[l]),
        );
    }
}

const CRITIC_KEYS: [(&str, &str); 8] = [
    ("ws", "state.weight"),
    ("bs", "state.bias"),
    ("wa", "action.weight"),
    ("ba", "action.bias"),
    ("wj", "joint.weight"),
    ("bj", "joint.bias"),
    ("wo", "out.weight"),
    ("bo", "out.bias"),
];

fn critic_activation(file: &Value) -> Activation {
    let name = file
        .get("activation")
        .or_else(|| file.get("critic_activation"))
        .and_then(Value::as_str)
        .unwrap_or("relu");
    Activation::parse(name).expect("known activation")
}

/// A critic from `{ws, bs, wa, ba, wj, bj, wo, bo}`.
fn critic_from(v: &Value, act: Activation) -> Critic<f64> {
    let rows = |k: &str| v[k].as_array().expect("matrix").len();
    let cols = |k: &str| v[k][0].as_array().expect("row").len();
    let spec = CriticSpec {
        obs_dim: cols("ws"),
        act_dim: cols("wa"),
        state_width: rows("ws"),
        action_width: rows("wa"),
        joint_width: rows("wj"),
        activation: act,
    };
    let mut c = Critic::zeros(spec).expect("valid critic");
    let slots = c.tensors();
    for (key, name) in CRITIC_KEYS {
        let slot = slots.iter().find(|s| s.name == name).expect("slot");
        let vals = flat(&v[key]);
        assert_eq!(vals.len(), slot.len(), "critic {key} size");
        c.params_mut()[slot.offset..slot.offset + slot.len()].copy_from_slice(&vals);
    }
    c
}

/// Compare a flat critic vector (parameters or gradients) with `{ws, ...}`.
fn check_critic_vec(what: &str, c: &Critic<f64>, got: &[f64], v: &Value) {
    for slot in c.tensors() {
        let key = CRITIC_KEYS
            .iter()
            .find(|(_, n)| *n == slot.name)
            .expect("key")
            .0;
        close(
            &format!("{what}.{key}"),
            &got[slot.offset..slot.offset + slot.len()],
            &flat(&v[key]),
        );
    }
}

#[test]
fn mlp_forward_and_backward_match_pytorch() {
    for (name, f) in fixtures("mlp") {
        let spec = MlpSpec::new(sizes(&f["sizes"]), activations(&f["activations"])).expect("spec");
        let net = mlp_from(spec, &f);
        let x = samples(&f["x"]);
        let mut tape = net.tape(x.ncols());
        let y = net.forward(&x, &mut tape).clone();
        close(&format!("{name} y"), &rows_of(&y), &flat(&f["y"]));
        let dy = samples(&f["dy"]);
        let mut grad = vec![0.0; net.num_params()];
        let mut dx = DMatrix::zeros(x.nrows(), x.ncols());
        net.backward(&x, &mut tape, &dy, &mut grad, Some(&mut dx));
        close(&format!("{name} dx"), &rows_of(&dx), &flat(&f["dx"]));
        let mut g = Mlp::zeros(net.spec().clone());
        g.params_mut().copy_from_slice(&grad);
        let d = serde_json::json!({ "weights": f["dweights"], "biases": f["dbiases"] });
        check_mlp(&format!("{name} d"), &g, &d);
    }
}

/// `network.tanh = "fast"` (the rational tanh, `Activation::TanhFast`) is not held to the
/// golden tolerance above: its error (3.6e-7 in f32, 2.6e-7 in f64, relative, `nn::float`)
/// passes through every layer. What it does keep: the MLP files' outputs and input gradients
/// within FAST_TOL (relative to max(|value|, 1)) of PyTorch's exact tanh, in f64: measured worst
/// 3.4e-8 on these files, with one value near zero outside the exact tanh's tolerance.
const FAST_TOL: f64 = 1e-6;

#[test]
fn mlp_with_the_fast_tanh_stays_within_its_tolerance_of_pytorch() {
    let mut worst = 0.0f64;
    let (mut tested, mut outside) = (0, 0);
    for (name, f) in fixtures("mlp") {
        let acts: Vec<Activation> = activations(&f["activations"])
            .into_iter()
            .map(|a| {
                if a == Activation::Tanh {
                    Activation::TanhFast
                } else {
                    a
                }
            })
            .collect();
        if !acts.contains(&Activation::TanhFast) {
            continue;
        }
        tested += 1;
        let spec = MlpSpec::new(sizes(&f["sizes"]), acts).expect("spec");
        let net = mlp_from(spec, &f);
        let x = samples(&f["x"]);
        let mut tape = net.tape(x.ncols());
        let y = net.forward(&x, &mut tape).clone();
        let dy = samples(&f["dy"]);
        let mut grad = vec![0.0; net.num_params()];
        let mut dx = DMatrix::zeros(x.nrows(), x.ncols());
        net.backward(&x, &mut tape, &dy, &mut grad, Some(&mut dx));
        for (what, got, want) in [
            ("y", rows_of(&y), flat(&f["y"])),
            ("dx", rows_of(&dx), flat(&f["dx"])),
        ] {
            for (g, w) in got.iter().zip(&want) {
                let d = (g - w).abs() / w.abs().max(1.0);
                worst = worst.max(d);
                if (g - w).abs() > (REL * w.abs()).max(ABS) {
                    outside += 1;
                }
                assert!(d <= FAST_TOL, "{name} {what}: got {g:e}, expected {w:e}");
            }
        }
    }
    eprintln!(
        "fast tanh: worst difference from PyTorch {worst:e} (relative, absolute below 1); \
         {outside} values outside the exact tanh's golden tolerance"
    );
    assert!(tested > 0, "no MLP golden file with tanh");
}

#[test]
fn critic_forward_and_backward_match_pytorch() {
    for (name, f) in fixtures("critic") {
        let c = critic_from(&f["params"], critic_activation(&f));
        let (s, a) = (samples(&f["s"]), samples(&f["a"]));
        let n = s.ncols();
        let mut tape = c.tape(n);
        let q = c.forward(&s, &a, &mut tape).clone();
        close(&format!("{name} q"), &rows_of(&q), &flat(&f["q"]));
        let mut grad = vec![0.0; c.num_params()];
        let mut ds = DMatrix::zeros(s.nrows(), n);
        let mut da = DMatrix::zeros(a.nrows(), n);
        c.backward(
            &s,
            &a,
            &mut tape,
            &vec![1.0; n],
            CriticGrads::all(&mut grad, &mut ds, &mut da),
        );
        close(&format!("{name} dq_ds"), &rows_of(&ds), &flat(&f["dq_ds"]));
        close(&format!("{name} dq_da"), &rows_of(&da), &flat(&f["dq_da"]));
        check_critic_vec(&format!("{name} d"), &c, &grad, &f["dparams"]);
    }
}

#[test]
fn adam_matches_torch_optim_adam() {
    for (name, f) in fixtures("adam") {
        let mut cfg = AdamConfig::with_lr(num(&f["lr"]));
        cfg.beta1 = num(&f["beta1"]);
        cfg.beta2 = num(&f["beta2"]);
        cfg.eps = num(&f["eps"]);
        cfg.weight_decay = f.get("weight_decay").map(num).unwrap_or(0.0);
        let mut p = flat(&f["params0"]);
        let mut opt = Adam::<f64>::new(p.len(), cfg);
        let grads = f["grads"].as_array().expect("grads");
        let after = f["params"].as_array().expect("params");
        assert_eq!(grads.len(), after.len());
        for (k, (g, want)) in grads.iter().zip(after).enumerate() {
            opt.step(&mut p, &flat(g));
            close(&format!("{name} step {}", k + 1), &p, &flat(want));
        }
    }
}

#[test]
fn ddpg_update_matches_pytorch() {
    for (name, f) in fixtures("ddpg_update") {
        let spec = MlpSpec::new(
            sizes(&f["actor_sizes"]),
            activations(&f["actor_activations"]),
        )
        .expect("spec");
        let act = critic_activation(&f);
        let actor = mlp_from(spec.clone(), &f["actor"]);
        let critic = critic_from(&f["critic"], act);
        let b = &f["batch"];
        let mut batch = Minibatch::<f64>::new(actor.input_dim(), actor.output_dim(), 0);
        batch.s = samples(&b["s"]);
        batch.a = samples(&b["a"]);
        batch.r = samples(&b["r"]);
        batch.s2 = samples(&b["s2"]);
        batch.terminated = samples(&b["terminated"]);
        let n = batch.len();
        batch.lambda = DMatrix::zeros(1, n);
        batch.a_w = DMatrix::zeros(actor.output_dim(), n);
        let mut ac = ActorCritic::new(
            actor,
            critic,
            true,
            AdamConfig::with_lr(num(&f["actor_lr"])),
            AdamConfig::with_lr(num(&f["critic_lr"])),
            n,
        );
        // The file's targets are not copies of the online networks.
        ac.actor_target = Some(mlp_from(spec, &f["actor_target"]));
        ac.critic_target = Some(critic_from(&f["critic_target"], act));

        let mut y = vec![0.0; n];
        ac.td_target(&batch, num(&f["gamma"]), true, &mut y);
        close(&format!("{name} target_y"), &y, &flat(&f["target_y"]));
        let critic_loss = ac.critic_step(&batch, &y);
        close(
            &format!("{name} critic_loss"),
            &[critic_loss],
            &[num(&f["critic_loss"])],
        );
        let actor_loss = ac.actor_step(&batch, None);
        close(
            &format!("{name} actor_loss"),
            &[actor_loss],
            &[num(&f["actor_loss"])],
        );
        ac.soft_update(num(&f["tau"]));

        let after = &f["after"];
        check_mlp(&format!("{name} after.actor"), &ac.actor, &after["actor"]);
        check_critic_vec(
            &format!("{name} after.critic"),
            &ac.critic,
            ac.critic.params(),
            &after["critic"],
        );
        let at = ac.actor_target.as_ref().expect("target actor");
        check_mlp(
            &format!("{name} after.actor_target"),
            at,
            &after["actor_target"],
        );
        let ct = ac.critic_target.as_ref().expect("target critic");
        check_critic_vec(
            &format!("{name} after.critic_target"),
            ct,
            ct.params(),
            &after["critic_target"],
        );
    }
}
