site_name: scara-pdm
site_description: Current-based predictive maintenance of a MuJoCo-simulated SCARA robot
repo_name: scara-pdm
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
  - Getting started: getting-started.md
  - User guide:
      - The environment: environment.md
      - The signal chain and its physics: signal-chain.md
      - Predictors and the study: predictors.md
      - The health estimator: health-estimator.md
      - Your own current logs: own-logs.md
      - Maintenance agents: agents.md
      - Rerun replays: rerun.md
      - Distributed tuning: distributed-tuning.md
      - Running on a cluster: cluster.md
  - Benchmarks and results: benchmarks.md
  - Run log of the maintenance agent: maintenance_agent_runs.md
  - API reference:
      - scara_gym: api/scara_gym.md
      - predictors: api/predictors.md
      - agents: api/agents.md
  - Changelog: changelog.md
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: [.]
      check_paths: true
      dedent_subsections: true
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: null
            show_source: false
            show_root_heading: true
            show_submodules: true
            members_order: source
            filters: ["!^_"]
            heading_level: 2
            show_signature_annotations: true
            separate_signature: true
