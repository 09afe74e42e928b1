"""The learners' module names from before their folders still import for a release, warning."""

import importlib
import subprocess
import sys

import pytest

from workloads.learners.moved import MOVED


@pytest.mark.parametrize("old", sorted(MOVED))
def test_an_old_module_name_imports_the_module_that_holds_it_now_with_a_deprecation_warning(old):
    sys.modules.pop(old, None)
    with pytest.warns(DeprecationWarning, match=f"{old} is now {MOVED[old]}"):
        module = importlib.import_module(old)
    assert module is importlib.import_module(MOVED[old])


def test_the_guides_old_import_lines_run_in_a_fresh_interpreter():
    code = (
        "from workloads.learners.lifecycle import PolicyStateAdapter, TrainingRun, train_with\n"
        "from workloads.learners.training_job import make_training_env\n"
        "from workloads.learners.bc_settings import BCSettings\n"
        "from workloads.learners.shared import lifecycle\n"
        "assert train_with is lifecycle.train_with\n"
    )
    strict = [sys.executable, "-W", "error::DeprecationWarning", "-c", code]
    out = subprocess.run(strict, capture_output=True, text=True)
    assert out.returncode != 0 and "is now workloads.learners.shared.lifecycle" in out.stderr
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]


def test_the_compiled_loader_s_old_name_gives_the_one_in_its_backend_s_folder_with_a_deprecation_warning():
    from workloads.learners.compiled import loading as compiled_loading
    from workloads.learners.shared import loading

    with pytest.warns(DeprecationWarning, match="is now workloads.learners.compiled.loading.load_compiled_agent"):
        old = loading.load_compiled_agent
    assert old is compiled_loading.load_compiled_agent


def test_a_name_loading_never_had_is_still_an_attribute_error():
    from workloads.learners.shared import loading

    with pytest.raises(AttributeError, match="has no attribute 'load_nothing'"):
        _ = loading.load_nothing
