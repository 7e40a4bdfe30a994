# The documentation site: `bash scripts/docs.sh` (generated reference pages, then
# `mkdocs build --strict`: a broken link, a missing page or any warning fails). MkDocs
# over Sphinx: the pages are the README's Markdown as it was, and mkdocstrings renders the
# core's docstrings (Google-ish plain text) without reST.
site_name: fwfr_takeoff
site_description: Balance a flapping-wing robot on a branch before take-off (ROS 2 Jazzy)
docs_dir: docs
site_dir: site
strict: true
theme:
  name: readthedocs
  navigation_depth: 3
validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn
markdown_extensions:
  - tables
  - toc:
      permalink: true
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            show_source: false
            show_root_heading: true
            members_order: source
            docstring_style: null
            filters: ["!^_"]
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Concepts:
      - The node graph: concepts/graph.md
      - Logs: concepts/logs.md
      - Control on the prototype: concepts/control.md
      - The loop that runs: concepts/loop.md
  - How-to guides:
      - The bench and bring-up: howto/bench.md
      - The firmware and the Nucleo port: howto/firmware.md
      - Identify the robot: howto/identify.md
      - Studies on a cluster and the gain search: howto/studies.md
      - Faults: howto/faults.md
  - Reference:
      - Commands: reference/commands.md
      - Parameters: reference/parameters.md
      - Configuration files: reference/configuration.md
      - The serial protocol: reference/protocol.md
      - Python API of the core: reference/api.md
  - Evidence:
      - The paper and what this project found: evidence/paper.md
      - The comparison on the prototype: evidence/comparison.md
      - Performance: evidence/performance.md
  - Development: development.md
  - Not done yet: limitations.md
