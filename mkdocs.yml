site_name: nop
site_description: Delay-compensating predictor feedback with neural operators; a Rust core with a Python API.
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
markdown_extensions:
  - tables
  - admonition
  - attr_list
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
hooks:
  - scripts/docs_results.py
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [python]
          options:
            docstring_style: google
            docstring_options:
              # rollouts' docstring documents related parameters together ("a, b: ...")
              warn_unknown_params: false
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            filters: ["!^_"]
            heading_level: 3
            show_signature_annotations: true
            separate_signature: true
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
nav:
  - Home: index.md
  - Guide:
      - Install: guide/install.md
      - The delayed loop: guide/delayed-loop.md
      - Your own loop: guide/own-loop.md
      - C and C++: guide/c-abi.md
      - Predictors: guide/predictors.md
      - Inference paths: guide/inference.md
      - The plant is not the model: guide/plant-model.md
      - Under a wrong model: guide/adaptation.md
      - The delay nobody knows exactly: guide/unknown-delay.md
      - Your own robot: guide/own-robot.md
      - Other systems and varying delays: guide/other-systems.md
      - MuJoCo as the plant: guide/mujoco.md
      - ROS 2: guide/ros2.md
      - Gymnasium: guide/gymnasium.md
      - Past one machine: guide/distributed.md
      - Faults and recovery: guide/faults.md
      - Errors and limits: guide/errors.md
  - Reference:
      - Python API: reference/api.md
      - Options: reference/options.md
      - File formats: reference/formats.md
      - Rust API: reference/rust.md
  - Results:
      - Overview: results/index.md
      - The paper's experiment: results/demo.md
      - Accuracy against latency: results/pareto.md
      - The envelope and the guard: results/envelope.md
      - Model mismatch: results/mismatch.md
      - The delay nobody knows: results/delays.md
      - Benchmarks: results/benchmarks.md
      - Shipped models: results/models.md
      - The training budget: results/training-budget.md
      - Operator latency: results/operators.md
