# The documentation site: `make docs` builds it with `mkdocs build --strict` into site/,
# `make docs-serve` serves it. docs/reference/*.md are generated at build time by docs/gen/*.py.
site_name: calib
site_description: Calibration and design of experiments for LIGGGHTS DEM powder models
docs_dir: docs
site_dir: site
strict: true
# the generators of docs/reference/ are scripts of the build, not files of the site
exclude_docs: |
  /gen/

theme:
  name: material
  palette:
    scheme: default
  features:
    - navigation.sections
    - content.code.copy
    - search.suggest
    - search.highlight

plugins:
  - search
  - gen-files:
      scripts:
        - docs/gen/cli.py
        - docs/gen/experiment-file.py
        - docs/gen/observables.py
        - docs/gen/rig-api.py
  - table-reader
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            show_source: false
            show_root_heading: true
            members_order: source
            merge_init_into_class: true
            show_signature_annotations: true
            separate_signature: true

markdown_extensions:
  - admonition
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.tabbed:
      alternate_style: true
  - tables
  - attr_list
  - md_in_html
  - footnotes
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - mkdocs-click
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

extra_javascript:
  - javascripts/mathjax.js
  - https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js

# strict mode turns every one of these warnings into an error
validation:
  nav:
    omitted_files: warn
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    absolute_links: warn
    unrecognized_links: warn
    anchors: warn

nav:
  - Home: index.md
  - Tutorial:
      - Quickstart: tutorial/quickstart.md
      - Your own powder: tutorial/your-powder.md
  - Guides:
      - Experiment files: guide/experiment-files.md
      - Runs: guide/runs.md
      - Screening: guide/screening.md
      - Calibration: guide/calibration.md
      - Noise and posterior: guide/noise-and-posterior.md
      - Prediction: guide/prediction.md
      - Twin experiments: guide/twins.md
      - Dosing: guide/dosing.md
      - Coarse graining: guide/coarse-graining.md
      - Clusters: guide/clusters.md
  - Rigs:
      - The rigs: rigs/index.md
      - FT4: rigs/ft4.md
      - Compressibility: rigs/compressibility.md
      - Shear cell: rigs/shear-cell.md
      - Heap: rigs/heap.md
      - Dosing wheel: rigs/dosing-wheel.md
      - Contact: rigs/contact.md
      - Writing a rig: rigs/writing-a-rig.md
  - Reference:
      - Command line: reference/cli.md
      - Experiment file: reference/experiment-file.md
      - Observables: reference/observables.md
      - Rig API: reference/rig-api.md
  - Methods:
      - BFE: methods/bfe.md
      - Bond numbers: methods/bond-numbers.md
      - Time step: methods/timestep.md
      - Posterior: methods/posterior.md
      - Coarse graining: methods/coarse-graining.md
  - Benchmarks:
      - The benchmarks: benchmarks/index.md
      - backends: benchmarks/backends.md
      - calibration: benchmarks/calibration.md
      - coarse_grain: benchmarks/coarse_grain.md
      - coverage: benchmarks/coverage.md
      - dosing: benchmarks/dosing.md
      - dosing_posterior: benchmarks/dosing_posterior.md
      - eepa_settings: benchmarks/eepa_settings.md
      - eepa_stress: benchmarks/eepa_stress.md
      - faults: benchmarks/faults.md
      - ft4_corners: benchmarks/ft4_corners.md
      - ft4_presets: benchmarks/ft4_presets.md
      - heap_slope: benchmarks/heap_slope.md
      - grainlearning_side: benchmarks/grainlearning_side.md
      - identifiability: benchmarks/identifiability.md
      - identify: benchmarks/identify.md
      - joint: benchmarks/joint.md
      - pmeet_replay: benchmarks/pmeet_replay.md
      - replicates: benchmarks/replicates.md
      - screening: benchmarks/screening.md
      - runner: benchmarks/runner.md
      - shear_cell_friction: benchmarks/shear_cell_friction.md
      - validation: benchmarks/validation.md
  - Decisions: decisions.md
