//! AntGoal: Ant-v5 on open ground walking to goals, the task the low-level controller of
//! peerrl's AntMaze datasets is trained on.
//!
//! D4RL collected its AntMaze datasets with a goal-reaching ant policy trained with SAC on open
//! ground and steered through the maze by waypoints; this is that training task, peerrl's own
//! (it is not a Gymnasium environment). Observation (29): Ant's own (height, orientation, joint
//! angles, velocities; no contact forces), then the goal relative to the torso, `goal − xy` —
//! the same layout the collector feeds with the next waypoint. Reward: Ant-v5's with the forward
//! velocity replaced by the velocity towards the goal, `v_goal + healthy_reward − ctrl_cost`.
//! A goal within `goal_radius` is reached (the step's `success`) and a new one is drawn around
//! the torso; the episode terminates when Ant-v5 would (torso height outside its healthy range)
//! and is cut at `max_episode_steps`.

use super::ant::AntConfig;
use super::numpy_sum::sum_of_squares_f32;
use super::{ExactStep, Locomotion, LocomotionTask, to_f32, uniform};
use crate::envs::{Env, EnvError, PhysicsState, Step};
use crate::rng::{self, Rng};

/// AntGoal's parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct AntGoalConfig {
    /// Goals are drawn uniformly in a square of this half-width around the torso (metres).
    pub goal_range: f64,
    /// ... but at least this far from it.
    pub min_goal_distance: f64,
    /// Distance at which a goal counts as reached.
    pub goal_radius: f64,
    /// The time limit.
    pub max_episode_steps: usize,
    /// The ant (Ant-v5's defaults, contact forces left out of the observation).
    pub ant: AntConfig,
}

impl Default for AntGoalConfig {
    fn default() -> Self {
        Self {
            goal_range: 6.0,
            min_goal_distance: 1.0,
            goal_radius: 0.5,
            max_episode_steps: 1000,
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
        loop {
            let dx = uniform(&mut self.rng, self.config.goal_range);
            let dy = uniform(&mut self.rng, self.config.goal_range);
            if dx.hypot(dy) >= self.config.min_goal_distance {
                self.goal = [x + dx, y + dy];
                return;
            }
        }
    }

    fn observation(&self, ant_observation: &[f64]) -> Vec<f64> {
        let [x, y] = self.position();
        let mut observation = ant_observation.to_vec();
        observation.extend_from_slice(&[self.goal[0] - x, self.goal[1] - y]);
        observation
    }

    /// Apply `action` and advance one step, returning the f64 values.
    pub fn step_exact(&mut self, action: &[f32]) -> ExactStep {
        let before = self.distance_to_goal();
        let ant = self.ant.step_exact(action);
        let towards_goal = (before - self.distance_to_goal()) / self.ant.dt;
        let config = &self.config.ant;
        let healthy = !ant.terminated;
        let reward = towards_goal + if healthy { config.healthy_reward } else { 0.0 }
            - f64::from(config.ctrl_cost_weight * sum_of_squares_f32(action));
        let reached = self.distance_to_goal() <= self.config.goal_radius;
        if reached {
            self.draw_goal();
        }
        self.steps += 1;
        ExactStep {
            observation: self.observation(&ant.observation),
            reward,
            terminated: ant.terminated,
            truncated: self.steps >= self.config.max_episode_steps,
            success: reached,
        }
    }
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
        assert_eq!(observation[27..], [(gx - x) as f32, (gy - y) as f32]);
        assert!((gx - x).hypot(gy - y) >= 1.0);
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
        // Standing still: the velocity term is about zero, the healthy reward remains.
        assert!((step.reward - 1.0).abs() < 0.5, "{}", step.reward);
    }
}
