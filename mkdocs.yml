site_name: auvcosim
site_description: FMI/SSP co-simulation of the adaptive unfalsified AUV controller
docs_dir: docs
site_dir: build/site
strict: true
exclude_docs: |
  hooks.py
  images/tracking.py
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
hooks:
  - docs/hooks.py
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - toc.follow
  palette:
    - scheme: default
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            members_order: source
            show_if_no_docstring: false
            filters: ["!^_"]
markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.details
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
nav:
  - Home: index.md
  - Installing: install.md
  - Getting started: getting-started.md
  - The FMUs: fmus.md
  - FMI 3.0 and platforms: fmi3-and-platforms.md
  - Using the FMUs in other tools:
      - Overview: howtos/index.md
      - FMPy: howtos/fmpy.md
      - Open Simulation Platform (libcosim): howtos/libcosim.md
      - ecos: howtos/ecos.md
      - Simulink: howtos/simulink.md
      - Dymola: howtos/dymola.md
      - OpenModelica: howtos/openmodelica.md
  - SSP and variants: ssp.md
  - Scenarios and the baseline: scenarios.md
  - Running, results and exit codes: running.md
  - Command-line reference: cli.md
  - Command-line notes: cli-notes.md
  - Python API:
      - Overview: api.md
      - Reference: api-reference.md
  - Campaigns and clusters: campaigns.md
  - The study: study.md
  - Reports: reports.md
  - Verification and certified bounds: verification.md
  - Reliable runs: robustness.md
  - Reliability and the fault model: reliability.md
  - The paper: paper.md
  - Beyond the paper: beyond.md
  - Architecture: architecture.md
  - Testing: testing.md
  - Performance: performance.md
  - Measurements:
      - 2026-12-19 benchmarks: measurements/2026-12-19.md
  - Changelog: changelog.md
