//! Offline RL algorithms, one file each (BEAR's behaviour model and MMD in `bear/` beside it),
//! and the Peer-Influenced Constraint they share.
//!
//! Every algorithm implements [`Algorithm`]: `update` takes a sampled batch and returns its
//! [`Metrics`]; `policy` hands out a snapshot of the acting policy for evaluation (which also
//! spells out what it computes, [`PolicyStructure`], for export to other frameworks); `explore`
//! gives the behaviour policy that online runs and dataset collection act with; `tensors`,
//! `counters` and `load` carry its whole training state for checkpoints. Algorithms never open
//! files, print or know about the CLI; the training loop in [`crate::run`] drives them all.
//!
//! | name      | file          | paper |
//! |-----------|---------------|-------|
//! | `td3-bc`  | [`td3_bc`]    | Fujimoto & Gu 2021 |
//! | `pic-td3` | [`td3_bc`] + [`pic`] | PIC paper, Algorithm 2 |
//! | `iql`     | [`iql`]       | Kostrikov, Nair & Levine 2021 |
//! | `pic-iql` | [`iql`] + [`pic`] | PIC paper, Appendix F.3 |
//! | `bc`      | [`bc`]        | behaviour cloning (CORL's `any_percent_bc`) |
//! | `prdc`    | [`prdc`]      | Ran et al. 2023, arXiv:2306.06569 |
//! | `td3`     | [`td3_bc`], no constraint | Fujimoto et al. 2018 (online runs) |
//! | `cql`     | [`cql`]       | Kumar et al. 2020, arXiv:2006.04779 |
//! | `sac-n`   | [`sac_n`]     | An et al. 2021, arXiv:2110.01548 |
//! | `edac`    | [`sac_n`] + ES term | An et al. 2021, arXiv:2110.01548 |
//! | `epic`    | [`sac_n`] + ES + [`pic`] | PIC paper, Algorithm 1 |
//! | `pic-sac` | [`sac_n`], N = 2, + [`pic`] | PIC paper, §3.2 |
//! | `sac`     | [`sac_n`], N = 2 | Haarnoja et al. 2018 (online runs) |
//! | `bear`    | [`bear`]      | Kumar et al. 2019, arXiv:1906.00949 |

pub mod bc;
pub mod bear;
pub mod cql;
pub mod iql;
pub mod phase_clock;
pub mod pic;
pub mod prdc;
pub mod sac_n;
pub mod td3_bc;

mod common;
#[cfg(test)]
mod fixtures;

pub use phase_clock::PhaseClock;

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::data::Batch;
use crate::nn::{EnsembleMlp, Mlp, NnError, TanhGaussianPolicy};
use crate::peers::PeerError;
use crate::rng::Rng;

/// Errors raised while configuring, building or restoring an algorithm.
#[derive(Debug, Error)]
pub enum AlgoError {
    /// A configuration value breaks a rule.
    #[error("invalid value {value} for `{field}`: must be {rule}")]
    InvalidConfig {
        /// The offending field, as written in presets.
        field: &'static str,
        /// Its value.
        value: String,
        /// What it must satisfy.
        rule: &'static str,
    },
    /// An algorithm name nobody knows.
    #[error("unknown algorithm `{0}`; known: {known}", known = AlgoName::ALL.map(AlgoName::as_str).join(", "))]
    UnknownAlgorithm(String),
    /// A PIC algorithm was built without its peer index.
    #[error("this algorithm uses the Peer-Influenced Constraint and needs a peer index")]
    MissingPeerIndex,
    /// A checkpoint lacks a tensor or counter the algorithm needs.
    #[error("checkpoint has no `{0}`; was it written by another algorithm?")]
    MissingTensor(String),
    /// A network rejected its parameters (wrong shape).
    #[error(transparent)]
    Network(#[from] NnError),
    /// An algorithm that searches the dataset (PRDC) was trained without it.
    #[error("this algorithm searches its training dataset and was built without it")]
    MissingDataset,
    /// The nearest-neighbour index over the dataset could not be built.
    #[error(transparent)]
    Search(#[from] PeerError),
}

/// The algorithms peerrl can train.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum AlgoName {
    /// TD3+BC (Fujimoto & Gu, 2021).
    #[serde(rename = "td3-bc")]
    Td3Bc,
    /// PIC-TD3 (Algorithm 2 of the PIC paper).
    #[serde(rename = "pic-td3")]
    PicTd3,
    /// IQL (Kostrikov, Nair & Levine, 2021).
    #[serde(rename = "iql")]
    Iql,
    /// PIC-IQL (Appendix F.3 of the PIC paper).
    #[serde(rename = "pic-iql")]
    PicIql,
    /// Behaviour cloning.
    #[serde(rename = "bc")]
    Bc,
    /// PRDC (Ran et al., 2023).
    #[serde(rename = "prdc")]
    Prdc,
    /// TD3 without an actor constraint (Fujimoto et al., 2018), for online runs.
    #[serde(rename = "td3")]
    Td3,
    /// CQL (Kumar et al., 2020).
    #[serde(rename = "cql")]
    Cql,
    /// SAC-N (An et al., 2021): N critics, no diversity term.
    #[serde(rename = "sac-n")]
    SacN,
    /// EDAC (An et al., 2021): N critics with the ensemble-diversity term.
    #[serde(rename = "edac")]
    Edac,
    /// EPIC (Algorithm 1 of the PIC paper): EDAC's critics, PIC on the actor.
    #[serde(rename = "epic")]
    Epic,
    /// PIC-SAC (§3.2 of the PIC paper): SAC with two critics and PIC on the actor.
    #[serde(rename = "pic-sac")]
    PicSac,
    /// SAC with twin critics and automatic temperature (Haarnoja et al., 2018), for online runs.
    #[serde(rename = "sac")]
    Sac,
    /// BEAR (Kumar et al., 2019).
    #[serde(rename = "bear")]
    Bear,
}

impl AlgoName {
    /// Every algorithm, in the order help texts list them.
    pub const ALL: [AlgoName; 14] = [
        AlgoName::Td3Bc,
        AlgoName::PicTd3,
        AlgoName::Iql,
        AlgoName::PicIql,
        AlgoName::Bc,
        AlgoName::Prdc,
        AlgoName::Td3,
        AlgoName::Cql,
        AlgoName::SacN,
        AlgoName::Edac,
        AlgoName::Epic,
        AlgoName::PicSac,
        AlgoName::Sac,
        AlgoName::Bear,
    ];

    /// The command-line name.
    pub fn as_str(self) -> &'static str {
        match self {
            AlgoName::Td3Bc => "td3-bc",
            AlgoName::PicTd3 => "pic-td3",
            AlgoName::Iql => "iql",
            AlgoName::PicIql => "pic-iql",
            AlgoName::Bc => "bc",
            AlgoName::Prdc => "prdc",
            AlgoName::Td3 => "td3",
            AlgoName::Cql => "cql",
            AlgoName::SacN => "sac-n",
            AlgoName::Edac => "edac",
            AlgoName::Epic => "epic",
            AlgoName::PicSac => "pic-sac",
            AlgoName::Sac => "sac",
            AlgoName::Bear => "bear",
        }
    }

    /// Whether training needs the peer index (the algorithm uses PIC).
    pub fn uses_peers(self) -> bool {
        matches!(
            self,
            AlgoName::PicTd3 | AlgoName::PicIql | AlgoName::Epic | AlgoName::PicSac
        )
    }
}

impl fmt::Display for AlgoName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for AlgoName {
    type Err = AlgoError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|a| a.as_str() == s)
            .ok_or_else(|| AlgoError::UnknownAlgorithm(s.to_string()))
    }
}

/// Named scalar diagnostics of one update, in the order they were recorded.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Metrics {
    values: Vec<(&'static str, f64)>,
}

impl Metrics {
    /// Records `value` under `name`.
    pub fn push(&mut self, name: &'static str, value: f64) {
        self.values.push((name, value));
    }

    /// The recorded values.
    pub fn values(&self) -> &[(&'static str, f64)] {
        &self.values
    }

    /// The value recorded under `name`, if any.
    pub fn get(&self, name: &str) -> Option<f64> {
        self.values
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, v)| *v)
    }
}

/// One flat parameter or optimiser tensor of an algorithm's state.
#[derive(Clone, Debug, PartialEq)]
pub struct NamedTensor {
    /// Its name in checkpoints.
    pub name: String,
    /// Its values.
    pub values: Vec<f32>,
}

impl NamedTensor {
    /// A tensor called `name` holding a copy of `values`.
    pub fn new(name: impl Into<String>, values: &[f32]) -> Self {
        Self {
            name: name.into(),
            values: values.to_vec(),
        }
    }
}

/// An acting policy, detached from training so evaluation can run it on other threads.
pub trait Policy: Send + Sync {
    /// Writes the deterministic action for each of `rows` observations (`[rows, obs_dim]`, as the
    /// policy was trained on them, i.e. normalised) into `actions` (`[rows, act_dim]`).
    fn act(&self, observations: &[f32], rows: usize, actions: &mut [f32]);
    /// The networks and steps by which [`Policy::act`] computes its actions, for export to other
    /// frameworks. There is no default: a policy that acted otherwise than it says would export
    /// as something it is not.
    fn structure(&self) -> PolicyStructure<'_>;
}

/// What a [`Policy`] computes from a normalised observation `s`, in terms of its networks.
#[derive(Clone, Copy, Debug)]
pub enum PolicyStructure<'a> {
    /// `a = net(s)`: a deterministic actor, its output activation included (TD3+BC, PIC-TD3,
    /// TD3, PRDC, BC, IQL and PIC-IQL: `tanh`).
    Network(&'a Mlp),
    /// `a = tanh(μ(s))`, μ the first `act_dim` outputs of the tanh-Gaussian policy's network
    /// (SAC-N, EDAC, EPIC, PIC-SAC, SAC, CQL, and BEAR with `eval = "mean"`).
    TanhMean(&'a TanhGaussianPolicy),
    /// BEAR's `select_action`: for the fixed standard-normal draws `ε_j` (`noise`,
    /// `[samples, act_dim]`), the candidates `a_j = tanh(μ(s) + σ(s)·ε_j)` with
    /// `σ = exp(clip(log σ(s), log_std_bounds))`; the action is the first `a_j` of highest
    /// `Q(s, a_j)` under member `member` of `critic`, whose input rows are `[s, a]`.
    BestOfSamples {
        /// The actor.
        actor: &'a TanhGaussianPolicy,
        /// The critic ensemble one of whose members scores the candidates.
        critic: &'a EnsembleMlp,
        /// The scoring member.
        member: usize,
        /// The draws, `[samples, act_dim]`.
        noise: &'a [f32],
    },
}

/// What the training loop needs from an algorithm.
pub trait Algorithm: Send {
    /// The command-line name.
    fn name(&self) -> &'static str;
    /// One gradient update on `batch`; `rng` drives any noise the update draws.
    fn update(&mut self, batch: &Batch, rng: &mut Rng) -> Result<Metrics, AlgoError>;
    /// A snapshot of the current policy.
    fn policy(&self) -> Box<dyn Policy>;
    /// Writes the behaviour action for each of `rows` observations (`[rows, obs_dim]`, as the
    /// policy sees them) into `actions` (`[rows, act_dim]`, every component in `[-1, 1]`): the
    /// exploring policy of online training and of dataset collection, drawing its noise from
    /// `rng`. Each algorithm says what it does (TD3: π(s) plus clipped Gaussian noise; a
    /// stochastic actor: a sample); there is no default, because a silent fallback to the
    /// deterministic policy would collect data that never explores.
    fn explore(&mut self, observations: &[f32], rows: usize, rng: &mut Rng, actions: &mut [f32]);
    /// min over the critics of Q(s, a) for `rows` pairs (`observations` normalised), into `out`;
    /// NaN for an algorithm without critics (see [`Algorithm::has_critic`]).
    fn min_q(&self, observations: &[f32], actions: &[f32], rows: usize, out: &mut [f32]);
    /// Q(s, a) of every critic for `rows` pairs (`observations` normalised), critic-major
    /// `[num_critics, rows]`, for analyses of an ensemble's spread; `None` where the algorithm
    /// does not expose its critics one by one.
    fn critic_values(
        &self,
        observations: &[f32],
        actions: &[f32],
        rows: usize,
    ) -> Option<Vec<f32>> {
        let _ = (observations, actions, rows);
        None
    }
    /// For an algorithm with PIC, the row whose dataset action is a* for each state of `batch`
    /// (`batch.indices` its dataset rows, observations normalised), chosen as an update would
    /// by the current critics but scored by all of them (`random_double_q` too, whose draw
    /// would take from the run's random stream); `None` without PIC. Nothing is trained.
    fn a_star_rows(&mut self, batch: &Batch) -> Option<Vec<u32>> {
        let _ = batch;
        None
    }
    /// Whether the algorithm learns a critic, i.e. whether `min_q` means anything (BC: no).
    fn has_critic(&self) -> bool {
        true
    }
    /// The clock `update` marks its phases on, for a profile of the step; `None` where
    /// `update` marks none. Off unless switched on; training never switches it on.
    fn phase_clock(&mut self) -> Option<&mut PhaseClock> {
        None
    }
    /// Every tensor of the training state: networks, targets, optimiser moments.
    fn tensors(&self) -> Vec<NamedTensor>;
    /// Every integer counter of the training state (update counts, optimiser steps).
    fn counters(&self) -> Vec<(String, u64)>;
    /// Restores the state saved by `tensors` and `counters`.
    fn load(
        &mut self,
        tensor: &dyn Fn(&str) -> Option<Vec<f32>>,
        counter: &dyn Fn(&str) -> Option<u64>,
    ) -> Result<(), AlgoError>;
}

/// How a deterministic actor explores: `actions = clip(actor(s) + N(0, σ²), −1, 1)`, the noise
/// drawn from `rng` row by row (Table 4's action noise has σ = 0.1).
pub(crate) fn explore_with_gaussian_noise(
    actor: &Mlp,
    observations: &[f32],
    rows: usize,
    sigma: f32,
    rng: &mut Rng,
    actions: &mut [f32],
) {
    let mut workspace = actor.workspace(rows);
    actions.copy_from_slice(actor.forward(observations, rows, &mut workspace));
    add_clipped_gaussian_noise(actions, sigma, rng);
}

/// `a ← clip(a + N(0, σ²), −1, 1)` for every component.
pub(crate) fn add_clipped_gaussian_noise(actions: &mut [f32], sigma: f32, rng: &mut Rng) {
    use rand_distr::{Distribution, StandardNormal};
    for a in actions {
        let noise: f32 = StandardNormal.sample(rng);
        *a = (*a + sigma * noise).clamp(-1.0, 1.0);
    }
}

#[cfg(test)]
mod tests {
    use super::fixtures::{batch_of_rows, candidates, random_rows};
    use super::iql::{Iql, IqlConfig};
    use super::sac_n::{SacN, SacNConfig, SacVariant};
    use super::td3_bc::{Constraint, Td3, Td3Config};
    use super::*;

    /// Builds a fresh algorithm.
    type Build<'a> = &'a (dyn Fn() -> Box<dyn Algorithm> + Sync);

    /// The bits of a trained state: each tensor's, the counters, and every metric logged.
    #[derive(PartialEq)]
    struct TrainedBits {
        tensors: Vec<(String, Vec<u32>)>,
        counters: Vec<(String, u64)>,
        metrics: Vec<u64>,
    }

    /// The dataset of the training: 1024 random rows, 17 state and 6 action values.
    fn rows() -> (Vec<f32>, Vec<f32>) {
        random_rows(1024, 17, 6, 1.0, 7)
    }

    /// Every tensor, counter and metric bit of `steps` updates of a fresh `build()` on batches
    /// of 256 rows of [`rows`], run inside a pool of `threads` threads.
    fn train_in_pool(threads: usize, steps: usize, build: Build<'_>) -> TrainedBits {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let (obs_dim, act_dim) = (17, 6);
            let data = rows();
            let mut algorithm = build();
            let mut rng = crate::rng::seeded(3);
            let mut metric_bits = Vec::new();
            for step in 0..steps {
                let rows: Vec<usize> = (0..256).map(|i| (i * 13 + step * 101) % 1024).collect();
                let batch = batch_of_rows(
                    &data,
                    obs_dim,
                    act_dim,
                    &rows,
                    |x| 0.9 * x,
                    |r| (r % 7) as f32 / 7.0,
                );
                let metrics = algorithm.update(&batch, &mut rng).unwrap();
                metric_bits.extend(metrics.values().iter().map(|(_, v)| v.to_bits()));
            }
            TrainedBits {
                tensors: algorithm
                    .tensors()
                    .into_iter()
                    .map(|t| (t.name, t.values.iter().map(|x| x.to_bits()).collect()))
                    .collect(),
                counters: algorithm.counters(),
                metrics: metric_bits,
            }
        })
    }

    /// The matrix products, Adam and Polyak passes split over two threads, the critics spread
    /// over them, and the work run side by side (PIC-TD3's a* beside its target, IQL's value
    /// beside its critics) change no bit of a 256-256 training against one thread.
    #[test]
    fn a_short_training_has_the_same_bits_on_one_thread_and_on_two() {
        let hidden = vec![256, 256];
        let td3 = |constraint: Constraint| -> Box<dyn Algorithm> {
            let config = Td3Config {
                constraint,
                hidden: hidden.clone(),
                ..Td3Config::default()
            };
            let peers = (constraint == Constraint::Pic).then(|| candidates(&rows(), 17, 6, 10));
            Box::new(Td3::new(config, 17, 6, peers, &mut crate::rng::seeded(0)).unwrap())
        };
        let td3_bc = || td3(Constraint::Bc);
        let pic_td3 = || td3(Constraint::Pic);
        let iql = || -> Box<dyn Algorithm> {
            let config = IqlConfig {
                hidden: hidden.clone(),
                total_steps: 100,
                ..IqlConfig::default()
            };
            Box::new(Iql::new(config, 17, 6, None, &mut crate::rng::seeded(0)).unwrap())
        };
        let edac = || -> Box<dyn Algorithm> {
            let config = SacNConfig {
                variant: SacVariant::Edac,
                hidden: hidden.clone(),
                num_critics: 10,
                ..SacNConfig::default()
            };
            Box::new(SacN::new(config, 17, 6, None, &mut crate::rng::seeded(0)).unwrap())
        };
        let builds: [(&str, Build<'_>); 4] = [
            ("td3-bc", &td3_bc),
            ("pic-td3", &pic_td3),
            ("iql", &iql),
            ("edac", &edac),
        ];
        for (name, build) in builds {
            let one = train_in_pool(1, 4, build);
            let two = train_in_pool(2, 4, build);
            assert!(
                !one.tensors.is_empty() && !one.metrics.is_empty(),
                "{name} trained nothing"
            );
            assert!(one == two, "{name}: one thread and two differ");
        }
    }
}
