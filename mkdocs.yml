site_name: metacap-sim
site_description: Reduced-order simulation of snapping metacaps, gas chambers, channels and actuators
docs_dir: docs
exclude_docs: |
  gen_pages.py
  sphinx_roles.py
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
nav:
  - Getting started: index.md
  - Guides:
      - Your own P–V data: guide/data.md
      - Model levels and which to use: guide/models.md
      - Scenes and networks: guide/scenes.md
      - Model your own device: guide/own_device.md
      - Geometry and design landscapes: guide/design.md
      - Calibration to a measured trace: guide/calibration.md
      - Speed against accuracy: guide/speed.md
      - Physics conventions: guide/physics.md
  - Reference:
      - Scene files: reference/scene.md
      - Command line: reference/cli.md
      - Python API: reference/api.md
  - Studies:
      - Chamber volume: studies/chamber_volume.ipynb
      - Gripper dynamics: studies/gripper_dynamics.ipynb
      - Oscillating valve: studies/valve_frequency.ipynb
      - Swimmer: studies/swimmer.ipynb
      - Swimmer with its channel: studies/swimmer_channel.ipynb
      - Design landscapes: studies/design_landscape.ipynb
      - Calibration to a measured trace: studies/calibration.ipynb
      - Cap geometry: studies/cap_geometry.ipynb
      - Reading of Fig. 1c in 3-D: studies/metacap_reading.ipynb
      - Passive gripper: studies/passive_gripper.ipynb
plugins:
  - search
  - gen-files:
      scripts:
        - docs/gen_pages.py
  - mkdocs-jupyter:
      execute: false  # the notebooks come executed from docs/gen_pages.py
      include: ["studies/*.ipynb"]
      allow_errors: false
  - mkdocstrings:
      handlers:
        python:
          options:
            docstring_style: sphinx
            extensions:
              - docs/sphinx_roles.py:SphinxRoles  # :class:`X` and the like as links
            show_source: false
            show_root_heading: true
            members_order: source
markdown_extensions:
  - admonition
  - tables
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.superfences
extra_javascript:  # MathJax served with the site (docs/gen_pages.py), no CDN
  - javascripts/mathjax.js
  - javascripts/mathjax/tex-mml-chtml.js
