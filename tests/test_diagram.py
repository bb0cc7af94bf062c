"""continuation.diagram.Diagram: lossless JSON round trip, merge, queries.

On the explored diagram of the 3-US along the vertical path (the seed paper's
Fig. 3a: 17 branches, 2 multiple bifurcation points at z = 0, 16 folds at z = +-L).
"""

import json

import numpy as np
import pytest

from flexkin.continuation.diagram import Diagram
from flexkin.continuation import explore
from flexkin.models import ThreeUS, screw_motion_branches, screw_motion_state, vertical

R, ALPHA = 10.0, np.pi / 2


@pytest.fixture(scope="module")
def problem():
    return ThreeUS(R, ALPHA).problem(vertical(0.0, 0.0))


@pytest.fixture(scope="module")
def diagram(problem):
    u0 = screw_motion_state(*screw_motion_branches(5.0, R, ALPHA)["plus_zero"])
    return explore(problem, u0, 5.0, lam_range=(-20.0, 20.0))


@pytest.fixture(scope="module")
def loaded(diagram, problem, tmp_path_factory):
    path = tmp_path_factory.mktemp("diagram") / "diagram.json"
    diagram.save(path)
    return Diagram.load(path, problem=problem), Diagram.load(path), path


def _same_point(p, q):
    assert (p.id, p.kind, p.kernel_dim) == (q.id, q.kind, q.kernel_dim)
    assert np.array_equal(p.U, q.U)
    assert len(p.rays) == len(q.rays) and all(np.array_equal(a, b) for a, b in zip(p.rays, q.rays))
    assert p.explored == q.explored and p.branches == q.branches


def test_the_fixture_is_the_paper_diagram(diagram):
    assert len(diagram.branches) == 17
    assert [p.kind for p in diagram.bifurcation_points] == ["multiple bifurcation"] * 2
    assert len(diagram.folds) == 16
    L = 2 * R * np.sin(ALPHA / 2)
    assert sorted(round(f.lam / L, 9) for f in diagram.folds) == [-1.0] * 8 + [1.0] * 8


def test_save_load_round_trip_is_lossless(diagram, loaded):
    for dg2 in loaded[:2]:  # with and without the problem attached
        assert dg2.names == diagram.names
        assert np.array_equal(dg2.periods, diagram.periods)
        assert len(dg2.points) == len(diagram.points)
        for p, q in zip(diagram.points, dg2.points):
            _same_point(p, q)
        assert len(dg2.branches) == len(diagram.branches)
        for b, c in zip(diagram.branches, dg2.branches):
            assert (b.id, b.start, b.end, b.kind, b.columns) == (c.id, c.start, c.end, c.kind,
                                                                 c.columns)
            assert len(b.branch.segments) == len(c.branch.segments)
            for s1, s2 in zip(b.branch.segments, c.branch.segments):
                assert np.array_equal(s1.coeffs, s2.coeffs)  # bit for bit
                assert (s1.a_max, s1.s0) == (s2.a_max, s2.s0)
                assert (s1.end is None) == (s2.end is None)
                if s1.end is not None:
                    assert np.array_equal(s1.end, s2.end)
            assert b.branch.length == c.branch.length
            assert b.branch.termination is c.branch.termination
            s = np.linspace(0.0, b.branch.length, 257)
            assert np.array_equal(b.states(s), c.states(s))  # evaluation identical
            assert [f.s for f in b.branch.folds] == [f.s for f in c.branch.folds]
        assert dg2.counters.as_dict() == diagram.counters.as_dict()


def test_saved_file_is_json_with_format_tag(loaded):
    d = json.loads(loaded[2].read_text(encoding="utf-8"))
    assert d["format"] == "flexkin-diagram" and d["version"] == 2
    assert d["names"] == ["t11", "t21", "t12", "t22", "t13", "t23", "z"]
    assert len(d["branches"]) == 17 and len(d["points"]) == 19


def test_load_rejects_other_files(tmp_path):
    f = tmp_path / "x.json"
    f.write_text(json.dumps({"format": "something-else"}), encoding="utf-8")
    with pytest.raises(ValueError, match="not a flexkin diagram"):
        Diagram.load(f)


def test_merge_with_itself_adds_nothing(diagram):
    m = diagram.merge(diagram)
    assert len(m.points) == len(diagram.points)
    assert len(m.branches) == len(diagram.branches)
    for p, q in zip(diagram.points, m.points):
        assert p.kind == q.kind and np.array_equal(p.U, q.U) and p.branches == q.branches


def _sub_diagram(dg, keep):
    """The diagram with only the branches ``keep`` (renumbered), and all its points."""
    d = dg.to_dict()
    new_id = {old: k for k, old in enumerate(keep)}
    d["branches"] = [dict(d["branches"][old], id=new_id[old]) for old in keep]
    for p in d["points"]:
        p["branches"] = [new_id[b] for b in p["branches"] if b in new_id]
        p["explored"] = [new_id.get(e) if e is not None and e >= 0 else e for e in p["explored"]]
    return Diagram.from_dict(d, dg.problem)


def test_merge_of_two_halves_is_the_union(diagram):
    first, second = list(range(0, 9)), list(range(9, 17))
    a, b = _sub_diagram(diagram, first), _sub_diagram(diagram, second)
    assert len(a.branches) == 9 and len(b.branches) == 8
    m = a.merge(b)
    assert len(m.points) == len(diagram.points)  # the shared points are identified
    assert len(m.branches) == len(diagram.branches)
    # every original branch is in the union, with the same coefficients and end points
    for orig in diagram.branches:
        match = [c for c in m.branches
                 if len(c.branch.segments) == len(orig.branch.segments)
                 and all(np.array_equal(s1.coeffs, s2.coeffs)
                         for s1, s2 in zip(c.branch.segments, orig.branch.segments))]
        assert len(match) == 1
        c = match[0]
        for pid_o, pid_m in ((orig.start, c.start), (orig.end, c.end)):
            assert np.array_equal(diagram.points[pid_o].U, m.points[pid_m].U)
            assert c.id in m.points[pid_m].branches
    # folds carry their branch after the merge, as in the original
    for p in diagram.folds:
        q = m.find_point(p.U, kinds=["fold"])
        assert q is not None and len(q.branches) == len(p.branches) == 1
    # merging the halves the other way round gives the same union
    m2 = b.merge(a)
    assert (len(m2.points), len(m2.branches)) == (len(m.points), len(m.branches))


def test_merge_rejects_other_unknowns(diagram):
    other = Diagram(("x", "lam"))
    with pytest.raises(ValueError, match="different unknowns"):
        diagram.merge(other)


def test_branches_through(diagram):
    for bp in diagram.bifurcation_points:
        through = diagram.branches_through(bp.id)
        # 16 rays, 16 branches leave or arrive (one of them from the start point)
        assert len(through) == 16
        for b in through:
            assert bp.id in (b.start, b.end)
            end = b.states(0.0) if b.start == bp.id else b.states(b.branch.length)
            assert np.max(np.abs(diagram.wrap(end - bp.U))) < 1e-8
    for f in diagram.folds:
        (b,) = diagram.branches_through(f.id)
        # the fold lies on its branch, where lam is extremal
        s, U = b.sample(4001)
        assert np.min(np.max(np.abs(diagram.wrap(U - f.U)), axis=1)) < 1e-2
        assert abs(f.lam) >= np.max(np.abs(U[:, -1])) - 1e-9
    start = diagram.points_of_kind("start")[0]
    assert sorted(b.id for b in diagram.branches_through(start.id)) == [0, 1]


def test_points_of_kind(diagram):
    kinds = [p.kind for p in diagram.points]
    assert len(diagram.points_of_kind("start")) == 1
    assert len(diagram.points_of_kind("fold")) == kinds.count("fold") == 16
    assert diagram.points_of_kind("bifurcation") == diagram.bifurcation_points
    assert len(diagram.points_of_kind("multiple bifurcation")) == 2
    assert diagram.points_of_kind("simple bifurcation") == []
    assert len(diagram.points_of_kind("fold", "start")) == 17
    assert diagram.points_of_kind("no such kind") == []


def test_frames(diagram):
    pts = diagram.to_frame()
    assert len(pts) == 19 and list(pts.columns[-7:]) == list(diagram.names)
    df = diagram.samples_frame(50)
    assert len(df) == 17 * 50 and set(df["branch"]) == set(range(17))
    b = diagram.branches[5]
    s, U = b.sample(50)
    rows = df[df["branch"] == 5]
    assert np.array_equal(rows["s"].to_numpy(), s)
    assert np.array_equal(rows[list(diagram.names)].to_numpy(), U)
