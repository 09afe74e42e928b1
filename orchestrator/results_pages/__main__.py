"""`python -m orchestrator.results_pages [--check]`: as `evodemo results tables [--check]`."""

import sys

from orchestrator.results_pages.catalogue import main

sys.exit(main(sys.argv[1:]))
