site_name: tendency
site_description: Safe, self-evolving decision-making and control of autonomous vehicles — a learned driving tendency steering a constrained NMPC
repo_name: tendency
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
nav:
  - Home: index.md
  - Python API: api.md
  - API reference: reference.md
  - Command line: cli.md
  - Results in full: results.md
  - Reproducing the paper: reproduce.md
  - Design: design.md
  - Learning: learning.md
  - Reward: reward.md
  - Scenarios: scenarios.md
  - Curves, on-ramps, lane drops: roads.md
  - Stress and falsification: stress.md
  - SAC end-to-end baseline: e2e.md
  - Peer planners: peers.md
  - Results and history: history.md
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            show_signature_annotations: true
            members_order: source
            filters: ["!^_"]
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
  - pymdownx.superfences
