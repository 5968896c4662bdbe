site_name: ladjax
site_description: Learning Assistance by Demonstration in JAX — sparse online GPs, online mixtures of experts and shared-control policies
repo_url: https://github.com/ladjax/ladjax
repo_name: ladjax/ladjax
edit_uri: ""
docs_dir: docs
site_dir: site
strict: true

# The API pages and the Performance page are generated at build time (docs/hooks.py).
hooks:
  - docs/hooks.py

exclude_docs: |
  hooks.py
  griffe_rst.py
  performance-log.md

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - navigation.footer
    - content.code.copy
    - search.suggest
  palette:
    - scheme: default
      primary: indigo
      accent: indigo

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Tutorials:
      - Streaming sparse online GP: tutorials/streaming-sogp.md
      - Online classification: tutorials/classification.md
      - OIESGP adaptation: tutorials/oiesgp.md
      - The mixture on Fig. 2: tutorials/mixture-fig2.md
      - The LAD policy: tutorials/lad-policy.md
      - The simulator: tutorials/simulator.md
      - Training on your own recordings: tutorials/own-recordings.md
      - Running live on hardware: tutorials/hardware.md
      - Running on a real chair: real-chair.md
  - Reproducing the paper: reproducing.md
  - Beyond the paper: beyond.md
  - Studies: study.md
  - The batched reproduction: results/reproduce.md
  - How it works:
      - Overview: how-it-works/index.md
      - Kernels over windows: how-it-works/kernels.md
      - Sparse online GP: how-it-works/sogp.md
      - Hyper-parameter adaptation: how-it-works/adaptation.md
      - Mixture of experts: how-it-works/mixture.md
      - The LAD policy: how-it-works/policy.md
      - Simulator: how-it-works/simulator.md
      - Real I/O: how-it-works/io.md
      - Layers and design: design.md
  - Performance: performance.md
  - API reference: api/index.md
  - Changelog: changelog.md

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - footnotes
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.highlight:
      anchor_linenums: true
  - pymdownx.inlinehilite
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

plugins:
  - search
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: google
            extensions:
              - docs/griffe_rst.py:RstToMarkdown
            docstring_options:
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_symbol_type_heading: true
            members_order: source
            merge_init_into_class: true
            show_signature_annotations: false
            separate_signature: true
            signature_crossrefs: false
            filters: ["!^_"]
            heading_level: 2
