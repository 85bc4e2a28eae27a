# The documentation site: `mkdocs build --strict` (tests/test_docs.py builds it
# into a temporary folder; `mkdocs serve` shows it while editing).
# MkDocs rather than Sphinx: the pages are the Markdown the README and
# docs/design.md were already written in (GitHub shows them as they are, and the
# tests read their code blocks), one plain config, and mkdocstrings renders
# the API reference from the docstrings without importing the package.
site_name: AUV 2-SM co-simulation
site_description: Second-order sliding-mode AUV tracking (Bartolini & Pisano) as FMI co-simulation components
docs_dir: docs
site_dir: build/site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Scenario files: scenarios.md
  - Co-simulation and derivatives: cosimulation.md
  - Studies and sweeps: studies.md
  - Campaigns and Dask: campaigns.md
  - SSP: ssp.md
  - The FMUs in other tools: other-tools.md
  - Reliability: reliability.md
  - Benchmarks: benchmarks.md
  - Design: design.md
  - Changing the code: changing-the-code.md
  - API reference: api.md
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            extensions:
              - docs/_ext/docstrings.py:SphinxMarkup
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
exclude_docs: |
  _ext/
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
