"""How this project runs JAX: settings applied once, before JAX computes anything.

Every module of the project that uses JAX calls `configure()` before its first computation
(envs.jax_plant does), so training code built on it inherits two settings:

- XLA's CPU backend runs one program on every core. The GA, Ray and other learners share
  the machine, so intra-op threading is bounded with `XLA_FLAGS`
  (`--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1`, accepted by jaxlib
  0.10.2). An `XLA_FLAGS` that already says `xla_cpu_multi_thread_eigen` is left as it is,
  which is how to give JAX every core back.
- Under portable numerics (`$EVODEMO_NUMERICS`, envs.numerics) XLA_FLAGS starts with the
  flags that pin what XLA would otherwise choose by host CPU (its ISA, platform-dependent
  math, dots in YNNPACK and XNNPACK). They are part of the persistent cache's key, so a
  program compiled under native numerics is never loaded under portable ones.
- Compiled programs are kept in JAX's persistent compilation cache, under
  `$JAX_COMPILATION_CACHE_DIR` if set, else `~/.cache/evodemo/jax/`, so a second process
  (a test run, a Ray worker) loads the plant's compiled step instead of compiling it again.

`import envs` does not import JAX; only the modules that need it do.
"""

from __future__ import annotations

import os
from pathlib import Path

from envs import numerics

THREAD_FLAGS = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
"""XLA flags that keep one JAX program on one core."""
MIN_CACHED_COMPILE_SECONDS = 0.5
"""Programs that took less than this to compile are not written to the persistent cache."""

_configured = False


def cache_dir() -> Path:
    """This machine's cache of compiled JAX programs: $JAX_COMPILATION_CACHE_DIR, default
    ~/.cache/evodemo/jax."""
    return Path(os.environ.get("JAX_COMPILATION_CACHE_DIR") or Path.home() / ".cache" / "evodemo" / "jax").expanduser()


def configure() -> None:
    """Pin the process's numerics, bound XLA's threads and turn on the persistent compilation
    cache (once per process). NumericsError if portable numerics cannot be honoured here.

    The thread flags take effect only if JAX has not started its CPU backend yet, so call
    this before the first JAX computation (importing envs.jax_plant does).
    """
    global _configured
    if _configured:
        return
    flags = numerics.xla_flags(os.environ.get("XLA_FLAGS", ""))
    if "xla_cpu_multi_thread_eigen" not in flags:
        flags = f"{flags} {THREAD_FLAGS}"
    os.environ["XLA_FLAGS"] = flags.strip()
    import jax

    jax.config.update("jax_compilation_cache_dir", str(cache_dir()))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_CACHED_COMPILE_SECONDS)
    _configured = True
