"""continuation.diagram: the file format is checked on load, the explored state survives.

On the pitchfork ``u (lam - u^2) = 0`` explored from ``(u, lam) = (0, -1)``: a start
point, one simple bifurcation at the origin with 4 rays, 4 branches.
"""

import copy
import json

import numpy as np
import pytest

from flexkin.continuation import Problem
from flexkin.continuation.diagram import Diagram, DiagramFormatError, DiagramPoint
from flexkin.continuation import explore
from flexkin.errors import InputError


@pytest.fixture(scope="module")
def problem():
    return Problem(lambda u, lam: [u[0] * (lam - u[0] ** 2)], 1)


@pytest.fixture(scope="module")
def diagram(problem):
    dg = explore(problem, [0.0], -1.0, lam_range=(-1.0, 1.0))
    assert len(dg.branches) == 4 and len(dg.bifurcation_points) == 1
    assert len(dg.bifurcation_points[0].rays) == 4
    return dg


@pytest.fixture(scope="module")
def saved(diagram):
    return json.loads(json.dumps(diagram.to_dict()))


def _load(tmp_path, d=None, text=None):
    f = tmp_path / "broken.json"
    f.write_text(json.dumps(d) if text is None else text, encoding="utf-8")
    return f, lambda: Diagram.load(f)


def _expect(tmp_path, d, where, fragment):
    """Loading ``d`` raises a flexkin InputError naming the file, the field and the defect."""
    f, load = _load(tmp_path, d)
    with pytest.raises(InputError) as exc:
        load()
    msg = str(exc.value)
    assert str(f) in msg, msg
    assert where in msg, msg
    assert fragment in msg, msg
    assert isinstance(exc.value, DiagramFormatError)
    assert exc.value.where == where


# --- the format -----------------------------------------------------------------------------
def test_saved_file_is_strict_json_with_a_version(diagram, tmp_path):
    f = tmp_path / "d.json"
    diagram.save(f)

    def no_constant(name):
        raise AssertionError(f"non-standard JSON constant {name} in the file")

    d = json.loads(f.read_text(encoding="utf-8"), parse_constant=no_constant)
    assert d["format"] == "flexkin-diagram" and d["version"] == 2
    # the unbounded option of the first branch is written as a string, not as Infinity
    dg = explore(diagram.problem, [0.0], -1.0, lam_range=(-1.0, np.inf), max_branches=1)
    dg.save(f)
    d = json.loads(f.read_text(encoding="utf-8"), parse_constant=no_constant)
    assert d["branches"][0]["options"]["lam_range"] == [-1.0, "inf"]
    back = Diagram.load(f)
    assert back.branches[0].branch.options.lam_range == (-1.0, np.inf)


def test_version_1_files_are_read(saved, tmp_path):
    d = copy.deepcopy(saved)
    d["format"] = "flexkin-diagram/1"
    del d["version"]
    f, load = _load(tmp_path, d)
    dg = load()
    assert len(dg.branches) == 4 and len(dg.points) == 2


def test_round_trip_keeps_the_explored_state_of_every_ray(diagram, tmp_path):
    """Unexplored (None), failed (-1) and followed rays, also as numpy integers."""
    dg = Diagram.from_dict(diagram.to_dict(), diagram.problem)
    bp = dg.bifurcation_points[0]
    bp.explored = [np.int64(1), -1, None, 3]
    f = tmp_path / "d.json"
    dg.save(f)
    back = Diagram.load(f)
    assert back.points[bp.id].explored == [1, -1, None, 3]
    assert [type(e) for e in back.points[bp.id].explored] == [int, int, type(None), int]
    assert diagram.bifurcation_points[0].explored != bp.explored  # the copy is independent


@pytest.mark.parametrize("cut", [0.5, 0.99])
def test_truncated_json(saved, tmp_path, cut):
    text = json.dumps(saved)
    f, load = _load(tmp_path, text=text[:int(cut * len(text))])
    with pytest.raises(InputError, match="truncated JSON") as exc:
        load()
    assert str(f) in str(exc.value)


def test_not_json(tmp_path):
    f, load = _load(tmp_path, text="flexkin diagram, honestly")
    with pytest.raises(InputError, match="not valid JSON") as exc:
        load()
    assert str(f) in str(exc.value)


@pytest.mark.parametrize("path, key, where", [
    ((), "points", ""),
    ((), "version", ""),
    (("points", 1), "rays", "points[1]"),
    (("branches", 2), "segments", "branches[2]"),
    (("branches", 2, "segments", 0), "coeffs", "branches[2].segments[0]"),
    (("branches", 0), "termination", "branches[0]"),
])
def test_missing_keys(saved, tmp_path, path, key, where):
    d = copy.deepcopy(saved)
    node = d
    for p in path:
        node = node[p]
    del node[key]
    f, load = _load(tmp_path, d)
    with pytest.raises(InputError, match=f"missing key '{key}'") as exc:
        load()
    assert str(f) in str(exc.value) and exc.value.where == where


def test_unknown_termination(saved, tmp_path):
    d = copy.deepcopy(saved)
    d["branches"][1]["termination"] = "EXPLODED"
    _expect(tmp_path, d, "branches[1].termination", "unknown termination 'EXPLODED'")


@pytest.mark.parametrize("change, fragment", [
    (lambda c: [row[:1] for row in c], "must have shape (K + 1, 2)"),  # a column lost
    (lambda c: c[:1], "must have shape (K + 1, 2)"),  # no tangent
    (lambda c: [c[0], c[1][:1]] + c[2:], "rectangular 2-D array"),  # ragged
    (lambda c: [v for row in c for v in row], "rectangular 2-D array"),  # flattened
    (lambda c: [[str(v) for v in row] for row in c], "must contain only numbers"),
])
def test_wrong_coefficient_shapes(saved, tmp_path, change, fragment):
    d = copy.deepcopy(saved)
    seg = d["branches"][1]["segments"][3]
    seg["coeffs"] = change(seg["coeffs"])
    _expect(tmp_path, d, "branches[1].segments[3].coeffs", fragment)


@pytest.mark.parametrize("field, where", [
    ("coeffs", "branches[2].segments[1].coeffs"),
    ("U", "points[1].U"),
    ("rays", "points[1].rays[2]"),
    ("end", "branches[2].segments[1].end"),
])
@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_non_finite_numbers(saved, tmp_path, field, where, bad):
    d = copy.deepcopy(saved)
    if field == "coeffs":
        d["branches"][2]["segments"][1]["coeffs"][2][0] = bad
    elif field == "U":
        d["points"][1]["U"][0] = bad
    elif field == "rays":
        d["points"][1]["rays"][2][1] = bad
    else:
        d["branches"][2]["segments"][1]["end"][0] = bad
    # json writes the NaN / Infinity literals Python's reader accepts
    _expect(tmp_path, d, where, "must be finite")


@pytest.mark.parametrize("edit, where, fragment", [
    (lambda d: d["branches"][1].update(end=7), "branches[1].end", "dangling point id 7"),
    (lambda d: d["branches"][0].update(start=-1), "branches[0].start", "dangling point id -1"),
    (lambda d: d["points"][1]["explored"].__setitem__(0, 9), "points[1].explored[0]",
     "dangling branch id 9"),
    (lambda d: d["points"][1]["branches"].append(4), "points[1].branches[4]",
     "dangling branch id 4"),
])
def test_dangling_ids(saved, tmp_path, edit, where, fragment):
    d = copy.deepcopy(saved)
    edit(d)
    _expect(tmp_path, d, where, fragment)


@pytest.mark.parametrize("version, fragment", [
    (3, "version 3 is not supported (written by a newer flexkin?)"),
    (0, "version 0 is not supported"),
    ("2", "must be an integer"),
])
def test_wrong_version(saved, tmp_path, version, fragment):
    d = copy.deepcopy(saved)
    d["version"] = version
    _expect(tmp_path, d, "version", fragment)


@pytest.mark.parametrize("edit, where, fragment", [
    (lambda d: d.update(format="something-else"), "format", "not a flexkin diagram"),
    (lambda d: d["periods"].append(0.0), "periods", "must have 2 entries"),
    (lambda d: d["points"][1].update(id=5), "points[1].id", "must be 1"),
    (lambda d: d["points"][1]["explored"].pop(), "points[1].explored", "one entry per ray"),
    (lambda d: d["branches"][3].update(segments=[]), "branches[3].segments",
     "at least one segment"),
    (lambda d: d["branches"][3]["segments"][0].update(a_max=-0.1),
     "branches[3].segments[0].a_max", "must be > 0"),
    (lambda d: d["branches"][3].update(columns=[0, 5]), "branches[3].columns[1]", "must be < 2"),
    (lambda d: d["branches"][3]["options"].update(order=1), "branches[3].options",
     "`order` must be an integer"),
    (lambda d: d["branches"][3]["counters"].update(steps=-3), "branches[3].counters.steps",
     "must be >= 0"),
])
def test_other_defects(saved, tmp_path, edit, where, fragment):
    d = copy.deepcopy(saved)
    edit(d)
    _expect(tmp_path, d, where, fragment)


def test_unknown_keys_are_ignored(saved, tmp_path, diagram):
    """A later version may add fields: a reader ignores what it does not know."""
    d = copy.deepcopy(saved)
    d["branches"][0]["colour"] = "red"
    d["points"][0]["classification"] = {"extended": "regular"}
    d["branches"][0]["counters"]["new_counter"] = 3
    d["branches"][0]["options"]["new_option"] = 1.0
    f, load = _load(tmp_path, d)
    dg = load()
    s = np.linspace(0.0, diagram.branches[0].branch.length, 33)
    assert np.array_equal(dg.branches[0].states(s), diagram.branches[0].states(s))


def test_problem_with_other_unknowns_is_rejected(saved, tmp_path):
    f, _ = _load(tmp_path, saved)
    other = Problem(lambda u, mu: [u[0] - mu], 1, lam_name="mu")
    with pytest.raises(InputError, match="unknowns"):
        Diagram.load(f, problem=other)


def test_point_from_dict_round_trip():
    p = DiagramPoint(3, "fold", np.array([1.0, 2.0]), 1, [np.array([0.6, 0.8])], [None], [2],
                     {"d2lam": -1.5})
    q = DiagramPoint.from_dict(json.loads(json.dumps(p.to_dict())))
    assert (q.id, q.kind, q.kernel_dim, q.explored, q.branches, q.info) == \
        (3, "fold", 1, [None], [2], {"d2lam": -1.5})
    assert np.array_equal(q.U, p.U) and np.array_equal(q.rays[0], p.rays[0])


# --- merge keeps the explored state ------------------------------------------------------------
def _sub(dg, keep):
    """``dg`` with only the branches ``keep`` (renumbered); rays followed by a dropped
    branch become unexplored."""
    d = dg.to_dict()
    new_id = {old: k for k, old in enumerate(keep)}
    d["branches"] = [dict(d["branches"][old], id=new_id[old]) for old in keep]
    for p in d["points"]:
        p["branches"] = [new_id[b] for b in p["branches"] if b in new_id]
        p["explored"] = [new_id.get(e) if e is not None and e >= 0 else e for e in p["explored"]]
    return Diagram.from_dict(d, dg.problem)


def _same_branch(a, b):
    return len(a.branch.segments) == len(b.branch.segments) and all(
        np.array_equal(s1.coeffs, s2.coeffs) for s1, s2 in zip(a.branch.segments, b.branch.segments))


def _explored_by_ray(dg, orig):
    """For each point and ray of ``orig``: the branch of ``orig`` that ``dg`` says
    follows it (matched by its coefficients), -1 or None."""
    out = {}
    for p in orig.points:
        q = dg.find_point(p.U, kinds=[p.kind])
        assert q is not None
        for r, e in zip(p.rays, p.explored):
            (j,) = [k for k, v in enumerate(q.rays) if float(np.dot(r, v)) > 1 - 1e-12]
            f = q.explored[j]
            if f is not None and f >= 0:
                (f,) = [b.id for b in orig.branches if _same_branch(b, dg.branches[f])]
            out[(p.id, j)] = f
    return out


def test_merge_keeps_the_explored_state_of_the_rays(diagram):
    bp = diagram.bifurcation_points[0]
    assert all(e is not None and e >= 0 for e in bp.explored)
    a, b = _sub(diagram, [0, 1]), _sub(diagram, [2, 3])
    assert sum(e is None for e in a.points[bp.id].explored) == 2
    expected = {(bp.id, j): e for j, e in enumerate(bp.explored)}
    for m in (a.merge(b), b.merge(a)):
        assert len(m.branches) == 4 and len(m.points) == 2
        assert _explored_by_ray(m, diagram) == expected
        # and a JSON round trip of the merged diagram keeps it
        back = Diagram.from_dict(json.loads(json.dumps(m.to_dict())))
        assert [p.explored for p in back.points] == [p.explored for p in m.points]


def test_merge_prefers_a_followed_ray_over_a_failed_one(diagram):
    a, b = _sub(diagram, [0, 1, 2, 3]), _sub(diagram, [0, 1, 2, 3])
    bp = diagram.bifurcation_points[0].id
    a.points[bp].explored[2] = -1
    b.points[bp].explored[3] = -1
    m = a.merge(b)
    assert m.points[bp].explored == diagram.points[bp].explored
    c = _sub(diagram, [0, 1, 2, 3])
    c.points[bp].explored[2] = -1
    d = _sub(diagram, [0, 1, 2, 3])
    d.points[bp].explored[2] = None
    assert c.merge(d).points[bp].explored[2] == -1  # failed says more than unexplored


def test_merge_adds_the_rays_of_a_new_point_with_their_state(diagram, problem):
    """A point only ``other`` has comes with its rays explored as in ``other``."""
    empty = Diagram(diagram.names, problem)
    m = empty.merge(diagram)
    assert _explored_by_ray(m, diagram) == {
        (p.id, j): e for p in diagram.points for j, e in enumerate(p.explored)}


def test_lam_period(diagram):
    assert diagram.lam_period is None
    assert Diagram(("t", "phi"), periods=[2 * np.pi, 2 * np.pi]).lam_period == 2 * np.pi
    assert Diagram(("t", "phi"), periods=[2 * np.pi, 0.0]).lam_period is None
