site_name: kerrjax
site_description: Differentiable JAX analysis of multifingered hands (Kerr & Roth, IJRR 1986)
strict: true
exclude_docs: |
  griffe_public.py

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
  palette:
    - scheme: default
      toggle: {icon: material/weather-night, name: Dark mode}
    - scheme: slate
      toggle: {icon: material/weather-sunny, name: Light mode}

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.arithmatex:
      generic: true

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            extensions:
              # `from .x import y as y` re-exports are public (see the file).
              - docs/griffe_public.py:PublicRedundantAliases
            # Docstrings are plain Markdown (diffrax's `**Arguments:**` / `**Returns:**` style),
            # so griffe does not parse them into sections.
            docstring_style: null
            show_root_heading: false
            show_root_toc_entry: false
            show_submodules: false
            show_source: false
            show_bases: false
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            heading_level: 2
            # Render what each section's __init__.py re-exports (`from .x import y as y`).
            inherited_members: false

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Command line: cli.md
  - Design notes:
      - Reconstructions from the paper: design/paper-reconstructions.md
      - "Eq. 30": design/eq30-reconstruction.md
      - LP kernels: design/lp-kernels.md
      - Exact cones and grasp metrics: design/exact-cones.md
      - Grasp design: design/grasp-design.md
      - Working range of scales: design/working-range.md
      - Rolling solver: design/rolling-solver.md
      - Spatial workspaces: design/spatial-workspace.md
      - Sharding: design/sharding.md
      - "First calls: compile time": design/first-calls.md
  - API:
      - Core: api/core.md
      - "Section 1: grasp forces": api/grasp.md
      - "Section 2: rolling contact": api/rolling.md
      - "Section 3: workspaces": api/workspace.md
      - Plotting: api/plot.md
      - Saving and loading: api/io.md
  - Benchmarks: benchmarks.md
