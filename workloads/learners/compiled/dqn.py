"""DQN compiled in JAX with stable-baselines3 2.2's semantics, plant included (PureJaxRL's pattern).

One environment, train_freq steps collected into a replay buffer, then gradient_steps
gradient steps on minibatches sampled from it, as SB3's `DQN` with `MlpPolicy` does; each
rule names the place in SB3's source (`stable_baselines3/...`, version 2.2.1) that decides it:

- Network (dqn/policies.py QNetwork, common/torch_layers.py `create_mlp`): Linear layers of
  `net_arch` with ReLU between them and a last Linear to the two Q-values; no initialisation
  of its own (DQNPolicy never calls `init_weights`), so torch's nn.Linear default:
  kaiming-uniform with a = sqrt(5) for weights, which is U(-1/sqrt(fan_in), 1/sqrt(fan_in)),
  and the same bound for biases. The target network starts as a copy (`DQNPolicy._build`).
- Actions (common/off_policy_algorithm.py `_sample_action`, dqn/dqn.py `predict`): uniform
  random while the step counter is below `learning_starts` (`num_timesteps < learning_starts`),
  then epsilon-greedy: random with probability `exploration_rate`, else the argmax of the
  Q-values (QNetwork `_predict`, also the deterministic action).
- Epsilon (dqn/dqn.py `_setup_model`, `_on_step`; common/utils.py `get_linear_fn`;
  common/base_class.py `_update_current_progress_remaining`): after each step,
  `get_linear_fn(initial, final, fraction)(1 - num_timesteps / total_timesteps)`, linear from
  initial to final over `exploration_fraction` of the whole budget, final after it; 0 before
  the first step (DQN.__init__ sets `exploration_rate = 0.0`), which matters only when
  learning_starts is 0 (`exploration_rate`).
- Collection and training (common/off_policy_algorithm.py `learn`, `collect_rollouts`,
  common/utils.py `should_collect_more_steps`): rounds of `train_freq` steps while the step
  counter is below the budget, so `ceil(budget / train_freq)` rounds (`JaxDQN.units`: a round
  is the unit of training, `jax_arrays.total_units`); after a
  round, `gradient_steps` gradient steps when `num_timesteps > learning_starts` (strictly).
- Target network (dqn/dqn.py `_on_step`, common/utils.py `polyak_update`): after every
  step, when the call count (`_n_calls`, the step counter with one environment) is a
  multiple of `target_update_interval`, target = (1 - tau) target + tau online, with tau 1
  a copy. The online network does not change while a round collects, so the copies of a
  round are applied once it has collected, before its gradient steps.
- Replay buffer (common/buffers.py `ReplayBuffer.add`, `BaseBuffer.sample`, `_get_samples`):
  circular, of `buffer_size` transitions (one environment), written in step order; samples
  `batch_size` indices uniformly with replacement among those filled
  (`np.random.randint(0, upper_bound, size=batch_size)`, upper_bound the capacity once full).
  The next observation of an episode's last step is the observation it ended in
  (`_store_transition` takes `terminal_observation`, DummyVecEnv's observation before the
  reset). A sample's `dones` are `dones * (1 - timeouts)` with `handle_timeout_termination`:
  DummyVecEnv marks `TimeLimit.truncated = truncated and not terminated`, so the 100-step
  truncation bootstraps and only a termination does not; `horizon_as_termination` (sb3/dqn_ppo.py's
  `HorizonAsTermination`) makes the horizon a termination.
- Loss (dqn/dqn.py `train`): target r + (1 - done) gamma max_a' Q_target(s', a'); smooth L1
  (Huber with beta 1, `F.smooth_l1_loss`, mean over the batch) between it and Q(s, a);
  gradients clipped to a global norm of `max_grad_norm` (10) as `clip_grad_norm_` does; Adam
  with torch's defaults (DQNPolicy's `optimizer_kwargs` is {}: eps 1e-8) and a constant rate.
- Demonstrations (workloads/learners/sb3/dqn_ppo.py `preload_replay_buffer`): dqnrb adds them to
  the buffer before learning with `ReplayBuffer.add`, so they count towards its capacity
  and online transitions overwrite them in circular order once it is full; a step cut by
  the horizon is a time-limit truncation (it bootstraps), or a termination under
  `horizon_as_termination`.

The random streams are JAX's, not torch's and numpy's: a run equals SB3's in distribution,
not draw for draw. A round's random numbers come from one threefry draw (`round_draws`),
replay indices as words modulo the stored count (`uniform_below`).

Training is a pure function of an explicit state (`TrainState`, a pytree of arrays, the
replay buffer's fixed-capacity arrays included), run in chunks of whole rounds:
`train_chunk(state, n)` is one compiled program for any n (a loop over a traced count of
rounds, each a scan over its steps and one over its gradient steps), so the caller evaluates
and checkpoints between chunks, and any cut of the same rounds into chunks gives the same
state bit for bit; `train_chunk(state, n, donate=True)` writes into the state's replay buffer
in place instead of copying it (a training that evaluates between chunks wants it, and
`train_units` does it). The settings that change no shape (learning rate, gamma, gradient clip,
learning_starts, target_update_interval, the exploration schedule) are arguments of the
programs, not constants (`DQNHyper`), so trainings of the same shapes share one program: a
tuning trial loads it from JAX's persistent cache, or finds it in the process.
What every compiled learner shares (saving a state, the evaluation points, the gradient clip,
the metric sums, the deterministic play) is workloads.learners.compiled.arrays'; this file holds DQN.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from envs import jax_runtime

jax_runtime.configure()

import jax  # noqa: E402  (after configure: XLA reads its flags when JAX starts its backend)
import jax.numpy as jnp  # noqa: E402
import optax  # noqa: E402
from jax import lax  # noqa: E402

from envs import jax_plant  # noqa: E402
from envs.jax_env import SortingPlantJax  # noqa: E402
from envs.params import OBS_SIZE  # noqa: E402
from envs.settings import probability  # noqa: E402
from workloads.learners.compiled import arrays as jax_arrays  # noqa: E402
from workloads.learners.compiled.arrays import CompiledLearner, JaxAgent  # noqa: E402
from workloads.learners.sb3.dqn_ppo_settings import DQNSettings  # noqa: E402

if TYPE_CHECKING:
    from envs.params import PlantParams
    from workloads.demos import Transitions

__all__ = [
    "METRIC_NAMES",
    "DQNConfig",
    "JaxDQN",
    "JaxQAgent",
    "TrainState",
    "exploration_rate",
    "make_train",
    "params_from_state_dict",
]

N_ACTIONS = 2
ADAM_EPS = 1e-8
"""torch.optim.Adam's default epsilon: DQNPolicy passes no optimizer_kwargs (common/policies.py)."""
HUBER_BETA = 1.0
"""F.smooth_l1_loss's default beta: quadratic below 1, linear above."""


@dataclass(frozen=True)
class DQNConfig(DQNSettings):
    """DQNSettings (the settings the SB3 backend trains with, and their checks) and the knobs
    of SB3 2.2's DQN that the project leaves at SB3's defaults; `from_settings` reads them
    from a DQNSettings or any object or mapping with these names."""

    tau: float = 1.0
    """Soft update coefficient of the target network (1: a copy every target_update_interval steps)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        probability(self, "tau")

    @classmethod
    def from_settings(cls, settings: Any) -> DQNConfig:
        return cls(**jax_arrays.settings_values(cls, settings, ("net_arch",)))

    def program_settings(self) -> DQNConfig:
        """These settings with every value `DQNHyper` carries set to its default: what the
        compiled programs are built from (the shapes, the switches), so that settings that
        differ in those values alone share one program (`compiled_programs`)."""
        return dataclasses.replace(self, **{name: getattr(DQNConfig, name) for name in DQN_RUNTIME_SETTINGS})


DQN_RUNTIME_SETTINGS = (
    "learning_rate",
    "gamma",
    "max_grad_norm",
    "learning_starts",
    "target_update_interval",
    "exploration_fraction",
    "exploration_initial_eps",
    "exploration_final_eps",
)
"""The settings the compiled programs take as arguments (`DQNHyper`): every one that changes
no array's shape, except tau (a constant: 1, a copy, unless set)."""


class DQNHyper(NamedTuple):
    """DQN's settings that change no shape, as scalars the compiled programs take as
    arguments, so a training of other values but the same shapes runs the same program. Each
    is what the program held as a constant when it was built from the settings: learning_rate,
    gamma, max_grad_norm float32; learning_starts, target_update_interval int32; the
    exploration schedule of the budget (`exploration_rate`): eps_start and eps_end float32,
    last_linear the last step it interpolates at (int32), and eps_slope the float32 slope XLA
    folded the constants of `start + progress * (end - start) / fraction` into, progress
    being steps / budget: ((1 / budget) * (end - start)) * (1 / fraction), each product and
    quotient rounded to float32, so the schedule has the same bits either way."""

    learning_rate: jax.Array
    gamma: jax.Array
    max_grad_norm: jax.Array
    learning_starts: jax.Array
    target_update_interval: jax.Array
    eps_start: jax.Array
    eps_end: jax.Array
    eps_slope: jax.Array
    last_linear: jax.Array

    @classmethod
    def of(cls, config: DQNSettings, budget: int) -> DQNHyper:
        start, end, fraction = config.exploration_initial_eps, config.exploration_final_eps, config.exploration_fraction
        f32 = np.float32
        inverse_fraction = f32(1) / f32(max(fraction, np.finfo(np.float32).tiny))
        slope = (f32(1) / f32(budget) * f32(end - start)) * inverse_fraction
        return cls(
            learning_rate=jnp.float32(config.learning_rate),
            gamma=jnp.float32(config.gamma),
            max_grad_norm=jnp.float32(config.max_grad_norm),
            learning_starts=jnp.int32(config.learning_starts),
            target_update_interval=jnp.int32(config.target_update_interval),
            eps_start=jnp.float32(start),
            eps_end=jnp.float32(end),
            eps_slope=jnp.float32(slope),
            last_linear=jnp.int32(last_linear_step(budget, fraction)),
        )


def last_linear_step(budget: int, fraction: float) -> int:
    """The last step count at which get_linear_fn still interpolates, computed with SB3's
    float64 arithmetic ((1 - progress_remaining) > end_fraction gives the final rate), so
    that the compiled schedule switches to the final rate on the same step."""

    def interpolates(steps: int) -> bool:
        return not (1 - (1.0 - float(steps) / float(budget))) > fraction

    steps = int(fraction * budget)
    while steps > 0 and not interpolates(steps):
        steps -= 1
    while interpolates(steps + 1):
        steps += 1
    return steps


def exploration_rate(timesteps, budget: int, config: DQNSettings) -> jax.Array:
    """Epsilon of the action taken with `timesteps` env steps done (float32, any shape):
    SB3's exploration_rate then, get_linear_fn(initial, final, fraction) of the progress
    remaining 1 - timesteps / budget, and 0 before the first step (`epsilon` of `DQNHyper`)."""
    return epsilon(timesteps, DQNHyper.of(config, budget))


def epsilon(timesteps, hyper: DQNHyper) -> jax.Array:
    """`exploration_rate` of the schedule `hyper` holds: start + timesteps * slope while it
    interpolates (where it does, the fraction is above 0: the schedule is read after a step)."""
    timesteps = jnp.asarray(timesteps)
    linear = timesteps.astype(jnp.float32) * hyper.eps_slope + hyper.eps_start
    rate = jnp.where(timesteps > hyper.last_linear, hyper.eps_end, linear)
    return jnp.where(timesteps == 0, 0.0, rate).astype(jnp.float32)


# The Q-network: a plain function over a list of layers (kernels are (in, out), torch's weight transposed).


def init_params(key: jax.Array, net_arch: Sequence[int]) -> list[dict]:
    """A fresh Q-network initialised as torch's nn.Linear is: weights and biases uniform in
    +-1/sqrt(fan_in)."""
    sizes = [OBS_SIZE, *net_arch, N_ACTIONS]
    keys = jax.random.split(key, 2 * (len(sizes) - 1))
    layers = []
    for i, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        bound = 1.0 / math.sqrt(n_in)
        kernel = jax.random.uniform(keys[2 * i], (n_in, n_out), jnp.float32, -bound, bound)
        bias = jax.random.uniform(keys[2 * i + 1], (n_out,), jnp.float32, -bound, bound)
        layers.append({"kernel": kernel, "bias": bias})
    return layers


def q_values(params: list[dict], obs: jax.Array) -> jax.Array:
    """Q-values (..., 2) of observations (..., 33)."""
    x = obs
    for layer in params[:-1]:
        x = jax.nn.relu(x @ layer["kernel"] + layer["bias"])
    return x @ params[-1]["kernel"] + params[-1]["bias"]


def act(params: list[dict], obs: jax.Array) -> jax.Array:
    """The greedy action (SB3's predict(deterministic=True)): the argmax of the Q-values,
    the first on a tie as torch's argmax."""
    return jnp.argmax(q_values(params, obs), axis=-1).astype(jnp.int32)


def params_from_state_dict(
    state_dict: Mapping[str, Any], net_arch: Sequence[int], prefix: str = "q_net.q_net"
) -> list[dict]:
    """JAX parameters from the torch state dict of an SB3 DQNPolicy (`prefix` "q_net.q_net",
    or "q_net_target.q_net" for its target network). ValueError naming the first key that
    is missing or has another shape than net_arch gives."""
    sizes = [OBS_SIZE, *net_arch, N_ACTIONS]

    def array(key: str, shape: tuple[int, ...]) -> np.ndarray:
        return jax_arrays.state_dict_array(state_dict, key, shape, "a DQN policy")

    # nn.Sequential(Linear, ReLU, Linear, ReLU, ..., Linear): the linear layers are at even indices.
    return [
        {
            "kernel": jnp.asarray(array(f"{prefix}.{2 * i}.weight", (n_out, n_in)).T),
            "bias": jnp.asarray(array(f"{prefix}.{2 * i}.bias", (n_out,))),
        }
        for i, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:], strict=True))
    ]


# The replay buffer: one float32 row per transition, so that a sample is one gather of
# contiguous memory (a buffer of a million transitions is far larger than the caches).

OBS_COLUMNS = slice(0, OBS_SIZE)
NEXT_OBS_COLUMNS = slice(OBS_SIZE, 2 * OBS_SIZE)
ACTION_COLUMN = 2 * OBS_SIZE
REWARD_COLUMN = ACTION_COLUMN + 1
TERMINAL_COLUMN = REWARD_COLUMN + 1
ROW_SIZE = TERMINAL_COLUMN + 1
"""A row: obs (33), next_obs (33), action, reward, terminal (0 or 1, exact in float32)."""


class Batch(NamedTuple):
    """Transitions (B of them): SB3's ReplayBufferSamples. obs, next_obs (B, 33) float32,
    action (B,) int32, reward (B,) float32, terminal (B,) bool: what a sample's `dones` are
    (done and not a time-limit truncation), so the target does not bootstrap."""

    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    next_obs: jax.Array
    terminal: jax.Array

    @classmethod
    def from_rows(cls, rows: jax.Array) -> Batch:
        return cls(
            obs=rows[..., OBS_COLUMNS],
            action=rows[..., ACTION_COLUMN].astype(jnp.int32),
            reward=rows[..., REWARD_COLUMN],
            next_obs=rows[..., NEXT_OBS_COLUMNS],
            terminal=rows[..., TERMINAL_COLUMN] > 0.5,
        )

    def rows(self) -> jax.Array:
        """The transitions as buffer rows (..., ROW_SIZE) float32."""
        scalars = jnp.stack([jnp.asarray(c, jnp.float32) for c in (self.action, self.reward, self.terminal)], axis=-1)
        observations = [jnp.asarray(self.obs, jnp.float32), jnp.asarray(self.next_obs, jnp.float32)]
        return jnp.concatenate([*observations, scalars], axis=-1)


class ReplayBuffer(NamedTuple):
    """SB3's ReplayBuffer for one environment, of capacity C: rows (C, ROW_SIZE) float32,
    one transition each (`transitions()` reads them as a Batch); pos: where the next
    transition goes (int32); full: whether every row holds a transition."""

    rows: jax.Array
    pos: jax.Array
    full: jax.Array

    @property
    def capacity(self) -> int:
        return self.rows.shape[0]

    def transitions(self) -> Batch:
        """Every row as a transition (C of them, stored or not)."""
        return Batch.from_rows(self.rows)


def empty_buffer(capacity: int) -> ReplayBuffer:
    return ReplayBuffer(
        rows=jnp.zeros((capacity, ROW_SIZE), jnp.float32),
        pos=jnp.zeros((), jnp.int32),
        full=jnp.zeros((), jnp.bool_),
    )


def buffer_add(buffer: ReplayBuffer, row: jax.Array) -> ReplayBuffer:
    """ReplayBuffer.add: the transition's row at pos, then pos moves on, back to 0 (and full) at the end."""
    next_pos = buffer.pos + 1
    wrapped = next_pos == buffer.capacity
    return ReplayBuffer(
        rows=lax.dynamic_update_slice_in_dim(buffer.rows, row[None, :], buffer.pos, axis=0),
        pos=jnp.where(wrapped, 0, next_pos).astype(jnp.int32),
        full=buffer.full | wrapped,
    )


def stored_transitions(buffer: ReplayBuffer) -> jax.Array:
    """Transitions a sample draws from: the capacity once full, else pos."""
    return jnp.where(buffer.full, buffer.capacity, buffer.pos)


def uniform_below(words: jax.Array, upper) -> jax.Array:
    """Integers int32 in [0, upper) from random uint32 words: each word modulo upper, so the
    probabilities of two integers differ by at most one part in 2**32 / upper (4,295 for a
    million stored transitions), the bias jax.random.randint has for ranges above 2**16."""
    return (words % jnp.maximum(jnp.asarray(upper), 1).astype(jnp.uint32)).astype(jnp.int32)


def unit_floats(words: jax.Array) -> jax.Array:
    """Floats (...) uniform in [0, 1) from random uint32 words, as jax.random.uniform makes them."""
    mantissas = lax.shift_right_logical(words, jnp.uint32(9)) | jnp.uint32(0x3F800000)
    return lax.bitcast_convert_type(mantissas, jnp.float32) - 1.0


def buffer_sample(buffer: ReplayBuffer, words: jax.Array) -> Batch:
    """A batch of transitions drawn uniformly with replacement among those stored, one for
    each random uint32 word (B,) (BaseBuffer.sample's np.random.randint(0, upper_bound))."""
    return Batch.from_rows(buffer.rows[uniform_below(words, stored_transitions(buffer))])


def preload_buffer(
    buffer: ReplayBuffer, demonstrations: Transitions, horizon_as_termination: bool = False
) -> ReplayBuffer:
    """The buffer after every demonstration transition is added in order, as sb3/dqn_ppo.py's
    `preload_replay_buffer` adds them (each counts towards the capacity; with more than the
    capacity, the last ones stay, in circular order). A truncated step bootstraps unless
    `horizon_as_termination`."""
    n = len(demonstrations)
    if n == 0:
        return buffer
    capacity = buffer.capacity
    truncated = np.asarray(demonstrations.truncated, bool)
    done = np.asarray(demonstrations.terminated, bool) | truncated
    timeout = truncated & (not horizon_as_termination)
    kept = np.arange(max(n - capacity, 0), n)
    transitions = Batch(
        obs=np.asarray(demonstrations.obs, np.float32)[kept],
        action=np.asarray(demonstrations.action, np.int32)[kept],
        reward=np.asarray(demonstrations.reward, np.float32)[kept],
        next_obs=np.asarray(demonstrations.next_obs, np.float32)[kept],
        terminal=(done & ~timeout)[kept],
    )
    positions = jnp.asarray((int(buffer.pos) + kept) % capacity)
    end = int(buffer.pos) + n
    return ReplayBuffer(
        rows=buffer.rows.at[positions].set(transitions.rows()),
        pos=jnp.int32(end % capacity),
        full=jnp.bool_(bool(buffer.full) or end >= capacity),
    )


# The loss and one gradient step.


def td_target(target_params: list[dict], batch: Batch, gamma: float) -> jax.Array:
    """r + (1 - done) gamma max_a' Q_target(s', a'), (B,), as DQN.train computes it."""
    next_q = q_values(target_params, batch.next_obs).max(axis=-1)
    return batch.reward + (1.0 - batch.terminal.astype(jnp.float32)) * gamma * next_q


def smooth_l1(difference: jax.Array) -> jax.Array:
    """F.smooth_l1_loss's elementwise term with beta 1."""
    size = jnp.abs(difference)
    return jnp.where(size < HUBER_BETA, 0.5 * difference**2 / HUBER_BETA, size - 0.5 * HUBER_BETA)


def dqn_loss(params: list[dict], target_params: list[dict], batch: Batch, gamma: float) -> tuple[jax.Array, jax.Array]:
    """DQN.train's loss on one batch, and the mean Q(s, a) of the batch."""
    target = lax.stop_gradient(td_target(target_params, batch, gamma))
    current = jnp.take_along_axis(q_values(params, batch.obs), batch.action[:, None], axis=1)[:, 0]
    return smooth_l1(current - target).mean(), lax.stop_gradient(current.mean())


def _optimizer(config: DQNConfig, hyper: DQNHyper | None = None) -> optax.GradientTransformation:
    """Adam of `hyper`'s learning rate (default config's; its state does not depend on it)."""
    learning_rate = config.learning_rate if hyper is None else hyper.learning_rate
    return optax.adam(learning_rate, b1=0.9, b2=0.999, eps=ADAM_EPS)


def init_optimizer(params: list[dict], config: DQNConfig):
    """Adam's state for the network: its moments, one array per parameter."""
    return _optimizer(config).init(params)


def gradient_step(
    params: list[dict],
    opt_state,
    target_params: list[dict],
    batch: Batch,
    config: DQNConfig,
    hyper: DQNHyper | None = None,
):
    """One step of DQN.train's loop: the loss's gradients, clipped, then Adam, with `hyper`'s
    learning rate, gamma and gradient clip (default config's).
    Returns (params, opt_state, loss, mean Q(s, a))."""
    gamma = config.gamma if hyper is None else hyper.gamma
    max_grad_norm = config.max_grad_norm if hyper is None else hyper.max_grad_norm
    (loss, q_mean), grads = jax.value_and_grad(dqn_loss, has_aux=True)(params, target_params, batch, gamma)
    # Leaf by leaf, as torch's clip_grad_norm_ and Adam go over the parameters. Not one flat
    # vector: XLA CPU emits the concatenate of the gradients, fused with what makes them, as
    # a loop of about 0.3 us an element in some programs (a [256, 256] Q-network trained 140
    # env steps a second; benchmarks/bench_dqn_round.py).
    grads = jax_arrays.clip_by_global_norm_like_torch(grads, max_grad_norm)
    updates, opt_state = _optimizer(config, hyper).update(grads, opt_state)
    return optax.apply_updates(params, updates), opt_state, loss, q_mean


def polyak_update(target_params: list[dict], params: list[dict], tau: float) -> list[dict]:
    """common/utils.py polyak_update: target * (1 - tau), then + tau * online."""
    return jax.tree.map(lambda target, online: target * (1 - tau) + tau * online, target_params, params)


# The training state.


class TrainState(NamedTuple):
    """Everything a training carries from one round to the next (a pytree of arrays).

    params, target_params, opt_state: the Q-network, its target and Adam's moments; buffer:
    the replay buffer; env_state, obs: the plant and the observation the next round starts
    from (episodes run on across rounds, as in SB3); episode_return: reward so far in the
    current training episode (float32, for metrics); key: the raw uint32 PRNG key the next
    round draws from; timesteps: env steps done (SB3's num_timesteps, and its _n_calls with
    one environment); rounds: collection rounds done; gradient_steps: gradient steps done
    (SB3's _n_updates); all int32.
    """

    params: list
    target_params: list
    opt_state: Any
    buffer: ReplayBuffer
    env_state: jax_plant.EnvState
    obs: jax.Array
    episode_return: jax.Array
    key: jax.Array
    timesteps: jax.Array
    rounds: jax.Array
    gradient_steps: jax.Array


# What train_chunk sums over its rounds: the loss and mean Q(s, a) of each gradient step
# (divide by `gradient_steps` for means), the gradient steps taken, the target updates
# (one per multiple of target_update_interval passed), the actions drawn at random
# (warm-up and epsilon), the training episodes finished and the sum of their returns.
METRIC_NAMES = (
    "loss",
    "q_value",
    "gradient_steps",
    "target_updates",
    "random_actions",
    "episodes",
    "episode_return_sum",
)


class RoundDraws(NamedTuple):
    """The random numbers of one round (T = train_freq steps, G gradient steps of B samples):
    next_key (2,) uint32, the key of the next round; coins (T,) float32 in [0, 1), an action
    is random when its coin is below epsilon; random_actions (T,) int32, uniform in {0, 1};
    reset_keys (T, 2) uint32, the scenario draw of a reset after the step; index_words
    (G, B) uint32, the replay rows of each gradient step (`buffer_sample`)."""

    next_key: jax.Array
    coins: jax.Array
    random_actions: jax.Array
    reset_keys: jax.Array
    index_words: jax.Array


def round_draws(key: jax.Array, train_freq: int, gradient_steps: int, batch_size: int) -> RoundDraws:
    """A round's random numbers from one threefry draw of `key` (on the CPU each draw is a loop
    of its own, so drawing them apart costs more than the plant's step)."""
    sizes = (2, train_freq, train_freq, 2 * train_freq, gradient_steps * batch_size)
    words = jax.random.bits(key, (sum(sizes),), jnp.uint32)
    next_key, coins, actions, resets, indices = jnp.split(words, np.cumsum(sizes)[:-1])
    return RoundDraws(
        next_key=next_key,
        coins=unit_floats(coins),
        random_actions=lax.shift_right_logical(actions, jnp.uint32(31)).astype(jnp.int32),
        reset_keys=resets.reshape(train_freq, 2),
        index_words=indices.reshape(gradient_steps, batch_size),
    )


class JaxQAgent(JaxAgent):
    """A JAX Q-network as an agent: the greedy action."""

    name = "jax_dqn"
    label = "JAX DQN agent"
    network = "q_network"
    parameters = "DQN Q-network"
    act = staticmethod(jax.jit(act))
    scores = staticmethod(jax.jit(q_values))

    @classmethod
    def template(cls, meta: Mapping[str, Any]) -> list[dict]:
        return init_params(jax.random.PRNGKey(0), meta["net_arch"])


@dataclass(frozen=True)
class JaxDQN(CompiledLearner):
    """A compiled DQN for one plant, seed pools and settings (see `make_train`); its unit of
    training is a collection round.

    init_state(seed, demonstrations=None, params=None) -> TrainState; train_chunk(state,
    n_rounds, donate=False) -> (state, metrics): n_rounds rounds, each train_freq env steps
    and, past learning_starts, gradient_steps gradient steps; metrics are sums over the
    chunk (METRIC_NAMES). evaluate(params) -> (actions (E, T) int32, rewards (E, T) float32)
    of the greedy policy, one episode per eval seed from a reset. units: the budget's rounds.
    """

    config: DQNConfig
    _chunk_donating: Any

    algorithm = "DQN"
    agent_class = JaxQAgent

    @property
    def steps_per_unit(self) -> int:
        return self.config.train_freq

    def units_done(self, state: TrainState) -> int:
        return int(state.rounds)

    def network_metadata(self) -> dict:
        return {"network": self.agent_class.network, "net_arch": list(self.config.net_arch)}

    def init_state(
        self, seed: int, demonstrations: Transitions | None = None, params: list[dict] | None = None
    ) -> TrainState:
        """The state before the first round: a Q-network from `seed` (or `params`) and its
        copy as the target, a fresh Adam, an empty replay buffer of buffer_size transitions
        (holding `demonstrations` first, for dqnrb), a reset plant on a scenario drawn from
        the train seeds."""
        state = self._init(jax.random.PRNGKey(int(seed)), self.train_params)
        if params is not None:
            state = state._replace(
                params=params,
                target_params=jax.tree.map(jnp.array, params),
                opt_state=init_optimizer(params, self.config),
            )
        if demonstrations is not None:
            state = state._replace(
                buffer=preload_buffer(state.buffer, demonstrations, self.config.horizon_as_termination)
            )
        return state

    def train_chunk(self, state: TrainState, n_rounds: int, donate: bool = False) -> tuple[TrainState, dict]:
        """n_rounds rounds from `state`. donate=True writes into `state`'s replay buffer in
        place, which is then unusable (the rest of `state` stays valid); otherwise every call
        copies the buffer (276 MB for a million transitions, a tenth of a second or more), which
        matters when a training evaluates between chunks. Both compute the same bits."""
        n_rounds = jnp.int32(n_rounds)
        if donate:
            return self._chunk_donating(state.buffer, state._replace(buffer=None), n_rounds, self.train_params)
        return self._chunk(state, n_rounds, self.train_params)

    def train_units(self, state: TrainState, n_rounds: int) -> tuple[TrainState, dict]:
        """n_rounds rounds writing into `state`'s replay buffer in place: a copy per chunk would
        cost a tenth of a second or more for a million transitions."""
        return self.train_chunk(state, n_rounds, donate=True)


def make_train(
    settings: Any,
    train_seeds: Sequence[int],
    eval_seeds: Sequence[int],
    budget: int,
    plant: PlantParams | None = None,
    horizon: int = jax_plant.HORIZON,
) -> JaxDQN:
    """Compiled DQN (SB3 2.2's semantics) on SortingPlantJax: episodes draw their scenario
    from `train_seeds`; evaluation plays one episode on each of `eval_seeds`; `budget` env
    steps give `jax_arrays.total_units(budget, train_freq)` rounds and set the exploration schedule.
    `settings`: a DQNSettings (or any object or mapping with its field names, and optionally
    tau and max_grad_norm); its horizon_as_termination decides the episode end.

    The program is the functions below, in the order a training runs them: `init_train_state`,
    then per round `collect_round` and `learn_from_buffer` (`dqn_round`), rounds looped by
    `train_rounds`; each takes the config (and the environment where it needs it) explicitly, and
    those that train the settings that change no shape and the budget's exploration schedule
    (`DQNHyper`) as arguments: the programs are built from the shapes and switches alone
    (`compiled_programs`), so settings that differ only in those values share them."""
    config = DQNConfig.from_settings(settings)
    budget = int(budget)
    if budget < 1:
        raise ValueError(f"budget must be at least 1 env step, got {budget}")
    hat = config.horizon_as_termination
    env = SortingPlantJax(list(train_seeds), plant, horizon, hat)
    eval_params = jax_plant.make_env_params(list(eval_seeds), plant, horizon, hat)
    programs = compiled_programs(config, horizon)
    hyper = DQNHyper.of(config, budget)
    return JaxDQN(
        config=config,
        train_params=env.default_params,
        eval_params=eval_params,
        eval_seeds=tuple(int(s) for s in eval_seeds),
        budget=budget,
        _init=programs.init,
        _chunk=functools.partial(programs.chunk, hyper),
        _chunk_donating=functools.partial(programs.chunk_donating, hyper),
        _evaluate=programs.evaluate,
    )


class Programs(NamedTuple):
    """DQN's jitted programs for one `DQNConfig.program_settings` and horizon; those that
    train take the settings that change no shape (`DQNHyper`) as their first argument."""

    init: Any
    chunk: Any
    chunk_donating: Any
    evaluate: Any


def compiled_programs(config: DQNConfig, horizon: int = jax_plant.HORIZON) -> Programs:
    """The jitted programs of settings `config` (shared, in this process, by every settings of
    its shapes and switches and by every budget, so a second training of other values compiles
    nothing)."""
    return _programs(config.program_settings(), int(horizon))


@functools.lru_cache(maxsize=16)
def _programs(config: DQNConfig, horizon: int) -> Programs:
    # The environment only steps and resets the EnvParams a program is passed (the plant and
    # the seed pool are arguments), so any instance serves every plant and seed pool.
    env = SortingPlantJax([0], None, horizon)
    chunk = functools.partial(train_rounds, config, env)

    def chunk_donating(hyper, buffer, state, n_rounds, env_params):
        return chunk(hyper, state._replace(buffer=buffer), n_rounds, env_params)

    return Programs(
        init=jax.jit(functools.partial(init_train_state, config, env)),
        chunk=jax.jit(chunk),
        # Only the buffer is donated: it is the one array worth not copying, and the caller
        # keeps the rest of its state (networks to evaluate, counters).
        chunk_donating=jax.jit(chunk_donating, donate_argnums=1),
        evaluate=jax.jit(functools.partial(jax_arrays.play_deterministic, act, horizon)),
    )


def init_train_state(
    config: DQNConfig, env: SortingPlantJax, key: jax.Array, env_params: jax_plant.EnvParams
) -> TrainState:
    """The state before the first round: a Q-network and the run's key from `key`, its copy as
    the target, a fresh Adam, an empty replay buffer, a reset plant."""
    params_key, reset_key, run_key = jax.random.split(key, 3)
    params = init_params(params_key, config.net_arch)
    obs, env_state = env.reset_env(reset_key, env_params)
    zero = jnp.zeros((), jnp.int32)
    return TrainState(
        params=params,
        target_params=jax.tree.map(jnp.copy, params),
        opt_state=init_optimizer(params, config),
        buffer=empty_buffer(config.buffer_size),
        env_state=env_state,
        obs=obs,
        episode_return=jnp.zeros((), jnp.float32),
        key=run_key,
        timesteps=zero,
        rounds=zero,
        gradient_steps=zero,
    )


def collect_round(
    config: DQNConfig,
    env: SortingPlantJax,
    hyper: DQNHyper,
    state: TrainState,
    draws: RoundDraws,
    env_params: jax_plant.EnvParams,
):
    """train_freq steps of the exploration policy into the buffer (collect_rollouts): (state
    after them, their statistics)."""
    params = state.params
    steps_done = state.timesteps + jnp.arange(config.train_freq, dtype=jnp.int32)
    explore = (steps_done < hyper.learning_starts) | (draws.coins < epsilon(steps_done, hyper))

    def env_step(carry, inputs):
        env_state, obs, episode_return, buffer = carry
        explores, random_action, reset_key = inputs
        action = jnp.where(explores, random_action, act(params, obs))
        next_obs, next_state, reward, done, info = env.step_env(reset_key, env_state, action, env_params)
        # next_obs is the observation the step ended in (SB3's terminal_observation on a done step).
        buffer = buffer_add(buffer, Batch(obs, action, reward, next_obs, info["terminated"]).rows())
        episode_return = episode_return + reward
        # A finished episode starts again on a scenario drawn from the pool (the VecEnv's auto-reset).
        obs, env_state = lax.cond(done, lambda: env.reset_env(reset_key, env_params), lambda: (next_obs, next_state))
        carry = (env_state, obs, jnp.where(done, 0.0, episode_return), buffer)
        return carry, (done, jnp.where(done, episode_return, 0.0))

    carry = (state.env_state, state.obs, state.episode_return, state.buffer)
    (env_state, obs, episode_return, buffer), (dones, returns) = lax.scan(
        env_step, carry, (explore, draws.random_actions, draws.reset_keys)
    )
    stats = {
        "random_actions": explore.sum().astype(jnp.float32),
        "episodes": dones.sum().astype(jnp.float32),
        "episode_return_sum": returns.sum(),
    }
    state = state._replace(
        env_state=env_state,
        obs=obs,
        episode_return=episode_return,
        buffer=buffer,
        timesteps=state.timesteps + config.train_freq,
    )
    return state, stats


def learn_from_buffer(config: DQNConfig, hyper: DQNHyper, state: TrainState, index_words: jax.Array):
    """gradient_steps steps on batches sampled from the buffer (DQN.train): (params,
    opt_state, sum of the losses, sum of the mean Q(s, a))."""

    def one_step(carry, words):
        params, opt_state = carry
        batch = buffer_sample(state.buffer, words)
        params, opt_state, loss, q_mean = gradient_step(params, opt_state, state.target_params, batch, config, hyper)
        return (params, opt_state), (loss, q_mean)

    (params, opt_state), (losses, q_means) = lax.scan(one_step, (state.params, state.opt_state), index_words)
    return params, opt_state, losses.sum(), q_means.sum()


def skip_learning(state: TrainState, index_words: jax.Array):
    """What `learn_from_buffer` returns before learning starts: the networks unchanged, no losses."""
    return state.params, state.opt_state, jnp.zeros((), jnp.float32), jnp.zeros((), jnp.float32)


def dqn_round(
    config: DQNConfig, env: SortingPlantJax, hyper: DQNHyper, state: TrainState, env_params: jax_plant.EnvParams
):
    """One round: train_freq steps collected, the target updates they pass, then (past
    learning_starts) gradient_steps gradient steps; (state, its statistics)."""
    interval = hyper.target_update_interval  # max(target_update_interval // n_envs, 1), one env
    draws = round_draws(state.key, config.train_freq, config.gradient_steps, config.batch_size)
    start = state.timesteps
    state, stats = collect_round(config, env, hyper, state, draws, env_params)
    # _on_step's target updates at the multiples of the interval this round passed.
    copies = state.timesteps // interval - start // interval
    target_params = lax.fori_loop(
        0, copies, lambda _, target: polyak_update(target, state.params, config.tau), state.target_params
    )
    state = state._replace(target_params=target_params)
    training = state.timesteps > hyper.learning_starts
    learn = functools.partial(learn_from_buffer, config, hyper)
    params, opt_state, loss_sum, q_sum = lax.cond(training, learn, skip_learning, state, draws.index_words)
    steps_taken = jnp.where(training, config.gradient_steps, 0).astype(jnp.int32)
    stats |= {
        "loss": loss_sum,
        "q_value": q_sum,
        "gradient_steps": steps_taken.astype(jnp.float32),
        "target_updates": copies.astype(jnp.float32),
    }
    state = state._replace(
        params=params,
        opt_state=opt_state,
        key=draws.next_key,
        rounds=state.rounds + 1,
        gradient_steps=state.gradient_steps + steps_taken,
    )
    return state, stats


def train_rounds(
    config: DQNConfig,
    env: SortingPlantJax,
    hyper: DQNHyper,
    state: TrainState,
    n_rounds: jax.Array,
    env_params: jax_plant.EnvParams,
):
    """`n_rounds` rounds from `state` (a traced count: one program for any): (state, the
    METRIC_NAMES summed over them)."""
    return jax_arrays.sum_over_units(
        lambda state: dqn_round(config, env, hyper, state, env_params), METRIC_NAMES, state, n_rounds
    )
