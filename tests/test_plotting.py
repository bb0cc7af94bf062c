"""continuation.plotting.plot_branch: the plotted data are the branch samples."""

import io

import numpy as np
import pytest
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from flexkin.continuation import Problem, continue_branch
from flexkin.continuation.plotting import plot_branch


@pytest.fixture(scope="module")
def branch():
    # u0^2 + mu^2 = 1, u1 = u0 mu: a closed branch with folds at mu = -1 and mu = +1
    problem = Problem(lambda u, mu: [u[0] ** 2 + mu ** 2 - 1.0, u[1] - u[0] * mu], 2,
                      lam_name="mu", state_names=("a", "b"))
    b = continue_branch(problem, [1.0, 0.0], 0.0, lam_range=(-2.0, 2.0))
    assert sorted(round(f.lam, 10) for f in b.folds) == [-1.0, 1.0]
    return b


def test_one_line_per_component_with_the_sample_data(branch):
    ax = plot_branch(branch, samples=123)
    assert isinstance(ax, Axes)
    _, U = branch.sample(123)
    assert len(ax.lines) == 2
    for j, line in enumerate(ax.lines):
        np.testing.assert_allclose(line.get_xdata(), U[:, -1], rtol=0, atol=1e-15)
        np.testing.assert_allclose(line.get_ydata(), U[:, j], rtol=0, atol=1e-15)
    assert [line.get_label() for line in ax.lines] == ["a", "b"]
    assert ax.get_xlabel() == "mu"


def test_components_and_shift(branch):
    fig = Figure()
    ax0 = fig.add_subplot()
    ax = plot_branch(branch, ax=ax0, components=["b"], shift={"b": 2 * np.pi}, samples=50,
                     color="red", lw=3)
    assert ax is ax0
    _, U = branch.sample(50)
    (line,) = ax.lines
    np.testing.assert_allclose(line.get_ydata(), U[:, 1] + 2 * np.pi, rtol=0, atol=1e-14)
    assert line.get_label() == "b + 2π"
    assert line.get_color() == "red" and line.get_linewidth() == 3

    ax = plot_branch(branch, ax=Figure().add_subplot(), components=[1, 0], shift=[1.5, -np.pi],
                     samples=50)
    np.testing.assert_allclose(ax.lines[0].get_ydata(), U[:, 1] + 1.5, rtol=0, atol=1e-14)
    np.testing.assert_allclose(ax.lines[1].get_ydata(), U[:, 0] - np.pi, rtol=0, atol=1e-14)
    assert [ln.get_label() for ln in ax.lines] == ["b + 1.5", "a - π"]


def test_folds_are_marked_at_the_fold_points(branch):
    ax = plot_branch(branch, shift={"b": 10.0}, samples=50)
    (markers,) = ax.collections
    expected = np.array([[f.lam, f.U[0]] for f in branch.folds]
                        + [[f.lam, f.U[1] + 10.0] for f in branch.folds])
    got = np.asarray(markers.get_offsets())
    assert got.shape == expected.shape
    for p in expected:  # every fold appears on every curve
        assert np.min(np.linalg.norm(got - p, axis=1)) < 1e-12
    assert markers.get_label() == "fold"
    assert len(plot_branch(branch, mark_special=False, samples=20).collections) == 0


def test_renders_without_pyplot(branch):
    ax = plot_branch(branch, samples=30)
    buf = io.BytesIO()
    ax.figure.savefig(buf, format="png")
    assert buf.getvalue()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("kwargs, fragment", [
    ({"components": ["c"]}, "'c'"),
    ({"components": [2]}, "got 2"),
    ({"shift": [1.0]}, "got 1"),
    ({"samples": 1}, "got 1"),
])
def test_bad_arguments(branch, kwargs, fragment):
    with pytest.raises(ValueError, match=fragment):
        plot_branch(branch, **kwargs)


def test_both_axes_are_labelled(branch):
    ax = plot_branch(branch, samples=30)
    assert ax.get_xlabel() == "mu" and ax.get_ylabel() == "a, b"
    ax = plot_branch(branch, components=["b"], shift={"b": 1.0}, samples=30)
    assert ax.get_ylabel() == "b (shifted)"
    # labels set by the caller are kept
    ax0 = Figure().add_subplot()
    ax0.set_ylabel("mine")
    assert plot_branch(branch, ax=ax0, samples=30).get_ylabel() == "mine"


def test_angles_are_labelled_in_radians():
    p = Problem(lambda u, phi: [u[0] - np.sin(phi)], 1, lam_name="phi", state_names=("t",),
                periods=[2 * np.pi, 2 * np.pi])
    b = continue_branch(p, [0.0], 0.0, lam_range=(0.0, 1.0))
    ax = plot_branch(b, samples=20)
    assert ax.get_xlabel() == "phi (rad)" and ax.get_ylabel() == "t (rad)"
    fig = ax.figure
    assert fig.get_figwidth() <= 7.5
