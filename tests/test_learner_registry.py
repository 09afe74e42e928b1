"""The learner registry names its train functions and imports them when a learner is used:
reading the registry, loading a config and unpickling one (what every demonstration-sweep
worker does) import neither torch nor stable-baselines3 nor imitation. A backend is declared
once (its learners' train functions, its artifact file, its loader), and a learner's spec lists
the backends it has."""

import json
import pickle
import subprocess
import sys
from dataclasses import dataclass, replace
from pathlib import Path

import pytest

from envs.settings import SettingError
from orchestrator.config import load_config
from workloads.learners import registry

ROOT = Path(__file__).resolve().parent.parent
HEAVY = ("torch", "stable_baselines3", "imitation")
REGISTRATION_ORDER = ["bc", "dqn", "dqnrb", "ppo", "ppobc", "dqn_sym", "dqfd", "ppobc_kl", "bcpi"]


def run_fresh(code: str, stdin: bytes | None = None) -> dict:
    """Run `code` in a fresh interpreter at the repository's root; it prints one JSON object."""
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, input=stdin, capture_output=True, check=False, timeout=300
    )
    assert done.returncode == 0, done.stderr.decode()
    return json.loads(done.stdout.decode().strip().splitlines()[-1])


HEAVY_LOADED = f"[m for m in {HEAVY!r} if m in sys.modules]"


def test_reading_the_registry_and_loading_a_config_import_no_learner_code():
    seen = run_fresh(
        f"""
import json, sys
import orchestrator.config
from workloads.learners import registry
names = registry.names()
settings_class = registry.get("dqn").settings_class.__name__
orchestrator.config.load_config("configs/quick.yaml")
print(json.dumps({{"names": names, "settings_class": settings_class, "heavy": {HEAVY_LOADED}}}))
"""
    )
    assert seen["heavy"] == []
    assert seen["settings_class"] == "DQNSettings"
    assert seen["names"] == REGISTRATION_ORDER


def test_unpickling_a_config_imports_no_learner_code():
    config = pickle.dumps(load_config("configs/quick.yaml"))
    seen = run_fresh(
        f"""
import json, pickle, sys
config = pickle.loads(sys.stdin.buffer.read())
print(json.dumps({{"dqn": type(config.train.dqn).__name__, "heavy": {HEAVY_LOADED}}}))
""",
        stdin=config,
    )
    assert seen == {"dqn": "DQNSettings", "heavy": []}


@pytest.mark.slow
def test_a_learner_s_train_function_is_imported_when_it_is_used():
    seen = run_fresh(
        f"""
import json, sys
from workloads.learners import registry
loaded = {{"before": {HEAVY_LOADED}}}
dqn = registry.get("dqn").train.load()
loaded["dqn"] = {HEAVY_LOADED}
registry.get("dqn_sym").train.load()
loaded["dqn_sym"] = {HEAVY_LOADED}
print(json.dumps({{**loaded, "function": dqn.__module__ + ":" + dqn.__name__}}))
"""
    )
    assert seen["before"] == []
    assert "torch" in seen["dqn"]
    assert "stable_baselines3" in seen["dqn_sym"]
    assert seen["function"] == "workloads.learners.sb3.dqn_ppo:train_dqn"


@pytest.mark.parametrize("name", registry.names())
def test_every_registered_learner_s_train_functions_resolve(name):
    for backend, entry in registry.get(name).backends.items():
        assert callable(entry.load()), (name, backend)


@dataclass(frozen=True)
class GizmoSettings:
    """A test learner's settings."""

    gizmos: int = 1
    """Gizmos it uses."""


def gizmo_spec(**fields) -> registry.LearnerSpec:
    return registry.LearnerSpec(
        **{
            "name": "gizmo",
            "train": lambda job: {"backend": "sb3", "job": job},
            "summary": "a test's learner",
            "settings": (("gizmo", GizmoSettings),),
            "artifact": registry.POLICY_STATE,
            **fields,
        }
    )


@pytest.mark.parametrize(
    ("entry", "why"),
    [
        ("workloads.learners.sb3.dqn_ppo:no_such_train", "workloads.learners.sb3.dqn_ppo has no no_such_train"),
        ("workloads.learners.nowhere:train", "importing workloads.learners.nowhere failed"),
        (
            "workloads.learners.sb3.dqn_ppo:REPLAY_BUFFER_FILE",
            "workloads.learners.sb3.dqn_ppo.REPLAY_BUFFER_FILE is not a function",
        ),
    ],
)
def test_a_train_function_that_does_not_resolve_is_one_line_naming_the_learner_and_the_name(entry, why):
    with registry.registered(gizmo_spec(train=entry)) as spec, pytest.raises(registry.EntryPointError) as raised:
        spec.train("a job")
    message = str(raised.value)
    assert "\n" not in message
    assert message.startswith(f"learner gizmo (sb3 backend): train function {entry!r} does not resolve")
    assert why in message


def test_a_train_function_must_be_named_as_module_colon_function():
    expected = r"^train of gizmo \(sb3 backend\) must name a function as 'module:function'"
    with pytest.raises(SettingError, match=expected):
        gizmo_spec(train="workloads.learners.sb3.dqn_ppo.train_dqn")


def test_a_learner_registered_with_a_function_trains_through_it():
    spec = gizmo_spec()
    assert spec.train("a job") == {"backend": "sb3", "job": "a job"}
    assert spec.train.name.endswith(":gizmo_spec.<locals>.<lambda>")


def test_a_learner_declares_every_backend_it_has_in_its_one_spec():
    spec = gizmo_spec(other_backends={"jax": lambda job: {"backend": "jax", "job": job}})
    assert list(spec.backends) == [registry.REFERENCE_BACKEND, "jax"]
    assert spec.trainer("jax")("a job") == {"backend": "jax", "job": "a job"}
    assert spec.trainer()("a job")["backend"] == "sb3"
    assert list(replace(spec, summary="renamed").backends) == ["sb3", "jax"]
    with pytest.raises(SettingError, match=r"^train.backend 'tpu' is not a backend of gizmo; it has sb3, jax$"):
        spec.trainer("tpu")


def test_a_backend_a_learner_declares_is_a_known_one():
    for backend in ("tpu", "sb3"):
        with pytest.raises(SettingError, match=rf"^other_backends of gizmo may name jax, got '{backend}'$"):
            gizmo_spec(other_backends={backend: "workloads.learners.sb3.dqn_ppo:train_dqn"})


def test_the_paper_s_learners_have_the_reference_backend_and_the_rl_ones_jax_named_by_module_and_function():
    for name in registry.paper_learners():
        backends = registry.get(name).backends
        assert list(backends) == (["sb3"] if name == "bc" else ["sb3", "jax"])
        for backend, entry in backends.items():
            assert entry.name.startswith("workloads.learners.")
            assert entry.name.split(":")[1] == f"train_{name}"
            assert entry.backend == backend


@pytest.mark.parametrize("name", registry.backend_names())
def test_every_declared_backend_s_loader_resolves_and_names_each_learner_s_artifact(name):
    backend = registry.backend(name)
    assert callable(backend.loader.load())
    for spec in registry.specs():
        if name in spec.backends:
            assert registry.artifact_file(spec, name) in ("model.zip", "bc_policy.pt", "jax_params.npz")


def test_the_compiled_backend_gives_the_paper_s_rl_learners_their_train_functions():
    compiled = registry.backend("jax")
    assert sorted(compiled.trains) == ["dqn", "dqnrb", "ppo", "ppobc"]
    assert all(registry.get(name).trainer("jax") is entry for name, entry in compiled.trains.items())
    assert registry.artifact_file(registry.get("ppo"), "jax") == "jax_params.npz"
    assert registry.artifact_file(registry.get("ppo")) == "model.zip"


def test_a_backend_naming_an_unregistered_learner_is_refused():
    spec = registry.BackendSpec(name="tpu", summary="-", loader="m:f", trains={"gizmo": "m:train"})
    with pytest.raises(SettingError, match="^trains of backend tpu names unregistered learners: gizmo$"):
        registry.register_backend(spec)
    assert "tpu" not in registry.backend_names()


def test_a_backend_declared_twice_is_refused():
    with pytest.raises(SettingError, match="backend 'jax' is registered already"):
        registry.register_backend(registry.BackendSpec(name="jax", summary="-", loader="m:f"))


def test_an_unknown_backend_is_refused_naming_the_declared_ones():
    with pytest.raises(SettingError, match=r"^train.backend must be one of sb3, jax, got 'tpu'$"):
        registry.backend("tpu")


def _backend_names_spelled(path: Path) -> list[int]:
    import ast

    names = set(registry.backend_names()) - {registry.REFERENCE_BACKEND}
    tree = ast.parse(path.read_text())
    return [node.lineno for node in ast.walk(tree) if isinstance(node, ast.Constant) and node.value in names]


def test_no_module_but_its_declaration_spells_a_backend_s_name():
    """Beyond the reference backend's, which the registry declares. envs/ names the JAX library
    (its runtime, its module), not the backend; the results pages read the benchmarks' figures
    under their JSON keys (benchmarks/results/*.json)."""
    declarations = {ROOT / "workloads/learners/compiled/backend.py"}
    found = [
        f"{path.relative_to(ROOT)}:{line}"
        for package in ("workloads", "orchestrator")
        for path in sorted((ROOT / package).rglob("*.py"))
        if path not in declarations and "results_pages" not in path.parts
        for line in _backend_names_spelled(path)
    ]
    assert not found, found


# The registry and the backends' declarations: they may spell every learner's name.
DECLARATIONS = {ROOT / "workloads/learners/registry.py", ROOT / "workloads/learners/compiled/backend.py"}
# Strings that equal a learner's name in another sense, each file with why (keep it short).
NOT_LEARNERS = {
    # Reads benchmarks/results/*.json under their keys, which name the benchmarks' parts.
    ROOT / "orchestrator/results_pages/performance.py",
}


def _module_file(name: str) -> Path:
    return ROOT / (name.replace(".", "/") + ".py")


def _learners_owning_modules() -> dict[Path, set[str]]:
    """Module file -> the learners it may name: a learner's declaration (the module of its
    settings classes, which registers it and may name the learners and sections it builds on)
    names any; the modules of the train functions a declaration names (its code) name it."""
    every = set(registry.names())
    owned: dict[Path, set[str]] = {}
    for spec in registry.specs():
        for module in {e.target.partition(":")[0] for e in spec.backends.values() if isinstance(e.target, str)}:
            owned.setdefault(_module_file(module), set()).add(spec.name)
    for spec in registry.specs():
        for _, cls in spec.settings:
            owned[_module_file(cls.__module__)] = every
    return owned


def _learner_names_spelled(path: Path, allowed: set[str]) -> list[str]:
    import ast

    names = set(registry.names()) - allowed
    tree = ast.parse(path.read_text())
    return sorted(
        (node.lineno, node.value)
        for node in ast.walk(tree)
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value in names
    )


def test_no_module_but_a_learner_s_declaration_and_code_spell_its_name():
    """Everywhere else a learner is named through the registry: by a property of its spec
    (starts_from_bc, paper, extends), `registry.BC` (what the learners that start from BC
    start from) or `registry.named.<learner>` (checked against the registry when read)."""
    owned = _learners_owning_modules()
    found = [
        f"{path.relative_to(ROOT)}:{line} {name!r}"
        for package in ("orchestrator", "workloads", "envs")
        for path in sorted((ROOT / package).rglob("*.py"))
        if path not in DECLARATIONS | NOT_LEARNERS
        for line, name in _learner_names_spelled(path, owned.get(path, set()))
    ]
    assert not found, found


def test_a_learner_is_named_through_the_registry_and_an_unknown_one_is_refused():
    assert registry.named.dqfd == "dqfd"
    assert registry.get(registry.BC).name == "bc"
    with pytest.raises(AttributeError, match="^no learner 'dqnx' is registered; known: bc, dqn, "):
        _ = registry.named.dqnx
