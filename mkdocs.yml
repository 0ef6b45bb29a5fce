site_name: lamp
site_description: >-
  Language reward modulated pretraining (LAMP) for robot RL: pybullet Panda envs, VLM rewards,
  agents and the paper's comparison of pretraining arms.
docs_dir: docs
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - navigation.indexes
    - content.code.copy
    - search.suggest
hooks:
  - docs/hooks.py  # <!-- lamp-report PATH --> lines: tables from result files; docstring roles
exclude_docs: |
  hooks.py
  results/**/final_success.md
markdown_extensions:
  - admonition
  - pymdownx.details
  - tables
  - attr_list
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: null
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            heading_level: 2
            show_signature_annotations: true
            separate_signature: true
nav:
  - Home: index.md
  - Environments: envs.md
  - Language rewards: rewards.md
  - Agents:
      - feature-SAC: agents/feature-sac.md
      - MWM + Plan2Explore: agents/mwm.md
      - Stable-Baselines3 and PPO: agents/sb3.md
  - The experiment: experiment.md
  - CLI: cli.md
  - Results:
      - results/index.md
      - The quick preset: results/quick.md
      - The small grid: results/small_experiment.md
      - Small grid, critics trained: results/small_critics_trained.md
      - The grasp grid: results/grasp_experiment.md
      - The grasp grid's ablations: results/grasp_ablations.md
      - Finetuning protocols: results/finetune_protocols.md
      - The pretraining curve: results/pretraining_curve.md
      - feature-SAC on eight tasks: results/feature_sac_table.md
      - Grasping levers: results/grasping.md
      - Fewer updates per step: results/quick_train_freq.md
      - MWM investigation: results/mwm.md
      - MAE design: results/mae_design.md
      - sheeprl DreamerV3 check: results/sheeprl_check.md
      - Built-in reward model: results/builtin_reward.md
      - Performance: results/performance.md
  - Development: development.md
  - API reference:
      - lamp_envs: api/envs.md
      - lamp_rewards: api/rewards.md
      - lamp_agents: api/agents.md
validation:  # with strict: true, a broken link or anchor fails the build
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
