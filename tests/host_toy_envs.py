"""Toy gymnasium envs for the host-adapter fault tests (numpy + gymnasium only, so that spawned
AsyncVectorEnv workers import it quickly; tests/ is on sys.path in pytest and in its workers)."""

import os
import time

import gymnasium
import numpy as np
from gymnasium import spaces


class Walk(gymnasium.Env):
    """obs [x, t]: x starts at a seeded random point, moves by the action; truncates at t = limit."""

    observation_space = spaces.Box(-np.inf, np.inf, (2,), np.float32)
    action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)

    def __init__(self, limit: int = 9):
        self.limit, self.x, self.t = limit, 0.0, 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x, self.t = float(self.np_random.uniform(-1, 1)), 0
        return self._obs(), {}

    def _obs(self):
        return np.array([self.x, self.t], np.float32)

    def step(self, action):
        self.t += 1
        self.x += 0.1 * float(action[0])
        return self._obs(), -abs(self.x), False, self.t >= self.limit, {}


class FaultyWalk(Walk):
    """`Walk` with one-shot faults: ``faults`` holds (mode, flag, at); on its `at`-th step, the
    instance that first removes the file `flag` fails (a rebuilt worker does not fail again): mode
    "raise" raises, "die" kills its process, "hang" sleeps for 10 minutes."""

    def __init__(self, faults: tuple[tuple[str, str, int], ...], limit: int = 9):
        super().__init__(limit)
        self.faults, self.steps = faults, 0

    def step(self, action):
        self.steps += 1
        for mode, flag, at in self.faults:
            if self.steps == at:
                try:
                    os.remove(flag)  # atomic: exactly one env claims the fault
                except FileNotFoundError:
                    continue
                if mode == "die":
                    os._exit(1)
                if mode == "hang":
                    time.sleep(600)
                raise RuntimeError("simulated worker crash")
        return super().step(action)


class UnseededWalk(Walk):
    """`Walk` whose start ignores the seed (not reproducible: a replay cannot restore it)."""

    def reset(self, *, seed=None, options=None):
        obs, info = super().reset(seed=None)
        self.x = float(np.random.default_rng().uniform(-1, 1))
        return self._obs(), info
