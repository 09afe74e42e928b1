"""The keep-best sample: how the final-seed return of the model keep-best keeps changes with
the number of eval seeds it judges on (10, the paper's; 50; 200), on the JAX backend over runs,
and what the evaluations cost (issue 42, item 4).

    python benchmarks/keep_best_sample.py                    # PPO and DQN, 5 runs each, 1M steps
    python benchmarks/keep_best_sample.py --runs 2 --learners ppo --timesteps 100000   # quicker

Keep-best's evaluations play the deterministic policy on the eval seeds with a program of their
own (`CompiledLearner.eval_returns`): they draw nothing from the training's random streams and
the training's program never reads the eval seeds, so one training run serves every sample
size. Each run trains once, as `compiled.training.CompiledAdapter` trains it (the paper's settings,
run k seeded `run_seed(seed, k)`), and at every evaluation point the policy is evaluated on the
first 10, 50 and 200 eval seeds of configs/paper-keep-best-200.yaml (the paper's 10 are its
first 10) by the program a run with that many eval seeds would build. Each size's evaluations
go through `KeepBest` itself, with `final_eval_episodes` equal to the size, so that the
paper's last step (the final and the best model compared) is judged on as many seeds; the
model each size keeps is played on the 500 final seeds (`play_seeds`, as `evodemo benchmark
--final` plays it).

`--check-run` then trains run 0 of the first learner for real with configs/paper-keep-best-200.yaml
(`job_from_config`, `train_with`: checkpoints, keep-best and all) into a temporary folder and
compares its jax_params.npz with the parameters the measurement kept at 200 seeds: `identical`
says whether every array is bit for bit the same, so the measurement is of what the code does.

Written to results/keep-best-sample/keep_best_sample.json (no weights): per run and size the
evaluation point kept (its env step, or the final model), the kept model's return on the eval
seeds, its 500 final-seed returns, and the seconds of that size's evaluations (the points' and
the last step's, after their programs compiled); the training's seconds, and the load average
before and after. docs/results/backends.md's table `keep-best-sample` is built from it
(orchestrator/results_pages/keep_best.py). XLA runs on one thread (envs.jax_runtime).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

SIZES = (10, 50, 200)
"""The numbers of eval seeds compared; the first is the paper's."""
CONFIGS = ("configs/paper.yaml", "configs/paper-runs-jax.yaml", "configs/paper-keep-best-200.yaml")
"""The measurement's config: the paper's, on the JAX backend, with the 200 eval seeds."""
OUT = ROOT / "results" / "keep-best-sample" / "keep_best_sample.json"
LEARNERS = ("ppo", "dqn")


def sized_job(job, size: int):
    """`job` judged on the first `size` of its eval seeds, the last step on as many."""
    if size > len(job.eval_seeds):
        raise ValueError(f"a sample of {size} eval seeds needs at least as many, the job has {len(job.eval_seeds)}")
    settings = replace(job.settings, final_eval_episodes=size)
    return replace(job, eval_seeds=list(job.eval_seeds)[:size], settings=settings, progress=None)


def kept_choice(job, learner: str, points, final_agent, restore) -> dict:
    """What KeepBest keeps of a run on `job`: `points` are (env step, returns on job's eval
    seeds, snapshot) of each evaluation in order, `final_agent` the agent as training left
    it, `restore(snapshot)` an agent. {"kept": "best" | "final", "kept_step": the step of the
    evaluation kept (None: the final model), "agent": the kept agent, "record": keep_better's
    record (the returns of the last step on the first final_eval_episodes eval seeds)}."""
    from workloads.learners.shared.keep_best import KeepBest

    current: dict = {}
    keeper = KeepBest(job, learner, lambda: current["snapshot"])
    for step, returns, snapshot in points:
        current["snapshot"] = (step, snapshot)
        keeper.record(step, np.asarray(returns, dtype=np.float64))
    agent, record = keeper.keep_better(final_agent, lambda best: restore(best[1]))
    step = keeper.best[0] if record["kept"] == "best" else None
    return {"kept": record["kept"], "kept_step": step, "agent": agent, "record": record}


def _compiled(learner: str, job, eval_seeds):
    """(the compiled learner of `learner` for `job` evaluating on `eval_seeds`, its first state),
    as jax_training's adapters build them."""
    from workloads.learners.compiled import dqn as jax_dqn
    from workloads.learners.compiled import ppo as jax_ppo

    if learner == "ppo":
        model = jax_ppo.make_train(job.settings.ppo, job.train_seeds, eval_seeds, job.budget, job.plant)
        return model, model.init_state(job.settings.seed)
    if learner == "dqn":
        model = jax_dqn.make_train(job.settings.dqn, job.train_seeds, eval_seeds, job.budget, job.plant)
        return model, model.init_state(job.settings.seed, None)
    raise ValueError(f"the keep-best sample trains ppo or dqn, not {learner!r}")


def measure_run(config, learner: str, run: int, final_seeds, run_dir: Path) -> dict:
    """One run trained once and judged at every size: its record (see the module) and, under
    "_kept_params", the parameters each size kept (not written)."""
    import jax

    from envs import HORIZON
    from orchestrator.train_runs import job_from_config
    from workloads.evaluation.episodes import play_seeds

    job = job_from_config(config, run_dir, config.train_for(learner), run=run)
    model, state = _compiled(learner, job, job.eval_seeds)
    judges = {size: _compiled(learner, sized_job(job, size), sized_job(job, size).eval_seeds)[0] for size in SIZES}
    for judge in judges.values():
        judge.eval_returns(state.params)  # compiled before the timing, as the adapter's compile_s does
    state, _ = model.train_units(state, 0)
    points = {size: [] for size in SIZES}
    eval_s = dict.fromkeys(SIZES, 0.0)
    done, train_s = 0, 0.0
    for step, units in [*model.evaluation_points(job.settings.eval_freq), (None, model.units)]:
        started = time.perf_counter()
        if units > done:
            state, _ = model.train_units(state, units - done)
            done = units
        jax.block_until_ready(state)
        train_s += time.perf_counter() - started
        if step is None:
            break
        for size, judge in judges.items():
            started = time.perf_counter()
            points[size].append((step, judge.eval_returns(state.params), state.params))
            eval_s[size] += time.perf_counter() - started
    sizes, kept_params, final_returns = {}, {}, {}
    for size in SIZES:
        started = time.perf_counter()
        choice = kept_choice(sized_job(job, size), learner, points[size], model.agent(state.params), model.agent)
        eval_s[size] += time.perf_counter() - started
        key = choice["kept_step"]
        if key not in final_returns:
            final_returns[key] = [
                e.episode_return for e in play_seeds(choice["agent"], final_seeds, HORIZON, job.plant)
            ]
        kept_params[size] = choice["agent"].params
        sizes[str(size)] = {
            "kept": choice["kept"],
            "kept_step": key,
            "kept_eval_return": choice["record"]["kept_eval_return"],
            "final_seed_mean": float(np.mean(final_returns[key])),
            "final_seed_returns": [round(float(r), 6) for r in final_returns[key]],
            "eval_s": eval_s[size],
        }
    return {
        "learner": learner,
        "run": run,
        "seed": job.settings.seed,
        "env_steps": done * model.steps_per_unit,
        "evaluation_points": len(points[SIZES[0]]),
        "train_s": train_s,
        "sizes": sizes,
        "_kept_params": kept_params,
    }


def check_run(config, learner: str, kept_params, run_dir: Path) -> dict:
    """Run 0 of `learner` trained for real with `config` (the lifecycle, checkpoints and all);
    whether its artifact's parameters are bit for bit `kept_params`."""
    import jax

    from orchestrator.train_runs import job_from_config
    from workloads.learners.compiled import training as jax_training
    from workloads.learners.compiled.arrays import load_state
    from workloads.run_layout import JAX_PARAMS_FILE

    job = job_from_config(config, run_dir, config.train_for(learner), run=0)
    started = time.perf_counter()
    metrics = getattr(jax_training, f"train_{learner}")(job)
    trained = load_state(run_dir / JAX_PARAMS_FILE, kept_params)
    pairs = zip(jax.tree_util.tree_leaves(trained), jax.tree_util.tree_leaves(kept_params), strict=True)
    identical = all(np.array_equal(np.asarray(a), np.asarray(b)) for a, b in pairs)
    return {
        "learner": learner,
        "run": 0,
        "eval_seeds": len(job.eval_seeds),
        "kept": metrics["kept"],
        "identical": bool(identical),
        "wall_s": time.perf_counter() - started,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=5, help="runs per learner")
    parser.add_argument("--learners", default=",".join(LEARNERS), help="comma-separated: ppo, dqn")
    parser.add_argument("--timesteps", type=int, default=None, help="override the paper's 1M env steps")
    parser.add_argument("--check-run", action="store_true", help="train run 0 for real and compare its params")
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args(argv)

    from envs import jax_runtime
    from orchestrator.config import load_config

    jax_runtime.configure()
    config = load_config([ROOT / path for path in CONFIGS])
    if args.timesteps is not None:
        config = replace(config, train=replace(config.train, timesteps=args.timesteps))
    final_seeds = list(config.final_seeds)
    learners = [name.strip() for name in args.learners.split(",") if name.strip()]
    load_before = os.getloadavg()
    runs, started = [], time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="keep-best-sample-") as scratch:
        for learner in learners:
            for k in range(args.runs):
                record = measure_run(config, learner, k, final_seeds, Path(scratch) / f"{learner}-{k}")
                shown = ", ".join(
                    f"{n}: {s['kept_step'] or 'final'} {s['final_seed_mean']:.3f}" for n, s in record["sizes"].items()
                )
                print(f"{learner} run {k}: train {record['train_s']:.1f} s; kept {shown}", flush=True)
                runs.append(record)
        check = None
        if args.check_run:
            first = next(r for r in runs if r["learner"] == learners[0] and r["run"] == 0)
            check = check_run(config, learners[0], first["_kept_params"][SIZES[-1]], Path(scratch) / "check")
            check["measured_kept_step"] = first["sizes"][str(SIZES[-1])]["kept_step"]
            print(f"check: {check}", flush=True)
    figures = {
        "command": "python benchmarks/keep_best_sample.py " + " ".join(argv if argv is not None else sys.argv[1:]),
        "configs": list(CONFIGS),
        "sizes": list(SIZES),
        "timesteps": config.train.timesteps,
        "eval_freq": config.train.eval_freq,
        "final_seeds": f"{final_seeds[0]}-{final_seeds[-1]}",
        "load_average_before_after": [load_before[0], os.getloadavg()[0]],
        "total_s": time.perf_counter() - started,
        "check_run": check,
        "runs": [{key: value for key, value in r.items() if not key.startswith("_")} for r in runs],
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(figures, indent=1) + "\n")
    print(f"written to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
