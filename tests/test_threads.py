"""One thread per worker process: the helpers every multi-process job uses (baselines.threads)."""

import os
import subprocess
import sys

import pytest

from baselines.threads import THREAD_ENV, one_thread_env, one_thread_meanwhile

torch = pytest.importorskip("torch")


def test_one_thread_env_fills_in_only_what_the_user_left_unset():
    env = one_thread_env({"OMP_NUM_THREADS": "3", "PATH": "/bin"})
    assert env == {"OMP_NUM_THREADS": "3", "PATH": "/bin", **{k: "1" for k in THREAD_ENV if k != "OMP_NUM_THREADS"}}


@pytest.mark.parametrize("user", [None, "3"])
def test_a_worker_runs_torch_on_one_thread_unless_the_user_chose(user):
    code = ("import torch, os; torch.set_num_threads(2); from baselines.threads import use_one_thread; "
            "use_one_thread(); print(torch.get_num_threads(), os.environ['OMP_NUM_THREADS'], "
            "os.environ['OPENBLAS_NUM_THREADS'])")
    env = {k: v for k, v in os.environ.items() if k not in THREAD_ENV}
    if user is not None:
        env["OMP_NUM_THREADS"] = user
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout
    assert out.split() == (["1", "1", "1"] if user is None else ["2", "3", "1"])


def test_the_parent_uses_one_thread_while_its_workers_run_and_gets_its_own_back(monkeypatch):
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        with one_thread_meanwhile():
            assert torch.get_num_threads() == 1
        assert torch.get_num_threads() == 2
        with pytest.raises(KeyboardInterrupt), one_thread_meanwhile():
            raise KeyboardInterrupt
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)
