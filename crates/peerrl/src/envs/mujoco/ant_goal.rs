//! AntGoal: Ant-v5 on open ground walking to goals, the task the low-level controller of
//! peerrl's AntMaze datasets is trained on.
//!
//! D4RL collected its AntMaze datasets with a goal-reaching ant policy trained with SAC on open
//! ground and steered through the maze by waypoints; this is that training task, peerrl's own
//! (it is not a Gymnasium environment). Observation (29): Ant's own (height, orientation, joint
//! angles, velocities; no contact forces), then the goal relative to the torso in the torso's
//! heading frame ([`goal_in_heading_frame`]) — the same layout the collector feeds with the next
//! waypoint. Reward: Ant-v5's with the forward velocity replaced by the velocity towards the
//! goal, weighted as Minari's GoalReachAnt weights it: `goal_velocity_weight · v_goal +
//! healthy_reward − ctrl_cost`. A goal within `goal_radius` is reached (the step's `success`)
//! and a new one is drawn; the episode terminates when Ant-v5 would (torso height outside its
//! healthy range; `terminate_when_unhealthy`) or the torso is upside down, and is cut at
//! `max_episode_steps`.
//!
//! Goals are drawn in a sector ahead of the torso (`goal_cone`), not all around it: a goal as
//! likely behind as ahead makes every gait worth nothing on average until the policy can tell
//! them apart, and SAC settles on standing (healthy reward minus a small control cost; peerrl's
//! runs with goals all around, in world or heading axes, stood still for 220k–600k steps). With
//! goals ahead, walking forward pays from the start and steering is learnt from the goals to
//! the sides — what the maze asks of it, whose waypoints turn by at most a right angle. The
//! velocity weight of 10 makes walking pay: at Ant-v5's weight of 1, walking at a few tenths of
//! a metre a second earns less than its control cost, and peerrl's runs crawled or stood. With
//! it, SAC walks by about 300k steps, but on its back as often as not unless an upside-down
//! torso ends the episode (`upside_down_is_unhealthy`; docs/results.md, AntMaze).

use super::ant::AntConfig;
use super::numpy_sum::sum_of_squares_f32;
use super::{ExactStep, Locomotion, LocomotionTask, to_f32, uniform};
use crate::envs::{Env, EnvError, PhysicsState, Step};
use crate::rng::{self, Rng};

/// AntGoal's parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct AntGoalConfig {
    /// Goals are drawn at a distance uniform between `min_goal_distance` and this (metres) ...
    pub goal_range: f64,
    /// ... from the torso ...
    pub min_goal_distance: f64,
    /// ... at a bearing uniform within this many radians either side of its heading (π: all
    /// around).
    pub goal_cone: f64,
    /// Distance at which a goal counts as reached.
    pub goal_radius: f64,
    /// The time limit.
    pub max_episode_steps: usize,
    /// Weight of the velocity towards the goal in the reward (Minari's GoalReachAnt, the
    /// controller of its AntMaze datasets, uses 10 for Ant-v5's forward weight of 1).
    pub goal_velocity_weight: f64,
    /// End the episode when the torso leaves its healthy height range, as Ant-v5 does; off,
    /// the healthy reward is paid every step and only a non-finite state ends the episode.
    pub terminate_when_unhealthy: bool,
    /// Count a torso turned upside down (its z axis pointing below the horizon) as unhealthy
    /// too: Ant-v5's height range alone lets a flipped ant, whose torso rests at about 0.26,
    /// go on.
    pub upside_down_is_unhealthy: bool,
    /// The ant (Ant-v5's defaults, contact forces left out of the observation).
    pub ant: AntConfig,
}

impl Default for AntGoalConfig {
    fn default() -> Self {
        Self {
            goal_range: 6.0,
            min_goal_distance: 1.0,
            goal_cone: std::f64::consts::FRAC_PI_2,
            goal_radius: 0.5,
            max_episode_steps: 1000,
            goal_velocity_weight: 10.0,
            terminate_when_unhealthy: true,
            upside_down_is_unhealthy: true,
            ant: AntConfig {
                include_cfrc_ext_in_observation: false,
                ..AntConfig::default()
            },
        }
    }
}

/// An AntGoal environment.
pub struct AntGoal {
    config: AntGoalConfig,
    ant: Locomotion,
    goal: [f64; 2],
    steps: usize,
    rng: Rng,
}

impl std::fmt::Debug for AntGoal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AntGoal")
            .field("goal", &self.goal)
            .field("steps", &self.steps)
            .finish_non_exhaustive()
    }
}

impl AntGoal {
    /// The environment with `config`, on Gymnasium's `ant.xml`.
    pub fn new(config: AntGoalConfig) -> Result<Self, EnvError> {
        let ant = Locomotion::new(LocomotionTask::Ant(config.ant.clone()))?;
        Ok(Self {
            config,
            ant,
            goal: [0.0; 2],
            steps: 0,
            rng: rng::seeded(0),
        })
    }

    /// The current goal's x, y.
    pub fn goal(&self) -> [f64; 2] {
        self.goal
    }

    fn position(&self) -> [f64; 2] {
        [self.ant.qpos()[0], self.ant.qpos()[1]]
    }

    fn distance_to_goal(&self) -> f64 {
        let [x, y] = self.position();
        ((self.goal[0] - x).powi(2) + (self.goal[1] - y).powi(2)).sqrt()
    }

    fn draw_goal(&mut self) {
        let [x, y] = self.position();
        let half_span = (self.config.goal_range - self.config.min_goal_distance) / 2.0;
        let distance =
            self.config.min_goal_distance + half_span + uniform(&mut self.rng, half_span);
        let bearing = heading(self.ant.qpos()) + uniform(&mut self.rng, self.config.goal_cone);
        let (sin, cos) = bearing.sin_cos();
        self.goal = [x + distance * cos, y + distance * sin];
    }

    fn observation(&self, ant_observation: &[f64]) -> Vec<f64> {
        let mut observation = ant_observation.to_vec();
        observation.extend_from_slice(&goal_in_heading_frame(self.ant.qpos(), self.goal));
        observation
    }

    /// Apply `action` and advance one step, returning the f64 values.
    pub fn step_exact(&mut self, action: &[f32]) -> ExactStep {
        let before = self.distance_to_goal();
        let ant = self.ant.step_exact(action);
        let towards_goal = (before - self.distance_to_goal()) / self.ant.dt;
        let config = &self.config;
        let upside_down = config.upside_down_is_unhealthy && torso_up(self.ant.qpos()) < 0.0;
        let terminated = if config.terminate_when_unhealthy {
            ant.terminated || upside_down
        } else {
            !ant.observation.iter().all(|value| value.is_finite())
        };
        let healthy_reward = if terminated {
            0.0
        } else {
            config.ant.healthy_reward
        };
        let reward = config.goal_velocity_weight * towards_goal + healthy_reward
            - f64::from(config.ant.ctrl_cost_weight * sum_of_squares_f32(action));
        let reached = self.distance_to_goal() <= self.config.goal_radius;
        if reached {
            self.draw_goal();
        }
        self.steps += 1;
        ExactStep {
            observation: self.observation(&ant.observation),
            reward,
            terminated,
            truncated: self.steps >= self.config.max_episode_steps,
            success: reached,
        }
    }
}

/// `goal − xy` rotated into the torso's heading frame (x ahead, y to the left), from the ant's
/// `qpos` (x, y, z, then the torso's quaternion w, x, y, z): the goal part of AntGoal's
/// observation, and of the collector's policy input.
pub fn goal_in_heading_frame(qpos: &[f64], goal: [f64; 2]) -> [f64; 2] {
    let (dx, dy) = (goal[0] - qpos[0], goal[1] - qpos[1]);
    let (sin, cos) = heading(qpos).sin_cos();
    [cos * dx + sin * dy, cos * dy - sin * dx]
}

/// The vertical component of the torso's z axis (1 upright, −1 upside down), from `qpos`.
fn torso_up(qpos: &[f64]) -> f64 {
    let (x, y) = (qpos[4], qpos[5]);
    1.0 - 2.0 * (x * x + y * y)
}

/// The torso's yaw: the angle of its x axis projected on the ground, from world x.
fn heading(qpos: &[f64]) -> f64 {
    let (w, x, y, z) = (qpos[3], qpos[4], qpos[5], qpos[6]);
    (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
}

impl Env for AntGoal {
    fn obs_dim(&self) -> usize {
        self.ant.obs_dim() + 2
    }

    fn act_dim(&self) -> usize {
        self.ant.act_dim()
    }

    fn max_episode_steps(&self) -> usize {
        self.config.max_episode_steps
    }

    fn reset(&mut self, seed: u64) -> Vec<f32> {
        self.ant.reset(seed);
        self.rng = rng::seeded(seed);
        self.draw_goal();
        self.steps = 0;
        let ant_observation = self.ant.observation.clone();
        to_f32(&self.observation(&ant_observation))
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
    fn observation_ends_with_the_goal_relative_to_the_torso() {
        let mut env = AntGoal::new(AntGoalConfig::default()).unwrap();
        let observation = env.reset(2);
        assert_eq!(
            (observation.len(), env.obs_dim(), env.act_dim()),
            (29, 29, 8)
        );
        let [x, y] = env.position();
        let [gx, gy] = env.goal();
        let [ahead, left] = goal_in_heading_frame(env.ant.qpos(), env.goal());
        assert_eq!(observation[27..], [ahead as f32, left as f32]);
        assert!((gx - x).hypot(gy - y) >= 1.0);
        assert!((ahead.hypot(left) - (gx - x).hypot(gy - y)).abs() < 1e-9);
    }

    #[test]
    fn goals_are_drawn_ahead_of_the_torso_within_the_cone() {
        let config = AntGoalConfig::default();
        let mut env = AntGoal::new(config.clone()).unwrap();
        let mut left_and_right = [false; 2];
        for seed in 0..200 {
            env.reset(seed);
            let [ahead, left] = goal_in_heading_frame(env.ant.qpos(), env.goal());
            let distance = ahead.hypot(left);
            assert!(
                (config.min_goal_distance..=config.goal_range).contains(&distance),
                "{distance}"
            );
            assert!(left.atan2(ahead).abs() <= config.goal_cone + 1e-9);
            left_and_right[usize::from(left > 0.0)] = true;
        }
        assert_eq!(left_and_right, [true, true]);
    }

    #[test]
    fn the_goal_is_seen_in_the_torso_heading_frame() {
        let position = [1.0, 2.0, 0.75];
        let facing = |yaw: f64| {
            let (sin, cos) = (yaw / 2.0).sin_cos();
            [position[0], position[1], position[2], cos, 0.0, 0.0, sin]
        };
        let goal = [3.0, 2.0];
        let close = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).abs() + (a[1] - b[1]).abs() < 1e-12;
        assert!(close(goal_in_heading_frame(&facing(0.0), goal), [2.0, 0.0]));
        // Facing +y, a goal along +x lies to the right.
        let quarter = std::f64::consts::FRAC_PI_2;
        assert!(close(
            goal_in_heading_frame(&facing(quarter), goal),
            [0.0, -2.0]
        ));
        assert!(close(
            goal_in_heading_frame(&facing(-quarter), goal),
            [0.0, 2.0]
        ));
        // Roll leaves the heading as it is.
        let (sin, cos) = (0.3f64).sin_cos();
        let rolled = [1.0, 2.0, 0.75, cos, sin, 0.0, 0.0];
        assert!(close(goal_in_heading_frame(&rolled, goal), [2.0, 0.0]));
    }

    #[test]
    fn walking_towards_the_goal_is_rewarded_and_reaching_it_draws_a_new_one() {
        let mut env = AntGoal::new(AntGoalConfig::default()).unwrap();
        env.reset(0);
        let [x, y] = env.position();
        env.goal = [x + 0.3, y];
        let step = env.step_exact(&[0.0; 8]);
        assert!(step.success);
        assert_ne!(env.goal(), [x + 0.3, y]);
        // A zero action costs nothing: the weighted velocity towards the old goal plus the
        // healthy reward.
        let [x_after, y_after] = env.position();
        let towards_goal = (0.3 - (x + 0.3 - x_after).hypot(y - y_after)) / env.ant.dt;
        let config = AntGoalConfig::default();
        let expected = config.goal_velocity_weight * towards_goal + config.ant.healthy_reward;
        assert!(
            (step.reward - expected).abs() < 1e-9,
            "{} {expected}",
            step.reward
        );
    }

    #[test]
    fn an_upside_down_torso_ends_the_episode_only_when_it_counts_as_unhealthy() {
        let step_upside_down = |upside_down_is_unhealthy| {
            let mut env = AntGoal::new(AntGoalConfig {
                upside_down_is_unhealthy,
                ..AntGoalConfig::default()
            })
            .unwrap();
            env.reset(4);
            // Half a turn about x at a healthy height: the torso's z axis points down.
            let mut qpos = env.ant.qpos().to_vec();
            qpos[2] = 0.5;
            qpos[3..7].copy_from_slice(&[0.0, 1.0, 0.0, 0.0]);
            let qvel = vec![0.0; env.ant.qvel().len()];
            env.ant.set_state(&qpos, &qvel).unwrap();
            assert!(torso_up(env.ant.qpos()) < -0.99);
            env.step_exact(&[0.0; 8]).terminated
        };
        assert!(step_upside_down(true));
        assert!(!step_upside_down(false));
    }

    #[test]
    fn an_unhealthy_torso_ends_the_episode_only_when_asked_to() {
        // No reachable height is healthy, so every step is an unhealthy one.
        let unhealthy = |terminate_when_unhealthy| AntGoalConfig {
            terminate_when_unhealthy,
            ant: AntConfig {
                healthy_z_range: (5.0, 6.0),
                ..AntGoalConfig::default().ant
            },
            ..AntGoalConfig::default()
        };
        let mut ending = AntGoal::new(unhealthy(true)).unwrap();
        let mut continuing = AntGoal::new(unhealthy(false)).unwrap();
        ending.reset(3);
        continuing.reset(3);
        let ended = ending.step_exact(&[0.0; 8]);
        let continued = continuing.step_exact(&[0.0; 8]);
        assert!(ended.terminated && !continued.terminated);
        let healthy_reward = AntGoalConfig::default().ant.healthy_reward;
        assert!((continued.reward - ended.reward - healthy_reward).abs() < 1e-9);
    }
}
