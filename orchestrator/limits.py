"""Limits of the command line's counts that its help states, in a module that imports nothing,
so that `evodemo --help` loads no config machinery (orchestrator.config re-exports them)."""

MAX_HORIZON = 10_000
"""Steps per episode at most (a hundred times the paper's 100): every demonstration stores its
horizon's transitions, every benchmark row its rewards and actions."""
MAX_TRIALS = 10_000
"""Trials of a study at most: Ray Tune keeps every trial's results, Optuna's TPE looks at all of
them for each new suggestion."""
MAX_CONCURRENCY = 1_000
"""Trials running at once at most (each one Ray actor and CPU)."""
