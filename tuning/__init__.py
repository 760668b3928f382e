"""Optuna tuning of the controllers' gains (``mecanum-tune``; docs/tuning.md).

- :mod:`tuning.spaces`: the search spaces (one suggest function per controller) and their signature.
- :mod:`tuning.objective`: the robust tracking cost of a batch of gain sets on the vector env.
- :mod:`tuning.study`: studies on an Optuna storage (SQLite, PostgreSQL, ...), batched ask-and-tell
  workers, held-out selection of the winner and the tuned-gains file.
- :mod:`tuning.plots`: PNG plots of a study; :mod:`tuning.cli`: the command line.
"""
