"""Convergence of the MuJoCo plant: contact time constant × physics step × roller count, and what each gives.

    python benchmarks/mujoco_convergence.py [--out results/mujoco/convergence.md]
    python benchmarks/mujoco_convergence.py --quick        # the default settings only

For every setting, on the nominal plant with Coulomb wheel friction off (so that eq. 13's steady
wheel speed under a torque τ is τ/D_θ exactly), seed 0 (the roller phases):

* *forward* and *strafe*: 0.25 N·m per wheel in the forward (1, 1, 1, 1) and strafe (1, −1, 1, −1)
  patterns for 4 s; over the last 2 s: the mean wheel speed over eq. 13's 1.25 rad/s (*ω ratio*),
  the chassis speed over eq. 13's (*v ratio*; strafing, this is the ω ratio times the strafing
  gain), the peak-to-peak wheel-speed ripple over its mean, the largest roller penetration, the
  fraction of time a wheel stands on two rollers, the fraction of time one of the four wheels has no
  contact at all (the rigid chassis rocking on three wheels), and the chassis' heave peak to peak;
* *static*: the mean penetration of the settled robot at rest;
* *mixed*: the cross-validation profile of ``mecanum_env.mujoco.crossval.PROFILES`` (μ = 1, 10 s):
  the largest position deviation from eq. 13 over the path, the largest heading deviation and the
  speed ratio (docs/mujoco.md §2);
* the second table: the default setting with one option changed (:data:`VARIANTS`: thinner collision
  rollers, the pyramidal cone, ``impratio`` 10, all wheels in phase);
* the third table, at the default setting: the resisting torque beyond D_θ·ω at 1, 2 and 4 rad/s
  (τ = 0.2, 0.4, 0.8 N·m), forward and strafing, and the strafing gain v_x/(R ω) against the mean
  of cos ψ over a roller's contact arc ±π/n, sin(π/n)/(π/n).

Runs in one process, one thread (a few minutes). Needs the ``mujoco`` extra.
"""

from __future__ import annotations

import argparse
import itertools
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

from baselines.cli_kit import usage_errors, write_errors
from baselines.io import atomic_write_text, check_writable_dir, provenance
from mecanum_env import RobotParams
from mecanum_env.mujoco.crossval import PROFILES, agreement, open_loop
from mecanum_env.mujoco.env import MecanumTrackMuJoCoEnv
from mecanum_env.mujoco.model import MuJoCoOptions

FORWARD = np.array([1.0, 1.0, 1.0, 1.0])
STRAFE = np.array([1.0, -1.0, 1.0, -1.0])
#: The grid: contact time constant [s], physics step [s] (1 ms control period, 1 or 2 substeps), rollers;
#: a time constant shorter than two physics steps is left out (MuJoCo would stiffen it to two).
TIMECONSTS = (0.001, 0.002, 0.005, 0.01)
TIMESTEPS = (1e-3, 5e-4)
ROLLERS = (10, 20, 32)
#: The variants of the second table, each the default setting with these options changed: collision
#: rollers thinner than the default 0.4 R (a real wheel's are about 0.2 R), the other friction cone,
#: a stiffer friction impedance, all wheels in phase.
VARIANTS: dict[str, dict] = {
    "roller_radius 0.3": {"roller_radius": 0.3},
    "roller_radius 0.2": {"roller_radius": 0.2},
    "pyramidal cone": {"cone": "pyramidal"},
    "impratio 10": {"impratio": 10.0},
    "aligned phases": {"roller_phases": "aligned"},
}
_NO_COULOMB = {"coulomb_friction": (0.0, 0.0, 0.0, 0.0)}


@dataclass
class Drive:
    """A constant-torque run's steady half (see the module docstring); speeds [rad/s, m/s], lengths [m]."""

    wheel_speed: float
    chassis_speed: float
    ripple: float
    penetration: float
    two_rollers: float
    off_floor: float
    heave_p2p: float
    ripple_hz: float
    static_penetration: float


def drive(pattern: np.ndarray, torque: float, opts: dict, *, substeps: int, duration: float = 4.0,
          seed: int = 0) -> Drive:
    """``torque``·``pattern`` [N·m] from rest for ``duration`` s on the nominal plant, Coulomb friction off."""
    env = MecanumTrackMuJoCoEnv(preset="ideal", substeps=substeps, duration=duration, mujoco=opts,
                                max_position_error=1e6, max_heading_error=1e6)
    env.reset(seed=seed, options={"params": _NO_COULOMB})
    model, data = env.model, env.data
    wheel_of_body = np.full(model.nbody, -1)
    for i in range(1, 5):
        for j in range(model.nbody):
            if model.body(j).name.startswith(f"roller{i}_"):
                wheel_of_body[j] = i - 1
    wheel_of_geom = wheel_of_body[model.geom_bodyid]
    static = -float(np.mean(data.contact.dist[: data.ncon])) if data.ncon else 0.0
    n = round(duration / env.dt)
    half = n // 2
    w, v, z = np.empty((n, 4)), np.empty(n), np.empty(n)
    pen, two, off = np.zeros(n), np.zeros(n), np.ones(n)
    dofs = env.wheel_dofs
    act = (torque * pattern).astype(np.float32)
    for k in range(n):
        env.step(act)
        w[k] = data.qvel[dofs]
        v[k] = math.hypot(data.qvel[0], data.qvel[1])
        z[k] = data.qpos[2]
        if data.ncon:
            pen[k] = -float(data.contact.dist[: data.ncon].min())
            wheels = wheel_of_geom[data.contact.geom[: data.ncon]].max(axis=1)
            per_wheel = np.bincount(wheels, minlength=4)
            two[k] = float(np.mean(per_wheel >= 2))
            off[k] = float(np.any(per_wheel == 0))
    env.close()
    ws = np.abs(w[half:])
    mean_w = float(ws.mean())
    trace = ws.mean(axis=1)
    spec = np.abs(np.fft.rfft(trace - trace.mean()))
    freq = np.fft.rfftfreq(trace.size, env.dt)
    return Drive(wheel_speed=mean_w, chassis_speed=float(v[half:].mean()),
                 ripple=float(np.ptp(trace) / mean_w), penetration=float(pen[half:].max()),
                 two_rollers=float(two[half:].mean()), off_floor=float(off[half:].mean()), heave_p2p=float(np.ptp(z[half:])),
                 ripple_hz=float(freq[1 + np.argmax(spec[1:])]), static_penetration=static)


def setting_row(timeconst: float, timestep: float, n_rollers: int, seed: int, **extra: float) -> dict:
    """Every measurement of one setting (see the module docstring); ``extra``: more MuJoCo options."""
    substeps = round(1e-3 / timestep)
    opts = {"contact_timeconst": timeconst, "n_rollers": n_rollers, **extra}
    t0 = time.perf_counter()
    fwd = drive(FORWARD, 0.25, opts, substeps=substeps, seed=seed)
    st = drive(STRAFE, 0.25, opts, substeps=substeps, seed=seed)
    pr = PROFILES["mixed"]
    ag = agreement(open_loop(pr["torque"], duration=pr["duration"], mujoco={**pr["mujoco"], **opts},
                             substeps=substeps, seed=seed))
    eq13_w = 0.25 / RobotParams().viscous_friction
    eq13_v = eq13_w * RobotParams().wheel_radius
    return {"timeconst": timeconst, "timestep": timestep, "n_rollers": n_rollers, "extra": extra,
            "fwd_w": fwd.wheel_speed / eq13_w, "fwd_v": fwd.chassis_speed / eq13_v,
            "st_w": st.wheel_speed / eq13_w, "st_v": st.chassis_speed / eq13_v,
            "fwd_ripple": fwd.ripple, "st_ripple": st.ripple, "st_ripple_hz": st.ripple_hz,
            "static_pen": fwd.static_penetration, "pen": max(fwd.penetration, st.penetration),
            "two": st.two_rollers, "off": max(fwd.off_floor, st.off_floor), "heave": max(fwd.heave_p2p, st.heave_p2p),
            "dev": ag["position_dev_per_path"], "head": ag["max_heading_dev"], "ratio": ag["speed_ratio"],
            "seconds": time.perf_counter() - t0}


def explain_rows(seed: int) -> list[dict]:
    """At the default setting: resisting torque beyond D_θ ω and the strafing gain, at 1, 2 and 4 rad/s."""
    p = RobotParams()
    rows = []
    for name, pattern in (("forward", FORWARD), ("strafe", STRAFE)):
        for tau in (0.2, 0.4, 0.8):
            d = drive(pattern, tau, {}, substeps=1, seed=seed)
            rows.append({"motion": name, "tau": tau, "w": d.wheel_speed,
                         "extra": tau - p.viscous_friction * d.wheel_speed,
                         "gain": d.chassis_speed / (p.wheel_radius * d.wheel_speed),
                         "ripple": d.ripple, "ripple_hz": d.ripple_hz,
                         "roller_hz": MuJoCoOptions().n_rollers * d.wheel_speed / (2 * math.pi)})
    return rows


def _ripple(opts: MuJoCoOptions) -> float:
    """The envelope ripple of the nominal wheel with ``opts``' rollers [m]."""
    return opts.geometry(RobotParams().wheel_radius).ripple(opts.n_rollers, opts.roller_angle)


def _table(rows: list[dict]) -> list[str]:
    lines = ["| τ_c [ms] | step [ms] | rollers | ω ratio fwd / strafe | v ratio fwd / strafe | ripple fwd / strafe "
             "[%] | strafe ripple [Hz] | penetration static / max [mm] | two rollers [%] | a wheel off the floor [%] "
             "| heave p2p [µm] | mixed: dev./path | heading dev. [mrad] | speed ratio | run [s] |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(
            f"| {1e3 * r['timeconst']:g} | {1e3 * r['timestep']:g} | {r['n_rollers']} "
            f"| {r['fwd_w']:.4f} / {r['st_w']:.4f} | {r['fwd_v']:.4f} / {r['st_v']:.4f} "
            f"| {100 * r['fwd_ripple']:.2f} / {100 * r['st_ripple']:.2f} | {r['st_ripple_hz']:.1f} "
            f"| {1e3 * r['static_pen']:.3f} / {1e3 * r['pen']:.3f} | {100 * r['two']:.0f} | {100 * r['off']:.1f} | {1e6 * r['heave']:.1f} "
            f"| {r['dev']:.4f} | {1e3 * r['head']:.2f} | {r['ratio']:.4f} | {r['seconds']:.1f} |")
    return lines


def _explain_table(rows: list[dict]) -> list[str]:
    n = MuJoCoOptions().n_rollers
    sinc = math.sin(math.pi / n) / (math.pi / n)
    lines = [f"| motion | τ [N·m] | ω [rad/s] | τ − D_θ ω [mN·m] | (τ − D_θ ω)/ω [mN·m·s] | v/(R ω) "
             f"(mean cos ψ = {sinc:.4f}) | ripple p2p [%] | ripple at [Hz] | roller passing n ω/2π [Hz] |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['motion']} | {r['tau']:g} | {r['w']:.4f} | {1e3 * r['extra']:.2f} "
                     f"| {1e3 * r['extra'] / r['w']:.2f} | {r['gain']:.4f} | {100 * r['ripple']:.2f} "
                     f"| {r['ripple_hz']:.2f} | {r['roller_hz']:.2f} |")
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=None, help="write the tables here as Markdown (e.g. results/mujoco/convergence.md)")
    ap.add_argument("--seed", type=int, default=0, help="episode seed: the roller phases (default 0)")
    ap.add_argument("--quick", action="store_true", help="only the default setting and the second table")
    args = ap.parse_args(argv)
    if args.seed < 0:
        ap.error(f"--seed must be >= 0, got {args.seed}")
    if args.out:
        with usage_errors(ap):  # before the measurement
            check_writable_dir(Path(args.out).parent, name="--out's folder")
    d = MuJoCoOptions()
    grid = ([(d.contact_timeconst, 1e-3, d.n_rollers)] if args.quick
            else [(tc, h, n) for tc, h, n in itertools.product(TIMECONSTS, TIMESTEPS, ROLLERS) if tc >= 2 * h])
    rows = []
    for i, (tc, h, n) in enumerate(grid, start=1):
        rows.append(setting_row(tc, h, n, args.seed))
        print(f"[convergence] {i}/{len(grid)} τ_c {1e3 * tc:g} ms, step {1e3 * h:g} ms, {n} rollers "
              f"({rows[-1]['seconds']:.0f} s)", file=sys.stderr, flush=True)
    variants = []
    for label, extra in VARIANTS.items():
        variants.append(setting_row(d.contact_timeconst, 1e-3, d.n_rollers, args.seed, **extra))
        print(f"[convergence] {label}", file=sys.stderr, flush=True)
    explain = explain_rows(args.seed)
    command = "python benchmarks/mujoco_convergence.py" + (" --quick" if args.quick else "") + \
        (f" --seed {args.seed}" if args.seed else "") + (f" --out {args.out}" if args.out else "")
    lines = ["# MuJoCo plant: convergence over contact time constant × physics step × roller count", "",
             f"Seed {args.seed} (roller phases); defaults: τ_c = {1e3 * d.contact_timeconst:g} ms, "
             f"{d.n_rollers} rollers, 1 ms steps, {d.cone} cone. Columns: see the script's docstring.", ""]
    lines += _table(rows)
    lines += ["", "The default setting with one option changed (`VARIANTS`; the rollers' inertia is a real "
              "roller's in every row):", "",
              "| variant | envelope ripple [mm] |" + _table(variants)[0].split("|", 4)[4],
              "|---|---|" + "---|" * 12]
    lines += [f"| {label} | {1e3 * _ripple(MuJoCoOptions(**VARIANTS[label])):.3f} |" + line.split("|", 4)[4]
              for label, line in zip(VARIANTS, _table(variants)[2:])]
    lines += ["", f"At the default setting ({d.n_rollers} rollers, τ_c = {1e3 * d.contact_timeconst:g} ms, 1 ms "
              "steps), Coulomb friction off, steady state over the last 2 s of 4 s:", ""]
    lines += _explain_table(explain)
    lines += ["", f"Command: `{command}`", "", "Provenance:", "", "```", str(provenance()), "```", ""]
    text = "\n".join(lines)
    print(text)
    if args.out:
        with write_errors(ap):
            atomic_write_text(args.out, text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
