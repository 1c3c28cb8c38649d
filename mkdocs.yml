# The documentation site: the guides, the reference pages, the committed reports and the API
# reference generated from the docstrings by mkdocstrings (static analysis: nothing is
# imported). Built with warnings as errors by tests/test_api_docs.py (CI):
#     .venv/bin/mkdocs build --strict --site-dir build/site
site_name: mfaoi
docs_dir: docs
site_dir: build/site
# Links to a missing page or to a missing heading on a page fail the strict build.
validation:
  anchors: warn
nav:
  - Home: index.md
  - Tutorial: tutorial.md
  - Guides:
      - The model: model.md
      - The mean-field solver: mfg.md
      - The learners: rl.md
      - Sweeps: sweeps.md
      - Performance: performance.md
  - Reference:
      - Commands, options and what is safe: commands.md
      - Architecture: architecture.md
      - The solver in detail: mfg_reference.md
      - The learners in detail: rl_reference.md
      - Glossary: glossary.md
  - Reports:
      - Index: reports/README.md
      - What we found: reports/discussion.md
      - The paper's claims: reports/claims.md
      - The solver's record: reports/mfg_record.md
      - The learners' record: reports/rl_record.md
      - The bound and the indices: reports/bound_record.md
      - The learner's teacher: reports/learner_auto.md
  - API:
      - Overview: api/index.md
      - mfg (solver, system, run plumbing): api/mfg.md
      - rl (simulator, heuristics, learners): api/rl.md
      - compare (learned vs PDE, experiments, sweeps, reports): api/compare.md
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
