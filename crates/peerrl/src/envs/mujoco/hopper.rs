//! Hopper-v5 (Gymnasium 1.4.0, `hopper_v5.py`): a one-legged robot hopping forward.
//!
//! Observation (11): `qpos[1..]` (height, angles) then `qvel` clipped to [-10, 10].
//! Reward: `forward_reward_weight · ẋ + healthy_reward · healthy − ctrl_cost_weight · Σ a²`,
//! where the control cost is computed in f32 (the action's type, as NumPy does) and the rest
//! in f64. Terminates when unhealthy: any of `qpos[2..]`, `qvel` outside the state range, the
//! height outside the z range, or the torso angle outside the angle range.

use super::Data;
use super::numpy_sum::sum_of_squares_f32;

/// The Gymnasium environment id.
pub(super) const ID: &str = "Hopper-v5";
/// The model file inside Gymnasium's assets directory.
pub(super) const XML_FILE: &str = "hopper.xml";

/// Hopper-v5's parameters; `Default` gives Gymnasium's defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct HopperConfig {
    /// MuJoCo steps per environment step (`frame_skip`, 4).
    pub frame_skip: usize,
    /// Weight of the forward velocity in the reward (`forward_reward_weight`, 1).
    pub forward_reward_weight: f64,
    /// Weight of the squared action in the cost (`ctrl_cost_weight`, 1e-3), applied in f32.
    pub ctrl_cost_weight: f32,
    /// Reward for each step the robot is healthy (`healthy_reward`, 1).
    pub healthy_reward: f64,
    /// Open range for `qpos[2..]` and `qvel` (`healthy_state_range`, (-100, 100)).
    pub healthy_state_range: (f64, f64),
    /// Open range for the torso height `qpos[1]` (`healthy_z_range`, (0.7, ∞)).
    pub healthy_z_range: (f64, f64),
    /// Open range for the torso angle `qpos[2]` (`healthy_angle_range`, (-0.2, 0.2)).
    pub healthy_angle_range: (f64, f64),
    /// Half-width of the uniform reset noise on `qpos` and `qvel` (`reset_noise_scale`, 5e-3).
    pub reset_noise_scale: f64,
}

impl Default for HopperConfig {
    fn default() -> Self {
        Self {
            frame_skip: 4,
            forward_reward_weight: 1.0,
            ctrl_cost_weight: 1e-3,
            healthy_reward: 1.0,
            healthy_state_range: (-100.0, 100.0),
            healthy_z_range: (0.7, f64::INFINITY),
            healthy_angle_range: (-0.2, 0.2),
            reset_noise_scale: 5e-3,
        }
    }
}

fn inside((low, high): (f64, f64), x: f64) -> bool {
    low < x && x < high
}

fn is_healthy(config: &HopperConfig, data: &Data) -> bool {
    let qpos = data.qpos();
    let state = qpos[2..].iter().chain(data.qvel());
    state
        .into_iter()
        .all(|&s| inside(config.healthy_state_range, s))
        && inside(config.healthy_z_range, qpos[1])
        && inside(config.healthy_angle_range, qpos[2])
}

pub(super) fn reward_and_termination(
    config: &HopperConfig,
    x_velocity: f64,
    data: &Data,
    action: &[f32],
) -> (f64, bool) {
    let healthy = is_healthy(config, data);
    let forward_reward = config.forward_reward_weight * x_velocity;
    let healthy_reward = if healthy { config.healthy_reward } else { 0.0 };
    let ctrl_cost = config.ctrl_cost_weight * sum_of_squares_f32(action);
    let reward = (forward_reward + healthy_reward) - f64::from(ctrl_cost);
    (reward, !healthy)
}
