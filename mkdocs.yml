site_name: iknap-env
site_description: A PettingZoo benchmark of bandwidth-constrained observation sharing for multi-robot warehouse navigation
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - content.code.copy
    - navigation.sections
markdown_extensions:
  - tables
  - admonition
  - attr_list
  - md_in_html
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.details
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
nav:
  - Home: index.md
  - Installation: install.md
  - Environment: environment.md
  - TorchRL: torchrl.md
  - BenchMARL: benchmarl.md
  - Scenarios and world versions: scenarios.md
  - Selectors: selectors.md
  - Benchmark: benchmark.md
  - Extending: extending.md
  - Reproducing the paper: reproducing.md
  - Learned selectors: learned.md
  - Speed: performance.md
  - Limitations: limitations.md
  - Design notes: design.md
  - Tests: testing.md
  - API: api.md
validation:
  links:
    anchors: warn
