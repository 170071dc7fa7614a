site_name: snakemj
site_description: Energy-optimal serpenoid gaits of a planar n-link snake robot, with MuJoCo and an analytic model
docs_dir: docs
# Under build/, which git ignores.
site_dir: build/site
theme:
  name: readthedocs
  # highlight.js would be fetched from a CDN when a page is viewed; plain code blocks keep
  # the built site readable offline.
  highlightjs: false
# The API reference (api.md) is generated from the docstrings by mkdocstrings.
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            heading_level: 3
            members_order: source
            show_if_no_docstring: false
            filters: ["!^_"]
markdown_extensions:
  - tables
  - toc:
      permalink: false
# Every link, anchor and nav entry is checked by `mkdocs build --strict` (tests/test_docs.py).
validation:
  nav:
    omitted_files: warn
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn
# Diataxis: a tutorial to start, how-to guides for tasks, reference, and explanation.
nav:
  - Overview: index.md
  - Tutorial: tutorial.md
  - How-to:
      - Your robot's optimal gait: your-robot.md
      - Running on a cluster: cluster.md
      - Coulomb friction: coulomb-friction.md
      - Reproducing the report: reproduction.md
      - Learning environments: envs.md
      - Gait families beyond the serpenoid: families.md
  - Reference:
      - Command line: cli.md
      - Python API: api.md
  - Explanation:
      - The model: model.md
      - Measurement: measurement.md
      - Validation: validation.md
      - Performance: performance.md
