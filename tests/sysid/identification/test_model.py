"""The model artifact: simulate/predict/x0, steady state, model.json round trip."""

from __future__ import annotations

import json

import control
import numpy as np
import pytest

from sysid.errors import ModelFormatError
from sysid.identification.model import Matrices, StateSpaceModel, load_model
from sysid.identification.realization import c2d_zoh

DT = 1 / 120
PAPER_A = PAPER_B = PAPER_C = PAPER_D = None


@pytest.fixture(autouse=True)
def _paper(paper_model):
    """The seed paper's appendix model (fixture of tests/conftest.py), bound for the helpers below."""
    global PAPER_A, PAPER_B, PAPER_C, PAPER_D
    PAPER_A, PAPER_B, PAPER_C, PAPER_D = paper_model


def paper_ssm(**kw):
    Ad, Bd = c2d_zoh(PAPER_A, PAPER_B, DT)
    return StateSpaceModel(
        dt=DT,
        discrete=Matrices(Ad, Bd, PAPER_C, PAPER_D),
        continuous=Matrices(PAPER_A, PAPER_B, PAPER_C, PAPER_D),
        **kw,
    )


def test_zoh_matches_python_control():
    Ad, Bd = c2d_zoh(PAPER_A, PAPER_B, DT)
    ref = control.c2d(control.ss(PAPER_A, PAPER_B, PAPER_C, PAPER_D), DT, method="zoh")
    np.testing.assert_allclose(Ad, ref.A, atol=1e-12)
    np.testing.assert_allclose(Bd, ref.B, atol=1e-12)


def test_dc_gain_and_equilibrium_of_paper_model():
    m = paper_ssm()
    G = m.dc_gain()
    np.testing.assert_allclose(np.diag(G), [0.8877, 0.8817, 0.9970], atol=2e-4)
    E, e0 = m.equilibrium_map()
    np.testing.assert_allclose(PAPER_A @ E + PAPER_B, 0, atol=1e-12)
    np.testing.assert_allclose(e0, 0)
    # discrete-only model gives the same steady state
    d = StateSpaceModel(dt=DT, discrete=m.discrete, continuous=None)
    np.testing.assert_allclose(d.dc_gain(), G, atol=1e-9)


def test_offsets_shift_output_and_equilibrium(rng):
    u0, y0 = rng.normal(size=3), rng.normal(size=3)
    m = paper_ssm(u0=u0, y0=y0)
    u = np.tile(u0 + 0.3, (4000, 1))
    y = m.simulate(u)
    np.testing.assert_allclose(y[-1], m.dc_gain() @ np.full(3, 0.3) + y0, atol=1e-4)
    E, e0 = m.equilibrium_map()
    xbar = E @ u[-1] + e0
    np.testing.assert_allclose(PAPER_C @ xbar, y[-1], atol=1e-4)


def test_simulate_matches_python_control(rng):
    m = paper_ssm()
    u = rng.normal(size=(500, 3))
    x0 = rng.normal(size=6)
    y = m.simulate(u, x0)
    resp = control.forced_response(m.to_control("discrete"), U=u.T, X0=x0)
    np.testing.assert_allclose(y, resp.outputs.T, atol=1e-10)


def test_estimate_x0_recovers_initial_state(rng):
    m = paper_ssm()
    u = rng.normal(size=(800, 3))
    x0 = rng.normal(size=6)
    y = m.simulate(u, x0)
    np.testing.assert_allclose(m.estimate_x0(u, y), x0, atol=1e-6)


def test_kalman_predictor_beats_simulation_with_disturbance(rng):
    m0 = paper_ssm()
    K = np.vstack([0.5 * np.eye(3), 5 * np.eye(3)])
    m = paper_ssm(K=K, noise_cov=np.eye(3) * 1e-6)
    u = rng.normal(size=(2000, 3))
    # output with a slow drift the model does not know
    y = m0.simulate(u) + np.cumsum(rng.normal(scale=1e-3, size=(2000, 3)), axis=0)
    e_sim = np.linalg.norm(y - m.simulate(u))
    e1 = np.linalg.norm(y - m.predict(u, y, k=1))
    e10 = np.linalg.norm(y - m.predict(u, y, k=10))
    assert e1 < e10 < e_sim
    # no Kalman gain: prediction is simulation
    np.testing.assert_allclose(m0.predict(u, y, k=3), m0.simulate(u), atol=1e-12)


def test_k_step_prediction_equals_open_loop_from_filtered_state(rng):
    K = np.vstack([0.5 * np.eye(3), 5 * np.eye(3)])
    m = paper_ssm(K=K)
    u = rng.normal(size=(60, 3))
    y = rng.normal(size=(60, 3))
    k, t = 4, 37
    one = m.predict(u, y, k=1)
    # state x(t-k+1 | t-k) from the one-step predictor, then k-1 open-loop steps
    d = m.discrete
    Ak = d.A - K @ d.C
    x = np.zeros(6)
    for s in range(t - k + 1):
        x = Ak @ x + d.B @ u[s] + K @ y[s]
    for s in range(t - k + 1, t):
        x = d.A @ x + d.B @ u[s]
    np.testing.assert_allclose(m.predict(u, y, k=k)[t], d.C @ x, atol=1e-12)
    assert one.shape == (60, 3)


def test_round_trip(tmp_path, rng):
    m = paper_ssm(
        K=rng.normal(size=(6, 3)),
        noise_cov=np.eye(3),
        u0=rng.normal(size=3),
        y0=rng.normal(size=3),
        structure="decoupled",
        state_basis="position-velocity",
        singular_values=np.arange(5.0),
        decisions={"order": {"chosen": 6, "fits": np.array([1.0, 2.0])}},
        provenance={"datasets": [{"path": "a", "sha256": "0" * 64, "id": "000000000000"}]},
    )
    path = m.save(tmp_path / "out" / "model.json")
    raw = json.loads(path.read_text())
    for key in ("dt", "discrete", "continuous", "order", "structure", "inputs", "outputs"):
        assert key in raw
    back = load_model(path)
    for what in ("discrete", "continuous"):
        for k in "ABCD":
            np.testing.assert_array_equal(getattr(getattr(back, what), k), getattr(getattr(m, what), k))
    np.testing.assert_array_equal(back.K, m.K)
    np.testing.assert_array_equal(back.y0, m.y0)
    assert back.structure == "decoupled" and back.order == 6
    assert back.decisions["order"]["fits"] == [1.0, 2.0]
    assert [p.name for p in tmp_path.joinpath("out").iterdir()] == ["model.json"]


def test_hand_written_continuous_only(tmp_path):
    f = tmp_path / "model.json"
    f.write_text(json.dumps({"continuous": {"A": PAPER_A.tolist(), "B": PAPER_B.tolist(),
                                            "C": PAPER_C.tolist(), "D": PAPER_D.tolist()}}))
    m = load_model(f)
    assert m.dt is None and m.discrete is None and m.order == 6
    np.testing.assert_allclose(np.diag(m.dc_gain()), [0.8877, 0.8817, 0.9970], atol=2e-4)
    with pytest.raises(ModelFormatError, match="dt"):
        m.simulate(np.zeros((3, 3)))
    f.write_text(json.dumps({"dt": DT, "continuous": {"A": PAPER_A.tolist(), "B": PAPER_B.tolist(),
                                                      "C": PAPER_C.tolist()}}))
    m = load_model(f)
    np.testing.assert_allclose(m.discrete.A, paper_ssm().discrete.A, atol=1e-14)
    np.testing.assert_array_equal(m.discrete.D, np.zeros((3, 3)))


@pytest.mark.parametrize(
    "content, problem",
    [
        ("{not json", "not valid JSON"),
        ("[]", "object"),
        ("{}", "continuous"),
        ('{"continuous": {"A": [[1, 0]], "B": [[1]], "C": [[1]]}}', "square"),
        ('{"continuous": {"A": [[1]], "B": [[1], [2]], "C": [[1]]}}', "inconsistent"),
        ('{"continuous": {"A": [[NaN]], "B": [[1]], "C": [[1]]}}', "non-finite"),
        ('{"continuous": {"A": [["a"]], "B": [[1]], "C": [[1]]}}', "numeric"),
        ('{"dt": -1, "continuous": {"A": [[-1]], "B": [[1]], "C": [[1]]}}', "dt"),
        ('{"discrete": {"A": [[0.5]], "B": [[1]], "C": [[1]]}}', "dt"),
        ('{"order": 3, "continuous": {"A": [[-1]], "B": [[1]], "C": [[1]]}}', "order"),
        ('{"continuous": {"A": [[-1]], "B": [[1]]}}', "lacks C"),
    ],
)
def test_bad_model_files_name_file_and_problem(tmp_path, content, problem):
    f = tmp_path / "model.json"
    f.write_text(content)
    with pytest.raises(ModelFormatError, match=problem) as err:
        load_model(f)
    assert str(f) in str(err.value)


def test_missing_file(tmp_path):
    with pytest.raises(ModelFormatError, match="no such"):
        load_model(tmp_path / "nope.json")


def test_model_is_immutable():
    m = paper_ssm()
    with pytest.raises(AttributeError):
        m.dt = 0.1


def test_simulate_defective_state_matrix_matches_python_control(rng):
    # a Jordan block has no eigenvector basis: the modal fast path must fall back
    A = np.array([[0.9, 1.0], [0.0, 0.9]])
    m = StateSpaceModel(dt=DT, discrete=Matrices(A, [[0.0], [1.0]], [[1.0, 0.0]], [[0.0]]), continuous=None,
                        inputs=("x",), outputs=("x",))
    u = rng.normal(size=(300, 1))
    resp = control.forced_response(m.to_control("discrete"), U=u.T, X0=[0.3, -0.1])
    np.testing.assert_allclose(m.simulate(u, [0.3, -0.1])[:, 0], resp.outputs, atol=1e-9)
    np.testing.assert_allclose(m.estimate_x0(u, resp.outputs[:, None]), [0.3, -0.1], atol=1e-8)


def test_input_names_delay_and_the_position_only_view_round_trip(tmp_path):
    from sysid.identification.model import load_model

    A = np.array([[-1.0, 0.0], [0.0, -2.0]])
    B = np.array([[1.0, 0.5], [2.0, 0.0]])
    C = np.array([[1.0, 1.0]])
    m = StateSpaceModel(dt=None, discrete=None, continuous=Matrices(A, B, C, np.zeros((1, 2))),
                        inputs=("ref_x", "ref_vx"), outputs=("x",), u0=np.array([0.1, 0.0]),
                        delay={"x": {"samples": 2, "seconds": 0.02}})
    back = load_model(m.save(tmp_path / "model.json"))
    assert back.inputs == ("ref_x", "ref_vx") and back.delay == {"x": {"samples": 2, "seconds": 0.02}}
    assert json.loads((tmp_path / "model.json").read_text())["delay"]["x"]["samples"] == 2
    # a 3-axis model: names as reference channels, and the old spelling x, y, z means position
    A3 = -np.eye(3)
    m3 = StateSpaceModel(dt=None, discrete=None,
                         continuous=Matrices(A3, np.hstack([np.eye(3), 0.3 * np.eye(3)]), np.eye(3), np.zeros((3, 6))),
                         inputs=("ref_x", "ref_y", "ref_z", "ref_vx", "ref_vy", "ref_vz"))
    assert m3.input_kinds() == ("position", "velocity")
    p3 = m3.position_model()
    assert p3.inputs == ("ref_x", "ref_y", "ref_z") and p3.n_inputs == 3
    np.testing.assert_array_equal(p3.continuous.B, np.eye(3))
    np.testing.assert_allclose(p3.dc_gain(), np.eye(3))
    legacy = StateSpaceModel(dt=None, discrete=None, continuous=Matrices(A3, np.eye(3), np.eye(3), np.zeros((3, 3))))
    assert legacy.input_kinds() == ("position",) and legacy.position_model() is legacy
    odd = StateSpaceModel(dt=None, discrete=None, continuous=Matrices(A3, np.eye(3), np.eye(3), np.zeros((3, 3))),
                          inputs=("a", "b", "c"))
    assert odd.input_kinds() is None
    with pytest.raises(ModelFormatError, match="no position reference"):
        odd.position_columns()
