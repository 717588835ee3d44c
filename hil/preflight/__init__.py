"""The parts of ``gcs check``'s preflight (``hil/preflight_check.py``), one module per question.

``checks`` holds the pass/fail record and the thresholds; ``vehicles`` the servo and estimator
analysis (Eqs. 9-16); ``phases`` the field and spacing per phase (Eqs. 1-8); ``link_budget`` the
link budget; ``loop`` the guidance loop's delays and margins; ``report`` the human table.
``hil.preflight_check`` composes them into one document and re-exports their public names.
"""
