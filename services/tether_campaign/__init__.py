"""Campaigns: parameter grids x placement seeds on Dask (``tether campaign``).

Modules by role: ``campaign`` (the campaign file), ``grid`` (dotted paths, cells,
validation of every cell), ``runner`` (one run; the runs on Dask), ``store`` (the
journal, results.parquet, resume), ``report`` (summary.md, figures), ``cli``.
"""
