# evalloc's documentation site: `mkdocs build --strict` (warnings are errors), then open
# site/index.html; `mkdocs serve` for a live preview. tests/test_docs_site.py builds it.
site_name: evalloc
site_description: On-line evaluation allocation for noisy policy search (Whiteson and Stone 2006)
docs_dir: docs
site_dir: site
use_directory_urls: false  # site/ opens from the file system, no server needed
strict: true
exclude_docs: |
  site/
hooks:
  - docs/site/hooks.py
nav:
  - Home: index.md
  - Design: design.md
  - Contributing: contributing.md
  - Paper report: paper-report/report.md
  - Issue notes:
      - Beyond the paper: issue-notes/beyond-the-paper.md
      - One rule (moderated-ie): issue-notes/one-rule.md
      - Protocol speed: issue-notes/protocol-speed.md
      - Searchers: issue-notes/searchers.md
  - API reference: []  # filled by docs/site/hooks.py: one page per public module
theme:
  name: mkdocs
markdown_extensions:
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            # The docstrings' Sphinx roles as checked links (docs/site/crossrefs.py).
            extensions:
              - docs/site/crossrefs.py:SphinxRoles
            docstring_style: google
            # The docstrings group related arguments ("mean_loc, mean_scale: ...") and
            # number returned values; griffe renders them, these stop it warning that
            # it cannot type them. Links and cross-references are still checked.
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
              returns_multiple_items: false
            show_source: false
            show_root_heading: false
            show_submodules: false
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
            show_if_no_docstring: false
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
