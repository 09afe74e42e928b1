"""The core agrees bit for bit with the spec's step written literally (tests/spec_reference.py).

Both views of the core are compared: the batched `envs.simulate` (observations, rewards,
returns, the trace's containers, presses and press events) and `SortingPlant-v0` (observations,
rewards, truncation, purities, reward terms, container volumes, presses, bales and the bale log).
Floats are equal when their bytes are: -0.0 is not 0.0 and no tolerance is allowed.

The tests of the batched view run against both implementations of the step (`implementation`):
the numba core and its JAX twin (envs.jax_plant), whose rewards are float32, so they are
compared with the float32 of the reference's; it keeps no bale log. The lockstep view
(envs.lockstep, one plant per seed stepped together, what evaluation plays on) is compared
on observations and rewards.
"""

import gymnasium as gym
import numpy as np
import pytest
from spec_reference import CONTAINERS, HORIZON, MISTAKES, ReferencePlant, observation_bounds, rule_based_mode

import envs
from envs.core import FALSE, PRESS_AMOUNT, PRESS_MATERIAL, PREVIOUS_MODE, RESIDUE, TIMER, TRUE
from workloads.baselines import RuleBasedPolicy

SEEDS = range(40)
RANDOM_SEQUENCES_PER_SEED = 3
DEFAULT_PARAMS = envs.PlantParams()
OTHER_PARAMS = {
    "noiseless": envs.PlantParams(sorting_noise=0.0),
    "noisy_small_bales_short_press": envs.PlantParams(sorting_noise=0.3, bale_size=150, press_time=3),
    "large_bales_long_press_other_thresholds": envs.PlantParams(
        bale_size=300, press_time=15, thresholds=(0.9, 0.6, 0.8, 0.5)
    ),
    "odd_bale_size_one_step_press": envs.PlantParams(sorting_noise=0.1, bale_size=201, press_time=1),
}
SEEDS_FOR_OTHER_PARAMS = range(100, 108)
IMPLEMENTATIONS = ("core", "jax")
NOT_IN_JAX_PLANT = ("bale_remainder_always_joins",)
"""Planted mistakes the JAX plant cannot show: it keeps no bale log (the core's envs.bales does)."""
NOT_IN_LOCKSTEP = NOT_IN_JAX_PLANT
"""Planted mistakes the lockstep view cannot show: it reports observations and rewards, no bale log."""
# JAX compiles a rollout per shape: pools and plants are padded to these multiples.
JAX_POOL_MULTIPLE = 64
JAX_PLANTS_MULTIPLE = 128


def reference_plant(params: envs.PlantParams, mistakes=()) -> ReferencePlant:
    return ReferencePlant(
        sorting_noise=params.sorting_noise,
        bale_size=params.bale_size,
        press_time=params.press_time,
        thresholds=params.thresholds,
        mistakes=mistakes,
    )


def random_sequences(scenario_seed: int, count: int) -> np.ndarray:
    return np.random.default_rng([17, scenario_seed]).integers(0, 2, (count, HORIZON))


def rule_based_sequence(scenario_seed: int, params: envs.PlantParams) -> list[int]:
    """The rule-based policy's modes, chosen on the reference's own observations."""
    plant = reference_plant(params)
    observation, _ = plant.reset(scenario_seed)
    modes = []
    for _ in range(HORIZON):
        modes.append(rule_based_mode(observation))
        observation = plant.step(modes[-1])["observation"]
    return modes


def exactly_equal(a, b) -> bool:
    """Equal values, floats compared by the bytes of their float64 (exact, sign of zero included)."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(exactly_equal(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(exactly_equal(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, (float, np.floating)) or isinstance(b, (float, np.floating)):
        return np.float64(a).tobytes() == np.float64(b).tobytes()
    return a == b


def first_difference(where: str, reference: dict, core: dict, implementation: str = "the core") -> str | None:
    """Where the core's values first differ from the reference's, for every field the core has."""
    for field, core_value in core.items():
        reference_value = reference[field]
        if exactly_equal(reference_value, core_value):
            continue
        if (
            isinstance(core_value, list)
            and isinstance(reference_value, list)
            and len(core_value) == len(reference_value)
        ):
            i = next(i for i in range(len(core_value)) if not exactly_equal(reference_value[i], core_value[i]))
            field, core_value, reference_value = f"{field}[{i}]", core_value[i], reference_value[i]
        return f"{where}: {field} is {core_value!r} in {implementation}, {reference_value!r} in the reference"
    return None


def simulate_view(rollout: envs.Rollout, n: int, t: int) -> dict:
    """Step t of plant n of a rollout, in the reference's vocabulary."""
    state = rollout.trace.states[n, t]
    events = rollout.trace.events[n, t]
    finished = [
        (press, CONTAINERS[int(events[press, 0])], int(events[press, 1]), float(events[press, 2]))
        for press in range(2)
        if events[press, 0] != -1
    ]
    started = None if events[2, 0] == -1 else (CONTAINERS[int(events[2, 0])], int(events[2, 1]), int(events[2, 2]))
    return {
        "observation": rollout.observations[n, t + 1].tolist(),
        "reward": rollout.rewards[n, t],
        "true": state[TRUE : TRUE + 4].tolist(),
        "false": state[FALSE : FALSE + 4].tolist(),
        "E": int(state[RESIDUE]),
        "container_volumes": dict(zip(CONTAINERS, rollout.trace.containers[n, t].tolist(), strict=True)),
        "presses": [
            {
                "timer": int(state[TIMER + p]),
                "material": CONTAINERS[int(state[PRESS_MATERIAL + p])] if state[PRESS_MATERIAL + p] >= 0 else None,
                "amount": int(state[PRESS_AMOUNT + p]),
            }
            for p in range(2)
        ],
        "presses_finished": finished,
        "press_started": started,
        "sensor_mode": int(state[PREVIOUS_MODE]),
    }


def simulate_mismatch(scenario_seed: int, sequences, params: envs.PlantParams, mistakes=()) -> str | None:
    """The first difference between `envs.simulate` and the reference on these sequences, or None."""
    sequences = np.asarray(sequences)
    rollout = envs.simulate(scenario_seed, sequences, observations=True, trace=True, params=params)
    assert rollout.observations.dtype == np.float32
    for n, sequence in enumerate(sequences):
        where = f"simulate, scenario seed {scenario_seed}, {params}, sequence {n}"
        plant = reference_plant(params, mistakes)
        first_observation, _ = plant.reset(scenario_seed)
        problem = first_difference(
            f"{where}, after reset",
            {"observation": first_observation},
            {"observation": rollout.observations[n, 0].tolist()},
        )
        if problem:
            return problem
        total = 0.0
        for t, mode in enumerate(sequence):
            step = plant.step(int(mode))
            total += step["reward"]
            reference = step | {
                "presses": [{k: p[k] for k in ("timer", "material", "amount")} for p in step["presses"]]
            }
            problem = first_difference(f"{where}, step {t}", reference, simulate_view(rollout, n, t))
            if problem:
                return problem
        problem = first_difference(f"{where}, return", {"return": total}, {"return": rollout.returns[n]})
        if problem:
            return problem
    return None


def jax_view(trajectory: dict, press_time: int, n: int, t: int) -> dict:
    """Step t of plant n of a JAX rollout (its fields as NumPy arrays), in the reference's vocabulary."""
    state = trajectory["plants"][n, t]
    quality = trajectory["press_quality"][n, t] / 100
    if t > 0:
        before, quality_before = trajectory["plants"][n, t - 1], trajectory["press_quality"][n, t - 1] / 100
    else:
        before, quality_before = np.asarray(jax_plant_module().initial_env_state(0).plant), np.zeros(2)

    def container(column) -> str | None:
        return CONTAINERS[int(column)] if column >= 0 else None

    finished = [
        (p, container(before[PRESS_MATERIAL + p]), int(before[PRESS_AMOUNT + p]), float(quality_before[p]))
        for p in range(2)
        if before[TIMER + p] == 1
    ]
    started = [
        (container(state[PRESS_MATERIAL + p]), p, int(state[PRESS_AMOUNT + p]))
        for p in range(2)
        if state[TIMER + p] == press_time  # a running press's timer is below press_time
    ]
    true_units, false_units = state[TRUE : TRUE + 4].tolist(), state[FALSE : FALSE + 4].tolist()
    volumes = [x + y for x, y in zip(true_units, false_units, strict=True)]
    return {
        "observation": trajectory["observations"][n, t + 1].tolist(),
        "reward": float(trajectory["rewards"][n, t]),
        "true": true_units,
        "false": false_units,
        "E": int(state[RESIDUE]),
        "container_volumes": dict(zip(CONTAINERS, [*volumes, int(state[RESIDUE])], strict=True)),
        "presses": [
            {
                "timer": int(state[TIMER + p]),
                "material": container(state[PRESS_MATERIAL + p]),
                "amount": int(state[PRESS_AMOUNT + p]),
                "quality": float(quality[p]),
            }
            for p in range(2)
        ],
        "presses_finished": finished,
        "press_started": started[0] if started else None,
        "sensor_mode": int(state[PREVIOUS_MODE]),
        "terminated": bool(trajectory["terminated"][n, t]),
        "truncated": bool(trajectory["truncated"][n, t]),
    }


def jax_plant_module():
    """envs.jax_plant, imported only by the tests that run it (importing it starts JAX)."""
    from envs import jax_plant

    return jax_plant


def jax_mismatches(seeds, sequences_for, params: envs.PlantParams, mistakes=(), first_only=False) -> list[str]:
    """The first difference between the JAX plant and the reference on each seed's sequences
    (all of them in one compiled rollout); only the first one found if `first_only`."""
    import jax
    import jax.numpy as jnp

    jax_plant = jax_plant_module()
    seeds = list(seeds)
    sequences = [np.asarray(sequences_for(seed)) for seed in seeds]
    scenarios = np.concatenate([np.full(len(s), i) for i, s in enumerate(sequences)])
    actions = np.concatenate(sequences)
    pool = seeds + seeds[:1] * (-len(seeds) % JAX_POOL_MULTIPLE)
    padding = -len(actions) % JAX_PLANTS_MULTIPLE
    scenarios = np.concatenate([scenarios, np.zeros(padding, dtype=scenarios.dtype)])
    actions = np.concatenate([actions, np.zeros((padding, HORIZON), dtype=actions.dtype)])
    trajectory = jax_plant.rollout(
        jax_plant.make_env_params(pool, params), jnp.asarray(scenarios), jnp.asarray(actions)
    )
    trajectory = jax.tree.map(np.asarray, trajectory)._asdict()
    first_plant = np.cumsum([0, *(len(s) for s in sequences)])
    mismatches = []
    for i, (seed, seed_sequences) in enumerate(zip(seeds, sequences, strict=True)):
        for number, sequence in enumerate(seed_sequences):
            where = f"JAX plant, scenario seed {seed}, {params}, sequence {number}"
            plant_index = first_plant[i] + number
            problem = jax_sequence_mismatch(where, trajectory, plant_index, seed, sequence, params, mistakes)
            if problem:
                mismatches.append(problem)
                break
        if mismatches and first_only:
            break
    return mismatches


def jax_sequence_mismatch(where, trajectory, plant_index, seed, sequence, params, mistakes) -> str | None:
    """The first difference between plant `plant_index` of a JAX rollout and the reference."""
    plant = reference_plant(params, mistakes)
    first_observation, _ = plant.reset(seed)
    problem = first_difference(
        f"{where}, after reset",
        {"observation": first_observation},
        {"observation": trajectory["observations"][plant_index, 0].tolist()},
        "the JAX plant",
    )
    for t, mode in enumerate(sequence):
        if problem:
            return problem
        step = plant.step(int(mode))
        reference = step | {"reward": float(np.float32(step["reward"]))}
        view = jax_view(trajectory, params.press_time, plant_index, t)
        problem = first_difference(f"{where}, step {t}", reference, view, "the JAX plant")
    return problem


def env_view(env, observation, reward, terminated, truncated, info) -> dict:
    """One env.step's outcome, in the reference's vocabulary."""
    return {
        "observation": observation.tolist(),
        "reward": reward,
        "terminated": terminated,
        "truncated": truncated,
        "purities": info["purities"].tolist(),
        "reward_terms": info["reward_terms"].tolist(),
        "container_volumes": info["container_volumes"],
        "presses": list(info["presses"]),
        "bales": [vars(bale) for bale in info["bales"]],
        "bale_log": {material: [vars(bale) for bale in bales] for material, bales in env.unwrapped.bale_log.items()},
        "sensor_mode": info["sensor_mode"],
        "step": info["step"],
        "scenario_seed": info["scenario_seed"],
    }


def env_mismatch(scenario_seed: int, params: envs.PlantParams, sequence=None, mistakes=()) -> str | None:
    """The first difference between SortingPlant-v0 and the reference over one episode, or None.

    The modes are `sequence`, or when it is None the rule-based policy's: the env's chosen by
    `workloads.baselines.RuleBasedPolicy` on the env's observations, the reference's by the
    spec's rule on its own; the chosen modes are compared with the rest.
    """
    where = f"SortingPlant-v0, scenario seed {scenario_seed}, {params}"
    env = gym.make(envs.ENV_ID, params=params)
    rule = RuleBasedPolicy()
    plant = reference_plant(params, mistakes)
    observation, info = env.reset(seed=scenario_seed)
    reference_observation, reference_info = plant.reset(scenario_seed)
    problem = first_difference(
        f"{where}, after reset",
        reference_info | {"observation": reference_observation, "scenario_seed": scenario_seed},
        {
            "observation": observation.tolist(),
            "container_volumes": info["container_volumes"],
            "presses": list(info["presses"]),
            "scenario_seed": info["scenario_seed"],
        },
    )
    if problem:
        return problem
    for t in range(HORIZON):
        if sequence is None:
            reference_mode, mode = rule_based_mode(reference_observation), rule.predict(observation)[0]
        else:
            reference_mode = mode = int(sequence[t])
        step = plant.step(reference_mode)
        reference_observation = step["observation"]
        observation, reward, terminated, truncated, info = env.step(mode)
        bale_log = {material: [dict(bale) for bale in bales] for material, bales in plant.bale_log.items() if bales}
        reference = step | {"bale_log": bale_log, "step": t + 1, "scenario_seed": scenario_seed}
        core = env_view(env, observation, reward, terminated, truncated, info)
        problem = first_difference(f"{where}, step {t}", reference, core)
        if problem:
            return problem
    return None


def lockstep_mismatches(plants, params: envs.PlantParams, mistakes=()) -> list[str]:
    """The first difference between envs.lockstep and the reference for each plant, `plants`
    a list of (scenario seed, sequence): every plant on its own seed, all stepped together."""
    from envs.lockstep import SeedLockstep

    sequences = np.array([sequence for _, sequence in plants], dtype=np.int64)
    lockstep = SeedLockstep([seed for seed, _ in plants], sequences.shape[1], params)
    references = [reference_plant(params, mistakes) for _ in plants]
    observations = lockstep.observe()
    problems: dict[int, str] = {}
    for p, (seed, _) in enumerate(plants):
        where = f"lockstep, plant {p} on scenario seed {seed}, {params}, after reset"
        found = first_difference(
            where, {"observation": references[p].reset(seed)[0]}, {"observation": observations[p].tolist()}
        )
        if found:
            problems[p] = found
    for t in range(sequences.shape[1]):
        observations, rewards = lockstep.step(sequences[:, t])
        for p, (seed, sequence) in enumerate(plants):
            if p in problems:
                continue
            step = references[p].step(int(sequence[t]))
            where = f"lockstep, plant {p} on scenario seed {seed}, {params}, step {t}"
            view = {"observation": observations[p].tolist(), "reward": rewards[p]}
            found = first_difference(where, step, view, "the lockstep view")
            if found:
                problems[p] = found
    return list(problems.values())


def simulate_mismatches(seeds, sequences_for, params=DEFAULT_PARAMS, implementation="core") -> list[str]:
    if implementation == "jax":
        return jax_mismatches(seeds, sequences_for, params)
    found = (simulate_mismatch(seed, sequences_for(seed), params) for seed in seeds)
    return [problem for problem in found if problem]


@pytest.mark.parametrize("implementation", IMPLEMENTATIONS)
def test_simulate_matches_the_reference_on_random_sequences(implementation):
    mismatches = simulate_mismatches(
        SEEDS, lambda seed: random_sequences(seed, RANDOM_SEQUENCES_PER_SEED), implementation=implementation
    )
    assert not mismatches, "\n".join(mismatches[:5])


@pytest.mark.parametrize("implementation", IMPLEMENTATIONS)
def test_simulate_matches_the_reference_with_a_constant_sensor_mode(implementation):
    mismatches = simulate_mismatches(
        SEEDS, lambda seed: np.array([[0] * HORIZON, [1] * HORIZON]), implementation=implementation
    )
    assert not mismatches, "\n".join(mismatches[:5])


@pytest.mark.parametrize("implementation", IMPLEMENTATIONS)
def test_simulate_matches_the_reference_under_the_rule_based_policy(implementation):
    mismatches = simulate_mismatches(
        SEEDS, lambda seed: [rule_based_sequence(seed, DEFAULT_PARAMS)], implementation=implementation
    )
    assert not mismatches, "\n".join(mismatches[:5])


def test_env_matches_the_reference_step_by_step_on_random_sequences():
    mismatches = [
        problem for seed in SEEDS if (problem := env_mismatch(seed, DEFAULT_PARAMS, random_sequences(seed, 1)[0]))
    ]
    assert not mismatches, "\n".join(mismatches[:5])


def test_env_matches_the_reference_under_the_rule_based_policy():
    mismatches = [problem for seed in SEEDS if (problem := env_mismatch(seed, DEFAULT_PARAMS))]
    assert not mismatches, "\n".join(mismatches[:5])


def test_lockstep_matches_the_reference_on_random_and_constant_sequences():
    mismatches = lockstep_mismatches([(seed, s) for seed in SEEDS for s in sequences_tried(seed)], DEFAULT_PARAMS)
    assert not mismatches, "\n".join(mismatches[:5])


def test_lockstep_matches_the_reference_under_the_rule_based_policy():
    plants = [(seed, rule_based_sequence(seed, DEFAULT_PARAMS)) for seed in SEEDS]
    mismatches = lockstep_mismatches(plants, DEFAULT_PARAMS)
    assert not mismatches, "\n".join(mismatches[:5])


@pytest.mark.parametrize("params", OTHER_PARAMS.values(), ids=OTHER_PARAMS.keys())
def test_lockstep_matches_the_reference_with_other_plant_params(params):
    plants = [(seed, random_sequences(seed, 1)[0]) for seed in SEEDS_FOR_OTHER_PARAMS]
    mismatches = lockstep_mismatches(plants, params)
    assert not mismatches, "\n".join(mismatches[:5])


@pytest.mark.parametrize("implementation", IMPLEMENTATIONS)
@pytest.mark.parametrize("params", OTHER_PARAMS.values(), ids=OTHER_PARAMS.keys())
def test_core_matches_the_reference_with_other_plant_params(params, implementation):
    mismatches = simulate_mismatches(
        SEEDS_FOR_OTHER_PARAMS, lambda seed: random_sequences(seed, RANDOM_SEQUENCES_PER_SEED), params, implementation
    )
    if implementation == "core":
        mismatches += [
            problem
            for seed in SEEDS_FOR_OTHER_PARAMS
            if (problem := env_mismatch(seed, params, random_sequences(seed, 1)[0]))
        ]
    assert not mismatches, "\n".join(mismatches[:5])


@pytest.mark.parametrize("params", [DEFAULT_PARAMS, *OTHER_PARAMS.values()], ids=["default", *OTHER_PARAMS.keys()])
def test_observation_bounds_are_the_documented_choice(params):
    low, high = observation_bounds(params.bale_size, params.press_time)
    space = gym.make(envs.ENV_ID, params=params).observation_space
    assert space.dtype == np.float32
    assert space.low.tolist() == np.float32(low).tolist()
    assert space.high.tolist() == np.float32(high).tolist()


def test_reference_conserves_material_through_the_step():
    for seed in SEEDS:
        plant = ReferencePlant()
        plant.reset(seed)
        for mode in random_sequences(seed, 1)[0]:
            units_sorted = sum(plant.S)
            held_before = sum(plant.true) + sum(plant.false) + plant.E
            pressed_before = sum(press["amount"] for press in plant.presses)
            step = plant.step(int(mode))
            held_after = sum(step["true"]) + sum(step["false"]) + step["E"]
            pressed_after = sum(press["amount"] for press in step["presses"])
            pressed_out = sum(amount for _, _, amount, _ in step["presses_finished"])
            assert held_after + pressed_after + pressed_out == held_before + pressed_before + units_sorted


@pytest.mark.parametrize("mode", [2, -1, 0.5, "1"])
def test_reference_and_env_reject_a_mode_other_than_0_or_1(mode):
    plant = ReferencePlant()
    plant.reset(0)
    with pytest.raises(ValueError, match="sensor mode"):
        plant.step(mode)
    env = gym.make(envs.ENV_ID)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="sensor mode"):
        env.step(mode)


def test_an_unknown_planted_mistake_is_refused():
    with pytest.raises(ValueError, match="unknown planted mistake"):
        ReferencePlant(mistakes=("mode_never_acts",))


def sequences_tried(seed: int) -> list:
    return [*random_sequences(seed, RANDOM_SEQUENCES_PER_SEED), [0] * HORIZON, [1] * HORIZON]


def first_mismatch_over_tested_seeds(mistake: str, implementation: str = "core") -> str | None:
    """The first place the reference with `mistake` planted departs from the core (or the JAX
    plant), trying the tested seeds and sequences in turn."""
    if implementation == "jax":
        found = jax_mismatches(SEEDS, sequences_tried, DEFAULT_PARAMS, (mistake,), first_only=True)
        return found[0] if found else None
    if implementation == "lockstep":
        found = lockstep_mismatches(
            [(seed, s) for seed in SEEDS for s in sequences_tried(seed)], DEFAULT_PARAMS, (mistake,)
        )
        return found[0] if found else None
    for seed in SEEDS:
        problem = simulate_mismatch(seed, sequences_tried(seed), DEFAULT_PARAMS, (mistake,))
        problem = problem or env_mismatch(seed, DEFAULT_PARAMS, random_sequences(seed, 1)[0], (mistake,))
        if problem:
            return problem
    return None


@pytest.mark.parametrize(
    ("mistake", "implementation"),
    [
        *((m, i) for i in IMPLEMENTATIONS for m in MISTAKES if not (i == "jax" and m in NOT_IN_JAX_PLANT)),
        *((m, "lockstep") for m in MISTAKES if m not in NOT_IN_LOCKSTEP),
    ],
)
def test_planted_mistake_is_caught(mistake, implementation):
    assert first_mismatch_over_tested_seeds(mistake, implementation) is not None, (
        f"planted mistake went unnoticed: {MISTAKES[mistake]}"
    )
