"""One distribution, one import namespace: flexkin.* and nothing generic at the top level."""

from __future__ import annotations

import json
import pickle
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

import flexkin
from flexkin import errors

ROOT = Path(__file__).resolve().parents[1]


def test_import_flexkin_exposes_the_main_entry_points():
    import flexkin.continuation as continuation
    import flexkin.models as models
    for name in ("Problem", "continue_branch", "explore", "Diagram", "Branch", "solve"):
        assert getattr(flexkin, name) is getattr(continuation, name)
    for name in ("ThreeUS", "vertical", "circle", "radial", "Mechanism", "Path"):
        assert getattr(flexkin, name) is getattr(models, name)
    assert isinstance(flexkin.__version__, str)
    assert set(flexkin.__all__) <= set(dir(flexkin))
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        flexkin.nope  # noqa: B018


def test_import_flexkin_is_lazy():
    """``import flexkin`` loads neither the engine nor numba (the CLI starts fast)."""
    code = ("import sys, flexkin; "
            "print(any(m.startswith(('flexkin.continuation', 'numba')) for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_error_hierarchy():
    assert issubclass(errors.InputError, ValueError)
    assert issubclass(errors.InputTypeError, TypeError)
    for cls in (errors.ConvergenceError, errors.SingularJacobianError, errors.TaylorDomainError,
                errors.CorankError):
        assert issubclass(cls, errors.NumericalError)
        assert not issubclass(cls, ValueError)
    for cls in (errors.InputError, errors.InputTypeError, errors.NumericalError):
        assert issubclass(cls, errors.FlexkinError)
    from flexkin.continuation import ConvergenceError, TaylorDomainError
    assert ConvergenceError is errors.ConvergenceError and TaylorDomainError is errors.TaylorDomainError
    e = errors.ConvergenceError("here", 1e-3, 5, 1e-4)
    assert str(pickle.loads(pickle.dumps(e))) == str(e)


def test_bad_input_is_an_input_error():
    from flexkin.continuation import ANMOptions
    with pytest.raises(errors.InputError, match="order"):
        ANMOptions(order=1)
    with pytest.raises(errors.InputError, match="R"):
        flexkin.ThreeUS(R=-1.0)


def _installed_files():
    """Paths of the installed distribution's files, or None for an editable install."""
    from importlib import metadata
    # skip a flexkin.egg-info left in the source tree by a build (the cwd is on sys.path)
    dists = [d for d in metadata.distributions(name="flexkin")
             if ROOT not in Path(str(d.locate_file(""))).resolve().parents
             and Path(str(d.locate_file(""))).resolve() != ROOT]
    if not dists:
        return None
    dist = dists[0]
    direct = json.loads(dist.read_text("direct_url.json") or "{}")
    if direct.get("dir_info", {}).get("editable"):
        return None
    return [str(p) for p in dist.files or []]


def _wheel_files(tmp_path):
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp_path),
                    str(ROOT)], check=True, capture_output=True)
    wheel, = tmp_path.glob("flexkin-*.whl")
    with zipfile.ZipFile(wheel) as z:
        return z.namelist()


def test_distribution_installs_nothing_generic_at_the_top_level(tmp_path):
    """The installed files (or, for an editable install, a freshly built wheel's) all sit
    under flexkin/ (plus the metadata and the console script)."""
    names = _installed_files()
    if names is None:
        names = _wheel_files(tmp_path)
    names = [n for n in names if not n.startswith("..")]  # console script outside site-packages
    top = {n.split("/")[0] for n in names}
    assert {t for t in top if not t.endswith(".dist-info") and t != "__pycache__"} == {"flexkin"}
    for pkg in ("continuation", "models", "design", "studies"):
        assert f"flexkin/{pkg}/__init__.py" in names
    assert "flexkin/__init__.py" in names and "flexkin/errors.py" in names
    assert not any(n.startswith(("flexkin/tests/", "flexkin/bench/")) for n in names)
