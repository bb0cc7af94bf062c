"""Package structure: no function shadows its own module, and the engine's import
graph has no cycle between the continuer and the branch."""

import ast
import importlib
import pathlib
import pkgutil
import types

import pytest

import flexkin
import flexkin.continuation as continuation

PACKAGES = ["flexkin.continuation", "flexkin.models", "flexkin.design", "flexkin.studies"]


@pytest.mark.parametrize("package", PACKAGES)
def test_no_attribute_shadows_a_submodule(package):
    """``pkg.name`` is the submodule ``pkg/name.py`` itself whenever both exist (today's
    ``continuation.explore`` was the function, so the module was out of reach)."""
    pkg = importlib.import_module(package)
    for info in pkgutil.iter_modules(pkg.__path__):
        mod = importlib.import_module(f"{package}.{info.name}")
        value = getattr(pkg, info.name)
        assert isinstance(value, types.ModuleType) and value is mod, (package, info.name, value)


def test_explore_is_the_function_and_exploration_the_module():
    from flexkin.continuation import exploration, exploration_singular
    assert callable(continuation.explore) and continuation.explore is exploration.explore
    assert continuation.explore_singular is exploration_singular.explore_singular
    assert flexkin.explore is continuation.explore


def _imports(path: pathlib.Path) -> set[str]:
    """Modules of ``flexkin.continuation`` that ``path`` imports (at any depth)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level == 1:
            if node.module:
                out.add(node.module.split(".")[0])
            else:
                out.update(a.name for a in node.names)
    return out


def test_branch_does_not_import_the_continuer():
    """``branch.py`` takes ``_Workspace`` from ``_workspace.py``, not back from ``anm.py``
    (which imports ``branch.py``); ``_workspace.py`` imports neither (only the sparse
    workspace, ``_sparse.py``, which imports neither either)."""
    root = pathlib.Path(continuation.__file__).parent
    assert "anm" not in _imports(root / "branch.py")
    assert _imports(root / "_workspace.py") <= {"_kernels", "problem", "_sparse"}
    assert _imports(root / "_sparse.py") <= {"_kernels", "_workspace", "errors"}
    assert "branch" in _imports(root / "anm.py")
