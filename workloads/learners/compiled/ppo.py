"""PPO compiled in JAX with stable-baselines3 2.2's semantics, plant included (PureJaxRL's pattern).

One environment, rollouts of `n_steps`, GAE, and `n_epochs` passes over shuffled minibatches,
as SB3's `PPO` with `MlpPolicy` does; each rule names the place in SB3's source
(`stable_baselines3/...`, version 2.2.1) that decides it:

- Networks (common/policies.py ActorCriticPolicy, common/torch_layers.py MlpExtractor):
  separate policy and value MLPs (`net_arch=dict(pi=..., vf=...)`), tanh, orthogonal weights
  with gain sqrt(2) in the hidden layers, 0.01 in the action layer, 1 in the value layer,
  zero biases (`init_weights`, `module_gains` in `_build`).
- Actions (common/distributions.py CategoricalDistribution): sampled from the softmax of
  the logits while collecting; the deterministic action is the argmax of the probabilities.
- Rollout (common/on_policy_algorithm.py `collect_rollouts`): a step cut by the time limit
  (`TimeLimit.truncated`) has gamma * V(terminal observation) added to its reward, with
  the value of the policy collecting; a termination does not.
- Advantages (common/buffers.py `RolloutBuffer.compute_returns_and_advantage`): GAE(lambda),
  returns = advantages + values.
- Update (ppo/ppo.py `train`): per minibatch, advantages normalised with the minibatch's
  mean and unbiased std (torch's `std()`) plus 1e-8; clipped ratio; value loss the MSE of
  returns and values (no value clipping unless `clip_range_vf`); loss = policy loss +
  ent_coef * (-entropy) + vf_coef * value loss; gradients clipped to a global norm of
  `max_grad_norm` as `torch.nn.utils.clip_grad_norm_` does (coefficient
  max_norm / (norm + 1e-6), at most 1); Adam with eps 1e-5 (ActorCriticPolicy's default
  `optimizer_kwargs`) and a constant learning rate; a last, shorter minibatch when
  n_steps is not a multiple of batch_size (`RolloutBuffer.get`); early stop on
  `target_kl` when given (checked before the step, as SB3 does).
- Budget (common/on_policy_algorithm.py `learn`): whole rollouts while the step counter is
  below the budget, so `ceil(budget / n_steps)` updates (`JaxPPO.units`: an update is the
  unit of training, `jax_arrays.total_units`).

The random streams are JAX's, not torch's and numpy's: a run equals SB3's in distribution,
not draw for draw.

Training is a pure function of an explicit state (`TrainState`, a pytree of arrays), run in
chunks of whole updates: `train_chunk(state, n)` is one compiled program for any n (the
updates are a loop over a traced count, the rollout, epochs and minibatches scans inside
it), so the caller evaluates and checkpoints between chunks, and any cut of the same updates
into chunks gives the same state bit for bit. The float settings (learning rate, gamma, GAE
lambda, clip range, the loss coefficients, the gradient clip) are arguments of the programs,
not constants (`PPOHyper`), so trainings of the same shapes share one program: a tuning
trial loads it from JAX's persistent cache, or finds it in the process, instead of compiling.
What every compiled learner shares (saving a state, the evaluation points, the gradient clip,
the metric sums, the deterministic play) is workloads.learners.compiled.arrays'; this file holds PPO.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

from envs import jax_runtime

jax_runtime.configure()

import jax  # noqa: E402  (after configure: XLA reads its flags when JAX starts its backend)
import jax.numpy as jnp  # noqa: E402
import optax  # noqa: E402
from jax import lax  # noqa: E402

from envs import jax_plant  # noqa: E402
from envs.jax_env import SortingPlantJax  # noqa: E402
from envs.params import OBS_SIZE, PlantParams  # noqa: E402
from workloads.learners.compiled import arrays as jax_arrays  # noqa: E402
from workloads.learners.compiled.arrays import CompiledLearner, JaxAgent  # noqa: E402
from workloads.learners.sb3.dqn_ppo_settings import PPOSettings, is_value_key  # noqa: E402

N_ACTIONS = 2
HIDDEN_GAIN = math.sqrt(2)
ACTION_GAIN = 0.01
VALUE_GAIN = 1.0
ADAM_EPS = 1e-5
"""ActorCriticPolicy's Adam epsilon (common/policies.py: optimizer_kwargs["eps"] = 1e-5)."""
ADVANTAGE_EPS = 1e-8


@dataclass(frozen=True)
class PPOConfig(PPOSettings):
    """PPOSettings (the settings the SB3 backend trains with, and their checks) and the knobs
    of SB3 2.2's PPO that the project leaves at SB3's defaults; `from_settings` reads them
    from a PPOSettings or any object or mapping with these names."""

    clip_range_vf: float | None = None
    normalize_advantage: bool = True
    target_kl: float | None = None

    @classmethod
    def from_settings(cls, settings: Any) -> PPOConfig:
        return cls(**jax_arrays.settings_values(cls, settings, ("pi_arch", "vf_arch")))

    @property
    def n_minibatches(self) -> int:
        return -(-self.n_steps // self.batch_size)

    def program_settings(self) -> PPOConfig:
        """These settings with every value `PPOHyper` carries set to its default: what the
        compiled programs are built from (the shapes, the switches), so that settings that
        differ in those values alone share one program (`compiled_programs`)."""
        return dataclasses.replace(
            self,
            **{name: getattr(PPOConfig, name) for name in PPO_RUNTIME_SETTINGS},
            clip_range_vf=None if self.clip_range_vf is None else 0.0,
            target_kl=None if self.target_kl is None else 0.0,
        )


PPO_RUNTIME_SETTINGS = ("learning_rate", "gamma", "gae_lambda", "clip_range", "ent_coef", "vf_coef", "max_grad_norm")
"""The float settings the compiled programs take as arguments (`PPOHyper`), with the values of
clip_range_vf and target_kl; whether those two are None stays part of the program."""


class PPOHyper(NamedTuple):
    """PPO's float settings as float32 scalars, the arguments of the compiled programs: a
    training of other values but the same shapes runs the same program (JAX's in-memory and
    persistent caches hit). Each is the float32 the program held as a constant when it was
    built from the settings (Python's float64 arithmetic on the settings, rounded once), so a
    training computes the same bits either way: gamma_lambda is gamma * gae_lambda, clip_low
    and clip_high 1 -+ clip_range, kl_limit 1.5 * target_kl (0 when None, and clip_range_vf 0
    when None: the program does not read them then)."""

    learning_rate: jax.Array
    gamma: jax.Array
    gamma_lambda: jax.Array
    clip_range: jax.Array
    clip_low: jax.Array
    clip_high: jax.Array
    ent_coef: jax.Array
    vf_coef: jax.Array
    max_grad_norm: jax.Array
    clip_range_vf: jax.Array
    kl_limit: jax.Array

    @classmethod
    def of(cls, config: PPOConfig) -> PPOHyper:
        values = {
            "learning_rate": config.learning_rate,
            "gamma": config.gamma,
            "gamma_lambda": config.gamma * config.gae_lambda,
            "clip_range": config.clip_range,
            "clip_low": 1 - config.clip_range,
            "clip_high": 1 + config.clip_range,
            "ent_coef": config.ent_coef,
            "vf_coef": config.vf_coef,
            "max_grad_norm": config.max_grad_norm,
            "clip_range_vf": 0.0 if config.clip_range_vf is None else config.clip_range_vf,
            "kl_limit": 0.0 if config.target_kl is None else 1.5 * config.target_kl,
        }
        return cls(**{name: jnp.float32(value) for name, value in values.items()})


# The networks: plain functions over a dict of arrays (kernels are (in, out), torch's weight transposed).


def init_params(key: jax.Array, pi_arch: Sequence[int], vf_arch: Sequence[int]) -> dict:
    """Fresh policy and value networks, initialised as ActorCriticPolicy initialises them."""

    def layer(key, n_in: int, n_out: int, gain: float) -> dict:
        kernel = jax.nn.initializers.orthogonal(scale=gain)(key, (n_in, n_out), jnp.float32)
        return {"kernel": kernel, "bias": jnp.zeros(n_out, jnp.float32)}

    def mlp(key, widths: Sequence[int]) -> list[dict]:
        sizes = [OBS_SIZE, *widths]
        keys = jax.random.split(key, max(len(widths), 1))
        return [layer(keys[i], sizes[i], sizes[i + 1], HIDDEN_GAIN) for i in range(len(widths))]

    pi_key, vf_key, action_key, value_key = jax.random.split(key, 4)
    return {
        "pi": mlp(pi_key, pi_arch),
        "vf": mlp(vf_key, vf_arch),
        "action": layer(action_key, ([OBS_SIZE, *pi_arch])[-1], N_ACTIONS, ACTION_GAIN),
        "value": layer(value_key, ([OBS_SIZE, *vf_arch])[-1], 1, VALUE_GAIN),
    }


def _dense(layer: dict, x: jax.Array) -> jax.Array:
    return x @ layer["kernel"] + layer["bias"]


def _hidden(layers: list[dict], x: jax.Array) -> jax.Array:
    for layer in layers:
        x = jnp.tanh(_dense(layer, x))
    return x


def logits_and_value(params: dict, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Action logits (..., 2) and state value (...) for observations (..., 33)."""
    logits = _dense(params["action"], _hidden(params["pi"], obs))
    value = _dense(params["value"], _hidden(params["vf"], obs))[..., 0]
    return logits, value


def value_of(params: dict, obs: jax.Array) -> jax.Array:
    return _dense(params["value"], _hidden(params["vf"], obs))[..., 0]


def action_probabilities(params: dict, obs: jax.Array) -> jax.Array:
    """The policy's probabilities of the two sensor modes, (..., 2)."""
    return jax.nn.softmax(_dense(params["action"], _hidden(params["pi"], obs)), axis=-1)


def act(params: dict, obs: jax.Array) -> jax.Array:
    """The deterministic action of SB3's predict(deterministic=True): the argmax of the
    probabilities (not of the logits: they differ where the softmax rounds two to one)."""
    return jnp.argmax(action_probabilities(params, obs), axis=-1).astype(jnp.int32)


def params_from_state_dict(
    state_dict: Mapping[str, Any], pi_arch: Sequence[int], vf_arch: Sequence[int], initial: dict | None = None
) -> dict:
    """JAX parameters from the torch state dict of an SB3 ActorCriticPolicy, or of imitation's
    FeedForward32Policy (BC's policy: the same keys, pi=[32, 32], vf=[32, 32] in SB3 2.2), as
    sb3.copy_bc_into_ppo copies BC into PPO. ValueError naming the first key that is missing
    or has another shape than pi_arch and vf_arch give; except that with `initial` (the
    parameters PPO would start from) a value network of other widths than vf_arch is not
    copied and initial's is kept, as copy_bc_into_ppo does (BC never trains its own)."""

    network = "an actor-critic policy"

    def array(key: str, shape: tuple[int, ...]) -> jax.Array:
        return jnp.asarray(jax_arrays.state_dict_array(state_dict, key, shape, network))

    def shapes(prefix: str, n_in: int, n_out: int) -> dict[str, tuple[int, ...]]:
        return {f"{prefix}.weight": (n_out, n_in), f"{prefix}.bias": (n_out,)}

    def layer(prefix: str, n_in: int, n_out: int) -> dict:
        return {"kernel": array(f"{prefix}.weight", (n_out, n_in)).T, "bias": array(f"{prefix}.bias", (n_out,))}

    def mlp(name: str, widths: Sequence[int], build=layer) -> list:
        sizes = [OBS_SIZE, *widths]
        # nn.Sequential(Linear, Tanh, Linear, Tanh, ...): the linear layers are at even indices.
        return [build(f"mlp_extractor.{name}.{2 * i}", sizes[i], sizes[i + 1]) for i in range(len(widths))]

    last_vf = ([OBS_SIZE, *vf_arch])[-1]
    params = {
        "pi": mlp("policy_net", pi_arch),
        "action": layer("action_net", ([OBS_SIZE, *pi_arch])[-1], N_ACTIONS),
    }
    value_shapes = {k: v for part in mlp("value_net", vf_arch, shapes) for k, v in part.items()}
    value_shapes.update(shapes("value_net", last_vf, 1))
    value_keys = [key for key in state_dict if is_value_key(key)]
    fits = sorted(value_keys) == sorted(value_shapes) and all(
        jax_arrays.state_dict_tensor(state_dict, key, network).shape == shape for key, shape in value_shapes.items()
    )
    if initial is not None and not fits:
        return {**params, "vf": initial["vf"], "value": initial["value"]}
    return {**params, "vf": mlp("value_net", vf_arch), "value": layer("value_net", last_vf, 1)}


# Advantages.


def compute_gae(
    rewards: jax.Array,
    values: jax.Array,
    dones: jax.Array,
    last_value: jax.Array,
    gamma: float,
    gae_lambda: float,
    gamma_lambda: float | jax.Array | None = None,
) -> tuple[jax.Array, jax.Array]:
    """(advantages, returns) over one environment's rollout (T,), as RolloutBuffer's
    compute_returns_and_advantage: dones[t] says the episode ended at step t (SB3's
    episode_starts[t + 1], and `dones` for the last step), last_value is V of the observation
    after the last step. Rewards already carry the truncation bootstrap. `gamma_lambda`, when
    given, is gamma * gae_lambda already rounded to float32 (`PPOHyper`); else the product
    of the two numbers given."""
    if gamma_lambda is None:
        gamma_lambda = gamma * gae_lambda

    def backwards(carry, step):
        next_advantage, next_value = carry
        reward, value, done = step
        non_terminal = 1.0 - done.astype(jnp.float32)
        delta = reward + gamma * next_value * non_terminal - value
        advantage = delta + gamma_lambda * non_terminal * next_advantage
        return (advantage, value), advantage

    start = (jnp.zeros((), jnp.float32), jnp.asarray(last_value, jnp.float32))
    _, advantages = lax.scan(backwards, start, (rewards, values, dones), reverse=True)
    return advantages, advantages + values


# The training state and one update.


class TrainState(NamedTuple):
    """Everything a training carries from one update to the next (a pytree of arrays).

    params, opt_state: the networks and Adam's moments; env_state, obs: the plant and the
    observation the next rollout starts from (episodes run on across rollouts, as in SB3);
    episode_return: reward so far in the current training episode (float32, for metrics);
    key: the raw uint32 PRNG key the next update draws from; updates: updates done (int32).
    """

    params: dict
    opt_state: Any
    env_state: jax_plant.EnvState
    obs: jax.Array
    episode_return: jax.Array
    key: jax.Array
    updates: jax.Array


class Transition(NamedTuple):
    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    done: jax.Array
    truncated: jax.Array
    value: jax.Array
    log_prob: jax.Array
    next_obs: jax.Array
    """The observation the step ended in, before any reset (SB3's terminal_observation)."""
    episode_return: jax.Array
    """The finished episode's return on a done step, else 0."""


# What train_chunk sums over its updates: the losses and statistics of the minibatches SB3
# logs (divide by `minibatches` for the means SB3 logs), the gradient steps taken (fewer when
# target_kl stops an update), the training episodes finished and the sum of their returns.
METRIC_NAMES = (
    "policy_loss",
    "value_loss",
    "entropy_loss",
    "approx_kl",
    "clip_fraction",
    "loss",
    "minibatches",
    "gradient_steps",
    "episodes",
    "episode_return_sum",
)


class Minibatch(NamedTuple):
    """What one gradient step reads (B samples): SB3's RolloutBufferSamples."""

    obs: jax.Array
    actions: jax.Array
    old_values: jax.Array
    old_log_probs: jax.Array
    advantages: jax.Array
    returns: jax.Array


def ppo_loss(
    params: dict, batch: Minibatch, mask: jax.Array, config: PPOConfig, hyper: PPOHyper | None = None
) -> tuple[jax.Array, dict]:
    """PPO.train's loss on one minibatch, and its logged statistics; `mask` (B,) is 1 for the
    samples of the minibatch, 0 for the padding of a last, shorter one. The float settings
    are `hyper`'s (default: config's, `PPOHyper.of`)."""
    hyper = PPOHyper.of(config) if hyper is None else hyper
    logits, values = logits_and_value(params, batch.obs)
    log_probs_all = jax.nn.log_softmax(logits)
    log_probs = jnp.take_along_axis(log_probs_all, batch.actions[:, None], axis=1)[:, 0]
    entropy = -(jnp.exp(log_probs_all) * log_probs_all).sum(axis=1)
    count = mask.sum()

    def mean(x):
        return (mask * x).sum() / count

    advantages = batch.advantages
    if config.normalize_advantage:
        # torch's std() is the unbiased one; SB3 skips normalising a minibatch of one sample.
        centred = advantages - mean(advantages)
        std = jnp.sqrt((mask * centred**2).sum() / jnp.maximum(count - 1.0, 1.0))
        advantages = jnp.where(count > 1, centred / (std + ADVANTAGE_EPS), advantages)
    log_ratio = log_probs - batch.old_log_probs
    ratio = jnp.exp(log_ratio)
    clipped = jnp.clip(ratio, hyper.clip_low, hyper.clip_high)
    policy_loss = -mean(jnp.minimum(advantages * ratio, advantages * clipped))
    if config.clip_range_vf is None:
        values_pred = values
    else:
        clip_vf = hyper.clip_range_vf
        values_pred = batch.old_values + jnp.clip(values - batch.old_values, -clip_vf, clip_vf)
    value_loss = mean((batch.returns - values_pred) ** 2)
    entropy_loss = -mean(entropy)
    loss = policy_loss + hyper.ent_coef * entropy_loss + hyper.vf_coef * value_loss
    stats = {
        "policy_loss": policy_loss,
        "value_loss": value_loss,
        "entropy_loss": entropy_loss,
        "approx_kl": lax.stop_gradient(mean((ratio - 1) - log_ratio)),
        "clip_fraction": lax.stop_gradient(mean((jnp.abs(ratio - 1) > hyper.clip_range).astype(jnp.float32))),
        "loss": loss,
    }
    return loss, stats


def minibatch_update(
    params: dict, opt_state, batch: Minibatch, mask: jax.Array, config: PPOConfig, hyper: PPOHyper | None = None
):
    """One of PPO.train's gradient steps: (params, opt_state, stats, going). `going` is False
    when target_kl stops the training at this minibatch; then params and opt_state are the
    ones given (SB3 checks before the step). The float settings are `hyper`'s (default: config's)."""
    hyper = PPOHyper.of(config) if hyper is None else hyper
    (_, stats), grads = jax.value_and_grad(ppo_loss, has_aux=True)(params, batch, mask, config, hyper)
    going = jnp.bool_(True)
    if config.target_kl is not None:
        going = stats["approx_kl"] <= hyper.kl_limit
    grads = jax_arrays.clip_by_global_norm_like_torch(grads, hyper.max_grad_norm)
    updates, new_opt_state = _optimizer(config, hyper).update(grads, opt_state, params)
    new_params = optax.apply_updates(params, updates)
    params, opt_state = jax.tree.map(
        lambda new, old: jnp.where(going, new, old), (new_params, new_opt_state), (params, opt_state)
    )
    return params, opt_state, stats, going


class JaxPolicyAgent(JaxAgent):
    """A JAX PPO policy as an agent: the argmax of its action probabilities."""

    name = "jax_ppo"
    label = "JAX PPO agent"
    network = "actor_critic"
    parameters = "PPO networks"
    act = staticmethod(jax.jit(act))
    scores = staticmethod(jax.jit(action_probabilities))

    @classmethod
    def template(cls, meta: Mapping[str, Any]) -> dict:
        return init_params(jax.random.PRNGKey(0), meta["pi_arch"], meta["vf_arch"])


@dataclass(frozen=True)
class JaxPPO(CompiledLearner):
    """A compiled PPO for one plant, seed pools and settings (see `make_train`); its unit of
    training is an update.

    init_state(seed, params=None) -> TrainState; train_chunk(state, n_updates) -> (state,
    metrics): n_updates updates, each a rollout of n_steps env steps and its n_epochs
    passes; metrics are sums over the chunk (METRIC_NAMES). evaluate(params) -> (actions
    (E, T) int32, rewards (E, T) float32) of the deterministic policy, one episode per eval
    seed from a reset. units: the budget's updates.
    """

    config: PPOConfig
    _rollout: Any
    _init_many: Any
    _chunk_many: Any

    algorithm = "PPO"
    agent_class = JaxPolicyAgent

    @property
    def steps_per_unit(self) -> int:
        return self.config.n_steps

    def units_done(self, state: TrainState) -> int:
        return int(state.updates)

    def network_metadata(self) -> dict:
        config = self.config
        return {"network": self.agent_class.network, "pi_arch": list(config.pi_arch), "vf_arch": list(config.vf_arch)}

    def init_state(self, seed: int, params: dict | None = None) -> TrainState:
        """The state before the first update: networks from `seed` (or `params`, a warm start),
        a fresh Adam, a reset plant on a scenario drawn from the train seeds."""
        state = self._init(jax.random.PRNGKey(int(seed)), self.train_params)
        return state if params is None else self.with_params(state, params)

    def with_params(self, state: TrainState, params: dict) -> TrainState:
        """`state` with `params` for its networks (a warm start) and a fresh Adam for them."""
        return state._replace(params=params, opt_state=_optimizer(self.config).init(params))

    def init_states(self, seeds: Sequence[int]) -> TrainState:
        """K runs' states stacked on a leading axis (run k from seeds[k], as `init_state`)."""
        keys = jnp.stack([jax.random.PRNGKey(int(seed)) for seed in seeds])
        return self._init_many(keys, self.train_params)

    def train_chunks(self, states: TrainState, n_updates: int) -> tuple[TrainState, dict]:
        """`train_chunk` of K stacked runs in one program (vmapped): run k ends as its own
        `train_chunk` would, to float rounding (batched, XLA orders some sums differently).
        Training runs one task per run: benchmarks/bench_vmap_runs.py measured this no faster."""
        return self._chunk_many(states, jnp.int32(n_updates), self.train_params)

    def rollout(self, state: TrainState) -> tuple[Transition, jax.Array, jax.Array, jax.Array]:
        """The rollout the next update of `state` collects, for inspection: (transitions,
        rewards with the truncation bootstrap, advantages, returns), each (n_steps, ...)."""
        return self._rollout(state, self.train_params)


def _optimizer(config: PPOConfig, hyper: PPOHyper | None = None) -> optax.GradientTransformation:
    """Adam of `hyper`'s learning rate (default config's; its state does not depend on it)."""
    learning_rate = config.learning_rate if hyper is None else hyper.learning_rate
    return optax.adam(learning_rate, b1=0.9, b2=0.999, eps=ADAM_EPS)


def make_train(
    settings: Any,
    train_seeds: Sequence[int],
    eval_seeds: Sequence[int],
    budget: int,
    plant: PlantParams | None = None,
    horizon: int = jax_plant.HORIZON,
    horizon_as_termination: bool = False,
) -> JaxPPO:
    """Compiled PPO (SB3 2.2's semantics) on SortingPlantJax: episodes draw their scenario
    from `train_seeds`; evaluation plays one episode on each of `eval_seeds`; `budget` env
    steps give `jax_arrays.total_units(budget, n_steps)` updates. `settings`: a PPOSettings (or any
    object or mapping with its field names, and optionally max_grad_norm, clip_range_vf,
    normalize_advantage, target_kl).

    The program is the functions below, in the order a training runs them: `init_train_state`,
    then per update `collect_rollout` and `learn_from_rollout` (`ppo_update`), updates looped
    by `train_updates`; each takes the config (and the environment where it needs it) explicitly,
    and those that train the float settings (`PPOHyper`) as arguments: the programs are built
    from the shapes and switches alone (`compiled_programs`), so settings that differ only in
    their float values share them."""
    config = PPOConfig.from_settings(settings)
    env = SortingPlantJax(list(train_seeds), plant, horizon, horizon_as_termination)
    eval_params = jax_plant.make_env_params(list(eval_seeds), plant, horizon, horizon_as_termination)
    programs = compiled_programs(config, horizon)
    hyper = PPOHyper.of(config)
    return JaxPPO(
        config=config,
        train_params=env.default_params,
        eval_params=eval_params,
        eval_seeds=tuple(int(s) for s in eval_seeds),
        budget=int(budget),
        _init=programs.init,
        _chunk=functools.partial(programs.chunk, hyper),
        _rollout=functools.partial(programs.rollout, hyper),
        _evaluate=programs.evaluate,
        _init_many=programs.init_many,
        _chunk_many=functools.partial(programs.chunk_many, hyper),
    )


class Programs(NamedTuple):
    """PPO's jitted programs for one `PPOConfig.program_settings` and horizon; those that
    train take the float settings (`PPOHyper`) as their first argument."""

    init: Any
    chunk: Any
    rollout: Any
    evaluate: Any
    init_many: Any
    chunk_many: Any


def compiled_programs(config: PPOConfig, horizon: int = jax_plant.HORIZON) -> Programs:
    """The jitted programs of settings `config` (shared by every settings of its shapes and
    switches, in this process, so a second training of other float values compiles nothing)."""
    return _programs(config.program_settings(), int(horizon))


@functools.lru_cache(maxsize=16)
def _programs(config: PPOConfig, horizon: int) -> Programs:
    # The environment only steps and resets the EnvParams a program is passed (the plant and
    # the seed pool are arguments), so any instance serves every plant and seed pool.
    env = SortingPlantJax([0], None, horizon)
    init = functools.partial(init_train_state, config, env)
    chunk = functools.partial(train_updates, config, env)
    return Programs(
        init=jax.jit(init),
        chunk=jax.jit(chunk),
        rollout=jax.jit(functools.partial(first_rollout, config, env)),
        evaluate=jax.jit(functools.partial(jax_arrays.play_deterministic, act, horizon)),
        init_many=jax.jit(jax.vmap(init, in_axes=(0, None))),
        chunk_many=jax.jit(jax.vmap(chunk, in_axes=(None, 0, None, None))),
    )


def init_train_state(
    config: PPOConfig, env: SortingPlantJax, key: jax.Array, env_params: jax_plant.EnvParams
) -> TrainState:
    """The state before the first update: networks and the run's key from `key`, a fresh
    Adam, a reset plant."""
    params_key, reset_key, run_key = jax.random.split(key, 3)
    params = init_params(params_key, config.pi_arch, config.vf_arch)
    obs, env_state = env.reset_env(reset_key, env_params)
    return TrainState(
        params=params,
        opt_state=_optimizer(config).init(params),
        env_state=env_state,
        obs=obs,
        episode_return=jnp.zeros((), jnp.float32),
        key=run_key,
        updates=jnp.zeros((), jnp.int32),
    )


def collect_rollout(
    config: PPOConfig,
    env: SortingPlantJax,
    hyper: PPOHyper,
    state: TrainState,
    key: jax.Array,
    env_params: jax_plant.EnvParams,
):
    """One rollout of n_steps with the current policy (SB3's collect_rollouts): (state after
    it, transitions, rewards with the truncation bootstrap, advantages, returns)."""
    params = state.params

    def env_step(carry, step_key):
        env_state, obs, episode_return = carry
        action_key, reset_key = jax.random.split(step_key)
        logits, value = logits_and_value(params, obs)
        action = jax.random.categorical(action_key, logits).astype(jnp.int32)
        log_prob = jax.nn.log_softmax(logits)[action]
        next_obs, next_state, reward, done, info = env.step_env(action_key, env_state, action, env_params)
        episode_return = episode_return + reward
        reset_obs, reset_state = env.reset_env(reset_key, env_params)
        env_state = jax.tree.map(lambda r, s: jnp.where(done, r, s), reset_state, next_state)
        transition = Transition(
            obs=obs,
            action=action,
            reward=reward,
            done=done,
            truncated=info["truncated"] & ~info["terminated"],
            value=value,
            log_prob=log_prob,
            next_obs=next_obs,
            episode_return=jnp.where(done, episode_return, 0.0),
        )
        carry = (env_state, jnp.where(done, reset_obs, next_obs), jnp.where(done, 0.0, episode_return))
        return carry, transition

    carry = (state.env_state, state.obs, state.episode_return)
    (env_state, obs, episode_return), rollout = lax.scan(env_step, carry, jax.random.split(key, config.n_steps))
    # TimeLimit.truncated: reward += gamma * V(terminal observation) (collect_rollouts, GH #633).
    terminal_values = value_of(params, rollout.next_obs)
    rewards = rollout.reward + hyper.gamma * terminal_values * rollout.truncated.astype(jnp.float32)
    last_value = value_of(params, obs)
    advantages, returns = compute_gae(
        rewards, rollout.value, rollout.done, last_value, hyper.gamma, None, gamma_lambda=hyper.gamma_lambda
    )
    state = state._replace(env_state=env_state, obs=obs, episode_return=episode_return)
    return state, rollout, rewards, advantages, returns


def learn_from_rollout(config: PPOConfig, hyper: PPOHyper, state: TrainState, key: jax.Array, data: Minibatch):
    """n_epochs passes over shuffled minibatches of the rollout `data` (PPO.train): (state
    with the new networks, the minibatches' statistics summed)."""
    n_steps, batch_size, n_minibatches = config.n_steps, config.batch_size, config.n_minibatches
    padded = n_minibatches * batch_size
    mask = (jnp.arange(padded) < n_steps).astype(jnp.float32).reshape(n_minibatches, batch_size)

    def epoch(carry, epoch_key):
        permutation = jax.random.permutation(epoch_key, n_steps)
        indices = jnp.concatenate([permutation, jnp.zeros(padded - n_steps, permutation.dtype)])
        indices = indices.reshape(n_minibatches, batch_size)

        def minibatch(carry, inputs):
            params, opt_state, going = carry
            batch_indices, batch_mask = inputs
            batch = jax.tree.map(lambda x: x[batch_indices], data)
            new_params, new_opt_state, stats, step_going = minibatch_update(
                params, opt_state, batch, batch_mask, config, hyper
            )
            # After an early stop (target_kl) no minibatch of the update steps any more.
            params, opt_state = jax.tree.map(
                lambda new, old: jnp.where(going, new, old), (new_params, new_opt_state), (params, opt_state)
            )
            # SB3 logs the losses of the minibatch that stops the training too.
            stats = {name: value * going for name, value in stats.items()} | {
                "minibatches": going * 1.0,
                "gradient_steps": (going & step_going) * 1.0,
            }
            return (params, opt_state, going & step_going), stats

        return lax.scan(minibatch, carry, (indices, mask))

    carry = (state.params, state.opt_state, jnp.bool_(True))
    (params, opt_state, _), stats = lax.scan(epoch, carry, jax.random.split(key, config.n_epochs))
    return state._replace(params=params, opt_state=opt_state), jax.tree.map(jnp.sum, stats)


def ppo_update(
    config: PPOConfig, env: SortingPlantJax, hyper: PPOHyper, state: TrainState, env_params: jax_plant.EnvParams
):
    """One update: a rollout, then learning from it; (state, its statistics)."""
    key, rollout_key, learn_key = jax.random.split(state.key, 3)
    state, rollout, _, advantages, returns = collect_rollout(config, env, hyper, state, rollout_key, env_params)
    data = Minibatch(rollout.obs, rollout.action, rollout.value, rollout.log_prob, advantages, returns)
    state, stats = learn_from_rollout(config, hyper, state, learn_key, data)
    stats["episodes"] = rollout.done.sum().astype(jnp.float32)
    stats["episode_return_sum"] = rollout.episode_return.sum()
    return state._replace(key=key, updates=state.updates + 1), stats


def train_updates(
    config: PPOConfig,
    env: SortingPlantJax,
    hyper: PPOHyper,
    state: TrainState,
    n_updates: jax.Array,
    env_params: jax_plant.EnvParams,
):
    """`n_updates` updates from `state` (a traced count: one program for any): (state, the
    METRIC_NAMES summed over them)."""
    return jax_arrays.sum_over_units(
        lambda state: ppo_update(config, env, hyper, state, env_params), METRIC_NAMES, state, n_updates
    )


def first_rollout(
    config: PPOConfig, env: SortingPlantJax, hyper: PPOHyper, state: TrainState, env_params: jax_plant.EnvParams
):
    """The rollout the next update of `state` collects: (transitions, rewards, advantages, returns)."""
    _, rollout_key, _ = jax.random.split(state.key, 3)
    _, rollout, rewards, advantages, returns = collect_rollout(config, env, hyper, state, rollout_key, env_params)
    return rollout, rewards, advantages, returns
