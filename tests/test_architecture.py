"""The architecture as a test (issue 9): an AST scan of every module under ``testbench/`` and ``filters/``.

(a) ``filters/`` never imports mujoco or testbench (it runs on real logged data too);
(b) stage order core <- simulation <- recording <- evaluation <- application: a module of stage S imports
    testbench modules only from stages at or left of S, imports inside functions included;
(c) no private name (one leading underscore) imported from another module; importing a private *module*
    (``from filters import _kernels``, ``from filters._checks import positive``) is allowed only inside
    its own package, and only in ``filters/``;
(d) no module over :data:`MAX_LINES` lines unless it is in :data:`LONG_MODULES` with the reason it is one
    cohesive thing.

Every import statement is found by walking the whole tree (``ast.walk``), so a lazy import inside a
function counts like one at the top. ``if TYPE_CHECKING:`` imports count too: a type annotation that
needs a later stage is a dependency on it all the same.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("testbench", "filters")

#: The stages of ``testbench``, left to right: a stage imports only itself and the stages to its left.
STAGES = ("core", "simulation", "recording", "evaluation", "application")
#: Modules of the ``testbench`` package itself (outside the stage subpackages) and their stage.
ROOT_MODULES = {
    # __init__: the version, and the public API loaded on first attribute access (testbench.api)
    "testbench": "application",
    "testbench.__main__": "application",  # ``python -m testbench`` -> the CLI
    "testbench.api": "application",  # the public Python API: simulate, score, run
    "testbench.pytest_plugin": "application",  # the pytest11 plugin: fixtures over the API
    "testbench.testing": "application",  # assert_scores: limits on scores, a table on failure
}

MAX_LINES = 700
#: Modules allowed over :data:`MAX_LINES` lines, each with why it is one cohesive thing.
LONG_MODULES = {
    "testbench.evaluation.allan": (
        "the Allan deviation method as one derivation: the IEEE terms, the weighted fit and its "
        "uncertainty (the module docstring states the method once), the series of a recording and the "
        "comparison with a configured model; the timing of the input lives in allan_timing, the outputs "
        "in allan_outputs"
    ),
    "testbench.simulation.imu_model": (
        "the IMU error model: one signal chain (SensorModel/ImuModel, Gauss-Markov bias instability, the "
        "part's output chain, ImuSimulator) whose module docstring states every decision of design.md "
        "section 5 once; config parsing lives in imu_config, presets in imu_presets"
    ),
}


@dataclass(frozen=True)
class Import:
    """One imported module (and name, for ``from X import name``) at a line of a source module."""

    module: str  # the imported module, absolute
    name: str | None  # the name of ``from module import name``; None for ``import module``
    line: int


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def source_modules() -> dict[str, Path]:
    out: dict[str, Path] = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            out[module_name(path)] = path
    return out


MODULES = source_modules()


def is_package(name: str) -> bool:
    return MODULES.get(name, Path()).name == "__init__.py"


def imports_of(name: str, path: Path) -> list[Import]:
    """Every import in the module, at any depth, with relative imports made absolute."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = name if is_package(name) else name.rpartition(".")[0]
    out: list[Import] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.extend(Import(alias.name, None, node.lineno) for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")
                anchor = anchor[: len(anchor) - (node.level - 1)]
                base = ".".join([*anchor, base] if base else anchor)
            out.extend(Import(base, alias.name, node.lineno) for alias in node.names)
    return out


def stage_of(module: str) -> str | None:
    """The stage of a ``testbench`` module (None outside ``testbench``)."""
    parts = module.split(".")
    if parts[0] != "testbench":
        return None
    if len(parts) > 1 and parts[1] in STAGES:
        return parts[1]
    if module in ROOT_MODULES:
        return ROOT_MODULES[module]
    raise AssertionError(f"{module}: not in a stage subpackage ({', '.join(STAGES)})")


def target_modules(imp: Import) -> list[str]:
    """The module(s) an import depends on: ``from pkg import sub`` depends on ``pkg.sub`` if that is one."""
    if imp.name is not None and f"{imp.module}.{imp.name}" in MODULES:
        return [f"{imp.module}.{imp.name}"]
    return [imp.module]


ALL_IMPORTS = {name: imports_of(name, path) for name, path in MODULES.items()}


def test_scan_sees_every_stage_and_the_lazy_imports() -> None:
    """The scan itself: every stage has modules, and imports inside functions are found."""
    for stage in STAGES:
        assert any(m.startswith(f"testbench.{stage}.") for m in MODULES), stage
    assert "filters.conventions" in MODULES and "testbench.application.cli" in MODULES
    lazy = [i for i in ALL_IMPORTS["testbench.application.cli"] if i.module == "testbench.application.runner"]
    assert lazy, "cli imports the runner inside its command functions"


def test_filters_never_imports_mujoco_or_testbench() -> None:
    bad = [
        f"{name}:{imp.line} imports {imp.module}"
        for name, imps in ALL_IMPORTS.items()
        if name.split(".")[0] == "filters"
        for imp in imps
        if imp.module.split(".")[0] in ("mujoco", "testbench")
    ]
    assert not bad, "\n".join(bad)


def test_stages_import_only_to_their_left() -> None:
    rank = {s: i for i, s in enumerate(STAGES)}
    bad = []
    for name, imps in ALL_IMPORTS.items():
        own = stage_of(name)
        if own is None:
            continue
        for imp in imps:
            for target in target_modules(imp):
                other = stage_of(target) if target.split(".")[0] == "testbench" else None
                if other is not None and rank[other] > rank[own]:
                    bad.append(f"{name}:{imp.line} ({own}) imports {target} ({other})")
    assert not bad, "\n".join(bad)


def _private(part: str) -> bool:
    return part.startswith("_") and not part.startswith("__")


def test_no_private_name_imported_from_another_module() -> None:
    bad = []
    for name, imps in ALL_IMPORTS.items():
        package = name if is_package(name) else name.rpartition(".")[0]
        for imp in imps:
            parts = imp.module.split(".")
            if parts[0] not in PACKAGES:
                continue
            # a private module on the way: only from inside its own package, and only in filters/
            for depth, part in enumerate(parts):
                if _private(part):
                    owner = ".".join(parts[:depth])
                    if not (owner == "filters" and package.split(".")[0] == "filters" and package == owner):
                        bad.append(f"{name}:{imp.line} imports from the private module {imp.module}")
                    break
            if imp.name is None or not _private(imp.name):
                continue
            sub = f"{imp.module}.{imp.name}"
            if sub in MODULES:  # a private module of a package
                if not (imp.module == "filters" and package == "filters"):
                    bad.append(f"{name}:{imp.line} imports the private module {sub}")
            else:
                bad.append(f"{name}:{imp.line} imports the private name {imp.name} from {imp.module}")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("name", sorted(MODULES))
def test_module_size(name: str) -> None:
    lines = len(MODULES[name].read_text(encoding="utf-8").splitlines())
    if name in LONG_MODULES:
        assert LONG_MODULES[name].strip(), f"{name}: the allow-list entry needs a reason"
        assert lines > MAX_LINES, f"{name}: {lines} lines, no longer needs its allow-list entry"
    else:
        assert lines <= MAX_LINES, (
            f"{name}: {lines} lines > {MAX_LINES} (split it, or allow-list it with a reason)"
        )


def test_allow_list_names_existing_modules() -> None:
    assert set(LONG_MODULES) <= set(MODULES)
