"""Named, seed-addressed scenario suites shared by the benchmark, the tuner and the trainer.

A suite is a list of :class:`ScenarioSpec`; each spec is a set of ``reset(options=...)`` for
MecanumTrack-v0 plus the seeds it runs on. Seeds are disjoint between uses
(:data:`SEED_BASE`): tuning and training never see a benchmark episode, and the
out-of-distribution suite has wider ranges and reference shapes that tuning and training never use.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from mecanum_env.scenarios import NOISE

__all__ = ["NOISE", "SEED_BASE", "SUITES", "TRAIN_OPTIONS", "TRAIN_SUITE", "ScenarioSpec", "suite_specs"]

#: First seed of each use; seeds of one use never reach the next base.
SEED_BASE: dict[str, int] = {"benchmark": 0, "tune": 100_000, "tune_holdout": 200_000, "train": 300_000,
                             "train_eval": 400_000}

_SHAPES = ("circle", "figure_eight", "lemniscate", "random")


@dataclass(frozen=True)
class ScenarioSpec:
    """One scenario of a suite.

    Attributes:
        suite: Suite name.
        name: Scenario name, unique within the suite.
        options: ``reset(options=...)`` of MecanumTrack-v0 (preset and any scenario field).
        n_seeds: Episodes to run; 1 for a deterministic scenario.
        seed_offset: Added to the use's base seed, so that suites draw different episodes.
        policy_overrides: Gains that the policies under test take in this scenario (e.g. the
            paper's ω0 = 50 rad/s case).
    """

    suite: str
    name: str
    options: Mapping[str, Any]
    n_seeds: int = 32
    seed_offset: int = 0
    policy_overrides: Mapping[str, float] = field(default_factory=dict)

    @property
    def key(self) -> str:
        """``suite/name``."""
        return f"{self.suite}/{self.name}"

    def seeds(self, use: str = "benchmark", n: int | None = None) -> list[int]:
        """The seeds of this scenario for ``use`` (see :data:`SEED_BASE`).

        ``n`` is the number of episodes asked of a randomised suite (default 32); a scenario that
        holds a share of its suite (``n_seeds`` < 32) gets the same share of ``n``, at least one.
        Deterministic scenarios (``n_seeds`` = 1) always run once.
        """
        if use not in SEED_BASE:
            raise ValueError(f"unknown seed use {use!r}; valid: {list(SEED_BASE)}")
        if n is None or self.n_seeds == 1:
            count = self.n_seeds
        else:
            count = max(1, round(int(n) * self.n_seeds / 32))
        return [SEED_BASE[use] + self.seed_offset + i for i in range(count)]


_OOD = dict(preset="realistic", mass_range=(0.5, 2.0), yaw_inertia_range=(0.5, 2.0), wheel_inertia_range=(0.5, 2.0),
            viscous_range=(0.25, 4.0), coulomb_range=(0.25, 2.5), disturbance="random",
            disturbance_amplitude=(0.0, 2.0), disturbance_omega=(0.5, 10.0), step_load_prob=0.7,
            step_load_magnitude=1.0, impulse_prob=0.7, impulse_magnitude=5.0, position_offset=0.1,
            heading_offset=0.1, **{k: 2 * v for k, v in NOISE.items()})

SUITES: dict[str, list[ScenarioSpec]] = {
    # the paper's section 5, deterministic, one episode each: scenario 1 (ideal), scenario 2 (eq. 59
    # disturbance) and scenario 3 (the disturbed circle with ω0 = 50 rad/s); the disturbed step at
    # ω0 = 50 is not in the paper (its Figs. 7-8 show the circle only) and completes the pair
    "paper": [
        ScenarioSpec("paper", "ideal-step", dict(preset="ideal", reference="step"), n_seeds=1),
        ScenarioSpec("paper", "ideal-circle", dict(preset="ideal", reference="circle"), n_seeds=1),
        ScenarioSpec("paper", "disturbed-step", dict(preset="disturbed", reference="step"), n_seeds=1),
        ScenarioSpec("paper", "disturbed-circle", dict(preset="disturbed", reference="circle"), n_seeds=1),
        ScenarioSpec("paper", "omega50-disturbed-circle", dict(preset="disturbed", reference="circle"), n_seeds=1,
                     policy_overrides={"omega0": 50.0}),
        ScenarioSpec("paper", "omega50-disturbed-step", dict(preset="disturbed", reference="step"), n_seeds=1,
                     policy_overrides={"omega0": 50.0}),
    ],
    # mass, inertias, friction, disturbance, loads, initial offset from the "randomized" preset
    "randomized": [ScenarioSpec("randomized", "randomized", dict(preset="randomized"), seed_offset=1000)],
    # nominal plant, sensor noise of the realistic preset
    "noisy": [ScenarioSpec("noisy", "noisy", dict(preset="ideal", reference=_SHAPES, **NOISE), seed_offset=2000)],
    # nominal plant, a 2 N·m actuator limit (friction alone takes 0.75 N·m per wheel)
    "saturated": [ScenarioSpec("saturated", "saturated", dict(preset="ideal", reference=_SHAPES, max_torque=2.0),
                               seed_offset=3000)],
    # held out: wider ranges, twice the noise, the step and fast random paths
    "ood": [
        ScenarioSpec("ood", "ood-step", dict(_OOD, reference="step"), n_seeds=16, seed_offset=4000),
        ScenarioSpec("ood", "ood-fast", dict(_OOD, reference="random", reference_kwargs={"max_omega": 1.0}),
                     n_seeds=16, seed_offset=5000),
    ],
}

#: What tuning and training run on: the realistic preset (randomised plant, disturbance, loads,
#: sensor noise, 5 N·m limit) with the benchmark's in-distribution reference shapes.
TRAIN_OPTIONS: dict[str, Any] = dict(preset="realistic", reference=_SHAPES)
TRAIN_SUITE = ScenarioSpec("train", "realistic", TRAIN_OPTIONS, n_seeds=16)


def suite_specs(names: Sequence[str] | None = None) -> list[ScenarioSpec]:
    """The specs of the named suites (all when ``names`` is None), in a stable order."""
    names = list(SUITES) if names is None else list(names)
    unknown = [n for n in names if n not in SUITES]
    if unknown:
        raise ValueError(f"unknown suite(s) {unknown}; valid: {list(SUITES)}")
    return [spec for n in names for spec in SUITES[n]]
