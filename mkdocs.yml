site_name: bitrate-etc
site_description: Event-triggered control of linear systems under bounded bit rates (Tallapragada & Cortés)
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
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
            merge_init_into_class: true
            show_signature_annotations: true
            separate_signature: true
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - Quickstart: quickstart.md
  - "Tutorial: size the channel": tutorial-size-the-channel.md
  - The experiment file: experiment-file.md
  - Command line: cli.md
  - Comparing loops: compare.md
  - Sweeps: sweeps.md
  - The network: network.md
  - Reliability: reliability.md
  - Reproduction: reproduction.md
  - Numerics: numerics.md
  - Performance: performance.md
  - Architecture: architecture.md
  - Theory:
      - The modal quantizer: theory/modal-quantizer.md
      - The timing scheme: theory/timing-scheme.md
  - API reference:
      - api/index.md
      - Design: api/design.md
      - Simulation and results: api/simulation.md
      - Experiment files: api/experiment.md
      - Plants and channels: api/plant-channel.md
      - Coding schemes: api/coding.md
      - The paper's bounds and rates: api/bounds.md
      - Comparison and baseline: api/comparison.md
      - Files: api/export.md
      - Errors: api/errors.md
