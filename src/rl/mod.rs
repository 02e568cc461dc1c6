//! Learning: the actor-critic update shared by QAC, DDPG, WAC and TD3 (docs/method.md §3-§5),
//! replay, noise, the blend schedule, the watcher, and the four learners.

pub mod ac;
pub mod ddpg;
pub mod learner;
pub mod noise;
pub mod qac;
pub mod replay;
pub mod schedule;
pub mod td3;
pub mod wac;
pub mod watcher;

use crate::config::{Algo, Config};
use crate::error::Result;
use crate::seeding::Rng;

/// Build the learner of `config.train.algo`, its networks initialised from `rng`.
pub fn make_learner(config: &Config, rng: &mut Rng) -> Result<Box<dyn learner::Learner>> {
    Ok(match config.train.algo {
        Algo::Qac => Box::new(qac::Qac::new(config, rng)?),
        Algo::Ddpg => Box::new(ddpg::Ddpg::new(config, rng)?),
        Algo::Wac => Box::new(wac::Wac::new(config, rng)?),
        Algo::Td3 => Box::new(td3::Td3::new(config, rng)?),
    })
}
