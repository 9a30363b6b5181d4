"""The package's layers, read from the source: a core that knows no environment, one package per
kind that knows no other kind, modules a reader can take in, and a MuJoCo worker that loads
none of the Atari stack."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

from es_atari.core import kinds

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "es_atari"
KINDS = kinds.names()  # the registry's (es_atari/kinds.py), not a list kept here
# What a core module may not import: a kind's package, the registration that names them, and
# the tools built on top of the core.
NOT_FOR_CORE = (
    *(f"es_atari.{kind}" for kind in KINDS),
    "es_atari.kinds",
    "es_atari.evaluate",
    "es_atari.sweep",
    "es_atari.bench",
    "es_atari.bench_mujoco",
    "es_atari.__main__",
)
MAX_LINES = 400


def imported(path: Path, package: str | None = None) -> set[str]:
    """Every module `path` imports, at the top or inside a function, absolute or relative
    (`package`: the one `path` is in, by default read from its place under the project)."""
    if package is None:
        package = ".".join(path.relative_to(ROOT).with_suffix("").parts[:-1])
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                base = f"{parent}.{base}" if base else parent
            found.add(base)
            found.update(f"{base}.{alias.name}" for alias in node.names)
    return found


def offending(path: Path, forbidden: tuple[str, ...], package: str | None = None) -> list[str]:
    return sorted(
        name
        for name in imported(path, package)
        if any(name == f or name.startswith(f + ".") for f in forbidden)
    )


def test_the_check_sees_imports_of_every_form(tmp_path):
    module = tmp_path / "sample.py"
    module.write_text(
        "import es_atari.atari.env\n"
        "from es_atari.mujoco import replica\n"
        "def f():\n    from ..kinds import register\n"
        "from es_atari.core import runlog\n"
    )
    assert offending(module, NOT_FOR_CORE, package="es_atari.core") == [
        "es_atari.atari.env",
        "es_atari.kinds",
        "es_atari.kinds.register",
        "es_atari.mujoco",
        "es_atari.mujoco.replica",
    ]


@pytest.mark.parametrize(
    "path", sorted((PACKAGE / "core").rglob("*.py")), ids=lambda p: str(p.relative_to(ROOT))
)
def test_no_core_module_imports_a_kind(path):
    assert offending(path, NOT_FOR_CORE) == []


@pytest.mark.parametrize("kind", KINDS)
def test_a_kind_imports_no_other_kind(kind):
    others = (*(f"es_atari.{k}" for k in KINDS if k != kind), "es_atari.kinds")
    bad = {
        str(p.relative_to(ROOT)): offending(p, others)
        for p in sorted((PACKAGE / kind).rglob("*.py"))
    }
    assert {p: names for p, names in bad.items() if names} == {}


@pytest.mark.parametrize(
    "path", sorted((PACKAGE / "blocks").rglob("*.py")), ids=lambda p: str(p.relative_to(ROOT))
)
def test_a_building_block_imports_no_kind(path):
    """es_atari/blocks/ is what any kind may import: it may itself import the core, as a kind
    does, but no kind (the kinds would then depend on each other through it)."""
    assert offending(path, NOT_FOR_CORE) == []


def test_every_module_is_short_enough_to_read():
    long = {
        str(p.relative_to(ROOT)): n
        for folder in ("es_atari", "analysis", "experiments")
        for p in sorted((ROOT / folder).rglob("*.py"))
        if (n := len(p.read_text().splitlines())) > MAX_LINES
    }
    assert long == {}


def test_a_mujoco_worker_loads_neither_torch_nor_the_emulator():
    code = (
        "import sys\n"
        "import es_atari.core.loop, es_atari.core.backends.pool, es_atari.evaluate\n"
        "from es_atari.core import kinds\n"
        "kind = kinds.get('mujoco')\n"
        "from es_atari.mujoco.replica import MujocoReplica\n"
        "from es_atari.mujoco.evaluation import MujocoEvaluationWorker\n"
        "print(sorted(m for m in ('torch', 'cv2', 'ale_py') if m in sys.modules))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == "[]"


# What a kind's data is called: a core module names none of it (the kind's state is opaque,
# its files are Kind.policy_files). String constants are allowed: a migration must name an old
# key.
KIND_DATA_WORDS = ("obstat", "vbn", "reference_batch", "humanoid")


def kind_names_in(path: Path) -> list[str]:
    """The identifiers of `path` (names, attributes, definitions, arguments, keywords) that name
    a registered kind or a kind's data."""
    words = (*KINDS, *KIND_DATA_WORDS)
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        names: list[str] = []
        if isinstance(node, ast.Name):
            names = [node.id]
        elif isinstance(node, ast.Attribute):
            names = [node.attr]
        elif isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            names = [node.name]
        elif isinstance(node, ast.arg) or (isinstance(node, ast.keyword) and node.arg):
            names = [node.arg]
        found += [f"{node.lineno}:{n}" for n in names if any(w in n.lower() for w in words)]
    return found


def test_the_check_sees_a_kind_named_in_code(tmp_path):
    module = tmp_path / "sample.py"
    module.write_text("def f(obstat):\n    return obstat.mujoco_norm\n# mujoco in a comment\n")
    assert sorted(kind_names_in(module)) == ["1:obstat", "2:mujoco_norm", "2:obstat"]


def test_no_core_module_names_a_kind_or_its_data():
    bad = {
        str(p.relative_to(ROOT)): names
        for p in sorted((PACKAGE / "core").rglob("*.py"))
        if (names := kind_names_in(p))
    }
    assert bad == {}


def test_the_configs_are_the_top_level_conf_which_the_package_reaches_by_a_link():
    from es_atari.core.confdir import CONF_DIR

    top = ROOT / "conf"
    assert top.is_dir() and not top.is_symlink() and (top / "config.yaml").is_file()
    assert (PACKAGE / "conf").is_symlink() and CONF_DIR.resolve() == top
    assert sorted(p.name for p in top.iterdir()) == sorted(p.name for p in CONF_DIR.iterdir())
