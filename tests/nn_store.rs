//! Weights on disk: bit-exact save/load round trips (single networks and a whole training
//! checkpoint with Adam states), the safetensors layout a Python user sees, and clean one-line
//! errors for missing, truncated, corrupted and mismatched files.

use std::collections::HashMap;

use nalgebra::DMatrix;
use safetensors::{Dtype, SafeTensors, tensor::TensorView};

use wac::Error;
use wac::nn::{
    ActorInference, AdamConfig, Critic, CriticSpec, Mlp, MlpSpec, Network, OutputInit, Real,
    TensorSet,
};
use wac::rl::ac::{ActorCritic, Minibatch, MlpLearner};
use wac::seeding;

fn actor(seed: u64) -> Mlp<Real> {
    Mlp::init(
        MlpSpec::actor(16, 4),
        OutputInit::Uniform(3e-3),
        &mut seeding::stream(seed, "store"),
    )
}

fn learner(seed: u64) -> ActorCritic<Real> {
    let mut rng = seeding::stream(seed, "store-ac");
    let a = Mlp::init(MlpSpec::actor(16, 4), OutputInit::Uniform(3e-3), &mut rng);
    let c = Critic::init(
        CriticSpec::method(16, 4),
        OutputInit::Uniform(3e-3),
        &mut rng,
    )
    .expect("valid");
    ActorCritic::new(
        a,
        c,
        true,
        AdamConfig::with_lr(2e-4),
        AdamConfig::with_lr(1e-3),
        8,
    )
}

fn batch(seed: u64) -> Minibatch<Real> {
    let mut b = Minibatch::new(16, 4, 8);
    let mut k = seed as f32;
    let mut next = || {
        k += 1.0;
        (k * 0.618).sin()
    };
    for v in b.s.iter_mut().chain(b.s2.iter_mut()).chain(b.a.iter_mut()) {
        *v = next();
    }
    for v in b.r.iter_mut() {
        *v = 0.1 * next();
    }
    b
}

/// The update's pieces in the DDPG order (what `rl/ddpg.rs` runs on a sampled batch); returns
/// the critic and actor losses.
fn update(ac: &mut ActorCritic<Real>, b: &Minibatch<Real>) -> (f64, f64) {
    let mut y = vec![0.0; b.len()];
    ac.td_target(b, 0.99, true, &mut y);
    let losses = (ac.critic_step(b, &y), ac.actor_step(b, None));
    ac.soft_update(0.005);
    losses
}

fn saved_actor_bytes() -> Vec<u8> {
    let mut set = TensorSet::new();
    actor(1).save_to(&mut set, "actor").expect("save");
    set.to_bytes().expect("encode")
}

fn is_model_error(r: Result<impl std::fmt::Debug, Error>, want: &str) {
    match r {
        Err(Error::Model(m)) => {
            assert!(!m.contains('\n'), "one line: {m}");
            assert!(m.contains(want), "`{m}` should mention `{want}`");
        }
        other => panic!("expected a model error mentioning `{want}`, got {other:?}"),
    }
}

#[test]
fn actor_round_trip_is_bit_exact() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("actor.safetensors");
    let net = actor(1);
    let mut set = TensorSet::new();
    net.save_to(&mut set, "actor").expect("save");
    set.set_meta("run", "unit test");
    set.save(&path).expect("write");
    assert!(
        !dir.path().join("actor.safetensors.tmp").exists(),
        "no temporary file left"
    );

    let loaded = TensorSet::load(&path).expect("read");
    assert_eq!(loaded.meta("run"), Some("unit test"));
    let back: Mlp<Real> = Mlp::load_from(&loaded, "actor").expect("actor");
    assert_eq!(back, net);

    let obs: [f64; 16] = std::array::from_fn(|i| (i as f64 * 0.7).cos() * 3.0);
    let (mut a, mut b) = (
        ActorInference::new(&net, 16).expect("actor"),
        ActorInference::new(&back, 16).expect("actor"),
    );
    assert_eq!(
        a.forward(&obs).map(f64::to_bits),
        b.forward(&obs).map(f64::to_bits)
    );
    let x = DMatrix::from_fn(16, 5, |i, j| ((i * 5 + j) as f32 * 0.3).sin());
    let (mut ta, mut tb) = (net.tape(5), back.tape(5));
    assert_eq!(net.forward(&x, &mut ta), back.forward(&x, &mut tb));

    // Loading into an existing network of the same architecture works too.
    let mut other = actor(2);
    assert_ne!(other, net);
    other.load_into(&loaded, "actor").expect("load into");
    assert_eq!(other, net);
}

#[test]
fn checkpoint_round_trip_resumes_exactly() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("checkpoint.safetensors");
    let mut ac = learner(3);
    let mut gain = MlpLearner::new(
        Mlp::<Real>::init(
            MlpSpec::gain_net(16, 7),
            OutputInit::Zeros,
            &mut seeding::stream(3, "gain"),
        ),
        AdamConfig::with_lr(1e-4),
        8,
    );
    let b = batch(1);
    let dy = DMatrix::from_fn(7, 8, |i, j| ((i + 2 * j) as f32 * 0.1).sin());
    for _ in 0..3 {
        update(&mut ac, &b);
        gain.forward(&b.s);
        gain.step(&b.s, &dy);
    }
    let mut set = TensorSet::new();
    ac.save_to(&mut set).expect("save learner");
    gain.net.save_to(&mut set, "watcher").expect("save watcher");
    gain.opt
        .save_to(&mut set, "watcher_adam", &gain.net.tensors())
        .expect("save watcher adam");
    set.set_meta("env_steps", "12345");
    set.save(&path).expect("write");

    let loaded = TensorSet::load(&path).expect("read");
    assert_eq!(loaded.meta("env_steps"), Some("12345"));
    let mut ac2 = learner(99);
    ac2.load_from(&loaded).expect("restore learner");
    let mut gain2 = MlpLearner::new(
        Mlp::<Real>::zeros(MlpSpec::gain_net(16, 7)),
        AdamConfig::with_lr(1e-4),
        8,
    );
    gain2
        .net
        .load_into(&loaded, "watcher")
        .expect("restore watcher");
    gain2
        .opt
        .load_from(&loaded, "watcher_adam", &gain2.net.tensors())
        .expect("restore watcher adam");
    assert_eq!(ac2.actor_opt.steps(), 3);

    for k in 0..2 {
        let b = batch(10 + k);
        let s1 = update(&mut ac, &b);
        let s2 = update(&mut ac2, &b);
        assert_eq!(s1, s2);
        gain.forward(&b.s);
        gain.step(&b.s, &dy);
        gain2.forward(&b.s);
        gain2.step(&b.s, &dy);
    }
    assert_eq!(ac.actor, ac2.actor);
    assert_eq!(ac.critic, ac2.critic);
    assert_eq!(ac.actor_target, ac2.actor_target);
    assert_eq!(ac.critic_target, ac2.critic_target);
    assert_eq!(ac.actor_opt, ac2.actor_opt);
    assert_eq!(ac.critic_opt, ac2.critic_opt);
    assert_eq!(gain.net, gain2.net);
}

#[test]
fn layout_is_what_python_sees() {
    let bytes = saved_actor_bytes();
    let n = u64::from_le_bytes(bytes[..8].try_into().expect("8 bytes")) as usize;
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).expect("JSON header");
    assert_eq!(header["actor.layers.0.weight"]["dtype"], "F32");
    assert_eq!(
        header["actor.layers.0.weight"]["shape"],
        serde_json::json!([64, 16])
    );
    assert_eq!(
        header["actor.layers.3.bias"]["shape"],
        serde_json::json!([4])
    );
    let meta = &header["__metadata__"];
    assert_eq!(meta["format"], "wac-nn");
    assert_eq!(meta["format_version"], "1");
    let arch: serde_json::Value =
        serde_json::from_str(meta["actor.arch"].as_str().expect("arch")).expect("arch JSON");
    assert_eq!(arch["sizes"], serde_json::json!([16, 64, 64, 64, 4]));
    assert_eq!(
        arch["activations"],
        serde_json::json!(["tanh", "tanh", "tanh", "tanh"])
    );
    // Row-major [out][in]: element (1, 0) of the first weight is the 17th value.
    let st = SafeTensors::deserialize(&bytes).expect("valid");
    let w = st.tensor("actor.layers.0.weight").expect("weight");
    let v = f32::from_le_bytes(w.data()[16 * 4..17 * 4].try_into().expect("4 bytes"));
    assert_eq!(v, actor(1).weight(0)[16]);
}

#[test]
fn missing_truncated_and_corrupted_files_fail_cleanly() {
    let dir = tempfile::tempdir().expect("tempdir");
    match TensorSet::load(&dir.path().join("nope.safetensors")) {
        Err(Error::Io { context, .. }) => assert!(context.contains("nope.safetensors")),
        other => panic!("expected an I/O error, got {other:?}"),
    }
    let bytes = saved_actor_bytes();
    let n = u64::from_le_bytes(bytes[..8].try_into().expect("8 bytes")) as usize;
    for cut in [0, 3, 8, 8 + n / 2, 8 + n, bytes.len() - 1] {
        is_model_error(
            TensorSet::from_bytes(&bytes[..cut], "cut"),
            "not a valid safetensors file",
        );
    }
    let path = dir.path().join("cut.safetensors");
    std::fs::write(&path, &bytes[..bytes.len() / 2]).expect("write");
    is_model_error(TensorSet::load(&path), "cut.safetensors");

    let mut flipped = bytes.clone();
    let last = flipped.len() - 10;
    flipped[last] ^= 0x10;
    is_model_error(TensorSet::from_bytes(&flipped, "flip"), "checksum mismatch");

    let mut header = bytes.clone();
    header[9] = b'#';
    is_model_error(
        TensorSet::from_bytes(&header, "hdr"),
        "not a valid safetensors file",
    );

    is_model_error(
        TensorSet::from_bytes(b"definitely not a tensor file", "junk"),
        "not a valid",
    );
}

/// The actor file rebuilt with `edit` applied to its tensors and metadata (no checksum).
fn rebuilt(
    edit: impl FnOnce(&mut Vec<(String, Dtype, Vec<usize>, Vec<u8>)>, &mut HashMap<String, String>),
) -> Vec<u8> {
    let bytes = saved_actor_bytes();
    let st = SafeTensors::deserialize(&bytes).expect("valid");
    let (_, header) = SafeTensors::read_metadata(&bytes).expect("valid");
    let mut meta = header.metadata().clone().expect("metadata");
    meta.remove("crc32");
    let mut tensors: Vec<_> = st
        .tensors()
        .into_iter()
        .map(|(name, v)| (name, v.dtype(), v.shape().to_vec(), v.data().to_vec()))
        .collect();
    edit(&mut tensors, &mut meta);
    let views: Vec<(String, TensorView<'_>)> = tensors
        .iter()
        .map(|(n, d, s, b)| (n.clone(), TensorView::new(*d, s.clone(), b).expect("view")))
        .collect();
    safetensors::serialize(views, Some(meta.into_iter().collect())).expect("serialize")
}

fn load_actor(bytes: &[u8]) -> Result<Mlp<Real>, Error> {
    let set = TensorSet::from_bytes(bytes, "edited")?;
    let mut net = actor(5);
    net.load_into(&set, "actor")?;
    Ok(net)
}

#[test]
fn mismatched_files_fail_cleanly() {
    // Unchanged apart from the dropped checksum: loads.
    load_actor(&rebuilt(|_, _| {})).expect("a file without checksum loads");

    let missing = rebuilt(|t, _| t.retain(|(n, ..)| n != "actor.layers.1.bias"));
    is_model_error(load_actor(&missing), "no tensor `actor.layers.1.bias`");

    let reshaped = rebuilt(|t, _| {
        let w = t
            .iter_mut()
            .find(|(n, ..)| n == "actor.layers.0.weight")
            .expect("weight");
        w.2 = vec![16, 64];
    });
    is_model_error(
        load_actor(&reshaped),
        "has shape [16, 64], expected [64, 16]",
    );

    let ints = rebuilt(|t, _| {
        let w = t
            .iter_mut()
            .find(|(n, ..)| n == "actor.layers.2.bias")
            .expect("bias");
        w.1 = Dtype::I32;
    });
    is_model_error(load_actor(&ints), "dtype I32");

    let renamed = rebuilt(|t, _| {
        for x in t.iter_mut() {
            x.0 = x.0.replace("layers", "layer");
        }
    });
    is_model_error(load_actor(&renamed), "no tensor `actor.layers.0.weight`");

    let other_arch = rebuilt(|_, m| {
        m.insert(
            "actor.arch".into(),
            r#"{"kind":"mlp","sizes":[16,32,4],"activations":["tanh","tanh"]}"#.into(),
        );
    });
    is_model_error(load_actor(&other_arch), "expected [16, 64, 64, 64, 4]");

    let future = rebuilt(|_, m| {
        m.insert("format_version".into(), "99".into());
    });
    is_model_error(load_actor(&future), "format_version `99`");

    let foreign = rebuilt(|_, m| {
        m.remove("format");
    });
    is_model_error(load_actor(&foreign), "no `format`");

    // The right file, the wrong network.
    let set = TensorSet::from_bytes(&saved_actor_bytes(), "actor file").expect("valid");
    is_model_error(
        Critic::<Real>::load_from(&set, "critic"),
        "no `critic.arch`",
    );
    let mut wrong_kind = set.clone();
    wrong_kind.set_meta("critic.arch", set.meta("actor.arch").expect("arch"));
    is_model_error(
        Critic::<Real>::load_from(&wrong_kind, "critic"),
        "expected a critic",
    );
    let gain = Mlp::<Real>::zeros(MlpSpec::gain_net(16, 7));
    let mut g = gain.clone();
    is_model_error(g.load_into(&set, "actor"), "expected [16, 32, 32, 32, 7]");
    assert_eq!(g, gain, "a failed load changes nothing");
}
