# The docs site: the pages of docs/, the API reference from the docstrings (mkdocstrings),
# MDL highlighted by mdl's own Pygments lexer (the `mdl` entry point, mdl/lang/lexer.py).
# `pip install -e '.[docs]'` then `mkdocs build --strict` (as .ci/run does) or `mkdocs serve`.
site_name: mdl
site_description: Learn optimal multi-modal control programs (Mehta & Egerstedt, HSCC 2005)
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  font: false          # no fonts fetched from elsewhere: the site is whole offline
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
  palette:
    - scheme: default
      toggle: { icon: material/brightness-4, name: Dark }
    - scheme: slate
      toggle: { icon: material/brightness-7, name: Light }

nav:
  - What mdl is: index.md
  - Installation and quick start: install.md
  - Tutorial: tutorial.md
  - Reference:
      - The language: language.md
      - Settings: settings.md
      - Semantics: semantics.md
      - Commands: commands.md
      - The §3.1 optimum: paper.md
  - Python:
      - Python API: api.md
      - API reference: reference.md
      - In a notebook: notebooks.md
  - Neighbours:
      - Gymnasium: gym.md
      - Graphs: graphs.md
      - Editor support: editors.md
  - Speed:
      - Speed: speed.md
      - On a Ray cluster: cluster.md
  - Layout and development: development.md

extra_css:
  - stylesheets/extra.css

# Broken links and anchors, and pages outside the nav, are warnings, so errors under --strict.
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - toc:
      permalink: true
      # Anchors as GitHub makes them, so links to a heading work on both.
      slugify: !!python/object/apply:pymdownx.slugs.slugify {kwds: {case: lower}}
  - tables
  - admonition
  - attr_list
  - pymdownx.highlight:
      pygments_lang_class: true
  - pymdownx.superfences
  - pymdownx.inlinehilite

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
