//! Offline-to-online fine-tuning (the paper's Appendix F.7, Table 10), following CORL's
//! protocol: an agent trained offline keeps training online, one update per environment step,
//! from a replay buffer that starts as the whole offline dataset, with every new transition
//! appended (nothing is evicted). The offline run's state normaliser and reward transform stay as
//! they were; the agent acts with its own exploration (`Algorithm::explore`) from the first
//! step, with no warm-up.
//!
//! PIC algorithms (EPIC, PIC-TD3, PIC-IQL) keep their constraint online. A new transition has no
//! peers in the offline peer index, so its candidate set is its own action followed by the
//! candidate set of the dataset state nearest to it (raw states, exact search): the peers of the
//! state it landed next to.
//!
//! Run directory: `finetune.toml` (these settings and the source checkpoint), `train.csv`,
//! `eval.csv` (step 0 is the offline agent, before any online step), `metrics.jsonl`, `tb/`,
//! `checkpoints/`, `resume/` (the newest resume point: the loop state, the agent and the online
//! transitions only, since the offline part of the buffer is the dataset again), `summary.json`
//! with the offline and the final evaluation.

use std::fs;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use super::RunError;
use super::checkpoint::{self, RunInfo, WindowSum, make_env_for_agent, write_atomically};
use super::config::{ONLINE_DATASET_PREFIX, build_algorithm};
use super::control::Progress;
use super::datasets;
use super::online::MetricWindow;
use super::resume_point::{self, RESUME_DIR, ResumePoint};
use super::rollout::{EvalResult, STREAM_ACTIONS, evaluate, evaluation_seed};
use super::run_dir::{self, MetricsLog, RunCommand, RunLock};
use super::train::{STREAM_BATCHES, STREAM_NOISE, TrainOptions, build_candidates};
use crate::data::{Batch, ReplayBuffer, Transition};
use crate::peers::NearestPoints;
use crate::rng::{self, Rng};

/// The settings of a fine-tuning run; the agent's own come from its checkpoint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FinetuneConfig {
    /// The environment [default: the one the checkpoint was trained for].
    pub env: Option<String>,
    /// Online environment steps (CORL: 1M), one update each.
    pub online_steps: u64,
    /// Evaluate every this many online steps (and at step 0 and the last).
    pub eval_every: u64,
    /// Episodes per evaluation.
    pub eval_episodes: usize,
    /// Average and log the update metrics every this many steps.
    pub log_every: u64,
    /// Write a checkpoint every this many steps (and after the last).
    pub checkpoint_every: u64,
    /// Keep a resume point at the first episode start after every this many steps, 0 for none
    /// (a run resumes bit for bit from its newest: `peerrl finetune --resume`).
    pub resume_every: u64,
    /// Mini-batch size [default: the offline run's].
    pub batch_size: Option<usize>,
    /// Seed of the online phase's draws [default: the offline run's].
    pub seed: Option<u64>,
}

impl Default for FinetuneConfig {
    fn default() -> Self {
        Self {
            env: None,
            online_steps: 1_000_000,
            eval_every: 5_000,
            eval_episodes: 10,
            log_every: 1_000,
            checkpoint_every: 50_000,
            resume_every: 50_000,
            batch_size: None,
            seed: None,
        }
    }
}

/// What a fine-tuning run returns (also written to `summary.json`).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FinetuneSummary {
    /// The algorithm.
    pub algo: String,
    /// The environment.
    pub env: String,
    /// The checkpoint fine-tuned.
    pub source: PathBuf,
    /// Its offline gradient steps.
    pub offline_steps: u64,
    /// Online environment steps done.
    pub online_steps: u64,
    /// The offline agent's evaluation, before any online step.
    pub offline_eval: EvalResult,
    /// The last evaluation.
    pub final_eval: EvalResult,
    /// Wall-clock seconds of the run.
    pub seconds: f64,
    /// The last checkpoint written.
    pub checkpoint: PathBuf,
}

/// Fine-tunes the agent of `source` (a sidecar or a run directory's newest checkpoint) online.
pub fn finetune(
    source: &Path,
    config: &FinetuneConfig,
    out_dir: &Path,
    options: &TrainOptions,
) -> Result<FinetuneSummary, RunError> {
    config.validate()?;
    if out_dir.join(SETTINGS_FILE).exists() {
        return Err(RunError::Config(format!(
            "{} already holds a fine-tuning run; give another directory rather than overwrite it \
             (or resume it)",
            out_dir.display()
        )));
    }
    run_dir::refuse_foreign_run_dir(out_dir, RunCommand::Finetune)?;
    run_finetune(source, config, out_dir, options, None)
}

/// Continues the fine-tuning run in `run_dir` from its newest resume point that reads back
/// whole, to its configured steps; the logs are cut back to that point first. Returns the
/// summary and the resume points skipped as unreadable (newest first).
pub fn resume_finetune(
    run_dir: &Path,
    options: &TrainOptions,
) -> Result<(FinetuneSummary, Vec<PathBuf>), RunError> {
    let settings_path = run_dir.join(SETTINGS_FILE);
    let text = fs::read_to_string(&settings_path).map_err(|e| RunError::io(&settings_path, e))?;
    let record: FinetuneRecord = toml::from_str(&text)
        .map_err(|e| RunError::Config(format!("{}: {e}", settings_path.display())))?;
    record.finetune.validate()?;
    if run_dir.join("summary.json").exists() {
        return Err(RunError::Config(format!(
            "{} has finished (it has a summary.json); there is nothing to resume",
            run_dir.display()
        )));
    }
    let _lock = RunLock::acquire(run_dir)?;
    let (point, skipped) = resume_point::newest(&run_dir.join(RESUME_DIR))?;
    let summary = run_finetune(
        &record.source,
        &record.finetune,
        run_dir,
        options,
        Some(point),
    )?;
    Ok((summary, skipped))
}

impl FinetuneConfig {
    fn validate(&self) -> Result<(), RunError> {
        if self.online_steps == 0
            || self.eval_every == 0
            || self.eval_episodes == 0
            || self.log_every == 0
        {
            return Err(RunError::Config(
                "online_steps, eval_every, eval_episodes and log_every must be at least 1"
                    .to_string(),
            ));
        }
        Ok(())
    }
}

/// The file of a fine-tuning run that records its settings and source.
const SETTINGS_FILE: &str = "finetune.toml";

/// The loop's state besides the algorithm and the online transitions, as a resume point keeps
/// it; the buffer's offline part is the dataset again.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct LoopState {
    /// The last online step completed.
    step: u64,
    action_rng: Rng,
    batch_rng: Rng,
    noise_rng: Rng,
    episodes: u64,
    /// Wall-clock seconds of the run up to this point.
    seconds: f64,
    /// Returns of the episodes finished since the last `train.csv` row.
    recent_returns: Vec<f64>,
    window: Vec<WindowSum>,
    offline_eval: EvalResult,
    final_eval: EvalResult,
    last_checkpoint: PathBuf,
    /// The dataset row each online row's PIC candidates come from (empty without PIC).
    online_anchors: Vec<u32>,
}

fn run_finetune(
    source: &Path,
    config: &FinetuneConfig,
    out_dir: &Path,
    options: &TrainOptions,
    resume_from: Option<ResumePoint<LoopState>>,
) -> Result<FinetuneSummary, RunError> {
    let started = Instant::now();
    let (source, checkpoint) = checkpoint::load(source)?;
    let sidecar = &checkpoint.sidecar;
    if sidecar.config.dataset.starts_with(ONLINE_DATASET_PREFIX) {
        return Err(RunError::Checkpoint {
            path: source.clone(),
            reason: "is an online run's checkpoint; fine-tuning starts from an agent \
                     `peerrl train` made on a dataset"
                .to_string(),
        });
    }
    let mut train_config = sidecar.config.clone();
    if let Some(batch_size) = config.batch_size {
        train_config.batch_size = batch_size;
    }
    let seed = config.seed.unwrap_or(train_config.seed);
    let env_name = config
        .env
        .clone()
        .or_else(|| sidecar.env.clone())
        .ok_or_else(|| {
            RunError::Config(format!(
                "{} names no environment; pass --env",
                source.display()
            ))
        })?;
    let mut env = make_env_for_agent(&source, sidecar, &env_name)?;
    let (obs_dim, act_dim) = (sidecar.obs_dim, sidecar.act_dim);

    let dataset = datasets::load_with(
        &train_config.dataset,
        train_config.seed,
        train_config.episode_ends,
    )?
    .dataset;
    let normalizer = sidecar.normalizer.clone();
    let candidates = if train_config.algo.uses_peers() {
        Some(Arc::new(build_candidates(
            &dataset,
            &train_config,
            options,
        )?))
    } else {
        None
    };
    let anchors = match &candidates {
        Some(_) => Some(NearestPoints::build(dataset.observations(), obs_dim)?),
        None => None,
    };
    let offline_rows = dataset.len();
    let reward_normalizer = train_config.reward_normalization.fit(&dataset)?;
    let train_data = dataset
        .with_normalized_observations(&normalizer)
        .with_normalized_rewards(&reward_normalizer)
        .with_transformed_rewards(train_config.reward_scale, train_config.reward_shift);
    let mut algorithm = build_algorithm(
        &train_config,
        obs_dim,
        act_dim,
        candidates.clone(),
        Some(&train_data),
    )?;

    let capacity = offline_rows + config.online_steps as usize;
    let mut buffer = ReplayBuffer::new(obs_dim, act_dim, capacity)?;
    for i in 0..offline_rows {
        buffer.push(&Transition {
            observation: train_data.observation(i),
            action: train_data.action(i),
            reward: train_data.rewards()[i],
            next_observation: train_data.next_observation(i),
            terminal: train_data.terminals()[i],
            timeout: train_data.timeouts()[i],
            physics: None,
        });
    }
    drop(train_data);

    let info = RunInfo {
        config: &train_config,
        normalizer: &normalizer,
        obs_dim,
        act_dim,
        env: Some(&env_name),
    };
    let evaluate_now = |algorithm: &dyn crate::algos::Algorithm, step: u64| {
        let policy = algorithm.policy();
        evaluate(
            policy.as_ref(),
            &normalizer,
            &env_name,
            config.eval_episodes,
            evaluation_seed(seed, step),
        )
    };
    // A resumed run's lock is taken by `resume_finetune`; a new one's once its directory exists.
    let (mut state, mut log, _lock) = match resume_from {
        None => {
            checkpoint.restore_into(algorithm.as_mut(), &source)?;
            fs::create_dir_all(out_dir).map_err(|e| RunError::io(out_dir, e))?;
            let lock = RunLock::acquire(out_dir)?;
            let settings = toml::to_string(&FinetuneRecord {
                source: source.clone(),
                finetune: config.clone(),
            })
            .map_err(|e| RunError::Config(e.to_string()))?;
            write_atomically(&out_dir.join(SETTINGS_FILE), settings.as_bytes())?;
            let mut log = MetricsLog::create(out_dir)?;
            let offline_eval = evaluate_now(algorithm.as_ref(), 0)?;
            log.eval(&offline_eval.log_row(0))?;
            options.progress.report(&Progress::Evaluation {
                step: 0,
                total: config.online_steps,
                result: &offline_eval,
            });
            let state = LoopState {
                step: 0,
                action_rng: rng::stream(seed, STREAM_ACTIONS),
                batch_rng: rng::stream(seed, STREAM_BATCHES),
                noise_rng: rng::stream(seed, STREAM_NOISE),
                episodes: 0,
                seconds: 0.0,
                recent_returns: Vec::new(),
                window: Vec::new(),
                final_eval: offline_eval.clone(),
                offline_eval,
                last_checkpoint: PathBuf::new(),
                online_anchors: Vec::new(),
            };
            (state, log, Some(lock))
        }
        Some(point) => {
            point
                .checkpoint
                .restore_into(algorithm.as_mut(), &point.checkpoint_path)?;
            let state = point.state;
            let (online, _) = point.buffer.to_parts();
            let bad = |reason: String| RunError::Checkpoint {
                path: point.checkpoint_path.clone(),
                reason,
            };
            if (online.obs_dim, online.act_dim) != (obs_dim, act_dim)
                || online.len() as u64 != state.step
            {
                return Err(bad(format!(
                    "its buffer holds {} online rows of {}-dimensional states and \
                     {}-dimensional actions, not {} of {obs_dim} and {act_dim}",
                    online.len(),
                    online.obs_dim,
                    online.act_dim,
                    state.step
                )));
            }
            if let Some(candidates) = &candidates {
                if state.online_anchors.len() != online.len()
                    || state
                        .online_anchors
                        .iter()
                        .any(|&a| a as usize >= offline_rows)
                {
                    return Err(bad(format!(
                        "its {} PIC anchors do not match its {} online rows of a {offline_rows}-row \
                         dataset",
                        state.online_anchors.len(),
                        online.len()
                    )));
                }
                for (i, &anchor) in state.online_anchors.iter().enumerate() {
                    candidates.push_online(online.action(i), anchor as usize);
                }
            }
            for i in 0..online.len() {
                buffer.push(&Transition {
                    observation: online.observation(i),
                    action: online.action(i),
                    reward: online.rewards[i],
                    next_observation: online.next_observation(i),
                    terminal: online.terminals[i],
                    timeout: online.timeouts[i],
                    physics: None,
                });
            }
            let log = MetricsLog::reopen(out_dir, state.step)?;
            (state, log, None)
        }
    };

    let checkpoints = out_dir.join("checkpoints");
    let seconds_before = state.seconds;
    let mut window = MetricWindow::from_sums(&state.window);
    let mut recent_returns = std::mem::take(&mut state.recent_returns);
    // A run starts, and resumes, at an episode start: the episode is a function of its seed.
    let mut observation = env.reset(seed.wrapping_add(state.episodes));
    let mut normalized = vec![0.0; obs_dim];
    let mut next_normalized = vec![0.0; obs_dim];
    let mut action = vec![0.0; act_dim];
    let mut batch = Batch::new(train_config.batch_size, obs_dim, act_dim);
    let mut episode_return = 0.0;
    for step in state.step + 1..=config.online_steps {
        normalizer.normalize(&observation, &mut normalized);
        algorithm.explore(&normalized, 1, &mut state.action_rng, &mut action);
        let outcome = env.step(&action);
        episode_return += f64::from(outcome.reward);
        normalizer.normalize(&outcome.observation, &mut next_normalized);
        buffer.push(&Transition {
            observation: &normalized,
            action: &action,
            reward: train_config.reward_scale * reward_normalizer.apply(outcome.reward)
                + train_config.reward_shift,
            next_observation: &next_normalized,
            terminal: outcome.terminated,
            timeout: outcome.truncated && !outcome.terminated,
            physics: None,
        });
        if let (Some(candidates), Some(anchors)) = (&candidates, &anchors) {
            candidates.push_online(&action, anchors.nearest(&observation).row);
        }
        let episode_ended = outcome.terminated || outcome.truncated;
        if episode_ended {
            state.episodes += 1;
            recent_returns.push(episode_return);
            episode_return = 0.0;
            observation = env.reset(seed.wrapping_add(state.episodes));
        } else {
            observation = outcome.observation;
        }

        buffer.sample_into(&mut state.batch_rng, &mut batch);
        window.add(&algorithm.update(&batch, &mut state.noise_rng)?);
        options.progress.report(&Progress::Step {
            step,
            total: config.online_steps,
        });

        if step % config.log_every == 0 || step == config.online_steps {
            let train_return = if recent_returns.is_empty() {
                f64::NAN
            } else {
                recent_returns.iter().sum::<f64>() / recent_returns.len() as f64
            };
            recent_returns.clear();
            let mut row = vec![
                ("step".to_string(), step as f64),
                ("episodes".to_string(), state.episodes as f64),
                ("train_return".to_string(), train_return),
            ];
            row.extend(window.take_means(step)?);
            log.train(&row)?;
        }
        if step % config.eval_every == 0 || step == config.online_steps {
            state.final_eval = evaluate_now(algorithm.as_ref(), step)?;
            log.eval(&state.final_eval.log_row(step))?;
            options.progress.report(&Progress::Evaluation {
                step,
                total: config.online_steps,
                result: &state.final_eval,
            });
        }
        if (config.checkpoint_every > 0 && step % config.checkpoint_every == 0)
            || step == config.online_steps
        {
            state.last_checkpoint =
                checkpoint::save(&checkpoints, step, algorithm.as_ref(), &info, None)?;
        }

        let due = config.resume_every > 0
            && step < config.online_steps
            && step / config.resume_every > state.step / config.resume_every;
        // A stop waits for the episode's end too: a run resumes only from an episode start.
        let stopping = step < config.online_steps && options.stop.is_requested();
        if (due || stopping) && episode_ended {
            state.step = step;
            state.seconds = seconds_before + started.elapsed().as_secs_f64();
            state.recent_returns.clone_from(&recent_returns);
            state.window = window.sums();
            state.online_anchors = candidates
                .as_ref()
                .map(|c| c.online_anchors())
                .unwrap_or_default();
            let point = resume_point::save(
                &out_dir.join(RESUME_DIR),
                step,
                &state,
                algorithm.as_ref(),
                &info,
                &buffer.newest(step as usize),
            )?;
            if stopping {
                return Err(RunError::Stopped {
                    step,
                    checkpoint: point,
                });
            }
        }
    }

    let summary = FinetuneSummary {
        algo: train_config.algo.to_string(),
        env: env_name,
        source,
        offline_steps: sidecar.step,
        online_steps: config.online_steps,
        offline_eval: state.offline_eval,
        final_eval: state.final_eval,
        seconds: seconds_before + started.elapsed().as_secs_f64(),
        checkpoint: state.last_checkpoint,
    };
    let json = serde_json::to_string_pretty(&summary)
        .map_err(|e| RunError::Config(format!("summary: {e}")))?;
    write_atomically(&out_dir.join("summary.json"), json.as_bytes())?;
    Ok(summary)
}

/// What `finetune.toml` records.
#[derive(Serialize, Deserialize)]
struct FinetuneRecord {
    source: PathBuf,
    finetune: FinetuneConfig,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run::TrainConfig;
    use crate::run::train::train;

    fn offline(dir: &Path, algo: &str) -> PathBuf {
        let config = TrainConfig::resolve(
            None,
            &[
                format!("algo=\"{algo}\""),
                "dataset=\"lineworld-easy\"".to_string(),
                "steps=200".to_string(),
                "batch_size=32".to_string(),
                "eval_every=200".to_string(),
                "eval_episodes=1".to_string(),
                "td3.hidden=[16,16]".to_string(),
                "iql.hidden=[16,16]".to_string(),
                "sac_n.hidden=[16,16]".to_string(),
                "sac_n.num_critics=3".to_string(),
            ],
        )
        .unwrap();
        let run = dir.join(algo);
        train(&config, &run, &TrainOptions::quiet()).unwrap();
        run
    }

    fn settings() -> FinetuneConfig {
        FinetuneConfig {
            online_steps: 150,
            eval_every: 100,
            eval_episodes: 1,
            log_every: 50,
            checkpoint_every: 0,
            ..FinetuneConfig::default()
        }
    }

    #[test]
    fn finetuning_continues_from_the_offline_agent_and_logs_offline_then_online() {
        let dir = tempfile::tempdir().unwrap();
        for algo in ["td3-bc", "iql", "epic"] {
            let run = offline(dir.path(), algo);
            let out = dir.path().join(format!("{algo}-online"));
            let summary = finetune(&run, &settings(), &out, &TrainOptions::default()).unwrap();
            assert_eq!(
                (summary.offline_steps, summary.online_steps),
                (200, 150),
                "{algo}"
            );
            let offline_summary: crate::run::train::TrainSummary =
                serde_json::from_slice(&fs::read(run.join("summary.json")).unwrap()).unwrap();
            let offline_eval = offline_summary.final_eval.unwrap();
            assert_eq!(
                summary.offline_eval.returns.len(),
                1,
                "{algo}: the step-0 evaluation is the offline agent's"
            );
            let (_, rows) = crate::run::run_dir::read_csv(&out.join("eval.csv")).unwrap();
            assert_eq!(
                rows.iter().map(|r| r[0] as u64).collect::<Vec<_>>(),
                [0, 100, 150],
                "{algo}"
            );
            assert!(offline_eval.mean_return.is_finite());
            let (columns, train_rows) =
                crate::run::run_dir::read_csv(&out.join("train.csv")).unwrap();
            assert_eq!(train_rows.len(), 3, "{algo}: logged at 50, 100, 150");
            if algo == "epic" {
                assert!(columns.iter().any(|c| c == "pic_loss"), "{columns:?}");
            }
            let reloaded = crate::run::checkpoint::load_agent(&summary.checkpoint).unwrap();
            assert_eq!(reloaded.sidecar.step, 150);
        }
    }

    /// A finished fine-tune with its summary and last weights removed must resume from its
    /// resume point and redo the rest exactly, PIC's online candidates included.
    #[test]
    fn a_resumed_finetune_is_the_uninterrupted_one() {
        let dir = tempfile::tempdir().unwrap();
        let quiet = TrainOptions::quiet();
        let config = FinetuneConfig {
            online_steps: 600,
            eval_every: 200,
            resume_every: 150,
            ..settings()
        };
        for algo in ["td3-bc", "epic"] {
            let run = offline(dir.path(), algo);
            let (whole, cut) = (
                dir.path().join(format!("{algo}-whole")),
                dir.path().join(format!("{algo}-cut")),
            );
            let expected = finetune(&run, &config, &whole, &quiet).unwrap();
            finetune(&run, &config, &cut, &quiet).unwrap();
            let (point, _) = resume_point::newest::<LoopState>(&cut.join(RESUME_DIR)).unwrap();
            assert!(
                point.state.step >= 150 && point.state.step < 600,
                "{algo}: resume point at {}",
                point.state.step
            );
            assert_eq!(
                point.buffer.len() as u64,
                point.state.step,
                "online rows only"
            );
            if algo == "epic" {
                assert_eq!(point.state.online_anchors.len() as u64, point.state.step);
            }
            let mut resumed = None;
            resume_point::testing::assert_resume_redoes_the_run(
                &whole,
                &cut,
                &expected.checkpoint,
                || {
                    let (summary, skipped) = resume_finetune(&cut, &quiet).unwrap();
                    resumed = Some(summary);
                    skipped
                },
            );
            let resumed = resumed.expect("resumed");
            assert_eq!(resumed.final_eval, expected.final_eval, "{algo}");
            assert_eq!(resumed.offline_eval, expected.offline_eval, "{algo}");
            let again = resume_finetune(&cut, &quiet).unwrap_err().to_string();
            assert!(again.contains("has finished"), "{again}");
        }
    }

    #[test]
    fn a_stopped_finetune_resumes_from_the_episode_end_to_the_uninterrupted_one() {
        use crate::run::train::testing::stopping_after;
        let dir = tempfile::tempdir().unwrap();
        let run = offline(dir.path(), "epic");
        let config = FinetuneConfig {
            online_steps: 500,
            resume_every: 0,
            ..settings()
        };
        let (whole, stopped) = (dir.path().join("whole"), dir.path().join("stopped"));
        let expected = finetune(&run, &config, &whole, &TrainOptions::quiet()).unwrap();
        let error = finetune(&run, &config, &stopped, &stopping_after(120)).unwrap_err();
        let RunError::Stopped { step, .. } = error else {
            panic!("not stopped: {error}");
        };
        assert!((120..500).contains(&step), "stopped at {step}");
        assert!(!stopped.join(super::super::run_dir::LOCK_FILE).exists());
        let (point, _) = resume_point::newest::<LoopState>(&stopped.join(RESUME_DIR)).unwrap();
        assert_eq!(point.state.step, step);
        assert_eq!(point.state.online_anchors.len() as u64, step);

        let (resumed, _) = resume_finetune(&stopped, &TrainOptions::quiet()).unwrap();
        assert_eq!(resumed.final_eval, expected.final_eval);
        for file in [
            "train.csv",
            "eval.csv",
            "checkpoints/step_000000500.safetensors",
        ] {
            let read = |d: &Path| fs::read(d.join(file)).unwrap();
            assert_eq!(read(&stopped), read(&whole), "{file}");
        }
    }

    #[test]
    fn resuming_needs_a_resume_point() {
        let dir = tempfile::tempdir().unwrap();
        let run = offline(dir.path(), "td3-bc");
        let out = dir.path().join("online");
        finetune(&run, &settings(), &out, &TrainOptions::default()).unwrap();
        fs::remove_file(out.join("summary.json")).unwrap();
        let message = resume_finetune(&out, &TrainOptions::default())
            .unwrap_err()
            .to_string();
        assert!(message.contains("no resume point was written"), "{message}");
        let missing = resume_finetune(&dir.path().join("nothing"), &TrainOptions::default())
            .unwrap_err()
            .to_string();
        assert!(missing.contains("finetune.toml"), "{missing}");
    }

    #[test]
    fn an_online_run_or_a_bad_setting_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let run = offline(dir.path(), "td3-bc");
        let zero = FinetuneConfig {
            online_steps: 0,
            ..settings()
        };
        let error = finetune(&run, &zero, &dir.path().join("x"), &TrainOptions::default());
        assert!(error.unwrap_err().to_string().contains("online_steps"));
        let done = dir.path().join("done");
        finetune(&run, &settings(), &done, &TrainOptions::default()).unwrap();
        let before = fs::read(done.join("summary.json")).unwrap();
        let again = finetune(&run, &settings(), &done, &TrainOptions::default()).unwrap_err();
        assert!(
            again
                .to_string()
                .contains("already holds a fine-tuning run"),
            "{again}"
        );
        assert_eq!(fs::read(done.join("summary.json")).unwrap(), before);
        let online = crate::run::OnlineConfig::resolve(&[
            "env=\"lineworld\"".to_string(),
            "steps=60".to_string(),
            "warmup_steps=20".to_string(),
            "batch_size=16".to_string(),
            "eval_every=60".to_string(),
            "eval_episodes=1".to_string(),
            "td3.hidden=[8,8]".to_string(),
            "algo=\"td3\"".to_string(),
        ])
        .unwrap();
        let online_dir = dir.path().join("online");
        crate::run::online::train_online(&online, &online_dir, &TrainOptions::default()).unwrap();
        let refused = finetune(
            &online_dir,
            &settings(),
            &dir.path().join("y"),
            &TrainOptions::default(),
        )
        .unwrap_err()
        .to_string();
        assert!(
            refused.contains("is an online run's checkpoint"),
            "{refused}"
        );
    }
}
