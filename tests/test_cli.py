"""The CLI documents itself: every command has help with an example, and the README names it."""

from pathlib import Path

import pytest

from tests.service_helpers import ROOT, wsweep
from wsweep.cli import COMMANDS


@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_has_help_with_an_example(command):
    proc = wsweep(command, "--help", check=True)
    assert "usage: wsweep " + command in proc.stdout
    assert "example" in proc.stdout


@pytest.mark.parametrize("command", COMMANDS)
def test_the_readme_documents_every_command(command):
    assert f"wsweep {command}" in Path(ROOT, "README.md").read_text()


def test_top_level_help_lists_every_command():
    out = wsweep("--help", check=True).stdout
    for command in COMMANDS:
        assert command in out


def test_an_unknown_command_is_a_usage_error():
    proc = wsweep("frobnicate")
    assert proc.returncode == 2
    assert "invalid choice" in proc.stderr


@pytest.mark.parametrize("command", [["coordinator", "--db", "never.db"], ["worker"]])
@pytest.mark.parametrize("name", ["lab/**", "lab//a", "lab a", "x" * 101])
def test_a_bad_namespace_is_refused_naming_the_flag(command, name, tmp_path):
    proc = wsweep(*command, "--namespace", name, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert "error: --namespace: expects key chunks" in proc.stderr
    assert not (tmp_path / "never.db").exists()
