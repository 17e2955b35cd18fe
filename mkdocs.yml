# The documentation site: `pip install -e ".[docs]"`, then `mkdocs serve` to read it, `mkdocs build --strict`
# as .ci/run does (a broken link, a stale API reference or a tutorial that fails stops the build).
site_name: ringsumo
site_description: Optimise autonomous-vehicle controllers on a ring road with an exact adjoint, validate them in SUMO
docs_dir: docs
site_dir: site
strict: true
# the hooks are the build's own code, not pages; notes/ holds developers' research notes (issue 29's SUMO drivers)
exclude_docs: |
  hooks/
  notes/
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  # one copy of a text shared by two pages (the README's intro on the home page, a study's table): a missing
  # file or section fails the build
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
  - pymdownx.highlight
validation:
  # every kind of link problem is a warning, and --strict turns warnings into a failed build
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
hooks:
  - docs/hooks/reference.py
  - docs/hooks/execute.py
plugins:
  - search
  # the one notebook, executed on every build (no cache: a notebook the code has broken fails the build, and
  # allow_errors false makes an exception in a cell a build error); every other page is plain Markdown
  - mkdocs-jupyter:
      include: ["tutorials/notebook.ipynb"]
      execute: true
      allow_errors: false
      cache: false
      include_source: true
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: null
            show_source: false
            show_root_heading: true
            members_order: source
            merge_init_into_class: true
            separate_signature: true
            show_signature_annotations: true
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Tutorials:
      - First steps in Python (executed): tutorials/first-steps.md
      - First steps in a notebook (executed): tutorials/notebook.ipynb
  - Guides:
      - Writing a scenario: guide/scenarios.md
      - Your own controller: guide/controllers.md
      - Finding the best controller: guide/optimisation.md
      - Sweeps: guide/sweeps.md
      - Validation in SUMO over seeds: guide/validation.md
      - Calibrating the drivers: guide/calibration.md
      - Reinforcement learning: guide/rl.md
      - Watching runs: watch.md
      - Contributing and tests: guide/contributing.md
  - Reference:
      - Python API: reference/api.md
      - Command line: reference/cli.md
      - Scenario fields: reference/scenario.md
      - Sweep files: reference/sweep.md
      - What the commands write: results.md
      - Code layout: reference/layout.md
  - Explanation:
      - The adjoint and its checks: explanation/adjoint.md
      - Why SUMO agrees to the bit: explanation/sumo-agreement.md
      - The integrator finding: explanation/integrator.md
      - Linear stability: explanation/stability.md
      - Energy in both simulators: explanation/energy.md
      - The safety layer: explanation/safety.md
  - Results:
      - The pipeline: results/pipeline.md
      - Energy against speed: results/energy.md
      - Robustness and ensembles: results/robustness.md
      - Training across driver models: results/robust-training.md
      - Calibration studies: results/calibration.md
      - PPO against the adjoint: results/rl.md
      - Robustness study, its output: robustness_study.md
      - Training across driver models, its output: robust_training_study.md
      - Training across driver models without the reaction time, its output: robust_training_krauss_study.md
      - Training across driver models with cut-ins, its output: robust_training_cutins_study.md
      - Training across driver models with cut-ins and the TTC term, its output: robust_training_cutins_ttc_study.md
      - Training across driver models with cut-ins, joined by CVaR, its output: robust_training_cutins_cvar_study.md
      - Training across driver models with cut-ins, CVaR of the regrets, its output: robust_training_cutins_regret_study.md
      - Training across driver models with cut-ins, the shortfall weight, its output: robust_training_cutins_shortfall_study.md
      - Training across driver models with cut-ins, the shortfall weight, inside the layer, its output: robust_training_cutins_shortfall_safety_study.md
      - Training across driver models with SUMO's EIDM, its output: robust_training_eidm_study.md
      - Training across driver models with SUMO's EIDM and the shortfall weight, its output: robust_training_eidm_shortfall_study.md
      - AVs per lane on two lanes, its output: lanes_av_count_study.md
      - AVs per lane on two lanes, (b) tuned inside the layer, its output: lanes_av_count_safety_study.md
      - Cut-ins in SUMO's two-lane ring, measured: cut_ins_measured.md
      - Training across driver models with the TTC term, its output: robust_training_ttc_study.md
      - Training against a search in SUMO, its output: robust_training_insumo_study.md
      - Training against a search in SUMO, with cut-ins in (b), its output: robust_training_insumo_cutins_study.md
      - Gradient growth: gradient_growth.md
      - Benchmarks: benchmarks.md
