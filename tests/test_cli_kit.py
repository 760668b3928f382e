"""The command lines' kit (baselines.cli_kit): one-line errors, bounded types, forwarded options,
and what a refused run leaves behind (nothing)."""

from __future__ import annotations

import math

import pytest

from baselines.cli_kit import Parser, number, number_list, path, text, usage_errors


def _error(ap: Parser, argv: list[str], capsys) -> str:
    with pytest.raises(SystemExit) as ex:
        ap.parse_args(argv)
    assert ex.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


@pytest.mark.parametrize("kind, low, high, opts, good, bad", [
    (int, 1, 10_000, {}, [("1", 1), ("10000", 10_000)], ["0", "10001", "1.5", "abc", "", "9" * 400, "nan"]),
    (float, 0, 600, {"low_open": True}, [("600", 600.0), ("1e-9", 1e-9)], ["0", "-1", "nan", "inf", "601", "x"]),
    (float, 0, math.inf, {"high_open": True}, [("0", 0.0), ("1e300", 1e300)], ["-1e-300", "inf", "1e400"]),
])
def test_number_accepts_its_interval_and_names_it(kind, low, high, opts, good, bad, capsys):
    ap = Parser(prog="prog")
    ap.add_argument("--x", type=number(kind, low, high, **opts))
    for t, v in good:
        got = ap.parse_args(["--x", t]).x
        assert got == v and type(got) is kind
    for t in bad:
        line = _error(ap, [f"--x={t}"], capsys)
        assert line.startswith("prog: error: argument --x: must be") and f"{high:g}" in line, line
        assert len(line) < 300  # a 400-digit number is not echoed whole, nor parsed


def test_none_text_path_and_lists(capsys):
    ap = Parser(prog="prog")
    ap.add_argument("--seed", type=number(int, 0, 99, none=True))
    ap.add_argument("--name", type=text(max_chars=5))
    ap.add_argument("--out", type=path)
    ap.add_argument("--w", type=number_list(float, 0, 1e6, low_open=True))
    ns = ap.parse_args(["--seed", "None", "--name", "ab", "--out", "x/y", "--w", "1,2.5,1e6"])
    assert (ns.seed, ns.name, str(ns.out), ns.w) == (None, "ab", "x/y", [1.0, 2.5, 1e6])
    for argv, named in ((["--name", "a\nb"], "--name"), (["--name", " a"], "--name"), (["--out", ""], "--out"),
                        (["--w", "1,1e7"], "--w"), (["--w", ","], "--w"), (["--seed", "100"], "--seed")):
        assert named in _error(ap, argv, capsys)


def test_usage_errors_turn_a_value_error_into_one_line_exit_2(capsys):
    ap = Parser(prog="prog")
    with pytest.raises(SystemExit) as ex, usage_errors(ap, prefix="argument --k: "):
        raise ValueError("must be\nsmall")
    assert ex.value.code == 2
    assert capsys.readouterr().err == "prog: error: argument --k: must be small (see prog --help)\n"
    with usage_errors(ap):  # other errors pass through
        pass
    with pytest.raises(KeyError), usage_errors(ap):
        raise KeyError("x")


def test_argv_for_writes_the_forwarded_options_and_they_parse_back():
    ap = Parser(prog="prog")
    ap.forward(ap.add_argument("--n", type=number(int, 1, 9), default=1))
    ap.forward(ap.add_argument("--dt", type=number(float, 0, 1, low_open=True), default=0.5))
    ap.forward(ap.add_argument("--seed", type=number(int, 0, 9, none=True), default=0))
    ap.forward(ap.add_argument("--mode", choices=("a", "b"), default="a"))
    ap.forward(ap.add_argument("--flag", action="store_true"))
    ap.add_argument("--local", default="x")  # not forwarded
    values = {"n": 3, "dt": 0.1 + 0.2, "seed": None, "mode": "b", "flag": True}
    argv = ap.argv_for(values)
    back = vars(ap.parse_args(argv))
    assert {k: back[k] for k in values} == values  # 0.30000000000000004 exactly, None as 'none'
    assert "--flag" not in ap.argv_for({**values, "flag": False})
    with pytest.raises(ValueError, match="missing"):
        ap.argv_for({k: v for k, v in values.items() if k != "dt"})
    with pytest.raises(ValueError, match="not forwarded"):
        ap.argv_for({**values, "local": "y"})
    with pytest.raises(ValueError, match="parse back"):
        ap.argv_for({**values, "n": 10})  # out of the option's own range
    with pytest.raises(ValueError, match="parse back"):
        ap.argv_for({**values, "mode": "c"})
    with pytest.raises(ValueError, match="positional"):
        ap.forward(ap.add_argument("pos"))


def test_every_study_option_of_mecanum_tune_reaches_its_workers(tmp_path):
    """The workers' command line is the parser's forwarded options: each study and evaluation option is one."""
    from tuning.cli import build_parser, configs_from_args, worker_argv
    from tuning.config import signature

    ap = build_parser()
    study_options = {"controller", "trials", "batch", "seed", "study_name", "multi_objective", "tune_alpha",
                     "pruner", "episodes", "duration", "dt", "report_every", "chatter_weight", "heartbeat",
                     "grace_period", "worker_index", "worker_only", "no_progress"}
    assert set(ap.forwarded) == study_options
    argv = ["--controller", "smc", "--trials", "7", "--batch", "3", "--seed", "none", "--study-name", "a b",
            "--multi-objective", "--pruner", "none", "--episodes", "5", "--duration", "7.3", "--dt", "0.002",
            "--report-every", "1.1", "--chatter-weight", "0.1", "--heartbeat", "2", "--grace-period", "9",
            "--storage", str(tmp_path / "s.db")]
    (cfg,) = configs_from_args(ap.parse_args(argv))
    wargv = worker_argv(cfg, worker_index=4)
    assert str(tmp_path) not in " ".join(wargv)
    args = build_parser().parse_args([*wargv, "--storage", str(tmp_path / "s.db")])
    (back,) = configs_from_args(args)
    assert signature(back) == signature(cfg) and back.name == "a b" and back.worker_index == 4
    assert (back.heartbeat, back.grace_period, back.seed, back.pruner) == (2, 9, None, "none")


# ----------------------------------------------------------------------------- refused runs create nothing

def test_a_refused_paper_run_creates_no_folder_and_omega0_is_checked_first(tmp_path, capsys, monkeypatch):
    from baselines.paper import cli

    monkeypatch.setattr(cli, "reproduce", lambda **k: pytest.fail("ran although the command line was refused"))
    out = tmp_path / "a" / "b"
    for bad, named in ((["--omega0", "1e7"], "--omega0"), (["--omega0", "50,abc"], "--omega0"),
                       (["--duration", "5"], "--duration"), (["--duration", "601"], "--duration")):
        with pytest.raises(SystemExit) as ex:
            cli.main([*bad, "--out", str(out), "--quiet"])
        assert ex.value.code == 2
        assert named in capsys.readouterr().err.strip().splitlines()[-1]
    assert not (tmp_path / "a").exists()
    from baselines.paper import reproduce

    with pytest.raises(ValueError, match="omega0"):
        reproduce(duration=20.0, out_dir=None, omega0_values=[1e7], log=None)


def test_a_refused_render_run_creates_no_folder(tmp_path, capsys):
    from baselines.render_cli import main

    out = tmp_path / "a" / "b" / "clip.gif"
    for bad in (["--dt", "0"], ["--fps", "33"], ["--policy", "nope"], ["--seed", "-1"]):
        with pytest.raises(SystemExit) as ex:
            main([*bad, "--out", str(out), "--duration", "0.1"])
        assert ex.value.code == 2
        assert capsys.readouterr().err.strip().startswith("mecanum-render: error:")
    assert not (tmp_path / "a").exists()


def test_a_refused_train_run_creates_no_folder(tmp_path, capsys):
    from train.cli import main

    for bad in (["--name", "a/b"], ["--vanishing", "--algo", "ppo"], ["--agent-hz", "1e-300"]):
        with pytest.raises(SystemExit) as ex:
            main(["--out", str(tmp_path / "o" / "x"), "--log-dir", str(tmp_path / "l" / "y"), *bad])
        assert ex.value.code == 2
        assert capsys.readouterr().err.strip().splitlines()[-1].startswith("mecanum-train: error:")
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_check_writable_dir_creates_only_when_asked(tmp_path):
    from baselines.io import check_writable_dir

    target = tmp_path / "a" / "b"
    assert check_writable_dir(target, name="--out") == target and not (tmp_path / "a").exists()
    (tmp_path / "file").write_text("x")
    with pytest.raises(ValueError, match="--out must be a writable folder"):
        check_writable_dir(tmp_path / "file" / "sub", name="--out")
    check_writable_dir(target, name="--out", create=True)
    assert target.is_dir()


def _fill(folder, leave: int = 4096) -> None:
    """Fill the file system of ``folder`` up to ``leave`` free bytes."""
    import os

    st = os.statvfs(folder)
    (folder / "fill").write_bytes(b"\0" * max(st.f_bavail * st.f_frsize - leave, 0))


@pytest.mark.parametrize("tool", ["render", "train", "sim2sim"])
def test_a_full_disk_while_writing_is_one_line_naming_the_path_exit_1(full_disk, capsys, tool):
    """mecanum-render's clip, mecanum-train's model and sim2sim's job cache on a full (real tmpfs) disk: one line
    naming the file, exit 1 (each was an OSError traceback, the trained model's after the training)."""
    _fill(full_disk)
    if tool == "render":
        from baselines.render_cli import main

        prog, argv = "mecanum-render", ["--duration", "2", "--out", str(full_disk / "clip.gif")]
    elif tool == "train":
        from train.cli import main

        prog = "mecanum-train"
        argv = ["--algo", "ppo", "--base-gains", "paper", "--steps", "64", "--n-envs", "2", "--n-steps", "32",
                "--batch-size", "32", "--n-epochs", "1", "--duration", "1", "--net-arch", "8", "--eval-episodes", "0",
                "--checkpoint-freq", "0", "--no-progress", "--no-tensorboard", "--name", "tiny", "--out",
                str(full_disk), "--log-dir", str(full_disk.parent / "logs")]
    else:
        from baselines.sim2sim import main

        prog = "python -m baselines.sim2sim"
        argv = ["--seeds", "1", "--duration", "0.5", "--workers", "1", "--out", str(full_disk / "s"), "--cache",
                str(full_disk / "c")]
    with pytest.raises(SystemExit) as ex:
        main(argv)
    assert ex.value.code == 1
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines[-1].startswith(f"{prog}: error: No space left on device: {full_disk}/"), lines
    assert "Traceback" not in "\n".join(lines)
    assert not list(full_disk.rglob("*.tmp"))  # no partial file left (sim2sim keeps the jobs it finished, to resume)


_ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]
_ES_TINY = ["--iterations", "1", "--directions", "1", "--duration", "0.2", "--eval-every", "1", "--eval-episodes", "1",
            "--eval-duration", "0.2", "--net-arch", "4", "--no-progress"]
#: The secondary tools (docs' reproduction commands) with a cheap command line writing under the full disk {d}.
_SECONDARY = {
    "train.compare": ("train.compare", [str(_ROOT / "results" / "rl" / "benchmark.csv"), "--pair",
                                        *["iPDSMC (tuned) + tuned constant + residual ES", "iPDSMC (tuned) + tuned constant",
                                          "--pair"] * 3, "iPDSMC (tuned) + tuned constant", "iPDSMC (tuned)",
                                        "--out", "{d}/paired.md"]),  # over the 4 kB left
    "benchmark.readme": ("baselines.benchmark.readme", ["--csv", str(_ROOT / "results" / "benchmark.csv"), "--readme",
                                                        "{d}/README.md", "--write"]),
    "benchmark.plane": ("baselines.benchmark.plane", ["--csv", str(_ROOT / "results" / "benchmark.csv"), "--pareto",
                                                      str(_ROOT / "results" / "tuning" / "ipdsmc_pareto" / "pareto.json"),
                                                      "--suites", "noisy", "--seeds", "1", "--duration", "0.2",
                                                      "--points", "2", "--out", "{d}/plane.png"]),
    "train.inspect": ("train.inspect", [str(_ROOT / "train" / "models" / "residual_es.zip"), "--episodes", "1",
                                        "--duration", "0.2", "--out", "{d}/a.png"]),
    "train.curves": ("train.curves", [str(_ROOT / "train" / "models" / "residual_es.zip"), "--out", "{d}/c.png"]),
    "train.constant": ("train.constant", [str(_ROOT / "train" / "models" / "residual_ppo_tuned.zip"), "--action",
                                          "1", "1", "1", "--name", "c", "--out", "{d}"]),
    "train.es": ("train.es.cli", [*_ES_TINY, "--name", "t", "--out", "{d}", "--log-dir", "{d}/logs"]),
    # with its progress bar: cleared before the error line (it was drawn again under it)
    "train.es (progress bar)": ("train.es.cli", [a for a in _ES_TINY if a != "--no-progress"] + [
        "--name", "t", "--out", "{d}", "--log-dir", "{d}/logs"]),
}


@pytest.mark.parametrize("tool", list(_SECONDARY))
def test_a_full_disk_under_a_secondary_tool_is_one_line_naming_the_path_exit_1(full_disk, capsys, tool):
    """The reproduction tools besides the main CLIs on a full (real tmpfs) disk: one line naming the file,
    exit 1 (each was an OSError traceback, after the work)."""
    import importlib
    import shutil

    pytest.importorskip("stable_baselines3")
    pytest.importorskip("matplotlib")
    module, argv = _SECONDARY[tool]
    if tool == "benchmark.readme":
        shutil.copy(_ROOT / "README.md", full_disk / "README.md")
    _fill(full_disk)
    main = importlib.import_module(module).main
    prog = "python -m " + module.removesuffix(".cli")
    with pytest.raises(SystemExit) as ex:
        main([a.replace("{d}", str(full_disk)) for a in argv])
    assert ex.value.code == 1
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines[-1].startswith(f"{prog}: error: No space left on device: {full_disk}/"), lines
    assert "Traceback" not in "\n".join(lines)
    assert not list(full_disk.rglob("*.tmp"))
    if tool == "benchmark.readme":
        assert (full_disk / "README.md").read_bytes() == (_ROOT / "README.md").read_bytes()  # not truncated


@pytest.mark.parametrize("tool", ["train.compare", "benchmark.plane", "train.curves"])
def test_a_secondary_tools_unusable_output_folder_is_refused_before_any_work(tmp_path, capsys, tool):
    """--out under a regular file: one line naming it, exit 2, before any work (it failed after the work)."""
    import importlib

    pytest.importorskip("stable_baselines3")
    module, argv = _SECONDARY[tool]
    main = importlib.import_module(module).main
    (tmp_path / "afile").write_text("a file, not a folder\n")
    with pytest.raises(SystemExit) as ex:
        main([a.replace("{d}", str(tmp_path / "afile" / "sub")) for a in argv])
    assert ex.value.code == 2
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert line.startswith(f"python -m {module}: error:") and "--out's folder" in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


def test_a_range_is_stated_exactly(capsys):
    """``--seed -1`` of mecanum-render said ``[0, 4.29497e+09]``: a bound that ``%g`` would round is written in full."""
    ap = Parser(prog="p")
    ap.add_argument("--seed", type=number(int, 0, 2**32 - 1))
    ap.add_argument("--steps", type=number(int, 1, 10**8))
    assert "in [0, 4294967295]" in _error(ap, ["--seed", "-1"], capsys)
    assert "in [1, 1e+08]" in _error(ap, ["--steps", "0"], capsys)


def test_a_path_the_file_system_cannot_hold_is_refused(capsys):
    """A name over 255 bytes or a path over 4095: ``Path.exists`` raised ``OSError: File name too long``."""
    ap = Parser(prog="p")
    ap.add_argument("--out", type=path)
    assert ap.parse_args(["--out", "/tmp/" + "x" * 255]).out.name == "x" * 255
    assert ap.parse_args(["--out", "a/" * 2047 + "b"]).out.name == "b"  # 4095 bytes
    for bad in ("/tmp/" + "x" * 256, "é" * 128, "a/" * 2048):
        line = _error(ap, ["--out", bad], capsys)
        assert "argument --out: must be a path of at most 4095 bytes whose every name is at most 255 bytes" in line


def test_help_states_each_default_once():
    """``(default: None)`` after every optional input and a second ``(default: ...)`` after a help that
    states its default were noise in mecanum-bench --help."""
    import argparse

    ap = Parser(prog="p")
    ap.add_argument("--out", default="runs/x", help="folder")
    ap.add_argument("--tuned", default="file", help="tuned gains (default: the shipped one)")
    ap.add_argument("--model", default=None, help="a model")
    ap.add_argument("--fast", action="store_true", help="fast")
    ap.add_argument("--heading-weight", default=100.0, help="heading weight (env default 10)")
    text = " ".join(ap.format_help().split())
    assert "folder (default: runs/x)" in text and text.count("(default:") == 3 and "None" not in text
    assert "(env default 10) (default: 100.0)" in text
    assert isinstance(ap.formatter_class("p"), argparse.ArgumentDefaultsHelpFormatter)
