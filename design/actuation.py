"""Actuation choices: which joints of a mechanism are driven.

A mechanism with ``n`` joints ``u`` and ``m = len(output_names)`` output
coordinates ``X`` (its degrees of freedom along a path) is driven by ``m``
actuated joints ``a``; the other ``n - m`` are passive, ``p``. A mechanism
declares its actuation structure with the class attribute
``actuation_groups`` (see :class:`models.Mechanism`): a choice drives exactly
one joint of each group. The 3-US has one group per leg, ``(t1i, t2i)``, so
``2^3 = 8`` choices, from "all first joints" ``(t11, t12, t13)`` to "all
second joints" ``(t21, t22, t23)``. Without a declaration, any ``m`` of the
``n`` joints form a choice.

The four-bar (:class:`models.FourBar`) declares ``(("t4",),)``: the rocker
drives and the crank is the output; driving the crank needs no choice, the
crank angle being the path parameter ``lam`` itself.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

from ..errors import InputError, InputTypeError

__all__ = ["Actuation", "actuation_choices", "actuation_groups", "make_actuation"]


@dataclass(frozen=True)
class Actuation:
    """One actuation choice of a mechanism.

    Attributes
    ----------
    joints : tuple of str
        The driven joints, one per group in the order of the groups (in the
        order of ``joint_names`` when the mechanism declares no groups).
    actuated : tuple of int
        Their indices in the state ``u``.
    passive : tuple of int
        Indices of the other joints, increasing.
    """

    joints: tuple
    actuated: tuple
    passive: tuple

    @property
    def label(self) -> str:
        """The driven joints, comma-separated: ``"t11,t12,t13"``."""
        return ",".join(self.joints)

    def __str__(self) -> str:
        return self.label


def _check_mechanism(mechanism):
    names = getattr(mechanism, "joint_names", None)
    outs = getattr(mechanism, "output_names", None)
    if not names or outs is None:
        raise InputTypeError(f"`mechanism` must be a models.Mechanism, got "
                             f"{type(mechanism).__name__}")
    return tuple(names), len(outs)


def actuation_groups(mechanism) -> tuple | None:
    """The mechanism's declared groups of drivable joints, checked.

    Returns
    -------
    tuple of tuple of str, or None
        ``None`` when the mechanism declares none (any ``m`` joints may be driven).

    Raises
    ------
    InputError
        If the declaration names unknown joints, repeats one, or does not have
        ``m = len(output_names)`` groups.
    """
    names, m = _check_mechanism(mechanism)
    groups = getattr(mechanism, "actuation_groups", None)
    if groups is None:
        return None
    groups = tuple(tuple(g) for g in groups)
    cls = type(mechanism).__name__
    flat = [j for g in groups for j in g]
    bad = [j for j in flat if j not in names]
    if bad or len(set(flat)) != len(flat) or len(groups) != m or any(not g for g in groups):
        raise InputError(f"{cls}.actuation_groups must be {m} non-empty groups of distinct "
                         f"joints among {', '.join(names)}, got {groups!r}")
    return groups


def make_actuation(mechanism, joints) -> Actuation:
    """The actuation choice driving ``joints``.

    Parameters
    ----------
    mechanism : models.Mechanism
    joints : str or sequence of str
        Joint names, as a sequence or one comma-separated string
        (``"t11,t22,t13"``).

    Returns
    -------
    Actuation

    Raises
    ------
    InputError
        For an unknown joint name (the message lists the joints), a repeated
        joint, a number of joints other than ``m = len(output_names)``, or, when
        the mechanism declares ``actuation_groups``, not one joint of each group.
    """
    names, m = _check_mechanism(mechanism)
    cls = type(mechanism).__name__
    if isinstance(joints, str):
        given = tuple(j.strip() for j in joints.split(",") if j.strip())
    else:
        try:
            given = tuple(joints)
        except TypeError:
            raise InputTypeError(f"`actuation` must be joint names (a sequence or a "
                                 f"comma-separated string), got {joints!r}") from None
        if not all(isinstance(j, str) for j in given):
            raise InputTypeError(f"`actuation` must be joint names (strings), got {joints!r}")
    unknown = [j for j in given if j not in names]
    if unknown:
        raise InputError(f"unknown joint {unknown[0]!r} in `actuation` {joints!r}: the joints "
                         f"of {cls} are {', '.join(names)}")
    if len(set(given)) != len(given):
        raise InputError(f"`actuation` {joints!r} names a joint twice")
    if len(given) != m:
        raise InputError(f"`actuation` must name m = {m} joints ({cls} has {m} degrees of "
                         f"freedom along a path), got {len(given)}: {joints!r}")
    groups = actuation_groups(mechanism)
    if groups is not None:
        ordered = []
        for g in groups:
            inside = [j for j in given if j in g]
            if len(inside) != 1:
                raise InputError(f"`actuation` {joints!r} must drive exactly one joint of each "
                                 f"group of {cls}: {' | '.join(','.join(x) for x in groups)}")
            ordered.append(inside[0])
        given = tuple(ordered)
    else:
        given = tuple(j for j in names if j in given)
    act = tuple(names.index(j) for j in given)
    pas = tuple(i for i in range(len(names)) if i not in act)
    return Actuation(given, act, pas)


def actuation_choices(mechanism, choice="all") -> list[Actuation]:
    """Actuation choices of a mechanism.

    Parameters
    ----------
    mechanism : models.Mechanism
    choice : str or sequence
        ``"all"``: every choice (the product of the groups, in group order;
        for the 3-US the 8 choices from ``t11,t12,t13`` to ``t21,t22,t23``);
        ``"first"``, ``"second"``, ...: the k-th joint of every group;
        ``"t11,t22,t13"``: that choice; a sequence of such strings (keywords
        included) or of sequences of names: those choices, each once.

    Returns
    -------
    list of Actuation

    Raises
    ------
    InputError
        As :func:`make_actuation`; for ``"first"``/``"second"`` on a mechanism
        without groups or with a group too small.

    Examples
    --------
    >>> from flexkin.models import ThreeUS
    >>> [a.label for a in actuation_choices(ThreeUS())][:2]
    ['t11,t12,t13', 't11,t12,t23']
    >>> actuation_choices(ThreeUS(), "second")[0].label
    't21,t22,t23'
    """
    names, m = _check_mechanism(mechanism)
    groups = actuation_groups(mechanism)
    ordinals = ("first", "second", "third", "fourth")
    if isinstance(choice, str) and choice.strip() == "all":
        combos = itertools.product(*groups) if groups is not None else \
            itertools.combinations(names, m)
        return [make_actuation(mechanism, c) for c in combos]
    if isinstance(choice, str) and choice.strip() in ordinals:
        k = ordinals.index(choice.strip())
        if groups is None or any(len(g) <= k for g in groups):
            raise InputError(f"`actuation` {choice!r} needs every actuation group of "
                             f"{type(mechanism).__name__} to have more than {k} joints; "
                             f"groups: {groups!r}")
        return [make_actuation(mechanism, [g[k] for g in groups])]
    if isinstance(choice, str):
        return [make_actuation(mechanism, choice)]
    if isinstance(choice, Actuation):
        return [make_actuation(mechanism, choice.joints)]
    try:
        items = list(choice)
    except TypeError:
        raise InputTypeError(f"`actuation` must be 'all', 'first', 'second', joint names or a "
                             f"list of choices, got {choice!r}") from None
    if not items:
        raise InputError("`actuation` must name at least one choice, got an empty list")
    if all(isinstance(j, str) and "," not in j for j in items) and len(items) == m \
            and all(j in names for j in items):
        return [make_actuation(mechanism, items)]  # one choice given as a list of names
    out: list[Actuation] = []
    for c in items:
        if isinstance(c, (str, Actuation)):
            more = actuation_choices(mechanism, c)
        else:
            more = [make_actuation(mechanism, c)]
        out += [a for a in more if a not in out]
    return out
