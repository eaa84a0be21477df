//! Environments and the built-in datasets made from them.
//!
//! Every environment implements [`Env`] with Gymnasium semantics: `reset` starts an episode and
//! returns the first observation, `step` returns a [`Step`] whose `terminated` flag marks a true
//! end of the task (no bootstrapping past it) and whose `truncated` flag marks the time limit.
//! The environment counts its own steps, as Gymnasium's `TimeLimit` wrapper does: `truncated` is
//! set on the step that reaches [`Env::max_episode_steps`], whether or not it also terminates.
//! After either flag the caller resets before stepping again.
//!
//! The built-in tasks are the two toy problems of the paper's Appendix E, defined precisely in
//! [`lineworld`] and [`gridworld`]. Their dataset generators return
//! [`DatasetParts`], which [`Dataset::new`](crate::data::Dataset::new)
//! validates.
//!
//! With the `mujoco` feature, the `mujoco` module adds Gymnasium's v5 locomotion tasks
//! ([`LOCOMOTION_ENVS`]); [`scores`] holds the D4RL reference returns used to normalise scores.

pub mod gridworld;
pub mod lineworld;
#[cfg(feature = "mujoco")]
pub mod mujoco;
pub mod scores;

use crate::data::{DatasetParts, SimulatorStates, StateRow};
use gridworld::{DEFAULT_KEEP_LAST, DEFAULT_TOTAL_STEPS, GridLayout, Gridworld, gridworld_dataset};
use lineworld::{Lineworld, LineworldVariant, lineworld_dataset};

/// Errors from making environments, parsing grid maps and building datasets.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum EnvError {
    /// The environment name is not one peerrl knows.
    #[error("unknown environment `{name}`; known environments: {known}")]
    UnknownEnv {
        /// The name asked for.
        name: String,
        /// The known names, comma-separated.
        known: String,
    },
    /// The dataset name is not a built-in dataset.
    #[error(
        "unknown built-in dataset `{name}`{}; built-in datasets: {known}",
        did_you_mean(*.closest)
    )]
    UnknownDataset {
        /// The name asked for.
        name: String,
        /// The built-in name nearest to it, when one is near enough to be a typo of it.
        closest: Option<&'static str>,
        /// The built-in names, comma-separated.
        known: String,
    },
    /// A dataset given by name is neither a file nor a built-in dataset.
    #[error(
        "`{name}` is neither a dataset file nor a built-in dataset{}; built-in datasets: {known}",
        did_you_mean(*.closest)
    )]
    NoSuchDataset {
        /// The name asked for.
        name: String,
        /// The built-in name nearest to it, when one is near enough to be a typo of it.
        closest: Option<&'static str>,
        /// The built-in names, comma-separated.
        known: String,
    },
    /// A grid map has no rows.
    #[error("grid map is empty: it needs at least one row of cells")]
    EmptyMap,
    /// A grid map row differs in length from the first row.
    #[error("grid map line {line} has {len} cells but the first row has {expected}")]
    RaggedRow {
        /// The 1-based line number in the map text.
        line: usize,
        /// The number of cells in that row.
        len: usize,
        /// The number of cells in the first row.
        expected: usize,
    },
    /// A grid map holds a character that is not a cell kind.
    #[error(
        "grid map line {line}, column {column}: unknown cell `{found}` \
         (use `.` free, `#` wall, `S` start, `G` goal, `D` doorway)"
    )]
    UnknownCell {
        /// The 1-based line number in the map text.
        line: usize,
        /// The 1-based column number in the row.
        column: usize,
        /// The character found.
        found: char,
    },
    /// A grid map has no cell of a required kind.
    #[error("grid map has no `{cell}` cell; it needs exactly one")]
    MissingCell {
        /// The missing cell character (`S` or `G`).
        cell: char,
    },
    /// A grid map has more than one cell of a kind that must be unique.
    #[error("grid map has more than one `{cell}` cell: at (x, y) = {first:?} and {second:?}")]
    DuplicateCell {
        /// The repeated cell character (`S`, `G` or `D`).
        cell: char,
        /// The (x, y) of the first occurrence.
        first: (usize, usize),
        /// The (x, y) of the second occurrence.
        second: (usize, usize),
    },
    /// An action has the wrong number of components for the environment.
    #[error("{env}: action has {got} components but the action space has {expected}")]
    ActionLength {
        /// The environment name.
        env: &'static str,
        /// The environment's action dimension.
        expected: usize,
        /// The length of the action given.
        got: usize,
    },
    /// An action component is NaN or infinite.
    #[error("{env}: action component {index} is {value}, not a finite number")]
    NonFiniteAction {
        /// The environment name.
        env: &'static str,
        /// The index of the bad component.
        index: usize,
        /// The bad value.
        value: f32,
    },
    /// A MuJoCo environment was asked for in a build without the `mujoco` feature.
    #[error(
        "environment `{name}` needs MuJoCo, but peerrl was built without MuJoCo support; \
         rebuild with --features mujoco (after `bash scripts/setup.sh`)"
    )]
    MujocoNotBuilt {
        /// The name asked for.
        name: String,
    },
    /// A MuJoCo environment could not be made.
    #[cfg(feature = "mujoco")]
    #[error(transparent)]
    Mujoco(#[from] mujoco::MujocoError),
}

/// The outcome of one environment step.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// The observation after the step.
    pub observation: Vec<f32>,
    /// The reward for the step.
    pub reward: f32,
    /// The task ended (goal reached); values do not bootstrap past this step.
    pub terminated: bool,
    /// The episode hit its time limit.
    pub truncated: bool,
    /// The task's own success criterion held on this step (false for tasks without one).
    pub success: bool,
}

/// An environment with Gymnasium semantics (see the module documentation).
pub trait Env: Send {
    /// Length of an observation vector.
    fn obs_dim(&self) -> usize;
    /// Length of an action vector; every component lies in [-1, 1].
    fn act_dim(&self) -> usize;
    /// The time limit: the step with this index (1-based) is truncated.
    fn max_episode_steps(&self) -> usize;
    /// Start a new episode and return its first observation; `seed` drives any randomness of
    /// the initial state.
    fn reset(&mut self, seed: u64) -> Vec<f32>;
    /// Apply `action` and advance one step.
    ///
    /// # Panics
    ///
    /// Implementations may panic when `action.len() != self.act_dim()`; callers holding actions
    /// of unknown origin check them first with [`check_action`].
    fn step(&mut self, action: &[f32]) -> Step;
    /// The simulator state behind the current observation, for environments that have one
    /// (MuJoCo); dataset collection stores it as D4RL's `infos/qpos`, `infos/qvel` and
    /// `infos/<name>` for each further value.
    /// Environments without a simulator return `None`.
    fn physics_state(&self) -> Option<PhysicsState> {
        None
    }
}

/// A physics simulator's full state: generalised positions and velocities (MuJoCo's `qpos`
/// and `qvel`), from which the observation can be recomputed, and what else a reset drew into
/// the task (AntMaze's goal, an Adroit task's layout), named as D4RL names it under `infos/`.
#[derive(Debug, Clone, PartialEq)]
pub struct PhysicsState {
    /// Generalised positions, `[nq]`.
    pub qpos: Vec<f64>,
    /// Generalised velocities, `[nv]`.
    pub qvel: Vec<f64>,
    /// The further values, by name (empty for the locomotion tasks).
    pub extras: Vec<(&'static str, Vec<f64>)>,
}

impl PhysicsState {
    /// The state as a transition carries it.
    pub fn row(&self) -> StateRow<'_> {
        StateRow {
            qpos: &self.qpos,
            qvel: &self.qvel,
            extras: &self.extras,
        }
    }

    /// Empty columns of this state's widths and names, to collect states like it.
    pub fn columns(&self) -> SimulatorStates {
        SimulatorStates::empty(self.qpos.len(), self.qvel.len())
            .with_extras(self.extras.iter().map(|(name, v)| (*name, v.len())))
    }
}

/// Gymnasium's MuJoCo locomotion tasks, which [`make_env`] makes when built with the `mujoco`
/// feature.
pub const LOCOMOTION_ENVS: &[&str] = &["Hopper-v5", "HalfCheetah-v5", "Walker2d-v5", "Ant-v5"];

/// Gymnasium-Robotics' AntMaze tasks and their D4RL evaluation variants, which [`make_env`]
/// makes when built with the `mujoco` feature.
pub const ANT_MAZE_ENVS: &[&str] = &[
    "AntMaze_UMaze-v5",
    "AntMaze_Medium-v5",
    "AntMaze_Large-v5",
    "antmaze-umaze",
    "antmaze-medium",
    "antmaze-large",
];

/// Ant walking to goals on open ground: what AntMaze datasets' low-level controller is trained
/// on (peerrl's own task; made when built with the `mujoco` feature).
pub const ANT_GOAL_ENV: &str = "AntGoal";

/// Gymnasium-Robotics' Adroit hand tasks, which [`make_env`] makes when built with the `mujoco`
/// feature.
pub const ADROIT_ENVS: &[&str] = &[
    "AdroitHandPen-v1",
    "AdroitHandDoor-v1",
    "AdroitHandHammer-v1",
    "AdroitHandRelocate-v1",
];

/// The environment names [`make_env`] accepts: the toy tasks, and with the `mujoco` feature
/// every MuJoCo task.
pub fn known_envs() -> Vec<&'static str> {
    let mut names = vec!["lineworld", "gridworld"];
    if cfg!(feature = "mujoco") {
        names.extend_from_slice(LOCOMOTION_ENVS);
        names.extend_from_slice(ANT_MAZE_ENVS);
        names.push(ANT_GOAL_ENV);
        names.extend_from_slice(ADROIT_ENVS);
    }
    names
}

impl EnvError {
    /// [`EnvError::UnknownEnv`] for `name`, listing [`known_envs`].
    pub fn unknown_env(name: &str) -> Self {
        Self::UnknownEnv {
            name: name.to_owned(),
            known: known_envs().join(", "),
        }
    }
}

/// The dataset names [`make_builtin_dataset`] accepts.
pub const BUILTIN_DATASETS: &[&str] = &[
    "lineworld-easy",
    "lineworld-random",
    "lineworld-medium",
    "lineworld-hard",
    "gridworld",
];

/// Make the environment called `name` (one of [`known_envs`]); gridworld uses its default map,
/// the MuJoCo tasks Gymnasium's default parameters.
pub fn make_env(name: &str) -> Result<Box<dyn Env>, EnvError> {
    match name {
        "lineworld" => Ok(Box::new(Lineworld::new())),
        "gridworld" => Ok(Box::new(Gridworld::new(GridLayout::default_map()))),
        #[cfg(feature = "mujoco")]
        _ if LOCOMOTION_ENVS.contains(&name) => Ok(Box::new(mujoco::Locomotion::by_name(name)?)),
        #[cfg(feature = "mujoco")]
        _ if ANT_MAZE_ENVS.contains(&name) => Ok(Box::new(mujoco::AntMaze::by_name(name)?)),
        #[cfg(feature = "mujoco")]
        _ if ADROIT_ENVS.contains(&name) => Ok(Box::new(mujoco::Adroit::by_name(name)?)),
        #[cfg(feature = "mujoco")]
        ANT_GOAL_ENV => Ok(Box::new(mujoco::AntGoal::new(
            mujoco::AntGoalConfig::default(),
        )?)),
        #[cfg(not(feature = "mujoco"))]
        _ if LOCOMOTION_ENVS.contains(&name)
            || ANT_MAZE_ENVS.contains(&name)
            || ADROIT_ENVS.contains(&name)
            || name == ANT_GOAL_ENV =>
        {
            Err(EnvError::MujocoNotBuilt {
                name: name.to_owned(),
            })
        }
        _ => Err(EnvError::unknown_env(name)),
    }
}

/// The environment in which a dataset was collected and its policies are evaluated: the
/// built-in datasets' own, or for a D4RL- or Minari-style name of a locomotion dataset
/// (`hopper-medium-v2`, `halfcheetah_expert.hdf5`, `mujoco/walker2d/simple-v0`) the matching v5
/// task.
///
/// ```
/// assert_eq!(peerrl::envs::env_for_dataset("lineworld-hard"), Ok("lineworld"));
/// assert_eq!(peerrl::envs::env_for_dataset("data/hopper-medium-v2.hdf5"), Ok("Hopper-v5"));
/// assert_eq!(peerrl::envs::env_for_dataset("antmaze-medium-play-v2"), Ok("antmaze-medium"));
/// ```
pub fn env_for_dataset(dataset_name: &str) -> Result<&'static str, EnvError> {
    match dataset_name {
        "lineworld-easy" | "lineworld-random" | "lineworld-medium" | "lineworld-hard" => {
            Ok("lineworld")
        }
        "gridworld" => Ok("gridworld"),
        _ => locomotion_env_for_dataset(dataset_name).ok_or_else(|| unknown_dataset(dataset_name)),
    }
}

/// The v5 task of a locomotion dataset, from the robot named first in the dataset's file name
/// (or, for Minari's `mujoco/<robot>/<kind>` ids, after `mujoco/`); for an AntMaze dataset
/// (`antmaze-medium-play-v2`, Minari's `D4RL/antmaze/large-diverse-v1`) the evaluation task of
/// its maze; for an Adroit dataset (`pen-human-v1`, `D4RL/door/expert-v2`) its hand task.
fn locomotion_env_for_dataset(dataset_name: &str) -> Option<&'static str> {
    let lower = dataset_name.to_ascii_lowercase();
    let name = match lower
        .strip_prefix("mujoco/")
        .or_else(|| lower.strip_prefix("d4rl/"))
    {
        Some(minari_id) => minari_id,
        None => lower.rsplit('/').next().unwrap_or(&lower),
    };
    let mut words = name.split(['-', '_', '/', '.']);
    let robot = words.next().unwrap_or(name);
    if robot == "antmaze" {
        return match words.next()? {
            "umaze" => Some("antmaze-umaze"),
            "medium" => Some("antmaze-medium"),
            "large" => Some("antmaze-large"),
            _ => None,
        };
    }
    match robot {
        "pen" => Some("AdroitHandPen-v1"),
        "door" => Some("AdroitHandDoor-v1"),
        "hammer" => Some("AdroitHandHammer-v1"),
        "relocate" => Some("AdroitHandRelocate-v1"),
        "hopper" => Some("Hopper-v5"),
        "halfcheetah" => Some("HalfCheetah-v5"),
        "walker2d" => Some("Walker2d-v5"),
        "ant" => Some("Ant-v5"),
        _ => None,
    }
}

/// Build the built-in dataset `name` (one of [`BUILTIN_DATASETS`]).
///
/// Lineworld datasets are fixed and ignore `seed`; the gridworld dataset is collected by a
/// random policy seeded with `seed`, at the paper's sizes (3·10^5 steps, last 2·10^5 kept).
pub fn make_builtin_dataset(name: &str, seed: u64) -> Result<DatasetParts, EnvError> {
    let variant = match name {
        "gridworld" => {
            return Ok(gridworld_dataset(
                &GridLayout::default_map(),
                seed,
                DEFAULT_TOTAL_STEPS,
                DEFAULT_KEEP_LAST,
            ));
        }
        "lineworld-easy" => LineworldVariant::Easy,
        "lineworld-random" => LineworldVariant::Random,
        "lineworld-medium" => LineworldVariant::Medium,
        "lineworld-hard" => LineworldVariant::Hard,
        _ => return Err(unknown_dataset(name)),
    };
    Ok(lineworld_dataset(variant))
}

/// Check that `action` fits an environment called `env` with `act_dim` components: right
/// length, every component finite.
pub fn check_action(env: &'static str, act_dim: usize, action: &[f32]) -> Result<(), EnvError> {
    if action.len() != act_dim {
        return Err(EnvError::ActionLength {
            env,
            expected: act_dim,
            got: action.len(),
        });
    }
    match action.iter().position(|a| !a.is_finite()) {
        Some(index) => Err(EnvError::NonFiniteAction {
            env,
            index,
            value: action[index],
        }),
        None => Ok(()),
    }
}

fn unknown_dataset(name: &str) -> EnvError {
    EnvError::UnknownDataset {
        name: name.to_owned(),
        closest: closest_builtin_dataset(name),
        known: BUILTIN_DATASETS.join(", "),
    }
}

/// The error for a dataset `name` that is neither a file nor one of [`BUILTIN_DATASETS`].
pub fn no_such_dataset(name: &str) -> EnvError {
    EnvError::NoSuchDataset {
        name: name.to_owned(),
        closest: closest_builtin_dataset(name),
        known: BUILTIN_DATASETS.join(", "),
    }
}

/// The built-in dataset whose name is nearest to `name` in edits, if it is near enough (at most
/// one edit per four characters) to be a typo of it rather than another name.
fn closest_builtin_dataset(name: &str) -> Option<&'static str> {
    let name = name.to_lowercase();
    BUILTIN_DATASETS
        .iter()
        .map(|&known| (edit_distance(&name, known), known))
        .min()
        .filter(|&(distance, _)| 4 * distance <= name.chars().count())
        .map(|(_, known)| known)
}

/// The Levenshtein distance between `a` and `b`: single-character insertions, deletions and
/// substitutions, counted over characters.
fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut previous: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut current = vec![i + 1; b.len() + 1];
        for (j, &cb) in b.iter().enumerate() {
            let substitution = previous[j] + usize::from(ca != cb);
            current[j + 1] = substitution.min(previous[j + 1] + 1).min(current[j] + 1);
        }
        previous = current;
    }
    previous[b.len()]
}

fn did_you_mean(closest: Option<&str>) -> String {
    closest.map_or_else(String::new, |name| format!(" (did you mean `{name}`?)"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_env_is_a_clear_error() {
        let err = make_env("hopper-medium").err().map(|e| e.to_string());
        assert_eq!(
            err,
            Some(format!(
                "unknown environment `hopper-medium`; known environments: {}",
                known_envs().join(", ")
            ))
        );
        assert!(known_envs().starts_with(&["lineworld", "gridworld"]));
    }

    #[cfg(not(feature = "mujoco"))]
    #[test]
    fn locomotion_env_without_the_feature_says_how_to_rebuild() {
        let message = make_env("Hopper-v5").err().map(|e| e.to_string()).unwrap();
        assert!(
            message.contains("rebuild with --features mujoco"),
            "{message}"
        );
    }

    #[cfg(feature = "mujoco")]
    #[test]
    fn every_locomotion_env_is_known_and_made() {
        for &name in LOCOMOTION_ENVS {
            assert!(known_envs().contains(&name), "{name}");
            assert_eq!(make_env(name).unwrap().max_episode_steps(), 1000, "{name}");
        }
    }

    #[test]
    fn locomotion_and_ant_maze_dataset_names_map_to_their_tasks() {
        let cases = [
            ("hopper-medium-v2", "Hopper-v5"),
            ("halfcheetah-medium-expert-v2", "HalfCheetah-v5"),
            ("runs/data/Walker2d_medium_replay.hdf5", "Walker2d-v5"),
            ("ant-random-v2", "Ant-v5"),
            ("mujoco/hopper/expert-v0", "Hopper-v5"),
            ("antmaze-umaze-v2", "antmaze-umaze"),
            ("antmaze-medium-play-v2", "antmaze-medium"),
            ("D4RL/antmaze/large-diverse-v1", "antmaze-large"),
            ("pen-human-v1", "AdroitHandPen-v1"),
            ("D4RL/door/expert-v2", "AdroitHandDoor-v1"),
        ];
        for (dataset, env) in cases {
            assert_eq!(env_for_dataset(dataset), Ok(env), "{dataset}");
        }
        for dataset in ["antmaze-huge-v2", "pens-human-v1", "hoppers"] {
            assert!(env_for_dataset(dataset).is_err(), "{dataset}");
        }
    }

    #[test]
    fn unknown_dataset_is_a_clear_error() {
        let err = make_builtin_dataset("lineworld-expert", 0).unwrap_err();
        let message = err.to_string();
        assert!(message.contains("`lineworld-expert`"), "{message}");
        assert!(message.contains("lineworld-hard, gridworld"), "{message}");
        assert_eq!(env_for_dataset("lineworld-expert"), Err(err));
    }

    #[test]
    fn a_mistyped_dataset_name_is_answered_with_the_nearest_builtin_one() {
        let message = make_builtin_dataset("lineworld-hrad", 0)
            .unwrap_err()
            .to_string();
        assert!(
            message.contains("(did you mean `lineworld-hard`?)"),
            "{message}"
        );
        assert_eq!(closest_builtin_dataset("Gridwold"), Some("gridworld"));
        assert_eq!(closest_builtin_dataset("lineworld-expert"), None);
        assert_eq!(closest_builtin_dataset("hopper-medium-v2"), None);
        let message = no_such_dataset("data.hdf5").to_string();
        assert_eq!(
            message,
            format!(
                "`data.hdf5` is neither a dataset file nor a built-in dataset; built-in \
                 datasets: {}",
                BUILTIN_DATASETS.join(", ")
            )
        );
    }

    #[test]
    fn edit_distance_counts_insertions_deletions_and_substitutions() {
        assert_eq!(edit_distance("", "abc"), 3);
        assert_eq!(edit_distance("abc", "abc"), 0);
        assert_eq!(edit_distance("hrad", "hard"), 2);
        assert_eq!(edit_distance("kitten", "sitting"), 3);
    }

    #[test]
    fn every_builtin_dataset_has_an_env_whose_dimensions_match() {
        for &name in BUILTIN_DATASETS {
            let env = make_env(env_for_dataset(name).unwrap()).unwrap();
            let data = make_builtin_dataset(name, 0).unwrap();
            assert_eq!(
                (data.obs_dim, data.act_dim),
                (env.obs_dim(), env.act_dim()),
                "{name}"
            );
            assert!(!data.is_empty(), "{name}");
        }
    }

    #[test]
    fn check_action_rejects_wrong_length_and_nan() {
        assert_eq!(check_action("gridworld", 2, &[0.5, -1.0]), Ok(()));
        assert_eq!(
            check_action("gridworld", 2, &[0.5])
                .unwrap_err()
                .to_string(),
            "gridworld: action has 1 components but the action space has 2"
        );
        assert_eq!(
            check_action("lineworld", 1, &[f32::NAN])
                .unwrap_err()
                .to_string(),
            "lineworld: action component 0 is NaN, not a finite number"
        );
    }
}
