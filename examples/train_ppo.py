"""Train PPO (stable-baselines3) on wipmj/WheeledPendulum-v0 and save the policy (docs/gym.md).

    pip install -e '.[rl]'
    python examples/train_ppo.py --timesteps 300000 --out ppo_wip.zip

Then compare it with the paper's law and LQR on the same suite:
    WIPMJ_POLICY=ppo_wip.zip wipmj validate --suite paper --controller backstepping --controller lqr \\
        --controller examples/policy_controller.py:PpoPolicy

Training starts from the paper's initial state with a random tilt offset of +-5 deg (noise-free
sensors, as the paper's scenario), 100 Hz actions in [-1, 1] (normalize_actions), the default
observation (heading error, --observation absolute for the old one); POLICY.zip.json records them
for examples/policy_controller.py.
"""

import argparse
import json
import time

import gymnasium

import wipmj.gym_env  # registers the environment


def make_env(scenario: str, tilt_range_deg: float, observation: str):
    return gymnasium.make(
        "wipmj/WheeledPendulum-v0", scenario=scenario, tilt_range_deg=tilt_range_deg, observation=observation,
        normalize_actions=True,
    )  # fmt: skip


def main() -> None:
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--timesteps", type=int, default=300_000, help="environment steps (100 Hz) to train for")
    parser.add_argument("--scenario", default="paper")
    parser.add_argument("--tilt-range-deg", type=float, default=5.0)
    parser.add_argument("--envs", type=int, default=4, help="environments in parallel")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--observation", choices=list(wipmj.gym_env.OBSERVATIONS), default="heading_error")
    parser.add_argument("--out", default="ppo_wip.zip")
    args = parser.parse_args()
    vec = make_vec_env(
        make_env, n_envs=args.envs, seed=args.seed, vec_env_cls=SubprocVecEnv if args.envs > 1 else None,
        env_kwargs={"scenario": args.scenario, "tilt_range_deg": args.tilt_range_deg, "observation": args.observation},
    )  # fmt: skip
    model = PPO("MlpPolicy", vec, seed=args.seed, n_steps=1024, batch_size=256, gamma=0.995, verbose=0, device="cpu")
    t0 = time.perf_counter()
    model.learn(total_timesteps=args.timesteps, progress_bar=False)
    elapsed = time.perf_counter() - t0
    model.save(args.out)  # its actions are in [-1, 1]: x tau_max gives N m (examples/policy_controller.py)
    with open(args.out + ".json", "w") as f:
        json.dump({"timesteps": args.timesteps, "train_s": elapsed, "scenario": args.scenario,
                   "tilt_range_deg": args.tilt_range_deg, "envs": args.envs, "observation": args.observation,
                   "normalize_actions": True}, f, indent=2)  # fmt: skip
    print(f"trained {args.timesteps} steps in {elapsed:.0f} s; saved {args.out}")


if __name__ == "__main__":
    main()
