# The docs site: `.venv/bin/mkdocs serve` to read it locally, `.venv/bin/mkdocs build --strict`
# to check it (warnings are errors). The pages are under docs/; the API pages are generated from
# the packages' numpydoc docstrings by mkdocstrings; docs/generated/ holds the figures that the
# measuring tools write (tools/test_report.py, tools/mutation.py), included with
# pymdownx.snippets, whose paths are relative to this folder.
site_name: formation-hil
site_description: MAVLink hardware-in-the-loop bridge for fixed-wing formation flight with bifurcating potential fields (AIAA 2010)
copyright: Copyright (c) 2026 the formation-hil authors (MIT)
docs_dir: docs
site_dir: site
strict: true
exclude_docs: |
  generated/

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.details
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: numpy
            show_root_heading: true
            show_root_full_path: true
            heading_level: 2
            members_order: source
            show_source: false
            show_submodules: false
            filters: ["!^_"]
            merge_init_into_class: true
            show_signature_annotations: true
            separate_signature: true

validation:
  nav:
    omitted_files: warn
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn

nav:
  - Home: index.md
  - User guide:
      - Quick start: guide/quickstart.md
      - The fleet file: guide/fleet-file.md
      - The real-time bench: guide/bench.md
      - Lockstep: guide/lockstep.md
      - The real-time ground station: guide/ground-station.md
      - The emulated autopilot: guide/firmware-model.md
      - The radio link: guide/radio-link.md
      - Signing: guide/signing.md
      - Reliability and security: guide/reliability.md
      - Scripted faults: guide/faults.md
      - Campaigns: guide/campaigns.md
      - Real airframes: guide/real-airframes.md
      - The live web view: guide/web-view.md
      - MAVProxy and MAVSDK: guide/ground-software.md
      - Troubleshooting: guide/troubleshooting.md
  - Design:
      - How it is built: design/architecture.md
      - Choices the paper leaves open: design/paper-choices.md
      - Contributing: contributing.md
  - Results:
      - The paper scenario: results/paper-scenario.md
      - The paper over its own radio: results/paper-radio.md
      - The field onboard: results/paper-radio-onboard.md
      - Benchmarks: results/benchmarks.md
      - Validation: results/validation.md
      - Mutation testing: mutation.md
  - API reference:
      - gcs: api/gcs.md
      - firmware_model: api/firmware_model.md
      - firmware_model.world: api/world.md
      - firmware_model.sensors: api/sensors.md
      - firmware_model.firmware: api/firmware.md
      - firmware_model.autopilots: api/autopilots.md
      - link: api/link.md
      - hil: api/hil.md
  - Changelog: changelog.md
  - License: license.md
