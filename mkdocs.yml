site_name: partcb
site_description: Partitioned Craig-Bampton model reduction for structural control (Liu & Onoda)
repo_name: partcb
docs_dir: docs
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy

nav:
  - Home: index.md
  - Command line: cli.md
  - Exit statuses: exit-status.md
  - Python API: python-api.md
  - Control-grade evidence: evidence.md
  - The paper, reproduced: paper.md
  - Scale and cluster: cluster.md
  - Performance: performance.md
  - Theory: theory.md
  - Architecture: architecture.md
  - API reference: reference.md

# Pages that other work adds before they are put in the nav: no warning for them.
not_in_nav: |
  /*.md

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences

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
            filters: ["!^_"]
            heading_level: 2
