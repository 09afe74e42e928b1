"""The API reference (docs/reference/api-*.md): each module it renders says what is public in
`__all__`, and every public name has a docstring, read from the source as mkdocstrings reads it."""

from __future__ import annotations

import re
from pathlib import Path

import griffe
import pytest

ROOT = Path(__file__).resolve().parent.parent
API_PAGES = sorted((ROOT / "docs" / "reference").glob("api-*.md"))
RENDERED = re.compile(r"^::: (?P<identifier>[\w.]+)\s*$", re.MULTILINE)


def rendered_identifiers() -> list[str]:
    return [match["identifier"] for page in API_PAGES for match in RENDERED.finditer(page.read_text())]


MODULES = rendered_identifiers()
"""The pages render whole modules: what each shows is its `__all__`."""


@pytest.fixture(scope="module")
def code():
    """The project's packages as mkdocstrings reads them: from the source, imported names followed."""
    loader = griffe.GriffeLoader(search_paths=[str(ROOT)])
    for package in ("envs", "workloads", "orchestrator"):
        loader.load(package)
    loader.resolve_aliases(external=False)
    return loader.modules_collection


def test_the_reference_renders_envs_the_store_the_registry_the_statistics_and_results_folders():
    for module in ("envs", "orchestrator.store", "workloads.learners.registry", "orchestrator.results_export"):
        assert module in MODULES
    assert {"workloads.evaluation.run_statistics", "workloads.learners.shared.training_job"} <= set(MODULES)


def test_the_reference_renders_whole_modules(code):
    for identifier in MODULES:
        assert code[identifier].is_module, f"{identifier}: render its module, whose __all__ says what is public"


@pytest.mark.parametrize("module", MODULES)
def test_every_public_name_of_a_rendered_module_has_a_docstring(module, code):
    obj = code[module]
    public = obj.exports
    assert public, f"{module} says what is public in __all__"
    undocumented = []
    for name in public:
        member = obj.members.get(name)
        target = member.final_target if member is not None and member.is_alias else member
        if target is None or not (target.docstring and target.docstring.value.strip()):
            undocumented.append(name)
    assert not undocumented, f"{module}: public names without a docstring: {', '.join(undocumented)}"
