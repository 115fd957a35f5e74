"""The house's rooms, read from the code's own imports: perception is shared by planning and
evaluation, which never reach into each other's detectors, and the ground floor depends on no room."""

import ast
from pathlib import Path

import pytest

import clasp_cli

ROOT = Path(clasp_cli.__file__).parent
REPO = Path(__file__).resolve().parents[1]  # the source tree (the tests may run on an installed copy)
GROUND = ("device", "errors", "files", "media", "progress", "signals")


def _imports(path: Path) -> set[str]:
    """The clasp_cli modules a file imports, at its top or inside functions."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("clasp_cli"):
            names.add(node.module)
        elif isinstance(node, ast.Import):
            names.update(a.name for a in node.names if a.name.startswith("clasp_cli"))
    return names


def _room(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


# Which rooms a room may not enter: planning and evaluation share perception, not each other;
# the model never opens a dataset (the commands do); nothing below the commands reads the CLI.
FORBIDDEN = {
    "plan": {"eval", "commands"},
    "eval": {"plan", "commands"},
    "perceive": {"plan", "eval", "train", "commands"},
    "model": {"data", "plan", "eval", "train", "commands"},
    "data": {"model", "plan", "eval", "train", "commands"},
    "sim": {"data", "model", "plan", "eval", "train", "commands"},
}


def test_no_room_enters_one_it_may_not() -> None:
    for path in ROOT.rglob("*.py"):
        room = path.relative_to(ROOT).parts[0].removesuffix(".py")
        entered = {_room(m) for m in _imports(path)} & FORBIDDEN.get(room, set())
        assert not entered, f"{path.relative_to(ROOT)} imports {sorted(entered)}"
        if room != "cli":
            assert "clasp_cli.cli" not in _imports(path), f"{path} imports the CLI"


def test_the_ground_floor_imports_no_room() -> None:
    for name in GROUND:
        rooms = {_room(m) for m in _imports(ROOT / f"{name}.py")}
        assert rooms <= set(GROUND), f"{name}.py imports {rooms - set(GROUND)}"


def test_every_module_reads_in_a_sitting() -> None:
    """No module but the CLI's option table grows past 400 lines: past that, a module holds two jobs."""
    long = {str(p.relative_to(ROOT)): n for p in ROOT.rglob("*.py") if (n := len(p.read_text().splitlines())) > 400}
    long.pop("cli.py", None)
    assert not long, long


def test_every_room_is_installed() -> None:
    """A package folder missing from pyproject's list installs without it (`pip install .`)."""
    tomllib = pytest.importorskip("tomllib")
    listed = set(tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    rooms = {f"clasp_cli.{p.parent.name}" for p in (REPO / "clasp_cli").glob("*/__init__.py")}
    assert rooms <= listed, sorted(rooms - listed)


def _calls_between_rooms(*args: object) -> set[tuple[str, str]]:
    """The (caller, callee) pairs of rooms (clasp_cli's packages and top-level modules) that one CLI
    command's calls cross."""
    import sys

    from conftest import run_cli

    edges: set[tuple[str, str]] = set()

    def profile(frame, event, arg) -> None:  # noqa: ANN001 (sys.setprofile's signature)
        if event != "call" or not frame.f_globals.get("__name__", "").startswith("clasp_cli."):
            return
        back = frame.f_back  # the nearest clasp_cli frame above, past decorators and libraries (torch)
        while back is not None and not back.f_globals.get("__name__", "").startswith("clasp_cli."):
            back = back.f_back
        if back is None:
            return
        callee, caller = frame.f_globals["__name__"], back.f_globals["__name__"]
        if callee.startswith("clasp_cli.") and caller.startswith("clasp_cli.") and _room(callee) != _room(caller):
            edges.add((_room(caller), _room(callee)))

    sys.setprofile(profile)
    try:
        res = run_cli(*args)
    finally:
        sys.setprofile(None)
    assert res.exit_code == 0, res.output
    return edges


def _cycle(edges: set[tuple[str, str]]) -> list[str] | None:
    """A cycle of rooms in the call graph (a room re-entered from one it called), or None."""
    graph: dict[str, set[str]] = {}
    for a, b in edges:
        graph.setdefault(a, set()).add(b)
    state: dict[str, int] = {}

    def visit(node: str, path: list[str]) -> list[str] | None:
        state[node] = 1
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return [*path, node, nxt]
            if nxt not in state and (found := visit(nxt, [*path, node])):
                return found
        state[node] = 2
        return None

    for start in sorted(graph):
        if start not in state and (found := visit(start, [])):
            return found
    return None


def test_servo_train_and_transplant_go_one_way_through_the_modules(tmp_path: Path) -> None:
    """Followed through their calls, the commands never call back into a room they came from (within
    a room, as a class and its base in two files, calls go both ways)."""
    from conftest import run_cli

    examples = REPO / "examples"
    data = tmp_path / "data"
    assert run_cli("gen-data", "--out", data, "--train", 4, "--test", 2, "--seq-len", 15, "--workers", 1).exit_code == 0
    commands = {
        "servo --goal": (
            "servo",
            "--goal",
            examples / "goal.png",
            "--start",
            examples / "start.png",
            "--out",
            tmp_path / "s.mp4",
            "--samples",
            4,
            "--iterations",
            1,
        ),  # fmt: skip
        "train --data": (
            "train",
            "--data",
            data,
            "--out",
            tmp_path / "run",
            "--steps",
            1,
            "--batch-size",
            2,
            "--eval-every",
            1000,
        ),  # fmt: skip
        "transplant DONOR": (
            "transplant",
            examples / "donor.mp4",
            examples / "recipient.png",
            "--out",
            tmp_path / "t.mp4",
        ),  # fmt: skip
    }
    for name, args in commands.items():
        edges = _calls_between_rooms(*args)
        assert ("cli", "commands") in edges or ("cli", "train") in edges, name  # the trace saw the command
        assert _cycle(edges) is None, f"{name}: {' → '.join(_cycle(edges))}"
