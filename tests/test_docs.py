"""The README and docs/ against the code: the commands table against the parser, every link and
anchor against the files. GL-free and fast (no bake, no context).

The commands table's syntax (README "Commands"): each row's synopsis is ``dynlight COMMAND`` then
its arguments; ``[...]`` is optional (anything outside brackets is required), ``A | B`` one of them
(argparse's mutually exclusive group), ``{a,b}`` the choices, ``...`` after ``]`` repeatable
(``action="append"``), ``--opt X`` or ``--opt=X`` an option taking a value, ``--flag`` one taking
none, an upper-case word or ``{a,b}`` before any option a positional, and ``[NAME OPTIONS]`` the
options that the second table's row ``NAME OPTIONS`` lists (rows may nest). Only
``viewer.cli.build_parser()`` and argparse's own objects are read from the code.
"""

from __future__ import annotations

import argparse
import itertools
import re
from dataclasses import dataclass, field
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
TEST_COMMAND = 'python3 -m venv .venv && . .venv/bin/activate && pip install -e ".[test]" && python -m pytest -q'
MAIN_JOB = "python3 -m venv .venv && . .venv/bin/activate && pip install . && dynlight"
_BRACKETS = itertools.count(1)  # ids of brackets, unique over every synopsis parsed


# --- markdown helpers ------------------------------------------------------------------------------

def _without_code_blocks(text: str) -> list[str]:
    """The lines of a markdown text outside fenced code blocks (those inside become empty)."""
    lines, fenced = [], False
    for line in text.splitlines():
        if line.lstrip().startswith("```"):
            fenced = not fenced
            lines.append("")
            continue
        lines.append("" if fenced else line)
    return lines


def _cells(row: str) -> list[str]:
    """The cells of a markdown table row, split at unescaped pipes, with ``\\|`` read as ``|``."""
    parts = re.split(r"(?<!\\)\|", row.strip())
    return [p.strip().replace("\\|", "|") for p in parts[1:-1]]


def _table(lines: list[str], header: list[str]) -> list[list[str]]:
    """The body rows of the first table whose header cells are ``header``."""
    for i, line in enumerate(lines):
        if line.startswith("|") and _cells(line) == header:
            rows = []
            for body in lines[i + 2:]:
                if not body.startswith("|"):
                    break
                rows.append(_cells(body))
            return rows
    raise AssertionError(f"no table with the header {header} in the README")


def _code(cell: str) -> str:
    m = re.fullmatch(r"`([^`]+)`", cell)
    assert m, f"expected one code span, got {cell!r}"
    return m.group(1)


# --- the synopsis grammar ----------------------------------------------------------------------------

@dataclass
class Shown:
    """One option as a synopsis shows it."""

    name: str
    required: bool  # outside every bracket
    value: str | None  # its metavar or {choices}; None for a flag
    groups: tuple[int, ...]  # ids of the brackets around it, outermost first (-1: an options row's)
    repeatable: bool = False
    via: str = ""  # the options row it came from ("" for the command's own row)


@dataclass
class Synopsis:
    command: str
    positionals: list[str] = field(default_factory=list)
    options: list[Shown] = field(default_factory=list)
    refs: list[str] = field(default_factory=list)  # [NAME OPTIONS] used, as NAME
    alternatives: set[int] = field(default_factory=set)  # bracket ids that hold a `|`


def parse_synopsis(text: str, prefix: str | None) -> Synopsis:
    """Parse ``dynlight COMMAND ...`` (prefix "dynlight") or an options row's synopsis (prefix None)."""
    text = re.sub(r"\[([A-Z]+) OPTIONS\]", r"[@\1]", text)
    words = text.split()
    syn = Synopsis(command="")
    if prefix is not None:
        assert words[:1] == [prefix], f"a synopsis starts with {prefix!r}: {text!r}"
        words = words[1:]
        syn.command = words.pop(0).strip("[]")
    stack: list[int] = []
    tokens: list[tuple[str, tuple[int, ...]]] = []
    repeat_groups: set[int] = set()
    for word in words:
        while word.startswith("["):
            stack.append(next(_BRACKETS))
            word = word[1:]
        depth, end = 0, len(word)
        for i, ch in enumerate(word):  # brackets inside a metavar (DIST[,X,Y,Z]) belong to it
            if ch == "[":
                depth += 1
            elif ch == "]":
                if depth == 0:
                    end = i
                    break
                depth -= 1
        body, closers = word[:end], word[end:]
        assert re.fullmatch(r"\]*(\.\.\.)?", closers), f"cannot read {word!r} in {text!r}"
        if body:
            tokens.append((body, tuple(stack)))
        for _ in range(closers.count("]")):
            assert stack, f"unbalanced ] in {text!r}"
            closed = stack.pop()
        if closers.endswith("..."):
            repeat_groups.add(closed)
    assert not stack, f"unbalanced [ in {text!r}"
    i = 0
    while i < len(tokens):
        body, where = tokens[i]
        if body == "|":
            assert where, f"`|` outside brackets in {text!r}"
            syn.alternatives.add(where[-1])
        elif body.startswith("@"):
            syn.refs.append(body[1:])
        elif body.startswith("--"):
            name, _, value = body.partition("=")
            if not value and i + 1 < len(tokens):
                nxt, nxt_where = tokens[i + 1]
                if nxt_where == where and not nxt.startswith(("--", "@")) and nxt != "|":
                    value = nxt
                    i += 1
            assert re.fullmatch(r"--[a-z][a-z0-9-]*", name), f"not an option name: {name!r} in {text!r}"
            repeatable = bool(where) and where[-1] in repeat_groups
            syn.options.append(Shown(name, not where, value or None, where, repeatable))
        else:
            assert not where and not syn.options, \
                f"{body!r} in {text!r}: a positional comes before the options, outside brackets"
            syn.positionals.append(body)
        i += 1
    return syn


def _choices(value: str | None) -> list[str] | None:
    if value and value.startswith("{") and value.endswith("}"):
        return value[1:-1].split(",")
    return None


# --- what the README says ---------------------------------------------------------------------------

def readme_commands(text: str | None = None) -> tuple[dict[str, Synopsis], dict[str, Synopsis]]:
    """The README's commands table ({command: synopsis}) and options table ({NAME: synopsis})."""
    lines = _without_code_blocks(README.read_text() if text is None else text)
    commands = {}
    for row in _table(lines, ["command", "synopsis", "what it does"]):
        name = _code(row[0])
        syn = parse_synopsis(_code(row[1]), "dynlight")
        assert syn.command == name, f"row {name!r} shows the synopsis of {syn.command!r}"
        assert name not in commands, f"{name!r} has two rows"
        commands[name] = syn
    groups = {}
    for row in _table(lines, ["options", "synopsis"]):
        name = _code(row[0])
        assert name.endswith(" OPTIONS"), name
        groups[name[:-len(" OPTIONS")]] = parse_synopsis(_code(row[1]), None)
    return commands, groups


def expand(syn: Synopsis, groups: dict[str, Synopsis], seen: tuple[str, ...] = ()) -> list[Shown]:
    """Every option a row shows, the options rows it names included (their options optional)."""
    shown = list(syn.options)
    for ref in syn.refs:
        assert ref in groups, f"[{ref} OPTIONS] is not a row of the options table"
        assert ref not in seen, f"[{ref} OPTIONS] includes itself"
        for opt in expand(groups[ref], groups, seen + (ref,)):
            shown.append(Shown(opt.name, False, opt.value, (-1,) + opt.groups, opt.repeatable, opt.via or ref))
    return shown


# --- what the parser says ---------------------------------------------------------------------------

def parser_commands() -> dict[str, argparse.ArgumentParser]:
    from viewer.cli import build_parser

    parser = build_parser()
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    assert len(subs) == 1
    return dict(subs[0].choices)


def _long_name(action: argparse.Action) -> str:
    longs = [s for s in action.option_strings if s.startswith("--")]
    return longs[0] if longs else action.option_strings[0]


def _options(sub: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    return {_long_name(a): a for a in sub._actions if a.option_strings and not isinstance(a, argparse._HelpAction)}


def _positionals(sub: argparse.ArgumentParser) -> list[argparse.Action]:
    return [a for a in sub._actions if not a.option_strings]


def table_problems(commands: dict[str, Synopsis], groups: dict[str, Synopsis],
                   parsers: dict[str, argparse.ArgumentParser]) -> list[str]:
    """Every way the README's tables disagree with the parser, one line each (empty: they agree)."""
    problems = []
    for name in sorted(set(parsers) - set(commands)):
        problems.append(f"`dynlight {name}` has no row in the README's commands table")
    for name in sorted(set(commands) - set(parsers)):
        problems.append(f"the README's commands table shows `{name}`, which `dynlight` does not have")
    used = set()
    for name in sorted(set(commands) & set(parsers)):
        syn, sub = commands[name], parsers[name]
        used.update(syn.refs)
        actions = _options(sub)
        shown = expand(syn, groups)
        names = [s.name for s in shown]
        for dup in sorted({n for n in names if names.count(n) > 1}):
            problems.append(f"{name}: {dup} is shown more than once")
        for missing in sorted(set(actions) - set(names)):
            problems.append(f"{name}: {missing} is an option of the parser that the row does not show")
        for s in shown:
            where = f"{name}: {s.name}" + (f" (from {s.via} OPTIONS)" if s.via else "")
            action = actions.get(s.name)
            if action is None:
                problems.append(f"{where} is shown but is not an option of `dynlight {name}`")
                continue
            if s.required != bool(action.required):
                problems.append(f"{where} is shown {'required' if s.required else 'optional'} but the parser "
                                f"has it {'required' if action.required else 'optional'}")
            takes_value = action.nargs != 0
            if takes_value != (s.value is not None):
                problems.append(f"{where} is shown {'with' if s.value else 'without'} a value but it takes "
                                f"{'one' if takes_value else 'none'}")
            shown_choices = _choices(s.value)
            if action.choices is not None and shown_choices is None:
                problems.append(f"{where}: the parser's choices {list(action.choices)} are not shown")
            if shown_choices is not None and list(action.choices or ()) != shown_choices:
                problems.append(f"{where} shows the choices {shown_choices}; the parser has "
                                f"{list(action.choices or ())}")
            if s.repeatable != isinstance(action, argparse._AppendAction):
                problems.append(f"{where} is {'' if s.repeatable else 'not '}shown repeatable (`...`) but the "
                                f"parser {'does not append' if s.repeatable else 'appends'}")
        for group in sub._mutually_exclusive_groups:
            members = [_long_name(a) for a in group._group_actions]
            spots = {s.groups[-1] if s.groups else None for s in shown if s.name in members}
            if len(spots) != 1 or None in spots or not _alternative(spots.pop(), syn, groups):
                problems.append(f"{name}: {' and '.join(members)} exclude each other: show them as "
                                f"[{' | '.join(members)}]")
        positionals = _positionals(sub)
        if len(positionals) != len(syn.positionals):
            problems.append(f"{name}: the row shows {len(syn.positionals)} positional argument(s), the parser has "
                            f"{len(positionals)}")
        for action, text in zip(positionals, syn.positionals):
            choices = _choices(text)
            if action.choices is not None:
                if choices != list(action.choices):
                    problems.append(f"{name}: the positional {action.dest} has the choices {list(action.choices)}, "
                                    f"the row shows {text}")
            elif text != action.dest.upper():
                problems.append(f"{name}: the positional {action.dest} is shown as {text}; expected "
                                f"{action.dest.upper()}")
    for ref, syn in groups.items():
        used.update(syn.refs)
        if syn.positionals:
            problems.append(f"{ref} OPTIONS shows positionals {syn.positionals}")
        for s in syn.options:
            if s.required:
                problems.append(f"{ref} OPTIONS: {s.name} must be in brackets (an options row holds optional ones)")
    for ref in sorted(set(groups) - used):
        problems.append(f"the options row {ref} OPTIONS is used by no command")
    return problems


def _alternative(group_id: int, syn: Synopsis, groups: dict[str, Synopsis]) -> bool:
    """Whether the bracket group_id (of the row or of an options row it names) holds a `|`."""
    return group_id in syn.alternatives or any(group_id in g.alternatives for g in groups.values())


# --- tests: the commands table ------------------------------------------------------------------------

def test_the_readme_commands_table_is_the_parser():
    commands, groups = readme_commands()
    problems = table_problems(commands, groups, parser_commands())
    assert not problems, "README's commands table differs from viewer.cli.build_parser():\n" + "\n".join(problems)


def _broken(old: str, new: str) -> list[str]:
    text = README.read_text()
    assert old in text, old
    commands, groups = readme_commands(text.replace(old, new, 1))
    return table_problems(commands, groups, parser_commands())


@pytest.mark.parametrize("old, new, expected", [
    ("--out FILE.npz [--export-dir DIR]", "[--out FILE.npz] [--export-dir DIR]", "bake: --out is shown optional"),
    ("dynlight quality [--json FILE]", "dynlight quality --json FILE", "quality: --json is shown required"),
    (" [--camera YAW,PITCH,DIST[,X,Y,Z]]", "", "shot: --camera is an option of the parser"),
    ("[--quick]", "[--quick] [--fast]", "bench: --fast is shown but is not an option"),
    ("[--paused]", "[--paused X]", "view: --paused is shown with a value"),
    ("[--up {auto,y,z}]", "[--up {auto,y}]", "--up (from SCENE OPTIONS) shows the choices"),
    ("[--lightmap-scale PATTERN=S]...", "[--lightmap-scale PATTERN=S]", "is not shown repeatable"),
    ("[--sigmoid {monotone,thesis,off} \\| --no-sigmoid]", "[--sigmoid {monotone,thesis,off}] [--no-sigmoid]",
     "exclude each other"),
    ("dynlight cache {list,clear}", "dynlight cache {list}", "cache: the positional action"),
    ("| `bench-scene` |", "| `bench-scenes` |", "`dynlight bench-scene` has no row"),
])
def test_the_table_check_sees_each_kind_of_drift(old, new, expected):
    """The check itself: each way the table can drift from the parser is reported."""
    if old.startswith("| `bench-scene`"):
        text = README.read_text().replace(old, new, 1)
        text = text.replace("`dynlight bench-scene ", "`dynlight bench-scenes ", 1)
        commands, groups = readme_commands(text)
        problems = table_problems(commands, groups, parser_commands())
    else:
        problems = _broken(old, new)
    assert any(expected in p for p in problems), problems


def test_the_top_level_options_and_both_commands_are_in_the_readme():
    from viewer.cli import build_parser

    text = README.read_text()
    for action in build_parser()._actions:
        if action.option_strings and not isinstance(action, argparse._HelpAction):
            assert f"dynlight {_long_name(action)}" in text, _long_name(action)
    assert f"\n{MAIN_JOB}\n" in text  # scripts rely on these strings, verbatim
    assert f"\n{TEST_COMMAND}\n" in text
    assert f"\n{TEST_COMMAND}\n" in (ROOT / ".ci" / "run").read_text()


def test_the_readme_stays_a_readme():
    assert len(README.read_text().splitlines()) <= 250  # the manual lives in docs/


def test_the_viewer_page_holds_the_key_table():
    from viewer.app import markdown_key_table

    assert f"\n{markdown_key_table()}\n" in (ROOT / "docs" / "viewer.md").read_text()


# --- tests: links and anchors -------------------------------------------------------------------------

def github_slug(heading: str) -> str:
    """The anchor GitHub gives a heading: its text (links and images reduced to their text),
    lower case, without punctuation but hyphens and underscores, spaces turned into hyphens."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading)
    return re.sub(r"[^\w\- ]", "", text.lower()).replace(" ", "-")


def anchors(path: Path) -> set[str]:
    """Every heading anchor of a markdown file, duplicates numbered as GitHub numbers them."""
    found: dict[str, int] = {}
    result = set()
    for line in _without_code_blocks(path.read_text()):
        m = re.match(r"#{1,6}\s+(.*?)\s*#*\s*$", line)
        if not m:
            continue
        slug = github_slug(m.group(1))
        n = found.get(slug, 0)
        result.add(slug if n == 0 else f"{slug}-{n}")
        found[slug] = n + 1
    return result


def links(path: Path) -> list[str]:
    """Every link and image target of a markdown file, outside code."""
    out = []
    for line in _without_code_blocks(path.read_text()):
        line = re.sub(r"`[^`]*`", "", line)
        out += re.findall(r"\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)", line)
    return out


def link_problems(paths: list[Path]) -> list[str]:
    problems = []
    for path in paths:
        for target in links(path):
            if re.match(r"[a-z][a-z0-9+.-]*:", target):  # https:, mailto: are not checked here
                continue
            file_part, _, anchor = target.partition("#")
            dest = (path.parent / file_part).resolve() if file_part else path
            rel = _shown(path)
            if not dest.exists():
                problems.append(f"{rel}: {target}: no such file")
            elif anchor:
                if dest.suffix != ".md":
                    problems.append(f"{rel}: {target}: an anchor into a file that is not markdown")
                elif anchor not in anchors(dest):
                    problems.append(f"{rel}: {target}: no heading with that anchor in {_shown(dest)}")
    return problems


def _shown(path: Path) -> Path:
    return path.relative_to(ROOT) if path.is_relative_to(ROOT) else path


def _docs() -> list[Path]:
    return [README, *sorted((ROOT / "docs").glob("*.md"))]


def test_every_link_and_anchor_resolves():
    paths = _docs()
    assert len(paths) >= 11  # the README and the manual's pages
    for page in ("bake", "levels", "codecs", "viewer", "formats", "performance", "thesis", "CHANGELOG"):
        assert ROOT / "docs" / f"{page}.md" in paths, page
    problems = link_problems(paths)
    assert not problems, "\n".join(problems)


def test_the_link_check_sees_a_missing_file_and_a_missing_anchor(tmp_path):
    (tmp_path / "bake.md").write_text((ROOT / "docs" / "bake.md").read_text())
    page = tmp_path / "probe.md"
    page.write_text("# A\n\n## Same\n\n## Same\n\n[ok](#same-1) [ok](bake.md#bounce-light) `[code](nowhere.md)`\n"
                    "[bad](#same-2) [bad](nowhere.md) [bad](bake.md#no-such-heading)\n")
    problems = link_problems([page])
    assert len(problems) == 3, problems
    assert any("#same-2" in p for p in problems) and any("nowhere.md: no such file" in p for p in problems)
    assert any("bake.md#no-such-heading" in p for p in problems)


@pytest.mark.parametrize("heading, slug", [
    ("Running a bake: `dynlight bake`", "running-a-bake-dynlight-bake"),
    ("`dct`: the thesis's DCT along time", "dct-the-thesiss-dct-along-time"),
    ("The contrast curve of eq. 4.2", "the-contrast-curve-of-eq-42"),
    ("Quality (docs/quality.md)", "quality-docsqualitymd"),
    ("A [link](x.md) and sun_vis", "a-link-and-sun_vis"),
    ("ERRATA 1", "errata-1"),
])
def test_github_slugs(heading, slug):
    assert github_slug(heading) == slug
