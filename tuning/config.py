"""What a tuning run is: :class:`TuneConfig`, its validation, its study :func:`signature`, the default paths.

Defaults write only under the git-ignored ``runs/tune/`` folder of the current directory
(:data:`RUNS_DIR`): a toy run never touches a committed file. The documented reproduction command
(docs/tuning.md) names ``--output baselines/data/tuned_gains.json`` and ``--plots-dir
results/tuning`` explicitly.
"""

from __future__ import annotations

import dataclasses
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from . import spaces
from .objective import CostSpec, EvalSpec

__all__ = [
    "DEFAULT_OUTPUT",
    "DEFAULT_PLOTS_DIR",
    "DEFAULT_STORAGE",
    "FORMAT",
    "LIMITS",
    "MAX_FOLDER_NAME",
    "MAX_STUDY_NAME",
    "RUNS_DIR",
    "SIGNATURE_KEY",
    "TuneConfig",
    "TuneError",
    "check_output_dir",
    "signature",
]

#: Where the CLI writes by default (relative to the current directory; git ignores ``/runs/``).
RUNS_DIR = Path("runs") / "tune"
#: The default storage: a local SQLite file (no server) under :data:`RUNS_DIR`.
DEFAULT_STORAGE = "sqlite:///" + (RUNS_DIR / "studies" / "mecanum.db").as_posix()
#: The CLI's default tuned-gains file (the shipped one is baselines/data/tuned_gains.json).
DEFAULT_OUTPUT = RUNS_DIR / "tuned_gains.json"
#: The CLI's default plots folder (one subfolder per study).
DEFAULT_PLOTS_DIR = RUNS_DIR / "plots"
SIGNATURE_KEY = "mecanum_signature"
FORMAT = "mecanum-tune/1"
#: Upper bounds of the integer options (beyond them a run cannot fit a machine or a sampler seed).
LIMITS: dict[str, int] = {"trials": 10_000_000, "batch": 10_000, "workers": 256, "top": 1000, "robots": 100_000,
                          "seed": 2**32 - 1, "worker_index": 2**20}
_MAX_NAME = 512  # Optuna's RDB storage: study names are VARCHAR(512)
#: The longest ``study_name`` [characters]: the storage's limit less room for the "-mo" / "-alpha" suffixes.
MAX_STUDY_NAME = _MAX_NAME - 8
#: Longest study name, in UTF-8 bytes, when plots are written: it names their folder, and file systems
#: allow 255 bytes per name (NAME_MAX).
MAX_FOLDER_NAME = 255


class TuneError(ValueError):
    """A user error with a one-line message meant for the command line (bad storage, mismatched study, ...)."""


def _check_int(name: str, value: Any, low: int, high: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise TuneError(f"{name} must be an integer in [{low}, {high}], got {value!r}")


@dataclass
class TuneConfig:
    """Everything a study run needs; the CLI flags map one to one (see ``mecanum-tune --help``).

    Library defaults write nothing: ``output`` and ``plots_dir`` None skip the tuned-gains file and
    the plots; ``storage`` None is :data:`DEFAULT_STORAGE` (under ``runs/tune/``).

    Raises:
        TuneError: Any field out of range, one line naming it and its valid range.
    """

    controller: str = "ipdsmc"
    trials: int = 200
    batch: int = 25
    workers: int = 1
    seed: int | None = 0  #: sampler seed of worker 0; worker i uses seed + i
    worker_index: int = 0  #: this process's worker index (sampler seed offset)
    storage: str | None = None  #: None: :data:`DEFAULT_STORAGE`
    study_name: str | None = None  #: None: the controller's name (+ "-mo", "-alpha")
    multi_objective: bool = False
    tune_alpha: bool = False
    pruner: str = "median"
    eval: EvalSpec = field(default_factory=EvalSpec)
    cost: CostSpec = field(default_factory=CostSpec)
    holdout_episodes: int = 32
    top: int = 5
    output: Path | None = None  #: tuned-gains file to merge the winner into (None: none)
    plots_dir: Path | None = None  #: folder of the study plots (None: none)
    progress: bool = True
    heartbeat: int = 5  #: s between a worker's heartbeats for its running trials
    grace_period: int = 30  #: s without a heartbeat after which a running trial is stale

    def __post_init__(self) -> None:
        if self.controller not in spaces.CONTROLLERS:
            raise TuneError(f"controller must be one of {list(spaces.CONTROLLERS)}, got {self.controller!r}")
        for name in ("trials", "batch", "workers", "top"):
            _check_int(name, getattr(self, name), 1, LIMITS[name])
        _check_int("holdout_episodes", self.holdout_episodes, 1, LIMITS["robots"])
        _check_int("worker_index", self.worker_index, 0, LIMITS["worker_index"])
        _check_int("heartbeat", self.heartbeat, 1, 3600)
        _check_int("grace_period", self.grace_period, self.heartbeat + 1, 86_400)
        if self.seed is not None:
            top = LIMITS["seed"] - self.worker_index - (self.workers - 1)
            _check_int("seed", self.seed, 0, top)
        if self.pruner not in ("median", "none"):
            raise TuneError(f"pruner must be 'median' or 'none', got {self.pruner!r}")
        if not isinstance(self.eval, EvalSpec) or not isinstance(self.cost, CostSpec):
            raise TuneError("eval must be an EvalSpec and cost a CostSpec")
        for what, robots in (("batch x episodes", self.batch * self.eval.episodes),
                             ("(top + 1) x holdout_episodes", (self.top + 1) * self.holdout_episodes)):
            if robots > LIMITS["robots"]:
                raise TuneError(f"{what} must be at most {LIMITS['robots']} robots per vector-env batch, "
                                f"got {robots}")
        # the name is also the plots' folder under --plots-dir: no path separator, no "." or ".."
        if self.study_name is not None and not (isinstance(self.study_name, str)
                                                and 0 < len(self.study_name) <= MAX_STUDY_NAME
                                                and self.study_name.strip() == self.study_name
                                                and self.study_name.isprintable()
                                                and not set(self.study_name) & {"/", "\\"}
                                                and self.study_name not in (".", "..")):
            raise TuneError(f"study_name must be 1 to {MAX_STUDY_NAME} printable characters without surrounding "
                            f"spaces, '/' or '\\' and not '.' or '..' (it names the plots' folder), "
                            f"got {str(self.study_name)[:_MAX_NAME]!r}")
        if self.plots_dir is not None and self.study_name and len(self.study_name.encode()) > MAX_FOLDER_NAME:
            # refused before any trial: it used to fail in the plotting process after the whole study
            raise TuneError(f"study_name must be at most {MAX_FOLDER_NAME} bytes (UTF-8) when plots are written "
                            f"(it names the plots' folder, and a file name has at most {MAX_FOLDER_NAME}), got "
                            f"{len(self.study_name.encode())}; without plots, up to {MAX_STUDY_NAME} characters")
        for name in ("output", "plots_dir"):
            value = getattr(self, name)
            if value is not None and not isinstance(value, (str, os.PathLike)):
                raise TuneError(f"{name} must be a path (or None), got {type(value).__name__}")
        if self.output is not None:
            self.output = Path(self.output)
        if self.plots_dir is not None:
            self.plots_dir = Path(self.plots_dir)

    @property
    def name(self) -> str:
        """The study's name in the storage."""
        if self.study_name:
            return self.study_name
        return self.controller + ("-mo" if self.multi_objective else "") + ("-alpha" if self.tune_alpha else "")

    @property
    def directions(self) -> list[str]:
        return ["minimize", "minimize"] if self.multi_objective else ["minimize"]

    @property
    def objective_names(self) -> list[str]:
        return ["tracking", "chattering"] if self.multi_objective else ["cost"]

    @property
    def holdout_spec(self) -> EvalSpec:
        """The held-out episodes: ``holdout_episodes`` seeds from ``SEED_BASE["tune_holdout"]``."""
        return dataclasses.replace(self.eval, episodes=self.holdout_episodes, use="tune_holdout")

    @property
    def sampler_seed(self) -> int | None:
        """This worker's TPE seed (``seed + worker_index``)."""
        return None if self.seed is None else self.seed + self.worker_index


def signature(cfg: TuneConfig) -> dict[str, Any]:
    """What makes two runs the same study: controller, objectives, search space, episodes, cost, code.

    ``code`` is :func:`baselines.benchmark.resume.code_version`, a hash of the sources of the
    simulation (``mecanum_env``) and the controllers (``baselines``): trials scored by other code are
    not comparable, so a study refuses to resume under it (:func:`tuning.study.open_study`).
    """
    from baselines.benchmark.resume import code_version

    sig = {"format": FORMAT, "controller": cfg.controller, "objectives": cfg.objective_names,
           "directions": cfg.directions,
           "space": spaces.space_signature(cfg.controller, tune_alpha=cfg.tune_alpha),
           "evaluation": cfg.eval.to_dict(), "cost": cfg.cost.to_dict(), "code": code_version()}
    return json.loads(json.dumps(sig))



def check_output_dir(path: str | os.PathLike[str], *, name: str) -> Path:
    """:func:`baselines.io.check_writable_dir` (nothing is created) with its error as a :class:`TuneError`."""
    from baselines.io import check_writable_dir

    try:
        return check_writable_dir(path, name=name)
    except ValueError as exc:
        raise TuneError(str(exc)) from None
