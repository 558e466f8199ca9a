"""The toy plugin's components, written against failbench's public contracts only."""

import gymnasium as gym
import numpy as np

from harness.contracts import Detector, EnvPlugin, PolicyPlugin, StepRecord


class DistanceToSuccess(Detector):
    requires = ("action_emb",)

    def __init__(self, cumulative=True):
        self.cumulative = cumulative

    def fit(self, train, *, seed=0):
        self._check_rollouts(train)
        self.center_ = np.concatenate([r.action_emb for r in train.successes()]).mean(axis=0)
        return self

    def score(self, rollouts):
        self._check_fitted()
        self._check_rollouts(rollouts)
        out = []
        for rollout in rollouts:
            distance = np.linalg.norm(rollout.action_emb - self.center_, axis=1).astype(np.float64)
            out.append(np.cumsum(distance) / np.arange(1, len(distance) + 1) if self.cumulative else distance)
        return out


class LineEnv(gym.Env):
    observation_space = gym.spaces.Dict({"state": gym.spaces.Box(-10, 10, (1,)),
                                         "env_state": gym.spaces.Box(-10, 10, (1,))})
    action_space = gym.spaces.Box(-1, 1, (1,))

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.position, self.goal, self.steps = 0.0, float(self.np_random.uniform(-3, 3)), 0
        return self._obs(), {"success": False}

    def step(self, action):
        self.position += 0.5 * float(np.clip(action[0], -1, 1))
        self.steps += 1
        success = abs(self.position - self.goal) < 0.1
        return self._obs(), float(success), success, self.steps >= 30, {"success": success}

    def _obs(self):
        return {"state": np.array([self.position]), "env_state": np.array([self.goal])}


class LinePlugin(EnvPlugin):
    def make(self, task, *, seed, **options):
        env = LineEnv()
        env.reset(seed=seed)
        return env


class GreedyPolicy(PolicyPlugin):
    def __init__(self, gain=2.0):
        self.gain = gain

    def reset(self, seed):
        self._record = None

    def act(self, obs):
        error = obs["env_state"] - obs["state"]
        action = np.clip(self.gain * error, -1, 1)
        self._record = StepRecord(action=action, state_emb=np.concatenate([obs["state"], obs["env_state"]]),
                                  action_emb=action.copy())
        return action

    def last_record(self):
        return self._record
