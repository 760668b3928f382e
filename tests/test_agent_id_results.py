"""results/rl/agent_id_ppo.* (SB3 PPO from scratch on MecanumTrackAgent-v0, docs/rl.md) are tied to the code:
the controllers' rows rerun to the same numbers on the same held-out episodes of the id, and the committed
seed-0 model (read as weights, nothing unpickled) reruns to its final point of the learning curve."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from train.sb3_zip import PlainSB3Policy, read_sb3_zip  # noqa: E402
from train.scratch import evaluate  # noqa: E402

RL = Path(__file__).resolve().parents[1] / "results" / "rl"
RECORD = json.loads((RL / "agent_id_ppo.json").read_text(encoding="utf-8"))


@pytest.mark.parametrize("row", RECORD["controllers"], ids=lambda r: r["policy"])
def test_the_controller_rows_rerun_on_the_ids_held_out_episodes(row):
    seeds = RECORD["runs"][0]["eval_seeds"]
    m = evaluate(None, seeds=seeds, controller=row["policy"])
    assert float(np.mean(m["return"])) == pytest.approx(row["return"], rel=1e-9)
    assert float(np.mean(m["rmse_pos"])) * 1e3 == pytest.approx(row["rmse_pos_mm"], rel=1e-9)
    assert float(np.mean(m["diverged"])) == row["diverged"]


def test_the_committed_seed_0_model_reruns_to_its_last_evaluation():
    """The same episodes through the float64 actor of the zip. SB3 evaluated it in float32 during training;
    the two agree to about 1e-8 relative after 20 s of closed loop (the tolerance leaves room for that)."""
    run = next(r for r in RECORD["runs"] if r["seed"] == 0)
    rec = read_sb3_zip(RL / "agent_id_ppo_seed0.zip")
    act = rec["action_space"]
    policy = PlainSB3Policy(rec["actor"], kind=rec["kind"], low=act["low"], high=act["high"])
    m = evaluate(policy, seeds=run["eval_seeds"])
    assert rec["num_timesteps"] == run["final"]["timesteps"]
    assert float(np.mean(m["rmse_pos"])) * 1e3 == pytest.approx(run["final"]["rmse_pos_mm"], rel=1e-6)
    assert float(np.mean(m["return"])) == pytest.approx(run["final"]["return"], rel=1e-6)
    assert float(np.mean(m["diverged"])) == run["final"]["diverged"]
    assert RECORD["provenance"]["git_dirty"] is False and all(r["provenance"]["git_dirty"] is False
                                                              for r in RECORD["runs"])
