//! The online training loop: act in the environment, store the transition, update from the
//! replay buffer, evaluate, checkpoint. Any [`Algorithm`] runs in it through `explore` (the
//! behaviour policy), `update` and `policy` (the deterministic policy evaluations use).
//!
//! Per environment step t = 1..=steps: the action is uniform in [-1, 1] while t ≤
//! `warmup_steps`, else the algorithm's `explore`; the transition (s, a, r, s′, terminated) is
//! stored with `not_done = !terminated`, so values bootstrap through time-limit truncations
//! (the truncation is kept as the row's timeout for the dataset layout); after warm-up,
//! `updates_per_step` updates each sample a batch from the replay buffer. Observations are not
//! normalised (the checkpoints carry the identity normaliser), and checkpoint steps are
//! environment steps.
//!
//! Run directory: `config.toml`, `train.csv` (one row per `log_every` steps once updates have
//! begun: the window's mean update metrics, the mean return of the last
//! [`RETURN_WINDOW`] training episodes, NaN before the first ends), `eval.csv`,
//! `metrics.jsonl`, `tb/`, `checkpoints/step_*.json` (at `checkpoint_steps` and the last step),
//! `checkpoints/return-<threshold>/step_*.json` (the first evaluation reaching each threshold),
//! `replay.hdf5` and, with `save_replay = "checkpoints"`, `<checkpoint>.replay.hdf5` beside
//! each checkpoint; and `summary.json`. No wall-clock value enters the CSV files, so a seed
//! reproduces them byte for byte.

use std::collections::{BTreeMap, VecDeque};
use std::fs;
use std::path::{Path, PathBuf};
use std::time::Instant;

use rand::Rng as _;
use serde::{Deserialize, Serialize};

use crate::algos::Algorithm;
use crate::data::{Batch, D4rlMetadata, Normalizer, ReplayBuffer};
use crate::envs;
use crate::rng::{self, Rng};

use super::checkpoint::{self, RunInfo, WindowSum};
use super::config::{OnlineConfig, SaveReplay, build_algorithm};
use super::control::Progress;
pub use super::resume_point::RESUME_DIR;
use super::resume_point::{self, ResumePoint};
use super::rollout::{self, EnvRunner, EvalResult, STREAM_ACTIONS, evaluate, evaluation_seed};
use super::run_dir::{self, MetricsLog, RunCommand, RunLock};
use super::train::{STREAM_BATCHES, STREAM_NOISE, TrainOptions, refuse_a_run_made_already};
use super::{RunError, TrainConfig};

/// Training episodes whose mean return `train.csv` reports.
pub const RETURN_WINDOW: usize = 10;

/// A checkpoint written because an evaluation reached a return threshold.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReturnCheckpoint {
    /// The threshold.
    pub threshold: f64,
    /// The environment step of the evaluation that reached it.
    pub step: u64,
    /// That evaluation's mean return.
    pub mean_return: f64,
    /// The checkpoint's sidecar.
    pub checkpoint: PathBuf,
}

/// What a finished online run returns (also written to `summary.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OnlineSummary {
    /// The algorithm.
    pub algo: String,
    /// The environment.
    pub env: String,
    /// The seed.
    pub seed: u64,
    /// Environment steps taken.
    pub steps: u64,
    /// Gradient updates done.
    pub updates: u64,
    /// Training episodes finished.
    pub episodes: u64,
    /// Wall-clock seconds of the whole run.
    pub seconds: f64,
    /// Environment steps per second, updates included, evaluation excluded.
    pub steps_per_second: f64,
    /// The last evaluation.
    pub final_eval: Option<EvalResult>,
    /// The checkpoint written after the last step.
    pub checkpoint: PathBuf,
    /// The checkpoints of the return thresholds reached, in the order they were reached.
    pub return_checkpoints: Vec<ReturnCheckpoint>,
    /// The replay buffer file written at the end, if any.
    pub replay: Option<PathBuf>,
}

/// Runs `config` online, writing logs, checkpoints and the replay buffer into `out_dir`.
pub fn train_online(
    config: &OnlineConfig,
    out_dir: &Path,
    options: &TrainOptions,
) -> Result<OnlineSummary, RunError> {
    config.validate()?;
    run_dir::refuse_foreign_run_dir(out_dir, RunCommand::Online)?;
    fs::create_dir_all(out_dir).map_err(|e| RunError::io(out_dir, e))?;
    let _lock = RunLock::acquire(out_dir)?;
    refuse_a_run_made_already(out_dir)?;
    checkpoint::write_atomically(&out_dir.join("config.toml"), config.to_toml()?.as_bytes())?;
    run_online(config, out_dir, options, None)
}

/// Continues the online run in `run_dir` from its newest resume point that reads back whole,
/// to its configured number of steps, or to `steps` in all when that is more: then a finished
/// run is extended too. The logs are cut back to the resume point first, so the run ends as one
/// trained for its (new) number of steps from the start: nothing in the loop depends on the
/// total but where it stops. Returns the summary and the resume points skipped as unreadable
/// (newest first).
pub fn resume_online(
    run_dir: &Path,
    steps: Option<u64>,
    options: &TrainOptions,
) -> Result<(OnlineSummary, Vec<PathBuf>), RunError> {
    let config_path = run_dir.join("config.toml");
    let text = fs::read_to_string(&config_path).map_err(|e| RunError::io(&config_path, e))?;
    let mut config: OnlineConfig = toml::from_str(&text)
        .map_err(|e| RunError::Config(format!("{}: {e}", config_path.display())))?;
    config.validate()?;
    let configured = config.steps;
    let extended = match steps {
        Some(steps) if steps < configured => {
            return Err(RunError::Config(format!(
                "--steps {steps} is fewer than the {configured} steps the run is configured \
                 for; --resume --steps extends a run, it does not shorten one"
            )));
        }
        Some(steps) => steps > configured,
        None => false,
    };
    if !extended && run_dir.join("summary.json").exists() {
        return Err(RunError::Config(format!(
            "{} has finished (it has a summary.json); there is nothing to resume (--steps N \
             with more than its {configured} steps extends it)",
            run_dir.display()
        )));
    }
    let _lock = RunLock::acquire(run_dir)?;
    let (point, skipped) = resume_point::newest(&run_dir.join(RESUME_DIR))?;
    if let Some(steps) = steps.filter(|_| extended) {
        config.steps = steps;
        config.validate()?;
        run_dir::record_extension(run_dir, &config.to_toml()?)?;
    }
    let summary = run_online(&config, run_dir, options, Some(point))?;
    Ok((summary, skipped))
}

/// The loop's state besides the algorithm and the replay buffer, as a resume point keeps it.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct LoopState {
    /// The last environment step completed.
    step: u64,
    action_rng: Rng,
    batch_rng: Rng,
    noise_rng: Rng,
    /// The environment runner's reset generator and the seed of the episode about to start.
    resets: Rng,
    episode_seed: u64,
    runner_steps: u64,
    episodes: u64,
    updates: u64,
    eval_seconds: f64,
    /// Wall-clock seconds of the run up to this point.
    seconds: f64,
    recent_returns: Vec<f64>,
    pending_returns: Vec<f64>,
    return_checkpoints: Vec<ReturnCheckpoint>,
    last_checkpoint: PathBuf,
    final_eval: Option<EvalResult>,
    window: Vec<WindowSum>,
}

fn run_online(
    config: &OnlineConfig,
    out_dir: &Path,
    options: &TrainOptions,
    resume_from: Option<ResumePoint<LoopState>>,
) -> Result<OnlineSummary, RunError> {
    let started = Instant::now();
    let env = envs::make_env(&config.env)?;
    let (obs_dim, act_dim) = (env.obs_dim(), env.act_dim());
    let train_config = config.train_config();
    let mut algorithm = build_algorithm(&train_config, obs_dim, act_dim, None, None)?;
    let normalizer = Normalizer::identity(obs_dim);
    let mut batch = Batch::new(config.batch_size, obs_dim, act_dim);
    let mut action = vec![0.0; act_dim];
    let saver = Saver {
        config,
        train_config: &train_config,
        normalizer: &normalizer,
        checkpoints: out_dir.join("checkpoints"),
        obs_dim,
        act_dim,
    };

    let (mut runner, mut buffer, mut state, mut log) = match resume_from {
        None => {
            let runner = EnvRunner::new(env, config.seed);
            let buffer = runner.new_buffer(config.replay_capacity)?;
            let (resets, episode_seed) = runner.reset_state();
            let state = LoopState {
                step: 0,
                action_rng: rng::stream(config.seed, STREAM_ACTIONS),
                batch_rng: rng::stream(config.seed, STREAM_BATCHES),
                noise_rng: rng::stream(config.seed, STREAM_NOISE),
                resets,
                episode_seed,
                runner_steps: 0,
                episodes: 0,
                updates: 0,
                eval_seconds: 0.0,
                seconds: 0.0,
                recent_returns: Vec::new(),
                pending_returns: config.checkpoint_returns.clone(),
                return_checkpoints: Vec::new(),
                last_checkpoint: PathBuf::new(),
                final_eval: None,
                window: Vec::new(),
            };
            (runner, buffer, state, MetricsLog::create(out_dir)?)
        }
        Some(point) => {
            point
                .checkpoint
                .restore_into(algorithm.as_mut(), &point.checkpoint_path)?;
            let state = point.state;
            let runner = EnvRunner::restore(
                env,
                state.resets.clone(),
                state.episode_seed,
                state.runner_steps,
            );
            let fresh = runner.new_buffer(config.replay_capacity)?;
            if !point.buffer.same_columns(&fresh) {
                return Err(RunError::Checkpoint {
                    path: point.checkpoint_path.clone(),
                    reason: format!(
                        "its replay buffer holds other columns (simulator state, dimensions) \
                         than {} gives now; it was written by another version of peerrl",
                        config.env
                    ),
                });
            }
            let log = MetricsLog::reopen(out_dir, state.step)?;
            (runner, point.buffer, state, log)
        }
    };
    let seconds_before = state.seconds;
    let mut window = MetricWindow::from_sums(&state.window);
    let mut recent_returns: VecDeque<f64> = state.recent_returns.iter().copied().collect();

    for step in state.step + 1..=config.steps {
        if step <= config.warmup_steps {
            action.fill_with(|| state.action_rng.random_range(-1.0..=1.0));
        } else {
            algorithm.explore(runner.observation(), 1, &mut state.action_rng, &mut action);
        }
        let episode_ended = runner.step(&action, &mut buffer)?;
        if let Some(end) = episode_ended {
            state.episodes += 1;
            if recent_returns.len() == RETURN_WINDOW {
                recent_returns.pop_front();
            }
            recent_returns.push_back(end.episode_return);
        }

        if step > config.warmup_steps {
            for _ in 0..config.updates_per_step {
                buffer.sample_into(&mut state.batch_rng, &mut batch);
                window.add(&algorithm.update(&batch, &mut state.noise_rng)?);
                state.updates += 1;
            }
        }
        options.progress.report(&Progress::Step {
            step,
            total: config.steps,
        });

        if (step % config.log_every == 0 || step == config.steps) && !window.is_empty() {
            let mean_return = if recent_returns.is_empty() {
                f64::NAN
            } else {
                recent_returns.iter().sum::<f64>() / recent_returns.len() as f64
            };
            let mut row = vec![
                ("step".to_string(), step as f64),
                ("updates".to_string(), state.updates as f64),
                ("episodes".to_string(), state.episodes as f64),
                ("train_return".to_string(), mean_return),
            ];
            row.extend(window.take_means(step)?);
            log.train(&row)?;
        }

        let mut evaluation = None;
        if step % config.eval_every == 0 || step == config.steps {
            let eval_started = Instant::now();
            let policy = algorithm.policy();
            let result = evaluate(
                policy.as_ref(),
                &normalizer,
                &config.env,
                config.eval_episodes,
                evaluation_seed(config.seed, step),
            )?;
            state.eval_seconds += eval_started.elapsed().as_secs_f64();
            log.eval(&result.log_row(step))?;
            options.progress.report(&Progress::Evaluation {
                step,
                total: config.steps,
                result: &result,
            });
            evaluation = Some(result.mean_return);
            state.final_eval = Some(result);
        }

        if let Some(mean_return) = evaluation {
            let (reached, pending): (Vec<f64>, Vec<f64>) = state
                .pending_returns
                .iter()
                .partition(|&&threshold| mean_return >= threshold);
            state.pending_returns = pending;
            for threshold in reached {
                let dir = saver.checkpoints.join(format!("return-{threshold}"));
                let path = saver.save(&dir, step, algorithm.as_ref(), &buffer)?;
                state.return_checkpoints.push(ReturnCheckpoint {
                    threshold,
                    step,
                    mean_return,
                    checkpoint: path,
                });
            }
        }
        if config.checkpoint_steps.contains(&step) || step == config.steps {
            state.last_checkpoint =
                saver.save(&saver.checkpoints, step, algorithm.as_ref(), &buffer)?;
        }

        // At the first episode start after each `resume_every` steps, and at the first after a
        // stop was asked for: the episode about to begin is a function of its reset seed, so
        // nothing of the environment needs saving.
        let due = config.resume_every > 0
            && step < config.steps
            && step / config.resume_every > state.step / config.resume_every;
        let stopping = step < config.steps && options.stop.is_requested();
        if (due || stopping) && episode_ended.is_some() {
            debug_assert!(runner.at_episode_start());
            (state.resets, state.episode_seed) = runner.reset_state();
            state.runner_steps = runner.steps();
            state.step = step;
            state.seconds = seconds_before + started.elapsed().as_secs_f64();
            state.recent_returns = recent_returns.iter().copied().collect();
            state.window = window.sums();
            let point = resume_point::save(
                &out_dir.join(RESUME_DIR),
                state.step,
                &state,
                algorithm.as_ref(),
                &saver.info(),
                &buffer,
            )?;
            if stopping {
                return Err(RunError::Stopped {
                    step,
                    checkpoint: point,
                });
            }
        }
    }

    let replay = match config.save_replay {
        SaveReplay::None => None,
        SaveReplay::End | SaveReplay::Checkpoints => {
            let path = out_dir.join("replay.hdf5");
            saver.write_replay(&buffer, &path)?;
            Some(path)
        }
    };
    let seconds = seconds_before + started.elapsed().as_secs_f64();
    let summary = OnlineSummary {
        algo: config.algo.as_str().to_string(),
        env: config.env.clone(),
        seed: config.seed,
        steps: config.steps,
        updates: state.updates,
        episodes: state.episodes,
        seconds,
        steps_per_second: config.steps as f64 / (seconds - state.eval_seconds).max(1e-12),
        final_eval: state.final_eval,
        checkpoint: state.last_checkpoint,
        return_checkpoints: state.return_checkpoints,
        replay,
    };
    let json = serde_json::to_vec_pretty(&summary).map_err(|e| RunError::Config(e.to_string()))?;
    checkpoint::write_atomically(&out_dir.join("summary.json"), &json)?;
    Ok(summary)
}

/// Writes checkpoints (and replay files beside them) in the run's format.
struct Saver<'a> {
    config: &'a OnlineConfig,
    train_config: &'a TrainConfig,
    normalizer: &'a Normalizer,
    checkpoints: PathBuf,
    obs_dim: usize,
    act_dim: usize,
}

impl Saver<'_> {
    /// What every checkpoint of the run records about it.
    fn info(&self) -> RunInfo<'_> {
        RunInfo {
            config: self.train_config,
            normalizer: self.normalizer,
            obs_dim: self.obs_dim,
            act_dim: self.act_dim,
            env: Some(&self.config.env),
        }
    }

    /// Saves `algorithm` at `step` into `dir`, and the replay buffer beside it when asked to.
    fn save(
        &self,
        dir: &Path,
        step: u64,
        algorithm: &dyn Algorithm,
        buffer: &ReplayBuffer,
    ) -> Result<PathBuf, RunError> {
        let sidecar = checkpoint::save(dir, step, algorithm, &self.info(), None)?;
        if self.config.save_replay == SaveReplay::Checkpoints {
            self.write_replay(buffer, &sidecar.with_extension("replay.hdf5"))?;
        }
        Ok(sidecar)
    }

    fn write_replay(&self, buffer: &ReplayBuffer, path: &Path) -> Result<(), RunError> {
        let config = self.config;
        let mut attributes = BTreeMap::new();
        attributes.insert("kind".to_string(), "replay".to_string());
        attributes.insert("algorithm".to_string(), config.algo.to_string());
        attributes.insert("seed".to_string(), config.seed.to_string());
        attributes.insert("env_steps".to_string(), buffer.total_pushed().to_string());
        attributes.insert(
            "peerrl_version".to_string(),
            env!("CARGO_PKG_VERSION").to_string(),
        );
        let metadata = D4rlMetadata {
            env_name: Some(config.env.clone()),
            source: format!(
                "peerrl online replay buffer: {} on {}, seed {}, after {} environment steps",
                config.algo,
                config.env,
                config.seed,
                buffer.total_pushed()
            ),
            attributes,
        };
        rollout::write_collected(&rollout::replay_dataset(buffer, metadata)?, path)
    }
}

/// Sums of the update metrics over one logging window.
#[derive(Default)]
pub(crate) struct MetricWindow {
    sums: Vec<(String, f64, u64)>,
}

impl MetricWindow {
    pub(crate) fn from_sums(sums: &[WindowSum]) -> Self {
        Self {
            sums: sums
                .iter()
                .map(|w| (w.name.clone(), w.sum, w.count))
                .collect(),
        }
    }

    pub(crate) fn sums(&self) -> Vec<WindowSum> {
        self.sums
            .iter()
            .map(|(name, sum, count)| WindowSum {
                name: name.clone(),
                sum: *sum,
                count: *count,
            })
            .collect()
    }

    pub(crate) fn add(&mut self, metrics: &crate::algos::Metrics) {
        for &(name, value) in metrics.values() {
            match self.sums.iter_mut().find(|(n, _, _)| n == name) {
                Some(entry) => {
                    entry.1 += value;
                    entry.2 += 1;
                }
                None => self.sums.push((name.to_string(), value, 1)),
            }
        }
    }

    fn is_empty(&self) -> bool {
        self.sums.is_empty()
    }

    /// The window's means, which it then forgets; a non-finite mean is a divergence at `step`.
    pub(crate) fn take_means(&mut self, step: u64) -> Result<Vec<(String, f64)>, RunError> {
        self.sums
            .drain(..)
            .map(|(name, sum, count)| {
                let mean = sum / count as f64;
                if mean.is_finite() {
                    Ok((name, mean))
                } else {
                    Err(RunError::Diverged {
                        step,
                        term: format!("`{name}`"),
                        value: mean,
                    })
                }
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small(seed: u64) -> OnlineConfig {
        OnlineConfig::resolve(&[
            "env=lineworld".to_string(),
            format!("seed={seed}"),
            "steps=700".to_string(),
            "warmup_steps=200".to_string(),
            "batch_size=32".to_string(),
            "eval_every=350".to_string(),
            "eval_episodes=2".to_string(),
            "log_every=100".to_string(),
            "sac_n.hidden=[8, 8]".to_string(),
        ])
        .expect("resolves")
    }

    #[test]
    fn same_seed_gives_the_same_run_and_another_seed_another() {
        let dir = tempfile::tempdir().unwrap();
        let quiet = TrainOptions::quiet();
        let runs = [(0, "a"), (0, "b"), (1, "c")].map(|(seed, name)| {
            let out = dir.path().join(name);
            let summary = train_online(&small(seed), &out, &quiet).expect("runs");
            let read = |file: &str| fs::read_to_string(out.join(file)).unwrap();
            (summary, read("train.csv"), read("eval.csv"))
        });
        assert_eq!(runs[0].1, runs[1].1, "train.csv");
        assert_eq!(runs[0].2, runs[1].2, "eval.csv");
        assert_eq!(runs[0].0.final_eval, runs[1].0.final_eval);
        assert_ne!(runs[0].1, runs[2].1, "another seed trains differently");
    }

    /// A finished run with its summary removed resumes from its newest resume point and must
    /// redo the rest exactly: the same logs, the same final weights, the same summary.
    fn resumes_bit_identically(config: &OnlineConfig) {
        let dir = tempfile::tempdir().unwrap();
        let quiet = TrainOptions::quiet();
        let (whole, cut) = (dir.path().join("whole"), dir.path().join("cut"));
        let expected = train_online(config, &whole, &quiet).unwrap();
        train_online(config, &cut, &quiet).unwrap();
        let points: Vec<_> = fs::read_dir(cut.join(RESUME_DIR)).unwrap().collect();
        assert_eq!(points.len(), 4, "one resume point, its four files");
        let point_step = {
            let (point, _) = resume_point::newest::<LoopState>(&cut.join(RESUME_DIR)).unwrap();
            point.state.step
        };
        assert!(point_step > 0 && point_step < config.steps);
        let mut resumed = None;
        resume_point::testing::assert_resume_redoes_the_run(
            &whole,
            &cut,
            &expected.checkpoint,
            || {
                let (summary, skipped) = resume_online(&cut, None, &quiet).unwrap();
                resumed = Some(summary);
                skipped
            },
        );
        let resumed = resumed.expect("resumed");
        assert_eq!(
            (resumed.updates, resumed.episodes, &resumed.final_eval),
            (expected.updates, expected.episodes, &expected.final_eval)
        );
    }

    #[test]
    fn a_resumed_run_is_the_uninterrupted_run() {
        let mut config = small(3);
        config.resume_every = 150;
        resumes_bit_identically(&config);
    }

    #[cfg(feature = "mujoco")]
    #[test]
    fn a_resumed_mujoco_run_is_the_uninterrupted_run() {
        let config = OnlineConfig::resolve(&[
            "env=\"Hopper-v5\"".to_string(),
            "steps=1200".to_string(),
            "warmup_steps=300".to_string(),
            "batch_size=32".to_string(),
            "eval_every=600".to_string(),
            "eval_episodes=1".to_string(),
            "log_every=100".to_string(),
            "resume_every=400".to_string(),
            "sac_n.hidden=[16, 16]".to_string(),
        ])
        .unwrap();
        resumes_bit_identically(&config);
    }

    #[test]
    fn a_stop_waits_for_the_episode_end_and_resumes_to_the_uninterrupted_run() {
        use crate::run::train::testing::stopping_after;
        let dir = tempfile::tempdir().unwrap();
        let (whole, stopped) = (dir.path().join("whole"), dir.path().join("stopped"));
        let mut config = small(4);
        config.resume_every = 0;
        let expected = train_online(&config, &whole, &TrainOptions::quiet()).unwrap();

        let error = train_online(&config, &stopped, &stopping_after(250)).unwrap_err();
        let RunError::Stopped { step, checkpoint } = error else {
            panic!("not stopped: {error}");
        };
        let (point, _) = resume_point::newest::<LoopState>(&stopped.join(RESUME_DIR)).unwrap();
        assert_eq!(point.state.step, step);
        assert!(
            (250..700).contains(&step),
            "at the first episode start from step 250 on, not {step}"
        );
        assert!(
            point.state.episodes >= 1,
            "lineworld episodes end within 200 steps"
        );
        assert_eq!(
            checkpoint,
            stopped
                .join(RESUME_DIR)
                .join(format!("step_{step:09}.json"))
        );
        assert!(!stopped.join(super::super::run_dir::LOCK_FILE).exists());

        // A fresh start in the stopped run's directory, which holds a resume point and no
        // checkpoint yet, would overwrite its logs: it is refused.
        let message = train_online(&config, &stopped, &TrainOptions::quiet())
            .unwrap_err()
            .to_string();
        assert!(message.contains("--resume"), "{message}");
        assert!(checkpoint.exists());

        let (resumed, skipped) = resume_online(&stopped, None, &TrainOptions::quiet()).unwrap();
        assert!(skipped.is_empty());
        assert_eq!(
            (resumed.updates, resumed.episodes, &resumed.final_eval),
            (expected.updates, expected.episodes, &expected.final_eval)
        );
        for file in [
            "train.csv",
            "eval.csv",
            "checkpoints/step_000000700.safetensors",
        ] {
            let read = |d: &Path| fs::read(d.join(file)).unwrap();
            assert_eq!(read(&stopped), read(&whole), "{file}");
        }
    }

    #[test]
    fn a_finished_run_extended_by_steps_is_the_longer_run() {
        let dir = tempfile::tempdir().unwrap();
        let quiet = TrainOptions::quiet();
        let (short, long) = (dir.path().join("short"), dir.path().join("long"));
        let mut config = small(5);
        config.resume_every = 150;
        // 650 is no multiple of eval_every: the short run's last evaluation is one the longer
        // run never makes, and must not survive the extension.
        config.steps = 650;
        train_online(&config, &short, &quiet).unwrap();
        config.steps = 1050;
        let expected = train_online(&config, &long, &quiet).unwrap();

        let message = resume_online(&short, Some(600), &quiet)
            .unwrap_err()
            .to_string();
        assert!(message.contains("fewer than the 650 steps"), "{message}");
        let (extended, skipped) = resume_online(&short, Some(1050), &quiet).unwrap();
        assert!(skipped.is_empty());
        assert_eq!(
            (extended.updates, extended.episodes, &extended.final_eval),
            (expected.updates, expected.episodes, &expected.final_eval)
        );
        let resolved: OnlineConfig =
            toml::from_str(&fs::read_to_string(short.join("config.toml")).unwrap()).unwrap();
        assert_eq!(resolved.steps, 1050);
        for file in [
            "train.csv",
            "eval.csv",
            "replay.hdf5",
            "checkpoints/step_000001050.safetensors",
        ] {
            let read = |d: &Path| fs::read(d.join(file)).unwrap();
            assert_eq!(read(&short), read(&long), "{file}");
        }
        use crate::run::tensorboard::testing::{assert_tensorboard_holds_the_csvs, read_scalars};
        assert_tensorboard_holds_the_csvs(&short);
        assert_eq!(
            read_scalars(&short),
            read_scalars(&long),
            "no TensorBoard value of step 650 survives"
        );
        let message = resume_online(&short, Some(1050), &quiet)
            .unwrap_err()
            .to_string();
        assert!(message.contains("has finished"), "{message}");
    }

    #[test]
    fn resuming_needs_an_unfinished_run_with_a_resume_point() {
        let dir = tempfile::tempdir().unwrap();
        let quiet = TrainOptions::quiet();
        let mut config = small(0);
        config.resume_every = 0;
        train_online(&config, dir.path(), &quiet).unwrap();
        let message = resume_online(dir.path(), None, &quiet)
            .err()
            .unwrap()
            .to_string();
        assert!(message.contains("has finished"), "{message}");
        fs::remove_file(dir.path().join("summary.json")).unwrap();
        let message = resume_online(dir.path(), None, &quiet)
            .err()
            .unwrap()
            .to_string();
        assert!(
            message.contains(&dir.path().join(RESUME_DIR).display().to_string()),
            "{message}"
        );
    }

    #[test]
    fn updates_start_after_warm_up_and_logs_follow_them() {
        let dir = tempfile::tempdir().unwrap();
        let mut config = small(0);
        config.updates_per_step = 2;
        config.save_replay = SaveReplay::None;
        let summary = train_online(&config, dir.path(), &TrainOptions::default()).unwrap();
        assert_eq!(summary.updates, 2 * (700 - 200));
        assert!(summary.replay.is_none() && !dir.path().join("replay.hdf5").exists());
        let (columns, rows) =
            super::super::run_dir::read_csv(&dir.path().join("train.csv")).unwrap();
        assert_eq!(
            &columns[..4],
            ["step", "updates", "episodes", "train_return"]
        );
        assert!(columns.iter().any(|c| c == "critic_loss"), "{columns:?}");
        let steps: Vec<f64> = rows.iter().map(|r| r[0]).collect();
        assert_eq!(steps, vec![300.0, 400.0, 500.0, 600.0, 700.0]);
        assert_eq!(rows[0][1], 200.0, "100 steps of 2 updates");
        assert!(rows[0][2] >= 1.0, "the 200-step warm-up episode ended");
    }

    #[test]
    fn replay_file_holds_every_step_in_order() {
        let dir = tempfile::tempdir().unwrap();
        let mut config = small(2);
        config.replay_capacity = 500;
        let summary = train_online(&config, dir.path(), &TrainOptions::default()).unwrap();
        let replay = crate::data::read_d4rl(&summary.replay.expect("saved")).unwrap();
        assert_eq!(replay.len(), 500, "the ring keeps the newest 500 of 700");
        for i in 1..replay.len() {
            let boundary = replay.terminals()[i - 1] || replay.timeouts()[i - 1];
            if !boundary {
                assert_eq!(
                    replay.observation(i),
                    replay.next_observation(i - 1),
                    "row {i}"
                );
            }
        }
        assert!(replay.timeouts()[499] || replay.terminals()[499]);
    }
}
