//! `peerrl bench`: update steps per second of each algorithm on a synthetic dataset of the
//! paper's sizes (HalfCheetah: obs 17, act 6, 1M transitions) or on a real one
//! ([`BenchConfig::dataset`]), the peer-index build time, and the evaluation environments'
//! steps per second.
//! The synthetic datasets also serve the examples.
//!
//! The data are random, so the numbers measure the code, not learning. Ratios between rows of
//! one run are what to compare; absolute numbers depend on the machine and its load.
//!
//! [`BenchConfig::runs`] times a run's own algorithm on its own dataset from one of its
//! checkpoints instead: what a step costs with trained networks, where PIC's lazy a* selection
//! prunes more than at initialisation.
//!
//! With [`BenchConfig::profile`] each algorithm's timed steps are also split into the phases
//! its `update` marks on its [`PhaseClock`], plus the batch sampling around them, each with its
//! share of the step and the FLOP rate of its matrix products (counted by
//! [`crate::nn::count_multiply_adds`] while the steps run).

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use rand::Rng as _;
use serde::{Deserialize, Serialize};

use crate::algos::{AlgoName, Algorithm, PhaseClock};
use crate::data::{Batch, Dataset, DatasetParts};
use crate::nn::{count_multiply_adds, multiply_adds_counted};
use crate::rng;

use crate::rng::Rng;
use crate::run::config::build_algorithm;
use crate::run::train::{
    STREAM_BATCHES, STREAM_NOISE, TrainOptions, TrainingSetup, build_candidates, updates_view,
};
use crate::run::{RunError, TrainConfig, checkpoint, datasets, machine};

/// What to measure.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BenchConfig {
    /// A dataset (a file or a built-in name) to time the algorithms on instead of the
    /// synthetic one, its states and rewards as training sees them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dataset: Option<String>,
    /// Transitions in the synthetic dataset.
    pub transitions: usize,
    /// Observation dimension.
    pub obs_dim: usize,
    /// Action dimension.
    pub act_dim: usize,
    /// How the synthetic states are laid out.
    pub states: SyntheticStates,
    /// Timed update steps per algorithm.
    pub steps: u64,
    /// Untimed warm-up steps per algorithm.
    pub warmup: u64,
    /// The algorithms to time on the synthetic dataset (none skips it).
    pub algos: Vec<AlgoName>,
    /// Checkpoints (sidecars, or run directories for their newest) whose run to time: its
    /// algorithm, settings and dataset, from the checkpoint's weights, optimiser state and
    /// random streams.
    #[serde(default)]
    pub runs: Vec<PathBuf>,
    /// Base configuration (batch size, hidden sizes, K, ...).
    pub train: TrainConfig,
    /// Environments whose steps to time (random actions, one thread; [`env_speed`]).
    #[serde(default)]
    pub envs: Vec<String>,
    /// Steps timed per environment.
    #[serde(default = "default_env_steps")]
    pub env_steps: usize,
    /// Also split each algorithm's timed steps into the phases of its update.
    #[serde(default)]
    pub profile: bool,
}

fn default_env_steps() -> usize {
    20_000
}

impl Default for BenchConfig {
    fn default() -> Self {
        Self {
            dataset: None,
            transitions: 1_000_000,
            obs_dim: 17,
            act_dim: 6,
            states: SyntheticStates::Trajectories,
            steps: 500,
            warmup: 50,
            algos: AlgoName::ALL.to_vec(),
            runs: Vec::new(),
            train: TrainConfig::default(),
            envs: Vec::new(),
            env_steps: default_env_steps(),
            profile: false,
        }
    }
}

/// One algorithm's timing.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BenchRow {
    /// The algorithm.
    pub algo: String,
    /// Median milliseconds per update step over the timed steps.
    pub median_ms_per_step: f64,
    /// Mean update steps per second over the timed steps.
    pub steps_per_second: f64,
    /// Its networks' hidden sizes and critic count, as configured.
    #[serde(default)]
    pub networks: String,
    /// The checkpoint it was timed from, when it was a run's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub checkpoint: Option<CheckpointSource>,
    /// Where the timed steps went, when profiled.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub profile: Option<StepProfile>,
}

/// The run checkpoint a row was timed from.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CheckpointSource {
    /// The checkpoint's sidecar.
    pub path: PathBuf,
    /// The training step it was written at.
    pub step: u64,
    /// The run's dataset.
    pub dataset: String,
}

/// Where an algorithm's timed steps went: its update's phases and the sampling of the batches.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct StepProfile {
    /// GFLOP (2 per multiply-add of the matrix products) of one step, on average.
    pub gflop_per_step: f64,
    /// The whole step's matmul GFLOP per second of wall time, sampling included.
    pub gflop_per_second: f64,
    /// The phases, in the order they first ran; `sampling` first, then the update's phases,
    /// then `other` for the update time no phase accounts for.
    pub phases: Vec<PhaseRow>,
}

/// One phase of a profiled step.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PhaseRow {
    /// The phase.
    pub name: String,
    /// Mean milliseconds per step spent in it.
    pub ms_per_step: f64,
    /// Its share of the whole step's time.
    pub share: f64,
    /// GFLOP of its matrix products per step, on average.
    pub gflop_per_step: f64,
    /// GFLOP per second of its matrix products, when it has any.
    pub gflop_per_second: Option<f64>,
}

impl StepProfile {
    /// The profile of `steps` steps from the clock's totals, the time spent sampling their
    /// batches, the whole updates' time, and the multiply-adds counted over the updates.
    fn new(
        steps: u64,
        clock: &PhaseClock,
        sampling_seconds: f64,
        update_seconds: f64,
        multiply_adds: u64,
    ) -> Self {
        let steps_f = steps.max(1) as f64;
        let total_seconds = (sampling_seconds + update_seconds).max(1e-12);
        // Two FLOP per multiply-add.
        let gflop = |multiply_adds: u64| 2.0 * multiply_adds as f64 / 1e9;
        let row = |name: &str, seconds: f64, multiply_adds: u64| PhaseRow {
            name: name.to_string(),
            ms_per_step: 1e3 * seconds / steps_f,
            share: seconds / total_seconds,
            gflop_per_step: gflop(multiply_adds) / steps_f,
            gflop_per_second: (multiply_adds > 0 && seconds > 0.0)
                .then(|| gflop(multiply_adds) / seconds),
        };
        let mut phases = vec![row("sampling", sampling_seconds, 0)];
        let (mut marked_seconds, mut marked_multiply_adds) = (0.0, 0);
        for total in clock.totals() {
            let seconds = total.time.as_secs_f64();
            marked_seconds += seconds;
            marked_multiply_adds += total.multiply_adds;
            phases.push(row(total.name, seconds, total.multiply_adds));
        }
        phases.push(row(
            "other",
            (update_seconds - marked_seconds).max(0.0),
            multiply_adds.saturating_sub(marked_multiply_adds),
        ));
        Self {
            gflop_per_step: gflop(multiply_adds) / steps_f,
            gflop_per_second: gflop(multiply_adds) / total_seconds,
            phases,
        }
    }
}

/// The hidden sizes and number of critics `algo` trains with under `config`.
fn networks_of(config: &TrainConfig, algo: AlgoName) -> String {
    let layers = |hidden: &[usize]| {
        hidden
            .iter()
            .map(usize::to_string)
            .collect::<Vec<_>>()
            .join("-")
    };
    let critics = |hidden: &[usize], n: usize| format!("{}, {n} critics", layers(hidden));
    match algo {
        AlgoName::Td3Bc | AlgoName::PicTd3 | AlgoName::Td3 => {
            critics(&config.td3.hidden, config.td3.num_critics)
        }
        AlgoName::SacN | AlgoName::Edac | AlgoName::Epic | AlgoName::PicSac | AlgoName::Sac => {
            let mut run = config.clone();
            run.algo = algo;
            critics(&config.sac_n.hidden, run.sac_n().num_critics)
        }
        AlgoName::Iql | AlgoName::PicIql => critics(&config.iql.hidden, 2),
        AlgoName::Cql => critics(&config.cql.hidden, 2),
        AlgoName::Prdc => critics(&config.prdc.hidden, 2),
        AlgoName::Bear => format!(
            "{}, VAE {}",
            critics(&config.bear.hidden, config.bear.num_critics),
            layers(&config.bear.vae_hidden)
        ),
        AlgoName::Bc => layers(&config.bc.hidden),
    }
}

/// The whole measurement.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BenchReport {
    /// What was measured.
    pub config: BenchConfig,
    /// Seconds to build the peer index over the synthetic states (when a PIC algorithm ran).
    pub peer_index_seconds: Option<f64>,
    /// Mean |A'| per state of that index.
    pub mean_candidates: Option<f64>,
    /// Bytes of the dataset's arrays (observations, next observations, actions, rewards,
    /// flags).
    #[serde(default)]
    pub dataset_bytes: u64,
    /// Transitions, observation and action dimensions of the dataset the algorithms were
    /// timed on (the synthetic one's are the config's).
    #[serde(default)]
    pub dataset_shape: (usize, usize, usize),
    /// Peak resident memory of the process while the peer index was built, dataset included
    /// (Linux: VmHWM after resetting it; absent elsewhere).
    #[serde(default)]
    pub peer_index_peak_rss_bytes: Option<u64>,
    /// Rayon worker threads (the peer index build uses them all, and updates split their large
    /// matrix products, independent networks and long element-wise passes over them).
    pub threads: usize,
    /// The CPU measured on ([`crate::run::machine::cpu`]; empty in reports written before it
    /// was recorded).
    #[serde(default)]
    pub cpu: String,
    /// One row per algorithm.
    pub rows: Vec<BenchRow>,
    /// Steps per second of each environment asked for, in order.
    #[serde(default)]
    pub env_rows: Vec<(String, f64)>,
}

/// How synthetic states are laid out.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SyntheticStates {
    /// Random walks of 1000 steps (uniform start in [−1, 1], steps uniform in ±0.05 per
    /// dimension), so that, as in a D4RL dataset, a state's nearest neighbours are mostly its own
    /// episode's neighbouring steps.
    Trajectories,
    /// Independent uniform states in [−1, 1]: the worst case for a KD-tree, which in 17
    /// dimensions prunes almost nothing (the peer index build grows roughly quadratically).
    Uniform,
}

/// Length of a synthetic episode.
const SYNTHETIC_EPISODE: usize = 1000;

/// A synthetic dataset: states as `layout` says, next states the following step of the walk,
/// actions ~ U(−1, 1), rewards ~ U(−1, 1), a timeout at the end of every episode.
pub fn synthetic_dataset(
    transitions: usize,
    obs_dim: usize,
    act_dim: usize,
    layout: SyntheticStates,
    seed: u64,
) -> Result<Dataset, RunError> {
    let mut rng = rng::seeded(seed);
    let mut observations = Vec::with_capacity(transitions * obs_dim);
    let mut next_observations = Vec::with_capacity(transitions * obs_dim);
    let mut state = vec![0.0f32; obs_dim];
    for row in 0..transitions {
        let episode_start = row % SYNTHETIC_EPISODE == 0;
        if episode_start || layout == SyntheticStates::Uniform {
            state
                .iter_mut()
                .for_each(|v| *v = rng.random_range(-1.0..=1.0));
        }
        observations.extend_from_slice(&state);
        state
            .iter_mut()
            .for_each(|v| *v += rng.random_range(-0.05..=0.05));
        next_observations.extend_from_slice(&state);
    }
    let actions = (0..transitions * act_dim)
        .map(|_| rng.random_range(-1.0..=1.0))
        .collect();
    let rewards = (0..transitions)
        .map(|_| rng.random_range(-1.0..=1.0))
        .collect();
    let timeouts = (0..transitions)
        .map(|row| (row + 1) % SYNTHETIC_EPISODE == 0 || row + 1 == transitions)
        .collect();
    Ok(Dataset::new(DatasetParts {
        obs_dim,
        act_dim,
        observations,
        actions,
        rewards,
        next_observations,
        terminals: vec![false; transitions],
        timeouts,
    })?)
}

/// Runs the benchmark.
pub fn bench(config: &BenchConfig, options: &TrainOptions) -> Result<BenchReport, RunError> {
    let mut peer_index_seconds = None;
    let mut mean_candidates = None;
    let mut peer_index_peak_rss_bytes = None;
    let mut dataset_bytes = 0;
    let mut rows = Vec::new();
    let mut dataset_shape = (config.transitions, config.obs_dim, config.act_dim);
    if !config.algos.is_empty() {
        let raw = match &config.dataset {
            Some(spec) => {
                let train = &config.train;
                datasets::load_with(spec, train.seed, train.episode_ends)?.dataset
            }
            None => synthetic_dataset(
                config.transitions,
                config.obs_dim,
                config.act_dim,
                config.states,
                config.train.seed,
            )?,
        };
        let (obs_dim, act_dim) = (raw.obs_dim(), raw.act_dim());
        dataset_shape = (raw.len(), obs_dim, act_dim);
        dataset_bytes = (4 * raw.len() * (2 * obs_dim + act_dim + 3)) as u64;
        let mut candidates = None;
        if config.algos.iter().any(|a| a.uses_peers()) {
            reset_peak_rss();
            let started = Instant::now();
            let built = build_candidates(&raw, &config.train, options)?;
            peer_index_seconds = Some(started.elapsed().as_secs_f64());
            peer_index_peak_rss_bytes = peak_rss_bytes();
            mean_candidates = Some(built.index().mean_candidates_per_state());
            candidates = Some(Arc::new(built));
        }
        let dataset = match config.dataset {
            Some(_) => updates_view(&config.train, raw)?.1,
            None => raw,
        };
        for &algo in &config.algos {
            let mut train = config.train.clone();
            train.algo = algo;
            let mut algorithm =
                build_algorithm(&train, obs_dim, act_dim, candidates.clone(), Some(&dataset))?;
            let streams = (
                rng::stream(train.seed, STREAM_BATCHES),
                rng::stream(train.seed, STREAM_NOISE),
            );
            let timing = time_updates(algorithm.as_mut(), &dataset, &train, streams, config)?;
            rows.push(timing.into_row(algo, &train, None));
        }
    }
    for path in &config.runs {
        rows.push(bench_checkpoint(path, config, options)?);
    }
    let env_rows = config
        .envs
        .iter()
        .map(|env| {
            Ok((
                env.clone(),
                env_speed(env, config.env_steps, config.train.seed)?,
            ))
        })
        .collect::<Result<_, RunError>>()?;
    Ok(BenchReport {
        config: config.clone(),
        peer_index_seconds,
        mean_candidates,
        dataset_bytes,
        dataset_shape,
        peer_index_peak_rss_bytes,
        threads: rayon::current_num_threads(),
        cpu: machine::cpu(),
        rows,
        env_rows,
    })
}

/// Times the run of the checkpoint at `path` (a sidecar, or a run directory for its newest):
/// its algorithm as configured, on its own dataset, from the checkpoint's state. The batches
/// and noise go on from the checkpoint's random streams, so the timed steps are the ones the
/// run itself takes next; an online run's checkpoint, which holds no such streams, is refused.
fn bench_checkpoint(
    path: &std::path::Path,
    config: &BenchConfig,
    options: &TrainOptions,
) -> Result<BenchRow, RunError> {
    let (sidecar_path, checkpoint) = checkpoint::load(path)?;
    let Some(state) = &checkpoint.sidecar.resume else {
        return Err(RunError::Checkpoint {
            path: sidecar_path,
            reason: "holds no offline training-loop state (an online run's checkpoint): \
                     bench --run times an offline run's next steps on its dataset"
                .to_string(),
        });
    };
    let streams = (state.batch_rng.clone(), state.noise_rng.clone());
    let train = checkpoint.sidecar.config.clone();
    let loaded = datasets::load_with(&train.dataset, train.seed, train.episode_ends)?;
    let mut setup = TrainingSetup::new(&train, loaded.dataset, options)?;
    checkpoint.restore_into(setup.algorithm.as_mut(), &sidecar_path)?;
    let timing = time_updates(
        setup.algorithm.as_mut(),
        &setup.train_data,
        &train,
        streams,
        config,
    )?;
    let source = CheckpointSource {
        path: sidecar_path,
        step: checkpoint.sidecar.step,
        dataset: train.dataset.clone(),
    };
    Ok(timing.into_row(train.algo, &train, Some(source)))
}

/// What [`time_updates`] measured.
struct UpdateTiming {
    median_seconds: f64,
    steps_per_second: f64,
    profile: Option<StepProfile>,
}

impl UpdateTiming {
    fn into_row(
        self,
        algo: AlgoName,
        train: &TrainConfig,
        checkpoint: Option<CheckpointSource>,
    ) -> BenchRow {
        BenchRow {
            algo: algo.as_str().to_string(),
            median_ms_per_step: 1e3 * self.median_seconds,
            steps_per_second: self.steps_per_second,
            networks: networks_of(train, algo),
            checkpoint,
            profile: self.profile,
        }
    }
}

/// `config.warmup` untimed updates of `algorithm` on batches of `data`, then `config.steps`
/// timed ones (profiled when `config.profile`), batches and noise from `streams`.
fn time_updates(
    algorithm: &mut dyn Algorithm,
    data: &Dataset,
    train: &TrainConfig,
    (mut batch_rng, mut noise_rng): (Rng, Rng),
    config: &BenchConfig,
) -> Result<UpdateTiming, RunError> {
    let mut batch = Batch::new(train.batch_size, data.obs_dim(), data.act_dim());
    for _ in 0..config.warmup {
        data.sample_into(&mut batch_rng, &mut batch);
        algorithm.update(&batch, &mut noise_rng)?;
    }
    if config.profile {
        if let Some(clock) = algorithm.phase_clock() {
            clock.set_on(true);
        }
        count_multiply_adds(true);
    }
    let counted_before = multiply_adds_counted();
    let mut times = Vec::with_capacity(config.steps as usize);
    let mut sampling_seconds = 0.0;
    for _ in 0..config.steps {
        let sampling = Instant::now();
        data.sample_into(&mut batch_rng, &mut batch);
        let started = Instant::now();
        sampling_seconds += (started - sampling).as_secs_f64();
        algorithm.update(&batch, &mut noise_rng)?;
        times.push(started.elapsed().as_secs_f64());
    }
    let total: f64 = times.iter().sum();
    let profile = config.profile.then(|| {
        count_multiply_adds(false);
        let multiply_adds = multiply_adds_counted() - counted_before;
        let clock = algorithm.phase_clock().cloned().unwrap_or_default();
        StepProfile::new(config.steps, &clock, sampling_seconds, total, multiply_adds)
    });
    times.sort_by(f64::total_cmp);
    Ok(UpdateTiming {
        median_seconds: times.get(times.len() / 2).copied().unwrap_or(0.0),
        steps_per_second: times.len() as f64 / total.max(1e-12),
        profile,
    })
}

impl BenchReport {
    /// The report as a markdown table.
    pub fn to_markdown(&self) -> String {
        let c = &self.config;
        let fresh: Vec<&BenchRow> = self
            .rows
            .iter()
            .filter(|row| row.checkpoint.is_none())
            .collect();
        let from_runs: Vec<(&BenchRow, &CheckpointSource)> = self
            .rows
            .iter()
            .filter_map(|row| row.checkpoint.as_ref().map(|source| (row, source)))
            .collect();
        let mut out = String::new();
        if !self.cpu.is_empty() {
            out += &format!("CPU: {}, {} threads\n\n", self.cpu, self.threads);
        }
        if !fresh.is_empty() {
            let (transitions, obs_dim, act_dim) = self.dataset_shape;
            let dataset = match &c.dataset {
                Some(spec) => format!("dataset {spec}: {transitions} transitions"),
                None => format!(
                    "synthetic dataset: {transitions} transitions ({:?} states)",
                    c.states
                ),
            };
            out += &format!(
                "{dataset}, obs {obs_dim}, act {act_dim}; batch {}, K {}; {} timed steps after {} warm-up\n\n",
                c.train.batch_size, c.train.pic.k, c.steps, c.warmup
            );
        }
        if let Some(seconds) = self.peer_index_seconds {
            out += &format!(
                "peer index build: {seconds:.2} s on {} threads, mean |A'| {:.2}",
                self.threads,
                self.mean_candidates.unwrap_or(0.0)
            );
            if let Some(peak) = self.peer_index_peak_rss_bytes {
                out += &format!(
                    "; peak resident memory {:.0} MB with the {:.0} MB dataset loaded",
                    peak as f64 / 1e6,
                    self.dataset_bytes as f64 / 1e6
                );
            }
            out += "\n\n";
        }
        if !fresh.is_empty() {
            out += "| algorithm | networks | median ms/step | steps/s |\n|---|---|---:|---:|\n";
            for row in &fresh {
                out += &format!(
                    "| {} | {} | {:.3} | {:.1} |\n",
                    row.algo, row.networks, row.median_ms_per_step, row.steps_per_second
                );
            }
        }
        if !from_runs.is_empty() {
            if !fresh.is_empty() {
                out += "\n";
            }
            out += &format!(
                "runs, each from its checkpoint on its own dataset: {} timed steps after {} warm-up\n\n\
                 | algorithm | checkpoint | step | dataset | networks | median ms/step | steps/s |\n\
                 |---|---|---:|---|---|---:|---:|\n",
                c.steps, c.warmup
            );
            for (row, source) in &from_runs {
                out += &format!(
                    "| {} | {} | {} | {} | {} | {:.3} | {:.1} |\n",
                    row.algo,
                    source.path.display(),
                    source.step,
                    source.dataset,
                    row.networks,
                    row.median_ms_per_step,
                    row.steps_per_second
                );
            }
        }
        for row in &self.rows {
            if let Some(profile) = &row.profile {
                let label = match &row.checkpoint {
                    Some(source) => format!("{} ({})", row.algo, source.path.display()),
                    None => row.algo.clone(),
                };
                out += &format!(
                    "\n{label}: {:.3} GFLOP per step, {:.1} GFLOP/s over the whole step\n\n\
                     | phase | ms/step | share | GFLOP/s |\n|---|---:|---:|---:|\n",
                    profile.gflop_per_step, profile.gflop_per_second
                );
                for phase in &profile.phases {
                    let rate = phase
                        .gflop_per_second
                        .map_or_else(|| "—".to_string(), |r| format!("{r:.1}"));
                    out += &format!(
                        "| {} | {:.3} | {:.1} % | {rate} |\n",
                        phase.name,
                        phase.ms_per_step,
                        100.0 * phase.share
                    );
                }
            }
        }
        if !self.env_rows.is_empty() {
            out += &format!(
                "\n{} random-action steps per environment, one thread, resets included\n\n\
                 | environment | steps/s |\n|---|---:|\n",
                c.env_steps
            );
            for (env, speed) in &self.env_rows {
                out += &format!("| {env} | {speed:.0} |\n");
            }
        }
        out
    }
}

/// Resets the process's peak resident memory (Linux's `clear_refs`; nothing elsewhere).
fn reset_peak_rss() {
    // Writing 5 resets VmHWM to the current resident size; failure only loses the measurement.
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

/// The process's peak resident memory since the last reset, from `/proc/self/status`.
fn peak_rss_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// Environment steps per second of `name` (see [`crate::envs::make_env`]) on one thread:
/// `steps` timed steps of uniform random actions in [-1, 1] (drawn from `seed` before the
/// clock starts), resetting after every termination or truncation, resets included in the time.
/// `scripts/bench_envs.py` times Gymnasium the same way.
///
/// ```
/// let steps_per_second = peerrl::experiments::bench::env_speed("lineworld", 1000, 0).unwrap();
/// assert!(steps_per_second > 0.0);
/// ```
pub fn env_speed(name: &str, steps: usize, seed: u64) -> Result<f64, RunError> {
    if steps == 0 {
        return Err(RunError::Config(format!(
            "env speed of {name}: steps must be at least 1, got 0"
        )));
    }
    let mut env = crate::envs::make_env(name)?;
    let act_dim = env.act_dim();
    let mut action_rng = rng::seeded(seed);
    let actions: Vec<f32> = (0..steps * act_dim)
        .map(|_| action_rng.random_range(-1.0..=1.0))
        .collect();
    let mut episode = 0;
    let start = Instant::now();
    env.reset(seed);
    for action in actions.chunks_exact(act_dim) {
        let step = env.step(action);
        if step.terminated || step.truncated {
            episode += 1;
            env.reset(seed + episode);
        }
    }
    Ok(steps as f64 / start.elapsed().as_secs_f64())
}

#[cfg(test)]
mod env_speed_tests {
    use super::*;

    #[test]
    fn env_speed_rejects_zero_steps_and_unknown_envs() {
        let zero = env_speed("lineworld", 0, 0).unwrap_err().to_string();
        assert!(zero.contains("steps must be at least 1"), "{zero}");
        assert!(matches!(
            env_speed("no-such-env", 10, 0),
            Err(RunError::Env(crate::envs::EnvError::UnknownEnv { .. }))
        ));
    }
}
