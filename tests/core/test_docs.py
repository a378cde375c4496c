"""The docs cannot drift from the tree or the CLI: every relative link in README.md and docs/**/*.md
resolves (to a file or folder, and to a heading when it names an #anchor), and every `patrol …`
command in a fenced code block of those pages parses with the real `patrol` argument parser
(parsed only, never run). A block fenced as ```text is a program's output (a transcript), not
commands. A page added under docs/ is checked without touching this file."""

from __future__ import annotations

import argparse
import re
import shlex
from pathlib import Path

import pytest

from patrol_sim.cli import build_parser

ROOT = Path(__file__).resolve().parents[2]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]

FENCE = re.compile(r"^\s*(```|~~~)\s*([\w+-]*)")
OUTPUT_FENCES = {"text", "txt", "output"}  # transcripts: what a program printed
PROMPT = re.compile(r"^\s*\$\s+")
LINK = re.compile(r"!?\[(?:[^\]\\]|\\.)*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$")
COMMAND = re.compile(r"^(?:\S*/)?patrol$")  # patrol, .venv/bin/patrol, /abs/path/patrol


def split_fences(text: str) -> tuple[list[str], list[tuple[str, list[str]]]]:
    """(lines outside fenced code blocks, the blocks as (info string, lines))."""
    prose, blocks, block, tag = [], [], None, ""
    for line in text.splitlines():
        if m := FENCE.match(line):
            if block is None:
                block, tag = [], m.group(2).lower()
            else:
                blocks.append((tag, block))
                block = None
        elif block is None:
            prose.append(line)
        else:
            block.append(line)
    return prose, blocks


def slug(heading: str) -> str:
    """GitHub's anchor for a heading: markup dropped, lower case, punctuation removed except
    '-' and '_', spaces to '-'."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # a link's text stays
    text = text.replace("`", "").replace("*", "").lower()
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def anchors(page: Path) -> set[str]:
    seen: dict[str, int] = {}
    out = set()
    for line in split_fences(page.read_text())[0]:
        m = HEADING.match(line)
        if m:
            s = slug(m.group(2))
            n = seen.get(s, 0)
            seen[s] = n + 1
            out.add(s if n == 0 else f"{s}-{n}")
    return out


def relative_links(page: Path) -> list[str]:
    prose = "\n".join(split_fences(page.read_text())[0])
    prose = re.sub(r"`[^`\n]*`", "", prose)  # a link shown as code is not a link
    return [t for t in LINK.findall(prose)
            if not re.match(r"^[a-z][a-z0-9+.-]*:", t, re.I)]  # http:, https:, mailto:


def link_problem(page: Path, target: str) -> str | None:
    path, _, anchor = target.partition("#")
    dest = (page.parent / path).resolve() if path else page
    if not dest.exists():
        return f"{target}: no such file"
    if anchor:
        if dest.is_dir() or dest.suffix != ".md":
            return f"{target}: an anchor into something that is not a page"
        if anchor not in anchors(dest):
            return f"{target}: no heading #{anchor} in {dest.name}"
    return None


def patrol_commands(text: str) -> list[list[str]]:
    """The argument lists of the `patrol` commands in the fenced code blocks of a page: lines
    joined at a trailing backslash, shell comments dropped, a leading `$ ` prompt dropped (in a
    block with prompts only the prompted lines are commands; the others are their output)."""
    commands = []
    for tag, block in split_fences(text)[1]:
        if tag in OUTPUT_FENCES:
            continue
        joined, pending = [], ""
        for line in block:
            if line.rstrip().endswith("\\"):
                pending += line.rstrip()[:-1] + " "
                continue
            joined.append(pending + line)
            pending = ""
        if pending:
            joined.append(pending)
        prompted = any(PROMPT.match(line) for line in joined)
        for line in joined:
            if prompted and not PROMPT.match(line):
                continue  # a console session: the lines without a prompt are output
            line = PROMPT.sub("", line)
            try:
                words = shlex.split(line, comments=True)
            except ValueError:
                continue  # not shell (a YAML or text block)
            if words and COMMAND.match(words[0]):
                commands.append(words[1:])
    return commands


def strict(parser) -> None:
    """No abbreviated flags: the docs show every flag in full (`--robot` for `--robots` would
    work, but it reads like a typo and breaks when another flag starts the same way)."""
    parser.allow_abbrev = False
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                strict(sub)


def parse_problem(argv: list[str]) -> str | None:
    """None when `patrol` would accept the command line, else why not (argparse's message)."""
    import contextlib
    import io

    parser = build_parser(argv)
    strict(parser)
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err):
            args = parser.parse_args(argv)
    except SystemExit as exc:
        return err.getvalue().strip() or f"exit status {exc.code}"
    if not getattr(args, "run", None):
        return "no subcommand"
    return None


def page_id(page: Path) -> str:
    return str(page.relative_to(ROOT))


@pytest.mark.parametrize("page", PAGES, ids=page_id)
def test_every_relative_link_resolves(page):
    problems = [p for t in relative_links(page) if (p := link_problem(page, t))]
    assert not problems, f"{page_id(page)}: " + "; ".join(problems)


@pytest.mark.parametrize("page", PAGES, ids=page_id)
def test_every_patrol_command_in_a_code_block_parses(page):
    problems = [f"patrol {shlex.join(argv)}: {p}"
                for argv in patrol_commands(page.read_text()) if (p := parse_problem(argv))]
    assert not problems, f"{page_id(page)}:\n" + "\n".join(problems)


def test_the_readme_shows_the_commands_and_links_it_is_checked_for():
    """The checks above must have something to check: the README's commands of every capability
    and its links to the reference pages."""
    text = (ROOT / "README.md").read_text()
    shown = {argv[0] for argv in patrol_commands(text)}
    assert {"maps", "map", "bound", "eval", "train", "reproduce", "frontier", "launch"} <= shown
    targets = {t.partition("#")[0] for t in relative_links(ROOT / "README.md")}
    assert {"docs/ros.md", "docs/learned.md", "docs/experiments.md", "docs/benchmarks.md"} <= targets
    assert "./dev test" in text  # what .ci/run runs


# The helpers themselves, on small hand-made pages.

def test_commands_are_joined_at_backslashes_and_comments_dropped():
    page = ("text `patrol not --a command`\n"
            "```sh\n"
            "patrol eval --map grid \\\n"
            "    --robots 3   # a comment\n"
            ".venv/bin/patrol maps\n"
            "ros2 run patrol_sim sim_node\n"
            "```\n"
            "```yaml\n"
            "patrol: false\n"
            "```\n"
            "```text\n"
            "patrol launch: map grid, 3 robots\n"
            "```\n"
            "```\n"
            "$ patrol bound --map strip --robots 2\n"
            "patrol bound: 38.45 (an output line, not a command)\n"
            "```\n")
    assert patrol_commands(page) == [["eval", "--map", "grid", "--robots", "3"], ["maps"],
                                     ["bound", "--map", "strip", "--robots", "2"]]


def test_a_misspelt_flag_or_bad_value_is_caught_and_a_good_line_is_not():
    assert parse_problem(["eval", "--map", "grid", "--robots", "3", "--runs", "5"]) is None
    assert "--rnus" in parse_problem(["eval", "--map", "grid", "--robots", "3", "--rnus", "5"])
    assert "--run " in parse_problem(["eval", "--map", "grid", "--robots", "3", "--run", "5"])
    assert "--robots" in parse_problem(["eval", "--map", "grid", "--robts", "3"])  # so missing
    assert "--robots" in parse_problem(["eval", "--map", "grid"])  # a required flag missing
    assert parse_problem(["eval", "--map", "grid", "--robots", "three"])
    assert parse_problem(["evaluate", "--map", "grid"])
    assert "required: COMMAND" in parse_problem([])  # argparse's own error, no command
    assert "required: ACTION" in parse_problem(["map"])


def test_github_anchors_and_broken_links(tmp_path):
    assert slug("The learned strategy `gat_mat`") == "the-learned-strategy-gat_mat"
    assert slug("The start colour decides most of grid's gap") == \
        "the-start-colour-decides-most-of-grids-gap"
    assert slug("GAE(λ = 0.95) vs TD(0) (λ = 0)") == "gaeλ--095-vs-td0-λ--0"
    (tmp_path / "a.md").write_text("# Top\n\n## Part\n\n## Part\n\n```\n# not a heading\n```\n")
    page = tmp_path / "b.md"
    page.write_text("[ok](a.md#part-1) [bad](a.md#not-a-heading) [gone](c.md) [web](https://x.y)"
                    " `[code](nowhere.md)` ![pic](a.md)\n")
    assert anchors(tmp_path / "a.md") == {"top", "part", "part-1"}
    found = relative_links(page)
    assert found == ["a.md#part-1", "a.md#not-a-heading", "c.md", "a.md"]
    assert [t for t in found if link_problem(page, t)] == ["a.md#not-a-heading", "c.md"]


# docs/cli.md's command table holds every command and its flags (those of `patrol launch` and
# `patrol train` may be in the pages their rows link), and its policy tables every policy and
# parameter.

def _commands(parser, prog="patrol"):
    """(prog, parser) of every runnable command, nested ones (`patrol map generate`) included."""
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        yield prog, parser
    for action in subs:
        for name, sub in action.choices.items():
            yield from _commands(sub, f"{prog} {name}")


def test_the_cli_table_has_every_command_and_flag():
    docs = {name: (ROOT / "docs" / name).read_text()
            for name in ("cli.md", "ros.md", "fleet.md", "learned.md", "universal.md")}
    linked = {"patrol launch": docs["ros.md"] + docs["fleet.md"],
              "patrol train": docs["learned.md"] + docs["universal.md"]}
    rows = [line for line in docs["cli.md"].split("## Policies")[0].splitlines()
            if line.startswith("| `patrol ")]
    missing = []
    for prog, parser in _commands(build_parser()):
        row = next((r for r in rows if r.startswith((f"| `{prog} ", f"| `{prog}`"))), None)
        if row is None:
            missing.append(f"{prog}: no row")
            continue
        text = row + linked.get(prog, "")
        missing += [f"{prog} {flag}" for action in parser._actions for flag in action.option_strings
                    if flag.startswith("--") and flag != "--help" and flag not in text]
    assert not missing, missing


def test_the_policy_tables_have_every_policy_and_parameter():
    from importlib.metadata import entry_points

    section = (ROOT / "docs" / "cli.md").read_text().split("## Policies")[1]
    rows = [line.split("|") for line in section.splitlines() if line.startswith("| `")]
    missing = []
    for ep in entry_points(group="patrol.policies"):
        # the rows that name the policy (or the one it is another name for, as cgg) in their
        # first cell; its parameters in the same rows
        cls = ep.load()
        own = " ".join("|".join(r[2:]) for r in rows
                       if f"`{ep.name}`" in r[1] or f"`{cls.name}`" in r[1])
        if not own:
            missing.append(ep.name)
        missing += [f"{ep.name}:{k}" for k in cls.params if f"`{k}`" not in own]
    assert not missing, missing
