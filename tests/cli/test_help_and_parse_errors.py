"""Parse errors point to the subcommand's own help, and every command's help is written to be
wrapped by the terminal, not at the docstring's line breaks (issue 30 part 3)."""

from __future__ import annotations

import pytest
import typer

from tactile_rl.cli import app, main, reflowed_help


@pytest.mark.parametrize(("args", "help_of"), [
    (["run", "S1", "--budgte", "tiny"], "trl run"),
    (["run"], "trl run"),
    (["report", "tables", "--formt", "csv"], "trl report tables"),
    (["bogus"], "trl"),
    (["--dbb", "x", "status"], "trl"),
])
def test_a_parse_error_points_to_the_help_of_its_command(capsys: pytest.CaptureFixture[str], args: list[str],
                                                         help_of: str) -> None:
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.rstrip().endswith(f"(see {help_of} --help)")
    assert len(err.strip().splitlines()) == 1


def _helps(group: object, path: str) -> list[tuple[str, str]]:
    found = []
    for name, command in getattr(group, "commands", {}).items():
        found.append((f"{path} {name}", command.help or ""))
        found += _helps(command, f"{path} {name}")
    return found


def test_every_command_s_help_breaks_lines_only_between_paragraphs_examples_and_items() -> None:
    helps = _helps(typer.main.get_command(app), "trl")
    assert len(helps) > 10
    for name, text in helps:
        for paragraph in text.split("\n\n"):
            for line in paragraph.splitlines()[1:]:
                assert line.startswith(("Example:", "- ", "* ")), (name, line)
    run_help = dict(helps)["trl run"]
    assert ("Before a local run that the store's finished runs or cached cost measurements (trl plan) put above two "
            "hours on this machine, prints the estimate") in run_help


def test_reflowed_help_joins_a_paragraph_s_lines_and_keeps_examples() -> None:
    doc = """First line
    goes on.

    A paragraph
    over two lines.

    Example: trl a
    Example: trl b
    (later: trl c)
    """
    assert reflowed_help(doc) == ("First line goes on.\n\nA paragraph over two lines.\n\n"
                                  "Example: trl a\nExample: trl b (later: trl c)")
