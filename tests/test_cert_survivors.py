"""The survivors of the certificate modules' mutation run (data/mutation/), each killed by what it got wrong.

Kept apart from test_verify_terms.py (the term-by-term forgeries): these check the rest of the contract the
mutants found untested.
"""

import dataclasses

import numpy as np
import pytest

from petlab.certificates import certify
from petlab.certificates.verify import SplitLMI

H = 0.002


@pytest.fixture(scope="module")
def plain(two_agents):
    cert = certify(two_agents, "theorem2", sampling_period=H, sigma=0.3, eta=1.0, rate=0.3)
    assert cert.certified, cert.message
    return cert


def test_the_inequalities_handed_to_the_verifier_cannot_be_changed(plain):
    """What the re-check evaluates is fixed when it is built: an LMI's parts and a storage bound are frozen."""
    lmis = list(plain.problem.inequalities(plain))
    bounds = list(plain.problem.storage_bounds(plain))
    assert lmis and bounds
    with pytest.raises(dataclasses.FrozenInstanceError):
        lmis[0].core = lmis[0].core * 0
    with pytest.raises(dataclasses.FrozenInstanceError):
        bounds[0].storage = bounds[0].storage * 2


def test_a_split_lmi_names_its_worst_piece_with_the_eigenvalues_of_its_symmetric_parts():
    """A piece is bounded by the largest λ_max of the symmetric parts (X + Xᵀ)/2 of its matrices; the failure line
    names the piece with the largest bound and lists those eigenvalues (3 significant digits)."""
    X = np.array([[1.0, 2.0], [0.0, 1.0]])  # (X + Xᵀ)/2 = [[1, 1], [1, 1]]: eigenvalues 0 and 2
    Y = np.array([[-3.0, 0.0], [4.0, 0.5]])  # (Y + Yᵀ)/2 = [[-3, 2], [2, 0.5]]
    Z = np.diag([-1.0, -0.25])
    want_y = float(np.max(np.linalg.eigvals(np.array([[-3.0, 2.0], [2.0, 0.5]])).real))
    q = SplitLMI("firing sets of agent 1", (("agent 1", (Z,)), ("agent 2", (X, Y))), scale=10.0, need=0.0)
    assert q.tops() == pytest.approx([-0.25, max(2.0, want_y)], rel=1e-12)
    assert q.evaluate(0.0) == pytest.approx((-0.25 + max(2.0, want_y), 10.0, 0.0), rel=1e-12)
    assert q.detail() == f" (the largest: agent 2 (2, {want_y:.3g}))"


def test_trigger_forms_declared_without_delays_have_none():
    """``TriggerForms`` built by hand (a rule of one's own) without a delay bound: d = 0 and no rule attached."""
    from petlab.certificates.forms import TriggerForms

    f = TriggerForms(strategy="mine", Q=np.zeros((2, 3, 3)), kappa=np.zeros(2), always=False, sigma=0.3, eta=1.0,
                     b=1.0)
    assert f.delay_bound == 0.0 and f.rule is None


def test_trigger_forms_compare_by_identity_and_hash(plain):
    """Forms hold arrays: they compare by identity (an elementwise == has no truth value) and can key a cache."""
    import copy

    f = plain.forms
    twin = copy.copy(f)
    assert f == f and not (f == twin)
    assert len({f, twin}) == 2 and {f: 1}[f] == 1
