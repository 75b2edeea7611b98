"""Issue 40: every usage error of `nop` is one line on stderr and exit status 2, naming the
flag at fault; counts, durations and σ are checked by one set of functions
(`nop.arguments`) before any work starts, never replaced by a default."""

from __future__ import annotations

import argparse
import subprocess
import sys

import pytest

import nop.studies.bench
import nop.studies.demo
import nop.studies.envelope
import nop.studies.mismatch
import nop.studies.pareto
from nop import arguments, cli


@pytest.fixture(autouse=True)
def _no_study_runs(monkeypatch: pytest.MonkeyPatch) -> None:
    """A refused flag starts no work: every study's run fails the test if it is reached."""

    def reached(*_args, **_kwargs):
        raise AssertionError("the study started")

    for module in (nop.studies.bench, nop.studies.demo, nop.studies.envelope, nop.studies.mismatch, nop.studies.pareto):
        monkeypatch.setattr(module, "run", reached)
    monkeypatch.setattr(nop, "rollouts", reached)


def _usage_error(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    assert cli.main(argv) == 2
    out, err = capsys.readouterr()
    assert out == ""
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert "usage:" not in err and "Traceback" not in err
    return lines[0]


@pytest.mark.parametrize(
    ("argv", "named"),
    [
        (["--bogus"], "unrecognized arguments: --bogus"),  # was "required: command"
        (["--bogus", "info"], "unrecognized arguments: --bogus"),
        (["info", "--nope=3"], "unrecognized arguments: --nope=3"),
        (["rollouts", "--bogus"], "unrecognized arguments: --bogus"),  # --out is missing too
        (["card", "--bogus"], "unrecognized arguments: --bogus"),
        (["rollouts"], "required: --out"),
        (["frobnicate"], "argument command: invalid choice: 'frobnicate'"),
        (["demo", "--plant", "x"], "argument --plant: invalid choice: 'x'"),
        (["rollouts", "--system", "boat", "--out", "x.npz"], "argument --system: invalid choice"),
        (["demo", "--lock", "=1"], "argument --lock: '=1': expected NAME or NAME=VALUE"),
        (["demo", "--lock", "joint1=abc"], "argument --lock: 'joint1=abc': VALUE must be a number"),
        (["demo", "--lock", "joint1=nan"], "argument --lock: 'joint1=nan': VALUE must be a finite number"),
        (["rollouts", "--out", "x.npz", "--n", "abc"], "argument --n: 'abc' is not an integer"),
        (["rollouts", "--out", "x.npz", "--n", "1.5"], "argument --n: '1.5' is not an integer"),
        (["demo", "--duration", "abc"], "argument --duration: 'abc' is not a number"),
        (["demo", "--duration"], "argument --duration: expected one argument"),
    ],
)
def test_usage_errors_are_one_line_and_exit_2(capsys, argv, named) -> None:
    line = _usage_error(capsys, argv)
    assert named in line, line
    assert line.startswith(("nop: error: ", f"nop {argv[0]}: error: ")) and "--help" in line


def test_no_arguments_asks_for_a_command(capsys) -> None:
    line = _usage_error(capsys, [])
    assert line.startswith("nop: error: a command is required (info, demo, rollouts") and "`nop --help`" in line
    line = _usage_error(capsys, ["card"])
    assert line.startswith("nop card: error: a command is required (reseal)")


@pytest.mark.parametrize(
    ("argv", "flag", "expected"),
    [
        (["rollouts", "--out", "x.npz", "--threads", "-1"], "--threads", "from 1 to 256"),  # was an OverflowError traceback
        (["rollouts", "--out", "x.npz", "--threads", "0"], "--threads", "from 1 to 256"),
        (["rollouts", "--out", "x.npz", "--threads", "300"], "--threads", "from 1 to 256"),
        (["rollouts", "--out", "x.npz", "--n", "0"], "--n", "a positive integer"),
        (["rollouts", "--out", "x.npz", "--n", str(10**30)], "--n", "at most"),
        (["rollouts", "--out", "x.npz", "--stride", "0"], "--stride", "a positive integer"),
        (["rollouts", "--out", "d", "--shard-rollouts", "0"], "--shard-rollouts", "a positive integer"),
        (["rollouts", "--out", "x.npz", "--seed", "-1"], "--seed", "[0, 2**64)"),
        (["rollouts", "--out", "x.npz", "--seed", str(2**64)], "--seed", "[0, 2**64)"),
        (["bench", "--threads", "0"], "--threads", "from 1 to 256"),  # was the default
        (["bench", "--gym", "--gym-envs", "0"], "--gym-envs", "a positive integer"),  # was the default
        (["envelope", "--seeds", "0"], "--seeds", "a positive integer"),  # was the default
        (["envelope", "--duration", "-4"], "--duration", "> 0"),
        (["envelope", "--guard-threshold", "-1"], "--guard-threshold", "≥ 0"),
        (["mismatch", "--minutes", "-1"], "--minutes", "> 0"),  # started the study
        (["mismatch", "--minutes", "0"], "--minutes", "> 0"),
        (["mismatch", "--minutes", "nan"], "--minutes", "finite"),
        (["mismatch", "--minutes", "inf"], "--minutes", "finite"),
        (["mismatch", "--dagger-iterations", "-1"], "--dagger-iterations", "an integer ≥ 0"),  # started the study
        (["mismatch", "--pairs", "0"], "--pairs", "a positive integer"),
        (["mismatch", "--duration", "0"], "--duration", "> 0"),
        (["pareto", "--pairs", "-5"], "--pairs", "a positive integer"),
        (["pareto", "--delay", "0"], "--delay", "> 0"),
        (["pareto", "--noise-std", "-0.1"], "--noise-std", "≥ 0"),
        (["pareto", "--data-noise-std", "nan"], "--data-noise-std", "finite"),
        (["pareto", "--duration", "-1"], "--duration", "> 0"),
        (["demo", "--duration", "0"], "--duration", "> 0"),
        (["demo", "--noise-std", "-1"], "--noise-std", "≥ 0"),
        (["demo", "--seed", "-1"], "--seed", "[0, 2**64)"),
        (["identify", "log.npz", "--momentum-window", "-0.1"], "--momentum-window", "≥ 0"),
    ],
)
def test_counts_and_durations_are_refused_by_name_before_any_work(capsys, argv, flag, expected) -> None:
    line = _usage_error(capsys, argv)
    assert f"argument {flag}: " in line and expected in line, line


def test_zero_where_zero_means_none_is_accepted() -> None:
    """--dagger-iterations 0 (no DAgger) and a σ or window of 0 are values, not errors."""
    parsed = cli.parser().parse_args(["mismatch", "--dagger-iterations", "0"])
    assert parsed.dagger_iterations == 0
    parsed = cli.parser().parse_args(["demo", "--noise-std", "0", "--seed", str(2**64 - 1)])
    assert parsed.noise_std == 0.0 and parsed.seed == 2**64 - 1
    assert cli.parser().parse_args(["identify", "log.npz", "--momentum-window", "0"]).momentum_window == 0.0
    assert cli.parser().parse_args(["rollouts", "--out", "d", "--threads", "256"]).threads == 256


def _actions(parser: argparse.ArgumentParser):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                yield from _actions(sub)
        else:
            yield parser.prog, action


def test_every_numeric_flag_has_a_checked_type() -> None:
    """No flag of any command reads a bare int or float (which take -1, 0, nan): each uses one
    of nop.arguments' checks, written once."""
    checked = {arguments.positive_int, arguments.non_negative_int, arguments.threads, arguments.seed}
    checked |= {arguments.positive_float, arguments.non_negative_float, arguments.lock_argument}
    typed = [(prog, action.option_strings, action.type) for prog, action in _actions(cli.parser()) if action.type is not None]
    assert len(typed) >= 25
    for prog, flags, kind in typed:
        assert kind in checked, (prog, flags, kind)


def test_help_is_still_status_0(capsys) -> None:
    assert cli.main(["rollouts", "--help"]) == 0
    assert "--threads" in capsys.readouterr().out


def test_the_installed_command_prints_one_line_and_exits_2() -> None:
    """Through the interpreter, as a shell runs it."""
    for argv, named in ((["--bogus"], "--bogus"), ([], "a command is required"), (["envelope", "--seeds", "0"], "--seeds")):
        r = subprocess.run([sys.executable, "-m", "nop.cli", *argv], capture_output=True, text=True, timeout=60)
        assert r.returncode == 2 and r.stdout == "", r
        assert len(r.stderr.splitlines()) == 1 and named in r.stderr, r.stderr
