# The API reference, generated from the docstrings by mkdocstrings (static analysis: nothing is
# imported). Built with warnings as errors by tests/test_api_docs.py (CI):
#     .venv/bin/mkdocs build --strict --site-dir build/api
site_name: mfaoi API reference
docs_dir: docs/api
site_dir: build/api
nav:
  - Overview: index.md
  - mfg (solver, system, run plumbing): mfg.md
  - rl (simulator, heuristics, learners): rl.md
  - compare (learned vs PDE, experiments, sweeps, reports): compare.md
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            # The docstrings are plain text with reST-style ``code`` and roles: shown as
            # written, not parsed into sections (no style to warn about).
            docstring_style: null
            show_submodules: true
            show_source: false
            show_root_heading: true
            show_signature_annotations: true
            members_order: source
            filters: ["!^_[^_]"]
