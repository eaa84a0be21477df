//! AntMaze datasets as D4RL's generator makes them: a goal-reaching ant policy, trained online
//! on open ground (`peerrl online --env AntGoal`), steered through the maze by waypoints along
//! a shortest path of open cells to a commanded target, its behaviour sampled (`explore`).
//!
//! The kinds (D4RL, Fu et al. 2020, §5 and its AntMaze generator):
//! - `goal`: every episode starts in the maze's start cell and the target is the evaluation
//!   goal (D4RL's antmaze-umaze-v2);
//! - `play`: starts and targets in turn among the maze's dead ends — peerrl's rule for D4RL's
//!   hand-picked locations, which were not published with the data (antmaze-*-play-v2);
//! - `diverse`: starts and targets drawn from every open cell (antmaze-*-diverse-v2).
//!
//! A reached target (within 1 m) is replaced by the next one; positions carry the maze's usual
//! noise. Episodes last 1000 steps and never terminate (a timeout each, as D4RL's); rewards are
//! the sparse reward of the maze's evaluation goal, whatever the target, so the data scores the
//! evaluation task. Observations are D4RL's 29 values (`qpos`, `qvel`).

use rand::Rng as _;

use crate::algos::Algorithm;
use crate::data::{Normalizer, ReplayBuffer, Transition};
use crate::envs::mujoco::{AntMaze, AntMazeConfig, goal_in_heading_frame};
use crate::envs::{Env as _, EnvError};
use crate::rng::{self, Rng};

use crate::run::RunError;
use crate::run::rollout::{STREAM_ACTIONS, STREAM_RESETS};

/// Steps of one AntMaze data episode (D4RL's).
pub const EPISODE_STEPS: usize = 1000;

/// Distance at which a commanded target counts as reached.
const TARGET_REACHED: f64 = 1.0;

/// How starts and targets are chosen (see the module documentation).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Commands {
    /// The start cell and the evaluation goal.
    Goal,
    /// Dead ends in turn.
    Play,
    /// Any open cell.
    Diverse,
}

/// The maze an `antmaze-*` evaluation id names, set up for collection: a continuing task of
/// [`EPISODE_STEPS`] steps.
fn collection_maze(env: &str) -> Result<AntMaze, RunError> {
    let config = AntMazeConfig::by_name(env).ok_or_else(|| {
        RunError::Config(format!(
            "AntMaze datasets are collected in antmaze-umaze, antmaze-medium or antmaze-large, \
             not `{env}`"
        ))
    })?;
    let id = crate::envs::ANT_MAZE_ENVS
        .iter()
        .copied()
        .find(|&id| id == env)
        .filter(|id| id.starts_with("antmaze-"))
        .ok_or_else(|| RunError::Config(format!("`{env}` is not a D4RL AntMaze task")))?;
    let config = AntMazeConfig {
        continuing_task: true,
        max_episode_steps: EPISODE_STEPS,
        ..config
    };
    AntMaze::new(id, config).map_err(|e| RunError::Env(EnvError::from(e)))
}

/// Open cells with exactly one open neighbour (4-connected).
fn dead_ends(open: &[[f64; 2]], cell_size: f64) -> Vec<[f64; 2]> {
    open.iter()
        .copied()
        .filter(|a| {
            let neighbours = open
                .iter()
                .filter(|b| ((a[0] - b[0]).abs() + (a[1] - b[1]).abs() - cell_size).abs() < 1e-9)
                .count();
            neighbours == 1
        })
        .collect()
}

/// Collects `transitions` steps in `env` with `policy` (trained on AntGoal, its observations
/// normalised by `normalizer`) under `commands`; returns the filled buffer.
pub fn collect(
    env: &str,
    commands: Commands,
    policy: &mut dyn Algorithm,
    normalizer: &Normalizer,
    transitions: usize,
    seed: u64,
) -> Result<ReplayBuffer, RunError> {
    let mut maze = collection_maze(env)?;
    let cell_size = maze.config().maze_size_scaling;
    let noise_range = maze.config().position_noise_range * cell_size;
    let open = maze.open_cells();
    let places = match commands {
        Commands::Goal => Vec::new(),
        Commands::Play => dead_ends(&open, cell_size),
        Commands::Diverse => open.clone(),
    };
    let mut resets = rng::stream(seed, STREAM_RESETS);
    let mut noise = rng::stream(seed, STREAM_ACTIONS);
    // A cell centre moved by the maze's position noise.
    let jitter = |rng: &mut Rng, [x, y]: [f64; 2]| {
        [
            x + rng.random_range(-noise_range..=noise_range),
            y + rng.random_range(-noise_range..=noise_range),
        ]
    };
    let any = |rng: &mut Rng| {
        let place = places[rng.random_range(0..places.len())];
        jitter(rng, place)
    };
    let mut next_place = 0;
    let mut next_target = |rng: &mut Rng, goal: [f64; 2]| match commands {
        Commands::Goal => goal,
        Commands::Play => {
            next_place = (next_place + 1) % places.len();
            jitter(rng, places[next_place])
        }
        Commands::Diverse => any(rng),
    };
    let (obs_dim, act_dim) = (maze.obs_dim(), maze.act_dim());
    let columns = maze
        .physics_state()
        .expect("AntMaze has a simulator state")
        .columns();
    let mut buffer = ReplayBuffer::new(obs_dim, act_dim, transitions)?.with_physics(columns);
    let mut observation = Vec::new();
    let mut target = [0.0; 2];
    let mut policy_input = vec![0.0f32; obs_dim];
    let mut normalized = vec![0.0f32; obs_dim];
    let mut action = vec![0.0f32; act_dim];
    for t in 0..transitions {
        if t % EPISODE_STEPS == 0 {
            // A reset draws the evaluation goal (with its noise) and the start cell's position.
            maze.reset(resets.random());
            let goal = maze.goal();
            let start = match commands {
                Commands::Goal => maze.position(),
                Commands::Play | Commands::Diverse => any(&mut resets),
            };
            observation = maze
                .start_at(start, goal)
                .map_err(|e| RunError::Env(EnvError::from(e)))?;
            target = next_target(&mut resets, goal);
        } else if commands != Commands::Goal && distance(maze.position(), target) <= TARGET_REACHED
        {
            target = next_target(&mut resets, maze.goal());
        }
        let waypoint = maze.waypoint(target);
        // The AntGoal layout: the ant's own state, then the waypoint in the torso's frame.
        for (input, &value) in policy_input.iter_mut().zip(&observation[2..]) {
            *input = value as f32;
        }
        let [ahead, left] = goal_in_heading_frame(maze.qpos(), waypoint);
        policy_input[obs_dim - 2] = ahead as f32;
        policy_input[obs_dim - 1] = left as f32;
        normalizer.normalize(&policy_input, &mut normalized);
        policy.explore(&normalized, 1, &mut noise, &mut action);
        let state = maze.physics_state().expect("AntMaze has a simulator state");
        let step = maze.step_exact(&action);
        let before: Vec<f32> = observation.iter().map(|&v| v as f32).collect();
        let after: Vec<f32> = step.observation.iter().map(|&v| v as f32).collect();
        buffer.push(&Transition {
            observation: &before,
            action: &action,
            reward: step.reward as f32,
            next_observation: &after,
            terminal: false,
            timeout: (t + 1) % EPISODE_STEPS == 0 || t + 1 == transitions,
            physics: Some(state.row()),
        });
        observation = step.observation;
    }
    Ok(buffer)
}

fn distance(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::envs::ANT_GOAL_ENV;
    use crate::run::config::{OnlineConfig, build_algorithm};

    fn fresh_policy() -> Box<dyn Algorithm> {
        let online = OnlineConfig {
            env: ANT_GOAL_ENV.to_string(),
            ..OnlineConfig::default()
        };
        build_algorithm(&online.train_config(), 29, 8, None, None).unwrap()
    }

    #[test]
    fn episodes_last_a_thousand_steps_and_start_where_the_kind_says() {
        let mut policy = fresh_policy();
        let identity = Normalizer::identity(29);
        let maze = collection_maze("antmaze-umaze").unwrap();
        let ends = dead_ends(&maze.open_cells(), 4.0);
        assert_eq!(ends, [[-4.0, 4.0], [-4.0, -4.0]]);
        for (commands, starts) in [
            (Commands::Goal, vec![[-4.0, 4.0]]),
            (Commands::Play, ends.clone()),
            (Commands::Diverse, maze.open_cells()),
        ] {
            let buffer = collect(
                "antmaze-umaze",
                commands,
                policy.as_mut(),
                &identity,
                2100,
                3,
            )
            .unwrap();
            let (parts, physics) = buffer.to_parts();
            assert_eq!((parts.len(), parts.obs_dim), (2100, 29));
            let physics = physics.expect("simulator states");
            // D4RL's infos/goal: the evaluation goal, near the goal cell (−4, −4) of the U.
            let goal = &physics.extras[0];
            assert_eq!((goal.name.as_str(), goal.width), ("goal", 2));
            assert!(
                goal.values
                    .chunks(2)
                    .all(|g| (g[0] + 4.0).abs() <= 1.0 && (g[1] + 4.0).abs() <= 1.0)
            );
            let timeouts: Vec<usize> = (0..2100).filter(|&i| parts.timeouts[i]).collect();
            assert_eq!(timeouts, [999, 1999, 2099], "{commands:?}");
            assert!(parts.terminals.iter().all(|&t| !t));
            assert!(parts.rewards.iter().all(|&r| r == 0.0 || r == 1.0));
            for first in [0, 1000, 2000] {
                let xy = parts.observation(first);
                let near = starts.iter().any(|s| {
                    (f64::from(xy[0]) - s[0]).abs() <= 1.0 && (f64::from(xy[1]) - s[1]).abs() <= 1.0
                });
                assert!(near, "{commands:?}: episode start {:?}", &xy[..2]);
            }
        }
    }

    #[test]
    fn only_d4rl_ant_mazes_are_collected_in() {
        for env in ["AntMaze_UMaze-v5", "Hopper-v5"] {
            assert!(collection_maze(env).is_err(), "{env}");
        }
    }
}
