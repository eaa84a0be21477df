//! HalfCheetah-v5 (Gymnasium 1.4.0, `half_cheetah_v5.py`): a planar two-legged runner.
//!
//! Observation (17): `qpos[1..]` then `qvel`, unclipped. Reward:
//! `forward_reward_weight · ẋ − ctrl_cost_weight · Σ a²`, the control cost in f32 as NumPy
//! computes it with f32 actions. Never terminates; only the time limit ends an episode.

use super::numpy_sum::sum_of_squares_f32;

/// The Gymnasium environment id.
pub(super) const ID: &str = "HalfCheetah-v5";
/// The model file inside Gymnasium's assets directory.
pub(super) const XML_FILE: &str = "half_cheetah.xml";

/// HalfCheetah-v5's parameters; `Default` gives Gymnasium's defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct HalfCheetahConfig {
    /// MuJoCo steps per environment step (`frame_skip`, 5).
    pub frame_skip: usize,
    /// Weight of the forward velocity in the reward (`forward_reward_weight`, 1).
    pub forward_reward_weight: f64,
    /// Weight of the squared action in the cost (`ctrl_cost_weight`, 0.1), applied in f32.
    pub ctrl_cost_weight: f32,
    /// Reset noise: half-width of the uniform noise on `qpos` and standard deviation of the
    /// normal noise on `qvel` (`reset_noise_scale`, 0.1).
    pub reset_noise_scale: f64,
}

impl Default for HalfCheetahConfig {
    fn default() -> Self {
        Self {
            frame_skip: 5,
            forward_reward_weight: 1.0,
            ctrl_cost_weight: 0.1,
            reset_noise_scale: 0.1,
        }
    }
}

pub(super) fn reward(config: &HalfCheetahConfig, x_velocity: f64, action: &[f32]) -> f64 {
    let forward_reward = config.forward_reward_weight * x_velocity;
    let ctrl_cost = config.ctrl_cost_weight * sum_of_squares_f32(action);
    forward_reward - f64::from(ctrl_cost)
}
