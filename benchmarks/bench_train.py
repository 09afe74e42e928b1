"""Where training time goes: env steps/s during PPO and DQN learning and the share of it
spent inside the environment; with --paper, the wall time of the paper's full training.

    python benchmarks/bench_train.py            # about a minute
    python benchmarks/bench_train.py --paper    # evodemo train --config configs/paper.yaml --algo all

Goals: the environment under 10% of training time; all five learners at the paper's budget
within 60 minutes on two cores.
"""

from __future__ import annotations

import argparse
import subprocess
import time

import gymnasium as gym
import torch
from _common import PAPER_CONFIG, ROOT, write_results

import envs

STEPS = 20_000


class TimedEnv(gym.Wrapper):
    """Adds up the wall time spent in reset() and step()."""

    seconds = 0.0

    def step(self, action):
        started = time.perf_counter()
        try:
            return self.env.step(action)
        finally:
            TimedEnv.seconds += time.perf_counter() - started

    def reset(self, **kwargs):
        started = time.perf_counter()
        try:
            return self.env.reset(**kwargs)
        finally:
            TimedEnv.seconds += time.perf_counter() - started


def measure(algorithm: str) -> dict:
    from stable_baselines3 import DQN, PPO

    torch.set_num_threads(1)
    env = TimedEnv(gym.make(envs.ENV_ID, seed_pool=list(range(20000, 21000))))
    if algorithm == "PPO":
        model = PPO(
            "MlpPolicy",
            env,
            seed=0,
            device="cpu",
            ent_coef=0.01,
            policy_kwargs={"net_arch": {"pi": [32, 32], "vf": [32, 32]}},
        )
    else:
        model = DQN("MlpPolicy", env, seed=0, device="cpu", learning_starts=1000)
    TimedEnv.seconds = 0.0
    started = time.perf_counter()
    model.learn(STEPS)
    total = time.perf_counter() - started
    return {"env_steps_per_s": round(STEPS / total), "env_time_share": round(TimedEnv.seconds / total, 4)}


def paper_wall_time() -> float:
    started = time.perf_counter()
    config = str(PAPER_CONFIG)
    subprocess.run(["evodemo", "demos", "generate", "--config", config], check=True, cwd=ROOT)
    subprocess.run(["evodemo", "train", "--config", config, "--algo", "all"], check=True, cwd=ROOT)
    return time.perf_counter() - started


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--paper", action="store_true", help="also time the paper's full training (long)")
    args = parser.parse_args()
    figures = {f"{name.lower()}_{key}": value for name in ("PPO", "DQN") for key, value in measure(name).items()}
    figures["steps_measured"] = STEPS
    if args.paper:
        figures["paper_train_all_wall_minutes"] = round(paper_wall_time() / 60, 1)
    figures["goals"] = {"env_time_share": 0.10, "paper_train_all_wall_minutes": 60}
    write_results("bench_train" + ("_paper" if args.paper else ""), figures)


if __name__ == "__main__":
    main()
