"""The Gymnasium environment: Gymnasium's own checker, seeded reproducibility, the physics' signs
(no torque: it falls forward; a balancing law fed only the observation: it stays up), the vector
form against the single one (its info too), rendering where OpenGL exists, the bounded default
observation and the shipped policy's own, normalised actions, and the docs of make()'s keywords."""

import importlib.util
import inspect
import json
import math
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

import wipmj.gym_env  # noqa: E402, F401 - registers wipmj/WheeledPendulum-v0
from controllers.reference import Reference  # noqa: E402
from wipmj import catalog  # noqa: E402
from wipmj.robot import model  # noqa: E402
from wipmj.robot.mixer import Mixer  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ENV = "wipmj/WheeledPendulum-v0"


@pytest.mark.parametrize(
    "plant, kw", [("mujoco", {}), ("full", {}), ("mujoco", {"observation": "absolute", "normalize_actions": True})]
)
def test_gymnasiums_checker_passes(plant, kw):
    from gymnasium.utils.env_checker import check_env

    env = gymnasium.make("wipmj/WheeledPendulum-v0", scenario="paper", plant=plant, **kw)
    check_env(env.unwrapped, skip_render_check=True)


def rollout(env, seed, steps=60):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    rng = np.random.default_rng(0)  # the same actions for every rollout
    for _ in range(steps):
        obs, reward, terminated, truncated, _ = env.step(rng.uniform(-2, 2, 2))
        out.append(np.append(obs, reward))
        if terminated or truncated:
            break
    return out


def test_reset_with_a_seed_gives_the_same_rollout():
    env = gymnasium.make("wipmj/WheeledPendulum-v0", scenario="noisy-sensors", tilt_range_deg=3.0)
    a, b, c = rollout(env, 7), rollout(env, 7), rollout(env, 8)
    assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not np.array_equal(a[0], c[0])  # another seed: another initial tilt and sensor noise


def lqr_policy():
    p = model.extract_params(model.load_model())
    lqr, mixer = catalog.make_controller("lqr", p, {}), Mixer(p.R, p.D, p.tau_max)

    def act(obs):
        o = obs.astype(float)
        if len(o) == 11:  # heading_error: the law sees theta - theta_d against a reference theta_d = 0
            o = np.insert(o, 6, 0.0)
        ref = Reference(theta=(*o[6:9], 0.0), alpha=(*o[9:12], 0.0))
        out = lqr.output(0.0, o[0:3], o[3:6], ref, lqr.initial_state())
        return np.array(mixer.to_wheels(*out.tau))

    return act


def test_no_torque_falls_forward_and_a_balancing_law_on_the_observation_stays_up():
    env = gymnasium.make("wipmj/WheeledPendulum-v0", scenario="paper", plant="mujoco")
    obs, _ = env.reset(seed=0)
    assert np.degrees(obs[2]) == pytest.approx(10.0, abs=0.05)  # the paper's initial tilt, as sensed
    tilts = []
    for _ in range(200):
        obs, _, terminated, truncated, info = env.step(np.zeros(2))
        tilts.append(obs[2])
        if terminated:
            break
    assert terminated and info["status"] == "fell" and np.all(np.diff(tilts) > 0)  # forward, faster and faster
    act = lqr_policy()
    obs, _ = env.reset(seed=0)
    steps, total = 0, 0.0
    while True:
        obs, reward, terminated, truncated, info = env.step(act(obs))
        steps, total = steps + 1, total + reward
        if terminated or truncated:
            break
    assert truncated and not terminated and steps == 2000  # 20 s at 100 Hz, upright throughout
    assert abs(np.degrees(obs[2])) < 0.5 and total > 0.95 * steps


def test_the_vector_env_steps_like_single_envs_and_resets_on_the_next_step():
    kwargs = {"scenario": "paper", "plant": "mujoco"}
    venv = gymnasium.make_vec("wipmj/WheeledPendulum-v0", num_envs=3, vectorization_mode="vector_entry_point", **kwargs)
    singles = [gymnasium.make("wipmj/WheeledPendulum-v0", **kwargs) for _ in range(3)]
    obs, _ = venv.reset(seed=10)
    assert obs.shape == (3, 11)
    for i, env in enumerate(singles):
        np.testing.assert_array_equal(obs[i], env.reset(seed=10 + i)[0])
    actions = np.array([[0.0, 0.0], [1.0, 1.0], [-1.0, 1.0]])
    for _ in range(60):
        obs, rewards, terminated, truncated, _ = venv.step(actions)
        for i, env in enumerate(singles):
            o, r, term, trunc, _ = env.step(actions[i])
            np.testing.assert_array_equal(obs[i], o)
            assert rewards[i] == r and terminated[i] == term
        if terminated[0]:
            break
    assert terminated[0]  # the robot without torque fell ...
    obs, rewards, terminated, _, _ = venv.step(actions)
    assert rewards[0] == 0.0 and not terminated[0]
    assert np.degrees(obs[0, 2]) == pytest.approx(10.0, abs=0.05)  # ... and starts again from 10 degrees
    venv.close()


def test_rgb_array_rendering_where_opengl_exists():
    code = (
        "import numpy as np, gymnasium, wipmj.gym_env\n"
        "env = gymnasium.make('wipmj/WheeledPendulum-v0', render_mode='rgb_array')\n"
        "env.reset(seed=0)\n"
        "img = env.render()\n"
        "print(img.shape, img.dtype, int(img.std() > 5))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env={"MUJOCO_GL": "egl", **_env()})
    if r.returncode != 0 and "needs an OpenGL context" in r.stderr:
        pytest.skip("no OpenGL (EGL) here: " + r.stderr.strip().splitlines()[-1])
    assert r.returncode == 0, r.stderr[-800:]
    assert r.stdout.split() == ["(480,", "640,", "3)", "uint8", "1"]


def _env():
    import os

    return {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}


def test_rendering_needs_the_mujoco_plant():
    with pytest.raises(ValueError, match="draws the MuJoCo model"):
        gymnasium.make("wipmj/WheeledPendulum-v0", plant="full", render_mode="rgb_array")


@pytest.mark.slow
def test_a_tiny_ppo_training_and_its_policy_through_run(tmp_path):
    # A smoke check of examples/train_ppo.py and the policy adapter (the [rl] extra; skipped without it).
    pytest.importorskip("stable_baselines3")
    import json
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    policy = tmp_path / "p.zip"
    train = [sys.executable, str(root / "examples" / "train_ppo.py"), "--timesteps", "2048", "--envs", "1"]
    r = subprocess.run([*train, "--out", str(policy)], capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-800:]
    saved = json.loads(Path(str(policy) + ".json").read_text())
    assert saved["timesteps"] == 2048 and saved["observation"] == "heading_error" and saved["normalize_actions"]
    out = tmp_path / "run.json"
    spec = f"{root / 'examples' / 'policy_controller.py'}:PpoPolicy"
    r = subprocess.run(
        [sys.executable, "-m", "wipmj", "run", "paper", "--duration", "0.5", "--controller", spec, "--json", str(out)],
        capture_output=True, text=True, env={**_env(), "WIPMJ_POLICY": str(policy)},
    )  # fmt: skip
    assert r.returncode in (0, 1), r.stderr[-800:]  # an untrained policy need not converge; it must run
    assert json.loads(out.read_text())["controller"] == "ppo"


def test_every_keyword_of_make_is_in_the_docs_with_its_default():
    from wipmj.gym_env import WheeledPendulumEnv, WheeledPendulumVectorEnv

    docs = (ROOT / "docs" / "gym.md").read_text()
    params = [*inspect.signature(WheeledPendulumEnv).parameters.values()]
    params += [q for q in inspect.signature(WheeledPendulumVectorEnv).parameters.values() if q.kind != q.VAR_KEYWORD]
    assert len(params) >= 10
    for q in params:
        row = re.search(rf"^\| `{q.name}` \|([^|]*)\|", docs, re.M)
        assert row, f"docs/gym.md has no row for make()'s keyword {q.name!r}"
        if q.default is not q.empty:
            d = q.default
            shown = f'"{d}"' if isinstance(d, str) else f"{d:g}" if isinstance(d, float) else str(d)
            assert f"`{shown}`" in row[1], f"{q.name}: default {shown} not in its row {row[0]!r}"


def test_headless_check_env_with_rendering_under_mujoco_gl_egl():
    code = (
        "import gymnasium, wipmj.gym_env\n"
        "from gymnasium.utils.env_checker import check_env\n"
        "check_env(gymnasium.make('wipmj/WheeledPendulum-v0', render_mode='rgb_array').unwrapped)\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env={"MUJOCO_GL": "egl", **_env()})
    if r.returncode != 0 and "needs an OpenGL context" in r.stderr:
        pytest.skip("no OpenGL (EGL) here: " + r.stderr.strip().splitlines()[-1])
    assert r.returncode == 0, r.stderr[-800:]
    docs = (ROOT / "docs" / "gym.md").read_text()
    assert any("check_env" in line and "MUJOCO_GL=egl" in line for line in docs.splitlines())


def test_the_default_observation_stays_bounded_over_the_papers_heading_ramp():
    # paper.toml: theta_d = 0.4 t rad over 20 s, so the absolute theta_d reaches 8 rad
    kwargs = {"scenario": "paper", "plant": "mujoco"}
    env, absolute = gymnasium.make(ENV, **kwargs), gymnasium.make(ENV, observation="absolute", **kwargs)
    assert env.observation_space.shape == (11,) and absolute.observation_space.shape == (12,)
    act = lqr_policy()
    obs, _ = env.reset(seed=0)
    a, _ = absolute.reset(seed=0)
    peak = np.abs(obs)
    while True:
        action = act(a)  # the same torques for both: one state, two views of it
        obs, _, terminated, truncated, info = env.step(action)
        a, *_ = absolute.step(action)
        peak = np.maximum(peak, np.abs(obs))
        assert obs[0] == pytest.approx(math.remainder(a[0] - a[6], 2 * math.pi), abs=1e-5)  # theta - theta_d
        np.testing.assert_array_equal(obs[1:], np.delete(a, [0, 6]))
        if terminated or truncated:
            break
    assert truncated and info["t_s"] == pytest.approx(20.0, abs=0.01)
    assert a[6] == pytest.approx(0.4 * 20.0, abs=0.02) and a[0] > 2 * math.pi  # the absolute form grows ...
    assert peak.max() < 1.0 and peak[0] < 0.2  # ... the default stays small: the heading error, s, rates, reference
    assert env.observation_space.contains(obs)


def _policy_controller():
    spec = importlib.util.spec_from_file_location("policy_controller", ROOT / "examples" / "policy_controller.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_shipped_policy_gets_the_observation_it_was_trained_on(tmp_path):
    import zipfile

    from wipmj.gym_env import OBSERVATIONS

    shipped = ROOT / "examples" / "ppo_wip.zip"
    with zipfile.ZipFile(shipped) as z:  # stable-baselines3's saved spaces, readable without it
        saved = json.loads(z.read("data"))
    pc = _policy_controller()
    kind = pc.observation_kind(str(shipped), {})
    assert kind == "absolute" and saved["observation_space"]["_shape"] == [OBSERVATIONS[kind]]
    assert saved["action_space"]["low"] == "[-1. -1.]"  # trained on normalised actions, as the adapter assumes
    new = tmp_path / "p.zip"
    Path(str(new) + ".json").write_text(json.dumps({"observation": "heading_error"}))
    assert pc.observation_kind(str(new), {}) == "heading_error"
    assert pc.observation_kind(str(new), {"observation": "absolute"}) == "absolute"  # the scenario's table wins


def test_the_vector_env_info_has_the_single_envs_info_in_vector_form():
    venv = gymnasium.make_vec(ENV, num_envs=2, vectorization_mode="vector_entry_point", scenario="paper")
    obs, info = venv.reset(seed=0)
    # reset runs one 1 ms physics step; each step is a 10 ms control period (100 Hz)
    np.testing.assert_allclose(info["t_s"], [0.001, 0.001])
    assert info["_t_s"].tolist() == [True, True]
    lqr, k = lqr_policy(), 0
    while True:
        obs, _, terminated, _, info = venv.step(np.stack([np.zeros(2), lqr(obs[1])]))  # robot 0 gets no torque
        k += 1
        assert info["_t_s"].all() and info["_status"].all()
        if terminated[0]:
            break
        np.testing.assert_allclose(info["t_s"], 0.001 + 0.01 * k, atol=1e-9)
    assert info["status"].tolist() == ["fell", "ok"] and info["t_s"][0] < info["t_s"][1]  # fell within the period
    obs, _, _, _, info = venv.step(np.stack([np.zeros(2), lqr(obs[1])]))  # robot 0 is reset: its reset info only
    assert info["t_s"][0] == pytest.approx(0.001) and info["t_s"][1] == pytest.approx(0.001 + 0.01 * (k + 1))
    assert info["_status"].tolist() == [False, True] and info["status"][1] == "ok"
    venv.close()


def test_a_normalised_action_of_one_applies_the_motor_limit():
    motor = ET.parse(ROOT / "models" / "wip.xml").find("actuator/motor")
    tau_max = float(motor.get("ctrlrange").split()[1])  # the model's own limit (20 N m)
    env = gymnasium.make(ENV, normalize_actions=True)
    raw = gymnasium.make(ENV)
    assert env.action_space.low.tolist() == [-1, -1] and env.action_space.high.tolist() == [1, 1]
    assert raw.action_space.high.tolist() == [tau_max, tau_max]
    env.reset(seed=0)
    raw.reset(seed=0)
    for action in ([1.0, -0.5], [2.0, 0.25]):  # 2.0: clipped to the limit
        o, r, *_ = env.step(np.array(action))
        expected = tau_max * np.clip(action, -1, 1)
        np.testing.assert_array_equal(env.unwrapped.plant.data.ctrl, expected)
        o_raw, r_raw, *_ = raw.step(expected)
        np.testing.assert_array_equal(o, o_raw)
        assert r == r_raw


def test_the_readme_says_what_the_rl_extra_downloads():
    readme = (ROOT / "README.md").read_text()
    rl = [line for line in readme.splitlines() if "[rl]" in line]
    assert any(re.search(r"\d GB", line) for line in rl), "README: the [rl] extra's size"
    assert "--index-url https://download.pytorch.org/whl/cpu" in readme
