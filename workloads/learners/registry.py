"""The learner registry: every learner is declared once, beside its code, as a `LearnerSpec`,
and every training backend once as a `BackendSpec` (its name, each learner's train function on
it, the file of a run's artifact on it and the function that loads one).

Everything else that needs to know about learners or backends (the training order and its
dependencies, which learners read the demonstrations, which settings decide retraining, the
tuning targets, the command line's choices, the report's rows, artifact loading) asks this
module.

A spec names its train functions ("module:function", as Gymnasium's registry names entry
points) and they are imported when the learner trains: the specs and settings classes live in
light modules (`<family>_settings.py`), so reading the registry or a config imports neither
torch nor stable-baselines3.
"""

from __future__ import annotations

import dataclasses
import importlib
import operator
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field

from envs.settings import EvodemoError, SettingError
from workloads.run_layout import BC_POLICY_FILE, SB3_MODEL_FILE

# The public API (docs/reference/api-*.md renders it from the docstrings).
__all__ = [
    "ARTIFACT_FILES",
    "ARTIFACT_KINDS",
    "ARTIFACT_LOADERS",
    "BC",
    "BUDGET_UNITS",
    "POLICY_STATE",
    "REFERENCE_BACKEND",
    "SB3_ZIP",
    "BackendSpec",
    "EntryPoint",
    "EntryPointError",
    "LearnerSpec",
    "artifact_file",
    "backend",
    "backend_names",
    "get",
    "named",
    "names",
    "paper_learners",
    "register",
    "register_backend",
    "registered",
    "settings_sections",
    "specs",
    "training_order",
    "tuning_targets",
    "unregister",
]


SB3_ZIP = "sb3_zip"
"""Artifact kind: a stable-baselines3 `model.zip` (pickled objects: load only artifacts you trust)."""
POLICY_STATE = "policy_state"
"""Artifact kind: a torch state dict of imitation's FeedForward32Policy (`bc_policy.pt`), loaded with weights_only."""
ARTIFACT_KINDS = (SB3_ZIP, POLICY_STATE)
"""The kinds of artifact a learner's run may save (`LearnerSpec.artifact`)."""
ARTIFACT_FILES = {SB3_ZIP: SB3_MODEL_FILE, POLICY_STATE: BC_POLICY_FILE}
"""The file of each kind of artifact on the reference backend."""
ARTIFACT_LOADERS = {
    SB3_ZIP: "workloads.learners.sb3.loading:load_sb3_agent",
    POLICY_STATE: "workloads.learners.torch_only.loading:load_policy_state_agent",
}
"""The loader of each kind of artifact on the reference backend ("module:function", as a
backend's `loader`: load(run_dir, learner, meta) -> the agent), in the folder of its learners."""
BUDGET_UNITS = ("env step", "plant step", "epoch")
"""What a learner's training budget counts (`LearnerSpec.budget_unit`)."""
# Not a hyperparameter: which question a run answers (the published code's episode flags).
UNTUNABLE = ("horizon_as_termination",)
REFERENCE_BACKEND = "sb3"
"""The backend every learner has, its `train`: stable-baselines3 and the torch code built on its
policies (imitation's BC, bcpi), what the paper ran. Every other backend is declared with
`register_backend` (workloads.learners.compiled.backend: the compiled one)."""


BC = "bc"
"""The behavioural-cloning learner: what a learner that `starts_from_bc` starts from (BC run k
of the same study for its run k), so trained first; declared in workloads.learners.torch_only.bc_settings."""


class EntryPointError(EvodemoError, ImportError):
    """A learner's train function does not resolve: its module does not import or lacks it."""


@dataclass(frozen=True)
class EntryPoint:
    """A train function named "module:function" (imported when it is first loaded or called),
    or the function itself (a learner registered from a test); calling it calls the function."""

    target: str | Callable
    learner: str
    backend: str = REFERENCE_BACKEND
    role: str = "train function"
    """What it is, in errors ('train function', 'loader')."""

    def __post_init__(self) -> None:
        if isinstance(self.target, str):
            module, _, function = self.target.partition(":")
            if not module or not function:
                raise SettingError(
                    self.role.split()[0],  # 'train', 'loader'
                    f"of {self.learner} ({self.backend} backend) must name a function as 'module:function', "
                    f"got {self.target!r}",
                )
        elif not callable(self.target):
            raise SettingError(
                "train", f"of {self.learner} must be a 'module:function' name or a function, got {self.target!r}"
            )

    @property
    def name(self) -> str:
        """'module:function', also for a function given itself."""
        if isinstance(self.target, str):
            return self.target
        return f"{self.target.__module__}:{getattr(self.target, '__qualname__', repr(self.target))}"

    def load(self) -> Callable:
        """The function, its module imported (Python keeps it imported); EntryPointError in one
        line naming the learner and the entry point when it does not resolve."""
        if not isinstance(self.target, str):
            return self.target
        module_name, _, function_name = self.target.partition(":")
        unresolved = f"learner {self.learner} ({self.backend} backend): {self.role} {self.target!r} does not resolve"
        try:
            module = importlib.import_module(module_name)
        except ImportError as error:
            raise EntryPointError(f"{unresolved}: importing {module_name} failed ({error})") from error
        try:
            function = operator.attrgetter(function_name)(module)
        except AttributeError:
            raise EntryPointError(f"{unresolved}: {module_name} has no {function_name}") from None
        if not callable(function):
            raise EntryPointError(f"{unresolved}: {module_name}.{function_name} is not a function")
        return function

    def __call__(self, *args, **kwargs):
        return self.load()(*args, **kwargs)


@dataclass(frozen=True)
class LearnerSpec:
    """One learner: how it trains, what it reads, what it writes, how its budget is counted."""

    name: str
    train: EntryPoint | str | Callable
    """Its reference backend's ('sb3') train function, by name ("module:function") or itself;
    kept as an `EntryPoint`, so `spec.train(job)` imports and calls it. train(job: TrainingJob)
    -> metrics dict; writes the run directory, resuming from its checkpoint
    (`workloads.learners.shared.checkpoints.Checkpoints`) when a killed training left one."""
    summary: str
    """One line for the command line's help."""
    settings: tuple[tuple[str, type], ...]
    """The settings sections it reads (section of `train` in a config, settings class), its own first."""
    artifact: str
    """SB3_ZIP or POLICY_STATE."""
    budget_unit: str = "env step"
    """What its budget counts: 'env step' (environment steps), 'plant step' (every simulated
    plant step, branches included) or 'epoch' (passes over the demonstrations)."""
    reads_demonstrations: bool = False
    """It is given the demonstration transitions."""
    starts_from_bc: bool = False
    """It starts from a trained BC policy (bc of the same run is trained first)."""
    paper: bool = False
    """One of the paper's five learners (what `--algo all` trains)."""
    tunable: bool = False
    """A tuning target: `evodemo tune NAME` searches its own settings section."""
    sb3_algorithm: str | None = None
    """For SB3_ZIP artifacts: the stable-baselines3 class that loads it (DQN or PPO)."""
    budget: Callable | None = None
    """budget(train_settings, timesteps_override) -> its budget in budget_unit; default: the
    override, else train.timesteps."""
    ignores_shared: tuple[str, ...] = ()
    """Shared train settings it never reads (bc, whose budget is its epochs: timesteps and
    eval_freq): changing them, or a --timesteps override, does not train it again."""
    extends: str | None = None
    """For a learner beyond the paper: the paper learner it builds on (registered before it);
    the report tests it against that one as well as against ppobc."""
    check: Callable | None = None
    """check(train_settings, budget, transitions): SettingError, its field the setting's path in
    a config ('train.bc.batch_size'), when settings that each pass their own checks cannot train
    together on `budget` (in budget_unit), or on `transitions` demonstration transitions when that
    is not None; called before anything is written, so that no run starts that must fail."""
    untunable: tuple[str, ...] = ()
    """Settings of its own section a tuning study may not search, e.g. ppobc's pi_arch: its
    policy network is the BC network it starts from, so its shape is BC's."""
    other_backends: Mapping[str, EntryPoint | str | Callable] = field(default_factory=dict, hash=False)
    """Train functions on backends besides the reference one that its backends' declarations
    do not give it (a learner registered from a test): backend name (a registered backend) ->
    its train function, as `train`; `backends` lists them all."""

    def __post_init__(self) -> None:
        if not self.name.isidentifier():
            raise SettingError("name", f"of a learner must be an identifier, got {self.name!r}")
        object.__setattr__(self, "train", _entry_point(self.train, self.name, REFERENCE_BACKEND))
        for backend in self.other_backends:
            if backend not in _BACKENDS or backend == REFERENCE_BACKEND:
                others = [b for b in _BACKENDS if b != REFERENCE_BACKEND]
                raise SettingError("other_backends", f"of {self.name} may name {', '.join(others)}, got {backend!r}")
        entries = {b: _entry_point(t, self.name, b) for b, t in self.other_backends.items()}
        object.__setattr__(self, "other_backends", entries)
        if self.artifact not in ARTIFACT_KINDS:
            raise SettingError("artifact", f"must be one of {ARTIFACT_KINDS}, got {self.artifact!r}")
        if self.budget_unit not in BUDGET_UNITS:
            raise SettingError("budget_unit", f"must be one of {BUDGET_UNITS}, got {self.budget_unit!r}")
        if not self.settings:
            raise SettingError("settings", f"of {self.name} must name at least its own settings section")
        if self.artifact == SB3_ZIP and self.sb3_algorithm not in ("DQN", "PPO"):
            raise SettingError("sb3_algorithm", f"of {self.name} must be DQN or PPO for an SB3 artifact")

    @property
    def backends(self) -> dict[str, EntryPoint]:
        """Backend name -> its train function, the reference backend ('sb3') first, then the
        registered backends that declare one for it, in their order."""
        declared = {name: spec.trains[self.name] for name, spec in _BACKENDS.items() if self.name in spec.trains}
        return {REFERENCE_BACKEND: self.train, **declared, **self.other_backends}

    def backend_for(self, requested: str) -> str:
        """The backend it trains on when a config asks for `requested`: that one if it has it,
        else the reference backend (its only one)."""
        return requested if requested in self.backends else REFERENCE_BACKEND

    def trainer(self, backend: str = REFERENCE_BACKEND) -> EntryPoint:
        """Its train function on `backend`; SettingError naming the backends it has otherwise."""
        try:
            return self.backends[backend]
        except KeyError:
            raise SettingError(
                "train.backend", f"{backend!r} is not a backend of {self.name}; it has {', '.join(self.backends)}"
            ) from None

    @property
    def section(self) -> str:
        """Its own settings section (what a tuning study searches)."""
        return self.settings[0][0]

    @property
    def settings_class(self) -> type:
        return self.settings[0][1]

    @property
    def depends_on_demonstrations(self) -> bool:
        """It learns from the demonstrations, directly or through its BC start."""
        return self.reads_demonstrations or self.starts_from_bc

    def sections_read(self) -> tuple[str, ...]:
        """The settings sections that decide its training: its own, and BC's when it starts from BC."""
        names = [section for section, _ in self.settings]
        if self.starts_from_bc:
            names += [s for s in get(BC).sections_read() if s not in names]
        return tuple(names)

    def budget_of(self, train_settings, timesteps: int | None = None) -> int:
        if self.budget is not None:
            return self.budget(train_settings, timesteps)
        return timesteps if timesteps is not None else train_settings.timesteps

    def check_trainable(self, train_settings, timesteps: int | None = None, transitions: int | None = None) -> None:
        """Its `check` on these settings, on its budget (`timesteps` overriding train.timesteps)."""
        if self.check is not None:
            self.check(train_settings, self.budget_of(train_settings, timesteps), transitions)

    def tunable_parameters(self) -> list[str]:
        refused = (*UNTUNABLE, *self.untunable)
        return [f.name for f in dataclasses.fields(self.settings_class) if f.name not in refused]


def _entry_point(target, learner: str, backend: str, role: str = "train function") -> EntryPoint:
    # A spec rebuilt by dataclasses.replace passes its EntryPoints back in, maybe under a new name.
    return EntryPoint(target.target if isinstance(target, EntryPoint) else target, learner, backend, role)


@dataclass(frozen=True)
class BackendSpec:
    """One training backend, declared once as a learner is: its name (what `train.backend`
    and `--backend` choose, and what metrics.json and agent.json record), each learner's train
    function on it, the file of a run's artifact and the function that loads one."""

    name: str
    summary: str
    """One line for the command line's help."""
    loader: EntryPoint | str | Callable
    """load(run_dir, learner, meta) -> the agent of a run it trained, agent.json being `meta`
    (by name, "module:function", imported when a run of it is loaded)."""
    trains: Mapping[str, EntryPoint | str | Callable] = field(default_factory=dict, hash=False)
    """Learner name -> its train function on this backend, as `LearnerSpec.train` (the
    reference backend names none: a learner's own `train` is its)."""
    artifact: str | None = None
    """The file of a run's artifact on it; None: the learner's artifact kind decides
    (`ARTIFACT_FILES`), as on the reference backend."""

    def __post_init__(self) -> None:
        if not self.name.isidentifier():
            raise SettingError("name", f"of a backend must be an identifier, got {self.name!r}")
        object.__setattr__(self, "loader", _entry_point(self.loader, "any", self.name, "loader"))
        entries = {learner: _entry_point(t, learner, self.name) for learner, t in self.trains.items()}
        object.__setattr__(self, "trains", entries)

    def load(self, run_dir, learner: str, meta: Mapping) -> object:
        """The agent of `learner`'s run directory it trained (its loader, imported on use)."""
        return self.loader(run_dir, learner, meta)


_BACKENDS: dict[str, BackendSpec] = {}


def register_backend(spec: BackendSpec) -> BackendSpec:
    """Add a backend. SettingError if the name is taken, or it names a train function for a
    learner that is not registered (a backend is declared after the learners it trains)."""
    if spec.name in _BACKENDS:
        raise SettingError("name", f"backend {spec.name!r} is registered already")
    if spec.name == REFERENCE_BACKEND and spec.trains:
        raise SettingError("trains", f"of {spec.name}, the reference backend, must be empty (a learner's train is its)")
    unknown = [learner for learner in spec.trains if learner not in _LEARNERS]
    if unknown:
        raise SettingError("trains", f"of backend {spec.name} names unregistered learners: {', '.join(unknown)}")
    _BACKENDS[spec.name] = spec
    return spec


def backend(name: str) -> BackendSpec:
    """The declaration of a backend; SettingError naming the known backends otherwise."""
    try:
        return _BACKENDS[name]
    except (KeyError, TypeError):
        raise SettingError("train.backend", f"must be one of {', '.join(_BACKENDS)}, got {name!r}") from None


def backend_names() -> list[str]:
    """Every backend, the reference one first, in registration order."""
    return list(_BACKENDS)


def artifact_file(spec: LearnerSpec, backend_name: str = REFERENCE_BACKEND) -> str:
    """The file name of `spec`'s artifact in a run directory trained on `backend_name`."""
    return backend(backend_name).artifact or ARTIFACT_FILES[spec.artifact]


_LEARNERS: dict[str, LearnerSpec] = {}
_SECTIONS: dict[str, type] = {}


def register(spec: LearnerSpec) -> LearnerSpec:
    """Add a learner; its settings sections join the config's `train` section. ValueError if
    the name is taken or a section is already declared with another class."""
    if spec.name in _LEARNERS:
        raise SettingError("name", f"{spec.name!r} is registered already")
    for section, cls in spec.settings:
        if _SECTIONS.get(section, cls) is not cls:
            raise SettingError(
                "settings", f"section {section!r} belongs to {_SECTIONS[section].__name__} already, not {cls.__name__}"
            )
    if spec.starts_from_bc and BC not in _LEARNERS:
        raise SettingError("starts_from_bc", f"of {spec.name} needs a registered {BC} learner")
    if spec.extends is not None and (spec.extends not in _LEARNERS or not _LEARNERS[spec.extends].paper):
        paper = [name for name, other in _LEARNERS.items() if other.paper]
        raise SettingError(
            "extends", f"of {spec.name} must be a registered paper learner ({', '.join(paper)}), got {spec.extends!r}"
        )
    _LEARNERS[spec.name] = spec
    for section, cls in spec.settings:
        _SECTIONS.setdefault(section, cls)
    return spec


def unregister(name: str) -> None:
    """Remove a learner and the sections only it declared (for tests that register their own)."""
    spec = _LEARNERS.pop(name)
    still_used = {section for other in _LEARNERS.values() for section, _ in other.settings}
    for section, _ in spec.settings:
        if section not in still_used:
            _SECTIONS.pop(section, None)


@contextmanager
def registered(spec: LearnerSpec) -> Iterator[LearnerSpec]:
    """The learner registered for the duration of a with-block."""
    register(spec)
    try:
        yield spec
    finally:
        unregister(spec.name)


def get(name: str) -> LearnerSpec:
    """The spec of a learner; SettingError naming the known learners otherwise."""
    try:
        return _LEARNERS[name]
    except KeyError:
        raise SettingError("learner", f"{name!r} is unknown; known: {', '.join(_LEARNERS)}") from None


class _Named:
    """Each registered learner's name as an attribute: `named.ppobc` is "ppobc". How a module
    that is about particular learners (a results page, the report's paper findings) names them
    without spelling them: read, the name is checked against the registry."""

    def __getattr__(self, name: str) -> str:
        if name in _LEARNERS:
            return name
        raise AttributeError(f"no learner {name!r} is registered; known: {', '.join(_LEARNERS)}")

    def __dir__(self) -> list[str]:
        return list(_LEARNERS)


named = _Named()
"""The registered learners' names as attributes (`registry.named.dqn`)."""


def names() -> list[str]:
    """Every learner, in registration order (the paper's five first)."""
    return list(_LEARNERS)


def specs() -> list[LearnerSpec]:
    """Every registered learner's spec, in registration order (the paper's five first)."""
    return list(_LEARNERS.values())


def paper_learners() -> list[str]:
    """Names of the paper's learners (what `evodemo run` trains when a config names none)."""
    return [spec.name for spec in _LEARNERS.values() if spec.paper]


def tuning_targets() -> list[str]:
    """Names of the learners `evodemo tune` can study (those whose spec is tunable)."""
    return [spec.name for spec in _LEARNERS.values() if spec.tunable]


def settings_sections() -> dict[str, type]:
    """Section name -> settings class, for every section some learner reads."""
    return dict(_SECTIONS)


def training_order(selected) -> list[str]:
    """`selected` learners in registration order, which puts bc before the learners that start from it."""
    chosen = set(selected)
    return [name for name in _LEARNERS if name in chosen]


register_backend(
    BackendSpec(
        name=REFERENCE_BACKEND, summary="the reference", loader="workloads.learners.shared.loading:load_reference_agent"
    )
)
