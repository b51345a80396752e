site_name: offsetquad
site_description: A quadrotor with a load suspended from an offset — dynamics and geometric control with a Rust core
docs_dir: docs
site_dir: site
theme:
  name: material
  features: [navigation.sections, content.code.copy]
nav:
  - Home: index.md
  - Reproducing the paper: reproduction.md
  - Figures: figures.md
  - Specification:
      - Equations: spec/equations.md
      - Control: spec/control.md
      - Python API contract: spec/api.md
  - API reference:
      - offsetquad: api/offsetquad.md
      - Native core: api/core.md
      - Plotting: api/plotting.md
      - Animation: api/animation.md
      - MuJoCo model: api/mjcf.md
      - Gymnasium: api/envs.md
      - Sweeps: api/sweep.md
      - Trajectories: api/trajectories.md
      - Benchmarks: api/benchmarks.md
markdown_extensions:
  - pymdownx.snippets:
      base_path: ['.']
      check_paths: true
  - tables
  - admonition
  - toc:
      permalink: true
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [python]
          options:
            show_source: false
            docstring_style: numpy
            members_order: source
