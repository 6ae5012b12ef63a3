"""A Gymnasium environment of the testbench: the episode loop of runner.run_episode, compiled
(wipmj.loop.engine), with the controller replaced by the agent's wheel torques (docs/gym.md).

    import gymnasium, wipmj.gym_env
    env = gymnasium.make("wipmj/WheeledPendulum-v0", scenario="paper", plant="mujoco")

Observation: the state estimator's output from the robot's sensors, never the free joint, and the
reference. observation="heading_error" (default, 11 floats): theta - theta_d wrapped to (-pi, pi],
s, alpha [rad, m, rad], (omega, v, alpha_dot) [rad/s, m/s, rad/s], (theta_d', theta_d'')
[rad/s, rad/s^2], (alpha_d, alpha_d', alpha_d''). observation="absolute" (12 floats, what
examples/ppo_wip.zip was trained on): theta, s, alpha, omega, v, alpha_dot, then theta_d, theta_d',
theta_d'', alpha_d, alpha_d', alpha_d''; theta and theta_d grow without bound on a heading ramp.
It is the estimate at the last physics step of the previous action (one physics step, 1 ms, of
sensing latency); reset() runs one physics step at zero torque to read the sensors.
Action: (tau_l, tau_r) [N m], each within the motor limit +-tau_max, or in [-1, 1] (x tau_max)
with normalize_actions=True. Reward per step: 1 (upright)
- 10 alpha^2 - (theta - theta_d)^2 - 0.01 ((tau_l/tau_max)^2 + (tau_r/tau_max)^2), from the true
state. Terminated when the robot falls (|alpha| above the scenario's fall limit) or the physics
diverges; truncated at the scenario's duration. Any scenario works: noise, faults, payload, pushes.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import math

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv

import wipmj
from wipmj import randomise
from wipmj import scenario as scenarios
from wipmj.loop import engine
from wipmj.loop.episode import NO_EXTRAS, record_buffers
from wipmj.loop.external import ExternalTorques
from wipmj.loop.records import ROW_ESTIMATE, ROW_REFERENCE, ROW_TRUTH
from wipmj.loop.timeline import build as build_timeline
from wipmj.robot import plants
from wipmj.robot.sensors import SensorModel

ENV_ID = "wipmj/WheeledPendulum-v0"
OBSERVATIONS = {"heading_error": 11, "absolute": 12}  # name: size
TILT_WEIGHT, HEADING_WEIGHT, EFFORT_WEIGHT = 10.0, 1.0, 0.01


def wrap_angle(x: float) -> float:
    """x in (-pi, pi]."""
    return math.pi - (math.pi - x) % (2 * math.pi)


def build_observation(kind: str, estimate, reference) -> np.ndarray:
    """The agent's observation from the estimate (theta, s, alpha, omega, v, alpha_dot) and the
    reference (theta_d, theta_d', theta_d'', alpha_d, alpha_d', alpha_d''); shared with
    examples/policy_controller.py so a saved policy sees what it saw in training."""
    if kind == "absolute":
        return np.array([*estimate, *reference], dtype=np.float32)
    # theta and theta_d both ramp (8 rad at 20 s in `paper`): a network gets their bounded difference
    return np.array([wrap_angle(estimate[0] - reference[0]), *estimate[1:], *reference[1:]], dtype=np.float32)


class WheeledPendulumEnv(gymnasium.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        scenario="paper",
        plant: str = "mujoco",
        control_rate_hz: float = 100.0,
        model: str | None = None,
        tilt_range_deg: float = 0.0,
        render_mode: str | None = None,
        observation: str = "heading_error",
        normalize_actions: bool = False,
    ):
        self.scenario = scenario if hasattr(scenario, "zeta0") else scenarios.from_source(scenario)
        if plant not in plants.PLANTS:
            raise ValueError(f"plant {plant!r}: expected one of {', '.join(plants.PLANTS)}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode {render_mode!r}: expected None or 'rgb_array'")
        if render_mode and plant != "mujoco":
            raise ValueError(f"render_mode 'rgb_array' draws the MuJoCo model: plant {plant!r} has none")
        if observation not in OBSERVATIONS:
            raise ValueError(f"observation {observation!r}: expected one of {', '.join(map(repr, OBSERVATIONS))}")
        self.observation, self.normalize_actions = observation, bool(normalize_actions)
        self.plant_name, self.model_path, self.render_mode = plant, model, render_mode
        engine.announce_compilation()  # a cold cache: said before anything compiles (the plant's settle does)
        self.plant = plants.make_plant(plant, model, self.scenario)
        p = self.plant.params
        self.dt, self.tau_max = self.plant.dt, p.tau_max
        if not 0 < control_rate_hz <= 1.0 / self.dt:
            raise ValueError(f"control_rate_hz {control_rate_hz!r}: expected a rate in (0, {1.0 / self.dt:g}] Hz")
        self.frame_skip = max(1, int(round(1.0 / (control_rate_hz * self.dt))))
        self.tilt_range = math.radians(tilt_range_deg)
        self.n_steps = build_timeline(self.scenario, self.dt).steps
        limit = np.float32(1.0 if self.normalize_actions else self.tau_max)
        self.action_space = spaces.Box(-limit, limit, (2,), np.float32)
        high = np.full(OBSERVATIONS[observation], np.inf, dtype=np.float32)
        if observation == "heading_error":
            high[0] = np.float32(math.pi)  # the wrapped heading error; the rest has no fixed bound
        self.observation_space = spaces.Box(-high, high, dtype=np.float32)
        self.buf, _, _ = record_buffers(self.frame_skip, 0)
        self._renderer = None
        self.comp = None

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        sc = self.scenario
        zeta0 = sc.zeta0.copy()
        zeta0[2] += self.np_random.uniform(-self.tilt_range, self.tilt_range) if self.tilt_range else 0.0
        noise_seed = int(self.np_random.integers(2**31))
        # [randomise]: this episode's values (wipmj/randomise.py), numbered by the reset's generator
        sc = randomise.resolve(sc, int(self.np_random.integers(2**31))) if sc.randomise else sc
        zeta0[2] += sc.zeta0[2] - self.scenario.zeta0[2]  # a drawn initial tilt, with the env's own spread
        sc = dataclasses.replace(sc, zeta0=zeta0, sensors=dataclasses.replace(sc.sensors, seed=noise_seed))
        # A fresh plant each episode: a payload event scales the model's masses in place.
        self.plant = plants.make_plant(self.plant_name, self.model_path, sc)
        self.close()  # a renderer draws the model it was made with
        self.plant.reset(sc.zeta0, sc.zeta_dot0)
        if sc.friction is not None:
            self.plant.set_friction(sc.friction)
        p = self.plant.params
        ctrl = ExternalTorques(p.R, p.D)
        self.comp = engine.Loop(self.plant, ctrl, sc, build_timeline(sc, self.dt), SensorModel(sc.sensors), 0)
        self.k = 0
        self._set_torques(0.0, 0.0)
        self._advance(1)  # read the sensors once (at zero torque) for the first observation
        return self._obs(0), {"t_s": self.k * self.dt}

    def step(self, action):
        if self.comp is None:
            raise RuntimeError("call reset() before step()")
        a = np.asarray(action, dtype=np.float64).reshape(2)
        a = self.tau_max * np.clip(a, -1.0, 1.0) if self.normalize_actions else np.clip(a, -self.tau_max, self.tau_max)
        self._set_torques(a[0], a[1])
        n, code = self._advance(min(self.frame_skip, self.n_steps - self.k))
        row = self.buf[max(n - 1, 0)]  # the last recorded step (none if the robot fell at once)
        alpha, heading_err = row[ROW_TRUTH + 2], row[ROW_TRUTH] - row[ROW_REFERENCE]
        effort = (a[0] / self.tau_max) ** 2 + (a[1] / self.tau_max) ** 2
        reward = 1.0 - TILT_WEIGHT * alpha**2 - HEADING_WEIGHT * heading_err**2 - EFFORT_WEIGHT * effort
        terminated = code != 0
        truncated = not terminated and self.k >= self.n_steps
        info = {"t_s": self.k * self.dt, "status": ("ok", "diverged", "fell")[code]}
        return self._obs(max(n - 1, 0)), float(reward) if n else 0.0, terminated, truncated, info

    def _set_torques(self, tau_l: float, tau_r: float) -> None:
        self.comp.set_external(tau_l, tau_r)

    def _advance(self, steps: int) -> tuple[int, int]:
        """Run `steps` physics steps; (steps recorded, code: 0 running, 1 diverged, 2 fell)."""
        code, at = self.comp.advance(self.k, self.k + steps, self.buf, NO_EXTRAS)
        n = at - self.k
        self.k = at
        return n, code

    def _obs(self, i: int) -> np.ndarray:
        r = self.buf[i]
        # estimate (6), then theta_d, theta_d', theta_d'', alpha_d, alpha_d', alpha_d'' (episode.LAYOUT)
        return build_observation(
            self.observation, r[ROW_ESTIMATE : ROW_ESTIMATE + 6], r[ROW_REFERENCE : ROW_REFERENCE + 6]
        )

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        import mujoco

        if self._renderer is None:
            try:
                self._renderer = mujoco.Renderer(self.plant.model, 480, 640)
            except Exception as exc:  # noqa: BLE001 - no OpenGL context: say how to get one
                raise RuntimeError(
                    f"rgb_array rendering needs an OpenGL context ({exc}); set MUJOCO_GL=egl or osmesa"
                ) from None
            self._camera = mujoco.MjvCamera()
            self._camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
            self._camera.trackbodyid = mujoco.mj_name2id(self.plant.model, mujoco.mjtObj.mjOBJ_BODY, "pendulum")
            self._camera.distance, self._camera.elevation = 2.5, -20.0
        self._renderer.update_scene(self.plant.data, camera=self._camera)
        return self._renderer.render()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


class WheeledPendulumVectorEnv(VectorEnv):
    """num_envs robots stepped together: each step runs every robot's compiled loop on a thread
    (the loop releases the GIL, as batch.run_batch does), with the next-step autoreset of
    Gymnasium's vector environments. Its info is the single envs' info in Gymnasium's vector form:
    info[key] an array over the robots, info["_" + key] the mask of those that set it (a robot
    being reset on this step has only its reset info)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int, threads: int = 2, **kwargs):
        self.envs = [WheeledPendulumEnv(**kwargs) for _ in range(num_envs)]
        self.num_envs = num_envs
        self.single_observation_space = self.envs[0].observation_space
        self.single_action_space = self.envs[0].action_space
        self.observation_space = gymnasium.vector.utils.batch_space(self.single_observation_space, num_envs)
        self.action_space = gymnasium.vector.utils.batch_space(self.single_action_space, num_envs)
        self._pool = concurrent.futures.ThreadPoolExecutor(threads)
        self._done = np.zeros(num_envs, dtype=bool)

    def reset(self, *, seed=None, options=None):
        seeds = [None] * self.num_envs if seed is None else [seed + i for i in range(self.num_envs)]
        obs, infos = [], {}
        for i, (env, s) in enumerate(zip(self.envs, seeds)):
            o, info = env.reset(seed=s)
            obs.append(o)
            infos = self._add_info(infos, info, i)
        self._done[:] = False
        return np.stack(obs), infos

    def step(self, actions):
        actions = np.asarray(actions)

        def one(i):
            env = self.envs[i]
            if self._done[i]:  # next-step autoreset: this step only resets the robot
                obs, info = env.reset()
                return obs, 0.0, False, False, info
            return env.step(actions[i])

        results = list(self._pool.map(one, range(self.num_envs)))
        obs = np.stack([r[0] for r in results])
        rewards = np.array([r[1] for r in results])
        terminated = np.array([r[2] for r in results])
        truncated = np.array([r[3] for r in results])
        self._done = terminated | truncated
        infos = {}
        for i, r in enumerate(results):
            infos = self._add_info(infos, r[4], i)
        return obs, rewards, terminated, truncated, infos

    def close_extras(self, **kwargs):
        self._pool.shutdown(wait=True)
        for env in self.envs:
            env.close()


wipmj.register_gymnasium()
