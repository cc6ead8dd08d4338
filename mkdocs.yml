# The documentation site: docs/ as its pages and an API reference drawn from the docstrings
# (mkdocstrings). `mkdocs build --strict` is a test (tests/test_docs_site.py): a broken reference fails.
site_name: vibsand
site_description: Batched ensemble simulator for the Eggers-Riecke continuum model of vertically vibrated sand
docs_dir: docs
theme:
  name: material
nav:
  - Home: index.md
  - Model and numerics:
      - model.md
      - solver.md
      - accuracy.md
  - Using it:
      - python.md
      - theory.md
      - scenes.md
      - hdf5.md
      - scale-out.md
  - Results:
      - scans.md
      - gallery.md
      - radial-oscillon.md
      - oscillons.md
  - Engineering:
      - architecture.md
      - performance.md
      - reliability.md
  - API reference: api.md
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          options:
            docstring_style: null
            show_source: false
            members_order: source
            show_root_heading: true
            heading_level: 2
validation:
  # docs/ links to the README and the examples beside it, which are not pages of the site
  links:
    not_found: info
    unrecognized_links: info
    absolute_links: info
markdown_extensions:
  - tables
  - toc:
      permalink: true
