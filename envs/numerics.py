"""What the floats of a training depend on besides the code and the seeds: which instructions
the libraries pick for this CPU, and a way to pin them (`train.numerics`).

- `native`: every library uses the best the host has. XLA compiles for the host's ISA (with
  AVX-512 where there is one) and runs dots in YNNPACK, which picks its kernels by CPU at run
  time; torch's ATen, oneDNN and MKL dispatch by CPU too. A run is reproducible bit for bit on
  the machine that trained it; elsewhere the last bits of a float may differ and training
  amplifies them.
- `portable`: the choices that depend on the host are pinned to what every x86-64 CPU with
  AVX2 and FMA has (Intel since 2013, AMD since 2017). For JAX (jaxlib 0.10.2's flags):
  `--xla_cpu_max_isa=AVX2` (the ISA XLA's LLVM backend generates code for),
  `--xla_cpu_enable_platform_dependent_math=false` (the flag's help: "may produce faster code
  at the expense of consistent results across CPUs"), and dots compiled by XLA itself
  instead of YNNPACK and XNNPACK, libraries that pick kernels by CPU at run time (that they
  keep to XLA's cap is documented nowhere)
  (`--xla_cpu_experimental_ynn_fusion_type=-individual_dot --xla_cpu_use_xnnpack=false`);
  fast math stays off as it is by default. For torch: `ATEN_CPU_CAPABILITY=avx2` (ATen's
  vectorised kernels), `ONEDNN_MAX_CPU_ISA=AVX2` and `MKL_CBWR=AVX2,STRICT` (MKL's
  conditional numerical reproducibility on its AVX2 branch); torch's threads are
  `train.torch_threads`, a deciding setting already.

The libraries read these when they start, so a process's numerics are its environment
(`EVODEMO_NUMERICS` and the variables above), set before JAX's CPU backend or torch load:
`enter()` in the process that trains (the serial path), the task's environment on Ray (a
tuning study's: its job's, which Ray Tune's trials inherit).
`envs.jax_runtime.configure()` composes XLA_FLAGS from it. `record()` is what a run's
metrics.json keeps of them.
"""

from __future__ import annotations

import importlib.metadata
import os
import platform
import sys
from pathlib import Path

from envs.settings import InputError

NATIVE = "native"
PORTABLE = "portable"
NUMERICS = (NATIVE, PORTABLE)
"""The values of train.numerics."""
ENV_VAR = "EVODEMO_NUMERICS"
"""The environment variable that says under which numerics a process trains (default native)."""

XLA_ISA_LEVELS = ("SSE4_2", "AVX", "AVX2", "AVX512", "AVX512_VNNI", "AVX512_BF16", "AMX", "AMX_FP16")
"""The values of XLA's --xla_cpu_max_isa, oldest first."""
PORTABLE_ISA = "AVX2"
PORTABLE_CPU_FLAGS = ("avx2", "fma")
"""What a CPU must have (its /proc/cpuinfo flags) to train under portable numerics."""
PORTABLE_XLA_FLAGS = (
    f"--xla_cpu_max_isa={PORTABLE_ISA}",
    "--xla_cpu_enable_platform_dependent_math=false",
    "--xla_cpu_experimental_ynn_fusion_type=-individual_dot",
    "--xla_cpu_use_xnnpack=false",
)
"""XLA flags of portable numerics; they come first in XLA_FLAGS, because XLA stops reading the
variable at its first word that is not a flag (such as intra_op_parallelism_threads=1)."""
PORTABLE_TORCH_ENV = {"ATEN_CPU_CAPABILITY": "avx2", "ONEDNN_MAX_CPU_ISA": "AVX2", "MKL_CBWR": "AVX2,STRICT"}
"""Environment of torch's CPU kernels under portable numerics (read before their first use)."""
RECORDED_ENV = ("XLA_FLAGS", *PORTABLE_TORCH_ENV, "MKL_ENABLE_INSTRUCTIONS")
"""Environment variables a run's record keeps: those that change which kernels run."""
VERSIONED = ("jax", "jaxlib", "torch", "numpy")
SIMD_FLAG_PREFIXES = ("sse", "ssse", "avx", "fma", "f16c", "amx")
CPUINFO = Path("/proc/cpuinfo")


class NumericsError(InputError):
    """A process cannot train under the numerics asked for (a library already loaded under
    others, or a CPU without what portable numerics pin)."""


def process_numerics() -> str:
    """The numerics this process trains under: $EVODEMO_NUMERICS, default native."""
    value = os.environ.get(ENV_VAR) or NATIVE
    if value not in NUMERICS:
        raise NumericsError(f"{ENV_VAR}={value!r}: must be one of {', '.join(NUMERICS)}")
    return value


def environment(numerics: str) -> dict[str, str]:
    """The environment variables a process that trains under `numerics` needs (for a Ray
    task's runtime_env, a subprocess, or `enter`)."""
    if numerics == PORTABLE:
        return {ENV_VAR: PORTABLE, **PORTABLE_TORCH_ENV}
    return {ENV_VAR: NATIVE}


def xla_flags(flags: str, numerics: str | None = None) -> str:
    """XLA_FLAGS for a process under `numerics` (default: the process's) given the flags its
    environment has: unchanged under native; under portable the pinned flags first, and of
    `flags` those the pin does not set. A `--xla_cpu_max_isa` in `flags` describes the host
    (a cap that makes XLA see an older CPU): at AVX2 or above the pin replaces it, below it the
    pin cannot be honoured, which is a NumericsError, as is a CPU without AVX2 and FMA."""
    numerics = numerics or process_numerics()
    if numerics != PORTABLE:
        return flags
    _require_portable_cpu()
    pinned = {flag.split("=")[0] for flag in PORTABLE_XLA_FLAGS}
    kept = []
    for word in flags.split():
        name, _, value = word.partition("=")
        level = value.upper()
        below = level in XLA_ISA_LEVELS and XLA_ISA_LEVELS.index(level) < XLA_ISA_LEVELS.index(PORTABLE_ISA)
        if name == "--xla_cpu_max_isa" and below:
            raise NumericsError(
                f"XLA_FLAGS has {word}, below the {PORTABLE_ISA} that train.numerics: portable "
                "pins; remove it or train with numerics: native"
            )
        if name not in pinned:
            kept.append(word)
    return " ".join([*PORTABLE_XLA_FLAGS, *kept])


def _require_portable_cpu() -> None:
    flags = cpu_flags()
    missing = [flag for flag in PORTABLE_CPU_FLAGS if flag not in flags]
    if flags and missing:
        raise NumericsError(
            f"train.numerics: portable pins {PORTABLE_ISA} with FMA, and this CPU ({cpu_model()}) "
            f"lacks {', '.join(missing)}; train with numerics: native"
        )


def enter(numerics: str) -> None:
    """Make this process train under `numerics`: set its environment, unless JAX or torch
    already loaded under other numerics (NumericsError: train in a new process), or, for
    portable ones, the CPU lacks what they pin (NumericsError)."""
    if numerics not in NUMERICS:
        raise NumericsError(f"train.numerics must be one of {', '.join(NUMERICS)}, got {numerics!r}")
    if numerics == PORTABLE:
        _require_portable_cpu()
    current = process_numerics()
    pins = PORTABLE_TORCH_ENV if numerics == PORTABLE else {}
    if current == numerics and all(os.environ.get(key) == value for key, value in pins.items()):
        return
    loaded = loaded_libraries()
    if loaded:
        raise NumericsError(
            f"this process already loaded {' and '.join(loaded)} under {current} numerics, and "
            f"train.numerics is {numerics}; train in a new process (evodemo train ..., or on Ray)"
        )
    if current == PORTABLE:
        for key, value in PORTABLE_TORCH_ENV.items():
            if os.environ.get(key) == value:
                del os.environ[key]
    os.environ.update(environment(numerics))


def loaded_libraries() -> list[str]:
    """Of JAX and torch, those this process has imported: both read the environment that
    decides their kernels when they start or first compute, which this cannot see, so an
    import counts as loaded."""
    return [name for name, module in (("JAX", "jax"), ("torch", "torch")) if module in sys.modules]


def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo on Linux, else what `platform` says)."""
    for line in _cpuinfo_lines():
        if line.startswith("model name"):
            return line.partition(":")[2].strip()
    return platform.processor() or platform.machine()


def cpu_flags() -> list[str]:
    """The CPU's feature flags as /proc/cpuinfo lists them (empty where there is none)."""
    for line in _cpuinfo_lines():
        if line.startswith("flags"):
            return line.partition(":")[2].split()
    return []


def _cpuinfo_lines() -> list[str]:
    try:
        return CPUINFO.read_text().splitlines()
    except OSError:
        return []


def versions() -> dict[str, str | None]:
    """Installed versions of the libraries a run's floats depend on (None if not installed)."""
    found = {}
    for name in VERSIONED:
        try:
            found[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            found[name] = None
    return found


def record(numerics: str | None = None) -> dict:
    """What a run's floats depended on, for its metrics.json: the numerics setting, the CPU
    (model, machine, SIMD flags), torch's kernel level if torch is loaded, the environment
    variables that choose kernels, and the libraries' versions."""
    torch = sys.modules.get("torch")
    capability = None
    if torch is not None:
        capability = torch.backends.cpu.get_cpu_capability()
    return {
        "setting": numerics or process_numerics(),
        "cpu_model": cpu_model(),
        "machine": platform.machine(),
        "cpu_isa": [flag for flag in cpu_flags() if flag.startswith(SIMD_FLAG_PREFIXES)],
        "torch_cpu_capability": capability,
        "environment": {key: os.environ[key] for key in RECORDED_ENV if key in os.environ},
        "versions": versions(),
    }
