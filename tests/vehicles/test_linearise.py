"""The follower's linear prediction against the nonlinear model."""

import numpy as np

from vehicles.control.linearise import expm_taylor, predict_affine
from vehicles.models import get_model, make_env
from vehicles.models.dynamics import rollout
from scipy.linalg import expm


def test_expm_matches_scipy():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(15, 15)) * 2.0
    assert np.allclose(expm_taylor(a), expm(a), rtol=1e-9, atol=1e-9)


def test_one_step_prediction_from_a_perturbed_state_matches_the_nonlinear_model():
    """Tolerance: 1 cm in position, 1 mrad in attitude, 1 cm/s in velocity after one 1 s period."""
    model = get_model("remus100")
    x = model.initial_state(eta=[0, 0, 20, 0.01, 0.02, 0.3], nu=[1.5, 0.05, -0.02, 0.01, 0.01, 0.03],
                           actuators=[900, 0.05, -0.02])
    u_prev = np.array([900.0, 0.05, -0.02])
    env = make_env([0.05, 0.1, 0.0])
    eps_x = np.full(15, 1e-6)
    eps_x[12:] = 1e-4
    eps_u = np.array([1e-3, 1e-6, 1e-6])
    free, sens = predict_affine(0, x, u_prev, env, model.params, 1.0, 4, 40, 2, eps_x, eps_u, 0)
    du = np.array([40.0, 0.03, -0.02, 0.0, 0.0, 0.0])
    inputs = np.tile(u_prev, (40, 1))
    inputs += du[:3]
    truth = rollout(0, x, inputs, np.tile(env, (40, 1)), model.params, 1.0, 0.05)
    predicted = free + sens @ du
    err = np.abs(truth[1] - predicted[1])
    assert err[0:3].max() < 0.01
    assert err[3:6].max() < 1e-3
    assert err[6:9].max() < 0.01
    # and the free response itself (coarser sub-steps) agrees with the plant's integration
    plain = rollout(0, x, np.tile(u_prev, (40, 1)), np.tile(env, (40, 1)), model.params, 1.0, 0.05)
    assert np.abs(plain[:, 0:3] - free[:, 0:3]).max() < 0.01
