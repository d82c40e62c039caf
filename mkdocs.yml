site_name: railgym
site_description: Gymnasium environments for wheel-rail re-adhesion control with a Kalman filter in the observation pipeline
copyright: railgym contributors, MIT License
docs_dir: docs
site_dir: site
strict: true
exclude_docs: |
  _griffe/

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - User guide:
      - The environment: environment.md
      - Scenarios: scenarios.md
      - Controllers and the predictor protocol: controllers.md
      - Bring your own controller, policy or scenario: bring-your-own.md
      - Training: training.md
      - The benchmark and its metrics: benchmark.md
  - Design:
      - Design document: design.md
      - Tuning notes: tuning.md
  - API reference:
      - railgym.envs: api/envs.md
      - railgym.physics: api/physics.md
      - railgym.estimation: api/estimation.md
      - railgym.evaluation: api/evaluation.md
      - agents: api/agents.md
  - Changelog: changelog.md

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
  - pymdownx.arithmatex:
      generic: true

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            extensions:
              - docs/_griffe/rst_docstrings.py:RstDocstrings
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            merge_init_into_class: true
            filters: ["!^_", "^__init__$"]
            heading_level: 2
            show_if_no_docstring: false
            docstring_options:
              warn_unknown_params: false

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
