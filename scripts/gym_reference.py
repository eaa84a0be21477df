"""Record a Gymnasium MuJoCo trajectory under seeded random actions, for peerrl's identity tests.

Usage: gym_reference.py ENV_ID SEED STEPS OUT_DIR [KWARGS_JSON]

KWARGS_JSON, a JSON object, is passed to gymnasium.make. Gymnasium-Robotics' environments
(AntMaze_*, AdroitHand*) are registered too; their dictionary observations are flattened as
peerrl flattens Minari's (achieved_goal, observation, desired_goal), and what each reset drew
besides the state is recorded as well (reset_params.f64): AntMaze's goal, or the Adroit task's
layout (the pen target's orientation, the door's or the nail board's position, the ball's and
the target's positions).

Resets ENV_ID (made with gymnasium.make, so with its TimeLimit) with SEED, draws STEPS float32
actions uniform in [-1, 1) from numpy's generator seeded with SEED, and steps through them,
resetting after every termination or truncation. Writes raw little-endian arrays to OUT_DIR:
  actions.f32          STEPS x act_dim
  observations.f64     STEPS x obs_dim   observation after each step
  rewards.f64          STEPS
  terminated.u8, truncated.u8   STEPS
  qpos.f64, qvel.f64   STEPS x nq, STEPS x nv   state after each step
  reset_qpos.f64, reset_qvel.f64, reset_observations.f64, reset_params.f64   one row per episode start
and meta.json with the dimensions and counts. Binary, so every float arrives bit for bit.
"""

import json
import sys
from pathlib import Path

import gymnasium as gym
import gymnasium_robotics
import numpy as np

gym.register_envs(gymnasium_robotics)


def reset_params(env):
    """What a reset drew into the task besides qpos and qvel."""
    u = env.unwrapped
    name = type(u).__name__
    if hasattr(u, "goal"):
        return np.asarray(u.goal, dtype=np.float64)
    if name == "AdroitHandPenEnv":
        return u.model.body_quat[u.target_obj_body_id].copy()
    if name == "AdroitHandDoorEnv":
        return u.model.body_pos[u.door_body_id].copy()
    if name == "AdroitHandHammerEnv":
        return u.model.body_pos[u.target_body_id].copy()
    if name == "AdroitHandRelocateEnv":
        return np.concatenate([u.model.body_pos[u.obj_body_id], u.model.site_pos[u.target_obj_site_id]])
    return np.zeros(0)


def flat(observation):
    if isinstance(observation, dict):
        parts = [observation[key] for key in ("achieved_goal", "observation", "desired_goal")]
        return np.concatenate(parts).astype(np.float64)
    return np.asarray(observation, dtype=np.float64).copy()


def main() -> None:
    env_id, seed, steps, out = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), Path(sys.argv[4])
    kwargs = json.loads(sys.argv[5]) if len(sys.argv) > 5 else {}
    out.mkdir(parents=True, exist_ok=True)
    env = gym.make(env_id, **kwargs)
    data = env.unwrapped.data
    act_dim = env.action_space.shape[0]
    actions = np.random.default_rng(seed).uniform(-1.0, 1.0, size=(steps, act_dim)).astype(np.float32)

    resets = {"qpos": [], "qvel": [], "observations": [], "params": []}

    def record_reset(observation):
        resets["qpos"].append(data.qpos.copy())
        resets["qvel"].append(data.qvel.copy())
        resets["observations"].append(flat(observation))
        resets["params"].append(reset_params(env))

    observation, _ = env.reset(seed=seed)
    record_reset(observation)
    trajectory = {"observations": [], "rewards": [], "terminated": [], "truncated": [], "qpos": [], "qvel": []}
    for action in actions:
        observation, reward, terminated, truncated, _ = env.step(action)
        trajectory["observations"].append(flat(observation))
        trajectory["rewards"].append(np.float64(reward))
        trajectory["terminated"].append(bool(terminated))
        trajectory["truncated"].append(bool(truncated))
        trajectory["qpos"].append(data.qpos.copy())
        trajectory["qvel"].append(data.qvel.copy())
        if terminated or truncated:
            observation, _ = env.reset()
            record_reset(observation)

    little = "<f8"
    actions.astype("<f4").tofile(out / "actions.f32")
    for name in ("observations", "qpos", "qvel"):
        np.asarray(trajectory[name], dtype=little).tofile(out / f"{name}.f64")
    np.asarray(trajectory["rewards"], dtype=little).tofile(out / "rewards.f64")
    for name in ("terminated", "truncated"):
        np.asarray(trajectory[name], dtype=np.uint8).tofile(out / f"{name}.u8")
    for name, rows in resets.items():
        np.asarray(rows, dtype=little).tofile(out / f"reset_{name}.f64")
    meta = {
        "env_id": env_id,
        "steps": steps,
        "episodes": len(resets["qpos"]),
        "act_dim": act_dim,
        "obs_dim": int(flat(observation).size),
        "nq": int(data.qpos.size),
        "nv": int(data.qvel.size),
    }
    (out / "meta.json").write_text(json.dumps(meta))


if __name__ == "__main__":
    main()
