"""A trained policy as a wipmj controller plugin (docs/controllers.md, docs/gym.md): the policy
saved by examples/train_ppo.py sees what it saw in training (the environment's observation, of the
kind its .json records) and its wheel torques become the generalized forces the loop expects.

    WIPMJ_POLICY=ppo_wip.zip wipmj validate --suite paper --controller examples/policy_controller.py:PpoPolicy

The policy file: the scenario's [controller] policy = "…", else $WIPMJ_POLICY, else ppo_wip.zip.
Its observation: the [controller] table's observation = "…", else the "observation" in the policy's
.json (POLICY.zip.json, written by train_ppo.py), else "absolute": what policies saved before the
key existed, examples/ppo_wip.zip among them, were trained on.
Each action is held for the policy's control period (10 ms, the environment's default), as in training.
"""

import json
import os

import numpy as np

from wipmj.api import Output
from wipmj.gym_env import OBSERVATIONS, build_observation
from wipmj.robot.mixer import to_generalized


def observation_kind(path: str, config) -> str:
    """The observation the policy at `path` was trained on (see the module's docstring)."""
    kind = config.get("observation")
    if kind is None and os.path.exists(path + ".json"):
        with open(path + ".json") as f:
            kind = json.load(f).get("observation")
    kind = kind or "absolute"
    if kind not in OBSERVATIONS:
        raise ValueError(f"observation {kind!r}: expected one of {', '.join(map(repr, OBSERVATIONS))}")
    return kind


class PpoPolicy:
    name = "ppo"
    state_names = ()
    n_adaptive = 0
    freeze_on_saturation = False

    def __init__(self, params, config):
        from stable_baselines3 import PPO  # the [rl] extra

        path = config.get("policy") or os.environ.get("WIPMJ_POLICY", "ppo_wip.zip")
        if not os.path.exists(path):
            raise FileNotFoundError(f"policy file {path!r} not found (train one: python examples/train_ppo.py)")
        self.model = PPO.load(path, device="cpu")
        self.observation = observation_kind(path, config)
        self.R, self.D, self.tau_max = params.R, params.D, params.tau_max
        self.period = float(config.get("period_s", 0.01))
        self.next_t, self.tau = -1.0, (0.0, 0.0)

    def initial_state(self):
        return np.zeros(0)

    def project(self, x):
        return x

    def output(self, t, zeta, zeta_dot, ref, x):
        if t >= self.next_t - 1e-9:  # a new action every control period
            obs = build_observation(self.observation, [*zeta, *zeta_dot], [*ref.theta[:3], *ref.alpha[:3]])
            action, _ = self.model.predict(obs, deterministic=True)
            tau_l, tau_r = self.tau_max * np.clip(action, -1.0, 1.0)  # trained on actions rescaled to [-1, 1]
            self.tau = to_generalized(self.R, self.D, tau_l, tau_r)  # wheel torques -> (tau1 [N m], tau2 [N])
            self.next_t = t + self.period
        return Output(self.tau, np.zeros(0), 0.0)
