"""The learners' module names from before their folders (issue 41), kept for one release: an
import of an old name warns (DeprecationWarning, naming the new one) and gives the module that
now holds it, so that a learner or a script written against the guides of that time still runs.
Only the names the guides and the API reference gave are kept; the next release drops them."""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
import warnings

MOVED = {
    "workloads.learners.lifecycle": "workloads.learners.shared.lifecycle",
    "workloads.learners.training_job": "workloads.learners.shared.training_job",
    "workloads.learners.keep_best": "workloads.learners.shared.keep_best",
    "workloads.learners.loading": "workloads.learners.shared.loading",
    "workloads.learners.bc": "workloads.learners.torch_only.bc",
    "workloads.learners.bc_settings": "workloads.learners.torch_only.bc_settings",
    "workloads.learners.jax_backend": "workloads.learners.compiled.backend",
}
"""Old module name -> the module that holds it now."""


class _OldName(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Finds an old name of MOVED and loads it as the module of its new name."""

    def find_spec(self, fullname, path=None, target=None):
        if fullname not in MOVED:
            return None
        return importlib.machinery.ModuleSpec(fullname, self)

    def create_module(self, spec):
        new = MOVED[spec.name]
        warnings.warn(
            f"{spec.name} is now {new}; import that, the old name goes in the next release",
            DeprecationWarning,
            stacklevel=2,
        )
        return importlib.import_module(new)

    def exec_module(self, module) -> None:
        """The new module ran when it was imported."""


def keep_old_names() -> None:
    """Let the old names of MOVED import (once a process)."""
    if not any(isinstance(finder, _OldName) for finder in sys.meta_path):
        sys.meta_path.append(_OldName())
