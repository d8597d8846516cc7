site_name: pmol
site_description: "Physical-Model-Oriented Learning: a UAV learns its feedforward from the flights of other UAVs"
repo_url: ""
docs_dir: docs
site_dir: site
strict: true
theme:
  name: mkdocs
  navigation_depth: 3
nav:
  - Home: index.md
  - User guide: guide.md
  - The Python path: python.md
  - Learning from real flights: real-flights.md
  - Flights and their files: flights.md
  - Scenario files: scenarios.md
  - Your logs:
      - Crazyflie: crazyflie.md
      - ROS 2: ros2.md
      - PX4: px4.md
      - ArduPilot: ardupilot.md
  - Scenario reference: scenario.md
  - The laws, the guard and convergence: laws.md
  - Trial-to-trial ILC: ilc.md
  - Studies: studies.md
  - Live flights: live.md
  - Reports and figures: figures.md
  - Conventions and layout: layout.md
  - Tutorial: tutorial.md
  - Python API: api.md
hooks:
  - docs/hooks.py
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
            show_signature_annotations: false
            members_order: source
            heading_level: 3
            filters: ["!^_"]
            show_if_no_docstring: false
markdown_extensions:
  - toc:
      permalink: true
  - admonition
  - tables
  - fenced_code
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
exclude_docs: |
  hooks.py
  scenario_reference.py
  __pycache__/
