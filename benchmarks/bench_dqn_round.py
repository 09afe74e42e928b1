"""What a compiled DQN round costs by Q-network width, and what a flat gradient vector cost in
it. Until this benchmark, `gradient_step` clipped the gradients and ran Adam on one flat vector
(`jax.flatten_util.ravel_pytree`); XLA CPU (jaxlib 0.10) emits that concatenate, fused with
what makes the gradients, as a loop of about 0.3 us an element in some programs: a [256, 256]
Q-network with a batch of 32 trained 140 env steps a second (a 1M-step tuning trial, two hours)
where a [64, 64] one trains 50,000. Writing the vector leaf by leaf instead (dynamic updates
into zeros, the same bytes) was slow in other programs ([64, 64] with two gradient steps a round:
4.6 ms a round). Leaf by leaf, as torch goes over the parameters, was the fastest of the three in
every program tried (the note on issue 40), so `gradient_step` works so now.

For each width, with the batch of 32 of SB3's default (the tuning studies' smallest):
- `gradient_step_ms`: one DQN gradient step (loss, gradients, clip, Adam) in a compiled scan
  of 100, on one flat vector (`flat`, the former step) and `jax_dqn.gradient_step` (`leaves`);
- `round_ms` and `env_steps_per_s`: the production program (`JaxDQN.train_units`) over 400
  rounds of train_freq 8 and 2 gradient steps, learning from the first step, after a warm-up;
- `every_step`: the same program with a gradient step of 256 transitions every env step, on a
  [256, 256] network (why question 7's DQN space stops at one gradient step in two env steps).

    python benchmarks/bench_dqn_round.py         # writes benchmarks/results/dqn_round.json
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
from _common import write_results
from jax import lax
from jax.flatten_util import ravel_pytree

from workloads.learners.compiled import arrays as jax_arrays
from workloads.learners.compiled import dqn as jax_dqn
from workloads.learners.sb3.dqn_ppo_settings import DQNSettings

EVERY_STEP = {"batch_size": 256, "train_freq": 1, "gradient_steps": 1}
WIDTHS = [(64, 64), (256, 256), (512, 512)]
BATCH = 32
STEPS = 100
ROUNDS = 400
ROUND_SETTINGS = {
    "batch_size": BATCH,
    "buffer_size": 100_000,
    "learning_starts": 0,
    "train_freq": 8,
    "gradient_steps": 2,
}


def gradient_steps(net_arch, flat: bool) -> float:
    """ms a gradient step, the former flat one or today's."""
    config = jax_dqn.DQNConfig.from_settings(DQNSettings(batch_size=BATCH, net_arch=net_arch))
    hyper = jax_dqn.DQNHyper.of(config, 1_000_000)
    params = jax_dqn.init_params(jax.random.PRNGKey(0), net_arch)
    key = jax.random.PRNGKey(1)
    obs = jax.random.normal(key, (BATCH, 33))
    batch = jax_dqn.Batch(obs, jnp.zeros(BATCH, jnp.int32), jnp.ones(BATCH), obs[::-1], jnp.zeros(BATCH, bool))
    optimizer = jax_dqn._optimizer(config, hyper)

    def flat_step(params, opt_state):
        (loss, _), grads = jax.value_and_grad(jax_dqn.dqn_loss, has_aux=True)(params, params, batch, hyper.gamma)
        vector, unravel = ravel_pytree(grads)
        vector = jax_arrays.clip_by_global_norm_like_torch(vector, hyper.max_grad_norm)
        updates, opt_state = optimizer.update(vector, opt_state)
        return jax.tree.map(jnp.add, params, unravel(updates)), opt_state

    def step(carry, _):
        if flat:
            return flat_step(*carry), None
        online, opt_state = carry  # its own target, as in flat_step
        online, opt_state, _, _ = jax_dqn.gradient_step(online, opt_state, online, batch, config, hyper)
        return (online, opt_state), None

    run = jax.jit(lambda p, o: lax.scan(step, (p, o), None, length=STEPS)[0])
    start = (params, optimizer.init(ravel_pytree(params)[0]) if flat else jax_dqn.init_optimizer(params, config))
    jax.block_until_ready(run(*start))
    started = time.perf_counter()
    jax.block_until_ready(run(*start))
    return (time.perf_counter() - started) / STEPS * 1e3


def rounds(net_arch, **changes) -> float:
    """ms a round of the production program (ROUND_SETTINGS with `changes`), after a warm-up of 10 rounds."""
    settings = DQNSettings(**{**ROUND_SETTINGS, **changes}, net_arch=net_arch)
    model = jax_dqn.make_train(settings, list(range(10)), list(range(3)), budget=1_000_000)
    state, _ = model.train_units(model.init_state(0), 10)
    jax.block_until_ready(state.params)
    started = time.perf_counter()
    state, metrics = model.train_units(state, ROUNDS)
    jax.block_until_ready(metrics)
    return (time.perf_counter() - started) / ROUNDS * 1e3


def main() -> None:
    figures = {}
    for net_arch in WIDTHS:
        name = "x".join(str(width) for width in net_arch)
        flat_ms = gradient_steps(net_arch, flat=True)
        leaves_ms = gradient_steps(net_arch, flat=False)
        round_ms = rounds(net_arch)
        figures[name] = {
            "gradient_step_ms": {"flat": round(flat_ms, 3), "leaves": round(leaves_ms, 3)},
            "round_ms": round(round_ms, 3),
            "env_steps_per_s": round(ROUND_SETTINGS["train_freq"] / round_ms * 1e3),
        }
        print(f"{name}: {figures[name]}", flush=True)
    # Beyond question 7's DQN space (configs/tune-dqn-q7.yaml says why): a gradient step of 256
    # transitions every env step, rl-baselines3-zoo's range, on its "medium" network.
    every_step_ms = rounds((256, 256), **EVERY_STEP)
    every_step = {**EVERY_STEP, "net_arch": [256, 256], "env_steps_per_s": round(1e3 / every_step_ms)}
    print(f"every step: {every_step}", flush=True)
    figures = {"batch_size": BATCH, "round_settings": ROUND_SETTINGS, "widths": figures, "every_step": every_step}
    write_results("dqn_round", figures)


if __name__ == "__main__":
    main()
