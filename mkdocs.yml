# The documentation site: `mkdocs serve` to read it while editing, `mkdocs build --strict` to
# build it into build/site (tests/test_docs_site.py builds it the same way). The reference pages
# under docs/reference/ are written by `python -m orchestrator.docs_reference`.
site_name: evodemo
site_description: GA demonstrations for reinforcement learning on an industrial sorting plant, orchestrated on Ray
site_dir: build/site
docs_dir: docs
strict: true

theme:
  name: material
  # The system's fonts, not Google's: the site is read offline and on closed networks, and a
  # page must load nothing from another host.
  font: false
  features:
    # No navigation.sections: each section of the side navigation (Concepts, Guides, Reference,
    # Results) is a collapsed entry that opens on a click, and the page's own section opens by itself.
    - navigation.top
    - navigation.footer
    - search.highlight
    - content.code.copy
  palette:
    - scheme: default
      toggle:
        icon: material/brightness-7
        name: dark mode
    - scheme: slate
      toggle:
        icon: material/brightness-4
        name: light mode

extra_css:
  - stylesheets/extra.css

plugins:
  - search
  # The Python API pages (docs/reference/api-*.md) are rendered from the docstrings, read from the
  # source (griffe; nothing is imported): each `::: module` shows the names of its __all__ (filters: public).
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: null
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            heading_level: 2
            members_order: source
            show_if_no_docstring: true
            merge_init_into_class: true
            show_signature_annotations: true
            separate_signature: true
            show_symbol_type_heading: true
            show_symbol_type_toc: true
            filters: public

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Concepts:
      - The sorting plant: concepts/plant.md
      - Demonstrations and the store: concepts/demonstrations.md
      - The learners: concepts/learners.md
      - Runs and statistics: concepts/runs-and-statistics.md
      - Seed sets and the final seeds: concepts/final-seeds.md
  - Guides:
      - Writing configs: guides/configs.md
      - A study on a Ray cluster: guides/cluster.md
      - Object storage: guides/object-storage.md
      - Tuning: guides/tuning.md
      - Adding a learner: guides/adding-a-learner.md
      - Compare your learner against ours: guides/compare-your-learner.md
      - Adding a teacher: guides/adding-a-teacher.md
      - Adding a question: guides/adding-a-question.md
      - The store from pandas, DuckDB, Ray Data, imitation and Minari: guides/store-from-python.md
      - Resuming long runs: guides/resuming.md
  - Reference:
      - Command line: reference/cli.md
      - Config: reference/config.md
      - Demonstration store: reference/store.md
      - Code layout: reference/layout.md
      - "Python API: the plant": reference/api-envs.md
      - "Python API: the demonstration store": reference/api-store.md
      - "Python API: learners and training": reference/api-learners.md
      - "Python API: run statistics": reference/api-statistics.md
      - "Python API: results folders": reference/api-results.md
  - Results:
      - The replicated study: results/index.md
      - "Question 1: the paper's six findings": results/question-1.md
      - "Question 2: why DQNRB differed": results/question-2.md
      - "Question 3: bcpi against PPOBC": results/question-3.md
      - "Question 4: learners beyond the paper": results/question-4.md
      - "Question 5: a better teacher?": results/question-5.md
      - "Question 6: where the student stands": results/question-6.md
      - "Question 7: every learner tuned": results/question-7.md
      - The teachers and the tuned GA: results/teachers.md
      - "The two backends: SB3 and JAX": results/backends.md
  - Performance: performance.md
  - Reproducibility: reproducibility.md
  - Reliability: reliability.md
  - Security: security.md
