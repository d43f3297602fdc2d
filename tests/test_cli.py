"""Every command of the CLI has --help text with an example."""

from __future__ import annotations

from typer.main import get_command
from typer.testing import CliRunner

from treadmap.cli import app


def _commands(group, prefix=()):
    for name, cmd in sorted(group.commands.items()):
        path = (*prefix, name)
        if hasattr(cmd, "commands"):
            yield from _commands(cmd, path)
        else:
            yield path


def test_every_command_has_help_with_an_example() -> None:
    runner = CliRunner()
    root = get_command(app)
    paths = list(_commands(root))
    assert ("ingest",) in paths and ("refresh",) in paths
    missing = []
    for path in paths:
        res = runner.invoke(app, [*path, "--help"], env={"COLUMNS": "200"})
        assert res.exit_code == 0, (path, res.output)
        if "example" not in res.output.lower():
            missing.append(" ".join(path))
    assert not missing, f"commands without an example in --help: {missing}"


def test_unknown_config_file_is_a_clear_error(tmp_path) -> None:
    res = CliRunner().invoke(app, ["--config", str(tmp_path / "nope.toml"), "quarantine"])
    assert res.exit_code != 0
