"""Cross-validation plots and table: the same wheel torques on eq. 13 and on the MuJoCo plant.

    python benchmarks/mujoco_crossval.py --out results/mujoco

Runs every profile of :data:`mecanum_env.mujoco.crossval.PROFILES` open loop on both plants, and the
*mixed* profile on every documented setting (:data:`~mecanum_env.mujoco.crossval.SETTINGS`), and
writes ``<out>/crossval.md`` (the agreement numbers, with provenance) and one PNG per profile.
Needs the ``mujoco`` and ``plot`` extras. The default ``--out`` is the git-ignored ``runs/mujoco``.
"""

from __future__ import annotations

import argparse
import io
import json
import sys
from pathlib import Path

import numpy as np

from baselines.cli_kit import write_errors
from baselines.io import atomic_write_bytes, atomic_write_text, check_writable_dir, provenance
from mecanum_env.mujoco.crossval import PROFILES, SETTINGS, Trajectories, agreement, open_loop

_LABELS = {"eq13": "eq. 13 (MecanumTrack-v0)", "mujoco": "MuJoCo (MecanumTrackMuJoCo-v0)"}


def _save(fig, path: Path) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    atomic_write_bytes(path, buf.getvalue())


def _plot(name: str, tr: Trajectories, extra: Trajectories | None, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 3.8))
    a, b = tr.eq13, tr.mujoco
    ax = axes[0]
    ax.plot(a[:, 0], a[:, 1], label=_LABELS["eq13"])
    ax.plot(b[:, 0], b[:, 1], "--", label=_LABELS["mujoco"])
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{name}: path")
    ax.axis("equal")
    ax.legend(fontsize=7)
    ax = axes[1]
    for st, style, lab in ((a, "-", "eq. 13"), (b, "--", "MuJoCo")):
        ax.plot(tr.t, np.hypot(st[:, 3], st[:, 4]), style, label=f"|v| {lab}")
        ax.plot(tr.t, st[:, 5], style, label=f"φ̇ {lab}")
    if extra is not None:
        ax.plot(extra.t, np.hypot(extra.mujoco[:, 3], extra.mujoco[:, 4]), ":", label="|v| MuJoCo, ellipsoid rollers")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("m/s, rad/s")
    ax.set_title("speed and yaw rate")
    ax.legend(fontsize=7)
    ax = axes[2]
    ax.plot(tr.t, 1e3 * np.hypot(b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]), label="position deviation")
    ax.set_ylabel("MuJoCo − eq. 13 position [mm]")
    ax.set_xlabel("t [s]")
    ax.set_title("deviation, and the chassis' heave")
    ax.legend(fontsize=7, loc="upper left")
    hv = ax.twinx()
    hv.plot(tr.t, 1e6 * (tr.heave - tr.heave[0]), color="tab:orange", lw=0.8, label="heave")
    if extra is not None:
        hv.plot(extra.t, 1e6 * (extra.heave - extra.heave[0]), ":", color="tab:green", lw=0.8,
                label="heave, ellipsoid rollers")
    hv.set_ylabel("MuJoCo chassis heave [µm]")
    hv.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    _save(fig, out / f"crossval_{name}.png")
    plt.close(fig)


HEADER = ("| profile | MuJoCo options | duration [s] | eq. 13 path [m] | max position dev. [mm] | dev. / path "
          "| max heading dev. [mrad] | speed ratio | velocity RMS dev. [m/s] | heave p2p [mm] |")


def profile_row(name: str, options: dict, duration: float, *, seed: int = 0) -> str:
    """One row of the table: ``name`` run open loop with MuJoCo ``options`` (a profile of PROFILES)."""
    tr = open_loop(PROFILES[name]["torque"], duration=duration, mujoco=options, seed=seed,
                   initial_state=_initial(PROFILES[name]))
    return table_row(name, options, duration, _agreement(tr))


def _initial(profile: dict) -> np.ndarray | None:
    state = profile.get("initial_state")
    return None if state is None else np.asarray(state, dtype=np.float64)


def table_row(label: str, options: dict, duration: float, ag: dict) -> str:
    """The Markdown row of one run's :func:`agreement` (with ``heave_p2p``)."""
    return (f"| {label} | {json.dumps(options)} | {duration:g} | {ag['path_length']:.3f} "
            f"| {1e3 * ag['max_position_dev']:.1f} | {ag['position_dev_per_path']:.3f} "
            f"| {1e3 * ag['max_heading_dev']:.1f} | {ag['speed_ratio']:.3f} | {ag['velocity_rms_dev']:.4f} "
            f"| {1e3 * ag['heave_p2p']:.3f} |")


def _agreement(tr: Trajectories) -> dict:
    ag = agreement(tr)
    ag["heave_p2p"] = float(np.ptp(tr.heave[tr.heave.size // 2:]))
    return ag


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("runs/mujoco"), help="output folder (default runs/mujoco)")
    args = ap.parse_args(argv)
    try:
        out = check_writable_dir(args.out, name="--out")
    except ValueError as exc:
        ap.error(str(exc))
    with write_errors(ap):  # the plots are written as the profiles run
        return _run(args, out)


def _run(args: argparse.Namespace, out: Path) -> int:
    rows = []
    for name, pr in PROFILES.items():
        print(f"[crossval] {name}", file=sys.stderr, flush=True)
        tr = open_loop(pr["torque"], duration=pr["duration"], mujoco=pr["mujoco"], initial_state=_initial(pr))
        extra = None
        if pr["mujoco"].get("roller_shape") == "capsule":  # the same run on the default rollers, for contrast
            extra = open_loop(pr["torque"], duration=pr["duration"],
                              mujoco={k: v for k, v in pr["mujoco"].items() if k != "roller_shape"})
        rows.append(table_row(name, pr["mujoco"], pr["duration"], _agreement(tr)))
        _plot(name, tr, extra, out)
    mixed = PROFILES["mixed"]
    settings = []
    for label, opts in SETTINGS.items():
        print(f"[crossval] mixed, {label}", file=sys.stderr, flush=True)
        settings.append(profile_row("mixed", {**mixed["mujoco"], **opts}, mixed["duration"]).replace(
            "| mixed |", f"| mixed, {label} |", 1))
    lines = ["# Cross-validation: the same wheel torques on eq. 13 and on MuJoCo", "",
             "Open loop, from rest at the origin, nominal Table 3 plant, seed 0 (MuJoCo's roller phases); profiles "
             "in `mecanum_env/mujoco/crossval.py` (`PROFILES`). Deviations are MuJoCo − eq. 13 over the run; "
             "*speed ratio* is MuJoCo's mean planar speed over eq. 13's; heave p2p is the chassis' vertical "
             "peak-to-peak over the second half.", "", HEADER, "|---|---|---|---|---|---|---|---|---|---|"]
    lines += rows
    lines += ["", "The *mixed* profile on every documented setting (`SETTINGS`):", "", HEADER,
              "|---|---|---|---|---|---|---|---|---|---|"]
    lines += settings
    lines += ["", "Command: `python benchmarks/mujoco_crossval.py --out " + str(args.out) + "`", "",
              "Provenance:", "", "```json", json.dumps(provenance(), indent=2), "```", ""]
    atomic_write_text(out / "crossval.md", "\n".join(lines))
    print(f"wrote {out / 'crossval.md'} and {len(rows)} plots", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
