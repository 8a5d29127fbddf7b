"""The READMEs tell the truth about the code: every command of the README's CLI section exists and takes the
options shown, the batch spec example parses, and every file path a README names exists.

Docs drift silently (a renamed command, a moved module); these checks make such a change go red."""

from __future__ import annotations

import json
import re
import shlex
from pathlib import Path

import pytest
from typer.testing import CliRunner

from orchestrator.batch import episodes_from_spec, plugin_choices, read_spec_file
from orchestrator.cli import app

ROOT = Path(__file__).resolve().parent.parent
READMES = [ROOT / "README.md", *sorted(ROOT.glob("*/README.md"))]


def section(text: str, title: str) -> str:
    """The text of a `## title` section, up to the next `## ` heading."""
    match = re.search(rf"^## {re.escape(title)}\n(.*?)(?=^## |\Z)", text, re.S | re.M)
    assert match, f"README has no '## {title}' section"
    return match.group(1)


def code_blocks(text: str, lang: str = "") -> list[str]:
    return re.findall(rf"^```{lang}\n(.*?)^```", text, re.S | re.M)


def cli_lines() -> list[str]:
    cli = section((ROOT / "README.md").read_text(), "CLI")
    lines = [line for line in code_blocks(cli)[0].splitlines() if line.startswith("fetchcarry ")]
    assert len(lines) >= 15, "the CLI section's command block lost its commands"
    return lines


def command_words(line: str) -> tuple[list[str], list[str]]:
    """(the subcommand path, the --options shown) of one README command line."""
    words = shlex.split(line.split("#")[0])[1:]
    path = []
    for word in words:
        if not re.fullmatch(r"[a-z][a-z-]*", word):
            break
        path.append(word)
    options = sorted({m for m in re.findall(r"--[a-z][a-z-]*", line)})
    return path, options


@pytest.mark.parametrize("line", cli_lines())
def test_every_readme_command_exists_with_the_options_shown(line):
    path, options = command_words(line)
    result = CliRunner().invoke(app, [*path, "--help"], terminal_width=200)
    assert result.exit_code == 0, f"`fetchcarry {' '.join(path)} --help` failed: {result.output}"
    helptext = result.output
    missing = [o for o in options if o not in helptext]
    assert not missing, f"`fetchcarry {' '.join(path)}` has no option {missing}"


def test_a_renamed_command_is_caught():
    """The check above is not vacuous: a command that does not exist fails its --help."""
    result = CliRunner().invoke(app, ["dataset", "rebuild", "--help"])
    assert result.exit_code != 0


def test_the_spec_file_example_parses(tmp_path):
    cli = section((ROOT / "README.md").read_text(), "CLI")
    (example,) = code_blocks(cli, "json")
    (tmp_path / "spec.json").write_text(example)
    data = read_spec_file(tmp_path / "spec.json")
    specs = episodes_from_spec(data, plugin_choices(data.get("plugins", {}), {}), None)
    assert [(s.episode_id, s.target, s.receptacle) for s in specs] == [("e0", "mug_0", "cabinet_1")]
    assert json.loads(example)["plugins"]["retriever"]["name"] == specs[0].plugins["retriever"].name


# What commands write or a user builds, not files of the checkout.
OUTPUTS = ("http", "#", "RUN_DIR", "runs/", "data/", "artifacts/")
PATH = re.compile(r"`((?:[\w.-]+/)+[\w.-]+\.(?:py|json|md|toml|png|lock|yaml|sh))`|\]\(([\w./-]+)\)")


@pytest.mark.parametrize("readme", READMES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_file_a_readme_names_exists(readme):
    text = readme.read_text()
    named = {a or b for a, b in PATH.findall(text)} | set(re.findall(r"!\[[^]]*\]\(([^)]+)\)", text))
    missing = []
    for name in sorted(named):
        if name.startswith(OUTPUTS) or any(c in name for c in "<>*{}"):
            continue
        if not ((readme.parent / name).exists() or (ROOT / name).exists()):
            missing.append(name)
    assert not missing, f"{readme.relative_to(ROOT)} names files that do not exist: {missing}"


HISTORY = re.compile(r"\bw\d{3,}\b|\b(?:twenty-)?(?:first|second|third|fourth|fifth|sixth|seventh|eighth|ninth|tenth|"
                     r"eleventh|twelfth|thirteenth|fourteenth|fifteenth|sixteenth|seventeenth|eighteenth|"
                     r"nineteenth|twentieth) session\b|\bprotocol run [A-Z]\b", re.I)


def test_no_doc_or_code_outside_the_changelog_tells_history_or_names_a_home():
    """A comment says why the code is as it is; which home or which run found it belongs in CHANGELOG.md and
    the issue notes. World ids (`w167`) in code mean a fix cited one case."""
    files = [p for p in ROOT.rglob("*") if p.suffix in (".py", ".md") and p.is_file()
             and not {".venv", ".vendor", "tests", "runs", "data", ".git", "artifacts"} & set(p.relative_to(ROOT).parts)
             and p.name != "CHANGELOG.md"]
    assert len(files) > 50
    hits = [f"{p.relative_to(ROOT)}:{i}: {line.strip()[:80]}" for p in files
            for i, line in enumerate(p.read_text(errors="replace").splitlines(), 1) if HISTORY.search(line)]
    assert not hits, "history or world ids outside CHANGELOG.md:\n" + "\n".join(hits)
