//! Walker2d-v5 (Gymnasium 1.4.0, `walker2d_v5.py`, model `walker2d_v5.xml`): a two-legged
//! planar robot walking forward.
//!
//! Observation (17): `qpos[1..]` (height, angles) then `qvel` clipped to [-10, 10].
//! Reward: `forward_reward_weight · ẋ + healthy_reward · healthy − ctrl_cost_weight · Σ a²`,
//! the control cost in f32 as NumPy computes it with f32 actions. Terminates when unhealthy:
//! torso height outside the z range or torso angle outside the angle range.

use super::Data;
use super::numpy_sum::sum_of_squares_f32;

/// The Gymnasium environment id.
pub(super) const ID: &str = "Walker2d-v5";
/// The model file inside Gymnasium's assets directory (v5 gives both feet the same friction).
pub(super) const XML_FILE: &str = "walker2d_v5.xml";

/// Walker2d-v5's parameters; `Default` gives Gymnasium's defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct Walker2dConfig {
    /// MuJoCo steps per environment step (`frame_skip`, 4).
    pub frame_skip: usize,
    /// Weight of the forward velocity in the reward (`forward_reward_weight`, 1).
    pub forward_reward_weight: f64,
    /// Weight of the squared action in the cost (`ctrl_cost_weight`, 1e-3), applied in f32.
    pub ctrl_cost_weight: f32,
    /// Reward for each step the robot is healthy (`healthy_reward`, 1).
    pub healthy_reward: f64,
    /// Open range for the torso height `qpos[1]` (`healthy_z_range`, (0.8, 2)).
    pub healthy_z_range: (f64, f64),
    /// Open range for the torso angle `qpos[2]` (`healthy_angle_range`, (-1, 1)).
    pub healthy_angle_range: (f64, f64),
    /// Half-width of the uniform reset noise on `qpos` and `qvel` (`reset_noise_scale`, 5e-3).
    pub reset_noise_scale: f64,
}

impl Default for Walker2dConfig {
    fn default() -> Self {
        Self {
            frame_skip: 4,
            forward_reward_weight: 1.0,
            ctrl_cost_weight: 1e-3,
            healthy_reward: 1.0,
            healthy_z_range: (0.8, 2.0),
            healthy_angle_range: (-1.0, 1.0),
            reset_noise_scale: 5e-3,
        }
    }
}

fn inside((low, high): (f64, f64), x: f64) -> bool {
    low < x && x < high
}

pub(super) fn reward_and_termination(
    config: &Walker2dConfig,
    x_velocity: f64,
    data: &Data,
    action: &[f32],
) -> (f64, bool) {
    let qpos = data.qpos();
    let healthy =
        inside(config.healthy_z_range, qpos[1]) && inside(config.healthy_angle_range, qpos[2]);
    let forward_reward = config.forward_reward_weight * x_velocity;
    let healthy_reward = if healthy { config.healthy_reward } else { 0.0 };
    let ctrl_cost = config.ctrl_cost_weight * sum_of_squares_f32(action);
    let reward = (forward_reward + healthy_reward) - f64::from(ctrl_cost);
    (reward, !healthy)
}
