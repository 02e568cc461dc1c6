//! Finite-difference checks of every analytic gradient, in f64, on random shapes and
//! activations: MLP and critic (parameters and inputs), and the actor and critic losses of the
//! actor-critic update including the behaviour-cloning term. Central differences with step
//! 1e-6; the proptest seed is fixed so the cases (and any ReLU kink) are the same every run.

use nalgebra::DMatrix;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};
use rand::RngExt;

use wac::nn::{Activation, AdamConfig, Critic, CriticGrads, CriticSpec, Mlp, MlpSpec, Network};
use wac::rl::ac::{ActorCritic, BcTerm, Minibatch};
use wac::seeding::{self, Rng};

const H: f64 = 1e-6;

fn config(cases: u32) -> Config {
    Config {
        cases,
        rng_seed: RngSeed::Fixed(20_240_306),
        failure_persistence: None,
        ..Config::default()
    }
}

fn act_of(i: u8) -> Activation {
    [Activation::Tanh, Activation::Relu, Activation::Identity][usize::from(i % 3)]
}

fn uniform(rng: &mut Rng, scale: f64) -> f64 {
    scale * (2.0 * rng.random::<f64>() - 1.0)
}

fn random_matrix(rng: &mut Rng, rows: usize, cols: usize, scale: f64) -> DMatrix<f64> {
    DMatrix::from_fn(rows, cols, |_, _| uniform(rng, scale))
}

/// Central difference of `f` at `x[i]`.
fn central(x: &mut [f64], i: usize, mut f: impl FnMut(&[f64]) -> f64) -> f64 {
    let x0 = x[i];
    x[i] = x0 + H;
    let up = f(x);
    x[i] = x0 - H;
    let down = f(x);
    x[i] = x0;
    (up - down) / (2.0 * H)
}

fn agree(what: &str, i: usize, analytic: f64, numeric: f64) -> Result<(), TestCaseError> {
    prop_assert!(
        (analytic - numeric).abs() <= 1e-6 + 1e-5 * analytic.abs(),
        "{what}[{i}]: analytic {analytic:e}, finite difference {numeric:e}"
    );
    Ok(())
}

/// sum(c .* net(x)).
fn mlp_loss(net: &Mlp<f64>, x: &DMatrix<f64>, c: &DMatrix<f64>) -> f64 {
    let mut tape = net.tape(x.ncols());
    net.forward(x, &mut tape).dot(c)
}

proptest! {
    #![proptest_config(config(48))]

    #[test]
    fn mlp_gradients_match_finite_differences(
        widths in prop::collection::vec(1usize..7, 2..6),
        acts in prop::collection::vec(0u8..3, 5),
        n in 1usize..5,
        seed in any::<u64>(),
    ) {
        let depth = widths.len() - 1;
        let spec = MlpSpec::new(widths.clone(), acts[..depth].iter().map(|a| act_of(*a)).collect())
            .expect("valid spec");
        let mut rng = seeding::stream(seed, "gradcheck");
        let mut net = Mlp::<f64>::zeros(spec);
        for p in net.params_mut() {
            *p = uniform(&mut rng, 0.9);
        }
        let x = random_matrix(&mut rng, widths[0], n, 1.5);
        let c = random_matrix(&mut rng, widths[depth], n, 1.0);

        let mut tape = net.tape(n);
        net.forward(&x, &mut tape);
        let mut grad = vec![0.0; net.num_params()];
        let mut dx = DMatrix::zeros(widths[0], n);
        net.backward(&x, &mut tape, &c, &mut grad, Some(&mut dx));

        let mut p = net.params().to_vec();
        for (i, g) in grad.iter().enumerate() {
            let mut probe = net.clone();
            let fd = central(&mut p, i, |q| {
                probe.params_mut().copy_from_slice(q);
                mlp_loss(&probe, &x, &c)
            });
            agree("mlp dparams", i, *g, fd)?;
        }
        let mut xs = x.as_slice().to_vec();
        for i in 0..xs.len() {
            let fd = central(&mut xs, i, |q| {
                let xq = DMatrix::from_column_slice(widths[0], n, q);
                mlp_loss(&net, &xq, &c)
            });
            agree("mlp dx", i, dx.as_slice()[i], fd)?;
        }
    }

    #[test]
    fn critic_gradients_match_finite_differences(
        dims in prop::collection::vec(1usize..6, 5),
        act in 0u8..3,
        n in 1usize..5,
        seed in any::<u64>(),
    ) {
        let spec = CriticSpec {
            obs_dim: dims[0],
            act_dim: dims[1].min(4),
            state_width: dims[2],
            action_width: dims[3],
            joint_width: dims[4],
            activation: act_of(act),
        };
        let mut rng = seeding::stream(seed, "gradcheck-critic");
        let mut critic = Critic::<f64>::zeros(spec.clone()).expect("valid");
        for p in critic.params_mut() {
            *p = uniform(&mut rng, 0.9);
        }
        let s = random_matrix(&mut rng, spec.obs_dim, n, 1.5);
        let a = random_matrix(&mut rng, spec.act_dim, n, 1.0);
        let c: Vec<f64> = (0..n).map(|_| uniform(&mut rng, 1.0)).collect();
        let loss = |cr: &Critic<f64>, s: &DMatrix<f64>, a: &DMatrix<f64>| {
            let mut tape = cr.tape(n);
            cr.forward(s, a, &mut tape).iter().zip(&c).map(|(q, ci)| q * ci).sum::<f64>()
        };

        let mut tape = critic.tape(n);
        critic.forward(&s, &a, &mut tape);
        let mut grad = vec![0.0; critic.num_params()];
        let mut ds = DMatrix::zeros(spec.obs_dim, n);
        let mut da = DMatrix::zeros(spec.act_dim, n);
        critic.backward(&s, &a, &mut tape, &c, CriticGrads::all(&mut grad, &mut ds, &mut da));

        let mut p = critic.params().to_vec();
        for (i, g) in grad.iter().enumerate() {
            let mut probe = critic.clone();
            let fd = central(&mut p, i, |q| {
                probe.params_mut().copy_from_slice(q);
                loss(&probe, &s, &a)
            });
            agree("critic dparams", i, *g, fd)?;
        }
        let mut sv = s.as_slice().to_vec();
        for i in 0..sv.len() {
            let fd = central(&mut sv, i, |q| loss(&critic, &DMatrix::from_column_slice(spec.obs_dim, n, q), &a));
            agree("critic ds", i, ds.as_slice()[i], fd)?;
        }
        let mut av = a.as_slice().to_vec();
        for i in 0..av.len() {
            let fd = central(&mut av, i, |q| loss(&critic, &s, &DMatrix::from_column_slice(spec.act_dim, n, q)));
            agree("critic da", i, da.as_slice()[i], fd)?;
        }
        // Asking for fewer gradients gives the same ones.
        let mut da_only = DMatrix::zeros(spec.act_dim, n);
        critic.forward(&s, &a, &mut tape);
        critic.backward(&s, &a, &mut tape, &c, CriticGrads::action(&mut da_only));
        prop_assert_eq!(da_only, da);
        let mut ds_only = DMatrix::zeros(spec.obs_dim, n);
        critic.forward(&s, &a, &mut tape);
        critic.backward(&s, &a, &mut tape, &c, CriticGrads::state(&mut ds_only));
        prop_assert_eq!(ds_only, ds);
    }
}

/// A small learner and batch for the loss checks.
fn small_learner(seed: u64, act: Activation, n: usize) -> (ActorCritic<f64>, Minibatch<f64>) {
    let mut rng = seeding::stream(seed, "gradcheck-ac");
    let spec = MlpSpec::stack(5, &[6, 4], 3, act, Activation::Tanh);
    let mut actor = Mlp::<f64>::zeros(spec);
    for p in actor.params_mut() {
        *p = uniform(&mut rng, 0.8);
    }
    let cspec = CriticSpec {
        obs_dim: 5,
        act_dim: 3,
        state_width: 4,
        action_width: 5,
        joint_width: 6,
        activation: act,
    };
    let mut critic = Critic::<f64>::zeros(cspec).expect("valid");
    for p in critic.params_mut() {
        *p = uniform(&mut rng, 0.8);
    }
    let ac = ActorCritic::new(
        actor,
        critic,
        false,
        AdamConfig::with_lr(1e-3),
        AdamConfig::with_lr(1e-3),
        n,
    );
    let mut b = Minibatch::new(5, 3, n);
    b.s = random_matrix(&mut rng, 5, n, 1.5);
    b.a = random_matrix(&mut rng, 3, n, 1.0);
    b.a_w = random_matrix(&mut rng, 3, n, 1.0);
    b.lambda = DMatrix::from_fn(1, n, |_, _| rng.random::<f64>());
    (ac, b)
}

#[test]
fn actor_loss_gradient_with_bc_term_matches_finite_differences() {
    // The third case has a floor (wac.bc_floor) above about half of the batch's lambdas.
    for (seed, act, floor) in [
        (1, Activation::Tanh, 0.0),
        (2, Activation::Relu, 0.0),
        (3, Activation::Tanh, 0.5),
    ] {
        let (mut ac, batch) = small_learner(seed, act, 6);
        let bc = Some(BcTerm { weight: 0.7, floor });
        let (_, grad) = ac.actor_loss_grad(&batch, bc);
        let grad = grad.to_vec();
        let (plain_loss, plain) = ac.actor_loss_grad(&batch, None);
        let plain = plain.to_vec();
        assert!(
            grad.iter().zip(&plain).any(|(g, p)| (g - p).abs() > 1e-3),
            "the BC term changes the gradient"
        );
        let (zero_loss, zero) = ac.actor_loss_grad(&batch, Some(BcTerm { weight: 0.0, floor }));
        assert_eq!((zero_loss, zero.to_vec()), (plain_loss, plain));
        let mut p = ac.actor.params().to_vec();
        for (i, g) in grad.iter().enumerate() {
            let fd = central(&mut p, i, |q| {
                ac.actor.params_mut().copy_from_slice(q);
                ac.actor_loss_grad(&batch, bc).0
            });
            assert!(
                (g - fd).abs() <= 1e-6 + 1e-5 * g.abs(),
                "actor loss d[{i}]: analytic {g:e}, fd {fd:e}"
            );
        }
    }
}

#[test]
fn critic_loss_gradient_matches_finite_differences() {
    let (mut ac, batch) = small_learner(4, Activation::Tanh, 5);
    let y: Vec<f64> = (0..5).map(|i| 0.1 * i as f64 - 0.2).collect();
    let grad = ac.critic_loss_grad(&batch, &y).1.to_vec();
    let mut p = ac.critic.params().to_vec();
    for (i, g) in grad.iter().enumerate() {
        let fd = central(&mut p, i, |q| {
            ac.critic.params_mut().copy_from_slice(q);
            ac.critic_loss_grad(&batch, &y).0
        });
        assert!(
            (g - fd).abs() <= 1e-6 + 1e-5 * g.abs(),
            "critic loss d[{i}]: analytic {g:e}, fd {fd:e}"
        );
    }
}

#[test]
fn critic_action_grad_is_per_sample_dq_da() {
    let (mut ac, batch) = small_learner(5, Activation::Tanh, 4);
    let (mean_q, da) = ac.critic_action_grad(&batch.s, &batch.a);
    let da = da.clone();
    let before = ac.critic.params().to_vec();
    let q = |ac: &ActorCritic<f64>, a: &DMatrix<f64>| {
        let mut t = ac.critic.tape(4);
        ac.critic.forward(&batch.s, a, &mut t).clone()
    };
    let q0 = q(&ac, &batch.a);
    assert!((mean_q - q0.mean()).abs() < 1e-12);
    let mut av = batch.a.as_slice().to_vec();
    for i in 0..av.len() {
        let fd = central(&mut av, i, |x| {
            q(&ac, &DMatrix::from_column_slice(3, 4, x)).sum()
        });
        assert!((da.as_slice()[i] - fd).abs() < 1e-6, "dq/da[{i}]");
    }
    assert_eq!(ac.critic.params(), &before[..], "the critic is not changed");
}
