"""The package's floors: every module imports only from the floors below it (or its own package), at
module top (the CLI excepted), without cycles and without another module's private names."""

import ast
import subprocess
import sys
import time
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "superball"

#: floor of each top-level module or package, bottom up
FLOORS = {
    "errors": 0,
    "thesis": 1, "choices": 1, "extras": 1, "seeding": 1,
    "specs": 2, "settings": 2, "parallel": 2, "io": 2,
    "model": 3,
    "physics": 4,
    "sensors": 5,
    "estimation": 6, "landing": 6, "sysid": 6,
    "control": 7,
    "envs": 8,
    "learning": 9, "runtime": 9,
    "experiments": 10,
    "cli": 11,
}  # fmt: skip


def _modules() -> dict[str, Path]:
    out = {}
    for p in SRC.rglob("*.py"):
        parts = list(p.relative_to(SRC.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = p
    return out


MODULES = _modules()


def _private_attributes() -> set[str]:
    """Names ``_x`` that the package's classes set on themselves (``self._x = ...``)."""
    names = set()
    for p in MODULES.values():
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store) and node.attr.startswith("_"):
                if isinstance(node.value, ast.Name) and node.value.id == "self" and not node.attr.startswith("__"):
                    names.add(node.attr)
    return names


PRIVATE_ATTRIBUTES = _private_attributes()


def _imports(path: Path):
    """(imported module, line, at module top, the names imported) of every intra-package import."""
    tree = ast.parse(path.read_text())
    top = {id(n) for n in tree.body}
    for node in tree.body:  # imports under `if TYPE_CHECKING:` count as top-level (type hints only)
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            top |= {id(n) for n in node.body}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("superball"):
            assert node.level == 0, f"{path}:{node.lineno}: relative import"
            for a in node.names:
                full = f"{node.module}.{a.name}"
                yield (full if full in MODULES else node.module), node.lineno, id(node) in top, a.name
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("superball"):
                    yield a.name, node.lineno, id(node) in top, None


def _floor(module: str) -> int:
    return FLOORS[module.split(".")[1]]


def test_every_module_has_a_floor():
    missing = sorted({m.split(".")[1] for m in MODULES if "." in m} - set(FLOORS))
    assert not missing, f"modules without a floor: {missing} (add them to FLOORS)"


def test_imports_point_down_and_sit_at_module_top():
    bad = []
    for mod, path in MODULES.items():
        if mod == "superball":
            continue
        for target, line, at_top, _ in _imports(path):
            if target == "superball":
                continue
            own = mod.split(".")[1] == target.split(".")[1]
            if not own and _floor(target) >= _floor(mod):
                bad.append(f"{path.name}:{line} {mod} (floor {_floor(mod)}) imports {target} (floor {_floor(target)})")
            if not at_top and not mod.startswith("superball.cli"):
                bad.append(f"{path.name}:{line} {mod} imports {target} inside a function")
    assert not bad, "\n".join(bad)


def test_no_import_cycles():
    graph = {m: {t for t, *_ in _imports(p) if t in MODULES and t != m} for m, p in MODULES.items()}
    state: dict[str, int] = {}

    def visit(m, stack):
        state[m] = 1
        for t in graph[m]:
            if state.get(t) == 1:
                raise AssertionError("import cycle: " + " -> ".join([*stack[stack.index(t) :], t]))
            if t not in state:
                visit(t, [*stack, t])
        state[m] = 2

    for m in graph:
        if m not in state:
            visit(m, [m])


def test_no_private_names_of_other_modules():
    bad = []
    for mod, path in MODULES.items():
        for target, line, _, name in _imports(path):
            if name and name.startswith("_") and target != mod:
                bad.append(f"{path.name}:{line} imports {name} from {target}")
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):  # obj._name of one of our classes, where obj is not self/cls
            if isinstance(node, ast.Attribute) and node.attr in PRIVATE_ATTRIBUTES:
                base = node.value
                if not (isinstance(base, ast.Name) and base.id in ("self", "cls")):
                    bad.append(f"{path.name}:{node.lineno} reaches {ast.unparse(node)}")
    assert not bad, "\n".join(bad)


def test_nothing_imports_the_cli():
    users = [m for m, p in MODULES.items() if not m.startswith("superball.cli")
             for t, *_ in _imports(p) if t.startswith("superball.cli")]  # fmt: skip
    assert not users, users


def test_version_and_fast_help():
    exe = [sys.executable, "-m", "superball.cli.main"]
    out = subprocess.run([*exe, "--version"], capture_output=True, text=True, check=True).stdout
    assert out.startswith("superball ") and out.split()[1][0].isdigit()
    # --help of a command imports neither numpy nor MuJoCo (measured as the modules loaded, not as time)
    probe = ("import sys; from superball.cli.main import parser; "
             "import contextlib, io\n"
             "with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):\n"
             "    parser().parse_args(['landing', 'drop', '--help'])\n"
             "print(sorted(m for m in ('numpy', 'mujoco', 'jax', 'scipy') if m in sys.modules))")  # fmt: skip
    loaded = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout
    assert loaded.strip() == "[]", loaded


@pytest.mark.parametrize("argv", [["sim", "--duration", "nan"], ["landing", "drop", "--physics-dt", "inf"]])
def test_bad_numbers_are_one_line_errors(argv, capsys):
    from superball.cli import main

    t0 = time.perf_counter()
    assert main([*argv, "--out", "/nonexistent/never-written"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --") and "finite" in err and len(err.splitlines()) == 1
    assert not Path("/nonexistent/never-written").exists() and time.perf_counter() - t0 < 60


def test_command_reference_is_current():
    from superball.cli.reference import reference

    doc = Path(__file__).resolve().parents[1] / "docs" / "commands.md"
    assert doc.read_text() == reference(), "docs/commands.md is stale: run `make docs`"


@pytest.mark.parametrize("argv", [["sim", "--out", ""], ["calibrate", ""], ["sim", "--controller", " "]])
def test_empty_text_is_refused_before_anything_is_written(argv, tmp_path, monkeypatch, capsys):
    from superball.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "must not be empty" in err
    assert list(tmp_path.iterdir()) == []  # no run folder in the working directory


#: tensions [N] that are some robot's motor limit; they may be written only where the robots are described
LIMIT_LITERALS = {250, 389, 1500}
#: (module, the names whose values may hold such a number for another reason)
LIMIT_LITERAL_HOMES = {
    "superball.model.robots": None,
    "superball.physics.mjcf": {"SUBSTEP_CHOICES"},
    "superball.model.validate": {"MAX_COUNTS"},  # 250 rods, not a tension
}


def test_motor_limits_have_one_home():
    """No tension limit is typed outside the robot descriptions: everything reads ``Tensegrity.safe_limit`` or the
    motors' own fields (e.g. a stray ``250.0`` would search v2, rated 1500 N, under v1's limit)."""
    stray = []
    for name, path in MODULES.items():
        allowed = LIMIT_LITERAL_HOMES.get(name, set())
        if allowed is None:
            continue
        tree = ast.parse(path.read_text())
        exempt = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id in allowed for t in node.targets):
                exempt.update(id(n) for n in ast.walk(node.value))
        for node in ast.walk(tree):
            if (isinstance(node, ast.Constant) and type(node.value) in (int, float) and node.value in LIMIT_LITERALS
                    and id(node) not in exempt):  # fmt: skip
                stray.append(f"{path.relative_to(SRC.parent)}:{node.lineno}: {node.value!r}")
    assert not stray, "tension limits typed outside superball.model.robots:\n" + "\n".join(stray)


def test_every_registry_entry_runs_a_function_typed_with_its_config():
    """The registry names each command's config class by object and its run function as ``module:function`` (so that
    --help imports no study module); the function exists, takes that config class and returns the exit code."""
    import importlib
    import typing

    from superball.experiments.registry import ENTRIES

    for e in ENTRIES:
        module, name = e.run.split(":")
        fn = getattr(importlib.import_module(module), name)
        hints = typing.get_type_hints(fn)
        first = next(iter(inspect_parameters(fn)))
        assert hints.get(first) is e.config, f"{e.name}: {e.run}({first}: {hints.get(first)}) but config {e.config}"
        assert hints.get("return") is int, f"{e.name}: {e.run} must return the exit code (int)"


def inspect_parameters(fn):
    import inspect

    return inspect.signature(fn).parameters


#: numbers of the thesis distinctive enough to find: they may be typed only in superball/thesis.py
THESIS_LITERALS = {21.4, 25.307, 24.141, 20.008, 10.266, 25.3, 24.1, 11.4, 32.0, 0.0139}


def test_thesis_numbers_are_read_from_thesis_py():
    stray = []
    for name, path in MODULES.items():
        if name == "superball.thesis":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Constant) and type(node.value) is float and node.value in THESIS_LITERALS:
                stray.append(f"{path.relative_to(SRC.parent)}:{node.lineno}: {node.value!r}")
    assert not stray, "thesis numbers typed outside superball/thesis.py:\n" + "\n".join(stray)


# calls whose one boolean argument is the whole meaning of the call (a default in opt(), a library's switch)
BARE_BOOL_CALLS = {"opt", "enable_x64", "set_training_mode", "getattr", "set_blocking"}


def test_no_call_passes_a_bare_boolean_positionally():
    """A ``True``/``False`` passed by position says nothing at the call site (``evaluate(..., 1.0, 0.1, False, 3)``):
    such parameters are keyword-only, and every call names them."""
    bare = []
    for path in MODULES.values():
        for node in ast.walk(ast.parse(path.read_text())):
            if not isinstance(node, ast.Call):
                continue
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else ""
            if name in BARE_BOOL_CALLS:
                continue
            if any(isinstance(a, ast.Constant) and isinstance(a.value, bool) for a in node.args):
                bare.append(f"{path.relative_to(SRC.parent)}:{node.lineno}: {ast.unparse(node)[:80]}")
    assert not bare, "bare booleans passed by position:\n" + "\n".join(bare)
