//! The one offline training loop every algorithm runs in: sample → update → log → evaluate →
//! checkpoint; and its resumption from the newest valid checkpoint of a run directory.
//!
//! A resumed run continues bit for bit: the checkpoint holds the algorithm's whole state
//! (networks, targets, optimiser moments, counters), both random generators of the loop and the
//! metric window not yet logged; the dataset, normaliser and peer index are rebuilt from the
//! run's `config.toml`, which they are functions of.

use std::borrow::Cow;
use std::fs;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::algos::iql::LrSchedule;
use crate::algos::pic::CandidateActions;
use crate::algos::{AlgoName, Algorithm};
use crate::data::{Batch, Dataset, Normalizer};
use crate::envs;
use crate::peers::{PeerConfig, PeerIndex, PeerLists, peer_keys};
use crate::rng;

use super::a_star_probe::AStarProbe;
use super::checkpoint::{self, Checkpoint, ResumeState, RunInfo, WindowSum};
use super::config::build_algorithm;
use super::control::StopSignal;
use super::control::{Progress, ProgressSink};
use super::datasets::{self, LoadedDataset};
use super::machine;
use super::peer_cache;
use super::rollout::{EvalResult, evaluate, evaluation_seed};
use super::run_dir::MetricsLog;
use super::run_dir::RunLock;
use super::run_dir::{self, RunCommand};
use super::{RunError, TrainConfig};

/// Random streams of a run, all derived from its seed: batch sampling and the noise updates
/// draw (network initialisation is stream 0, in `config.rs`; the actions and the episode resets
/// of a loop that acts are streams 3 and 4, in `rollout.rs`).
pub(crate) const STREAM_BATCHES: u64 = 1;
pub(crate) const STREAM_NOISE: u64 = 2;

/// How the loop reports while it runs, what may stop it, and where it may keep what outlives
/// a run.
#[derive(Clone, Debug, Default)]
pub struct TrainOptions {
    /// Where the loop reports its peer search, steps and evaluations (nowhere by default).
    pub progress: ProgressSink,
    /// Asks the loop to stop before its end, leaving a point to resume from (`control.rs`).
    pub stop: StopSignal,
    /// A directory where PIC's peer lists are kept between runs (`peer_cache.rs`): a run over
    /// a dataset whose lists are there skips the peer search. `None` searches every time.
    pub peer_cache: Option<PathBuf>,
}

impl TrainOptions {
    /// No progress reports, no stop signal and no peer cache: what tests run with.
    pub fn quiet() -> Self {
        Self::default()
    }
}

/// What a finished run returns (also written to `summary.json`).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrainSummary {
    /// The algorithm.
    pub algo: String,
    /// The dataset spec.
    pub dataset: String,
    /// The evaluation environment, if any.
    pub env: Option<String>,
    /// The seed.
    pub seed: u64,
    /// Gradient steps done.
    pub steps: u64,
    /// Wall-clock seconds of the whole run, over every process that trained it up to the
    /// checkpoint each resumed from (a run resumed from a checkpoint that predates this count
    /// holds only the processes since).
    pub seconds: f64,
    /// Gradient steps per second, evaluation excluded.
    pub steps_per_second: f64,
    /// The CPUs of the processes that trained the run ([`super::machine::cpu`]), each once, in
    /// the order they came: more than one where it was resumed on another machine, whose
    /// timing then mixes them (a run resumed from a checkpoint that predates this list holds
    /// only the processes since; empty in summaries written before it).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub cpus: Vec<String>,
    /// Seconds spent building the peer index, for PIC algorithms.
    pub peer_index_seconds: Option<f64>,
    /// Mean candidate-set size |A'| per state, for PIC algorithms.
    pub mean_candidates: Option<f64>,
    /// The last evaluation.
    pub final_eval: Option<EvalResult>,
    /// The last checkpoint written.
    pub checkpoint: PathBuf,
    /// The step of the checkpoint this process resumed from, if it resumed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub resumed_at_step: Option<u64>,
}

/// Where a resumed run picks up: its directory and configuration and the checkpoint to load.
pub struct ResumePoint {
    /// The run directory.
    pub run_dir: PathBuf,
    /// The run's resolved configuration, read from its `config.toml`.
    pub config: TrainConfig,
    /// The sidecar of the checkpoint resumed from.
    pub sidecar_path: PathBuf,
    /// That checkpoint.
    pub checkpoint: Checkpoint,
    /// Newer checkpoints that did not read back whole, and why, newest first.
    pub skipped: Vec<RunError>,
}

/// Finds the newest valid checkpoint of the offline run in `run_dir` and the configuration to
/// continue it with.
pub fn find_resume_point(run_dir: &Path) -> Result<ResumePoint, RunError> {
    let config = TrainConfig::of_run(run_dir)?;
    let (sidecar_path, checkpoint, skipped) = checkpoint::newest_valid(run_dir)?;
    let bad = |reason: String| RunError::Checkpoint {
        path: sidecar_path.clone(),
        reason,
    };
    if checkpoint.sidecar.algorithm != config.algo.as_str() {
        return Err(bad(format!(
            "written by {}, but the run's config.toml trains {}",
            checkpoint.sidecar.algorithm, config.algo
        )));
    }
    if checkpoint.sidecar.resume.is_none() {
        return Err(bad(
            "holds no training-loop state (an online run's checkpoint); it can be evaluated \
             but not resumed"
                .to_string(),
        ));
    }
    Ok(ResumePoint {
        run_dir: run_dir.to_path_buf(),
        config,
        sidecar_path,
        checkpoint,
        skipped,
    })
}

impl ResumePoint {
    /// Makes the run go on to `steps` gradient steps in all, more than its `config.toml` holds:
    /// a finished run is extended (`peerrl train --resume RUN --steps N`). When resumed, the
    /// run's summary is removed (it is no longer finished) and `config.toml` records the new
    /// count; the logs keep every row and continue.
    ///
    /// The weights come out bit for bit as those of a run trained for `steps` from the start,
    /// since no schedule of these algorithms but one depends on the total (CQL's `bc_steps`
    /// and BEAR's `warmup_steps` count fixed steps). So do `train.csv` and `eval.csv` (but
    /// the timing column) where the old total is a multiple of `log_every` and `eval_every`:
    /// else they also hold the rows the shorter run wrote at its last step, and the first
    /// `train.csv` row after it averages only the steps after it. The one schedule over the
    /// total, IQL's cosine annealing of the actor's learning rate when its length follows
    /// `steps` (no `iql.actor_lr_schedule_steps`), is refused by name: no continuation of the
    /// old schedule is the longer run's.
    pub fn extend_to(&mut self, steps: u64) -> Result<(), RunError> {
        let configured = self.config.steps;
        if steps < configured {
            return Err(RunError::Config(format!(
                "--steps {steps} is fewer than the {configured} steps the run is configured \
                 for; --resume --steps extends a run, it does not shorten one"
            )));
        }
        let anneals_over_the_total = matches!(self.config.algo, AlgoName::Iql | AlgoName::PicIql)
            && self.config.iql.actor_lr_schedule == LrSchedule::Cosine
            && self.config.iql.actor_lr_schedule_steps.is_none();
        if steps > configured && anneals_over_the_total {
            return Err(RunError::Config(format!(
                "iql.actor_lr_schedule = \"cosine\" anneals the actor's learning rate over the \
                 run's {configured} steps, to 0 at step {configured}; a run of {steps} steps \
                 anneals it over {steps} from its first step, so extending this run to \
                 {steps} would not give that run: train a new one with --steps {steps} (and \
                 iql.actor_lr_schedule_steps set, to anneal over a length of its own)"
            )));
        }
        self.config.steps = steps;
        Ok(())
    }
}

/// Continues the run of `point` to its configured number of steps.
pub fn resume(point: ResumePoint, options: &TrainOptions) -> Result<TrainSummary, RunError> {
    let loaded = datasets::load_with(
        &point.config.dataset,
        point.config.seed,
        point.config.episode_ends,
    )?;
    run_loop(
        &point.config,
        loaded,
        &point.run_dir,
        options,
        Some((point.sidecar_path, point.checkpoint)),
    )
}

/// What [`fill_peer_cache`] did.
#[derive(Clone, Debug)]
pub struct PeerSearch {
    /// Distinct states searched.
    pub distinct_states: usize,
    /// Peers a state in the lists kept (at least the configuration's K).
    pub k: usize,
    /// Whether a search ran (`false`: the cache held the lists already).
    pub searched: bool,
    /// Seconds the search, or the reading, took.
    pub seconds: f64,
}

/// Searches the peer lists the run of `config` would read into `options.peer_cache`, trains
/// nothing and returns what it did: filled once with every core, the cache then serves runs
/// that each use one.
pub fn fill_peer_cache(
    config: &TrainConfig,
    options: &TrainOptions,
) -> Result<PeerSearch, RunError> {
    config.validate()?;
    if !config.algo.uses_peers() {
        return Err(RunError::Config(format!(
            "{} reads no peer lists; search them for a PIC algorithm",
            config.algo
        )));
    }
    if options.peer_cache.is_none() {
        return Err(RunError::Config(
            "filling a peer cache needs a cache directory".into(),
        ));
    }
    let loaded = datasets::load_with(&config.dataset, config.seed, config.episode_ends)?;
    let started = Instant::now();
    let searched = std::sync::atomic::AtomicBool::new(false);
    let (_, _, lists) = search_peers(&loaded.dataset, config, options, &|| {
        searched.store(true, std::sync::atomic::Ordering::Relaxed);
    })?;
    Ok(PeerSearch {
        distinct_states: lists.num_distinct_states(),
        k: lists.k(),
        searched: searched.into_inner(),
        seconds: started.elapsed().as_secs_f64(),
    })
}

/// The peer keys of the dataset states in the space of `pic.metric` (the raw states by
/// default), their width, and their peer lists, from the cache or searched with its progress
/// reported; `on_search` hears when rows are searched.
fn search_peers<'a>(
    dataset: &'a Dataset,
    config: &TrainConfig,
    options: &TrainOptions,
    on_search: &(dyn Fn() + Sync),
) -> Result<(Cow<'a, [f32]>, usize, PeerLists), RunError> {
    let (keys, key_dim) = peer_keys(
        dataset.observations(),
        dataset.obs_dim(),
        &config.pic.metric_config(config.seed),
    )?;
    let total = dataset.len() as u64;
    // Held while reporting, so that the threads' reports arrive in order and the last is `total`.
    let searched = Mutex::new(0);
    let lists = peer_cache::peer_lists(
        options.peer_cache.as_deref(),
        &keys,
        key_dim,
        config.pic.k,
        &|rows| {
            on_search();
            let mut done = searched.lock().unwrap_or_else(|p| p.into_inner());
            *done += rows as u64;
            options
                .progress
                .report(&Progress::PeerSearch { done: *done, total });
        },
    )?;
    Ok((keys, key_dim, lists))
}

/// Builds the PIC peer index over the dataset states (peer lists as `search_peers` finds
/// them, candidates drawn with the run's seed).
pub fn build_candidates(
    dataset: &Dataset,
    config: &TrainConfig,
    options: &TrainOptions,
) -> Result<CandidateActions, RunError> {
    let peer_config = PeerConfig {
        k: config.pic.k,
        max_candidates: config.pic.max_candidates,
        seed: config.seed,
        keep_peer_lists: false,
    };
    let (keys, key_dim, lists) = search_peers(dataset, config, options, &|| {})?;
    let index = PeerIndex::from_peer_lists(
        &keys,
        key_dim,
        dataset.actions(),
        dataset.act_dim(),
        &lists,
        &peer_config,
    )?;
    Ok(CandidateActions::new(
        index,
        dataset.actions().to_vec(),
        dataset.act_dim(),
    ))
}

/// What a run of `config` trains: its dataset as the updates see it and the freshly built
/// algorithm. A new run, a resumed one and `peerrl bench --run` make it the same way.
pub struct TrainingSetup {
    /// The state normaliser fitted to the dataset (the identity without `normalize_states`).
    pub normalizer: Normalizer,
    /// The dataset with normalised states and transformed rewards, as batches are drawn from.
    pub train_data: Dataset,
    /// The algorithm, with its peer candidates when it uses them.
    pub algorithm: Box<dyn Algorithm>,
    /// Seconds the peer index took to build, for algorithms that use peers.
    pub peer_index_seconds: Option<f64>,
    /// Mean |A'| per state of that index.
    pub mean_candidates: Option<f64>,
}

impl TrainingSetup {
    /// Fits the normalisers to `dataset`, builds the peer index when the algorithm uses peers,
    /// and builds the algorithm.
    pub fn new(
        config: &TrainConfig,
        dataset: Dataset,
        options: &TrainOptions,
    ) -> Result<Self, RunError> {
        let (obs_dim, act_dim) = (dataset.obs_dim(), dataset.act_dim());
        let mut peer_index_seconds = None;
        let mut mean_candidates = None;
        let candidates = if config.algo.uses_peers() {
            let peers_started = Instant::now();
            let candidates = build_candidates(&dataset, config, options)?;
            peer_index_seconds = Some(peers_started.elapsed().as_secs_f64());
            mean_candidates = Some(candidates.index().mean_candidates_per_state());
            Some(Arc::new(candidates))
        } else {
            None
        };
        let (normalizer, train_data) = updates_view(config, dataset)?;
        let algorithm = build_algorithm(config, obs_dim, act_dim, candidates, Some(&train_data))?;
        Ok(Self {
            normalizer,
            train_data,
            algorithm,
            peer_index_seconds,
            mean_candidates,
        })
    }
}

/// The state normaliser `config` fits to `dataset` (the identity without `normalize_states`),
/// and the dataset as the updates see it: normalised states, normalised and transformed rewards.
pub fn updates_view(
    config: &TrainConfig,
    dataset: Dataset,
) -> Result<(Normalizer, Dataset), RunError> {
    let normalizer = if config.normalize_states {
        Normalizer::from_observations(
            dataset.observations(),
            dataset.obs_dim(),
            config.normalizer_eps,
        )
    } else {
        Normalizer::identity(dataset.obs_dim())
    };
    let reward_normalizer = config.reward_normalization.fit(&dataset)?;
    let train_data = dataset
        .with_normalized_observations(&normalizer)
        .with_normalized_rewards(&reward_normalizer)
        .with_transformed_rewards(config.reward_scale, config.reward_shift);
    Ok((normalizer, train_data))
}

/// Trains `config` on its dataset, writing logs and checkpoints into `out_dir`.
pub fn train(
    config: &TrainConfig,
    out_dir: &Path,
    options: &TrainOptions,
) -> Result<TrainSummary, RunError> {
    let loaded = datasets::load_with(&config.dataset, config.seed, config.episode_ends)?;
    train_on(config, loaded, out_dir, options)
}

/// Trains `config` on an already loaded dataset.
pub fn train_on(
    config: &TrainConfig,
    loaded: LoadedDataset,
    out_dir: &Path,
    options: &TrainOptions,
) -> Result<TrainSummary, RunError> {
    run_loop(config, loaded, out_dir, options, None)
}

/// Refuses to start a new run in a directory that holds a finished run, or a checkpoint or
/// resume point of one: training there would overwrite it. A directory whose run stopped
/// before any of these holds nothing to lose and is started again.
pub(super) fn refuse_a_run_made_already(out_dir: &Path) -> Result<(), RunError> {
    let finished = out_dir.join("summary.json").exists();
    let holds_entries = |folder: &str| {
        fs::read_dir(out_dir.join(folder))
            .map(|mut entries| entries.next().is_some())
            .unwrap_or(false)
    };
    let dir = out_dir.display();
    if finished {
        return Err(RunError::Config(format!(
            "{dir} already holds a finished run; give another --out (or move it away)"
        )));
    }
    // An online run writes its resume points before its first checkpoint: both mean a run
    // that `--resume` continues and a fresh start would overwrite.
    if holds_entries("checkpoints") || holds_entries(super::resume_point::RESUME_DIR) {
        return Err(RunError::Config(format!(
            "{dir} already holds a run that can be resumed; continue it with `--resume {dir}`, \
             or give another --out"
        )));
    }
    Ok(())
}

/// Records that the resumed run in `run_dir` now goes to `config.steps`, where its
/// `config.toml` holds fewer ([`ResumePoint::extend_to`]): the shorter run's summary goes
/// first, so that a kill in between leaves a run that resumes to one total or the other.
fn record_extension(run_dir: &Path, config: &TrainConfig) -> Result<(), RunError> {
    if TrainConfig::of_run(run_dir)?.steps == config.steps {
        return Ok(());
    }
    run_dir::record_extension(run_dir, &config.to_toml()?)
}

/// The training loop, from step 0 or from the checkpoint `resume_from`.
fn run_loop(
    config: &TrainConfig,
    loaded: LoadedDataset,
    out_dir: &Path,
    options: &TrainOptions,
    resume_from: Option<(PathBuf, Checkpoint)>,
) -> Result<TrainSummary, RunError> {
    config.validate()?;
    let started = Instant::now();
    if resume_from.is_none() {
        run_dir::refuse_foreign_run_dir(out_dir, RunCommand::Train)?;
    }
    fs::create_dir_all(out_dir).map_err(|e| RunError::io(out_dir, e))?;
    let _lock = RunLock::acquire(out_dir)?;
    if resume_from.is_none() {
        refuse_a_run_made_already(out_dir)?;
        checkpoint::write_atomically(&out_dir.join("config.toml"), config.to_toml()?.as_bytes())?;
    } else {
        record_extension(out_dir, config)?;
    }

    let dataset = loaded.dataset;
    let (obs_dim, act_dim) = (dataset.obs_dim(), dataset.act_dim());
    let env = config.env.clone().or(loaded.env);
    if let Some(name) = &env {
        check_env_matches(name, obs_dim, act_dim)?;
    }

    let TrainingSetup {
        normalizer,
        train_data,
        mut algorithm,
        peer_index_seconds,
        mean_candidates,
    } = TrainingSetup::new(config, dataset, options)?;
    let returns_to_go = train_data.returns_to_go(config.discount());
    let mut batch_rng = rng::stream(config.seed, STREAM_BATCHES);
    let mut noise_rng = rng::stream(config.seed, STREAM_NOISE);
    let mut sums: Vec<(String, f64)> = Vec::new();
    let mut counts: Vec<u64> = Vec::new();
    let mut update_seconds = 0.0;
    let mut seconds_before = 0.0;
    let mut cpus = Vec::new();
    let mut first_step = 1;
    let mut last_checkpoint = PathBuf::new();
    let mut log = match &resume_from {
        None => MetricsLog::create(out_dir)?,
        Some((path, checkpoint)) => {
            checkpoint.restore_into(algorithm.as_mut(), path)?;
            let state = checkpoint
                .sidecar
                .resume
                .clone()
                .ok_or_else(|| RunError::Checkpoint {
                    path: path.clone(),
                    reason: "holds no training-loop state to resume from".to_string(),
                })?;
            batch_rng = state.batch_rng;
            noise_rng = state.noise_rng;
            for window in state.log_window {
                sums.push((window.name, window.sum));
                counts.push(window.count);
            }
            update_seconds = state.update_seconds;
            seconds_before = state.seconds;
            cpus = state.cpus;
            first_step = checkpoint.sidecar.step + 1;
            last_checkpoint = path.clone();
            MetricsLog::reopen(out_dir, checkpoint.sidecar.step)?
        }
    };
    let this_cpu = machine::cpu();
    if !cpus.contains(&this_cpu) {
        cpus.push(this_cpu);
    }
    let saved_probe = resume_from
        .as_ref()
        .and_then(|(_, c)| c.sidecar.resume.as_ref())
        .map(|state| state.a_star_probe.clone())
        .unwrap_or_default();
    let mut probe = AStarProbe::new(&train_data, saved_probe);
    if probe.last().is_empty() {
        // The first choice, before the first update (or, resuming from a checkpoint that
        // predates the probe, from the restored critics): nothing to compare it with yet.
        probe.select(algorithm.as_mut(), &train_data);
    }
    let mut batch = Batch::new(config.batch_size, obs_dim, act_dim);
    let checkpoints = out_dir.join("checkpoints");
    let info = RunInfo {
        config,
        normalizer: &normalizer,
        obs_dim,
        act_dim,
        env: env.as_deref(),
    };

    let mut window_update_seconds = 0.0;
    let mut final_eval = None;
    // A checkpoint written off the schedule because the run was asked to stop is superseded by
    // the next one written, and removed then, so the run ends with an uninterrupted run's files.
    let mut stop_checkpoint = resume_from
        .as_ref()
        .filter(|(_, c)| c.sidecar.resume.as_ref().is_some_and(|r| r.stopped_early))
        .map(|(path, _)| path.clone());

    for step in first_step..=config.steps {
        let update_started = Instant::now();
        train_data.sample_into(&mut batch_rng, &mut batch);
        let mut metrics = algorithm.update(&batch, &mut noise_rng)?;
        // Beside the critics' Q on the batch (`q_data`, PIC's `q_a_star`), what the data's own
        // trajectories returned from the same states: the gap between them is overestimation.
        let mc_return = batch
            .indices
            .iter()
            .map(|&row| f64::from(returns_to_go[row]))
            .sum::<f64>()
            / batch.size as f64;
        metrics.push("mc_return", mc_return);
        let elapsed = update_started.elapsed().as_secs_f64();
        update_seconds += elapsed;
        window_update_seconds += elapsed;
        for &(name, value) in metrics.values() {
            if !value.is_finite() {
                return Err(RunError::Diverged {
                    step,
                    term: format!("`{name}`"),
                    value,
                });
            }
            match sums.iter().position(|(n, _)| n == name) {
                Some(i) => {
                    sums[i].1 += value;
                    counts[i] += 1;
                }
                None => {
                    sums.push((name.to_string(), value));
                    counts.push(1);
                }
            }
        }
        options.progress.report(&Progress::Step {
            step,
            total: config.steps,
        });

        if step % config.log_every == 0 || step == config.steps {
            let mut row = vec![
                ("step".to_string(), step as f64),
                (
                    "steps_per_second".to_string(),
                    counts.first().copied().unwrap_or(0) as f64 / window_update_seconds.max(1e-12),
                ),
            ];
            for ((name, sum), count) in sums.iter().zip(&counts) {
                row.push((name.clone(), sum / (*count).max(1) as f64));
            }
            if let Some(movement) = probe.select(algorithm.as_mut(), &train_data) {
                row.extend(movement.map(|(name, value)| (name.to_string(), value)));
            }
            log.train(&row)?;
            sums.clear();
            counts.clear();
            window_update_seconds = 0.0;
        }

        if let Some(env_name) = &env
            && (step % config.eval_every == 0 || step == config.steps)
        {
            let policy = algorithm.policy();
            let result = evaluate(
                policy.as_ref(),
                &normalizer,
                env_name,
                config.eval_episodes,
                evaluation_seed(config.seed, step),
            )?;
            log.eval(&result.log_row(step))?;
            options.progress.report(&Progress::Evaluation {
                step,
                total: config.steps,
                result: &result,
            });
            final_eval = Some(result);
        }

        let scheduled = step % config.checkpoint_every == 0 || step == config.steps;
        let stopping = step < config.steps && options.stop.is_requested();
        if scheduled || stopping {
            let state = ResumeState {
                batch_rng: batch_rng.clone(),
                noise_rng: noise_rng.clone(),
                log_window: sums
                    .iter()
                    .zip(&counts)
                    .map(|((name, sum), &count)| WindowSum {
                        name: name.clone(),
                        sum: *sum,
                        count,
                    })
                    .collect(),
                update_seconds,
                seconds: seconds_before + started.elapsed().as_secs_f64(),
                cpus: cpus.clone(),
                stopped_early: !scheduled,
                a_star_probe: probe.last().to_vec(),
            };
            last_checkpoint =
                checkpoint::save(&checkpoints, step, algorithm.as_ref(), &info, Some(state))?;
            if let Some(superseded) = stop_checkpoint.take() {
                checkpoint::remove(&superseded)?;
            }
            // Only scheduled checkpoints count against `keep_checkpoints`: a stop's own must
            // not push an older one out.
            if scheduled {
                checkpoint::prune(&checkpoints, config.keep_checkpoints)?;
            }
        }
        if stopping {
            return Err(RunError::Stopped {
                step,
                checkpoint: last_checkpoint,
            });
        }
    }

    // A run killed after its last checkpoint but before its summary: its last evaluation is
    // logged already, so it is repeated (it is deterministic) without logging it again.
    if first_step > config.steps
        && let Some(env_name) = &env
    {
        let policy = algorithm.policy();
        final_eval = Some(evaluate(
            policy.as_ref(),
            &normalizer,
            env_name,
            config.eval_episodes,
            evaluation_seed(config.seed, config.steps),
        )?);
    }

    let summary = TrainSummary {
        algo: config.algo.as_str().to_string(),
        dataset: config.dataset.clone(),
        env,
        seed: config.seed,
        steps: config.steps,
        seconds: seconds_before + started.elapsed().as_secs_f64(),
        steps_per_second: config.steps as f64 / update_seconds.max(1e-12),
        cpus,
        peer_index_seconds,
        mean_candidates,
        final_eval,
        checkpoint: last_checkpoint,
        resumed_at_step: resume_from.map(|(_, c)| c.sidecar.step),
    };
    let json = serde_json::to_vec_pretty(&summary).map_err(|e| RunError::Config(e.to_string()))?;
    checkpoint::write_atomically(&out_dir.join("summary.json"), &json)?;
    Ok(summary)
}

/// Rejects an evaluation environment whose dimensions differ from the dataset's.
fn check_env_matches(name: &str, obs_dim: usize, act_dim: usize) -> Result<(), RunError> {
    let env = envs::make_env(name)?;
    if env.obs_dim() != obs_dim || env.act_dim() != act_dim {
        return Err(RunError::Config(format!(
            "environment `{name}` has obs_dim {} and act_dim {}, but the dataset has {obs_dim} and {act_dim}",
            env.obs_dim(),
            env.act_dim()
        )));
    }
    Ok(())
}

/// What the stop tests of each loop share.
#[cfg(test)]
pub(crate) mod testing {
    use super::TrainOptions;
    use crate::run::control::{Progress, ProgressSink, StopSignal};

    /// Options whose stop signal is raised as step `at` is done, as a signal would arrive then.
    pub(crate) fn stopping_after(at: u64) -> TrainOptions {
        let stop = StopSignal::default();
        let raise = stop.clone();
        TrainOptions {
            progress: ProgressSink::new(move |progress| {
                if let Progress::Step { step, .. } = progress
                    && *step == at
                {
                    raise.request();
                }
            }),
            stop,
            ..TrainOptions::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run::tensorboard::testing::{
        Scalar, assert_tensorboard_holds_the_csvs, read_scalars,
    };
    use std::collections::BTreeMap;

    /// A tiny run of `algo` on lineworld-hard whose log windows (7 steps) straddle its
    /// checkpoints (every 20), so resuming must restore a half-summed window.
    fn tiny_config(algo: AlgoName) -> TrainConfig {
        let section = match algo {
            AlgoName::Td3Bc | AlgoName::PicTd3 | AlgoName::Td3 => "td3",
            AlgoName::Iql | AlgoName::PicIql => "iql",
            AlgoName::SacN | AlgoName::Edac | AlgoName::Epic | AlgoName::PicSac | AlgoName::Sac => {
                "sac_n"
            }
            other => other.as_str(),
        };
        let mut overrides = vec![
            format!("algo=\"{algo}\""),
            "steps=40".to_string(),
            "batch_size=16".to_string(),
            "log_every=7".to_string(),
            "eval_every=40".to_string(),
            "eval_episodes=1".to_string(),
            "checkpoint_every=20".to_string(),
            "keep_checkpoints=0".to_string(),
            "pic.k=2".to_string(),
            format!("{section}.hidden=[8,8]"),
        ];
        if algo == AlgoName::Bear {
            overrides.push("bear.vae_hidden=[8,8]".to_string());
        }
        TrainConfig::resolve(None, &overrides).expect("a valid tiny config")
    }

    fn final_tensors(dir: &Path) -> BTreeMap<String, Vec<u32>> {
        let (_, checkpoint) = checkpoint::load(dir).expect("a final checkpoint");
        assert_eq!(checkpoint.sidecar.step, 40);
        // Bit patterns, so that -0.0 vs 0.0 or a NaN payload would count as a difference.
        checkpoint
            .tensors
            .into_iter()
            .map(|(name, values)| (name, values.iter().map(|v| v.to_bits()).collect()))
            .collect()
    }

    fn train_csv_without_timing(dir: &Path) -> Vec<Vec<u64>> {
        let (columns, rows) =
            super::super::run_dir::read_csv(&dir.join("train.csv")).expect("train.csv reads");
        let timing = columns.iter().position(|c| c == "steps_per_second");
        rows.iter()
            .map(|row| {
                row.iter()
                    .enumerate()
                    .filter(|(i, _)| Some(*i) != timing)
                    .map(|(_, v)| v.to_bits())
                    .collect()
            })
            .collect()
    }

    /// The TensorBoard scalars of the run in `dir` but the timing one, after checking that
    /// they are exactly its CSVs' values.
    fn tensorboard_without_timing(dir: &Path) -> Vec<Scalar> {
        assert_tensorboard_holds_the_csvs(dir);
        read_scalars(dir)
            .into_iter()
            .filter(|s| s.tag != "train/steps_per_second")
            .collect()
    }

    #[test]
    fn every_offline_algorithm_resumes_bit_for_bit_past_a_corrupt_newest_checkpoint() {
        let offline = AlgoName::ALL
            .into_iter()
            .filter(|a| !matches!(a, AlgoName::Td3 | AlgoName::Sac));
        for algo in offline {
            let root = tempfile::tempdir().expect("temp dir");
            let straight = root.path().join("straight");
            let config = tiny_config(algo);
            let options = TrainOptions::default();
            train(&config, &straight, &options).expect("trains");

            // The interrupted run: everything the straight run wrote, its summary gone and its
            // newest checkpoint cut short as by a crash mid-write (the rename makes that rare,
            // a failing disk does not).
            let interrupted = root.path().join("interrupted");
            copy_dir(&straight, &interrupted);
            fs::remove_file(interrupted.join("summary.json")).expect("summary removed");
            let newest = interrupted.join("checkpoints/step_000000040.safetensors");
            let bytes = fs::read(&newest).expect("reads");
            fs::write(&newest, &bytes[..bytes.len() / 2]).expect("truncates");

            let point = find_resume_point(&interrupted).expect("a resume point");
            assert_eq!(point.checkpoint.sidecar.step, 20, "{algo}");
            assert_eq!(
                point.skipped.len(),
                1,
                "{algo}: the truncated one is skipped"
            );
            let summary = resume(point, &options).expect("resumes");
            assert_eq!(summary.resumed_at_step, Some(20));

            assert_eq!(
                final_tensors(&straight),
                final_tensors(&interrupted),
                "{algo}: weights differ after resuming"
            );
            assert_eq!(
                train_csv_without_timing(&straight),
                train_csv_without_timing(&interrupted),
                "{algo}: training metrics differ after resuming"
            );
            let eval = |dir: &Path| fs::read_to_string(dir.join("eval.csv")).expect("eval.csv");
            assert_eq!(eval(&straight), eval(&interrupted), "{algo}");
            assert_eq!(
                tensorboard_without_timing(&straight),
                tensorboard_without_timing(&interrupted),
                "{algo}: TensorBoard scalars differ after resuming"
            );
        }
    }

    #[test]
    fn pic_runs_log_how_far_a_star_moves_between_log_rows_and_others_do_not() {
        for algo in AlgoName::ALL
            .into_iter()
            .filter(|a| !matches!(a, AlgoName::Td3 | AlgoName::Sac))
        {
            let root = tempfile::tempdir().expect("temp dir");
            let mut config = tiny_config(algo);
            (config.steps, config.log_every) = (600, 50);
            (config.eval_every, config.checkpoint_every) = (600, 600);
            train(&config, root.path(), &TrainOptions::default()).expect("trains");
            let (columns, rows) = super::super::run_dir::read_csv(&root.path().join("train.csv"))
                .expect("train.csv reads");
            let column = |name: &str| columns.iter().position(|c| c == name);
            let (Some(moved), Some(shift)) = (column("a_star_moved"), column("a_star_shift"))
            else {
                assert!(!algo.uses_peers(), "{algo} logs no a* movement");
                assert_eq!(column("a_star_shift"), None, "{algo}");
                continue;
            };
            assert!(algo.uses_peers(), "{algo} has no a* to follow");
            for row in &rows {
                assert!((0.0..=1.0).contains(&row[moved]), "{algo}: {row:?}");
                // Distinct candidates may hold equal actions, so a move can shift nothing; a
                // shift without a move cannot happen.
                assert!(row[shift] >= 0.0 && (row[moved] > 0.0 || row[shift] == 0.0));
            }
            assert!(
                rows.iter().any(|row| row[moved] > 0.0),
                "{algo}: a* never moved while the critics trained from scratch"
            );
        }
    }

    #[test]
    fn a_run_killed_after_its_last_checkpoint_resumes_to_its_summary() {
        let root = tempfile::tempdir().expect("temp dir");
        let run = root.path().join("run");
        let config = tiny_config(AlgoName::PicTd3);
        let options = TrainOptions::default();
        let straight = train(&config, &run, &options).expect("trains");
        fs::remove_file(run.join("summary.json")).expect("summary removed");
        let point = find_resume_point(&run).expect("a resume point");
        let resumed = resume(point, &options).expect("resumes");
        assert_eq!(resumed.resumed_at_step, Some(40));
        let returns = |s: &TrainSummary| s.final_eval.as_ref().map(|e| e.returns.clone());
        assert_eq!(returns(&resumed), returns(&straight));
        let eval_rows = fs::read_to_string(run.join("eval.csv")).expect("eval.csv");
        assert_eq!(
            eval_rows.lines().count(),
            2,
            "the final evaluation is logged once"
        );
    }

    #[test]
    fn a_run_resumed_on_another_cpu_names_both_in_its_summary() {
        let root = tempfile::tempdir().expect("temp dir");
        let run = root.path().join("run");
        let options = TrainOptions::default();
        let straight = train(&tiny_config(AlgoName::Td3Bc), &run, &options).expect("trains");
        assert_eq!(straight.cpus, [machine::cpu()]);
        fs::remove_file(run.join("summary.json")).expect("summary removed");
        let point = find_resume_point(&run).expect("a resume point");
        let mut sidecar: serde_json::Value =
            serde_json::from_slice(&fs::read(&point.sidecar_path).expect("reads")).expect("JSON");
        sidecar["resume"]["cpus"] = serde_json::json!(["Another CPU, AVX2"]);
        fs::write(&point.sidecar_path, sidecar.to_string()).expect("writes");
        let resumed =
            resume(find_resume_point(&run).expect("a resume point"), &options).expect("resumes");
        assert_eq!(
            resumed.cpus,
            ["Another CPU, AVX2".to_string(), machine::cpu()]
        );
    }

    #[test]
    fn mc_return_logs_the_discounted_returns_of_the_rewards_the_run_trains_on() {
        use crate::data::{D4rlMetadata, DatasetParts, write_d4rl};
        let root = tempfile::tempdir().expect("temp dir");
        // One episode of 64 steps along the line, reward 2 at every step.
        let rows = 64;
        let positions: Vec<f32> = (0..rows).map(|i| i as f32).collect();
        let mut parts = DatasetParts::empty(1, 1);
        parts.observations = positions.clone();
        parts.next_observations = positions.iter().map(|p| p + 1.0).collect();
        parts.actions = vec![1.0; rows];
        parts.rewards = vec![2.0; rows];
        parts.terminals = (0..rows).map(|i| i == rows - 1).collect();
        parts.timeouts = vec![false; rows];
        let dataset_path = root.path().join("line.hdf5");
        let metadata = D4rlMetadata {
            env_name: Some("lineworld".to_string()),
            ..D4rlMetadata::default()
        };
        write_d4rl(&Dataset::new(parts).unwrap(), &dataset_path, &metadata).unwrap();
        let mc_returns = |discount: f32| {
            let run = root.path().join(format!("gamma-{discount}"));
            let mut config = tiny_config(AlgoName::Td3Bc);
            config.dataset = dataset_path.display().to_string();
            // The run trains on rewards 2 · 0.5 + 1 = 2, so a row t steps from the end has
            // the return to go 2 · (1 + γ + … + γ^(t − 1)).
            config.reward_scale = 0.5;
            config.reward_shift = 1.0;
            config.td3.discount = discount;
            train(&config, &run, &TrainOptions::default()).expect("trains");
            let (columns, rows) =
                super::super::run_dir::read_csv(&run.join("train.csv")).expect("train.csv reads");
            let column = columns
                .iter()
                .position(|c| c == "mc_return")
                .expect("logged");
            rows.iter().map(|r| r[column]).collect::<Vec<f64>>()
        };
        assert!(mc_returns(0.0).iter().all(|&g| g == 2.0));
        // With γ = 0.5 every row but the last has 2 < G ≤ 4, so each batch mean lies between.
        let discounted = mc_returns(0.5);
        assert!(
            discounted.iter().all(|&g| g > 2.0 && g < 4.0),
            "{discounted:?}"
        );
    }

    #[test]
    fn keep_checkpoints_prunes_all_but_the_newest() {
        let root = tempfile::tempdir().expect("temp dir");
        let run = root.path().join("run");
        let mut config = tiny_config(AlgoName::Bc);
        config.checkpoint_every = 5;
        config.keep_checkpoints = 3;
        train(&config, &run, &TrainOptions::default()).expect("trains");
        let mut names: Vec<String> = fs::read_dir(run.join("checkpoints"))
            .expect("lists")
            .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        let steps: Vec<&str> = names.iter().map(|n| &n[5..14]).collect();
        assert_eq!(
            steps,
            [
                "000000030",
                "000000030",
                "000000035",
                "000000035",
                "000000040",
                "000000040"
            ]
        );
    }

    #[test]
    fn a_new_run_never_overwrites_a_finished_or_checkpointed_one() {
        let root = tempfile::tempdir().expect("temp dir");
        let run = root.path().join("run");
        let config = tiny_config(AlgoName::Bc);
        train(&config, &run, &TrainOptions::default()).expect("trains");
        let summary = fs::read(run.join("summary.json")).unwrap();
        let message = train(&config, &run, &TrainOptions::default())
            .unwrap_err()
            .to_string();
        assert!(
            message.contains("already holds a finished run"),
            "{message}"
        );
        assert_eq!(fs::read(run.join("summary.json")).unwrap(), summary);

        fs::remove_file(run.join("summary.json")).unwrap();
        let message = train(&config, &run, &TrainOptions::default())
            .unwrap_err()
            .to_string();
        assert!(message.contains("continue it with `--resume"), "{message}");

        fs::remove_dir_all(run.join("checkpoints")).unwrap();
        train(&config, &run, &TrainOptions::default())
            .expect("a run stopped before its first checkpoint starts again");
    }

    fn checkpoint_names(dir: &Path) -> Vec<String> {
        let mut names: Vec<String> = fs::read_dir(dir.join("checkpoints"))
            .expect("lists")
            .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        names
    }

    #[test]
    fn a_run_stopped_on_request_twice_resumes_to_the_uninterrupted_run() {
        use crate::run::train::testing::stopping_after;
        let root = tempfile::tempdir().expect("temp dir");
        let (straight, stopped) = (root.path().join("straight"), root.path().join("stopped"));
        let mut config = tiny_config(AlgoName::PicTd3);
        config.keep_checkpoints = 1;
        train(&config, &straight, &TrainOptions::default()).expect("trains");

        let error = train(&config, &stopped, &stopping_after(27)).unwrap_err();
        let stop_checkpoint = stopped.join("checkpoints/step_000000027.json");
        assert!(
            matches!(&error, RunError::Stopped { step: 27, checkpoint } if *checkpoint == stop_checkpoint),
            "{error}"
        );
        assert!(!stopped.join(super::super::run_dir::LOCK_FILE).exists());
        assert!(!stopped.join("summary.json").exists());
        assert_eq!(
            checkpoint_names(&stopped),
            [
                "step_000000020.json",
                "step_000000020.safetensors",
                "step_000000027.json",
                "step_000000027.safetensors"
            ],
            "the stop's checkpoint pushes no scheduled one out"
        );

        let point = find_resume_point(&stopped).expect("a resume point");
        assert_eq!(point.checkpoint.sidecar.step, 27);
        let again = resume(point, &stopping_after(33)).unwrap_err();
        assert!(
            matches!(again, RunError::Stopped { step: 33, .. }),
            "{again}"
        );
        assert!(!stop_checkpoint.exists(), "superseded by the second stop's");

        let summary = resume(
            find_resume_point(&stopped).expect("a resume point"),
            &TrainOptions::default(),
        )
        .expect("resumes");
        assert_eq!(summary.resumed_at_step, Some(33));
        assert_eq!(final_tensors(&straight), final_tensors(&stopped));
        assert_eq!(
            train_csv_without_timing(&straight),
            train_csv_without_timing(&stopped)
        );
        let eval = |dir: &Path| fs::read_to_string(dir.join("eval.csv")).expect("eval.csv");
        assert_eq!(eval(&straight), eval(&stopped));
        assert_eq!(
            tensorboard_without_timing(&straight),
            tensorboard_without_timing(&stopped)
        );
        assert_eq!(
            checkpoint_names(&straight),
            checkpoint_names(&stopped),
            "the stops' checkpoints are gone"
        );
    }

    #[test]
    fn a_stop_at_the_last_step_finishes_the_run() {
        use crate::run::train::testing::stopping_after;
        let root = tempfile::tempdir().expect("temp dir");
        let run = root.path().join("run");
        let summary =
            train(&tiny_config(AlgoName::Bc), &run, &stopping_after(40)).expect("finishes");
        assert_eq!(summary.steps, 40);
        assert!(run.join("summary.json").exists());
    }

    fn copy_dir(from: &Path, to: &Path) {
        fs::create_dir_all(to).expect("mkdir");
        for entry in fs::read_dir(from).expect("lists") {
            let entry = entry.expect("entry");
            let target = to.join(entry.file_name());
            if entry.file_type().expect("type").is_dir() {
                copy_dir(&entry.path(), &target);
            } else {
                fs::copy(entry.path(), &target).expect("copies");
            }
        }
    }
}
