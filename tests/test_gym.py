"""The Gymnasium environment: Gymnasium's own checker, seeded reproducibility, the physics' signs
(no torque: it falls forward; a balancing law fed only the observation: it stays up), the vector
form against the single one, and rendering where OpenGL exists."""

import subprocess
import sys

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

import wipmj.gym_env  # noqa: E402, F401 - registers wipmj/WheeledPendulum-v0
from controllers.reference import Reference  # noqa: E402
from wipmj import catalog  # noqa: E402
from wipmj.robot import model  # noqa: E402
from wipmj.robot.mixer import Mixer  # noqa: E402


@pytest.mark.parametrize("plant", ["mujoco", "full"])
def test_gymnasiums_checker_passes(plant):
    from gymnasium.utils.env_checker import check_env

    env = gymnasium.make("wipmj/WheeledPendulum-v0", scenario="paper", plant=plant)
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
    assert obs.shape == (3, 12)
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
    assert json.loads(Path(str(policy) + ".json").read_text())["timesteps"] == 2048
    out = tmp_path / "run.json"
    spec = f"{root / 'examples' / 'policy_controller.py'}:PpoPolicy"
    r = subprocess.run(
        [sys.executable, "-m", "wipmj", "run", "paper", "--duration", "0.5", "--controller", spec, "--json", str(out)],
        capture_output=True, text=True, env={**_env(), "WIPMJ_POLICY": str(policy)},
    )  # fmt: skip
    assert r.returncode in (0, 1), r.stderr[-800:]  # an untrained policy need not converge; it must run
    assert json.loads(out.read_text())["controller"] == "ppo"
