//! The one offline training loop every algorithm runs in: sample → update → log → evaluate →
//! checkpoint.

use std::fs;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};

use crate::algos::bc::Bc;
use crate::algos::bear::Bear;
use crate::algos::cql::Cql;
use crate::algos::iql::Iql;
use crate::algos::pic::CandidateActions;
use crate::algos::prdc::Prdc;
use crate::algos::sac_n::SacN;
use crate::algos::td3_bc::Td3;
use crate::algos::{AlgoName, Algorithm};
use crate::data::{Batch, Dataset, Normalizer};
use crate::envs;
use crate::peers::{PeerConfig, PeerIndex};
use crate::rng;

use super::checkpoint::{self, RunInfo};
use super::datasets::{self, LoadedDataset};
use super::evaluate::{EvalResult, evaluate};
use super::metrics_log::MetricsLog;
use super::{RunError, TrainConfig};

/// Random streams of a run, all derived from its seed: network initialisation, batch sampling,
/// and the noise updates draw.
const STREAM_INIT: u64 = 0;
pub(crate) const STREAM_BATCHES: u64 = 1;
pub(crate) const STREAM_NOISE: u64 = 2;

/// How the loop reports while it runs.
#[derive(Clone, Copy, Debug, Default)]
pub struct TrainOptions {
    /// Draw progress bars on stderr (they hide themselves when stderr is not a terminal).
    pub progress: bool,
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
    /// Wall-clock seconds of the whole run.
    pub seconds: f64,
    /// Gradient steps per second, evaluation excluded.
    pub steps_per_second: f64,
    /// Seconds spent building the peer index, for PIC algorithms.
    pub peer_index_seconds: Option<f64>,
    /// Mean candidate-set size |A'| per state, for PIC algorithms.
    pub mean_candidates: Option<f64>,
    /// The last evaluation.
    pub final_eval: Option<EvalResult>,
    /// The last checkpoint written.
    pub checkpoint: PathBuf,
}

/// Builds the algorithm `config.algo` for the given dimensions with fresh weights. PIC
/// algorithms train with `candidates`, PRDC with the (normalised) training `dataset`; both are
/// `None` when the algorithm is only restored to act.
pub fn build_algorithm(
    config: &TrainConfig,
    obs_dim: usize,
    act_dim: usize,
    candidates: Option<Arc<CandidateActions>>,
    dataset: Option<&Dataset>,
) -> Result<Box<dyn Algorithm>, RunError> {
    let mut init = rng::stream(config.seed, STREAM_INIT);
    Ok(match config.algo {
        AlgoName::Iql | AlgoName::PicIql => Box::new(Iql::new(
            config.iql(),
            obs_dim,
            act_dim,
            candidates,
            &mut init,
        )?),
        AlgoName::Td3Bc | AlgoName::PicTd3 | AlgoName::Td3 => Box::new(Td3::new(
            config.td3(),
            obs_dim,
            act_dim,
            candidates,
            &mut init,
        )?),
        AlgoName::SacN | AlgoName::Edac | AlgoName::Epic | AlgoName::PicSac | AlgoName::Sac => {
            Box::new(SacN::new(
                config.sac_n(),
                obs_dim,
                act_dim,
                candidates,
                &mut init,
            )?)
        }
        AlgoName::Bc => Box::new(Bc::new(config.bc.clone(), obs_dim, act_dim, &mut init)?),
        AlgoName::Prdc => Box::new(Prdc::new(
            config.prdc.clone(),
            obs_dim,
            act_dim,
            dataset,
            &mut init,
        )?),
        AlgoName::Cql => Box::new(Cql::new(config.cql.clone(), obs_dim, act_dim, &mut init)?),
        AlgoName::Bear => Box::new(Bear::new(config.bear.clone(), obs_dim, act_dim, &mut init)?),
    })
}

/// Builds the PIC peer index over the raw dataset states, with a progress bar.
pub fn build_candidates(
    dataset: &Dataset,
    config: &TrainConfig,
    options: &TrainOptions,
) -> Result<CandidateActions, RunError> {
    let peer_config = PeerConfig {
        k: config.pic.k,
        max_candidates: config.pic.max_candidates,
        seed: config.seed,
    };
    let bar = progress_bar(options, dataset.len() as u64, "peer index");
    let index = PeerIndex::build(
        dataset.observations(),
        dataset.obs_dim(),
        dataset.actions(),
        dataset.act_dim(),
        &peer_config,
        &|done| bar.inc(done as u64),
    )?;
    bar.finish_and_clear();
    Ok(CandidateActions::new(
        index,
        dataset.actions().to_vec(),
        dataset.act_dim(),
    ))
}

/// Trains `config` on its dataset, writing logs and checkpoints into `out_dir`.
pub fn train(
    config: &TrainConfig,
    out_dir: &Path,
    options: &TrainOptions,
) -> Result<TrainSummary, RunError> {
    let loaded = datasets::load(&config.dataset, config.seed)?;
    train_on(config, loaded, out_dir, options)
}

/// Trains `config` on an already loaded dataset.
pub fn train_on(
    config: &TrainConfig,
    loaded: LoadedDataset,
    out_dir: &Path,
    options: &TrainOptions,
) -> Result<TrainSummary, RunError> {
    config.validate()?;
    let started = Instant::now();
    fs::create_dir_all(out_dir).map_err(|e| RunError::io(out_dir, e))?;
    checkpoint::write_atomically(&out_dir.join("config.toml"), config.to_toml()?.as_bytes())?;

    let dataset = loaded.dataset;
    let (obs_dim, act_dim) = (dataset.obs_dim(), dataset.act_dim());
    let env = config.env.clone().or(loaded.env);
    if let Some(name) = &env {
        check_env_matches(name, obs_dim, act_dim)?;
    }

    let normalizer = if config.normalize_states {
        Normalizer::from_observations(dataset.observations(), obs_dim, config.normalizer_eps)
    } else {
        Normalizer::identity(obs_dim)
    };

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
    let train_data = dataset.with_normalized_observations(&normalizer);
    drop(dataset);

    let mut algorithm = build_algorithm(config, obs_dim, act_dim, candidates, Some(&train_data))?;
    let mut batch_rng = rng::stream(config.seed, STREAM_BATCHES);
    let mut noise_rng = rng::stream(config.seed, STREAM_NOISE);
    let mut batch = Batch::new(config.batch_size, obs_dim, act_dim);
    let mut log = MetricsLog::create(out_dir)?;
    let checkpoints = out_dir.join("checkpoints");
    let info = RunInfo {
        config,
        normalizer: &normalizer,
        obs_dim,
        act_dim,
        env: env.as_deref(),
    };

    let bar = progress_bar(options, config.steps, config.algo.as_str());
    let mut sums: Vec<(&'static str, f64)> = Vec::new();
    let mut counts: Vec<u64> = Vec::new();
    let mut update_seconds = 0.0;
    let mut window_update_seconds = 0.0;
    let mut final_eval = None;
    let mut last_checkpoint = PathBuf::new();

    for step in 1..=config.steps {
        let update_started = Instant::now();
        train_data.sample_into(&mut batch_rng, &mut batch);
        let metrics = algorithm.update(&batch, &mut noise_rng)?;
        let elapsed = update_started.elapsed().as_secs_f64();
        update_seconds += elapsed;
        window_update_seconds += elapsed;
        for &(name, value) in metrics.values() {
            match sums.iter().position(|(n, _)| *n == name) {
                Some(i) => {
                    sums[i].1 += value;
                    counts[i] += 1;
                }
                None => {
                    sums.push((name, value));
                    counts.push(1);
                }
            }
        }
        bar.inc(1);

        if step % config.log_every == 0 || step == config.steps {
            let mut row = vec![
                ("step".to_string(), step as f64),
                (
                    "steps_per_second".to_string(),
                    counts.first().copied().unwrap_or(0) as f64 / window_update_seconds.max(1e-12),
                ),
            ];
            for ((name, sum), count) in sums.iter().zip(&counts) {
                let mean = sum / (*count).max(1) as f64;
                if !mean.is_finite() {
                    bar.abandon();
                    return Err(RunError::Diverged {
                        step,
                        metric: name.to_string(),
                        value: mean,
                    });
                }
                row.push((name.to_string(), mean));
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
                config.seed.wrapping_mul(1_000_003).wrapping_add(step),
            )?;
            log.eval(&result.log_row(step))?;
            bar.set_message(format!(
                "return {:.2} success {:.0}%",
                result.mean_return,
                100.0 * result.success_rate
            ));
            final_eval = Some(result);
        }

        if step % config.checkpoint_every == 0 || step == config.steps {
            last_checkpoint = checkpoint::save(&checkpoints, step, algorithm.as_ref(), &info)?;
        }
    }
    bar.finish_and_clear();

    let summary = TrainSummary {
        algo: config.algo.as_str().to_string(),
        dataset: config.dataset.clone(),
        env,
        seed: config.seed,
        steps: config.steps,
        seconds: started.elapsed().as_secs_f64(),
        steps_per_second: config.steps as f64 / update_seconds.max(1e-12),
        peer_index_seconds,
        mean_candidates,
        final_eval,
        checkpoint: last_checkpoint,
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

fn progress_bar(options: &TrainOptions, len: u64, label: &str) -> ProgressBar {
    if !options.progress {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(len);
    if let Ok(style) = ProgressStyle::with_template(
        "{prefix:>10} {bar:30} {pos}/{len} {per_sec:>12} eta {eta} {msg}",
    ) {
        bar.set_style(style);
    }
    bar.set_prefix(label.to_string());
    bar
}
