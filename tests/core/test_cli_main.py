"""The command-line frame: every DESIGN.md command is registered; help, usage and error exits."""

from __future__ import annotations

import pytest

from artimodel.cli.main import COMMANDS, build_parser, main


def test_every_command_is_registered():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    assert set(COMMANDS) <= set(sub.choices)
    for name in (
        "simulate",
        "skeleton",
        "fit-trajectory",
        "model",
        "recognize",
        "plan",
        "execute",
        "export-urdf",
        "store",
        "evaluate",
        "import-bag",
        "demo",
    ):
        assert name in sub.choices


def test_help_exits_0_and_usage_errors_exit_2(capsys):
    assert main(["--help"]) == 0
    assert "COMMAND" in capsys.readouterr().out
    assert main(["no-such-command"]) == 2
    assert "invalid choice" in capsys.readouterr().err
    assert main(["simulate"]) == 2


@pytest.mark.parametrize("name", COMMANDS)
def test_each_command_has_help(name, capsys):
    assert main([name, "--help"]) == 0
    out = capsys.readouterr().out
    assert "--json" in out and "--debug" in out


def test_input_error_message_without_traceback(capsys, tmp_path):
    code = main(["fit-trajectory", str(tmp_path / "missing.log")])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("artimodel fit-trajectory: error: ") and "Traceback" not in err
