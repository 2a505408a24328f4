site_name: granular-hammer
site_description: Differentiable multi-impact penetration model of a cylinder hammered into sand, with Bayesian inference of its drag prefactors
repo_url: https://github.com/granular-hammer/granular-hammer
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
hooks:
  - docs/hooks.py
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
            show_source: false
            show_root_heading: false
            show_root_toc_entry: false
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: false
            heading_level: 3
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Conventions: conventions.md
  - The model and its laws: model.md
  - Inference and diagnostics: inference.md
  - The paper's analysis: analysis.md
  - Commands: commands.md
  - Data format: data-format.md
  - Virtual experiments: virtual-experiments.md
  - Benchmarks: benchmarks.md
  - Design notes: design-notes.md
  - Notebooks:
      - notebooks/index.md
      - notebooks/01_quick_start.md
      - notebooks/02_paper_figures.md
      - notebooks/03_confinement.md
      - notebooks/04_virtual_experiments.md
  - Package layout: layout.md
  - API reference:
      - api/index.md
      - api/top.md
      - api/physics.md
      - api/data.md
      - api/inference.md
      - api/analysis.md
      - api/viz.md
      - api/dem.md
      - api/cli.md
