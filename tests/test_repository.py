"""House rules that a reader of the repository relies on."""

from __future__ import annotations

import ast
import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LOWER = ("drivers", "localization", "comms")
PROJECT = ("robot_agent", "drivers", "localization", "comms", "tools", "tests", "bench")


def project_files():
    for folder in PROJECT:
        yield from (ROOT / folder).rglob("*.py")


def quick_start_lines() -> list[str]:
    readme = (ROOT / "README.md").read_text()
    section = readme.split("## Quick start", 1)[1]
    block = re.search(r"```[a-z]*\n(.*?)```", section, re.S)
    assert block is not None, "the Quick start section has no fenced code block"
    return [line for line in block.group(1).splitlines() if line.strip()]


def test_quick_start_has_exactly_two_command_lines():
    lines = quick_start_lines()
    assert len(lines) == 2, lines
    assert "pytest" in lines[1]


def test_ci_runs_exactly_the_readme_test_command():
    ci = (ROOT / ".ci" / "run").read_text()
    assert quick_start_lines()[1] in ci.splitlines()


def imported_top_level_packages(file: Path) -> set[str]:
    tree = ast.parse(file.read_text(), filename=str(file))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


def test_imports_point_one_way():
    """tools -> robot_agent -> {drivers, localization, comms}; the lower three stay apart."""
    for package in LOWER:
        for file in (ROOT / package).rglob("*.py"):
            forbidden = imported_top_level_packages(file) & {"robot_agent", "tools", *LOWER} - {package}
            if package == "drivers" and "sim" in file.parts:
                forbidden -= {"localization"}  # the simulated camera uses the camera model
            assert not forbidden, f"{file.relative_to(ROOT)} imports {sorted(forbidden)}"
    for file in (ROOT / "robot_agent").rglob("*.py"):
        assert "tools" not in imported_top_level_packages(file), file
    for file in project_files():
        if file.relative_to(ROOT).parts[0] != "comms":
            assert "zenoh" not in imported_top_level_packages(file), f"{file}: only comms/ imports zenoh"


# Inside robot_agent: what each sub-package may import of the others (besides itself). Geometry
# and control are pure models (no configuration, no hardware, no network); configuration reads
# files into the settings of safety, run time and control; the formation's roles are built from
# the configuration; the agent, its command line and the hardware assembly, at the root, use all.
AGENT_PACKAGES = {
    "geometry": set(),
    "control": {"geometry"},
    "safety": {"geometry"},
    "runtime": set(),
    "sim": set(),
    "config": {"geometry", "control", "safety", "runtime"},
    "formation": {"geometry", "control", "safety", "runtime", "sim", "config"},
}
PURE = {"geometry", "control"}  # no drivers, localization or comms either


def agent_imports(file: Path) -> set[str]:
    """The robot_agent sub-packages and modules ``file`` imports, and the lower folders."""
    tree = ast.parse(file.read_text(), filename=str(file))
    names = set()
    for node in ast.walk(tree):
        modules = []
        if isinstance(node, ast.Import):
            modules = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            modules = [node.module]
        for module in modules:
            parts = module.split(".")
            if parts[0] == "robot_agent" and len(parts) > 1:
                names.add(parts[1])
            elif parts[0] in LOWER:
                names.add(parts[0])
    return names


def test_the_agent_sub_packages_import_down_only():
    agent = ROOT / "robot_agent"
    packages = {path.name for path in agent.iterdir() if (path / "__init__.py").exists()}
    assert packages == set(AGENT_PACKAGES), "a new sub-package of robot_agent needs its row in AGENT_PACKAGES"
    for package, allowed in AGENT_PACKAGES.items():
        for file in (agent / package).rglob("*.py"):
            imported = agent_imports(file) - {package}
            forbidden = {name for name in imported if name not in LOWER and name not in allowed}
            if package in PURE:
                forbidden |= imported & set(LOWER)
            assert not forbidden, f"{file.relative_to(ROOT)} imports {sorted(forbidden)}"


def test_mypy_is_clean():
    """The type checker over the five packages (pyproject's [tool.mypy]), with no cache left behind."""
    result = subprocess.run(
        [sys.executable, "-m", "mypy", "--cache-dir", os.devnull],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stdout + result.stderr


def test_ruff_is_clean():
    result = subprocess.run(
        [sys.executable, "-m", "ruff", "check", "--no-cache", str(ROOT)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stdout + result.stderr


def test_every_step_bench_loop_steps_times_is_a_method_of_the_code():
    """bench/loop_steps.py names the loop's methods by string: a renamed one must show here, not
    as a bench that stops at its first run."""
    import importlib

    # The repository for the package, bench/ for its `import _paths` (which takes bench/ off again).
    sys.path[:0] = [str(ROOT), str(ROOT / "bench")]
    from bench.loop_steps import STEPS

    for step in STEPS:
        module, _, qualified = step.partition(":")
        owner, _, method = qualified.rpartition(".")
        assert callable(getattr(importlib.import_module(module), owner).__dict__.get(method)), step
