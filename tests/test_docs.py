"""The documentation: every page reachable from the README, every link resolves, the generated
reference is the code's, every error line the troubleshooting guide quotes is still printed,
and every command a page shows in a ``console`` block runs here."""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from tools import reference_docs

ROOT = Path(__file__).resolve().parent.parent
SOURCES = ("robot_agent", "drivers", "comms", "localization", "tools")
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")


def pages() -> list[Path]:
    return [
        ROOT / "README.md",
        ROOT / "CHANGELOG.md",
        ROOT / "deploy" / "README.md",
        *sorted((ROOT / "docs").rglob("*.md")),
    ]


def relative_links(page: Path) -> list[Path]:
    """The files and folders ``page`` links to (not web addresses), anchors dropped."""
    text = re.sub(r"```.*?```", "", page.read_text(encoding="utf-8"), flags=re.S)
    targets = []
    for target in LINK.findall(text):
        if re.match(r"[a-z]+:", target) or target.startswith("#"):
            continue
        targets.append((page.parent / target.split("#", 1)[0]).resolve())
    return targets


def test_every_relative_link_resolves():
    broken = [
        f"{page.relative_to(ROOT)} -> {target}"
        for page in pages()
        for target in relative_links(page)
        if not target.exists()
    ]
    assert not broken, broken


def test_every_page_of_docs_is_reachable_from_the_readme():
    seen, queue = set(), [ROOT / "README.md"]
    while queue:
        page = queue.pop()
        if page in seen:
            continue
        seen.add(page)
        for target in relative_links(page):
            if target.is_dir():
                queue.extend(target.glob("*.md"))
            elif target.suffix == ".md":
                queue.append(target)
    unreachable = [str(p.relative_to(ROOT)) for p in (ROOT / "docs").rglob("*.md") if p.resolve() not in seen]
    assert not unreachable, unreachable
    assert ROOT / "deploy" / "README.md" in seen


def test_the_readme_is_short():
    assert len((ROOT / "README.md").read_text(encoding="utf-8").splitlines()) <= 150


def test_the_reference_pages_are_generated_from_the_current_code(capsys):
    assert reference_docs.main(["--check"]) == 0, capsys.readouterr().err


def source_text() -> str:
    return "\n".join(f.read_text(encoding="utf-8") for folder in SOURCES for f in (ROOT / folder).rglob("*.py"))


def test_every_line_the_troubleshooting_guide_quotes_is_still_in_the_code():
    """A heading "### `text`" quotes a line as printed; "…" stands for what changes. Each literal
    piece of it must stand in the code, or the guide describes a line nobody sees any more."""
    guide = (ROOT / "docs" / "guide" / "troubleshooting.md").read_text(encoding="utf-8")
    quoted = re.findall(r"^### `(.+)`$", guide, re.M)
    assert len(quoted) >= 15, quoted
    code = source_text()
    missing = [line for line in quoted for piece in line.split("…") if piece.strip() and piece not in code]
    assert not missing, missing


def console_commands() -> list[tuple[str, str]]:
    commands = []
    for page in pages():
        for block in re.findall(r"```console\n(.*?)```", page.read_text(encoding="utf-8"), re.S):
            commands += [
                (str(page.relative_to(ROOT)), line[2:]) for line in block.splitlines() if line.startswith("$ ")
            ]
    return commands


def test_the_pages_show_commands_that_the_docs_check_runs():
    assert len(console_commands()) >= 4


@pytest.mark.parametrize("page, command", console_commands(), ids=lambda value: value.replace(" ", "_")[:60])
def test_a_command_a_page_shows_runs_here(page, command):
    """Run from the repository's root as the page shows it, with the installed console scripts."""
    argv = shlex.split(command)
    scripts = Path(sys.executable).parent
    environment = {**os.environ, "PATH": f"{scripts}{os.pathsep}{os.environ.get('PATH', '')}"}
    result = subprocess.run(argv, cwd=ROOT, env=environment, capture_output=True, text=True, timeout=180)
    assert result.returncode == 0, f"{page}: {command}\n{result.stdout[-2000:]}\n{result.stderr[-2000:]}"


def test_the_drive_design_lists_every_object_a_drive_must_have():
    """The README sends a lab with another make of drive to this table: it must be what the
    driver refuses a drive without, object for object."""
    from drivers.cia402_requirements import REQUIRED

    text = (ROOT / "docs" / "design" / "drives.md").read_text()
    listed = re.findall(r"^    \| `(0x[0-9A-F]{4}(?::[0-9A-F]{2})?)` \| ([^|]+) \|", text, re.M)
    assert [(address, name.strip()) for address, name in listed] == [(r.address, r.name) for r in REQUIRED]
    assert "docs/design/drives.md" in (ROOT / "README.md").read_text()
