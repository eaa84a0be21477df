//! Looking at trained agents (restored by [`load_agent`]): what they learned, as tables
//! (`peerrl inspect`: the lineworld action and Q per cell) and pictures (`peerrl plot`: training
//! curves; the lineworld action per cell; the gridworld visitation and Q arrows).

use std::path::{Path, PathBuf};

use crate::algos::Policy;
use crate::data::Normalizer;
use crate::envs::gridworld::{GridLayout, Move};
use crate::envs::lineworld::{lineworld_cells, lineworld_observation};

use crate::plots::{self, Curve};
use crate::run::RunError;
use crate::run::checkpoint::{LoadedAgent, load_agent};
use crate::run::rollout::episodes;
use crate::run::run_dir::read_csv;

/// The action the policy takes in every lineworld cell, cell 0 first.
pub fn lineworld_actions(policy: &dyn Policy, normalizer: &Normalizer) -> Vec<f32> {
    let mut normalized = [0.0];
    let mut action = [0.0];
    lineworld_cells()
        .map(|cell| {
            normalizer.normalize(&lineworld_observation(cell), &mut normalized);
            policy.act(&normalized, 1, &mut action);
            action[0]
        })
        .collect()
}

/// One lineworld cell as a trained agent sees it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LineworldCell {
    /// The cell.
    pub cell: usize,
    /// min over critics of Q(s, −1) (NaN for an agent without critics, e.g. BC).
    pub q_left: f32,
    /// min over critics of Q(s, +1) (NaN without critics).
    pub q_right: f32,
    /// π(s).
    pub action: f32,
}

/// Q of both dataset actions and the policy's action in every lineworld cell.
pub fn lineworld_table(agent: &LoadedAgent) -> Vec<LineworldCell> {
    let policy = agent.algorithm.policy();
    let actions = lineworld_actions(policy.as_ref(), agent.normalizer());
    let mut normalized = [0.0];
    lineworld_cells()
        .zip(actions)
        .map(|(cell, action)| {
            agent
                .normalizer()
                .normalize(&lineworld_observation(cell), &mut normalized);
            let mut q = [0.0; 2];
            agent
                .algorithm
                .min_q(&[normalized[0], normalized[0]], &[-1.0, 1.0], 2, &mut q);
            LineworldCell {
                cell,
                q_left: q[0],
                q_right: q[1],
                action,
            }
        })
        .collect()
}

/// What Fig. 1 shows of a gridworld agent.
#[derive(Clone, Debug, PartialEq)]
pub struct GridworldView {
    /// Share of visits per cell over the evaluation episodes, row-major by y then x.
    pub visitation: Vec<f64>,
    /// min over critics of Q(s, move) per cell, in the order Up, Down, Left, Right.
    pub q_values: Vec<[f32; 4]>,
}

/// Visitation over `count` episodes and Q of the four moves in every free cell.
pub fn gridworld_view(
    agent: &LoadedAgent,
    layout: &GridLayout,
    count: usize,
) -> Result<GridworldView, RunError> {
    let policy = agent.algorithm.policy();
    let runs = episodes(
        policy.as_ref(),
        agent.normalizer(),
        "gridworld",
        count,
        agent.sidecar.seed,
    )?;
    let cells = layout.width() * layout.height();
    let mut visitation = vec![0.0; cells];
    let mut total = 0.0;
    for run in &runs {
        for position in run.observations.chunks_exact(2) {
            let (x, y) = (position[0] as usize, position[1] as usize);
            visitation[layout.cell_index(x, y)] += 1.0;
            total += 1.0;
        }
    }
    for v in &mut visitation {
        *v /= f64::max(total, 1.0);
    }

    let mut q_values = vec![[0.0f32; 4]; cells];
    let mut normalized = [0.0f32; 2];
    for (x, y) in layout.cells() {
        if layout.is_wall(x, y) {
            continue;
        }
        agent
            .normalizer()
            .normalize(&[x as f32, y as f32], &mut normalized);
        let mut observations = Vec::with_capacity(8);
        let mut actions = Vec::with_capacity(8);
        for m in Move::ALL {
            observations.extend_from_slice(&normalized);
            actions.extend_from_slice(&m.unit_vector());
        }
        let mut q = [0.0f32; 4];
        agent.algorithm.min_q(&observations, &actions, 4, &mut q);
        q_values[layout.cell_index(x, y)] = q;
    }
    Ok(GridworldView {
        visitation,
        q_values,
    })
}

/// Draws the pictures of one run directory into `RUN_DIR/plots/` and returns their paths:
/// training curves, and the environment's own picture for lineworld and gridworld runs.
pub fn plot_run(run_dir: &Path) -> Result<Vec<PathBuf>, RunError> {
    let out = run_dir.join("plots");
    std::fs::create_dir_all(&out).map_err(|e| RunError::io(&out, e))?;
    let mut written = Vec::new();
    let agent = load_agent(run_dir)?;

    let eval_csv = run_dir.join("eval.csv");
    if eval_csv.exists() {
        let (columns, rows) = read_csv(&eval_csv)?;
        let column = |name: &str| columns.iter().position(|c| c == name);
        if let (Some(step), Some(ret), Some(std)) =
            (column("step"), column("mean_return"), column("std_return"))
        {
            let curve = Curve {
                label: agent.label(),
                points: rows.iter().map(|r| (r[step], r[ret])).collect(),
                band: Some(
                    rows.iter()
                        .map(|r| (r[step], r[ret] - r[std], r[ret] + r[std]))
                        .collect(),
                ),
            };
            let path = out.join("eval_return.png");
            plots::plot_curves(&path, "evaluation return", "step", "return", &[curve])?;
            written.push(path);
        }
        if let (Some(step), Some(success)) = (column("step"), column("success_rate")) {
            let curve = Curve {
                label: agent.label(),
                points: rows.iter().map(|r| (r[step], r[success])).collect(),
                band: None,
            };
            let path = out.join("success_rate.png");
            plots::plot_curves(&path, "success rate", "step", "success rate", &[curve])?;
            written.push(path);
        }
    }

    let train_csv = run_dir.join("train.csv");
    if train_csv.exists() {
        let (columns, rows) = read_csv(&train_csv)?;
        let column = |name: &str| columns.iter().position(|c| c == name);
        // Each figure: the curves of those `(column, label)` that the run logged.
        let figures = [
            (
                "q_vs_returns.png",
                "Q against the data's discounted returns",
                "value",
                &[
                    ("q_data", "Q(s, a) on dataset actions"),
                    ("q_a_star", "min Q(s, a*)"),
                    ("mc_return", "Monte-Carlo return from s"),
                ][..],
            ),
            (
                "peer_share.png",
                "share of a* taken from peer states",
                "share of the batch",
                &[
                    ("peer_action_share", "a* from a peer"),
                    ("peer_action_chance", "chance level (random a* from A')"),
                ][..],
            ),
            (
                "a_star_movement.png",
                "a* of the probe states since the last log row",
                "share / distance",
                &[
                    ("a_star_moved", "share whose a* changed"),
                    ("a_star_shift", "mean distance a* moved"),
                ][..],
            ),
        ];
        if let Some(step) = column("step") {
            for (file, title, y_label, wanted) in figures {
                let curves: Vec<Curve> = wanted
                    .iter()
                    .filter_map(|&(name, label)| {
                        let i = column(name)?;
                        Some(Curve {
                            label: label.to_string(),
                            points: rows
                                .iter()
                                .filter(|r| r[i].is_finite())
                                .map(|r| (r[step], r[i]))
                                .collect(),
                            band: None,
                        })
                    })
                    .collect();
                if curves.iter().any(|c| !c.points.is_empty()) {
                    let path = out.join(file);
                    plots::plot_curves(&path, title, "step", y_label, &curves)?;
                    written.push(path);
                }
            }
        }
    }

    match agent.sidecar.env.as_deref() {
        Some("lineworld") => {
            let path = out.join("lineworld_policy.png");
            plot_lineworld(&[agent], &path)?;
            written.push(path);
        }
        // The picture shows Q arrows, which an agent without critics (BC) has none of.
        Some("gridworld") if agent.algorithm.has_critic() => {
            let layout = GridLayout::default_map();
            let view = gridworld_view(&agent, &layout, 10)?;
            let path = out.join("gridworld.png");
            let walls = layout.walls();
            let grid = plots::GridworldPlot {
                width: layout.width(),
                height: layout.height(),
                walls: &walls,
                start: layout.start(),
                goal: layout.goal(),
                doorway: layout.doorway(),
                visitation: &view.visitation,
                q_values: &view.q_values,
            };
            plots::plot_gridworld(&path, &agent.label(), &grid)?;
            written.push(path);
        }
        _ => {}
    }
    Ok(written)
}

/// Draws the lineworld action per cell of several agents, one row each (Fig. 12).
pub fn plot_lineworld(agents: &[LoadedAgent], path: &Path) -> Result<(), RunError> {
    let rows: Vec<(String, Vec<f32>)> = agents
        .iter()
        .map(|agent| {
            let policy = agent.algorithm.policy();
            (
                agent.label(),
                lineworld_actions(policy.as_ref(), agent.normalizer()),
            )
        })
        .collect();
    plots::plot_lineworld_policies(path, &rows)?;
    Ok(())
}
