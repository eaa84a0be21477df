//! Gymnasium's v5 MuJoCo locomotion tasks (Hopper, HalfCheetah, Walker2d, Ant) on MuJoCo 3.17,
//! the tasks built on them ([`AntMaze`], and [`AntGoal`] for its datasets' controller), and
//! Gymnasium-Robotics' Adroit hand tasks ([`Adroit`]).
//!
//! Each task follows Gymnasium 1.4.0's `*_v5.py` with its default parameters, step for step:
//! the same model file (read from the installed Gymnasium package, see [`assets_dir`]), the same
//! frame skip, observation layout, health test and reward, with every term computed in the
//! floating-point type and summation order NumPy uses, so that from the same state and actions
//! the observations (before the cast to f32), rewards and flags are bit-identical to
//! Gymnasium's. [`Locomotion::step_exact`] exposes those f64 values; [`Env::step`] rounds them
//! to f32.
//!
//! Two things differ from Gymnasium on purpose. The reset noise comes from peerrl's own
//! generator ([`crate::rng`]), so a seed gives a different (equally distributed) initial state
//! than NumPy's; [`Locomotion::set_state`] starts an episode from any given state instead. And
//! `mj_rnePostConstraint`, which Gymnasium runs after every step, runs only for Ant, the one
//! task that reads its output (`cfrc_ext`); it changes no state.
//!
//! Actions are f32 in [-1, 1] and go to `data.ctrl` unchanged, as Gymnasium passes them; every
//! actuator of these models has control range [-1, 1] (checked when the model is loaded), and
//! MuJoCo clamps out-of-range controls itself.

mod adroit;
mod ant;
mod ant_goal;
mod ant_maze;
mod half_cheetah;
mod hopper;
mod numpy_sum;
mod walker2d;

pub use adroit::{Adroit, AdroitConfig, AdroitReward, AdroitTask, ROBOTICS_ASSETS_DIR_VAR};
pub use ant::AntConfig;
pub use ant_goal::{AntGoal, AntGoalConfig, goal_in_heading_frame};
pub use ant_maze::{AntMaze, AntMazeConfig, MazeReward};
pub use half_cheetah::HalfCheetahConfig;
pub use hopper::HopperConfig;
pub use numpy_sum::DotKernel;
pub use walker2d::Walker2dConfig;

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, Once, OnceLock, PoisonError};

use mujoco_rs::wrappers::mj_logging::{log_config, set_log_config};
use mujoco_rs::wrappers::{MjData, MjModel};

use super::{Env, EnvError, PhysicsState, Step};
use crate::rng::{self, Rng};

/// The environment variable that, when set, names the directory of Gymnasium's model files
/// (`gymnasium/envs/mujoco/assets`) in place of the one found at build time.
pub const ASSETS_DIR_VAR: &str = "PEERRL_MUJOCO_ASSETS";

/// Gymnasium's `max_episode_steps` for every v5 locomotion task.
pub const MAX_EPISODE_STEPS: usize = 1000;

/// The simulation state type: one per environment, sharing its task's model.
type Data = MjData<Arc<MjModel>>;

/// Errors from loading MuJoCo models and setting simulation states.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum MujocoError {
    /// The model file is not where Gymnasium's assets should be.
    #[error(
        "model file {path} not found: run `bash scripts/setup.sh`, or set {ASSETS_DIR_VAR} to \
         the directory gymnasium/envs/mujoco/assets of an installed gymnasium 1.4.0"
    )]
    MissingModel {
        /// The path tried.
        path: String,
    },
    /// MuJoCo could not compile the model file.
    #[error("model file {path}: {reason}")]
    BadModel {
        /// The model file.
        path: String,
        /// MuJoCo's message.
        reason: String,
    },
    /// An actuator's control range is not [-1, 1], so actions in [-1, 1] would not map onto it
    /// as Gymnasium maps them.
    #[error("{env}: actuator {actuator} has control range [{low}, {high}], not [-1, 1]")]
    ControlRange {
        /// The environment id.
        env: &'static str,
        /// The actuator index.
        actuator: usize,
        /// The lower control limit.
        low: f64,
        /// The upper control limit.
        high: f64,
    },
    /// A maze map that cannot be built.
    #[error("{env}: {reason}")]
    BadMaze {
        /// The environment id.
        env: &'static str,
        /// What is wrong with the map.
        reason: String,
    },
    /// A state vector has the wrong length for the model.
    #[error("{env}: {field} has {got} entries but the model has {expected}")]
    StateLength {
        /// The environment id.
        env: &'static str,
        /// `qpos` or `qvel`.
        field: &'static str,
        /// The model's length.
        expected: usize,
        /// The length given.
        got: usize,
    },
    /// A state entry is NaN or infinite.
    #[error("{env}: {field}[{index}] is {value}, not a finite number")]
    NonFiniteState {
        /// The environment id.
        env: &'static str,
        /// `qpos`, `qvel` or `goal`.
        field: &'static str,
        /// The index of the bad entry.
        index: usize,
        /// The bad value.
        value: f64,
    },
}

/// One of the locomotion tasks, with its parameters.
#[derive(Debug, Clone, PartialEq)]
pub enum LocomotionTask {
    /// Hopper-v5.
    Hopper(HopperConfig),
    /// HalfCheetah-v5.
    HalfCheetah(HalfCheetahConfig),
    /// Walker2d-v5.
    Walker2d(Walker2dConfig),
    /// Ant-v5.
    Ant(AntConfig),
}

impl LocomotionTask {
    /// The task with Gymnasium's default parameters for the environment id `name`
    /// (`Hopper-v5`, `HalfCheetah-v5`, `Walker2d-v5` or `Ant-v5`), or `None`.
    pub fn by_name(name: &str) -> Option<Self> {
        match name {
            hopper::ID => Some(Self::Hopper(HopperConfig::default())),
            half_cheetah::ID => Some(Self::HalfCheetah(HalfCheetahConfig::default())),
            walker2d::ID => Some(Self::Walker2d(Walker2dConfig::default())),
            ant::ID => Some(Self::Ant(AntConfig::default())),
            _ => None,
        }
    }

    /// The Gymnasium environment id.
    pub fn id(&self) -> &'static str {
        match self {
            Self::Hopper(_) => hopper::ID,
            Self::HalfCheetah(_) => half_cheetah::ID,
            Self::Walker2d(_) => walker2d::ID,
            Self::Ant(_) => ant::ID,
        }
    }

    fn xml_file(&self) -> &'static str {
        match self {
            Self::Hopper(_) => hopper::XML_FILE,
            Self::HalfCheetah(_) => half_cheetah::XML_FILE,
            Self::Walker2d(_) => walker2d::XML_FILE,
            Self::Ant(_) => ant::XML_FILE,
        }
    }

    fn frame_skip(&self) -> usize {
        match self {
            Self::Hopper(c) => c.frame_skip,
            Self::HalfCheetah(c) => c.frame_skip,
            Self::Walker2d(c) => c.frame_skip,
            Self::Ant(c) => c.frame_skip,
        }
    }

    fn obs_dim(&self, model: &MjModel) -> usize {
        let model = model.ffi();
        let (nq, nv, nbody) = (model.nq as usize, model.nv as usize, model.nbody as usize);
        match self {
            Self::Hopper(_) | Self::HalfCheetah(_) | Self::Walker2d(_) => nq - 1 + nv,
            Self::Ant(c) => ant::obs_dim(c, nq, nv, nbody),
        }
    }

    /// The position whose change over a step is the forward velocity.
    fn progress_position(&self, data: &Data) -> f64 {
        match self {
            Self::Ant(c) => ant::main_body_x(c, data),
            Self::Hopper(_) | Self::HalfCheetah(_) | Self::Walker2d(_) => data.qpos()[0],
        }
    }

    fn perturb(&self, rng: &mut Rng, qpos: &mut [f64], qvel: &mut [f64]) {
        match self {
            Self::Hopper(c) => uniform_noise(rng, c.reset_noise_scale, qpos, qvel),
            Self::Walker2d(c) => uniform_noise(rng, c.reset_noise_scale, qpos, qvel),
            Self::HalfCheetah(c) => {
                position_uniform_velocity_normal(rng, c.reset_noise_scale, qpos, qvel)
            }
            Self::Ant(c) => position_uniform_velocity_normal(rng, c.reset_noise_scale, qpos, qvel),
        }
    }

    fn observe(&self, data: &Data, observation: &mut Vec<f64>) {
        observation.clear();
        match self {
            Self::Hopper(_) | Self::Walker2d(_) => {
                observation.extend_from_slice(&data.qpos()[1..]);
                observation.extend(data.qvel().iter().map(|v| v.clamp(-10.0, 10.0)));
            }
            Self::HalfCheetah(_) => {
                observation.extend_from_slice(&data.qpos()[1..]);
                observation.extend_from_slice(data.qvel());
            }
            Self::Ant(c) => ant::observe(c, data, observation),
        }
    }

    /// The reward of the step that moved the progress position by `velocity · dt`, and whether
    /// the episode terminates.
    fn reward_and_termination(&self, velocity: f64, data: &Data, action: &[f32]) -> (f64, bool) {
        match self {
            Self::Hopper(c) => hopper::reward_and_termination(c, velocity, data, action),
            Self::HalfCheetah(c) => (half_cheetah::reward(c, velocity, action), false),
            Self::Walker2d(c) => walker2d::reward_and_termination(c, velocity, data, action),
            Self::Ant(c) => ant::reward_and_termination(c, velocity, data, action),
        }
    }

    fn needs_contact_forces(&self) -> bool {
        matches!(self, Self::Ant(_))
    }
}

/// `qpos += U(-scale, scale)`, `qvel += U(-scale, scale)` (Hopper, Walker2d).
fn uniform_noise(rng: &mut Rng, scale: f64, qpos: &mut [f64], qvel: &mut [f64]) {
    for x in qpos.iter_mut().chain(qvel.iter_mut()) {
        *x += uniform(rng, scale);
    }
}

/// `qpos += U(-scale, scale)`, `qvel += scale · N(0, 1)` (HalfCheetah, Ant).
fn position_uniform_velocity_normal(rng: &mut Rng, scale: f64, qpos: &mut [f64], qvel: &mut [f64]) {
    use rand_distr::{Distribution, StandardNormal};
    for x in qpos.iter_mut() {
        *x += uniform(rng, scale);
    }
    for v in qvel.iter_mut() {
        let z: f64 = StandardNormal.sample(rng);
        *v += scale * z;
    }
}

/// A draw from U(-scale, scale), formed as NumPy's `uniform` forms it: `low + (high - low) · u`.
fn uniform(rng: &mut Rng, scale: f64) -> f64 {
    use rand::Rng as _;
    let u: f64 = rng.random();
    -scale + 2.0 * scale * u
}

/// The models loaded so far, by path (or, for a model built in memory, a name saying what it
/// was built from): every environment of one task shares one.
fn model_cache() -> &'static Mutex<HashMap<String, Arc<MjModel>>> {
    static MODELS: OnceLock<Mutex<HashMap<String, Arc<MjModel>>>> = OnceLock::new();
    MODELS.get_or_init(|| Mutex::new(HashMap::new()))
}

/// The directory of Gymnasium's model files: `$PEERRL_MUJOCO_ASSETS` if set, else the one
/// `scripts/setup.sh` linked at build time.
pub fn assets_dir() -> PathBuf {
    std::env::var_os(ASSETS_DIR_VAR)
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("PEERRL_GYMNASIUM_ASSETS_AT_BUILD")))
}

/// MuJoCo's default log handler appends every warning (such as the deprecation notice that
/// `half_cheetah.xml` triggers) to `MUJOCO_LOG.TXT` in the working directory; keep it to the
/// console so that runs leave no such file behind.
fn keep_mujoco_log_off_disk() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        let config = log_config().with_logto_file(false);
        // SAFETY: this runs once, under the model cache's lock, before the first model of the
        // process is loaded, so no MuJoCo model or data of peerrl exists on any thread yet.
        unsafe { set_log_config(config) }
    });
}

fn load_model(task: &LocomotionTask, path: &Path) -> Result<Arc<MjModel>, MujocoError> {
    cached_model(&path.display().to_string(), || {
        let model = read_model_file(path)?;
        check_unit_control_range(task.id(), &model)?;
        Ok(model)
    })
}

fn read_model_file(path: &Path) -> Result<MjModel, MujocoError> {
    if !path.is_file() {
        return Err(MujocoError::MissingModel {
            path: path.display().to_string(),
        });
    }
    MjModel::from_xml(path).map_err(|e| MujocoError::BadModel {
        path: path.display().to_string(),
        reason: e.to_string(),
    })
}

/// Actions in [-1, 1] go to `ctrl` unchanged, as Gymnasium passes them, so every actuator must
/// have that control range.
fn check_unit_control_range(env: &'static str, model: &MjModel) -> Result<(), MujocoError> {
    for (actuator, &[low, high]) in model.actuator_ctrlrange().iter().enumerate() {
        if (low, high) != (-1.0, 1.0) {
            return Err(MujocoError::ControlRange {
                env,
                actuator,
                low,
                high,
            });
        }
    }
    Ok(())
}

/// The model cached under `key`, compiled by `compile` on first use.
fn cached_model(
    key: &str,
    compile: impl FnOnce() -> Result<MjModel, MujocoError>,
) -> Result<Arc<MjModel>, MujocoError> {
    let mut cache = model_cache().lock().unwrap_or_else(PoisonError::into_inner);
    if let Some(model) = cache.get(key) {
        return Ok(Arc::clone(model));
    }
    keep_mujoco_log_off_disk();
    let model = Arc::new(compile()?);
    cache.insert(key.to_owned(), Arc::clone(&model));
    Ok(model)
}

/// Checks that a state vector given to `env` has the model's length and finite entries.
fn check_state(
    env: &'static str,
    field: &'static str,
    values: &[f64],
    expected: usize,
) -> Result<(), MujocoError> {
    if values.len() != expected {
        return Err(MujocoError::StateLength {
            env,
            field,
            expected,
            got: values.len(),
        });
    }
    match values.iter().position(|x| !x.is_finite()) {
        Some(index) => Err(MujocoError::NonFiniteState {
            env,
            field,
            index,
            value: values[index],
        }),
        None => Ok(()),
    }
}

/// What one step returns before rounding to f32: the values Gymnasium returns.
#[derive(Debug, Clone, PartialEq)]
pub struct ExactStep {
    /// The observation, as Gymnasium's float64 array.
    pub observation: Vec<f64>,
    /// The reward, as Gymnasium's float64.
    pub reward: f64,
    /// The robot became unhealthy (never for HalfCheetah).
    pub terminated: bool,
    /// The step reached the time limit.
    pub truncated: bool,
    /// The task's success criterion held (goal tasks only).
    pub success: bool,
}

impl ExactStep {
    /// The step as [`Env::step`] returns it: the observation and reward rounded to f32.
    pub fn rounded(self) -> Step {
        Step {
            observation: to_f32(&self.observation),
            reward: self.reward as f32,
            terminated: self.terminated,
            truncated: self.truncated,
            success: self.success,
        }
    }
}

/// A MuJoCo locomotion environment: one task, one simulation state, its step count.
pub struct Locomotion {
    task: LocomotionTask,
    data: Data,
    /// Model timestep times frame skip: the time one step covers.
    dt: f64,
    obs_dim: usize,
    steps: usize,
    observation: Vec<f64>,
}

impl std::fmt::Debug for Locomotion {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Locomotion")
            .field("task", &self.task)
            .field("steps", &self.steps)
            .finish_non_exhaustive()
    }
}

impl Locomotion {
    /// The environment for `task`, its model read from [`assets_dir`] (once per process).
    /// The simulation is at the model's initial state until [`Env::reset`] or
    /// [`Locomotion::set_state`].
    pub fn new(task: LocomotionTask) -> Result<Self, MujocoError> {
        let model = load_model(&task, &assets_dir().join(task.xml_file()))?;
        Ok(Self::with_model(task, model))
    }

    /// The environment for `task` on a given model (one the task's model file was changed into,
    /// such as a maze around the ant).
    fn with_model(task: LocomotionTask, model: Arc<MjModel>) -> Self {
        let dt = model.ffi().opt.timestep * task.frame_skip() as f64;
        let obs_dim = task.obs_dim(&model);
        let mut data = MjData::new(model);
        data.forward();
        Self {
            task,
            data,
            dt,
            obs_dim,
            steps: 0,
            observation: Vec::with_capacity(obs_dim),
        }
    }

    /// The environment with Gymnasium's default parameters for the id `name`.
    pub fn by_name(name: &str) -> Result<Self, EnvError> {
        let task = LocomotionTask::by_name(name).ok_or_else(|| EnvError::unknown_env(name))?;
        Ok(Self::new(task)?)
    }

    /// The task and its parameters.
    pub fn task(&self) -> &LocomotionTask {
        &self.task
    }

    /// The generalised positions (MuJoCo's `qpos`).
    pub fn qpos(&self) -> &[f64] {
        self.data.qpos()
    }

    /// The generalised velocities (MuJoCo's `qvel`).
    pub fn qvel(&self) -> &[f64] {
        self.data.qvel()
    }

    /// The simulator state with a goal beside it, as D4RL's goal tasks store it (`infos/goal`).
    fn state_with_goal(&self, goal: [f64; 2]) -> PhysicsState {
        PhysicsState {
            qpos: self.qpos().to_vec(),
            qvel: self.qvel().to_vec(),
            extras: vec![("goal", goal.to_vec())],
        }
    }

    /// The model's initial positions (`qpos0`), Gymnasium's `init_qpos`.
    fn initial_qpos(&self) -> Vec<f64> {
        self.data.model().qpos0().to_vec()
    }

    /// Start a new episode at exactly this state, as Gymnasium's `reset` does after drawing its
    /// noise (`mj_resetData`, then `set_state`), and return the observation.
    pub fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<Vec<f64>, MujocoError> {
        let env = self.task.id();
        check_state(env, "qpos", qpos, self.data.qpos().len())?;
        check_state(env, "qvel", qvel, self.data.qvel().len())?;
        self.start_episode(qpos, qvel);
        Ok(self.observation.clone())
    }

    fn start_episode(&mut self, qpos: &[f64], qvel: &[f64]) {
        self.data.reset();
        self.data.qpos_mut().copy_from_slice(qpos);
        self.data.qvel_mut().copy_from_slice(qvel);
        self.data.forward();
        self.steps = 0;
        self.task.observe(&self.data, &mut self.observation);
    }

    /// Apply `action` and advance one step, returning Gymnasium's f64 values.
    ///
    /// # Panics
    ///
    /// Panics when `action.len()` differs from [`Env::act_dim`].
    pub fn step_exact(&mut self, action: &[f32]) -> ExactStep {
        let position_before = self.task.progress_position(&self.data);
        let ctrl = self.data.ctrl_mut();
        assert_eq!(
            action.len(),
            ctrl.len(),
            "{}: action length",
            self.task.id()
        );
        for (c, &a) in ctrl.iter_mut().zip(action) {
            *c = f64::from(a);
        }
        for _ in 0..self.task.frame_skip() {
            self.data.step();
        }
        if self.task.needs_contact_forces() {
            self.data.rne_post_constraint();
        }
        let velocity = (self.task.progress_position(&self.data) - position_before) / self.dt;
        self.task.observe(&self.data, &mut self.observation);
        let (reward, terminated) = self
            .task
            .reward_and_termination(velocity, &self.data, action);
        self.steps += 1;
        ExactStep {
            observation: self.observation.clone(),
            reward,
            terminated,
            truncated: self.steps >= MAX_EPISODE_STEPS,
            success: false,
        }
    }
}

impl Env for Locomotion {
    fn physics_state(&self) -> Option<PhysicsState> {
        Some(PhysicsState {
            qpos: self.qpos().to_vec(),
            qvel: self.qvel().to_vec(),
            extras: Vec::new(),
        })
    }

    fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    fn act_dim(&self) -> usize {
        self.data.ctrl().len()
    }

    fn max_episode_steps(&self) -> usize {
        MAX_EPISODE_STEPS
    }

    fn reset(&mut self, seed: u64) -> Vec<f32> {
        let mut qpos = self.initial_qpos();
        let mut qvel = vec![0.0; self.data.model().ffi().nv as usize];
        let mut rng = rng::seeded(seed);
        self.task.perturb(&mut rng, &mut qpos, &mut qvel);
        self.start_episode(&qpos, &qvel);
        to_f32(&self.observation)
    }

    fn step(&mut self, action: &[f32]) -> Step {
        self.step_exact(action).rounded()
    }
}

fn to_f32(values: &[f64]) -> Vec<f32> {
    values.iter().map(|&x| x as f32).collect()
}

/// (obs_dim, act_dim, max_episode_steps) of the environments `make` makes for `ids`.
#[cfg(test)]
fn dimensions<E: Env>(ids: &[&str], make: impl Fn(&str) -> E) -> Vec<(usize, usize, usize)> {
    ids.iter()
        .map(|id| {
            let env = make(id);
            (env.obs_dim(), env.act_dim(), env.max_episode_steps())
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    const IDS: [&str; 4] = ["Hopper-v5", "HalfCheetah-v5", "Walker2d-v5", "Ant-v5"];

    #[test]
    fn dimensions_match_gymnasium() {
        let dims = dimensions(&IDS, |id| Locomotion::by_name(id).unwrap());
        assert_eq!(
            dims,
            [(11, 3, 1000), (17, 6, 1000), (17, 6, 1000), (105, 8, 1000)]
        );
    }

    #[test]
    fn environments_of_one_task_share_one_model() {
        let a = Locomotion::by_name("Hopper-v5").unwrap();
        let b = Locomotion::by_name("Hopper-v5").unwrap();
        assert!(std::ptr::eq(a.data.model(), b.data.model()));
    }

    #[test]
    fn reset_is_reproducible_and_seed_dependent() {
        let mut env = Locomotion::by_name("Ant-v5").unwrap();
        let first = env.reset(3);
        assert_eq!(first.len(), env.obs_dim());
        assert_eq!(env.reset(3), first);
        assert_ne!(env.reset(4), first);
    }

    #[test]
    fn reset_noise_stays_within_its_scale_for_uniform_tasks() {
        let mut env = Locomotion::by_name("Hopper-v5").unwrap();
        env.reset(11);
        let qpos0 = env.data.model().qpos0().to_vec();
        let offsets = env.qpos().iter().zip(&qpos0).map(|(q, q0)| q - q0);
        assert!(
            offsets
                .chain(env.qvel().iter().copied())
                .all(|d| d.abs() <= 5e-3)
        );
    }

    #[test]
    fn episode_truncates_at_the_time_limit() {
        let mut env = Locomotion::by_name("HalfCheetah-v5").unwrap();
        env.reset(0);
        let zero = vec![0.0; env.act_dim()];
        let flags: Vec<_> = (0..MAX_EPISODE_STEPS)
            .map(|_| {
                let step = env.step(&zero);
                (step.terminated, step.truncated, step.success)
            })
            .collect();
        assert!(
            flags[..MAX_EPISODE_STEPS - 1]
                .iter()
                .all(|&f| f == (false, false, false))
        );
        assert_eq!(flags[MAX_EPISODE_STEPS - 1], (false, true, false));
    }

    #[test]
    fn env_step_is_the_exact_step_rounded_to_f32() {
        let mut rounded = Locomotion::by_name("Ant-v5").unwrap();
        let mut exact = Locomotion::by_name("Ant-v5").unwrap();
        rounded.reset(5);
        exact.reset(5);
        let action = [0.3, -0.7, 1.0, -1.0, 0.0, 0.25, -0.5, 0.9];
        for _ in 0..3 {
            let step = rounded.step(&action);
            let reference = exact.step_exact(&action);
            assert_eq!(step.observation, to_f32(&reference.observation));
            assert_eq!(step.reward, reference.reward as f32);
            assert_eq!(
                (step.terminated, step.truncated, step.success),
                (reference.terminated, reference.truncated, false)
            );
        }
    }

    #[test]
    fn set_state_rejects_wrong_length_and_nan() {
        let mut env = Locomotion::by_name("Walker2d-v5").unwrap();
        let qvel = env.qvel().to_vec();
        assert_eq!(
            env.set_state(&[0.0; 3], &qvel).unwrap_err().to_string(),
            "Walker2d-v5: qpos has 3 entries but the model has 9"
        );
        let mut qpos = env.qpos().to_vec();
        qpos[2] = f64::NAN;
        assert_eq!(
            env.set_state(&qpos, &qvel).unwrap_err().to_string(),
            "Walker2d-v5: qpos[2] is NaN, not a finite number"
        );
    }

    #[test]
    fn set_state_then_getters_round_trip() {
        let mut env = Locomotion::by_name("Hopper-v5").unwrap();
        let qpos = [0.1, 1.25, 0.01, -0.02, 0.03, 0.0];
        let qvel = [0.5, -0.5, 0.1, 0.2, -0.3, 0.4];
        let observation = env.set_state(&qpos, &qvel).unwrap();
        assert_eq!((env.qpos(), env.qvel()), (&qpos[..], &qvel[..]));
        assert_eq!(observation[..5], qpos[1..]);
    }

    #[test]
    fn missing_model_file_is_a_clear_error() {
        let err = load_model(
            &LocomotionTask::by_name("Hopper-v5").unwrap(),
            Path::new("/nonexistent/hopper.xml"),
        )
        .unwrap_err();
        let message = err.to_string();
        assert!(
            message.starts_with("model file /nonexistent/hopper.xml not found"),
            "{message}"
        );
        assert!(message.contains(ASSETS_DIR_VAR), "{message}");
    }
}
