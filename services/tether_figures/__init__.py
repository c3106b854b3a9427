"""Figures like the paper's, from a run directory (`tether plot`) or a scenario (`tether field`).

Drawn with matplotlib's object API (``matplotlib.figure.Figure``): no pyplot
state and no GUI backend, so it works headless and in any thread.
"""
