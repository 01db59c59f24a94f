"""The README's shell examples run as written (issue 17 part 5, issue 15).

Every ```bash block of README.md runs in order, one command at a time, with `bash -e` in one fresh
folder (then every ```python block, in the same folder), so a command can use the files earlier
commands made. The datasets path `../shared` becomes `$TACTICLI_SHARED` and the repository's
`recipes/` is linked into the folder. A block whose first line is `# needs ...` (a rig, a display,
a Dask scheduler) is skipped with that reason; so are the set-up and development commands
(`pip install`, the suite itself, ruff, benchmarks). Recipe runs go through `--dry-run`
(validation and plan; tests/recipes runs the recipes themselves).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tacticli.paths import datasets_dir

REPO = Path(__file__).resolve().parent.parent
README = REPO / "README.md"

# commands the walk does not run, by how they start, and why
SKIP_PREFIXES = {
    "pip install": "set-up command",
    "bash tests/run.sh": "the test suite itself",
    "ruff ": "development command (runs in the repository)",
    "python benchmarks/": "benchmark (runs in the repository)",
}
# heavy commands, run lighter: (pattern, replacement), applied in order to every command
LIGHTER = [
    # a recipe run is validated and planned, not run (tests/recipes runs the recipes)
    (re.compile(r"^(tacticli run recipes/\S+\.yaml)(?!.*--dry-run)(.*)$"), r"\1 --dry-run\2"),
]


def bash_blocks(text: str) -> list[list[str]]:
    """The ```bash blocks of a Markdown text, each as its lines."""
    return [m.group(1).splitlines() for m in re.finditer(r"^```bash\n(.*?)^```", text, re.M | re.S)]


def commands(lines: list[str]) -> list[str]:
    """The commands of a block: continuation lines joined, comments and blank lines dropped."""
    out: list[str] = []
    pending = ""
    for line in lines:
        if not pending and (not line.strip() or line.lstrip().startswith("#")):
            continue
        line = line.strip() if pending else line.rstrip()
        if line.endswith("\\"):
            pending += line[:-1].rstrip() + " "
            continue
        out.append(pending + line)
        pending = ""
    assert not pending, f"a block ends in a continuation line: {pending!r}"
    return out


def plan(text: str) -> list[tuple[str, str | None]]:
    """(command, reason to skip or None) for every command of every bash block, in order."""
    steps: list[tuple[str, str | None]] = []
    for block in bash_blocks(text):
        first = block[0].strip() if block else ""
        marker = re.match(r"#\s*(needs .*)", first)
        for cmd in commands(block):
            reason = marker.group(1) if marker else None
            for prefix, why in SKIP_PREFIXES.items():
                if re.sub(r"^\S+=\S+ ", "", cmd).startswith(prefix) or f"&& {prefix}" in cmd:
                    reason = reason or why
            steps.append((cmd, reason))
    return steps


def rewrite(cmd: str) -> str:
    cmd = cmd.replace("../shared", '"$TACTICLI_SHARED"')
    for pattern, repl in LIGHTER:
        cmd = pattern.sub(repl, cmd)
    return cmd


def test_plan_parses_the_markers() -> None:
    text = (
        "```bash\n# needs a rig\nfoo /dev/x \\\n  --y\n```\n"
        "```bash\npip install -e . && a\nb # c\n```\n"
    )
    assert plan(text) == [
        ("foo /dev/x --y", "needs a rig"),
        ("pip install -e . && a", "set-up command"),
        ("b # c", None),
    ]
    assert rewrite("tacticli run recipes/q.yaml --set a=1  # x") == (
        "tacticli run recipes/q.yaml --dry-run --set a=1  # x"
    )


@pytest.mark.readme
def test_readme_commands_run_as_written(tmp_path: Path) -> None:
    steps = plan(README.read_text())
    assert steps, "no ```bash blocks in README.md"
    first_two = [c.split("#")[0].split() for c, _ in steps[:2]]
    assert first_two == [
        ["pip", "install", "-e", ".", "&&", "tacticli", "run", "recipes/quickstart.yaml"],
        ["pip", "install", "-e", "'.[dev]'", "&&", "bash", "tests/run.sh"],
    ], "the README's first two commands are what CI runs: keep them as they are"
    (tmp_path / "recipes").symlink_to(REPO / "recipes")
    env = dict(os.environ)
    env["TACTICLI_SHARED"] = str(datasets_dir().parent)
    env["TACTICLI_CACHE"] = str(tmp_path / ".cache")
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env["PATH"] = os.pathsep.join([str(Path(sys.executable).parent), env.get("PATH", "")])
    for cmd, reason in steps:
        if reason:
            print(f"skip ({reason}): {cmd}")
            continue
        t0 = time.perf_counter()
        r = subprocess.run(
            ["bash", "-e", "-o", "pipefail", "-c", rewrite(cmd)],
            cwd=tmp_path,
            env=env,
            capture_output=True,
            stdin=subprocess.DEVNULL,
            text=True,
            timeout=300,
        )
        print(f"{time.perf_counter() - t0:6.1f} s  {cmd}")
        assert r.returncode == 0, (
            f"README command failed (exit {r.returncode}): {cmd}\n"
            f"{r.stdout[-2000:]}\n{r.stderr[-2000:]}"
        )
    # the Python examples run too, in the same folder, as a user would paste them
    for block in re.finditer(r"^```python\n(.*?)^```", README.read_text(), re.M | re.S):
        r = subprocess.run(
            [sys.executable, "-c", block.group(1)],
            cwd=tmp_path,
            env=env,
            capture_output=True,
            stdin=subprocess.DEVNULL,
            text=True,
            timeout=300,
        )
        assert r.returncode == 0, (
            f"README Python block failed:\n{block.group(1)}\n{r.stderr[-2000:]}"
        )
