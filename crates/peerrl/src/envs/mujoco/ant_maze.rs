//! AntMaze: Gymnasium's Ant in a maze of blocks, walking to a goal (Gymnasium-Robotics 1.4.2,
//! `ant_maze_v5.py` over `maze_v4.py`), step for step.
//!
//! The model is Gymnasium's `ant.xml` with one box per wall cell of the map and a target site
//! appended to its world body, as `Maze.make_maze` writes it; the ant inside is Ant-v5 with its
//! positions kept in the observation and no reset noise. An observation is Gymnasium-Robotics'
//! dictionary flattened as peerrl flattens Minari's goal observations: `achieved_goal` (the
//! torso's x, y), `observation` (Ant's: height, orientation, joint angles, velocities and,
//! unless left out, contact forces), `desired_goal` (the goal's x, y) — so that without contact
//! forces and goal it is D4RL's antmaze state, `qpos` then `qvel`. Reward: 1 within
//! `goal_threshold` of the goal, else 0 (`sparse`), or `exp(−distance)` (`dense`). A continuing task never terminates
//! (a new goal is drawn on arrival when `reset_target` is set); otherwise arrival terminates.
//! Episodes are cut at 700 steps (u-maze) or 1000.
//!
//! Two families of ids. `AntMaze_UMaze-v5`, `AntMaze_Medium-v5`, `AntMaze_Large-v5` are
//! Gymnasium-Robotics' registrations exactly (start and goal drawn from every open cell, goal
//! radius 0.45, continuing, contact forces observed). `antmaze-umaze`, `antmaze-medium` and
//! `antmaze-large` are the offline-RL evaluation tasks of D4RL's `antmaze-*-v2` datasets: the
//! same mazes with D4RL's one start cell and one goal cell, D4RL's goal radius 0.5, an episode
//! that ends on arrival (so its return is 1 for a success and 0 otherwise, the quantity D4RL's
//! normalised score averages), and D4RL's 29-value observation: no contact forces and no goal
//! (D4RL's evaluation goal is fixed, so its policies never see it).
//!
//! Differences from Gymnasium-Robotics, on purpose: starts and goals are drawn from peerrl's own
//! generator, and the red target site is not moved to the goal (it is only drawn, never
//! touched, so the physics is unchanged). From the same state, goal and actions every value is
//! bit-identical to Gymnasium-Robotics' (`tests/mujoco_identity.rs`), except that the dense
//! reward's `exp` may round one unit in the last place differently from NumPy's.

use std::sync::Arc;

use mujoco_rs::wrappers::MjModel;

use super::ant::AntConfig;
use super::{
    ExactStep, Locomotion, LocomotionTask, MujocoError, assets_dir, cached_model,
    check_unit_control_range, to_f32, uniform,
};
use crate::envs::{ANT_MAZE_ENVS, Env, EnvError, PhysicsState, Step};
use crate::rng::{self, Rng};

/// Gymnasium-Robotics' `U_MAZE`: `1` wall, `0` open, `r` start, `g` goal, `c` either.
const U_MAZE: &[&str] = &["11111", "10001", "11101", "10001", "11111"];
const MEDIUM_MAZE: &[&str] = &[
    "11111111", "10011001", "10010001", "11000111", "10010001", "10100101", "10001001", "11111111",
];
const LARGE_MAZE: &[&str] = &[
    "111111111111",
    "100001000001",
    "101101010101",
    "100000010001",
    "101111011101",
    "100101000001",
    "110101010111",
    "100100010001",
    "111111111111",
];

/// How a step is rewarded (`reward_type`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MazeReward {
    /// 1 within the goal radius, 0 elsewhere.
    Sparse,
    /// `exp(−distance to the goal)`.
    Dense,
}

/// An AntMaze task's parameters, named as Gymnasium-Robotics names them.
#[derive(Debug, Clone, PartialEq)]
pub struct AntMazeConfig {
    /// The maze, one string per row: `1` wall, `0` open, `r` start, `g` goal, `c` start or
    /// goal. Without `r`, `g` or `c` cells every open cell is both.
    pub maze_map: Vec<String>,
    /// Side of one cell in metres (`maze_size_scaling`, 4).
    pub maze_size_scaling: f64,
    /// Height of the walls in cells (`maze_height`, 0.5).
    pub maze_height: f64,
    /// Half-width of the uniform noise on the start and goal positions, in cells
    /// (`position_noise_range`, 0.25).
    pub position_noise_range: f64,
    /// Sparse or dense reward (`reward_type`, sparse).
    pub reward_type: MazeReward,
    /// Distance to the goal that counts as reaching it (0.45 in Gymnasium-Robotics, 0.5 in
    /// D4RL).
    pub goal_threshold: f64,
    /// Keep going after reaching the goal instead of terminating (`continuing_task`).
    pub continuing_task: bool,
    /// In a continuing task, draw a new goal on arrival (`reset_target`, false).
    pub reset_target: bool,
    /// The time limit (`max_episode_steps`: 700 for the u-maze, 1000 for the others).
    pub max_episode_steps: usize,
    /// Append the goal to the observation (Gymnasium-Robotics' `desired_goal`); D4RL's
    /// antmaze observations leave it out.
    pub observe_goal: bool,
    /// The ant inside (Ant-v5 with no reset noise).
    pub ant: AntConfig,
}

impl AntMazeConfig {
    /// The parameters of one of [`ANT_MAZE_ENVS`](crate::envs::ANT_MAZE_ENVS), or `None`.
    pub fn by_name(name: &str) -> Option<Self> {
        let (map, d4rl_start_and_goal, max_episode_steps, gymnasium) = match name {
            "AntMaze_UMaze-v5" => (U_MAZE, ((1, 1), (3, 1)), 700, true),
            "AntMaze_Medium-v5" => (MEDIUM_MAZE, ((1, 1), (6, 6)), 1000, true),
            "AntMaze_Large-v5" => (LARGE_MAZE, ((1, 1), (7, 9)), 1000, true),
            "antmaze-umaze" => (U_MAZE, ((1, 1), (3, 1)), 700, false),
            "antmaze-medium" => (MEDIUM_MAZE, ((1, 1), (6, 6)), 1000, false),
            "antmaze-large" => (LARGE_MAZE, ((1, 1), (7, 9)), 1000, false),
            _ => return None,
        };
        let mut maze_map: Vec<String> = map.iter().map(|row| (*row).to_owned()).collect();
        if !gymnasium {
            let ((start_row, start_col), (goal_row, goal_col)) = d4rl_start_and_goal;
            maze_map[start_row].replace_range(start_col..=start_col, "r");
            maze_map[goal_row].replace_range(goal_col..=goal_col, "g");
        }
        Some(Self {
            maze_map,
            maze_size_scaling: 4.0,
            maze_height: 0.5,
            position_noise_range: 0.25,
            reward_type: MazeReward::Sparse,
            goal_threshold: if gymnasium { 0.45 } else { 0.5 },
            continuing_task: gymnasium,
            reset_target: false,
            max_episode_steps,
            observe_goal: gymnasium,
            ant: AntConfig {
                reset_noise_scale: 0.0,
                include_cfrc_ext_in_observation: gymnasium,
                ..AntConfig::default()
            },
        })
    }
}

/// The cells of a parsed map, as the x, y of their centres.
#[derive(Debug, Clone, PartialEq)]
struct Maze {
    /// Row, column and centre of each wall cell.
    walls: Vec<(usize, usize, [f64; 2])>,
    goals: Vec<[f64; 2]>,
    starts: Vec<[f64; 2]>,
}

impl Maze {
    /// Reads the map as `Maze.make_maze` does, including its rules for maps without start or
    /// goal cells.
    fn parse(env: &'static str, config: &AntMazeConfig) -> Result<Self, MujocoError> {
        let bad = |reason: String| MujocoError::BadMaze { env, reason };
        let rows = &config.maze_map;
        let width = rows.first().map_or(0, |row| row.len());
        if width == 0 {
            return Err(bad("the maze map has no cells".to_owned()));
        }
        let scaling = config.maze_size_scaling;
        let x_center = width as f64 / 2.0 * scaling;
        let y_center = rows.len() as f64 / 2.0 * scaling;
        let mut maze = Maze {
            walls: Vec::new(),
            goals: Vec::new(),
            starts: Vec::new(),
        };
        let (mut either, mut open) = (Vec::new(), Vec::new());
        for (i, row) in rows.iter().enumerate() {
            if row.len() != width {
                return Err(bad(format!(
                    "row {i} has {} cells, row 0 has {width}",
                    row.len()
                )));
            }
            for (j, cell) in row.chars().enumerate() {
                let x = (j as f64 + 0.5) * scaling - x_center;
                let y = y_center - (i as f64 + 0.5) * scaling;
                match cell {
                    '1' => maze.walls.push((i, j, [x, y])),
                    'r' => maze.starts.push([x, y]),
                    'g' => maze.goals.push([x, y]),
                    'c' => either.push([x, y]),
                    '0' => open.push([x, y]),
                    other => {
                        return Err(bad(format!(
                            "row {i}, column {j}: `{other}` is not a cell (1, 0, r, g or c)"
                        )));
                    }
                }
            }
        }
        if maze.goals.is_empty() && maze.starts.is_empty() && either.is_empty() {
            either = open;
        } else if maze.starts.is_empty() && either.is_empty() {
            maze.starts = open;
        } else if maze.goals.is_empty() && either.is_empty() {
            maze.goals = open;
        }
        maze.goals.extend_from_slice(&either);
        maze.starts.extend_from_slice(&either);
        let noise = 2f64.sqrt() * config.position_noise_range * scaling;
        for goal in &maze.goals {
            if !maze
                .starts
                .iter()
                .any(|start| distance(start, goal) > 0.5 * scaling + noise)
            {
                return Err(bad(format!(
                    "no start cell lies more than half a cell from the goal cell at {goal:?}"
                )));
            }
        }
        if maze.goals.is_empty() {
            return Err(bad("the maze has no open cell".to_owned()));
        }
        Ok(maze)
    }

    /// `ant.xml` with a box for each wall and the target site appended to its world body, the
    /// elements and attributes `Maze.make_maze` writes, in its order.
    fn model_xml(&self, ant_xml: &str, config: &AntMazeConfig) -> Option<String> {
        let scaling = config.maze_size_scaling;
        let half_height = config.maze_height / 2.0 * scaling;
        let mut added = String::new();
        for &(i, j, [x, y]) in &self.walls {
            added.push_str(&format!(
                "<geom name=\"block_{i}_{j}\" pos=\"{x} {y} {half_height}\" size=\"{} {} \
                 {half_height}\" type=\"box\" material=\"\" contype=\"1\" conaffinity=\"1\" \
                 rgba=\"0.7 0.5 0.3 1.0\" />\n",
                0.5 * scaling,
                0.5 * scaling,
            ));
        }
        added.push_str(&format!(
            "<site name=\"target\" pos=\"0 0 {half_height}\" size=\"{}\" rgba=\"1 0 0 0.7\" \
             type=\"sphere\" />\n",
            0.2 * scaling
        ));
        let end = ant_xml.rfind("</worldbody>")?;
        Some(format!("{}{added}{}", &ant_xml[..end], &ant_xml[end..]))
    }
}

impl Maze {
    /// Row and column of the cell holding `xy` (`Maze.cell_xy_to_rowcol`), if inside the map.
    fn cell_of(config: &AntMazeConfig, xy: [f64; 2]) -> Option<(usize, usize)> {
        let scaling = config.maze_size_scaling;
        let rows = config.maze_map.len();
        let columns = config.maze_map[0].len();
        let i = ((rows as f64 / 2.0 * scaling - xy[1]) / scaling).floor();
        let j = ((xy[0] + columns as f64 / 2.0 * scaling) / scaling).floor();
        let inside = (0.0..rows as f64).contains(&i) && (0.0..columns as f64).contains(&j);
        inside.then_some((i as usize, j as usize))
    }

    fn center(config: &AntMazeConfig, (i, j): (usize, usize)) -> [f64; 2] {
        let scaling = config.maze_size_scaling;
        let x_center = config.maze_map[0].len() as f64 / 2.0 * scaling;
        let y_center = config.maze_map.len() as f64 / 2.0 * scaling;
        [
            (j as f64 + 0.5) * scaling - x_center,
            y_center - (i as f64 + 0.5) * scaling,
        ]
    }

    fn is_open(config: &AntMazeConfig, (i, j): (usize, usize)) -> bool {
        config.maze_map[i].as_bytes()[j] != b'1'
    }

    /// The next point to head for on a shortest path of open cells (4-connected) from the cell
    /// of `from` to the cell of `to`: the centre of the next cell, or `to` itself once in its
    /// cell (or when no path exists, e.g. from inside a wall).
    fn waypoint(config: &AntMazeConfig, from: [f64; 2], to: [f64; 2]) -> [f64; 2] {
        let (Some(start), Some(goal)) = (Self::cell_of(config, from), Self::cell_of(config, to))
        else {
            return to;
        };
        if start == goal || !Self::is_open(config, start) {
            return to;
        }
        let (rows, columns) = (config.maze_map.len(), config.maze_map[0].len());
        // Breadth-first from the goal, so each cell learns its next step towards it.
        let mut next = vec![None; rows * columns];
        let mut queue = std::collections::VecDeque::from([goal]);
        next[goal.0 * columns + goal.1] = Some(goal);
        while let Some((i, j)) = queue.pop_front() {
            if (i, j) == start {
                break;
            }
            let neighbours = [
                (i.wrapping_sub(1), j),
                (i + 1, j),
                (i, j.wrapping_sub(1)),
                (i, j + 1),
            ];
            for (ni, nj) in neighbours {
                if ni < rows
                    && nj < columns
                    && next[ni * columns + nj].is_none()
                    && Self::is_open(config, (ni, nj))
                {
                    next[ni * columns + nj] = Some((i, j));
                    queue.push_back((ni, nj));
                }
            }
        }
        match next[start.0 * columns + start.1] {
            Some(step) if step == goal => to,
            Some(step) => Self::center(config, step),
            None => to,
        }
    }
}

fn distance(a: &[f64; 2], b: &[f64; 2]) -> f64 {
    let (dx, dy) = (a[0] - b[0], a[1] - b[1]);
    (dx * dx + dy * dy).sqrt()
}

/// An AntMaze environment: the ant, the maze, the goal and the step count.
pub struct AntMaze {
    id: &'static str,
    config: AntMazeConfig,
    maze: Maze,
    ant: Locomotion,
    goal: [f64; 2],
    steps: usize,
    rng: Rng,
}

impl std::fmt::Debug for AntMaze {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AntMaze")
            .field("id", &self.id)
            .field("goal", &self.goal)
            .field("steps", &self.steps)
            .finish_non_exhaustive()
    }
}

impl AntMaze {
    /// The environment called `id` with parameters `config`, its model built from Gymnasium's
    /// `ant.xml` in [`assets_dir`] (once per process and maze).
    pub fn new(id: &'static str, config: AntMazeConfig) -> Result<Self, MujocoError> {
        let maze = Maze::parse(id, &config)?;
        let ant_path = assets_dir().join("ant.xml");
        let key = format!(
            "{}#maze={}/{}/{}",
            ant_path.display(),
            config.maze_map.join(","),
            config.maze_size_scaling,
            config.maze_height
        );
        let model = cached_model(&key, || {
            let path = ant_path.display().to_string();
            let ant_xml = std::fs::read_to_string(&ant_path)
                .map_err(|_| MujocoError::MissingModel { path: path.clone() })?;
            let xml = maze
                .model_xml(&ant_xml, &config)
                .ok_or_else(|| MujocoError::BadModel {
                    path: path.clone(),
                    reason: "no </worldbody> to add the maze to".to_owned(),
                })?;
            let model = MjModel::from_xml_string(&xml).map_err(|e| MujocoError::BadModel {
                path,
                reason: e.to_string(),
            })?;
            check_unit_control_range(id, &model)?;
            Ok(model)
        })?;
        let ant =
            Locomotion::with_model(LocomotionTask::Ant(config.ant.clone()), Arc::clone(&model));
        let goal = maze.goals[0];
        Ok(Self {
            id,
            config,
            maze,
            ant,
            goal,
            steps: 0,
            rng: rng::seeded(0),
        })
    }

    /// One of [`ANT_MAZE_ENVS`](crate::envs::ANT_MAZE_ENVS) with its parameters.
    pub fn by_name(name: &str) -> Result<Self, EnvError> {
        let (id, config) = ANT_MAZE_ENVS
            .iter()
            .find(|&&id| id == name)
            .and_then(|&id| Some((id, AntMazeConfig::by_name(id)?)))
            .ok_or_else(|| EnvError::unknown_env(name))?;
        Ok(Self::new(id, config)?)
    }

    /// The task's parameters.
    pub fn config(&self) -> &AntMazeConfig {
        &self.config
    }

    /// The goal's x, y.
    pub fn goal(&self) -> [f64; 2] {
        self.goal
    }

    /// The torso's x, y.
    pub fn position(&self) -> [f64; 2] {
        self.achieved_goal()
    }

    /// Centres of the open cells, row by row.
    pub fn open_cells(&self) -> Vec<[f64; 2]> {
        let config = &self.config;
        (0..config.maze_map.len())
            .flat_map(|i| (0..config.maze_map[i].len()).map(move |j| (i, j)))
            .filter(|&cell| Maze::is_open(config, cell))
            .map(|cell| Maze::center(config, cell))
            .collect()
    }

    /// Where to head next to reach `target` through the maze: the centre of the next cell on a
    /// shortest path of open cells, or `target` itself once in its cell.
    pub fn waypoint(&self, target: [f64; 2]) -> [f64; 2] {
        Maze::waypoint(&self.config, self.achieved_goal(), target)
    }

    /// Start a new episode with the ant at rest in its initial pose at `start` (x, y) and the
    /// goal at `goal`, returning the observation.
    pub fn start_at(&mut self, start: [f64; 2], goal: [f64; 2]) -> Result<Vec<f64>, MujocoError> {
        let mut qpos = self.ant.initial_qpos();
        qpos[..2].copy_from_slice(&start);
        let qvel = vec![0.0; self.qvel().len()];
        self.set_state(&qpos, &qvel, goal)
    }

    /// The generalised positions (MuJoCo's `qpos`; the first two are the torso's x, y).
    pub fn qpos(&self) -> &[f64] {
        self.ant.qpos()
    }

    /// The generalised velocities (MuJoCo's `qvel`).
    pub fn qvel(&self) -> &[f64] {
        self.ant.qvel()
    }

    /// Start a new episode at exactly this state and goal and return the observation (as
    /// Gymnasium-Robotics' `reset` does after drawing them).
    pub fn set_state(
        &mut self,
        qpos: &[f64],
        qvel: &[f64],
        goal: [f64; 2],
    ) -> Result<Vec<f64>, MujocoError> {
        if let Some(&value) = goal.iter().find(|g| !g.is_finite()) {
            return Err(MujocoError::NonFiniteState {
                env: self.id,
                field: "goal",
                index: usize::from(goal[0].is_finite()),
                value,
            });
        }
        let ant_observation = self.ant.set_state(qpos, qvel)?;
        self.goal = goal;
        self.steps = 0;
        Ok(self.observation(&ant_observation))
    }

    /// `[achieved_goal, observation, desired_goal]`, the goal only when observed.
    fn observation(&self, ant_observation: &[f64]) -> Vec<f64> {
        let mut observation = Vec::with_capacity(self.obs_dim());
        observation.extend_from_slice(&self.ant.qpos()[..2]);
        observation.extend_from_slice(ant_observation);
        if self.config.observe_goal {
            observation.extend_from_slice(&self.goal);
        }
        observation
    }

    fn achieved_goal(&self) -> [f64; 2] {
        [self.ant.qpos()[0], self.ant.qpos()[1]]
    }

    /// A cell centre moved by the position noise.
    fn with_noise(&mut self, mut xy: [f64; 2]) -> [f64; 2] {
        let (range, scaling) = (
            self.config.position_noise_range,
            self.config.maze_size_scaling,
        );
        for v in &mut xy {
            *v += uniform(&mut self.rng, range) * scaling;
        }
        xy
    }

    fn draw_goal(&mut self) -> [f64; 2] {
        use rand::Rng as _;
        let cell = self.maze.goals[self.rng.random_range(0..self.maze.goals.len())];
        self.with_noise(cell)
    }

    /// Apply `action` and advance one step, returning Gymnasium-Robotics' f64 values.
    ///
    /// # Panics
    ///
    /// Panics when `action.len()` differs from [`Env::act_dim`].
    pub fn step_exact(&mut self, action: &[f32]) -> ExactStep {
        let ant_observation = self.ant.step_exact(action).observation;
        let observation = self.observation(&ant_observation);
        let to_goal = distance(&self.achieved_goal(), &self.goal);
        let reached = to_goal <= self.config.goal_threshold;
        let reward = match self.config.reward_type {
            MazeReward::Sparse => f64::from(u8::from(reached)),
            MazeReward::Dense => (-to_goal).exp(),
        };
        if self.config.continuing_task && self.config.reset_target && self.maze.goals.len() > 1 {
            while distance(&self.achieved_goal(), &self.goal) <= self.config.goal_threshold {
                self.goal = self.draw_goal();
            }
        }
        self.steps += 1;
        ExactStep {
            observation,
            reward,
            terminated: reached && !self.config.continuing_task,
            truncated: self.steps >= self.config.max_episode_steps,
            success: reached,
        }
    }
}

impl Env for AntMaze {
    fn obs_dim(&self) -> usize {
        2 + self.ant.obs_dim() + if self.config.observe_goal { 2 } else { 0 }
    }

    fn act_dim(&self) -> usize {
        self.ant.act_dim()
    }

    fn max_episode_steps(&self) -> usize {
        self.config.max_episode_steps
    }

    fn reset(&mut self, seed: u64) -> Vec<f32> {
        use rand::Rng as _;
        self.rng = rng::seeded(seed);
        let goal = self.draw_goal();
        let scaling = self.config.maze_size_scaling;
        let mut start = goal;
        while distance(&start, &goal) <= 0.5 * scaling {
            start = self.maze.starts[self.rng.random_range(0..self.maze.starts.len())];
        }
        let start = self.with_noise(start);
        let observation = self
            .start_at(start, goal)
            .expect("the model's own initial state and a drawn goal are finite");
        to_f32(&observation)
    }

    fn step(&mut self, action: &[f32]) -> Step {
        self.step_exact(action).rounded()
    }

    fn physics_state(&self) -> Option<PhysicsState> {
        Some(self.ant.state_with_goal(self.goal))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dimensions_and_time_limits_match_gymnasium_robotics() {
        let dims = super::super::dimensions(ANT_MAZE_ENVS, |id| AntMaze::by_name(id).unwrap());
        assert_eq!(
            dims,
            [
                (109, 8, 700),
                (109, 8, 1000),
                (109, 8, 1000),
                (29, 8, 700),
                (29, 8, 1000),
                (29, 8, 1000)
            ]
        );
    }

    #[test]
    fn maze_cells_are_where_gymnasium_robotics_puts_them() {
        let config = AntMazeConfig::by_name("antmaze-umaze").unwrap();
        let maze = Maze::parse("antmaze-umaze", &config).unwrap();
        assert_eq!(maze.walls.len(), 25 - 7);
        assert_eq!(maze.starts, [[-4.0, 4.0]]);
        assert_eq!(maze.goals, [[-4.0, -4.0]]);
        let everywhere = Maze::parse(
            "AntMaze_UMaze-v5",
            &AntMazeConfig::by_name("AntMaze_UMaze-v5").unwrap(),
        )
        .unwrap();
        assert_eq!(everywhere.goals.len(), 7);
        assert_eq!(everywhere.starts, everywhere.goals);
    }

    #[test]
    fn reset_starts_in_the_start_cell_and_draws_the_goal_near_its_cell() {
        let mut env = AntMaze::by_name("antmaze-medium").unwrap();
        for seed in 0..20 {
            let observation = env.reset(seed);
            let (x, y) = (f64::from(observation[0]), f64::from(observation[1]));
            // Cell (1, 1) is centred at (−10, 10), cell (6, 6) at (10, −10); noise ±1 each
            // way.
            assert!(
                (x + 10.0).abs() <= 1.0 && (y - 10.0).abs() <= 1.0,
                "start {x}, {y}"
            );
            let [gx, gy] = env.goal();
            assert!(
                (gx - 10.0).abs() <= 1.0 && (gy + 10.0).abs() <= 1.0,
                "goal {gx}, {gy}"
            );
            assert_eq!(observation[2], env.qpos()[2] as f32);
        }
        assert_eq!(env.reset(3), env.reset(3));
    }

    #[test]
    fn arrival_rewards_one_and_ends_only_a_non_continuing_task() {
        for (id, terminates) in [("antmaze-umaze", true), ("AntMaze_UMaze-v5", false)] {
            let mut env = AntMaze::by_name(id).unwrap();
            env.reset(0);
            let (qpos, qvel) = (env.qpos().to_vec(), env.qvel().to_vec());
            // 0.48 from the torso: inside D4RL's 0.5, outside Gymnasium-Robotics' 0.45.
            let goal = [qpos[0] + 0.48, qpos[1]];
            env.set_state(&qpos, &qvel, goal).unwrap();
            let step = env.step_exact(&[0.0; 8]);
            let inside = distance(&env.achieved_goal(), &goal) <= env.config().goal_threshold;
            assert_eq!(inside, terminates, "{id}");
            assert_eq!(step.reward, f64::from(u8::from(inside)), "{id}");
            assert_eq!(
                (step.terminated, step.success),
                (terminates, inside),
                "{id}"
            );
        }
    }

    #[test]
    fn waypoints_follow_the_shortest_path_through_the_maze() {
        let config = AntMazeConfig::by_name("antmaze-umaze").unwrap();
        let goal = [-4.0, -4.0];
        // Round the U: (1, 1) → (1, 2) → (1, 3) → (2, 3) → (3, 3) → (3, 2) → (3, 1).
        let path = [
            ([-4.2, 4.3], [0.0, 4.0]),
            ([0.5, 3.9], [4.0, 4.0]),
            ([4.0, 4.0], [4.0, 0.0]),
            ([3.6, 0.2], [4.0, -4.0]),
            ([4.1, -4.4], [0.0, -4.0]),
            ([0.3, -3.8], goal),
            ([-3.0, -4.5], goal),
        ];
        for (from, expected) in path {
            assert_eq!(
                Maze::waypoint(&config, from, goal),
                expected,
                "from {from:?}"
            );
        }
        let env = AntMaze::by_name("antmaze-umaze").unwrap();
        assert_eq!(env.open_cells().len(), 7);
    }

    #[test]
    fn a_maze_without_far_enough_starts_is_refused() {
        let mut config = AntMazeConfig::by_name("antmaze-umaze").unwrap();
        config.maze_map = vec!["111".into(), "1c1".into(), "111".into()];
        let message = AntMaze::new("antmaze-umaze", config)
            .unwrap_err()
            .to_string();
        assert!(message.contains("no start cell"), "{message}");
    }
}
