"""The bifurcation detectors of the ANM continuer as separate objects: the options
select them, each sees the phases of every step through one small interface, and
a detector wrapped by another one leaves the branch unchanged."""

import numpy as np
import pytest

from flexkin.continuation import ANMContinuer, ANMOptions, Problem, Termination
from flexkin.continuation.detectors import (Detection, Detector, DipDetector, SeriesDetector,
                                            SignChangeDetector, StepContext)


def pitchfork():
    """``u lam - u^3 = 0``: the trivial branch ``u = 0`` meets ``lam = u^2`` at the origin."""
    return Problem(lambda u, lam: [u[0] * lam - u[0] ** 3], 1)


def run(bifurcations, wrap=None):
    opts = ANMOptions(lam_range=(-1.0, 1.0), bifurcations=bifurcations)
    cont = ANMContinuer(pitchfork(), [0.0], -1.0, options=opts)
    if wrap is not None:
        cont.detectors = [wrap(d) for d in cont.detectors]
    return cont, cont.run()


@pytest.mark.parametrize("mode", ["record", "stop"])
def test_options_select_the_detectors(mode):
    cont, _ = run(mode)
    kinds = [type(d) for d in cont.detectors]
    assert kinds == [SignChangeDetector, DipDetector, SeriesDetector]
    for d in cont.detectors:
        assert isinstance(d.name, str) and d.name and callable(d.observe)
    off, br = run("off")
    assert off.detectors == [] and br.bifurcations == []


class Spy:
    """A detector that records the phases it is shown and defers to the real one."""

    def __init__(self, inner, log):
        self.inner, self.log, self.name = inner, log, inner.name

    def observe(self, ctx: StepContext) -> Detection | None:
        assert isinstance(ctx, StepContext)
        self.log.append((self.name, ctx.phase))
        return self.inner.observe(ctx)


def test_every_step_is_observed_and_a_wrapper_changes_nothing():
    _, plain = run("record")
    log = []
    cont, spied = run("record", wrap=lambda d: Spy(d, log))
    assert isinstance(cont.detectors[0], Spy)
    # the trivial branch crosses the pitchfork at lam = 0 (a sign change of the determinant)
    assert plain.termination is spied.termination is Termination.LAM_RANGE
    assert [p.kind for p in spied.bifurcations] == [p.kind for p in plain.bifurcations]
    assert len(plain.bifurcations) == 1 and abs(plain.bifurcations[0].U[-1]) < 1e-10
    assert plain.bifurcations[0].info["detected_by"].startswith("determinant")
    assert len(spied.segments) == len(plain.segments)
    for a, b in zip(plain.segments, spied.segments):
        assert np.array_equal(a.coeffs, b.coeffs) and a.a_max == b.a_max
    n = len(plain.segments)
    for name in ("determinant sign", "determinant minimum", "series"):
        phases = [ph for nm, ph in log if nm == name]
        # every step: the determinant at its start, then its series; the last segment: its end
        assert phases.count("start") == n and phases.count("series") == n
        assert phases.count("end") == 1 and phases[-1] == "end"


def test_stop_mode_ends_the_branch_at_the_point():
    cont, br = run("stop")
    assert br.termination is Termination.BIFURCATION
    assert abs(br.segments[-1].end[-1]) < 1e-10 and len(br.bifurcations) == 1


def test_the_detectors_follow_the_protocol():
    cont, _ = run("record")
    for d in cont.detectors:
        observe: Detector = d  # (static check of the interface)
        assert observe.observe(StepContext("unknown phase")) is None
