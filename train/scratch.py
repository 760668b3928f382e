"""SB3 PPO from scratch on ``MecanumTrackAgent-v0``: training by id, its learning curve, its benchmark row.

    python -m train.scratch train --seed 0 --out runs/scratch/seed0      # one seed (about 20 min, 1 thread)
    python -m train.scratch plot runs/scratch/seed0 runs/scratch/seed1 runs/scratch/seed2 --out results/rl/agent_id

``train`` reads the hyperparameters of ``MecanumTrackAgent-v0`` in hyperparams/ppo.yml (the rl-zoo3 file,
one home for them), trains PPO on the id's rows batched in one stepper (:func:`mecanum_env.sb3.agent_vec_env`,
each row ``make_vec_env``'s env of the id bit for bit; seeds ``SEED_BASE["train"] + 1000·seed + i``),
and every ``--eval-freq`` agent steps evaluates the deterministic policy on ``--eval-episodes`` fixed
held-out episodes of the id (``train_eval`` seeds): the return and the position RMSE over every plant
step. Zero torque, iPD and iPDSMC (the paper's gains, at the plant's 1 kHz, the same ±5 N·m bound) run on
the same episodes. At the end the model runs as a 1 kHz policy (:class:`train.agent_rate.AgentRatePolicy`)
on the benchmark's default suites: its benchmark rows. ``plot`` draws the seeds' curves beside the
controllers and writes the summary with the benchmark table.
"""

from __future__ import annotations

import argparse
import ast
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mecanum_env import AGENT_ENV_ID
from mecanum_env.agent_env import TorqueSide, agent_stepper
from mecanum_env.batch import RobotBatch

__all__ = ["HYPERPARAMS", "evaluate", "load_hyperparams", "main"]

#: The rl-zoo3 hyperparameter file whose ``MecanumTrackAgent-v0`` entry this trains with.
HYPERPARAMS = Path(__file__).resolve().parents[1] / "hyperparams" / "ppo.yml"
#: rl-zoo3 keys that are not PPO arguments.
_ZOO_KEYS = ("n_envs", "n_timesteps", "policy", "normalize")
#: The controllers run on the evaluation episodes beside the agent.
CONTROLLERS: tuple[str, ...] = ("zero", "ipd", "ipdsmc")


def load_hyperparams(path: str | Path = HYPERPARAMS, env_id: str = AGENT_ENV_ID) -> dict[str, Any]:
    """The rl-zoo3 entry of ``env_id`` in ``path``: plain values only (no code is evaluated).

    Returns:
        ``n_envs``, ``n_timesteps``, ``policy``, ``normalize`` (VecNormalize's keyword arguments, {} for
        none) and ``ppo`` (the remaining PPO keyword arguments).

    Raises:
        ValueError: One line if the file, the entry or a value is missing or not a plain value.
    """
    import yaml

    p = Path(path)
    if not p.is_file():
        raise ValueError(f"hyperparameter file {p} does not exist")
    entry = (yaml.safe_load(p.read_text(encoding="utf-8")) or {}).get(env_id)
    if not isinstance(entry, dict):
        raise ValueError(f"{p} has no entry {env_id!r}")
    missing = [k for k in _ZOO_KEYS[:3] if k not in entry]
    if missing:
        raise ValueError(f"{p}: {env_id} lacks {missing}")
    norm = entry.get("normalize", False)
    try:
        normalize = ast.literal_eval(norm) if isinstance(norm, str) else ({} if not norm else {"norm_obs": True})
    except (ValueError, SyntaxError):
        raise ValueError(f"{p}: {env_id}.normalize must be a literal dict, got {norm!r}") from None
    if normalize.get("norm_obs", True) and normalize:
        raise ValueError(f"{p}: {env_id}.normalize must set 'norm_obs': False (the id's observations are scaled, "
                         f"and a policy with observation statistics would need them to run in the benchmark)")
    ppo = {k: v for k, v in entry.items() if k not in _ZOO_KEYS}
    if isinstance(ppo.get("policy_kwargs"), str):
        raise ValueError(f"{p}: {env_id}.policy_kwargs must be a mapping (no code is evaluated)")
    return {"n_envs": int(entry["n_envs"]), "n_timesteps": int(float(entry["n_timesteps"])),
            "policy": str(entry["policy"]), "normalize": dict(normalize), "ppo": ppo}


class _RecordingSide(TorqueSide):
    """The id's side, also summing each row's squared position error and plant steps (for the RMSE)."""

    def __init__(self, period: int, max_torque: float, batch: RobotBatch) -> None:
        super().__init__(period, max_torque, batch)
        self.sq = np.zeros(batch.n)
        self.steps = np.zeros(batch.n)

    def on_plant_step(self, batch: RobotBatch, alive: np.ndarray) -> None:
        e = batch.err[alive]
        self.sq[alive] += e[:, 0] ** 2 + e[:, 1] ** 2
        self.steps[alive] += 1


class _ControllerSide(_RecordingSide):
    """A 1 kHz controller in the id's place (its action ignored): same episodes, bound, reward and RMSE."""

    def __init__(self, period: int, max_torque: float, batch: RobotBatch, *, name: str) -> None:
        super().__init__(period, max_torque, batch)
        from baselines import make_policy

        self.policy = None if name == "zero" else make_policy(name, dt=batch.dt, max_torque=max_torque)

    def reset(self, n: int) -> None:
        super().reset(n)
        if self.policy is not None:
            self.policy.controller.reset(batch_size=n)

    def reset_rows(self, mask: np.ndarray) -> None:
        super().reset_rows(mask)
        if self.policy is not None:
            self.policy.controller.reset(rows=mask)

    def decide(self, action: np.ndarray) -> None:
        super().decide(np.zeros_like(action))

    def command(self, obs: np.ndarray, j: int) -> np.ndarray:
        from .core import finite_rows

        if self.policy is None:
            return self._cmd
        tau, _ = self.policy.predict(finite_rows(obs))
        return np.ascontiguousarray(tau, dtype=np.float64)


def evaluate(model: Any, *, seeds: Sequence[int], controller: str | None = None,
             **env_kwargs: Any) -> dict[str, np.ndarray]:
    """One episode of ``MecanumTrackAgent-v0`` (``env_kwargs`` as for gym.make) per seed: the deterministic
    ``model``, or a controller (``"zero"``, or a :func:`baselines.make_policy` name) at the plant's rate.

    Returns:
        Per episode: ``return`` (the id's reward summed), ``rmse_pos`` [m] over every plant step,
        ``diverged``.
    """
    n = len(seeds)

    def side(period: int, max_torque: float, batch: RobotBatch) -> TorqueSide:
        if controller is None:
            return _RecordingSide(period, max_torque, batch)
        return _ControllerSide(period, max_torque, batch, name=controller)

    st = agent_stepper(n, side=side, **env_kwargs)
    obs, _ = st.reset([int(s) for s in seeds])
    done = np.zeros(n, dtype=bool)
    ret = np.zeros(n)
    diverged = np.zeros(n, dtype=bool)
    sq, steps = np.zeros(n), np.zeros(n)
    rec = st.side
    while not done.all():
        act = np.zeros((n, 4), np.float32) if model is None else model.predict(obs, deterministic=True)[0]
        r, term, trunc, _ = st.step(act)
        live = ~done
        ret[live] += r[live]
        end = (term | trunc) & live
        diverged |= term & live
        sq[end], steps[end] = rec.sq[end], rec.steps[end]
        done |= end
        if (term | trunc).any():
            st.restart(term | trunc)
        obs = st.observation()
    return {"return": ret, "rmse_pos": np.sqrt(sq / np.maximum(steps, 1)), "diverged": diverged}


def _eval_seeds(n: int) -> list[int]:
    from baselines.suites import SEED_BASE

    return [SEED_BASE["train_eval"] + i for i in range(n)]


def _train(args: argparse.Namespace) -> int:
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from baselines.benchmark.evaluate import evaluate_policy_on
    from baselines.benchmark.report import write_csv
    from baselines.io import atomic_write_json, provenance
    from baselines.registry import PolicyEntry
    from baselines.suites import suite_specs
    from mecanum_env.sb3 import StepperVecEnv

    from .agent_rate import AgentRatePolicy
    from .vec_env import row_seeds

    hp = load_hyperparams(args.hyperparams)
    steps = args.steps or hp["n_timesteps"]
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    prov = provenance(["python -m train.scratch", *args.argv])
    torch.set_num_threads(args.threads)
    seeds = _eval_seeds(args.eval_episodes)

    class Rows(StepperVecEnv):
        def seed(self, seed: int | None = None) -> list[int | None]:  # training rows apart from every other use
            self._seeds = row_seeds(args.seed if seed is None else seed, self.num_envs)
            return list(self._seeds)

    n_envs = hp["n_envs"]
    venv = VecMonitor(Rows(agent_stepper(n_envs)))
    if hp["normalize"]:
        venv = VecNormalize(venv, gamma=float(hp["ppo"].get("gamma", 0.99)), **hp["normalize"])
    model = PPO(hp["policy"], venv, seed=args.seed, device="cpu", verbose=0, **hp["ppo"])
    curve: list[dict[str, Any]] = []
    t0 = time.perf_counter()

    def record() -> None:
        m = evaluate(model, seeds=seeds)
        curve.append({"seed": args.seed, "timesteps": int(model.num_timesteps),
                      "wall_s": round(time.perf_counter() - t0, 1), "return": float(m["return"].mean()),
                      "rmse_pos_mm": float(m["rmse_pos"].mean() * 1e3), "diverged": float(m["diverged"].mean())})
        c = curve[-1]
        print(f"{c['timesteps']:>9} steps  {c['wall_s']:>7.0f} s  return {c['return']:>10.1f}  "
              f"RMSE {c['rmse_pos_mm']:8.2f} mm  diverged {c['diverged']:.0%}", flush=True)

    class Every(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.next = args.eval_freq

        def _on_step(self) -> bool:
            if self.num_timesteps >= self.next:
                self.next += args.eval_freq
                record()
            return True

    record()
    model.learn(steps, callback=Every())
    train_s = time.perf_counter() - t0
    if not curve or curve[-1]["timesteps"] != model.num_timesteps:
        record()
    model.save(out / "model.zip")
    if isinstance(venv, VecNormalize):
        venv.save(str(out / "vecnormalize.pkl"))
    base = [{"policy": name, **{k: float(np.mean(v)) for k, v in evaluate(None, seeds=seeds, controller=name).items()}}
            for name in CONTROLLERS]
    for b in base:
        b["rmse_pos_mm"] = b.pop("rmse_pos") * 1e3
    atomic_write_json(out / "curve.json", curve)
    atomic_write_json(out / "controllers.json", base)
    bench_rows: list[dict[str, Any]] = []
    if args.bench_seeds:
        label = f"PPO on {AGENT_ENV_ID} (seed {args.seed})"
        entry = PolicyEntry(label, lambda dt, overrides: AgentRatePolicy(model.policy, label=label))
        bench_rows, _ = evaluate_policy_on(entry, suite_specs(), n_seeds=args.bench_seeds, duration=20.0,
                                           keep_traces=False)
        write_csv(bench_rows, out / "bench.csv")
    atomic_write_json(out / "run.json", {
        "env_id": AGENT_ENV_ID, "algo": "ppo", "seed": args.seed, "steps": int(model.num_timesteps),
        "train_wall_s": round(train_s, 1), "threads": args.threads, "hyperparams": hp,
        "eval_seeds": seeds, "curve": "curve.json", "controllers": "controllers.json", "bench_seeds": args.bench_seeds, "provenance": prov})
    print(f"{model.num_timesteps} steps in {train_s:.0f} s; wrote {out}")
    return 0


def _plot(args: argparse.Namespace) -> int:
    from baselines.benchmark.readme import results_table
    from baselines.benchmark.report import read_csv
    from baselines.io import atomic_write_json, atomic_write_text, provenance
    from baselines.plots import new_figure, save_figure

    runs = [Path(r) for r in args.runs]
    for r in runs:
        if not (r / "curve.json").is_file():
            raise ValueError(f"run folder {r} has no curve.json (python -m train.scratch train --out {r})")
    fig = new_figure(figsize=(10, 4), dpi=120)
    ax_r, ax_e = fig.subplots(1, 2)
    finals, bench = [], []
    for i, r in enumerate(runs):
        c = _read_json(r / "curve.json")
        x = [float(row["timesteps"]) / 1e6 for row in c]
        ax_r.plot(x, [float(row["return"]) for row in c], color=f"C{i}", label=f"PPO seed {c[0]['seed']}")
        ax_e.plot(x, [float(row["rmse_pos_mm"]) for row in c], color=f"C{i}", label=f"PPO seed {c[0]['seed']}")
        finals.append(c[-1])
        if (r / "bench.csv").is_file():
            bench += read_csv(r / "bench.csv")
    ctrl = _read_json(runs[0] / "controllers.json")
    for j, row in enumerate(ctrl):
        style = {"color": f"C{len(runs) + j}", "ls": "--", "lw": 1, "label": f"{row['policy']} (same episodes)"}
        ax_r.axhline(float(row["return"]), **style)
        ax_e.axhline(float(row["rmse_pos_mm"]), **style)
    ax_r.set_ylabel("return (deterministic, held-out episodes)")
    ax_r.set_yscale("symlog", linthresh=100.0)
    ax_e.set_ylabel("position RMSE [mm]")
    ax_e.set_yscale("log")
    for ax in (ax_r, ax_e):
        ax.set_xlabel("agent steps [millions]")
        ax.grid(True, which="both", alpha=0.3)
    ax_e.legend(fontsize=7)
    fig.suptitle(f"SB3 PPO from scratch on {AGENT_ENV_ID} ({len(runs)} seeds)", fontsize=9)
    fig.tight_layout()
    png = save_figure(fig, Path(str(args.out) + ".png"), dpi=120)
    lines = [f"# SB3 PPO from scratch on {AGENT_ENV_ID}", "",
             "Held-out episodes (the same for every row): mean return and position RMSE at the end of training.", "",
             "| row | agent steps | train wall [s] | return | RMSE pos [mm] | diverged |", "|---|---:|---:|---:|---:|---:|"]
    metas = [_read_json(r / "run.json") for r in runs]
    for meta, f in zip(metas, finals):
        lines.append(f"| PPO seed {f['seed']} | {int(float(f['timesteps']))} | {meta.get('train_wall_s', '')} | "
                     f"{float(f['return']):.1f} | {float(f['rmse_pos_mm']):.2f} | {float(f['diverged']):.0%} |")
    for row in ctrl:
        lines.append(f"| {row['policy']} | – | – | {float(row['return']):.1f} | {float(row['rmse_pos_mm']):.2f} | "
                     f"{float(row['diverged']):.0%} |")
    if bench:
        lines += ["", "Benchmark rows (mecanum-bench's default suites and seeds, 20 s; position RMSE [mm] / J):", "",
                  results_table(bench)]
    atomic_write_text(Path(str(args.out) + ".md"), "\n".join(lines) + "\n")
    # the numbers the tables show and what produced each run: a results file that stands without runs/
    run_records = []
    for r, f, meta in zip(runs, finals, metas):
        run_records.append({"folder": str(r), "seed": f["seed"], "final": f, "train_wall_s": meta.get("train_wall_s"),
                            "eval_seeds": meta.get("eval_seeds"), "provenance": meta.get("provenance")})
    atomic_write_json(Path(str(args.out) + ".json"), {
        "runs": run_records, "controllers": ctrl, "figure": png.name,
        "provenance": provenance(["python -m train.scratch", *args.argv])})
    print(f"wrote {png} and {args.out}.md")
    return 0


def _read_json(path: Path) -> Any:
    import json

    return json.loads(path.read_text(encoding="utf-8")) if path.is_file() else {}


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m train.scratch", description=(__doc__ or "").split("\n\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)
    t = sub.add_parser("train", help="train one seed", formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    t.add_argument("--seed", type=int, default=0, help="model seed, in [0, 100)")
    t.add_argument("--steps", type=int, default=None, help="agent steps (default: the yml's n_timesteps)")
    t.add_argument("--eval-freq", type=int, default=100_000, help="agent steps between evaluations")
    t.add_argument("--eval-episodes", type=int, default=8, help="held-out episodes per evaluation")
    t.add_argument("--bench-seeds", type=int, default=40, help="episodes per benchmark suite at the end (0: none)")
    t.add_argument("--hyperparams", type=Path, default=HYPERPARAMS, help="rl-zoo3 hyperparameter file")
    t.add_argument("--threads", type=int, default=1, help="torch threads")
    t.add_argument("--out", type=Path, default=Path("runs/scratch/seed0"), help="run folder")
    p = sub.add_parser("plot", help="draw the curves of finished runs")
    p.add_argument("runs", nargs="+", help="run folders of `train`")
    p.add_argument("--out", type=Path, default=Path("runs/scratch/agent_id"), help="output path without suffix")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m train.scratch train [options]`` or ``python -m train.scratch plot RUN ... --out PREFIX``."""
    from baselines.cli_kit import write_errors

    ap = build_parser()
    args = ap.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    try:
        if args.command == "train":
            checks = (("--seed", args.seed, 0, 99), ("--eval-freq", args.eval_freq, 1, 10**8),
                      ("--eval-episodes", args.eval_episodes, 1, 1000), ("--bench-seeds", args.bench_seeds, 0, 1000),
                      ("--threads", args.threads, 1, 256))
            for flag, v, lo, hi in checks + ((("--steps", args.steps, 1, 10**9),) if args.steps is not None else ()):
                if not lo <= v <= hi:
                    ap.error(f"argument {flag}: must be in [{lo}, {hi}], got {v}")
            load_hyperparams(args.hyperparams)  # before any work
            with write_errors(ap):
                return _train(args)
        with write_errors(ap):
            return _plot(args)
    except ValueError as exc:
        ap.error(str(exc))
    return 2


if __name__ == "__main__":
    raise SystemExit(main())
