//! The Adroit hand tasks of D4RL (pen, door, hammer, relocate) as Gymnasium-Robotics 1.4.2
//! defines them (`AdroitHand*-v1`, `adroit_*.py`), step for step.
//!
//! The model is Gymnasium-Robotics' `adroit_*.xml`, with the actuator gains and biases its
//! environments set after loading (wrist ×10, fingers ×1). Actions in [-1, 1] are clipped, then
//! mapped onto each actuator's control range (`mean + a · half-range`), and five MuJoCo steps
//! make one environment step. Each reset draws the task's layout into the model — the pen's
//! target orientation, the door's position, the nail board's height, the ball's and the
//! target's positions — and starts the hand at the model's initial pose. Observations and
//! rewards are v1's, including the dense rewards' current form (the door's and the relocation's
//! distance terms enter with a positive sign, as in Gymnasium-Robotics since 1.2.1); the sparse
//! reward is 10 on success and −0.1 otherwise. v1 never terminates; episodes are cut at 200
//! steps.
//!
//! Norms and dot products follow NumPy's BLAS ([`blas_dot`]), so from the same state, layout and
//! actions every value is bit-identical to Gymnasium-Robotics' — except the hammer's three
//! Euler angles, which NumPy computes with its own vectorised `arctan2` and which may differ from
//! the C library's in the last place. The layouts are drawn from peerrl's own generator.

use std::sync::Arc;

use mujoco_rs::wrappers::mj_model::MjtObjBase as MjtObj;
use mujoco_rs::wrappers::{MjData, MjModel};

use super::numpy_sum::{blas_dot, blas_norm, pairwise_sum};
use super::{ExactStep, MujocoError, cached_model, check_state, read_model_file, to_f32};
use crate::envs::{Env, EnvError, PhysicsState, Step};
use crate::rng::{self, Rng};

/// Gymnasium-Robotics' directory of model files, as `scripts/setup.sh` linked it at build time
/// (or `$PEERRL_GYMNASIUM_ROBOTICS_ASSETS`).
pub const ROBOTICS_ASSETS_DIR_VAR: &str = "PEERRL_GYMNASIUM_ROBOTICS_ASSETS";

fn robotics_assets_dir() -> std::path::PathBuf {
    std::env::var_os(ROBOTICS_ASSETS_DIR_VAR)
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| {
            std::path::PathBuf::from(env!("PEERRL_GYMNASIUM_ROBOTICS_ASSETS_AT_BUILD"))
        })
}

/// Which hand task.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AdroitTask {
    /// Turn a pen to a random target orientation (`AdroitHandPen-v1`).
    Pen,
    /// Undo a latch and swing a door open (`AdroitHandDoor-v1`).
    Door,
    /// Drive a nail into a board with a hammer (`AdroitHandHammer-v1`).
    Hammer,
    /// Carry a ball to a random target position (`AdroitHandRelocate-v1`).
    Relocate,
}

impl AdroitTask {
    fn id(self) -> &'static str {
        match self {
            Self::Pen => "AdroitHandPen-v1",
            Self::Door => "AdroitHandDoor-v1",
            Self::Hammer => "AdroitHandHammer-v1",
            Self::Relocate => "AdroitHandRelocate-v1",
        }
    }

    fn xml_file(self) -> &'static str {
        match self {
            Self::Pen => "adroit_hand/adroit_pen.xml",
            Self::Door => "adroit_hand/adroit_door.xml",
            Self::Hammer => "adroit_hand/adroit_hammer.xml",
            Self::Relocate => "adroit_hand/adroit_relocate.xml",
        }
    }

    /// Length of [`Adroit::layout`]: what a reset draws into the model.
    pub fn layout_len(self) -> usize {
        match self {
            Self::Pen => 4,
            Self::Door | Self::Hammer => 3,
            Self::Relocate => 6,
        }
    }
}

/// How a step is rewarded (`reward_type`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AdroitReward {
    /// The shaped reward of each task.
    Dense,
    /// 10 when the task's success test holds, −0.1 otherwise.
    Sparse,
}

/// An Adroit task's parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct AdroitConfig {
    /// The task.
    pub task: AdroitTask,
    /// Dense or sparse reward (`reward_type`, dense).
    pub reward_type: AdroitReward,
    /// MuJoCo steps per environment step (`frame_skip`, 5).
    pub frame_skip: usize,
    /// The time limit (`max_episode_steps`, 200).
    pub max_episode_steps: usize,
}

impl AdroitConfig {
    /// The parameters of one of [`ADROIT_ENVS`](crate::envs::ADROIT_ENVS), or `None`.
    pub fn by_name(name: &str) -> Option<Self> {
        let task = match name {
            "AdroitHandPen-v1" => AdroitTask::Pen,
            "AdroitHandDoor-v1" => AdroitTask::Door,
            "AdroitHandHammer-v1" => AdroitTask::Hammer,
            "AdroitHandRelocate-v1" => AdroitTask::Relocate,
            _ => return None,
        };
        Some(Self {
            task,
            reward_type: AdroitReward::Dense,
            frame_skip: 5,
            max_episode_steps: 200,
        })
    }
}

/// The model elements one task reads, by id.
#[derive(Debug, Clone, Copy)]
enum Parts {
    Pen {
        target_body: usize,
        object_body: usize,
        eps_ball: usize,
        object_top: usize,
        object_bottom: usize,
        target_top: usize,
        target_bottom: usize,
    },
    Door {
        /// `jnt_dofadr` of the door hinge, which v1 indexes `qpos` with.
        hinge: usize,
        grasp: usize,
        handle: usize,
        door_body: usize,
    },
    Hammer {
        nail: usize,
        grasp: usize,
        hammer_body: usize,
        tool: usize,
        nail_goal: usize,
        board_body: usize,
        nail_sensor: usize,
    },
    Relocate {
        target: usize,
        grasp: usize,
        object_body: usize,
    },
}

/// The id of the model element `name` of `kind`, or a clear error naming the model file.
fn element_id(model: &MjModel, file: &str, kind: MjtObj, name: &str) -> Result<usize, MujocoError> {
    model
        .name_to_id(kind, name)
        .ok_or_else(|| MujocoError::BadModel {
            path: file.to_owned(),
            reason: format!("no {kind:?} named {name}"),
        })
}

impl Parts {
    fn find(task: AdroitTask, model: &MjModel) -> Result<Self, MujocoError> {
        let id = |kind: MjtObj, name: &str| element_id(model, task.xml_file(), kind, name);
        let body = |name| id(MjtObj::mjOBJ_BODY, name);
        let site = |name| id(MjtObj::mjOBJ_SITE, name);
        Ok(match task {
            AdroitTask::Pen => Self::Pen {
                target_body: body("target")?,
                object_body: body("Object")?,
                eps_ball: site("eps_ball")?,
                object_top: site("object_top")?,
                object_bottom: site("object_bottom")?,
                target_top: site("target_top")?,
                target_bottom: site("target_bottom")?,
            },
            AdroitTask::Door => Self::Door {
                hinge: model.jnt_dofadr()[id(MjtObj::mjOBJ_JOINT, "door_hinge")?] as usize,
                grasp: site("S_grasp")?,
                handle: site("S_handle")?,
                door_body: body("frame")?,
            },
            AdroitTask::Hammer => Self::Hammer {
                nail: site("S_target")?,
                grasp: site("S_grasp")?,
                hammer_body: body("Object")?,
                tool: site("tool")?,
                nail_goal: site("nail_goal")?,
                board_body: body("nail_board")?,
                nail_sensor: model.sensor_adr()[id(MjtObj::mjOBJ_SENSOR, "S_nail")?] as usize,
            },
            AdroitTask::Relocate => Self::Relocate {
                target: site("target")?,
                grasp: site("S_grasp")?,
                object_body: body("Object")?,
            },
        })
    }
}

/// The model with the gains and biases the v1 environments set: position servos with gain 10
/// on the wrist (`A_WRJ1`..=`A_WRJ0`) and 1 on the fingers (`A_FFJ3`..=`A_THJ0`).
fn load_model(task: AdroitTask) -> Result<Arc<MjModel>, MujocoError> {
    let path = robotics_assets_dir().join(task.xml_file());
    cached_model(&path.display().to_string(), || {
        let mut model = read_model_file(&path)?;
        for (first, last, gain) in [("A_WRJ1", "A_WRJ0", 10.0), ("A_FFJ3", "A_THJ0", 1.0)] {
            let file = path.display().to_string();
            let actuator = |name: &str| element_id(&model, &file, MjtObj::mjOBJ_ACTUATOR, name);
            let (first, last) = (actuator(first)?, actuator(last)?);
            // SAFETY: only parameter values change; no size, address or count does.
            let raw = unsafe { model.ffi_mut() };
            let stride = mujoco_rs::mujoco_c::mjNGAIN as usize;
            for a in first..=last {
                // SAFETY: `a` is an actuator id of this model, and each actuator has `mjNGAIN`
                // gain and as many bias parameters.
                unsafe {
                    let gains =
                        std::slice::from_raw_parts_mut(raw.actuator_gainprm.add(a * stride), 3);
                    gains.copy_from_slice(&[gain, 0.0, 0.0]);
                    let biases =
                        std::slice::from_raw_parts_mut(raw.actuator_biasprm.add(a * stride), 3);
                    biases.copy_from_slice(&[0.0, -gain, 0.0]);
                }
            }
        }
        Ok(model)
    })
}

/// An Adroit environment: its own copy of the model (each reset changes it), the simulation
/// state and the step count.
pub struct Adroit {
    config: AdroitConfig,
    data: MjData<Box<MjModel>>,
    parts: Parts,
    /// Centre and half-width of each actuator's control range.
    action_mean: Vec<f64>,
    action_half_range: Vec<f64>,
    /// The pen's and the target's lengths at the start pose (the pen task divides by them).
    pen_length: f64,
    target_length: f64,
    obs_dim: usize,
    steps: usize,
}

impl std::fmt::Debug for Adroit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Adroit")
            .field("task", &self.config.task)
            .field("steps", &self.steps)
            .finish_non_exhaustive()
    }
}

impl Adroit {
    /// The environment for `config`, its model read from Gymnasium-Robotics' assets.
    pub fn new(config: AdroitConfig) -> Result<Self, MujocoError> {
        let shared = load_model(config.task)?;
        let parts = Parts::find(config.task, &shared)?;
        let (action_mean, action_half_range) = shared
            .actuator_ctrlrange()
            .iter()
            .map(|&[low, high]| ((low + high) / 2.0, 0.5 * (high - low)))
            .unzip();
        let mut data = MjData::new(Box::new(MjModel::clone(&shared)));
        data.forward();
        let obs_dim = match config.task {
            AdroitTask::Pen => 45,
            AdroitTask::Door | AdroitTask::Relocate => 39,
            AdroitTask::Hammer => 46,
        };
        let mut env = Self {
            config,
            data,
            parts,
            action_mean,
            action_half_range,
            pen_length: 1.0,
            target_length: 1.0,
            obs_dim,
            steps: 0,
        };
        let layout = env.layout();
        env.start_at_initial_pose(&layout);
        Ok(env)
    }

    /// One of [`ADROIT_ENVS`](crate::envs::ADROIT_ENVS) with its parameters.
    pub fn by_name(name: &str) -> Result<Self, EnvError> {
        let config = AdroitConfig::by_name(name).ok_or_else(|| EnvError::unknown_env(name))?;
        Ok(Self::new(config)?)
    }

    /// The task's parameters.
    pub fn config(&self) -> &AdroitConfig {
        &self.config
    }

    /// The generalised positions (MuJoCo's `qpos`).
    pub fn qpos(&self) -> &[f64] {
        self.data.qpos()
    }

    /// The generalised velocities (MuJoCo's `qvel`).
    pub fn qvel(&self) -> &[f64] {
        self.data.qvel()
    }

    /// What the last reset drew into the model ([`AdroitTask::layout_len`] values): the pen
    /// target's orientation quaternion, the door frame's or the nail board's position, or the
    /// ball's position followed by the target site's.
    pub fn layout(&self) -> Vec<f64> {
        let model = self.data.model();
        match self.parts {
            Parts::Pen { target_body, .. } => model.body_quat()[target_body].to_vec(),
            Parts::Door { door_body, .. } => model.body_pos()[door_body].to_vec(),
            Parts::Hammer { board_body, .. } => model.body_pos()[board_body].to_vec(),
            Parts::Relocate {
                object_body,
                target,
                ..
            } => [model.body_pos()[object_body], model.site_pos()[target]].concat(),
        }
    }

    fn set_layout(&mut self, layout: &[f64]) {
        let parts = self.parts;
        // SAFETY: only body and site placements change, which MuJoCo reads afresh every step.
        let model = unsafe { self.data.model_mut() };
        match parts {
            Parts::Pen { target_body, .. } => {
                model.body_quat_mut()[target_body].copy_from_slice(layout);
            }
            Parts::Door { door_body, .. } => {
                model.body_pos_mut()[door_body].copy_from_slice(layout)
            }
            Parts::Hammer { board_body, .. } => {
                model.body_pos_mut()[board_body].copy_from_slice(layout);
            }
            Parts::Relocate {
                object_body,
                target,
                ..
            } => {
                model.body_pos_mut()[object_body].copy_from_slice(&layout[..3]);
                model.site_pos_mut()[target].copy_from_slice(&layout[3..]);
            }
        }
    }

    fn put(&mut self, qpos: &[f64], qvel: &[f64]) {
        self.data.reset();
        self.data.qpos_mut().copy_from_slice(qpos);
        self.data.qvel_mut().copy_from_slice(qvel);
        self.data.forward();
    }

    /// `reset_model`: the layout into the model, the hand at the initial pose, and (pen) the
    /// lengths measured there.
    fn start_at_initial_pose(&mut self, layout: &[f64]) {
        self.set_layout(layout);
        let qpos0 = self.data.model().qpos0().to_vec();
        let qvel0 = vec![0.0; self.data.qvel().len()];
        self.put(&qpos0, &qvel0);
        if let Parts::Pen {
            object_top,
            object_bottom,
            target_top,
            target_bottom,
            ..
        } = self.parts
        {
            self.pen_length = blas_norm(&self.site_difference(object_top, object_bottom));
            self.target_length = blas_norm(&self.site_difference(target_top, target_bottom));
        }
        self.steps = 0;
    }

    /// Start a new episode with this layout (see [`Adroit::layout`]) at exactly this state, as
    /// Gymnasium-Robotics' `reset` followed by `set_env_state` does, and return the observation.
    pub fn set_state(
        &mut self,
        qpos: &[f64],
        qvel: &[f64],
        layout: &[f64],
    ) -> Result<Vec<f64>, MujocoError> {
        let env = self.config.task.id();
        check_state(env, "qpos", qpos, self.data.qpos().len())?;
        check_state(env, "qvel", qvel, self.data.qvel().len())?;
        check_state(env, "layout", layout, self.config.task.layout_len())?;
        self.start_at_initial_pose(layout);
        self.put(qpos, qvel);
        Ok(self.observe())
    }

    fn site(&self, site: usize) -> [f64; 3] {
        self.data.site_xpos()[site]
    }

    fn body(&self, body: usize) -> [f64; 3] {
        self.data.xpos()[body]
    }

    fn site_difference(&self, a: usize, b: usize) -> [f64; 3] {
        difference(self.site(a), self.site(b))
    }

    /// The pen's and the target's unit directions (bottom to top).
    fn pen_directions(&self) -> ([f64; 3], [f64; 3]) {
        let Parts::Pen {
            object_top,
            object_bottom,
            target_top,
            target_bottom,
            ..
        } = self.parts
        else {
            unreachable!("pen directions of a pen task only")
        };
        let object = self
            .site_difference(object_top, object_bottom)
            .map(|v| v / self.pen_length);
        let target = self
            .site_difference(target_top, target_bottom)
            .map(|v| v / self.target_length);
        (object, target)
    }

    fn observe(&self) -> Vec<f64> {
        let qpos = self.data.qpos();
        let qvel = self.data.qvel();
        let mut o = Vec::with_capacity(self.obs_dim);
        match self.parts {
            Parts::Pen {
                object_body,
                eps_ball,
                ..
            } => {
                let object = self.body(object_body);
                let (object_direction, target_direction) = self.pen_directions();
                o.extend_from_slice(&qpos[..qpos.len() - 6]);
                o.extend_from_slice(&object);
                o.extend_from_slice(&qvel[qvel.len() - 6..]);
                o.extend_from_slice(&object_direction);
                o.extend_from_slice(&target_direction);
                o.extend_from_slice(&difference(object, self.site(eps_ball)));
                o.extend_from_slice(&difference(object_direction, target_direction));
            }
            Parts::Door {
                hinge,
                grasp,
                handle,
                ..
            } => {
                let (palm, handle) = (self.site(grasp), self.site(handle));
                let door = qpos[hinge];
                o.extend_from_slice(&qpos[1..qpos.len() - 2]);
                o.push(qpos[qpos.len() - 1]);
                o.push(door);
                o.extend_from_slice(&palm);
                o.extend_from_slice(&handle);
                o.extend_from_slice(&difference(palm, handle));
                o.push(if door > 1.0 { 1.0 } else { -1.0 });
            }
            Parts::Hammer {
                nail,
                grasp,
                hammer_body,
                nail_sensor,
                ..
            } => {
                o.extend_from_slice(&qpos[..qpos.len() - 6]);
                o.extend(qvel[qvel.len() - 6..].iter().map(|v| v.clamp(-1.0, 1.0)));
                o.extend_from_slice(&self.site(grasp));
                o.extend_from_slice(&self.body(hammer_body));
                o.extend_from_slice(&quat_to_euler(self.data.xquat()[hammer_body]));
                o.extend_from_slice(&self.site(nail));
                o.push(self.data.sensordata()[nail_sensor].clamp(-1.0, 1.0));
            }
            Parts::Relocate {
                target,
                grasp,
                object_body,
            } => {
                let (object, palm, target) =
                    (self.body(object_body), self.site(grasp), self.site(target));
                o.extend_from_slice(&qpos[..qpos.len() - 6]);
                o.extend_from_slice(&difference(palm, object));
                o.extend_from_slice(&difference(palm, target));
                o.extend_from_slice(&difference(object, target));
            }
        }
        o
    }

    /// The reward of the state just reached and whether the task's success test holds.
    fn reward_and_success(&self) -> (f64, bool) {
        let dense = self.config.reward_type == AdroitReward::Dense;
        let (dense_reward, success) = match self.parts {
            Parts::Pen {
                object_body,
                eps_ball,
                ..
            } => {
                let object = self.body(object_body);
                let (object_direction, target_direction) = self.pen_directions();
                let distance = blas_norm(&difference(object, self.site(eps_ball)));
                let similarity = blas_dot(&object_direction, &target_direction);
                let mut reward = -distance + similarity;
                if distance < 0.075 && similarity > 0.9 {
                    reward += 10.0;
                }
                if distance < 0.075 && similarity > 0.95 {
                    reward += 50.0;
                }
                if object[2] < 0.075 {
                    reward -= 5.0;
                }
                (reward, distance < 0.075 && similarity > 0.95)
            }
            Parts::Door {
                hinge,
                grasp,
                handle,
                ..
            } => {
                let opening = self.data.qpos()[hinge];
                let mut reward = 0.1 * blas_norm(&difference(self.site(grasp), self.site(handle)));
                reward += -0.1 * (opening - 1.57) * (opening - 1.57);
                let squares: Vec<f64> = self.data.qvel().iter().map(|v| v * v).collect();
                reward += -1e-5 * pairwise_sum(&squares);
                for (above, bonus) in [(0.2, 2.0), (1.0, 8.0), (1.35, 10.0)] {
                    if opening > above {
                        reward += bonus;
                    }
                }
                (reward, opening >= 1.35)
            }
            Parts::Hammer {
                nail,
                grasp,
                hammer_body,
                tool,
                nail_goal,
                ..
            } => {
                let (hammer, palm) = (self.body(hammer_body), self.site(grasp));
                let (head, nail, goal) = (self.site(tool), self.site(nail), self.site(nail_goal));
                let distance = blas_norm(&difference(nail, goal));
                let mut reward = 0.1 * blas_norm(&difference(palm, hammer));
                reward -= blas_norm(&difference(head, nail));
                reward -= 10.0 * blas_norm(&difference(nail, goal));
                reward -= 1e-2 * blas_norm(self.data.qvel());
                if hammer[2] > 0.04 && head[2] > 0.04 {
                    reward += 2.0;
                }
                if distance < 0.020 {
                    reward += 25.0;
                }
                if distance < 0.010 {
                    reward += 75.0;
                }
                (reward, distance < 0.01)
            }
            Parts::Relocate {
                target,
                grasp,
                object_body,
            } => {
                let (object, palm, target) =
                    (self.body(object_body), self.site(grasp), self.site(target));
                let distance = blas_norm(&difference(object, target));
                let mut reward = 0.1 * blas_norm(&difference(palm, object));
                if object[2] > 0.04 {
                    reward += 1.0;
                    reward += -0.5 * blas_norm(&difference(palm, target));
                    reward += -0.5 * blas_norm(&difference(object, target));
                }
                if distance < 0.1 {
                    reward += 10.0;
                }
                if distance < 0.05 {
                    reward += 20.0;
                }
                (reward, distance < 0.1)
            }
        };
        let reward = if dense {
            dense_reward
        } else if success {
            10.0
        } else {
            -0.1
        };
        (reward, success)
    }

    /// Apply `action` and advance one step, returning Gymnasium-Robotics' f64 values.
    ///
    /// # Panics
    ///
    /// Panics when `action.len()` differs from [`Env::act_dim`].
    pub fn step_exact(&mut self, action: &[f32]) -> ExactStep {
        assert_eq!(
            action.len(),
            self.action_mean.len(),
            "{}: action length",
            self.config.task.id()
        );
        let ctrl = self.data.ctrl_mut();
        for (i, (c, &a)) in ctrl.iter_mut().zip(action).enumerate() {
            *c = self.action_mean[i] + f64::from(a.clamp(-1.0, 1.0)) * self.action_half_range[i];
        }
        for _ in 0..self.config.frame_skip {
            self.data.step();
        }
        let observation = self.observe();
        let (reward, success) = self.reward_and_success();
        self.steps += 1;
        ExactStep {
            observation,
            reward,
            terminated: false,
            truncated: self.steps >= self.config.max_episode_steps,
            success,
        }
    }

    /// Draws a layout as the task's `reset_model` does, from `rng`.
    fn draw_layout(&self, rng: &mut Rng) -> Vec<f64> {
        use rand::Rng as _;
        let mut uniform = |low: f64, high: f64| low + (high - low) * rng.random::<f64>();
        let mut layout = self.layout();
        match self.config.task {
            AdroitTask::Pen => {
                let (x, y) = (uniform(-1.0, 1.0), uniform(-1.0, 1.0));
                return euler_to_quat([x, y, 0.0]).to_vec();
            }
            AdroitTask::Door => {
                layout = vec![
                    uniform(-0.3, -0.2),
                    uniform(0.25, 0.35),
                    uniform(0.252, 0.35),
                ];
            }
            AdroitTask::Hammer => layout[2] = uniform(0.1, 0.25),
            AdroitTask::Relocate => {
                layout[0] = uniform(-0.15, 0.15);
                layout[1] = uniform(-0.15, 0.3);
                layout[3] = uniform(-0.2, 0.2);
                layout[4] = uniform(-0.2, 0.2);
                layout[5] = uniform(0.15, 0.35);
            }
        }
        layout
    }
}

fn difference(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// Gymnasium-Robotics' `euler2quat` (its axis convention: static x-y-z).
fn euler_to_quat(euler: [f64; 3]) -> [f64; 4] {
    let (ai, aj, ak) = (euler[2] / 2.0, -euler[1] / 2.0, euler[0] / 2.0);
    let (si, sj, sk) = (ai.sin(), aj.sin(), ak.sin());
    let (ci, cj, ck) = (ai.cos(), aj.cos(), ak.cos());
    let (cc, cs, sc, ss) = (ci * ck, ci * sk, si * ck, si * sk);
    [
        cj * cc + sj * ss,
        cj * cs - sj * sc,
        -(cj * ss + sj * cc),
        cj * sc - sj * cs,
    ]
}

/// Gymnasium-Robotics' `quat2euler`, through its rotation matrix.
fn quat_to_euler(quat: [f64; 4]) -> [f64; 3] {
    let [w, x, y, z] = quat;
    let norm_squared = pairwise_sum(&quat.map(|q| q * q));
    let m = if norm_squared > f64::EPSILON {
        let s = 2.0 / norm_squared;
        let (xs, ys, zs) = (x * s, y * s, z * s);
        let (wx, wy, wz) = (w * xs, w * ys, w * zs);
        let (xx, xy, xz) = (x * xs, x * ys, x * zs);
        let (yy, yz, zz) = (y * ys, y * zs, z * zs);
        [
            [1.0 - (yy + zz), xy - wz, xz + wy],
            [xy + wz, 1.0 - (xx + zz), yz - wx],
            [xz - wy, yz + wx, 1.0 - (xx + yy)],
        ]
    } else {
        [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    };
    let cy = (m[2][2] * m[2][2] + m[1][2] * m[1][2]).sqrt();
    if cy > f64::EPSILON * 4.0 {
        [
            -m[1][2].atan2(m[2][2]),
            -(-m[0][2]).atan2(cy),
            -m[0][1].atan2(m[0][0]),
        ]
    } else {
        [0.0, -(-m[0][2]).atan2(cy), -(-m[1][0]).atan2(m[1][1])]
    }
}

impl Env for Adroit {
    fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    fn act_dim(&self) -> usize {
        self.action_mean.len()
    }

    fn max_episode_steps(&self) -> usize {
        self.config.max_episode_steps
    }

    fn reset(&mut self, seed: u64) -> Vec<f32> {
        let layout = self.draw_layout(&mut rng::seeded(seed));
        self.start_at_initial_pose(&layout);
        to_f32(&self.observe())
    }

    fn step(&mut self, action: &[f32]) -> Step {
        self.step_exact(action).rounded()
    }

    fn physics_state(&self) -> Option<PhysicsState> {
        let layout = self.layout();
        // D4RL's names for what a reset drew (hand_dapg's `get_env_state`).
        let extras = match self.config.task {
            AdroitTask::Pen => vec![("desired_orien", layout)],
            AdroitTask::Door => vec![("door_body_pos", layout)],
            AdroitTask::Hammer => vec![("board_pos", layout)],
            AdroitTask::Relocate => vec![
                ("obj_pos", layout[..3].to_vec()),
                ("target_pos", layout[3..].to_vec()),
            ],
        };
        Some(PhysicsState {
            qpos: self.qpos().to_vec(),
            qvel: self.qvel().to_vec(),
            extras,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::envs::ADROIT_ENVS;

    #[test]
    fn dimensions_match_gymnasium_robotics() {
        let dims = super::super::dimensions(ADROIT_ENVS, |id| Adroit::by_name(id).unwrap());
        assert_eq!(
            dims,
            [(45, 24, 200), (39, 28, 200), (46, 26, 200), (39, 30, 200)]
        );
    }

    #[test]
    fn reset_draws_a_seeded_layout_within_its_ranges() {
        let mut env = Adroit::by_name("AdroitHandRelocate-v1").unwrap();
        let first = env.reset(4);
        let layout = env.layout();
        assert!((-0.15..=0.15).contains(&layout[0]) && (0.15..=0.35).contains(&layout[5]));
        assert_eq!(env.reset(4), first);
        env.reset(5);
        assert_ne!(env.layout(), layout);
    }

    #[test]
    fn the_simulator_state_carries_the_layout_under_d4rl_names() {
        let mut env = Adroit::by_name("AdroitHandRelocate-v1").unwrap();
        env.reset(2);
        let state = env.physics_state().unwrap();
        let layout = env.layout();
        assert_eq!(
            state.extras,
            [
                ("obj_pos", layout[..3].to_vec()),
                ("target_pos", layout[3..].to_vec())
            ]
        );
    }

    #[test]
    fn euler_angles_round_trip_through_the_quaternion() {
        let euler = [0.3, -0.7, 1.1];
        let back = quat_to_euler(euler_to_quat(euler));
        for (a, b) in euler.iter().zip(back) {
            assert!((a - b).abs() < 1e-12, "{euler:?} -> {back:?}");
        }
    }

    #[test]
    fn sparse_reward_is_ten_on_success_and_a_tenth_below_zero_otherwise() {
        let mut config = AdroitConfig::by_name("AdroitHandDoor-v1").unwrap();
        config.reward_type = AdroitReward::Sparse;
        let mut env = Adroit::new(config).unwrap();
        env.reset(0);
        let step = env.step_exact(&vec![0.0; env.act_dim()]);
        assert_eq!((step.reward, step.success), (-0.1, false));
        let Parts::Door { hinge, .. } = env.parts else {
            unreachable!()
        };
        let mut qpos = env.qpos().to_vec();
        qpos[hinge] = 1.4;
        let (qvel, layout) = (env.qvel().to_vec(), env.layout());
        env.set_state(&qpos, &qvel, &layout).unwrap();
        assert_eq!(env.reward_and_success(), (10.0, true));
    }
}
