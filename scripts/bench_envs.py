"""Gymnasium's (and Gymnasium-Robotics') environment steps per second, timed as peerrl's
`experiments::bench::env_speed` times its own.

Usage: bench_envs.py STEPS SEED ENV_ID [ENV_ID ...]

For each environment (made with gymnasium.make, wrappers included): STEPS uniform random float32
actions in [-1, 1] drawn before the clock starts, one thread, a reset after every termination
or truncation, resets included in the time. Prints one JSON object per environment.
"""

import json
import sys
import time

import gymnasium as gym
import gymnasium_robotics
import numpy as np

gym.register_envs(gymnasium_robotics)


def steps_per_second(env_id: str, steps: int, seed: int) -> float:
    env = gym.make(env_id)
    act_dim = env.action_space.shape[0]
    actions = np.random.default_rng(seed).uniform(-1.0, 1.0, size=(steps, act_dim)).astype(np.float32)
    episode = 0
    start = time.perf_counter()
    env.reset(seed=seed)
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            episode += 1
            env.reset(seed=seed + episode)
    return steps / (time.perf_counter() - start)


def main() -> None:
    steps, seed = int(sys.argv[1]), int(sys.argv[2])
    for env_id in sys.argv[3:]:
        print(json.dumps({"env": env_id, "steps_per_second": steps_per_second(env_id, steps, seed)}), flush=True)


if __name__ == "__main__":
    main()
