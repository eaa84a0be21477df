//! The in-distribution ratio of a policy (the paper's Appendix F.1, Fig. 9): the share of the
//! states a policy visits at which its action lies within τ_a of the nearest dataset action.
//!
//! τ_a is the dataset's own scale of action variation: for every dataset state, the smallest
//! distance from its action to the actions of its `neighbours` nearest other states (found by
//! the peer index, the state itself excluded by index), and τ_a the `percentile`-th percentile
//! of those minima. The policy is then rolled out in its environment, `states` of the states it
//! visits are drawn at random, and at each the distance from the policy's action to the nearest
//! of all dataset actions is compared with τ_a (at most τ_a counts as inside, so a policy that
//! repeats dataset actions exactly is inside even where τ_a is 0).
//!
//! With a million actions in a low-dimensional action box, every action has a dataset action
//! within a small fraction of τ_a, and the paper's rule calls every policy in-distribution.
//! [`ActionSet::NeighbourStates`] compares instead with the actions at the `neighbours` dataset
//! states nearest the visited state — the same local comparison τ_a is made of — which does
//! tell apart a policy that acts as the data does where it is from one that does not.

use std::path::{Path, PathBuf};

use rand::seq::index::sample;
use serde::Serialize;

use crate::data::Dataset;
use crate::peers::{NearestPoints, PeerConfig, PeerError, PeerIndex};
use crate::plots::{Curve, plot_curves};
use crate::run::RunError;
use crate::run::checkpoint::{self, LoadedAgent, load_agent, make_env_for_agent};
use crate::run::datasets;
use crate::run::rollout::episodes;

/// The settings of the analysis (the paper's values are the defaults).
#[derive(Clone, Debug, PartialEq)]
pub struct InDistributionConfig {
    /// Nearest dataset states whose actions τ_a compares with (5).
    pub neighbours: usize,
    /// The percentile of the per-state minima that is τ_a (90).
    pub percentile: f64,
    /// Policy states sampled per checkpoint (10 000).
    pub states: usize,
    /// Seed of the rollouts' resets and of the sampling.
    pub seed: u64,
    /// Which dataset actions a policy action is measured against (all of them, the paper's rule).
    pub against: ActionSet,
}

impl Default for InDistributionConfig {
    fn default() -> Self {
        Self {
            neighbours: 5,
            percentile: 90.0,
            states: 10_000,
            seed: 0,
            against: ActionSet::All,
        }
    }
}

/// The dataset actions the distance of a policy action is taken to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ActionSet {
    /// Every action of the dataset (Appendix F.1 as written).
    All,
    /// The actions at the `neighbours` dataset states nearest (Euclidean, raw) the visited state.
    NeighbourStates,
}

impl std::str::FromStr for ActionSet {
    type Err = RunError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "all" => Ok(Self::All),
            "neighbour-states" => Ok(Self::NeighbourStates),
            other => Err(RunError::Config(format!(
                "unknown action set {other:?}: expected all or neighbour-states"
            ))),
        }
    }
}

/// The dataset's actions indexed for one [`ActionSet`].
pub enum DatasetActions<'a> {
    /// A nearest-neighbour index over every action.
    All(NearestPoints),
    /// A nearest-neighbour index over the states, and the actions of their rows.
    NeighbourStates {
        /// The dataset's states.
        states: NearestPoints,
        /// The dataset's actions, row-major.
        actions: &'a [f32],
        /// Distinct nearest states whose actions count.
        neighbours: usize,
    },
}

impl<'a> DatasetActions<'a> {
    /// Indexes `dataset` for `config.against`.
    pub fn build(dataset: &'a Dataset, config: &InDistributionConfig) -> Result<Self, RunError> {
        Ok(match config.against {
            ActionSet::All => {
                Self::All(NearestPoints::build(dataset.actions(), dataset.act_dim())?)
            }
            ActionSet::NeighbourStates => Self::NeighbourStates {
                states: NearestPoints::build(dataset.observations(), dataset.obs_dim())?,
                actions: dataset.actions(),
                neighbours: config.neighbours,
            },
        })
    }

    /// The distance from `action`, taken at `state`, to the nearest action of the set.
    fn distance(&self, state: &[f32], action: &[f32]) -> f64 {
        match self {
            Self::All(actions) => actions.nearest(action).squared_distance.sqrt(),
            Self::NeighbourStates {
                states,
                actions,
                neighbours,
            } => {
                let act_dim = action.len();
                states
                    .nearest_n(state, *neighbours)
                    .iter()
                    .flat_map(|near| states.rows_like(near.row))
                    .map(|&row| {
                        let row = row as usize;
                        distance(action, &actions[row * act_dim..(row + 1) * act_dim])
                    })
                    .fold(f64::INFINITY, f64::min)
            }
        }
    }
}

/// The `p`-th percentile of `values` with linear interpolation between order statistics
/// (NumPy's default).
pub fn percentile(values: &[f64], p: f64) -> f64 {
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    let position = p / 100.0 * (sorted.len() - 1) as f64;
    let (low, high) = (position.floor() as usize, position.ceil() as usize);
    sorted[low] + (sorted[high] - sorted[low]) * (position - low as f64)
}

fn distance(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| f64::from(x - y).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// τ_a of `dataset` (see the module documentation).
pub fn action_threshold(dataset: &Dataset, config: &InDistributionConfig) -> Result<f64, RunError> {
    let peers = PeerConfig {
        k: config.neighbours,
        max_candidates: usize::MAX,
        ..PeerConfig::default()
    };
    let index = PeerIndex::build(
        dataset.observations(),
        dataset.obs_dim(),
        dataset.actions(),
        dataset.act_dim(),
        &peers,
        &|_| {},
    )
    .map_err(|error| match error {
        PeerError::TooFewDistinctStates { k, distinct } => RunError::Config(format!(
            "neighbours = {k} needs at least {} distinct dataset states, but the dataset has \
             only {distinct}",
            k + 1
        )),
        other => other.into(),
    })?;
    let action = |row: usize| dataset.action(row);
    let minima: Vec<f64> = (0..dataset.len())
        .filter_map(|row| {
            index
                .candidates(row)
                .iter()
                .map(|&c| c as usize)
                .filter(|&c| c != row)
                .map(|c| distance(action(row), action(c)))
                .min_by(f64::total_cmp)
        })
        .collect();
    if minima.is_empty() {
        return Err(RunError::Config(
            "the dataset has no state with a neighbour to compare actions with".to_string(),
        ));
    }
    Ok(percentile(&minima, config.percentile))
}

/// The in-distribution ratio of one checkpoint.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct InDistributionPoint {
    /// The checkpoint sidecar.
    pub checkpoint: PathBuf,
    /// Its algorithm and seed.
    pub label: String,
    /// Its training step.
    pub step: u64,
    /// States sampled from its rollouts.
    pub states: usize,
    /// Share of them whose action is within τ_a of the nearest dataset action of the set.
    pub ratio: f64,
    /// Mean distance from the policy action to the nearest dataset action of the set.
    pub mean_distance: f64,
    /// Mean return of the rollouts the states came from.
    pub mean_return: f64,
}

/// Rolls out `agent` in `env` until at least `config.states` states are visited, samples that
/// many, and measures them against the dataset actions in `actions` with threshold `tau`.
pub fn in_distribution_ratio(
    agent: &LoadedAgent,
    env: &str,
    actions: &DatasetActions,
    tau: f64,
    config: &InDistributionConfig,
) -> Result<InDistributionPoint, RunError> {
    let policy = agent.algorithm.policy();
    let normalizer = agent.normalizer();
    let (obs_dim, act_dim) = (agent.sidecar.obs_dim, agent.sidecar.act_dim);
    let mut visited: Vec<f32> = Vec::new();
    let mut returns = Vec::new();
    let mut next_seed = config.seed;
    while visited.len() / obs_dim < config.states {
        let batch = rayon::current_num_threads().max(1);
        for episode in episodes(policy.as_ref(), normalizer, env, batch, next_seed)? {
            // The last observation is where the episode ended; no action is taken there.
            let acted = episode.observations.len() - obs_dim;
            visited.extend_from_slice(&episode.observations[..acted]);
            returns.push(episode.episode_return);
        }
        next_seed += batch as u64;
    }
    let total = visited.len() / obs_dim;
    let mut rng = crate::rng::seeded(config.seed);
    let chosen = sample(&mut rng, total, config.states);
    let mut normalized = vec![0.0; obs_dim];
    let mut action = vec![0.0; act_dim];
    let (mut inside, mut distance_sum) = (0usize, 0.0f64);
    for i in chosen.iter() {
        let state = &visited[i * obs_dim..(i + 1) * obs_dim];
        normalizer.normalize(state, &mut normalized);
        policy.act(&normalized, 1, &mut action);
        let nearest = actions.distance(state, &action);
        distance_sum += nearest;
        inside += usize::from(nearest <= tau);
    }
    Ok(InDistributionPoint {
        checkpoint: agent.path.clone(),
        label: agent.label(),
        step: agent.sidecar.step,
        states: config.states,
        ratio: inside as f64 / config.states as f64,
        mean_distance: distance_sum / config.states as f64,
        mean_return: returns.iter().sum::<f64>() / returns.len() as f64,
    })
}

impl InDistributionPoint {
    /// The run directory the checkpoint belongs to.
    pub fn run(&self) -> PathBuf {
        run_of(&self.checkpoint)
    }
}

/// τ_a of a dataset and the ratio of every checkpoint analysed against it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct InDistributionReport {
    /// The dataset spec.
    pub dataset: String,
    /// τ_a.
    pub tau: f64,
    /// The dataset actions each policy action was measured against.
    pub against: ActionSet,
    /// One per checkpoint, runs in the order given, steps in order.
    pub points: Vec<InDistributionPoint>,
}

/// Analyses every checkpoint of every run (a run directory stands for all its checkpoints, a
/// sidecar for itself) against `dataset` [default: the dataset the first run trained on],
/// rolled out in `env` [default: the environment each checkpoint was trained for].
pub fn analyze_in_distribution(
    runs: &[PathBuf],
    dataset: Option<&str>,
    env: Option<&str>,
    config: &InDistributionConfig,
) -> Result<InDistributionReport, RunError> {
    if config.states == 0 || config.neighbours == 0 || !(0.0..=100.0).contains(&config.percentile) {
        return Err(RunError::Config(
            "states and neighbours must be at least 1 and the percentile in [0, 100]".to_string(),
        ));
    }
    let mut checkpoints = Vec::new();
    for run in runs {
        checkpoints.extend(checkpoint::all(run)?);
    }
    let first = checkpoints
        .first()
        .ok_or_else(|| RunError::Config("no runs to analyse".to_string()))?;
    let (spec, episode_ends) = match dataset {
        Some(spec) => (spec.to_string(), None),
        None => {
            let config = checkpoint::load(first)?.1.sidecar.config;
            (config.dataset, config.episode_ends)
        }
    };
    let loaded = datasets::load_with(&spec, 0, episode_ends)?;
    let data = loaded.dataset;
    let tau = action_threshold(&data, config)?;
    let actions = DatasetActions::build(&data, config)?;
    let mut points = Vec::new();
    for path in &checkpoints {
        let agent = load_agent(path)?;
        let env_name = env
            .map(str::to_string)
            .or_else(|| agent.sidecar.env.clone())
            .or_else(|| loaded.env.clone())
            .ok_or_else(|| no_env(path))?;
        make_env_for_agent(&agent.path, &agent.sidecar, &env_name)?;
        if config.against == ActionSet::NeighbourStates && agent.sidecar.obs_dim != data.obs_dim() {
            return Err(RunError::Config(format!(
                "{} sees {}-dimensional states, the dataset's states have {}",
                path.display(),
                agent.sidecar.obs_dim,
                data.obs_dim()
            )));
        }
        if agent.sidecar.act_dim != data.act_dim() {
            return Err(RunError::Config(format!(
                "{} acts in {} dimensions, the dataset's actions have {}",
                path.display(),
                agent.sidecar.act_dim,
                data.act_dim()
            )));
        }
        points.push(in_distribution_ratio(
            &agent, &env_name, &actions, tau, config,
        )?);
    }
    Ok(InDistributionReport {
        dataset: spec,
        tau,
        against: config.against,
        points,
    })
}

/// The run directory of a checkpoint sidecar (`RUN/checkpoints/step_*.json` or `RUN/step_*.json`).
fn run_of(sidecar: &Path) -> PathBuf {
    let folder = sidecar.parent().unwrap_or(Path::new("."));
    if folder.file_name().is_some_and(|n| n == "checkpoints") {
        folder.parent().unwrap_or(folder).to_path_buf()
    } else {
        folder.to_path_buf()
    }
}

fn no_env(path: &Path) -> RunError {
    RunError::Config(format!(
        "{} names no environment to roll out in; pass --env",
        path.display()
    ))
}

impl InDistributionReport {
    /// Draws the ratio over training steps, one line per run, into the PNG at `path` (Fig. 9).
    pub fn plot(&self, path: &Path) -> Result<(), RunError> {
        let mut curves: Vec<Curve> = Vec::new();
        for point in &self.points {
            let run = point.run();
            let label = format!("{} — {}", point.label, run.display());
            match curves.iter_mut().find(|c| c.label == label) {
                Some(curve) => curve.points.push((point.step as f64, point.ratio)),
                None => curves.push(Curve {
                    label,
                    points: vec![(point.step as f64, point.ratio)],
                    band: None,
                }),
            }
        }
        plot_curves(
            path,
            &format!(
                "in-distribution ratio on {} (τ_a = {:.4}, {})",
                Path::new(&self.dataset)
                    .file_name()
                    .map_or(self.dataset.as_str().into(), |name| name.to_string_lossy()),
                self.tau,
                match self.against {
                    ActionSet::All => "all dataset actions",
                    ActionSet::NeighbourStates => "actions at the nearest states",
                }
            ),
            "gradient step",
            "in-distribution ratio",
            &curves,
        )?;
        Ok(())
    }

    /// The points as CSV (`checkpoint,label,step,states,ratio,mean_distance,mean_return`).
    pub fn to_csv(&self) -> String {
        let mut out =
            String::from("checkpoint,label,step,states,ratio,mean_distance,mean_return\n");
        for p in &self.points {
            out += &format!(
                "{},{},{},{},{},{},{}\n",
                p.checkpoint.display(),
                p.label,
                p.step,
                p.states,
                p.ratio,
                p.mean_distance,
                p.mean_return
            );
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::DatasetParts;
    use crate::run::TrainConfig;
    use crate::run::train::{TrainOptions, train};

    #[test]
    fn percentile_interpolates_as_numpy() {
        let values = [4.0, 1.0, 3.0, 2.0];
        assert_eq!(percentile(&values, 0.0), 1.0);
        assert_eq!(percentile(&values, 100.0), 4.0);
        assert_eq!(percentile(&values, 50.0), 2.5);
        assert!((percentile(&values, 90.0) - 3.7).abs() < 1e-12);
    }

    /// States on a line whose actions step by 0.1, except a jump of 1.0 from state 2 to 3.
    fn stepped_line() -> Dataset {
        let observations = vec![0.0, 1.0, 2.0, 3.0, 4.0];
        Dataset::new(DatasetParts {
            obs_dim: 1,
            act_dim: 1,
            observations: observations.clone(),
            actions: vec![-0.8, -0.7, -0.6, 0.4, 0.5],
            rewards: vec![0.0; 5],
            next_observations: observations,
            terminals: vec![false; 5],
            timeouts: vec![false; 5],
        })
        .unwrap()
    }

    #[test]
    fn tau_is_the_percentile_of_each_states_nearest_neighbour_action_gap() {
        let dataset = stepped_line();
        let config = InDistributionConfig {
            neighbours: 1,
            percentile: 100.0,
            ..InDistributionConfig::default()
        };
        // K = 1, equally near neighbours going to the earlier state: the gaps are 0.1 (0→1),
        // 0.1 (1→0), 0.1 (2→1), 1.0 (3→2) and 0.1 (4→3).
        let tau = action_threshold(&dataset, &config).unwrap();
        assert!((tau - 1.0).abs() < 1e-6, "{tau}");
        let median = action_threshold(
            &dataset,
            &InDistributionConfig {
                percentile: 50.0,
                ..config.clone()
            },
        )
        .unwrap();
        assert!((median - 0.1).abs() < 1e-6, "{median}");
    }

    #[test]
    fn neighbour_states_measure_an_action_against_the_data_near_where_it_was_taken() {
        let dataset = stepped_line();
        let config = InDistributionConfig {
            neighbours: 2,
            ..InDistributionConfig::default()
        };
        let all = DatasetActions::build(&dataset, &config).unwrap();
        let local = DatasetActions::build(
            &dataset,
            &InDistributionConfig {
                against: ActionSet::NeighbourStates,
                ..config
            },
        )
        .unwrap();
        // 0.5 is a dataset action (at state 4) but far from those at states 0 and 1.
        assert!(all.distance(&[0.2], &[0.5]) < 1e-6);
        assert!((local.distance(&[0.2], &[0.5]) - 1.2).abs() < 1e-6);
        // Near state 3.8 the two nearest states are 4 and 3, whose actions are 0.5 and 0.4.
        assert!((local.distance(&[3.8], &[0.45]) - 0.05).abs() < 1e-6);
        assert_eq!(
            "neighbour-states".parse::<ActionSet>().unwrap(),
            ActionSet::NeighbourStates
        );
        assert!("nearby".parse::<ActionSet>().is_err());
    }

    #[test]
    fn a_policy_far_from_every_dataset_action_is_out_of_distribution() {
        let dir = tempfile::tempdir().unwrap();
        let config = TrainConfig::resolve(
            None,
            &[
                "algo=\"bc\"".to_string(),
                "dataset=\"lineworld-easy\"".to_string(),
                "steps=300".to_string(),
                "batch_size=32".to_string(),
                "eval_every=300".to_string(),
                "eval_episodes=1".to_string(),
                "checkpoint_every=150".to_string(),
                "bc.hidden=[16,16]".to_string(),
            ],
        )
        .unwrap();
        let run = dir.path().join("bc");
        train(&config, &run, &TrainOptions::quiet()).unwrap();
        let settings = InDistributionConfig {
            states: 200,
            ..InDistributionConfig::default()
        };
        let report =
            analyze_in_distribution(std::slice::from_ref(&run), None, None, &settings).unwrap();
        assert_eq!(
            report.points.iter().map(|p| p.step).collect::<Vec<_>>(),
            [150, 300]
        );
        let last = report.points.last().unwrap();
        assert_eq!(last.states, 200);
        assert!((0.0..=1.0).contains(&last.ratio));

        // The same rollouts against a dataset whose actions all sit at 5: nothing is within τ_a.
        let loaded = datasets::load("lineworld-easy", 0).unwrap().dataset;
        let far: Vec<f32> = vec![5.0; loaded.actions().len()];
        let actions = DatasetActions::All(NearestPoints::build(&far, 1).unwrap());
        let agent = load_agent(&run).unwrap();
        let point = in_distribution_ratio(&agent, "lineworld", &actions, 0.5, &settings).unwrap();
        assert_eq!(point.ratio, 0.0);
        assert!(point.mean_distance >= 3.9, "{}", point.mean_distance);
        let near = in_distribution_ratio(&agent, "lineworld", &actions, 10.0, &settings).unwrap();
        assert_eq!(near.ratio, 1.0);
        assert!(report.to_csv().lines().count() == 3);
        let picture = dir.path().join("ratio.png");
        report.plot(&picture).unwrap();
        assert!(std::fs::metadata(&picture).unwrap().len() > 1000);
        assert_eq!(report.points[0].run(), run);
    }
}
