site_name: crowdgrid
site_description: PettingZoo environments for safe robot navigation among people, with an RLlib training stack
repo_name: crowdgrid
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          # The repository root is the package root, so `make docs` links the subpackages under
          # build/docs-src/crowdgrid/ for the static collector to find the import names.
          paths: [build/docs-src]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            heading_level: 2

nav:
  - Home: index.md
  - Install: install.md
  - Environments:
      - Construction site (grid world): envs/construction_site.md
      - Crowd navigation: envs/crowd_nav.md
  - User guide:
      - Grid world: guide/gridworld.md
      - Crowd env: guide/crowd.md
      - Prediction, conformal, cost: guide/uncertainty.md
      - Training with RLlib: guide/training.md
      - Ablations and calibrated sets: guide/ablation.md
      - Crowd policy: guide/crowd_policy.md
  - API reference: api.md
  - Results:
      - results/index.md
      - Grid world throughput: results/gridworld-throughput.md
      - Grid-world training: results/grid-training.md
      - Grid-world ablation and calibrated sets: results/grid-ablation.md
      - Crowd baselines and throughput: results/crowd-baselines-throughput.md
      - "Seed baseline planners: 500 episodes": results/crowd-seed-planners.md
      - Learned predictor, coverage, overhead: results/uncertainty.md
      - Crowd policy training: results/crowd-policy.md
      - Crowd training against the seed's curve: results/crowd-training-seed-parity.md
      - Crowd training at the seed's SGD rate: results/crowd-training-sgd-steps.md
      - "Crowd training: the three variants at 2 M steps": results/crowd-training-variants.md
      - "Crowd training: the three variants at 5 M steps": results/crowd-training-5m.md
      - "Crowd training: lr ÷ 10 late in training": results/crowd-training-lr-decay.md
      - Dense-crowd study: results/crowd-dense-study.md
      - Reliability (kills, soak, config fuzz): results/reliability.md
