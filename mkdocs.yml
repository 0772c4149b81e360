# gen2sm's documentation site: `pip install -e ".[docs]"`, then `mkdocs serve`, or
# `mkdocs build --strict --site-dir DIR` as .ci/run does (site/ is ignored by git).
site_name: gen2sm
site_description: Generalizable single-view object pose estimation by two-side generating and matching (Gen2SM, WACV 2025), in PyTorch
docs_dir: docs
strict: true

# The hook's and the griffe extension's files live in docs/_hooks/; they are not pages.
exclude_docs: |
  _hooks/

hooks:
  - docs/_hooks/gen2sm_docs.py   # generated tables (<!-- gen2sm:NAME -->) and the figures

theme:
  name: material
  font: false          # no web fonts fetched by the pages
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

nav:
  - Overview: index.md
  - The method: method.md
  - Models, weights and licences: models.md
  - Generators: generators.md
  - Photos, masks and baselines: photos.md
  - Speed: speed.md
  - Evaluation and the paper's protocol: evaluation.md
  - Configuration: configuration.md
  - The shipped model: shipped-model.md
  - Development: development.md
  - History and measurements: history.md
  - API reference:
      - api/index.md
      - The estimator: api/estimator.md
      - Views: api/views.md
      - Reference state: api/state.md
      - Configuration: api/config.md
      - Plugin interfaces: api/plugins.md

markdown_extensions:
  - tables
  - admonition
  - attr_list
  - footnotes
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.details

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]               # gen2sm's source, read statically (nothing is imported)
          options:
            docstring_style: google
            docstring_options:
              # two docstrings document several parameters on one "a, b, c:" line of Args (the
              # signature's types are shown anyway): griffe's warnings about them would fail --strict
              warn_unknown_params: false
              warn_missing_types: false
            extensions:
              - docs/_hooks/griffe_roles.py:SphinxRoles   # Sphinx roles and math -> Markdown
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_symbol_type_heading: true
            show_symbol_type_toc: true
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
            separate_signature: true
            show_signature_annotations: true
            signature_crossrefs: true
            show_if_no_docstring: false
            heading_level: 2

validation:
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn
