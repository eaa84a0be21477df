"""peerrl's Rust environments as Gymnasium environments (imported by `peerrl.make_env`, so that
`import peerrl` does not need Gymnasium)."""

import gymnasium
import numpy as np
from gymnasium import spaces

from peerrl._peerrl import Env

# Seeds drawn for a reset given none are below this, the range of the Rust side's u64.
_SEED_BOUND = 2**63


class PeerrlEnv(gymnasium.Env):
    """A peerrl environment behind Gymnasium's API.

    Every value comes from the Rust environment: `reset(seed=s)` starts the episode the
    command-line tool starts with seed `s`, and each step returns what the tool's step returns.
    The environment keeps its own time limit, so `truncated` needs no `TimeLimit` wrapper.
    A reset without a seed draws one from the generator the last seeded reset seeded, as
    Gymnasium's environments do. `info["success"]` is the task's success criterion.
    """

    metadata = {"render_modes": []}

    def __init__(self, env_id):
        self._env = Env(env_id)
        self.observation_space = spaces.Box(
            -np.inf, np.inf, shape=(self._env.obs_dim,), dtype=np.float32
        )
        self.action_space = spaces.Box(-1.0, 1.0, shape=(self._env.act_dim,), dtype=np.float32)
        self.max_episode_steps = self._env.max_episode_steps
        self._needs_reset = True

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if seed is None:
            seed = int(self.np_random.integers(_SEED_BOUND))
        self._needs_reset = False
        return self._env.reset(seed), {}

    def step(self, action):
        if self._needs_reset:
            raise gymnasium.error.ResetNeeded("call reset() before step()")
        observation, reward, terminated, truncated, success = self._env.step(
            np.asarray(action, dtype=np.float32).reshape(-1)
        )
        return observation, reward, terminated, truncated, {"success": success}

    def __repr__(self):
        return f"PeerrlEnv({self._env.name!r})"
