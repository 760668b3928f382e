"""PNG plots of a study (Optuna's matplotlib backend, no display needed).

:func:`study_plots` writes, into one folder per study:

- ``history.png``: optimisation history (cost per trial and the running best; log scale, since
  failed trials cost ≥ 1000); for a multi-objective study, the history of each objective.
- ``importances.png``: parameter importances (Optuna's default fANOVA evaluator) for the cost.
- ``slice.png``: the cost against single parameters (ω0 and k2 for the iPDSMC,
  :func:`tuning.spaces.slice_params`).
- ``intermediate.png``: the intermediate values the pruner saw (single-objective).
- ``pareto.png``: the Pareto front of tracking vs. chattering (multi-objective).

A plot that cannot be drawn yet (e.g. importances of a study with fewer than two complete
trials) is skipped with a warning, not an error.
"""

from __future__ import annotations

import io
import json
import math
import os
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path

import optuna

from baselines.io import atomic_write_bytes, provenance
from mecanum_env.optional import try_import

from .config import TuneError, check_output_dir
from .spaces import slice_params

with try_import("matplotlib", extra="tune") as _matplotlib:
    import matplotlib  # noqa: F401

__all__ = ["check_plots_dir", "study_plots"]


def check_plots_dir(path: str | os.PathLike[str]) -> Path:
    """Check, before any work, that plots can be drawn and written into ``path`` (nothing is created).

    Raises:
        TuneError: One line naming ``--plots-dir``: the folder is not writable or matplotlib is missing.
    """
    try:
        _matplotlib.check()
    except ImportError as exc:
        raise TuneError(f"--plots-dir: {str(exc).splitlines()[0]} (or pass --no-plots)") from None
    return check_output_dir(path, name="--plots-dir")


def _target_cost(t: optuna.trial.FrozenTrial) -> float:
    v = t.user_attrs.get("cost")
    return float(v) if v is not None else math.nan


def study_plots(study: optuna.Study, out_dir: Path, controller: str, *,
                command: Sequence[str] | None = None) -> list[Path]:
    """Write the study's plots into ``out_dir``; return the files written.

    Each PNG is written atomically and records :func:`baselines.io.provenance` in its
    ``Description`` text chunk (``command`` defaults to ``sys.argv``). The caller picks the matplotlib backend (the CLI uses Agg).
    """
    _matplotlib.check()
    import matplotlib.pyplot as plt
    from optuna.visualization import matplotlib as ovm

    out_dir = Path(out_dir)
    meta = {"Software": "mecanum-tune", "Description": json.dumps(provenance(command), sort_keys=True)}
    multi = len(study.directions) > 1
    names = study.metric_names or ["cost"]
    written: list[Path] = []

    def save(name: str, draw: Callable[[], object], log_y: bool = False, tight: bool = True) -> None:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                ax = draw()
            axes = ax if hasattr(ax, "__len__") else [ax]
            axes = list(getattr(ax, "flat", axes))
            fig = axes[0].get_figure()
            if log_y:
                for a in axes:
                    a.set_yscale("log")
            if tight:  # not for plots with a colorbar axis (slice): tight_layout would overlap them
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    fig.tight_layout()
            buf = io.BytesIO()
            fig.savefig(buf, format="png", dpi=110, bbox_inches="tight", metadata=meta)
            plt.close(fig)
            written.append(atomic_write_bytes(out_dir / name, buf.getvalue()))
        except (ValueError, RuntimeError, ZeroDivisionError, IndexError) as exc:
            warnings.warn(f"skipped {name}: {exc}", stacklevel=2)
            plt.close("all")

    if multi:
        for i, name in enumerate(names):
            save(f"history_{name}.png", lambda i=i, name=name: ovm.plot_optimization_history(
                study, target=lambda t: t.values[i], target_name=name), log_y=True)
        save("pareto.png", lambda: ovm.plot_pareto_front(study, target_names=names))
        save("importances.png", lambda: ovm.plot_param_importances(study, target=_target_cost, target_name="cost"))
        params = [p for p in slice_params(controller) if p in _params(study)]
        save("slice.png", lambda: ovm.plot_slice(study, params=params or None, target=_target_cost,
                                                 target_name="cost"), log_y=True, tight=False)
    else:
        save("history.png", lambda: ovm.plot_optimization_history(study, target_name="cost"), log_y=True)
        save("importances.png", lambda: ovm.plot_param_importances(study))
        params = [p for p in slice_params(controller) if p in _params(study)]
        save("slice.png", lambda: ovm.plot_slice(study, params=params or None, target_name="cost"), log_y=True,
             tight=False)
        if any(t.intermediate_values for t in study.get_trials(deepcopy=False)):
            save("intermediate.png", lambda: ovm.plot_intermediate_values(study), log_y=True)
        else:  # checkpoints come every --report-every s before the end: none when it is >= --duration
            warnings.warn("skipped intermediate.png: no trial has intermediate values (--report-every is not "
                          "below --duration)", stacklevel=2)
    return written


def _params(study: optuna.Study) -> set[str]:
    out: set[str] = set()
    for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)):
        out.update(t.params)
    return out
