# Jupyter Book 1 (Sphinx). Build from the repository root, offline:
#   jupyter-book build book            (add -W -n --keep-going for warnings as errors, as CI does)
# The notebooks and docs are not copied: book/notebooks and book/docs are symbolic links to
# ../notebooks and ../docs, and only the files named in _toc.yml are built. The errata page
# pastes a table computed by derivations_report.md: after an incremental build that re-ran only
# the report, rebuild with --all to refresh it.
title: "servolab: adaptive NN servo control after Na et al. (2020)"
author: servolab contributors
copyright: "2026"
only_build_toc_files: true
exclude_patterns: [_build, "**.ipynb_checkpoints", "**/__pycache__"]

execute:
  execute_notebooks: cache      # executed once, outputs kept in _build/.jupyter_cache
  # Every notebook is executed, the real-time lab (08) included: it runs its 100 Hz loops
  # against the emulated rig, in real time, inside the build.
  timeout: 120                  # seconds per cell
  allow_errors: false
  run_in_temp: false

parse:
  myst_enable_extensions:
    - amsmath
    - colon_fence
    - deflist
    - dollarmath
    - substitution

html:
  use_repository_button: false
  use_issues_button: false
  use_edit_page_button: false
  home_page_in_navbar: true

launch_buttons:
  notebook_interface: classic
  binderhub_url: ""
  colab_url: ""
  thebe: false

latex:
  latex_documents:
    targetname: servolab.tex

sphinx:
  extra_extensions:
    - sphinx.ext.autodoc
    - sphinx.ext.napoleon
    # MathJax 3 from an installed package (the docs extra), copied into _static/mathjax and
    # loaded from there: formulas render without any network (Sphinx's default is a CDN).
    - sphinx-mathjax-offline
  local_extensions:
    servolab_docs: _ext/
    execute_ahead: _ext/          # the notebooks executed in parallel before Sphinx reads
  config:
    myst_heading_anchors: 3
    nb_execution_raise_on_error: true
    nb_merge_streams: true
    nb_render_markdown_format: myst   # Markdown outputs (the derivations tables) with tables
    autodoc_member_order: bysource
    autodoc_default_options:
      members: true
      undoc-members: false
      show-inheritance: true
    autodoc_typehints: description
    napoleon_numpy_docstring: true
    napoleon_google_docstring: false
    napoleon_use_ivar: true       # dataclass fields: no duplicate attribute entries
    html_show_copyright: false
    # The colour mode a first visit starts in (the theme's own default, said explicitly: left
    # empty, the theme logs "Got invalid theme mode" to the console of every first visit).
    html_context:
      default_mode: auto
    html_static_path: [_static]
    html_css_files: [servolab.css]
    html_js_files: [servolab.js]
    # No script from a CDN: myst-nb loads RequireJS and the ipywidgets embedder from CDNs for
    # pages with saved widget state. A widget needs a live kernel anyway; servolab.js says so
    # where a notebook displayed one.
    nb_ipywidgets_js: {}
    # Docstring types are prose ("ndarray, shape (n, p)"), not cross-references, and there is
    # no intersphinx offline: ignore unresolved class names and other packages' objects.
    nitpick_ignore_regex:
      - [py:class, ".*"]
      - ["py:.*", "(numpy|scipy|sympy|control|numba|pandas|matplotlib|serial)(\\..*)?"]
      - [py:data, STATUSES]     # derivations.core.STATUSES has no docstring to document
    suppress_warnings:
      - ref.python              # ":mod:`.laws`" matches servolab.kernels.laws and derivations.laws
