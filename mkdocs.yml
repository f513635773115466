site_name: ncs-cosim
site_description: Co-simulation of wireless networked control systems
docs_dir: docs
theme:
  name: mkdocs
strict: true
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
exclude_docs: |
  gen_reference.py
  figures/*_v1.png
nav:
  - Home: index.md
  - Guide:
      - Getting started: getting-started.md
      - Bringing your own plant: plants.md
      - The experiment file: experiment-file.md
      - The network: network.md
      - The cross-layer adaptation: adaptation.md
      - Traces, replay and live view: traces.md
      - Sweeps and Dask: sweeps.md
      - Performance and limits: performance.md
  - Reference:
      - Experiment and sweep files: reference/experiment.md
  - Science:
      - The model and the paper: science/model.md
      - Validation: science/validation.md
      - Findings: science/findings.md
      - Results beside the paper's: results.md
markdown_extensions:
  - toc:
      permalink: true
  - tables
  - fenced_code
