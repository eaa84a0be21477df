//! Ant-v5 (Gymnasium 1.4.0, `ant_v5.py`): a four-legged robot walking forward in 3-D.
//!
//! Observation (105): `qpos[2..]` (height, orientation, joint angles), `qvel`, then the
//! external contact forces `cfrc_ext` of every body but the world, clipped to the contact force
//! range (27 without them). Reward: `forward_reward_weight · ẋ + healthy_reward · healthy −
//! (ctrl_cost + contact_cost)`, with ẋ the velocity of the torso frame (`xpos` of body 1), the
//! control cost `ctrl_cost_weight · Σ a²` in f32 (the action's type, as NumPy computes it) and
//! the contact cost `contact_cost_weight · Σ clip(cfrc_ext)²` over all bodies, the world
//! included, in f64. Terminates when unhealthy: a non-finite state, or torso height outside the
//! closed z range.

use super::Data;
use super::numpy_sum::{pairwise_sum, sum_of_squares_f32};

/// The Gymnasium environment id.
pub(super) const ID: &str = "Ant-v5";
/// The model file inside Gymnasium's assets directory.
pub(super) const XML_FILE: &str = "ant.xml";

/// Ant-v5's parameters; `Default` gives Gymnasium's defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct AntConfig {
    /// MuJoCo steps per environment step (`frame_skip`, 5).
    pub frame_skip: usize,
    /// Weight of the forward velocity in the reward (`forward_reward_weight`, 1).
    pub forward_reward_weight: f64,
    /// Weight of the squared action in the cost (`ctrl_cost_weight`, 0.5), applied in f32.
    pub ctrl_cost_weight: f32,
    /// Weight of the squared clipped contact forces in the cost (`contact_cost_weight`, 5e-4).
    pub contact_cost_weight: f64,
    /// Reward for each step the robot is healthy (`healthy_reward`, 1).
    pub healthy_reward: f64,
    /// The body whose frame position gives the forward velocity (`main_body`, 1: the torso).
    pub main_body: usize,
    /// Closed range for the torso height `qpos[2]` (`healthy_z_range`, [0.2, 1]).
    pub healthy_z_range: (f64, f64),
    /// Range the contact forces are clipped to (`contact_force_range`, [-1, 1]).
    pub contact_force_range: (f64, f64),
    /// Reset noise: half-width of the uniform noise on `qpos` and standard deviation of the
    /// normal noise on `qvel` (`reset_noise_scale`, 0.1).
    pub reset_noise_scale: f64,
    /// Append the clipped contact forces to the observation
    /// (`include_cfrc_ext_in_observation`, true). The contact cost counts them either way.
    pub include_cfrc_ext_in_observation: bool,
}

impl Default for AntConfig {
    fn default() -> Self {
        Self {
            frame_skip: 5,
            forward_reward_weight: 1.0,
            ctrl_cost_weight: 0.5,
            contact_cost_weight: 5e-4,
            healthy_reward: 1.0,
            main_body: 1,
            healthy_z_range: (0.2, 1.0),
            contact_force_range: (-1.0, 1.0),
            reset_noise_scale: 0.1,
            include_cfrc_ext_in_observation: true,
        }
    }
}

/// `qpos[2..]`, `qvel`, and (when included) six clipped contact-force components for each body
/// but the world.
pub(super) fn obs_dim(config: &AntConfig, nq: usize, nv: usize, nbody: usize) -> usize {
    let forces = if config.include_cfrc_ext_in_observation {
        6 * (nbody - 1)
    } else {
        0
    };
    nq - 2 + nv + forces
}

pub(super) fn main_body_x(config: &AntConfig, data: &Data) -> f64 {
    data.xpos()[config.main_body][0]
}

fn clipped_contact_forces(config: &AntConfig, data: &Data) -> impl Iterator<Item = f64> {
    let (low, high) = config.contact_force_range;
    data.cfrc_ext()
        .iter()
        .flatten()
        .map(move |&f| f.clamp(low, high))
}

pub(super) fn observe(config: &AntConfig, data: &Data, observation: &mut Vec<f64>) {
    observation.extend_from_slice(&data.qpos()[2..]);
    observation.extend_from_slice(data.qvel());
    if config.include_cfrc_ext_in_observation {
        observation.extend(clipped_contact_forces(config, data).skip(6));
    }
}

pub(super) fn reward_and_termination(
    config: &AntConfig,
    x_velocity: f64,
    data: &Data,
    action: &[f32],
) -> (f64, bool) {
    let qpos = data.qpos();
    let (min_z, max_z) = config.healthy_z_range;
    let finite = qpos.iter().chain(data.qvel()).all(|s| s.is_finite());
    let healthy = finite && min_z <= qpos[2] && qpos[2] <= max_z;
    let forward_reward = x_velocity * config.forward_reward_weight;
    let healthy_reward = if healthy { config.healthy_reward } else { 0.0 };
    let ctrl_cost = config.ctrl_cost_weight * sum_of_squares_f32(action);
    let squared_forces: Vec<f64> = clipped_contact_forces(config, data)
        .map(|f| f * f)
        .collect();
    let contact_cost = config.contact_cost_weight * pairwise_sum(&squared_forces);
    let reward = (forward_reward + healthy_reward) - (f64::from(ctrl_cost) + contact_cost);
    (reward, !healthy)
}
