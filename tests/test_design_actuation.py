"""Actuation choices: enumeration and validation."""

import itertools

import pytest

from flexkin.design.actuation import (Actuation, actuation_choices, actuation_groups,
                                      make_actuation)
from flexkin.errors import InputError, InputTypeError
from flexkin.models import FourBar, Mechanism, ThreeUS


def test_three_us_has_eight_choices_one_joint_per_leg():
    m = ThreeUS()
    choices = actuation_choices(m)
    assert len(choices) == 8
    labels = [c.label for c in choices]
    assert len(set(labels)) == 8
    assert labels[0] == "t11,t12,t13" and labels[-1] == "t21,t22,t23"
    expected = {",".join(c) for c in itertools.product(("t11", "t21"), ("t12", "t22"),
                                                        ("t13", "t23"))}
    assert set(labels) == expected
    for c in choices:
        assert len(c.actuated) == 3 and len(c.passive) == 3
        assert sorted(c.actuated + c.passive) == list(range(6))
        assert [m.joint_names[i] for i in c.actuated] == list(c.joints)
        # one joint per leg: leg i owns u[2i], u[2i+1]
        assert sorted(i // 2 for i in c.actuated) == [0, 1, 2]


def test_named_choices():
    m = ThreeUS()
    (first,) = actuation_choices(m, "first")
    assert first.joints == ("t11", "t12", "t13") and first.actuated == (0, 2, 4)
    (second,) = actuation_choices(m, "second")
    assert second.joints == ("t21", "t22", "t23") and second.passive == (0, 2, 4)
    (mixed,) = actuation_choices(m, "t22, t11,t13")  # any order, spaces allowed
    assert mixed.label == "t11,t22,t13" and mixed.actuated == (0, 3, 4)
    assert actuation_choices(m, ["t11", "t22", "t13"]) == [mixed]
    two = actuation_choices(m, ["t11,t12,t13", ("t21", "t22", "t23")])
    assert two == [first, second]
    assert make_actuation(m, ("t13", "t12", "t11")) == first
    assert str(first) == "t11,t12,t13" and isinstance(first, Actuation)


def test_four_bar_rocker_drives():
    m = FourBar()
    assert actuation_groups(m) == (("t4",),)
    (only,) = actuation_choices(m)
    assert only.joints == ("t4",) and only.actuated == (1,) and only.passive == (0,)
    with pytest.raises(InputError, match="one joint of each group"):
        make_actuation(m, "t3")


class _Free(Mechanism):
    """No declared groups: any m joints."""
    joint_names = ("p", "q", "r")
    output_names = ("x", "y")

    def constraints(self, u, X):
        return [u[0] - X[0], u[1] - X[1], u[2]]


def test_undeclared_groups_take_any_m_joints():
    choices = actuation_choices(_Free())
    assert [c.label for c in choices] == ["p,q", "p,r", "q,r"]
    assert make_actuation(_Free(), "r,p").label == "p,r"
    with pytest.raises(InputError, match="group"):
        actuation_choices(_Free(), "first")


@pytest.mark.parametrize("bad, match", [
    ("t11,t12,t99", "unknown joint 't99'.*t11, t21, t12"),
    ("t11,t12", "m = 3 joints.*got 2"),
    ("t11,t12,t13,t21", "m = 3 joints.*got 4"),
    ("t11,t21,t12", "one joint of each group"),
    ("t11,t11,t12", "twice"),
    ("x", "unknown joint 'x'"),
    ([], "at least one"),
    ("", "m = 3 joints.*got 0"),
])
def test_bad_choices(bad, match):
    with pytest.raises(InputError, match=match):
        actuation_choices(ThreeUS(), bad)


def test_bad_types():
    with pytest.raises(InputTypeError):
        actuation_choices(ThreeUS(), 3)
    with pytest.raises(InputTypeError):
        make_actuation(ThreeUS(), [1, 2, 3])
    with pytest.raises(InputTypeError):
        actuation_choices(object())


def test_bad_declaration():
    class Bad(_Free):
        actuation_groups = (("p",), ("zz",))
    with pytest.raises(InputError, match="actuation_groups"):
        actuation_choices(Bad())


def test_list_of_keywords_and_choices_without_repeats():
    m = ThreeUS()
    got = actuation_choices(m, ["first", "second", "t11,t12,t13", ("t21", "t12", "t13")])
    assert [a.label for a in got] == ["t11,t12,t13", "t21,t22,t23", "t21,t12,t13"]
    assert len(actuation_choices(m, ["all", "first"])) == 8
