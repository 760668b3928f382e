"""The benchmark: every policy on the same seeded scenario suites, with metrics, paired statistics and plots.

    mecanum-bench                         # defaults: all policies, all suites, 32 seeds, 20 s episodes
    mecanum-bench --policies ipdsmc ipd --suites paper randomized --seeds 8 --duration 10
    mecanum-bench --sweep                 # one-factor-at-a-time robustness sweeps as well
    python -m baselines.benchmark --help

Writes ``<out>/benchmark.md`` (the table), ``<out>/benchmark.csv`` (one row per policy × scenario ×
seed) and PNG plots under ``<out>/plots/``. Every policy runs on one batch of the native vector env
holding all of its episodes; every policy sees the same realisation of each episode (common random
numbers), so the differences against iPDSMC are paired.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import os
import pickle
import shutil
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import metrics as M
from .gains import SHIPPED_TUNED_GAINS

from .rollout import Rollout, rollout
from .suites import NOISE, SUITES, ScenarioSpec, suite_specs

__all__ = ["PolicyEntry", "default_policies", "run_benchmark", "main", "TUNED_GAINS_FILE", "lumped_truth"]

#: The tuned gains the benchmark reads by default (package data; see :mod:`baselines.gains`).
TUNED_GAINS_FILE = SHIPPED_TUNED_GAINS
REFERENCE_POLICY = "iPDSMC (paper)"
#: The computed-torque reference: critically damped error dynamics at 10 rad/s on the true plant (its
#: error is then bounded by the unmodelled disturbance and the sensor noise, not by the model).
REFERENCE_CT_GAINS = {"kp": 100.0, "kd": 20.0}
LATE_WINDOW = 5.0


@dataclass
class PolicyEntry:
    """A row of the benchmark: a label and a factory ``make(dt, overrides) -> policy``.

    ``overrides`` map a gain name to per-robot values (N, 3), from the scenarios'
    :attr:`~baselines.suites.ScenarioSpec.policy_overrides`; a factory that has no such gain
    (e.g. ω0 of a policy without an observer) ignores them.
    """

    label: str
    make: Callable[[float, Mapping[str, float]], Any]
    info: dict[str, Any] = field(default_factory=dict)


class _TrueModelPolicy:
    """The computed-torque reference: rebuilt on each batch with every episode's true parameters."""

    def __init__(self, dt: float, gains: Mapping[str, Any]) -> None:
        from . import make_policy

        self._make = lambda model: make_policy("computed_torque", dt=dt, model=model, **gains)
        self._policy = self._make(None)

    @property
    def controller(self) -> Any:
        return self._policy.controller

    def bind_env(self, venv: Any) -> None:
        self._policy = self._make(venv.true_params)

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        return self._policy.predict(observation, state=state, episode_start=episode_start,
                                    deterministic=deterministic)


def _controller_entry(label: str, name: str, gains: Mapping[str, Any], **info: Any) -> PolicyEntry:
    from . import make_policy

    def make(dt: float, overrides: Mapping[str, float]) -> Any:
        g = dict(gains)
        if name == "computed_torque":
            return _TrueModelPolicy(dt, g)
        g.update({k: v for k, v in overrides.items() if k in g})
        return make_policy(name, dt=dt, **g)

    return PolicyEntry(label, make, dict(info, controller=name, gains=dict(gains)))


def default_policies(*, tuned_file: Path | None = TUNED_GAINS_FILE, models: Sequence[Path] = (),
                     discover: bool = False) -> list[PolicyEntry]:
    """Paper-gain controllers, the computed-torque reference, tuned gains, and trained policies.

    Args:
        tuned_file: Tuned-gains file (skipped if None or absent).
        models: Model files the user named: each goes through the installed model loaders
            (:func:`baselines.registry.entry_for_file`).
        discover: Add the policies that installed packages register
            (:func:`baselines.registry.discovered_policies`, e.g. ``train``'s shipped models).
    """
    from . import PAPER_GAINS
    from .registry import discovered_policies, entry_for_file

    entries = [
        _controller_entry("iPD (paper)", "ipd", PAPER_GAINS["ipd"]),
        _controller_entry("SMC (paper)", "smc", PAPER_GAINS["smc"]),
        _controller_entry(REFERENCE_POLICY, "ipdsmc", PAPER_GAINS["ipdsmc"]),
        _controller_entry("computed torque (true model)", "computed_torque", REFERENCE_CT_GAINS),
    ]
    if tuned_file is not None and Path(tuned_file).is_file():
        tuned = json.loads(Path(tuned_file).read_text())
        for name, label in (("ipd", "iPD (tuned)"), ("smc", "SMC (tuned)"), ("ipdsmc", "iPDSMC (tuned)")):
            if name in tuned.get("controllers", {}):
                entries.append(_controller_entry(label, name, tuned["controllers"][name]["gains"],
                                                 source=str(tuned_file)))
    if discover:
        entries.extend(discovered_policies())
    for path in models:
        entries.append(entry_for_file(Path(path)))
    return entries


def lumped_truth(policy: Any, data: Rollout) -> np.ndarray | None:
    """The true lumped term F = q̈ − α·u_applied of the policy's ultra-local model, (T, N, 3), or None.

    u_applied = ζ⁺(φ) τ_applied is the three-axis input that the policy's own allocation (its
    geometry) amounts to, at the true heading; α is the policy's. None for policies without an
    ultra-local model.
    """
    from .allocation import unallocate

    ctrl = getattr(policy, "controller", None)
    alpha, geometry = getattr(ctrl, "alpha", None), getattr(ctrl, "geometry", None)
    if alpha is None or geometry is None or "qdd" not in data.data:
        return None
    alpha = np.asarray(alpha, dtype=np.float64)
    u = unallocate(data["tau"].astype(np.float64), data["state"][..., 2].astype(np.float64), geometry)
    return data["qdd"].astype(np.float64) - alpha * u


def _episodes(specs: Iterable[ScenarioSpec], n_seeds: int) -> list[tuple[ScenarioSpec, int]]:
    return [(spec, s) for spec in specs for s in spec.seeds("benchmark", n_seeds)]


def _per_robot_overrides(episodes: Sequence[tuple[ScenarioSpec, int]], base: Mapping[str, Any]) -> dict[str, Any]:
    """Scenario overrides as per-robot gains (N, 3): the policy's own value where a scenario sets none."""
    names = sorted({k for spec, _ in episodes for k in spec.policy_overrides})
    out: dict[str, Any] = {}
    for name in names:
        if name not in base:
            continue
        rows = np.tile(np.broadcast_to(np.asarray(base[name], dtype=np.float64), (3,)), (len(episodes), 1))
        for i, (spec, _) in enumerate(episodes):
            if name in spec.policy_overrides:
                rows[i] = spec.policy_overrides[name]
        out[name] = rows
    return out


def _limit_of(params_row: np.ndarray) -> float:
    from mecanum_env.params import P

    return float(params_row[P.TMAX])


def evaluate_policy_on(entry: PolicyEntry, specs: Sequence[ScenarioSpec], *, n_seeds: int, duration: float,
                       dt: float = 1e-3, keep_traces: bool = True,
                       progress: Callable[[int], None] | None = None) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Run one policy on every episode of ``specs`` as one batch of the vector env.

    Scenario policy overrides (the paper's ω0 = 50 rad/s) become per-robot gains of the batch;
    policies without such a gain (RL models, SMC) run unchanged there.

    Returns:
        ``(rows, traces)``: one metrics row per episode, and the first episode of each scenario
        (full-rate arrays) for the plots.
    """
    rows: list[dict[str, Any]] = []
    traces: dict[str, Any] = {}
    episodes = _episodes(specs, n_seeds)
    policy = entry.make(dt, _per_robot_overrides(episodes, entry.info.get("gains", {})))
    seeds = [s for _, s in episodes]
    env_opts = [dict(spec.options) for spec, _ in episodes]
    data = rollout(policy, seeds=seeds, env_kwargs={"dt": dt}, env_options=env_opts, duration=duration,
                   record=("state", "error", "tau", "qdd", "q_ref"), record_components=("F_hat",),
                   progress=progress)
    F_true = lumped_truth(policy, data)
    F_hat = data.components.get("F_hat")
    limits = np.array([_limit_of(row) for row in data.params])
    m = M.episode_metrics(data["error"], data["tau"], dt=data.dt, limit=limits, late_window=LATE_WINDOW,
                          length=data.length, diverged=data.diverged,
                          F_hat=F_hat if F_true is not None and F_hat is not None else None,
                          F_true=F_true if F_true is not None and F_hat is not None else None)
    seen: set[str] = set()
    for i, (spec, seed) in enumerate(episodes):
        row = {"policy": entry.label, "suite": spec.suite, "scenario": spec.name, "seed": seed,
               "reference": data.reference_names[i]}
        row.update({k: (bool(v[i]) if v.dtype == bool else float(v[i])) for k, v in m.items()})
        rows.append(row)
        if keep_traces and spec.key not in seen:
            seen.add(spec.key)
            n = int(data.length[i])
            traces[spec.key] = {
                "t": data.t[:n], "state": data["state"][:n, i], "q_ref": data["q_ref"][:n, i],
                "error": data["error"][:n, i], "tau": data["tau"][:n, i], "limit": limits[i],
                "F_hat": None if F_hat is None else F_hat[:n, i],
                "F_true": None if F_true is None else F_true[:n, i],
            }
    return rows, traces


# ------------------------------------------------------------------------------------------- report

_CSV_FIRST = ["policy", "suite", "scenario", "seed", "reference"]


def _write_atomic(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def write_csv(rows: Sequence[Mapping[str, Any]], path: Path) -> None:
    """One row per policy × scenario × seed, atomically."""
    keys = _CSV_FIRST + [k for k in M.EPISODE_KEYS]
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".csv.tmp")
    with open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow(r)
    os.replace(tmp, path)


def _fmt(x: float, digits: int = 3) -> str:
    if x is None or not np.isfinite(x):
        return "–"
    if x != 0 and (abs(x) < 1e-3 or abs(x) >= 1e4):
        return f"{x:.2e}"
    return f"{x:.{digits}g}"


def _ci(values: np.ndarray, rng: np.random.Generator, scale: float = 1.0) -> str:
    vals = values[np.isfinite(values)] * scale
    if vals.size == 0:
        return "–"
    if vals.size == 1:
        return _fmt(float(vals[0]))
    ci = M.bootstrap_ci(vals, n_boot=2000, rng=rng)
    return f"{_fmt(ci.mean)} [{_fmt(ci.low)}, {_fmt(ci.high)}]"


def _col(rows: Sequence[Mapping[str, Any]], key: str) -> np.ndarray:
    return np.array([float(r[key]) for r in rows], dtype=np.float64)


def _nanmean(x: np.ndarray) -> float:
    """Mean of the finite values, NaN (without a warning) when there are none."""
    x = x[np.isfinite(x)]
    return float(x.mean()) if x.size else float("nan")


def make_table(rows: Sequence[Mapping[str, Any]], *, policies: Sequence[str], suites: Sequence[str],
               reference: str = REFERENCE_POLICY, meta: Mapping[str, Any] | None = None) -> str:
    """The Markdown report: per-suite tables (mean [95% CI], CVaR, ...) and paired differences."""
    rng = np.random.default_rng(0)
    out = ["# mecanum-track benchmark", ""]
    if meta:
        out += [f"- {k}: {v}" for k, v in meta.items()] + [""]
    out += ["Position errors in mm, heading errors in mrad; mean over episodes with a bootstrap 95% interval; "
            "CVaR₂₀ = mean of the worst 20% of episodes; chattering = total variation of the wheel torques "
            "per second [N·m/s]; effort = mean Σ τ² [(N·m)²]; sat = share of samples at the torque limit; "
            "F̂ err = RMS observer error on x [m/s²]. Failed episodes (diverged) count in 'fail' and are "
            "scored on the part before divergence.", ""]
    for suite in suites:
        srows = [r for r in rows if r["suite"] == suite]
        if not srows:
            continue
        scen = sorted({r["scenario"] for r in srows})
        n_ep = len({(r["scenario"], r["seed"]) for r in srows})
        out += [f"## Suite `{suite}` ({n_ep} episodes: {', '.join(scen)})", "",
                "| policy | RMSE pos [mm] | CVaR₂₀ pos [mm] | late RMSE pos [mm] | RMSE φ [mrad] | max pos [mm] "
                "| chattering | effort | sat | fail | F̂ err x |",
                "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for pol in policies:
            pr = [r for r in srows if r["policy"] == pol]
            if not pr:
                continue
            rp = _col(pr, "rmse_pos")
            out.append(
                f"| {pol} | {_ci(rp, rng, 1e3)} | {_fmt(M.cvar(rp * 1e3, alpha=0.2, nan_policy='omit'))} "
                f"| {_fmt(_nanmean(_col(pr, 'late_rmse_pos')) * 1e3)} | {_fmt(_nanmean(_col(pr, 'rmse_phi')) * 1e3)} "
                f"| {_fmt(_nanmean(_col(pr, 'max_pos')) * 1e3)} | {_fmt(_nanmean(_col(pr, 'chattering')))} "
                f"| {_fmt(_nanmean(_col(pr, 'effort')))} | {_fmt(_nanmean(_col(pr, 'saturation')), 2)} "
                f"| {np.mean(_col(pr, 'failed')):.0%} | {_fmt(_nanmean(_col(pr, 'obs_err_x')))} |")
        out.append("")
        if reference in policies and len(scen) >= 1:
            ref = {(r["scenario"], r["seed"]): r for r in srows if r["policy"] == reference}
            if ref:
                out += [f"Paired against {reference} (RMSE pos, mm; negative = better than {reference}; "
                        "win rate = share of episodes where the policy's RMSE is lower):", "",
                        "| policy | mean difference [95% CI] | win rate | pairs |", "|---|---|---:|---:|"]
                for pol in policies:
                    if pol == reference:
                        continue
                    pr = {(r["scenario"], r["seed"]): r for r in srows if r["policy"] == pol}
                    keys = sorted(set(pr) & set(ref))
                    if not keys:
                        continue
                    a = np.array([pr[k]["rmse_pos"] for k in keys]) * 1e3
                    b = np.array([ref[k]["rmse_pos"] for k in keys]) * 1e3
                    d = M.paired_difference(a, b, n_boot=2000, rng=rng, nan_policy="omit")
                    out.append(f"| {pol} | {_fmt(d.mean)} [{_fmt(d.low)}, {_fmt(d.high)}] | {d.win_rate:.0%} | {d.n} |")
                out.append("")
        if len(scen) > 1:
            out += ["Per scenario (mean RMSE pos [mm] / RMSE φ [mrad]):", "",
                    "| policy | " + " | ".join(scen) + " |", "|---|" + "---:|" * len(scen)]
            for pol in policies:
                cells = []
                for s in scen:
                    pr = [r for r in srows if r["policy"] == pol and r["scenario"] == s]
                    if not pr:
                        cells.append("–")
                        continue
                    cells.append(f"{_fmt(_nanmean(_col(pr, 'rmse_pos')) * 1e3)} / "
                                 f"{_fmt(_nanmean(_col(pr, 'rmse_phi')) * 1e3)}"
                                 + (" (failed)" if any(r["failed"] for r in pr) else ""))
                if any(c != "–" for c in cells):
                    out.append(f"| {pol} | " + " | ".join(cells) + " |")
            out.append("")
    return "\n".join(out)


# ------------------------------------------------------------------------------------------- sweeps

def sweep_factors() -> dict[str, tuple[str, list[float], Callable[[float], dict[str, Any]]]]:
    """One-factor-at-a-time sweeps around the nominal robot with sensor noise on a circle.

    name -> (axis label, values, value -> (env kwargs, reset options, policy overrides)).
    """
    base = dict(preset="ideal", reference="circle", **NOISE)
    return {
        "mass": ("mass scale", [0.5, 0.75, 1.0, 1.5, 2.0], lambda v: {"options": dict(base, mass_range=(v, v))}),
        "friction": ("friction scale (viscous and Coulomb)", [0.25, 0.5, 1.0, 2.0, 4.0],
                     lambda v: {"options": dict(base, viscous_range=(v, v), coulomb_range=(v, v))}),
        "disturbance": ("disturbance amplitude [N·m]", [0.0, 0.5, 1.0, 2.0, 4.0],
                        lambda v: {"options": dict(base, disturbance="random", disturbance_amplitude=(v, v))}),
        "noise": ("sensor noise scale", [0.0, 0.5, 1.0, 2.0, 4.0],
                  lambda v: {"options": dict(base, **{k: x * v for k, x in NOISE.items()})}),
        "period": ("control period [ms]", [0.5, 1.0, 2.0, 5.0, 10.0],
                   lambda v: {"options": dict(base), "dt": v * 1e-3}),
        "omega0": ("LESO bandwidth ω0 [rad/s]", [10.0, 25.0, 50.0, 100.0, 200.0],
                   lambda v: {"options": dict(base), "overrides": {"omega0": v}}),
    }


def run_sweeps(entries: Sequence[PolicyEntry], *, n_seeds: int, duration: float, out: Path,
               factors: Sequence[str] | None = None) -> list[dict[str, Any]]:
    """Run the sweeps, write ``sweeps.csv`` and one PNG per factor."""
    table = sweep_factors()
    names = list(table) if factors is None else list(factors)
    rows: list[dict[str, Any]] = []
    for fname in names:
        label, values, fn = table[fname]
        for v in values:
            cfg = fn(v)
            spec = ScenarioSpec("sweep", f"{fname}={v:g}", cfg["options"], seed_offset=9000,
                                policy_overrides=cfg.get("overrides", {}))
            for entry in entries:
                r, _ = evaluate_policy_on(entry, [spec], n_seeds=n_seeds, duration=duration,
                                          dt=cfg.get("dt", 1e-3), keep_traces=False)
                for row in r:
                    row.update(factor=fname, value=v)
                rows.extend(r)
            print(f"  sweep {fname} = {v:g} done", file=sys.stderr)
    keys = ["factor", "value"] + _CSV_FIRST + list(M.EPISODE_KEYS)
    tmp = out / "sweeps.csv.tmp"
    out.mkdir(parents=True, exist_ok=True)
    with open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    os.replace(tmp, out / "sweeps.csv")
    from .plots import plot_sweeps

    plot_sweeps(rows, table, out / "plots")
    return rows


# ------------------------------------------------------------------------------------------- driver

_JOB_STATE: dict[str, Any] = {}


def _entry_key(entry: PolicyEntry, suites: Sequence[str], n_seeds: int, duration: float) -> str:
    """Identifies one policy's results for one benchmark configuration (for resuming)."""
    desc = json.dumps({"label": entry.label, "info": entry.info, "suites": list(suites), "seeds": n_seeds,
                       "duration": duration}, sort_keys=True, default=str)
    return hashlib.sha256(desc.encode()).hexdigest()[:16]


def _save_partial(path: Path, result: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    with open(tmp, "wb") as fh:
        pickle.dump(result, fh)
    os.replace(tmp, path)


def _load_partial(path: Path) -> Any:
    if not path.is_file():
        return None
    try:
        with open(path, "rb") as fh:
            return pickle.load(fh)
    except (OSError, pickle.UnpicklingError, EOFError):
        return None


def _run_job(index: int) -> tuple[int, list[dict[str, Any]], dict[str, Any], float]:
    s = _JOB_STATE
    t0 = time.perf_counter()
    rows, traces = evaluate_policy_on(s["entries"][index], s["specs"], n_seeds=s["n_seeds"], duration=s["duration"])
    return index, rows, traces, time.perf_counter() - t0


def run_benchmark(entries: Sequence[PolicyEntry], *, suites: Sequence[str], n_seeds: int, duration: float,
                  out: Path, plots: bool = True, show_progress: bool = True,
                  jobs: int = 1) -> tuple[list[dict[str, Any]], str]:
    """Evaluate every entry on every suite; write the CSV, the Markdown table and the plots.

    Args:
        entries: The policies.
        suites: Suite names (see :data:`baselines.suites.SUITES`).
        n_seeds: Episodes per randomised suite.
        duration: Episode length [s].
        out: Output folder (created).
        plots: Write the PNG plots.
        show_progress: A progress bar on stderr (steps with one job, policies with several).
        jobs: Worker processes, one policy each at a time (each single-threaded); results do not
            depend on it.

    Each finished policy is saved under ``<out>/.partial/``: an interrupted run (Ctrl-C) resumes
    from there when rerun with the same arguments; a completed run removes the folder.
    """
    specs = suite_specs(suites)
    per_entry_steps = int(round(duration / 1e-3))
    bar = None
    if show_progress:
        try:
            from tqdm import tqdm

            bar = tqdm(total=per_entry_steps * len(entries) if jobs == 1 else len(entries),
                       unit="step" if jobs == 1 else "policy", desc="benchmark", file=sys.stderr, mininterval=1.0)
        except ImportError:
            bar = None
    results: list[tuple[list[dict[str, Any]], dict[str, Any]] | None] = [None] * len(entries)
    partial = out / ".partial"
    keys = [_entry_key(e, suites, n_seeds, duration) for e in entries]
    for i, key in enumerate(keys):  # an interrupted run left these: resume from them
        results[i] = _load_partial(partial / f"{key}.pkl")
        if results[i] is not None and bar is not None:
            bar.update(per_entry_steps if jobs == 1 else 1)
    todo = [i for i in range(len(entries)) if results[i] is None]
    # torch's thread pools do not survive a fork: models run in this process, controllers in the pool
    pooled = [i for i in todo if "model" not in entries[i].info] if jobs > 1 and len(todo) > 1 else []
    local = [i for i in todo if i not in pooled]
    t0 = time.perf_counter()
    if pooled:
        import multiprocessing as mp

        _JOB_STATE.update(entries=list(entries), specs=specs, n_seeds=n_seeds, duration=duration)
        # fork: the workers inherit the policy factories (closures) and the compiled kernels' cache
        with mp.get_context("fork").Pool(min(jobs, len(pooled))) as pool:
            for i, rows_i, traces_i, _ in pool.imap_unordered(_run_job, pooled):
                results[i] = (rows_i, traces_i)
                _save_partial(partial / f"{keys[i]}.pkl", results[i])
                if bar is not None:
                    bar.set_postfix_str(entries[i].label)
                    bar.update(1)
        _JOB_STATE.clear()
    if local:
        for i in local:
            entry = entries[i]
            if bar is not None:
                bar.set_postfix_str(entry.label)
            last = [0]

            def tick(k: int, last: list[int] = last) -> None:
                if bar is not None:
                    bar.update(k - last[0] if k > last[0] else k)
                    last[0] = k

            results[i] = evaluate_policy_on(entry, specs, n_seeds=n_seeds, duration=duration,
                                            progress=tick if jobs == 1 else None)
            _save_partial(partial / f"{keys[i]}.pkl", results[i])
            if bar is not None and jobs > 1:
                bar.update(1)
    if bar is not None:
        bar.close()
    wall = time.perf_counter() - t0
    rows: list[dict[str, Any]] = []
    traces: dict[str, dict[str, Any]] = {}
    for entry, res in zip(entries, results):
        assert res is not None
        rows.extend(res[0])
        for key, trace in res[1].items():
            traces.setdefault(key, {})[entry.label] = trace
    robot_seconds = sum(x["duration"] for x in rows)
    labels = [e.label for e in entries]
    meta = {"command": " ".join(["mecanum-bench"] + list(sys.argv[1:])) if Path(sys.argv[0]).name in
            ("mecanum-bench", "benchmark.py", "-m") else "baselines.benchmark.run_benchmark()",
            "episodes": f"{len(rows)} ({len(entries)} policies × {len(rows) // max(1, len(entries))})",
            "episode length": f"{duration:g} s at a 1 kHz control rate",
            "wall time": f"{wall:.1f} s with {jobs} worker process(es)",
            "simulated robot-seconds per wall-second": f"{robot_seconds / wall:,.0f}"}
    text = make_table(rows, policies=labels, suites=suites, meta=meta)
    out.mkdir(parents=True, exist_ok=True)
    write_csv(rows, out / "benchmark.csv")
    _write_atomic(out / "benchmark.md", text + "\n")
    if plots:
        from .plots import plot_rmse_box, plot_scenario

        for key, per_policy in traces.items():
            plot_scenario(key, per_policy, out / "plots")
        plot_rmse_box(rows, labels, suites, out / "plots" / "rmse_by_suite.png")
    shutil.rmtree(partial, ignore_errors=True)
    return rows, text


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point ``mecanum-bench``."""
    ap = argparse.ArgumentParser(prog="mecanum-bench", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--policies", nargs="+", default=None,
                    help="labels or controller names to run (default: all available)")
    ap.add_argument("--suites", nargs="+", default=list(SUITES), choices=list(SUITES), help="scenario suites")
    ap.add_argument("--seeds", type=int, default=32,
                    help="episodes per randomised suite (split across its scenarios)")
    ap.add_argument("--duration", type=float, default=20.0, help="episode length [s]")
    ap.add_argument("--out", type=Path, default=Path("results"), help="output folder")
    ap.add_argument("--tuned", type=Path, default=TUNED_GAINS_FILE, help="tuned-gains file (skipped if absent)")
    ap.add_argument("--model", type=Path, nargs="*", default=None,
                    help="models saved by mecanum-train (default: the shipped models that installed packages register)")
    ap.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    ap.add_argument("--sweep", action="store_true", help="also run the one-factor-at-a-time robustness sweeps")
    ap.add_argument("--sweep-seeds", type=int, default=8, help="episodes per sweep point")
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1),
                    help="worker processes (one policy each; results do not depend on it)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    if args.seeds < 1:
        ap.error(f"--seeds must be >= 1, got {args.seeds}")
    if args.jobs < 1:
        ap.error(f"--jobs must be >= 1, got {args.jobs}")
    if not 0 < args.duration <= 600:
        ap.error(f"--duration must be in (0, 600] s, got {args.duration}")
    try:
        entries = default_policies(tuned_file=args.tuned, models=args.model or (),
                                   discover=args.model is None)
    except ValueError as exc:
        ap.error(str(exc))
    if args.policies:
        wanted = set(args.policies)
        chosen = [e for e in entries if e.label in wanted or e.info.get("controller") in wanted]
        missing = wanted - {e.label for e in chosen} - {e.info.get("controller") for e in chosen}
        if missing:
            ap.error(f"unknown policies {sorted(missing)}; available: {[e.label for e in entries]}")
        entries = chosen
    rows, text = run_benchmark(entries, suites=args.suites, n_seeds=args.seeds, duration=args.duration,
                               out=args.out, plots=not args.no_plots, show_progress=not args.no_progress,
                               jobs=args.jobs)
    print(text)
    if args.sweep:
        run_sweeps(entries, n_seeds=args.sweep_seeds, duration=args.duration, out=args.out)
    print(f"\nwrote {args.out / 'benchmark.md'} and {args.out / 'benchmark.csv'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
