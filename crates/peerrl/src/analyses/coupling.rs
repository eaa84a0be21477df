//! The uncertainty metrics of the Coupling Effect (the paper's §3.3, Fig. 3 c–d; Appendix F.1,
//! Fig. 7–8): for trained ensembles over a grid of N and δ, the mean over sampled state-action
//! pairs of Q_min (min over critics), Q_std (their sample std, as `torch.std`) and
//! Q_clip = Q_mean − Q_min, as CSV and one heatmap per metric.
//!
//! The paper samples "10 000 state-action pairs" without saying which actions. Here the states
//! are dataset states drawn uniformly, and the actions are, by choice, the policy's own π(s) (the
//! pairs the actor is trained on and where overestimation matters, the default), the dataset's
//! action at that state, or actions drawn uniformly from [−1, 1].

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use rand::Rng as _;
use rand::seq::index::sample;
use serde::Serialize;

use crate::data::Dataset;
use crate::experiments::sweep::{MANIFEST_FILE, SweepManifest};
use crate::plots::{Curve, Heatmap, plot_curves, plot_heatmap};
use crate::run::RunError;
use crate::run::checkpoint::{self, LoadedAgent, load_agent};
use crate::run::datasets;

/// Which actions the sampled pairs hold.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PairActions {
    /// π(s), the policy's deterministic action.
    Policy,
    /// The dataset's action at s.
    Dataset,
    /// Uniform in [−1, 1] per dimension.
    Uniform,
}

impl FromStr for PairActions {
    type Err = RunError;

    fn from_str(s: &str) -> Result<Self, RunError> {
        match s {
            "policy" => Ok(PairActions::Policy),
            "dataset" => Ok(PairActions::Dataset),
            "uniform" => Ok(PairActions::Uniform),
            other => Err(RunError::Config(format!(
                "pair actions must be policy, dataset or uniform, not `{other}`"
            ))),
        }
    }
}

/// The settings of the analysis.
#[derive(Clone, Debug, PartialEq)]
pub struct CouplingConfig {
    /// State-action pairs per checkpoint (the paper: 10 000).
    pub pairs: usize,
    /// Their actions.
    pub actions: PairActions,
    /// The training steps analysed (each run needs their checkpoints) [default: each run's
    /// newest].
    pub steps: Vec<u64>,
    /// Analyse every checkpoint of each run instead (Fig. 8's metrics over training).
    pub every_checkpoint: bool,
    /// Seed of the sampling.
    pub seed: u64,
}

impl Default for CouplingConfig {
    fn default() -> Self {
        Self {
            pairs: 10_000,
            actions: PairActions::Policy,
            steps: Vec::new(),
            every_checkpoint: false,
            seed: 0,
        }
    }
}

/// The metrics of one checkpoint.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CouplingPoint {
    /// The checkpoint sidecar.
    pub checkpoint: PathBuf,
    /// Its algorithm.
    pub algorithm: String,
    /// Its seed.
    pub seed: u64,
    /// Its step.
    pub step: u64,
    /// N, its number of critics.
    pub num_critics: usize,
    /// δ, its PIC strength (0 for an algorithm without PIC).
    pub delta: f64,
    /// Mean over pairs of min over critics.
    pub q_min: f64,
    /// Mean over pairs of the mean over critics.
    pub q_mean: f64,
    /// Mean over pairs of the sample std over critics (NaN for one critic).
    pub q_std: f64,
    /// Mean over pairs of Q_mean − Q_min.
    pub q_clip: f64,
}

/// Per pair, min, mean and sample std over the critics of critic-major `values`
/// `[num_critics, pairs]`, averaged over pairs: (Q_min, Q_mean, Q_std, Q_clip).
pub fn uncertainty_metrics(values: &[f32], num_critics: usize) -> (f64, f64, f64, f64) {
    let pairs = values.len() / num_critics;
    let (mut q_min, mut q_mean, mut q_std) = (0.0, 0.0, 0.0);
    for p in 0..pairs {
        let member = |i: usize| f64::from(values[i * pairs + p]);
        let min = (0..num_critics).map(member).fold(f64::INFINITY, f64::min);
        let mean = (0..num_critics).map(member).sum::<f64>() / num_critics as f64;
        let squares: f64 = (0..num_critics).map(|i| (member(i) - mean).powi(2)).sum();
        q_min += min;
        q_mean += mean;
        q_std += (squares / (num_critics as f64 - 1.0)).sqrt();
    }
    let n = pairs as f64;
    let (q_min, q_mean) = (q_min / n, q_mean / n);
    (q_min, q_mean, q_std / n, q_mean - q_min)
}

/// The metrics of `agent` on `config.pairs` pairs drawn from `dataset`.
pub fn measure(
    agent: &LoadedAgent,
    dataset: &Dataset,
    config: &CouplingConfig,
) -> Result<CouplingPoint, RunError> {
    let (obs_dim, act_dim) = (agent.sidecar.obs_dim, agent.sidecar.act_dim);
    if (obs_dim, act_dim) != (dataset.obs_dim(), dataset.act_dim()) {
        return Err(RunError::Config(format!(
            "{} has {obs_dim}-dimensional states and {act_dim}-dimensional actions, the dataset \
             {} and {}",
            agent.path.display(),
            dataset.obs_dim(),
            dataset.act_dim()
        )));
    }
    let mut rng = crate::rng::seeded(config.seed);
    let rows: Vec<usize> = if config.pairs <= dataset.len() {
        sample(&mut rng, dataset.len(), config.pairs).into_vec()
    } else {
        (0..config.pairs)
            .map(|_| rng.random_range(0..dataset.len()))
            .collect()
    };
    let mut states = vec![0.0; rows.len() * obs_dim];
    for (state, &row) in states.chunks_exact_mut(obs_dim).zip(&rows) {
        agent
            .normalizer()
            .normalize(dataset.observation(row), state);
    }
    let mut actions = vec![0.0; rows.len() * act_dim];
    match config.actions {
        PairActions::Policy => agent
            .algorithm
            .policy()
            .act(&states, rows.len(), &mut actions),
        PairActions::Dataset => {
            for (action, &row) in actions.chunks_exact_mut(act_dim).zip(&rows) {
                action.copy_from_slice(dataset.action(row));
            }
        }
        PairActions::Uniform => actions
            .iter_mut()
            .for_each(|a| *a = rng.random_range(-1.0..=1.0)),
    }
    let values = agent
        .algorithm
        .critic_values(&states, &actions, rows.len())
        .ok_or_else(|| {
            RunError::Config(format!(
                "{} ({}) does not expose its critics one by one; the coupling analysis reads \
                 the SAC-N family (sac-n, edac, epic, pic-sac), TD3 (td3-bc, pic-td3) and IQL \
                 (iql, pic-iql)",
                agent.path.display(),
                agent.sidecar.algorithm
            ))
        })?;
    let num_critics = values.len() / rows.len();
    let (q_min, q_mean, q_std, q_clip) = uncertainty_metrics(&values, num_critics);
    let config_used = &agent.sidecar.config;
    let delta = if config_used.algo.uses_peers() {
        f64::from(config_used.pic.delta)
    } else {
        0.0
    };
    Ok(CouplingPoint {
        checkpoint: agent.path.clone(),
        algorithm: agent.sidecar.algorithm.clone(),
        seed: agent.sidecar.seed,
        step: agent.sidecar.step,
        num_critics,
        delta,
        q_min,
        q_mean,
        q_std,
        q_clip,
    })
}

/// One metric of a [`CouplingPoint`].
type Metric = fn(&CouplingPoint) -> f64;

/// The metrics the heatmaps and curves show, by name.
const METRICS: [(&str, Metric); 3] = [
    ("q_min", |p| p.q_min),
    ("q_std", |p| p.q_std),
    ("q_clip", |p| p.q_clip),
];

/// The metrics laid out for heatmaps by [`CouplingReport::grids`].
#[derive(Clone, Debug, PartialEq)]
pub struct CouplingGrids {
    /// The rows: N values, ascending.
    pub num_critics: Vec<usize>,
    /// The columns: δ values, ascending.
    pub deltas: Vec<f64>,
    /// Per metric, its name and its cells row-major (`None` where no run has the point).
    pub metrics: Vec<(&'static str, Vec<Option<f64>>)>,
}

/// The metrics of every analysed checkpoint.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CouplingReport {
    /// One per run, in the order given.
    pub points: Vec<CouplingPoint>,
}

/// The run directories a path stands for: a sweep directory's runs, or the path itself.
fn run_dirs(path: &Path) -> Result<Vec<PathBuf>, RunError> {
    if path.join(MANIFEST_FILE).exists() {
        Ok(SweepManifest::read(path)?
            .runs
            .into_iter()
            .map(|r| r.dir)
            .collect())
    } else {
        Ok(vec![path.to_path_buf()])
    }
}

/// The checkpoints of `run` that `config` asks for, oldest first.
fn checkpoints_of(run: &Path, config: &CouplingConfig) -> Result<Vec<PathBuf>, RunError> {
    let all = checkpoint::all(run)?;
    if config.every_checkpoint {
        return Ok(all);
    }
    if config.steps.is_empty() {
        return Ok(vec![
            all.last().cloned().expect("checkpoint::all is never empty"),
        ]);
    }
    config
        .steps
        .iter()
        .map(|step| {
            let name = format!("step_{step:09}.json");
            all.iter()
                .find(|p| p.file_name().is_some_and(|n| n == name.as_str()))
                .cloned()
                .ok_or_else(|| RunError::Checkpoint {
                    path: run.to_path_buf(),
                    reason: format!(
                        "no checkpoint at step {step} (set keep_checkpoints = 0 to keep them all)"
                    ),
                })
        })
        .collect()
}

/// Measures every run (or every run of a sweep directory) at the checkpoints `config` names,
/// each on the dataset it trained on.
pub fn analyze_coupling(
    paths: &[PathBuf],
    config: &CouplingConfig,
) -> Result<CouplingReport, RunError> {
    if config.pairs == 0 {
        return Err(RunError::Config("pairs must be at least 1".to_string()));
    }
    let mut runs = Vec::new();
    for path in paths {
        runs.extend(run_dirs(path)?);
    }
    let mut loaded: BTreeMap<String, Dataset> = BTreeMap::new();
    let mut points = Vec::new();
    for run in &runs {
        for sidecar in checkpoints_of(run, config)? {
            let agent = load_agent(&sidecar)?;
            let spec = agent.sidecar.config.dataset.clone();
            if !loaded.contains_key(&spec) {
                let config = &agent.sidecar.config;
                let dataset = datasets::load_with(&spec, config.seed, config.episode_ends)?.dataset;
                loaded.insert(spec.clone(), dataset);
            }
            points.push(measure(&agent, &loaded[&spec], config)?);
        }
    }
    Ok(CouplingReport { points })
}

impl CouplingReport {
    /// The points as CSV.
    pub fn to_csv(&self) -> String {
        let mut out = String::from(
            "checkpoint,algorithm,seed,step,num_critics,delta,q_min,q_mean,q_std,q_clip\n",
        );
        for p in &self.points {
            out += &format!(
                "{},{},{},{},{},{},{},{},{},{}\n",
                p.checkpoint.display(),
                p.algorithm,
                p.seed,
                p.step,
                p.num_critics,
                p.delta,
                p.q_min,
                p.q_mean,
                p.q_std,
                p.q_clip
            );
        }
        out
    }

    /// The largest step analysed.
    pub fn last_step(&self) -> u64 {
        self.points.iter().map(|p| p.step).max().unwrap_or(0)
    }

    /// Each metric's mean over seeds at [`CouplingReport::last_step`] in an N × δ grid, N
    /// ascending down the rows, δ ascending across.
    pub fn grids(&self) -> CouplingGrids {
        let last = self.last_step();
        let at_last = || self.points.iter().filter(move |p| p.step == last);
        let mut ns: Vec<usize> = self.points.iter().map(|p| p.num_critics).collect();
        ns.sort_unstable();
        ns.dedup();
        let mut deltas: Vec<f64> = self.points.iter().map(|p| p.delta).collect();
        deltas.sort_by(f64::total_cmp);
        deltas.dedup();
        let grids = METRICS
            .iter()
            .map(|(name, metric)| {
                let cells = ns
                    .iter()
                    .flat_map(|&n| deltas.iter().map(move |&d| (n, d)))
                    .map(|(n, d)| {
                        let values: Vec<f64> = at_last()
                            .filter(|p| p.num_critics == n && p.delta == d)
                            .map(metric)
                            .filter(|v| v.is_finite())
                            .collect();
                        (!values.is_empty())
                            .then(|| values.iter().sum::<f64>() / values.len() as f64)
                    })
                    .collect();
                (*name, cells)
            })
            .collect();
        CouplingGrids {
            num_critics: ns,
            deltas,
            metrics: grids,
        }
    }

    /// The points split by algorithm, algorithms in first-seen order.
    fn by_algorithm(&self) -> Vec<(String, CouplingReport)> {
        let mut parts: Vec<(String, CouplingReport)> = Vec::new();
        for point in &self.points {
            match parts.iter_mut().find(|(a, _)| *a == point.algorithm) {
                Some((_, part)) => part.points.push(point.clone()),
                None => parts.push((
                    point.algorithm.clone(),
                    CouplingReport {
                        points: vec![point.clone()],
                    },
                )),
            }
        }
        parts
    }

    /// Draws one heatmap per metric (per algorithm, if there are several) into
    /// `dir/coupling_[<algorithm>_]<metric>.png` and returns their paths.
    pub fn plot_heatmaps(&self, dir: &Path) -> Result<Vec<PathBuf>, RunError> {
        let mut written = Vec::new();
        for (algorithm, part, prefix) in self.parts_with_prefixes() {
            written.extend(part.draw_heatmaps(dir, &algorithm, &prefix)?);
        }
        Ok(written)
    }

    /// With more than one step analysed: each metric over the steps, one line per (N, δ), mean
    /// over seeds (Fig. 8), per algorithm, into `dir/coupling_[<algorithm>_]<metric>_steps.png`.
    pub fn plot_over_steps(&self, dir: &Path) -> Result<Vec<PathBuf>, RunError> {
        let mut written = Vec::new();
        for (algorithm, part, prefix) in self.parts_with_prefixes() {
            written.extend(part.draw_over_steps(dir, &algorithm, &prefix)?);
        }
        Ok(written)
    }

    /// The points by algorithm, each with the prefix of its plot files: `coupling_`, and the
    /// algorithm's name after it when the report holds several (their grids are drawn apart).
    fn parts_with_prefixes(&self) -> Vec<(String, CouplingReport, String)> {
        let parts = self.by_algorithm();
        let several = parts.len() > 1;
        parts
            .into_iter()
            .map(|(algorithm, part)| {
                let prefix = if several {
                    format!("coupling_{algorithm}_")
                } else {
                    "coupling_".to_string()
                };
                (algorithm, part, prefix)
            })
            .collect()
    }

    fn draw_heatmaps(
        &self,
        dir: &Path,
        algorithm: &str,
        prefix: &str,
    ) -> Result<Vec<PathBuf>, RunError> {
        std::fs::create_dir_all(dir).map_err(|e| RunError::io(dir, e))?;
        let CouplingGrids {
            num_critics: ns,
            deltas,
            metrics: grids,
        } = self.grids();
        let rows: Vec<String> = ns.iter().map(|n| n.to_string()).collect();
        let columns: Vec<String> = deltas.iter().map(|d| d.to_string()).collect();
        let mut written = Vec::new();
        for (name, values) in &grids {
            let path = dir.join(format!("{prefix}{name}.png"));
            plot_heatmap(
                &path,
                &format!(
                    "{algorithm}: {name} (mean over seeds) at step {}",
                    self.last_step()
                ),
                &Heatmap {
                    rows: &rows,
                    columns: &columns,
                    row_title: "N (critics)",
                    column_title: "δ (PIC strength)",
                    values,
                },
            )?;
            written.push(path);
        }
        Ok(written)
    }

    fn draw_over_steps(
        &self,
        dir: &Path,
        algorithm: &str,
        prefix: &str,
    ) -> Result<Vec<PathBuf>, RunError> {
        let mut steps: Vec<u64> = self.points.iter().map(|p| p.step).collect();
        steps.sort_unstable();
        steps.dedup();
        if steps.len() < 2 {
            return Ok(Vec::new());
        }
        std::fs::create_dir_all(dir).map_err(|e| RunError::io(dir, e))?;
        let grids = self.grids();
        let mut written = Vec::new();
        for (name, metric) in METRICS {
            let mut curves = Vec::new();
            for &n in &grids.num_critics {
                for &d in &grids.deltas {
                    let points: Vec<(f64, f64)> = steps
                        .iter()
                        .filter_map(|&step| {
                            let values: Vec<f64> = self
                                .points
                                .iter()
                                .filter(|p| p.step == step && p.num_critics == n && p.delta == d)
                                .map(metric)
                                .filter(|v| v.is_finite())
                                .collect();
                            (!values.is_empty()).then(|| {
                                (
                                    step as f64,
                                    values.iter().sum::<f64>() / values.len() as f64,
                                )
                            })
                        })
                        .collect();
                    if !points.is_empty() {
                        curves.push(Curve {
                            label: format!("N = {n}, δ = {d}"),
                            points,
                            band: None,
                        });
                    }
                }
            }
            let path = dir.join(format!("{prefix}{name}_steps.png"));
            plot_curves(
                &path,
                &format!("{algorithm}: {name} over training (mean over seeds)"),
                "gradient step",
                name,
                &curves,
            )?;
            written.push(path);
        }
        Ok(written)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiments::sweep::{SweepPlan, run_sweep};

    #[test]
    fn metrics_are_min_mean_sample_std_and_their_gap() {
        // Two pairs, three critics: (1, 2, 6) and (0, 0, 3).
        let values = [1.0, 0.0, 2.0, 0.0, 6.0, 3.0];
        let (q_min, q_mean, q_std, q_clip) = uncertainty_metrics(&values, 3);
        assert_eq!(q_min, 0.5);
        assert_eq!(q_mean, 2.0);
        let std_a = ((1.0f64 - 3.0).powi(2) + 1.0 + 9.0) / 2.0;
        let std_b = (1.0f64 + 1.0 + 4.0) / 2.0;
        assert!((q_std - (std_a.sqrt() + std_b.sqrt()) / 2.0).abs() < 1e-12);
        assert_eq!(q_clip, 1.5);
    }

    #[test]
    fn a_sweep_of_n_and_delta_gives_one_heatmap_cell_per_grid_point() {
        let dir = tempfile::tempdir().unwrap();
        let plan: SweepPlan = toml::from_str(
            r#"
            algos = ["epic"]
            datasets = ["lineworld-easy"]
            seeds = [0]
            steps = 40
            set = ["batch_size=16", "eval_every=40", "eval_episodes=1", "checkpoint_every=20",
                   "sac_n.hidden=[8,8]", "keep_checkpoints=0"]
            [grid]
            "sac_n.num_critics" = [2, 3]
            "pic.delta" = [0.0, 2.0]
        "#,
        )
        .unwrap();
        let manifest = plan.expand(Some(dir.path())).unwrap();
        manifest.write().unwrap();
        assert!(run_sweep(&manifest, 2, 1, &|_| {}).failed.is_empty());
        let config = CouplingConfig {
            pairs: 64,
            steps: vec![20],
            ..CouplingConfig::default()
        };
        let report = analyze_coupling(&[dir.path().to_path_buf()], &config).unwrap();
        assert_eq!(report.points.len(), 4);
        assert!(
            report
                .points
                .iter()
                .all(|p| p.step == 20 && p.q_std.is_finite())
        );
        let grids = report.grids();
        assert_eq!(
            (grids.num_critics, grids.deltas),
            (vec![2, 3], vec![0.0, 2.0])
        );
        let q_clip = &grids.metrics[2].1;
        let point = report
            .points
            .iter()
            .find(|p| p.num_critics == 3 && p.delta == 2.0)
            .unwrap();
        assert_eq!(q_clip[3], Some(point.q_clip));
        assert_eq!(report.to_csv().lines().count(), 5);
        let pictures = report.plot_heatmaps(&dir.path().join("coupling")).unwrap();
        assert_eq!(pictures.len(), 3);
        assert!(
            pictures
                .iter()
                .all(|p| std::fs::metadata(p).unwrap().len() > 1000)
        );

        let missing = analyze_coupling(
            &[dir.path().to_path_buf()],
            &CouplingConfig {
                steps: vec![30],
                ..config.clone()
            },
        )
        .unwrap_err();
        assert!(
            missing.to_string().contains("no checkpoint at step 30"),
            "{missing}"
        );
        let dataset_pairs = analyze_coupling(
            &[manifest.runs[0].dir.clone()],
            &CouplingConfig {
                actions: PairActions::Dataset,
                ..config
            },
        )
        .unwrap();
        assert_ne!(dataset_pairs.points[0].q_min, report.points[0].q_min);

        let over_training = analyze_coupling(
            &[dir.path().to_path_buf()],
            &CouplingConfig {
                every_checkpoint: true,
                pairs: 64,
                ..CouplingConfig::default()
            },
        )
        .unwrap();
        assert_eq!(
            over_training.points.len(),
            4 * 2,
            "checkpoints at 20 and 40"
        );
        assert_eq!(over_training.last_step(), 40);
        let at_20 = over_training.points.iter().find(|p| p.step == 20).unwrap();
        assert_eq!(
            at_20.q_min, report.points[0].q_min,
            "the same pairs, the same step"
        );
        let curves = over_training
            .plot_over_steps(&dir.path().join("steps"))
            .unwrap();
        assert_eq!(curves.len(), 3);
        assert!(
            report
                .plot_over_steps(&dir.path().join("none"))
                .unwrap()
                .is_empty()
        );
    }

    #[test]
    fn several_algorithms_get_their_own_heatmaps() {
        let point = |algorithm: &str, num_critics: usize, q_min: f64| CouplingPoint {
            checkpoint: PathBuf::from("x"),
            algorithm: algorithm.to_string(),
            seed: 0,
            step: 10,
            num_critics,
            delta: 0.0,
            q_min,
            q_mean: q_min + 1.0,
            q_std: 0.5,
            q_clip: 1.0,
        };
        let report = CouplingReport {
            points: vec![
                point("edac", 10, 3.0),
                point("sac-n", 10, 900.0),
                point("edac", 5, 2.0),
            ],
        };
        let dir = tempfile::tempdir().unwrap();
        let names: Vec<String> = report
            .plot_heatmaps(dir.path())
            .unwrap()
            .iter()
            .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        assert_eq!(
            names,
            [
                "coupling_edac_q_min.png",
                "coupling_edac_q_std.png",
                "coupling_edac_q_clip.png",
                "coupling_sac-n_q_min.png",
                "coupling_sac-n_q_std.png",
                "coupling_sac-n_q_clip.png"
            ]
        );
        let (_, edac) = &report.by_algorithm()[0];
        assert_eq!(
            edac.grids().metrics[0].1,
            [Some(2.0), Some(3.0)],
            "sac-n's 900 stays out"
        );
    }
}
