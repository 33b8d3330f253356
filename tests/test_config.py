"""Issue 2: the paper's example as data, and the loader's contract."""

import numpy as np
import pytest
from conftest import PAPER_A, PAPER_B, PAPER_P, PAPER_X0

import petlab


def test_paper_example_values(paper_config):
    c = paper_config
    np.testing.assert_array_equal(c.A, PAPER_A)
    np.testing.assert_array_equal(c.B, PAPER_B)
    np.testing.assert_array_equal(c.P, PAPER_P)
    np.testing.assert_array_equal(c.x0, PAPER_X0)
    assert (c.sampling_period, c.delay_bound, c.eta) == (0.002, 0.014, 10.85)
    assert c.edges == [[1, 2], [2, 3], [3, 4]] and c.agents == 4
    assert c.delay_set == [0.010, 0.012, 0.014] and c.delay_set_steps == [5, 6, 7]
    assert isinstance(c.delay_model(), petlab.RandomDelay)
    s = c.system()
    assert s.c == pytest.approx(1 / (2 - np.sqrt(2)))
    assert s.alpha == 0.1


def test_round_trip_and_replace(paper_config):
    again = petlab.config_from_dict(paper_config.to_dict())
    assert again.to_dict() == paper_config.to_dict()
    z = paper_config.replace(strategy="zoh", eta=3.0)
    assert (z.strategy, z.eta, paper_config.strategy) == ("zoh", 3.0, "theorem3-state")
    with pytest.raises(petlab.PetlabValueError, match="unknown config field"):
        paper_config.replace(etta=3.0)


def test_unknown_key_is_an_error(paper_config):
    d = paper_config.to_dict()
    d["trigger"]["sigmaa"] = 0.3
    with pytest.raises(petlab.PetlabValueError, match=r"unknown key\(s\) \['sigmaa'\] in \[trigger\]; allowed keys"):
        petlab.config_from_dict(d)
    d = paper_config.to_dict()
    d["extra"] = {}
    with pytest.raises(petlab.PetlabValueError, match=r"unknown table\(s\) \['extra'\]"):
        petlab.config_from_dict(d)


def test_missing_file_and_bad_toml(tmp_path):
    with pytest.raises(petlab.PetlabValueError, match="does not exist"):
        petlab.load_config(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[system\nA = 1")
    with pytest.raises(petlab.PetlabValueError, match="not valid TOML"):
        petlab.load_config(bad)


def test_P_absent_is_solved_from_the_lmi(paper_config):
    d = paper_config.to_dict()
    del d["design"]["P"]
    s = petlab.config_from_dict(d).system()
    assert s.lmi.solver in ("CLARABEL", "SCS")
    assert np.linalg.eigvalsh(petlab.design.lmi_matrix(s.P, s.A, s.B, s.alpha))[-1] < 0


@pytest.mark.parametrize(
    "A, B, match",
    [
        ([[1.0, 2.0]], [[1.0]], "A must be square"),
        ([[0.0, 1.0], [0.0, 0.0]], [[1.0], [0.0], [0.0]], "B has the wrong number of rows; expected 2 instead of 3"),
        ([[0.0, np.inf], [0.0, 0.0]], [[0.0], [1.0]], "A has a non-finite entry"),
        ([[0.0, 1.0], [0.0, 0.0]], [["a"], [1.0]], "B must be a numeric array"),
    ],
)
def test_bad_dynamics(A, B, match):
    with pytest.raises((petlab.PetlabValueError, petlab.PetlabTypeError), match=match):
        petlab.AgentDynamics(A, B)


def test_lmi_on_uncontrollable_pair_fails_clearly():
    with pytest.raises(petlab.PetlabValueError, match="no verified solution"):
        petlab.lmi_design(np.diag([1.0, 2.0]), [[1.0], [0.0]], 0.1)
