//! peerrl's MuJoCo environments against Gymnasium 1.4.0 and Gymnasium-Robotics 1.4.2, bit for
//! bit.
//!
//! For each task, `scripts/gym_reference.py` (run with the `.venv` python that
//! `scripts/setup.sh` makes, or `$PEERRL_PYTHON`) records a Gymnasium trajectory under seeded
//! random f32 actions, resetting after every termination or truncation. The Rust environment
//! starts each episode from Gymnasium's recorded initial state (and goal), takes the same
//! actions, and must reproduce every f64 value Gymnasium returns — the observation (before
//! peerrl's cast to f32), the reward, `qpos` and `qvel` — to the bit, and the same terminated and
//! truncated flags.
//! A missing python environment fails the tests rather than skipping them.
#![cfg(feature = "mujoco")]

use std::ops::Range;
use std::path::{Path, PathBuf};
use std::process::Command;

use peerrl::envs::mujoco::{
    Adroit, AntMaze, AntMazeConfig, DotKernel, ExactStep, Locomotion, MazeReward,
};

/// Steps recorded per task: past one 1000-step time limit, so HalfCheetah truncates once.
const STEPS: usize = 1500;

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn python() -> PathBuf {
    let python = std::env::var_os("PEERRL_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace_root().join(".venv/bin/python"));
    assert!(
        python.is_file(),
        "{} not found: run `bash scripts/setup.sh` to make .venv (or set PEERRL_PYTHON to a \
         python with gymnasium[mujoco]==1.4.0 and mujoco==3.17.0)",
        python.display()
    );
    python
}

/// One recorded Gymnasium trajectory.
struct Reference {
    act_dim: usize,
    obs_dim: usize,
    nq: usize,
    nv: usize,
    actions: Vec<f32>,
    observations: Vec<f64>,
    rewards: Vec<f64>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    qpos: Vec<f64>,
    qvel: Vec<f64>,
    reset_qpos: Vec<f64>,
    reset_qvel: Vec<f64>,
    reset_observations: Vec<f64>,
    reset_params: Vec<f64>,
}

fn read_f64(dir: &Path, name: &str) -> Vec<f64> {
    let bytes = std::fs::read(dir.join(name)).unwrap();
    bytes
        .chunks_exact(8)
        .map(|b| f64::from_le_bytes(b.try_into().unwrap()))
        .collect()
}

fn read_flags(dir: &Path, name: &str) -> Vec<bool> {
    std::fs::read(dir.join(name))
        .unwrap()
        .iter()
        .map(|&b| b != 0)
        .collect()
}

fn record(env_id: &str, seed: u64, kwargs: &str) -> Reference {
    let dir = tempfile::tempdir().unwrap();
    let script = workspace_root().join("scripts/gym_reference.py");
    let output = Command::new(python())
        .arg(&script)
        .args([env_id, &seed.to_string(), &STEPS.to_string()])
        .arg(dir.path())
        .arg(kwargs)
        // MuJoCo's Python bindings write their warnings to MUJOCO_LOG.TXT in the working directory.
        .current_dir(dir.path())
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "{} failed: {}",
        script.display(),
        String::from_utf8_lossy(&output.stderr)
    );
    let dir = dir.path();
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("meta.json")).unwrap()).unwrap();
    let dim = |key: &str| meta[key].as_u64().unwrap() as usize;
    let actions = std::fs::read(dir.join("actions.f32"))
        .unwrap()
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
        .collect();
    Reference {
        act_dim: dim("act_dim"),
        obs_dim: dim("obs_dim"),
        nq: dim("nq"),
        nv: dim("nv"),
        actions,
        observations: read_f64(dir, "observations.f64"),
        rewards: read_f64(dir, "rewards.f64"),
        terminated: read_flags(dir, "terminated.u8"),
        truncated: read_flags(dir, "truncated.u8"),
        qpos: read_f64(dir, "qpos.f64"),
        qvel: read_f64(dir, "qvel.f64"),
        reset_qpos: read_f64(dir, "reset_qpos.f64"),
        reset_qvel: read_f64(dir, "reset_qvel.f64"),
        reset_observations: read_f64(dir, "reset_observations.f64"),
        reset_params: read_f64(dir, "reset_params.f64"),
    }
}

fn bits(values: &[f64]) -> Vec<u64> {
    values.iter().map(|x| x.to_bits()).collect()
}

fn row(values: &[f64], width: usize, index: usize) -> &[f64] {
    &values[index * width..(index + 1) * width]
}

/// What the trajectory went through, so a test can require termination or truncation.
#[derive(Debug, Default)]
struct Episodes {
    terminations: usize,
    truncations: usize,
}

/// What the replay needs of an environment: starting an episode at a recorded state and what
/// else the reset drew (a goal, a layout), and exact steps.
trait ExactEnv: peerrl::envs::Env {
    fn start(&mut self, qpos: &[f64], qvel: &[f64], params: &[f64]) -> Vec<f64>;
    fn exact_step(&mut self, action: &[f32]) -> ExactStep;
    fn positions(&self) -> &[f64];
    fn velocities(&self) -> &[f64];
}

/// `ExactEnv` for an environment whose episode starts with `$start(env, qpos, qvel, params)`.
macro_rules! exact_env {
    ($env:ty, |$self_:ident, $qpos:ident, $qvel:ident, $params:ident| $start:expr) => {
        impl ExactEnv for $env {
            fn start(&mut $self_, $qpos: &[f64], $qvel: &[f64], $params: &[f64]) -> Vec<f64> {
                $start.unwrap()
            }
            fn exact_step(&mut self, action: &[f32]) -> ExactStep {
                self.step_exact(action)
            }
            fn positions(&self) -> &[f64] {
                self.qpos()
            }
            fn velocities(&self) -> &[f64] {
                self.qvel()
            }
        }
    };
}

exact_env!(Locomotion, |self, qpos, qvel, _params| self
    .set_state(qpos, qvel));
exact_env!(AntMaze, |self, qpos, qvel, goal| self.set_state(
    qpos,
    qvel,
    [goal[0], goal[1]]
));
exact_env!(Adroit, |self, qpos, qvel, layout| self
    .set_state(qpos, qvel, layout));

/// Where a replay may differ from Gymnasium, in units in the last place (ULPs).
struct Ulps {
    reward: u64,
    /// Observation entries computed with a NumPy function whose rounding the C library's does
    /// not reproduce, and how far they may be off.
    observation: Option<(Range<usize>, u64)>,
}

const EXACT: Ulps = Ulps {
    reward: 0,
    observation: None,
};

fn assert_observation(at: &str, got: &[f64], want: &[f64], ulps: &Ulps) {
    assert_eq!(got.len(), want.len(), "{at}: observation length");
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        let allowed = match &ulps.observation {
            Some((range, n)) if range.contains(&i) => *n,
            _ => 0,
        };
        assert!(
            g.to_bits().abs_diff(w.to_bits()) <= allowed,
            "{at}: observation[{i}] {g} vs gymnasium {w}\n{got:?}\n{want:?}"
        );
    }
}

/// Replays `reference` in the Rust environment and requires it to match bit for bit, but for
/// what `ulps` allows.
fn replay<E: ExactEnv>(env_id: &str, env: &mut E, reference: &Reference, ulps: &Ulps) -> Episodes {
    assert_eq!(
        (env.act_dim(), env.obs_dim()),
        (reference.act_dim, reference.obs_dim),
        "{env_id}: dimensions"
    );
    let params_len = reference.reset_params.len() * reference.nq / reference.reset_qpos.len();
    let mut episodes = Episodes::default();
    let mut episode = 0;
    let start_episode = |env: &mut E, episode: usize| {
        let observation = env.start(
            row(&reference.reset_qpos, reference.nq, episode),
            row(&reference.reset_qvel, reference.nv, episode),
            row(&reference.reset_params, params_len, episode),
        );
        assert_observation(
            &format!("{env_id}: first observation of episode {episode}"),
            &observation,
            row(&reference.reset_observations, reference.obs_dim, episode),
            ulps,
        );
    };
    start_episode(env, episode);
    for t in 0..STEPS {
        let action = &reference.actions[t * reference.act_dim..(t + 1) * reference.act_dim];
        let step = env.exact_step(action);
        let at = format!("{env_id}: step {t} (episode {episode})");
        assert_eq!(
            bits(env.positions()),
            bits(row(&reference.qpos, reference.nq, t)),
            "{at}: qpos"
        );
        assert_eq!(
            bits(env.velocities()),
            bits(row(&reference.qvel, reference.nv, t)),
            "{at}: qvel"
        );
        assert_observation(
            &at,
            &step.observation,
            row(&reference.observations, reference.obs_dim, t),
            ulps,
        );
        assert!(
            step.reward
                .to_bits()
                .abs_diff(reference.rewards[t].to_bits())
                <= ulps.reward,
            "{at}: reward {} vs gymnasium {}",
            step.reward,
            reference.rewards[t]
        );
        assert_eq!(
            (step.terminated, step.truncated),
            (reference.terminated[t], reference.truncated[t]),
            "{at}: (terminated, truncated)"
        );
        if step.terminated || step.truncated {
            episodes.terminations += usize::from(step.terminated);
            episodes.truncations += usize::from(step.truncated);
            episode += 1;
            start_episode(env, episode);
        }
    }
    episodes
}

fn replay_locomotion(env_id: &str, seed: u64) -> Episodes {
    let mut env = Locomotion::by_name(env_id).unwrap();
    replay(env_id, &mut env, &record(env_id, seed, "{}"), &EXACT)
}

#[test]
fn hopper_matches_gymnasium_bit_for_bit() {
    let episodes = replay_locomotion("Hopper-v5", 1);
    assert!(episodes.terminations >= 10, "{episodes:?}");
}

#[test]
fn walker2d_matches_gymnasium_bit_for_bit() {
    let episodes = replay_locomotion("Walker2d-v5", 2);
    assert!(episodes.terminations >= 10, "{episodes:?}");
}

#[test]
fn half_cheetah_matches_gymnasium_bit_for_bit() {
    let episodes = replay_locomotion("HalfCheetah-v5", 3);
    assert_eq!((episodes.terminations, episodes.truncations), (0, 1));
}

#[test]
fn ant_matches_gymnasium_bit_for_bit() {
    let episodes = replay_locomotion("Ant-v5", 4);
    assert!(
        episodes.terminations + episodes.truncations >= 1,
        "{episodes:?}"
    );
}

#[test]
fn ant_maze_matches_gymnasium_robotics_bit_for_bit() {
    for (id, seed) in [("AntMaze_UMaze-v5", 5), ("AntMaze_Medium-v5", 6)] {
        let mut env = AntMaze::by_name(id).unwrap();
        let episodes = replay(id, &mut env, &record(id, seed, "{}"), &EXACT);
        assert!(episodes.truncations >= 1, "{id}: {episodes:?}");
    }
}

/// Random actions never reach a goal, so the sparse reward above is 0 throughout; the dense
/// reward, `exp(−distance)`, checks the distance at every step. NumPy's vectorised `exp` and the
/// C library's round differently in the last place now and then, so the dense reward is the
/// one value allowed to differ, by one unit in the last place.
#[test]
fn ant_maze_dense_reward_matches_gymnasium_robotics_bit_for_bit() {
    let id = "AntMaze_UMaze-v5";
    let config = AntMazeConfig {
        reward_type: MazeReward::Dense,
        ..AntMazeConfig::by_name(id).unwrap()
    };
    let mut env = AntMaze::new(id, config).unwrap();
    let reference = record(id, 9, r#"{"reward_type": "dense"}"#);
    assert!(reference.rewards.iter().all(|&r| r > 0.0 && r < 1.0));
    let ulps = Ulps {
        reward: 1,
        observation: None,
    };
    replay(id, &mut env, &reference, &ulps);
}

/// The D4RL evaluation variants are Gymnasium-Robotics' AntMaze with D4RL's start and goal
/// cells, the episode ending on arrival and no contact forces observed; the goal radius (D4RL's
/// 0.5, Gymnasium-Robotics' fixed 0.45) is set back here to compare, and the goal observed, as
/// Gymnasium-Robotics always observes it.
#[test]
fn d4rl_ant_maze_variants_match_gymnasium_robotics_bit_for_bit() {
    for (id, gymnasium_id, seed) in [
        ("antmaze-umaze", "AntMaze_UMaze-v5", 7),
        ("antmaze-large", "AntMaze_Large-v5", 8),
    ] {
        let config = AntMazeConfig {
            goal_threshold: 0.45,
            observe_goal: true,
            ..AntMazeConfig::by_name(id).unwrap()
        };
        let map: Vec<Vec<serde_json::Value>> = config
            .maze_map
            .iter()
            .map(|row| {
                row.chars()
                    .map(|c| match c {
                        '0' | '1' => serde_json::json!(c.to_digit(10).unwrap()),
                        other => serde_json::json!(other.to_string()),
                    })
                    .collect()
            })
            .collect();
        let kwargs = serde_json::json!({
            "maze_map": map,
            "continuing_task": false,
            "include_cfrc_ext_in_observation": false,
        });
        let reference = record(gymnasium_id, seed, &kwargs.to_string());
        let mut env = AntMaze::new(id, config).unwrap();
        let episodes = replay(id, &mut env, &reference, &EXACT);
        assert!(episodes.truncations >= 1, "{id}: {episodes:?}");
    }
}

/// The core NumPy's OpenBLAS runs in a Python process started as the replays' are, as
/// `openblas_get_corename` names it.
fn numpys_openblas_core() -> String {
    let script = r#"
import ctypes, pathlib, numpy
libs = sorted((pathlib.Path(numpy.__file__).parent.parent / "numpy.libs").glob("libscipy_openblas*.so"))
lib = ctypes.CDLL(str(libs[0]))
for name in ("scipy_openblas_get_corename64_", "scipy_openblas_get_corename", "openblas_get_corename64_", "openblas_get_corename"):
    if hasattr(lib, name):
        function = getattr(lib, name)
        function.restype = ctypes.c_char_p
        print(function().decode())
        break
"#;
    let output = Command::new(python())
        .args(["-c", script])
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "asking NumPy's OpenBLAS for its core failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    String::from_utf8(output.stdout).unwrap().trim().to_string()
}

/// The Adroit rewards hold BLAS dot products, whose rounding depends on the `ddot` kernel
/// OpenBLAS picks on this machine: peerrl must pick the same one.
#[test]
fn numpys_openblas_runs_the_dot_kernel_peerrl_follows() {
    let core = numpys_openblas_core();
    assert_eq!(
        DotKernel::for_core_name(&core),
        Some(DotKernel::running()),
        "NumPy's OpenBLAS runs its {core:?} core (OPENBLAS_CORETYPE={:?}), while peerrl follows \
         the {:?} order",
        std::env::var("OPENBLAS_CORETYPE").ok(),
        DotKernel::running()
    );
}

#[test]
fn adroit_pen_door_and_relocate_match_gymnasium_robotics_bit_for_bit() {
    for (id, seed) in [
        ("AdroitHandPen-v1", 10),
        ("AdroitHandDoor-v1", 11),
        ("AdroitHandRelocate-v1", 12),
    ] {
        let mut env = Adroit::by_name(id).unwrap();
        let episodes = replay(id, &mut env, &record(id, seed, "{}"), &EXACT);
        assert!(episodes.truncations >= 5, "{id}: {episodes:?}");
    }
}

/// The hammer's observation holds the hammer's Euler angles (entries 39..42), which NumPy
/// computes with its vectorised `arctan2`; the C library's `atan2` rounds about one result in
/// fifteen differently in the last place, so those three entries may differ by a few ULPs.
/// Everything else, the reward included, must match to the bit.
#[test]
fn adroit_hammer_matches_gymnasium_robotics_but_for_its_euler_angles() {
    let id = "AdroitHandHammer-v1";
    let mut env = Adroit::by_name(id).unwrap();
    let ulps = Ulps {
        reward: 0,
        observation: Some((39..42, 4)),
    };
    let episodes = replay(id, &mut env, &record(id, 13, "{}"), &ulps);
    assert!(episodes.truncations >= 5, "{episodes:?}");
}
