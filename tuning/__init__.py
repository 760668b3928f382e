"""Optuna tuning of the controllers' gains (``mecanum-tune``; docs/tuning.md).

- :mod:`tuning.spaces`: the search spaces (one suggest function per controller) and their signature.
- :mod:`tuning.objective`: the robust tracking cost of a batch of gain sets on the vector env.
- :mod:`tuning.config`: :class:`~tuning.config.TuneConfig` (a run), its validation, the study
  signature and the default paths (under the git-ignored ``runs/tune/``).
- :mod:`tuning.storage`: ``--storage`` URLs, their checks, and the Optuna RDB storage.
- :mod:`tuning.study`: creating or resuming a signed study; trial counts.
- :mod:`tuning.liveness`: trial owners, heartbeats, and failing the trials of dead workers.
- :mod:`tuning.worker`: one worker's ask-evaluate-tell loop within the study's budget.
- :mod:`tuning.workers`: local worker processes, bound to their parent.
- :mod:`tuning.selection`: the held-out selection of the winner.
- :mod:`tuning.gainsfile`: the tuned-gains file (checked before, merged into after a study).
- :mod:`tuning.export`: the Pareto-front export; :mod:`tuning.plots`: the study plots.
- :mod:`tuning.cli`: the command line.
"""
