"""Reports: the shared machinery behind ``trl report`` and the families' report modules.

- :mod:`tactile_rl.report.build` gathers each family's finished runs from the store into
  a :class:`~tactile_rl.families.base.ReportData` and asks the family for its tables and
  figures and its named analyses (``--only NAME``; the only report module that reads the store);
- :mod:`tactile_rl.report.render` prints tables as rich, markdown, CSV, LaTeX or JSON;
- :mod:`tactile_rl.report.figures` selects the matplotlib backend once and saves figures
  with their provenance stamp (``save_figure``); families use it;
- :mod:`tactile_rl.report.provenance` names the code version the store recorded for runs
  (``code_versions``); families use it;
- :mod:`tactile_rl.report.export` and :mod:`tactile_rl.report.export_tensorboard` write
  ``trl export``'s files (CSV or Parquet frames; TensorBoard runs).

The family modules hold the study-specific layout and the papers' reference values
(``families/<name>/report.py``, ``paper.py``, ``analyses.py``). ``ReportData.by_budget()`` and
``ReportData.joined()`` (in ``families/base.py``) are the shared ways to slice the data.
"""
