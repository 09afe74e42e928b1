"""The quick study's findings and agents, shown on getting started (docs/getting-started.md)."""

from __future__ import annotations

from orchestrator.results_pages.cells import study_agents, study_findings
from orchestrator.results_pages.engine import PageTable

STUDY = "quick"
"""The quick study: `evodemo run` on configs/quick.yaml with --final."""

TABLES = (
    PageTable(
        "quick-findings",
        (STUDY,),
        f"the paper's findings in `evodemo report results/{STUDY}` (final seeds)",
        study_findings(STUDY),
    ),
    PageTable(
        "quick-agents",
        (STUDY,),
        f"the agents table of `evodemo report results/{STUDY}` (final seeds)",
        study_agents(STUDY),
    ),
)

FIGURES = ()
