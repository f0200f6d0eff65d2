"""The estimator family against independent textbook recursions, and on every engine.

The references below are written from the books' formulas (Åström & Wittenmark, *Adaptive
Control*, 2nd ed., 1995, sec. 2.2; Ljung, *System Identification*, 2nd ed., 1999, sec. 11.2;
Bittanti, Bolzern & Campi, *Automatica* 26(5), 1990; MATLAB's "Recursive Algorithms for Online
Parameter Estimation"), not from the kernels: gains and covariances in the books' own arrangement, or
through explicit matrix inverses of the information form. The data are Åström & Wittenmark's ARX
example ``y = 1.5 y[-1] - 0.7 y[-2] + u[-1] + 0.5 u[-2] + e``.
"""

import math

import numpy as np
import pytest

import polyctl as pc
from polyctl import compiled
from polyctl.regulator import kernels as K
from polyctl.regulator.blocks import estimator_block
from polyctl.regulator.estimators import SampledEstimator
from polyctl.sim.references import ConstantReference
from polyctl.sim.sampled import simulate_batch
from polyctl.sim.schedules import StepChange
from polyctl.sim.simulation import simulate_digital

P_ACT = pc.ActuatorParams.paper()
#: [a1, a2, b1, b2] of A(q) y = B(q) u + e with A = 1 + a1 q^-1 + a2 q^-2, B = b1 q^-1 + b2 q^-2
TRUE = np.array([-1.5, 0.7, 1.0, 0.5])
LAM = 0.99
needs_numba = pytest.mark.skipif(getattr(compiled, "TURNED_OFF", False),
                                 reason="run with --without-numba")


def arx(n, sigma=0.1, seed=0, u=None, jump=None, bursts=()):
    """Samples of the ARX example: outputs, regressors ``phi_k = [-y[k-1], -y[k-2], u[k-1],
    u[k-2]]`` and the true parameters at each sample (``jump = (k, theta)`` from sample k on).
    ``bursts``: ``(start, length, factor)`` multiply the noise."""
    rng = np.random.default_rng(seed)
    u = rng.choice([-1.0, 1.0], n) if u is None else np.asarray(u, float)
    e = sigma * rng.standard_normal(n)
    for start, length, factor in bursts:
        e[start:start + length] *= factor
    th = np.tile(TRUE, (n, 1))
    if jump is not None:
        th[jump[0]:] = jump[1]
    y = np.zeros(n)
    for k in range(2, n):
        a1, a2, b1, b2 = th[k]
        y[k] = -a1 * y[k - 1] - a2 * y[k - 2] + b1 * u[k - 1] + b2 * u[k - 2] + e[k]
    phi = np.zeros((n, 4))
    phi[2:, 0], phi[2:, 1] = -y[1:-1], -y[:-2]
    phi[2:, 2], phi[2:, 3] = u[1:-1], u[:-2]
    return y, phi, th


# -- textbook recursions, written from the books ---------------------------------------------------

class Textbook:
    def __init__(self, n=4, theta0=None, P0=1e4):
        self.theta = np.zeros(n) if theta0 is None else np.array(theta0, float)
        self.P = P0 * np.eye(n)


class TextbookRLS(Textbook):
    """Åström & Wittenmark eq. (2.21)-(2.22) form: K = P phi/(lambda + phi^T P phi),
    theta += K e, P = (I - K phi^T) P / lambda."""

    def __init__(self, lam, **kw):
        super().__init__(**kw)
        self.lam = lam

    def step(self, z, phi, w=1.0):
        # a weight w per sample (weighted LS): the cost sum lambda^(t-k) w_k e_k^2
        Kg = self.P @ phi / (self.lam / w + phi @ self.P @ phi)
        e = z - phi @ self.theta
        self.theta = self.theta + Kg * e
        self.P = (np.eye(len(phi)) - np.outer(Kg, phi)) @ self.P / self.lam
        return e


class TextbookKalman(Textbook):
    """Ljung sec. 11.2 / MATLAB: K = P phi/(R2 + phi^T P phi), P = P - K phi^T P + R1."""

    def __init__(self, R1, R2=1.0, **kw):
        super().__init__(**kw)
        self.R1, self.R2 = R1, R2

    def step(self, z, phi):
        Kg = self.P @ phi / (self.R2 + phi @ self.P @ phi)
        e = z - phi @ self.theta
        self.theta = self.theta + Kg * e
        self.P = self.P - np.outer(Kg, phi @ self.P) + self.R1
        return e


class TextbookGradient(Textbook):
    """MATLAB's normalised gradient: theta += gamma phi e / (bias + phi^T phi)."""

    def __init__(self, gamma, bias, **kw):
        super().__init__(**kw)
        self.gamma, self.bias = gamma, bias

    def step(self, z, phi):
        e = z - phi @ self.theta
        self.theta = self.theta + self.gamma * phi * e / (self.bias + phi @ phi)
        return e


class TextbookDirectional(Textbook):
    """Bittanti, Bolzern & Campi (1990), information form with explicit inverses:
    P^-1 += beta phi phi^T, beta = mu - (1 - mu)/(phi^T P phi); theta += P_new phi e."""

    def __init__(self, mu, **kw):
        super().__init__(**kw)
        self.mu = mu

    def step(self, z, phi):
        r = phi @ self.P @ phi
        beta = self.mu - (1 - self.mu) / r if r > 0 else 1.0
        e = z - phi @ self.theta
        self.P = np.linalg.inv(np.linalg.inv(self.P) + beta * np.outer(phi, phi))
        self.theta = self.theta + self.P @ phi * e
        return e


class TextbookBoundedTrace(Textbook):
    """The sampled bounded-trace law of :func:`polyctl.regulator.kernels.rls_step` (dt = 1)
    through the information form: the measurement update P_u = (P^-1 + phi phi^T)^-1 (exact LS),
    then the Euler step of dP/dt = beta (1 - tr P/p_max)_+ P taken on the prior P."""

    def __init__(self, beta, p_max, **kw):
        super().__init__(**kw)
        self.beta, self.p_max = beta, p_max

    def step(self, z, phi):
        e = z - phi @ self.theta
        Pu = np.linalg.inv(np.linalg.inv(self.P) + np.outer(phi, phi))
        self.theta = self.theta + Pu @ phi * e
        self.P = Pu + self.beta * max(1 - np.trace(self.P) / self.p_max, 0.0) * self.P
        return e


def run(est, y, phi, start=2):
    """Feed samples ``start..`` to a RecursiveEstimator; estimates after each sample."""
    out = np.empty((len(y), 4))
    out[:start] = est.theta
    for k in range(start, len(y)):
        out[k] = est.step(y[k], phi[k])[0]
    return out


# -- equal to the textbook -------------------------------------------------------------------------

def test_the_api_contract():
    est = pc.RecursiveEstimator(4, method="rls", forgetting="exponential", forgetting_factor=0.99,
                                theta0=None, P0=None)
    theta, e = est.step(1.0, np.array([1.0, 0.0, 0.0, 0.0]))
    assert theta.shape == (4,) and isinstance(e, float) and e == 1.0
    assert est.theta.shape == (4,) and est.P.shape == (4, 4)
    assert est.enabled is True and 0.0 <= est.excitation < 1.0
    est.reset()
    np.testing.assert_array_equal(est.theta, np.zeros(4))
    np.testing.assert_array_equal(est.P, 1e4 * np.eye(4))


def test_variance_along_the_regressor_after_one_sample_is_the_textbooks():
    # lambda = 0.99, P0 = 1e4 I, phi = [1, 1, 0, 0]: the textbook gives phi^T P phi / |phi|^2 =
    # P0 / (lambda + 2 P0) = 0.49998 (the "0.5", where the old form gave 102)
    est = pc.RecursiveEstimator(4, forgetting_factor=0.99, P0=1e4)
    phi = np.array([1.0, 1.0, 0.0, 0.0])
    est.step(0.3, phi)
    var = phi @ est.P @ phi / (phi @ phi)
    assert var == pytest.approx(1e4 / (0.99 + 2e4), rel=1e-12)  # one rounding per operation


def test_exponential_forgetting_equals_the_textbook_recursion():
    y, phi, _ = arx(3000)
    est = pc.RecursiveEstimator(4, forgetting_factor=LAM)
    ref = TextbookRLS(LAM)
    for k in range(2, len(y)):
        th, e = est.step(y[k], phi[k])
        e_ref = ref.step(y[k], phi[k])
        assert e == pytest.approx(e_ref, rel=1e-9, abs=1e-12)
    # the same recursion in another arrangement: rounding only, measured 1e-15..1e-14 relative;
    # 1e-10 leaves 4 orders for the growth of rounding over 3000 samples
    np.testing.assert_allclose(est.theta, ref.theta, rtol=1e-10)
    np.testing.assert_allclose(est.P, ref.P, rtol=1e-10, atol=1e-10 * np.max(np.abs(ref.P)))


def test_weighted_exponential_kernel_is_the_weighted_textbook():
    # the regulator's form: weight dt/m^2 per sample (normalised, sampled at dt)
    rng = np.random.default_rng(4)
    th, P = np.array([1.0, 0.5, 0.2, 0.3]), 50.0 * np.eye(4)
    ref = TextbookRLS(0.995, theta0=th, P0=50.0)
    inf = np.full(4, np.inf)
    for _ in range(500):
        phi, z = rng.standard_normal(4), rng.standard_normal()
        th, P, _ = K.rls_exponential_step(th, P, phi, z, 0.01, 0.995, np.inf, -inf, inf)
        ref.step(z, phi, w=0.01 / (1 + phi @ phi))
    # rounding only (measured 1e-15); see above
    np.testing.assert_allclose(th, ref.theta, rtol=1e-10)
    np.testing.assert_allclose(P, ref.P, rtol=1e-10, atol=1e-12 * np.max(np.abs(ref.P)))


@pytest.mark.parametrize("method, make", [
    (dict(method="kalman", process_noise=1e-4), lambda: TextbookKalman(1e-4 * np.eye(4))),
    (dict(method="gradient", gradient_gain=0.2, normalization_bias=0.5),
     lambda: TextbookGradient(0.2, 0.5)),
    (dict(method="rls", forgetting="directional", forgetting_factor=LAM),
     lambda: TextbookDirectional(LAM)),
    (dict(method="rls", forgetting="bounded_trace", forgetting_factor=LAM, p_max=1e5),
     lambda: TextbookBoundedTrace(1 / LAM - 1, 1e5)),
])
def test_every_method_equals_its_textbook_recursion(method, make):
    y, phi, _ = arx(2000)
    est = pc.RecursiveEstimator(4, **method)
    ref = make()
    for k in range(2, len(y)):
        est.step(y[k], phi[k])
        ref.step(y[k], phi[k])
    # rounding only: measured below 4e-14 relative for every method (the directional and
    # bounded-trace references invert P^-1 explicitly, which costs cond(P) ~ 100 roundings);
    # 1e-8 leaves the rounding of ill-conditioned data room
    np.testing.assert_allclose(est.theta, ref.theta, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(est.P, ref.P, rtol=1e-8, atol=1e-8 * np.max(np.abs(ref.P)))


# -- convergence, tracking, boundedness, bursts: every method --------------------------------------

#: Settings that suit the ARX example, one per method (the gradient's gain below 1 so that one
#: sample's noise moves it little).
METHODS = {
    "rls": dict(method="rls", forgetting="exponential"),
    "bounded_trace": dict(method="rls", forgetting="bounded_trace"),
    "directional": dict(method="rls", forgetting="directional"),
    "kalman": dict(method="kalman", process_noise=1e-4),
    "gradient": dict(method="gradient", gradient_gain=0.1),
}


@pytest.mark.parametrize("name", METHODS)
def test_converges_to_the_true_parameters(name):
    y, phi, _ = arx(4000, sigma=0.1)
    th = run(pc.RecursiveEstimator(4, **METHODS[name]), y, phi)
    # least squares with a memory of 1/(1 - lambda) = 100 samples: the estimates' standard
    # deviation is sigma sqrt(P_ii / (1 + lambda)) <= 0.1 sqrt(0.015 / 2) = 0.009 (P_ii measured
    # 0.003..0.015); 0.05 is over 5 of them, for the last 1000 samples of every LS method (measured
    # max 0.025). The gradient's error is larger (measured max 0.037 at gain 0.1): 0.08
    tol = 0.08 if name == "gradient" else 0.05
    assert np.max(np.abs(th[-1000:] - TRUE)) < tol


@pytest.mark.parametrize("name", METHODS)
def test_tracks_a_jump_of_a_parameter(name):
    new = TRUE + np.array([0.0, 0.0, 1.0, 0.0])  # b1 from 1 to 2 at sample 2000
    y, phi, th_true = arx(5000, sigma=0.1, jump=(2000, new))
    th = run(pc.RecursiveEstimator(4, **METHODS[name]), y, phi)
    # before the jump: as converged above
    assert np.max(np.abs(th[1000:2000] - TRUE)) < 0.08
    # after: within the converged tolerance 2000 samples (20 memories of lambda = 0.99) after the
    # jump; measured from 1000 samples on: 0.02 (RLS, Kalman, gradient), 0.036 (directional,
    # which forgets along one direction at a time)
    assert np.max(np.abs(th[4000:] - new)) < 0.08
    # and it did move: halfway there within 300 samples (measured 0.04-0.35 of the jump left)
    assert abs(th[2300, 2] - 2.0) < 0.5


@pytest.mark.parametrize("name", METHODS)
def test_bounded_for_ten_minutes_of_zero_input(name):
    # ten minutes at 10 Hz with u = 0: the regressor excites the a-directions only (noise through
    # the AR part); the b-directions get no information at all. Textbook exponential forgetting
    # winds P up there as lambda^-k (0.99^-6000 = e^60 = 1e26 times, the classic failure; an hour
    # overflows) where tr P <= p_max is asked: 6000 samples show the wind-up 25 decades over any
    # bound, and are 30 forgetting windows (1/(1 - lambda) = 100 samples) for the estimates below;
    # every estimator here must stay finite with tr P <= p_max
    n = 6000
    y, phi, _ = arx(n, sigma=0.1, u=np.zeros(n), seed=2)
    est = pc.RecursiveEstimator(4, **METHODS[name])
    trace_max = 0.0
    for k in range(2, n):
        th, e = est.step(y[k], phi[k])
        trace_max = max(trace_max, np.trace(est.P))
    assert np.all(np.isfinite(est.theta)) and np.all(np.isfinite(est.P))
    assert trace_max <= est.p_max * (1 + 1e-12)  # the bound, to rounding
    assert np.all(np.linalg.eigvalsh(est.P) > 0)
    # the excited part is still estimated: an AR(2) fit driven by noise alone has
    # var(a_i) = (1 - a2^2)/N (Ljung 1999, ch. 9), N ~ (1 + lambda)/(1 - lambda) = 199 weighted
    # samples: std 0.05; 0.25 is 5 of them (measured up to 0.10). The gradient, with no
    # covariance to weigh the directions, sits further off (measured 0.28): 0.5 for it
    assert np.max(np.abs(est.theta[:2] - TRUE[:2])) < (0.5 if name == "gradient" else 0.25)


def test_textbook_exponential_forgetting_does_blow_up_without_a_bound():
    # the reference recursion of the test above, unbounded: this is what the bound prevents
    n = 36000
    y, phi, _ = arx(n, sigma=0.1, u=np.zeros(n), seed=2)
    ref = TextbookRLS(LAM)
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(2, n):
            ref.step(y[k], phi[k])
    # P_uu = P0 lambda^-k with no information: 1e4 * 0.99^-35998 = 1.3e161, and overflow to inf
    # after 70000 samples (two hours at this rate)
    assert ref.P[2, 2] == pytest.approx(1e4 * LAM ** -(n - 2), rel=1e-9)  # rounding of n steps
    assert ref.P[2, 2] > 1e150
    # and the library's estimator with the bound switched off winds up the same way
    est = pc.RecursiveEstimator(4, p_max=np.inf)
    for k in range(2, 3000):
        est.step(y[k], phi[k])
    assert est.P[2, 2] > 1e4 * LAM ** -2000  # P_uu = P0 lambda^-k exactly: no information


def test_directional_forgetting_keeps_the_unexcited_directions_as_they_are():
    n = 3000
    y, phi, _ = arx(n, sigma=0.1, u=np.zeros(n), seed=2)
    est = pc.RecursiveEstimator(4, forgetting="directional", p_max=np.inf)
    run(est, y, phi)
    # phi has no b-components: nothing is learnt or forgotten there, P keeps P0 exactly
    np.testing.assert_array_equal(est.P[2:, 2:], 1e4 * np.eye(2))


@pytest.mark.parametrize("name", METHODS)
def test_survives_bursts_of_noise(name):
    # three bursts of 50 samples with 100 times the noise (sigma 10 against outputs of ~3)
    bursts = [(1500, 50, 100.0), (3000, 50, 100.0), (4500, 50, 100.0)]
    y, phi, _ = arx(6000, sigma=0.1, bursts=bursts, seed=5)
    th = run(pc.RecursiveEstimator(4, **METHODS[name]), y, phi)
    assert np.all(np.isfinite(th))
    # bounded throughout: a burst throws the estimates off (measured up to 2.1, the noise is 100
    # times the signal), never beyond the output's own scale of ~100
    assert np.max(np.abs(th)) < 100.0
    # and they recover: 1000 samples (10 memories) after the last burst, back within the
    # converged tolerance of test_converges_to_the_true_parameters
    assert np.max(np.abs(th[5600:] - TRUE)) < 0.08


def test_covariance_resetting_on_a_detected_change():
    new = TRUE + np.array([0.0, 0.0, 1.0, 0.0])
    y, phi, _ = arx(3000, sigma=0.1, jump=(1500, new))
    # without forgetting (lambda = 1) plain LS hardly moves after 1500 samples of information
    slow = run(pc.RecursiveEstimator(4, forgetting_factor=1.0), y, phi)
    # |e| above 5 sigma for 3 samples in a row: P back to P0, a fresh start
    est = pc.RecursiveEstimator(4, forgetting_factor=1.0, reset_threshold=0.5, reset_samples=3)
    fast = run(est, y, phi)
    assert est.n_resets >= 1
    # measured: 0.75 of the jump left after 500 samples without the reset, 0.003 with it; the
    # thresholds sit well between the two
    assert abs(slow[2000, 2] - 2.0) > 0.3
    assert abs(fast[2000, 2] - 2.0) < 0.05  # 5 std of a 500-sample LS fit (0.1/sqrt(500))


def test_leakage_returns_to_theta0_geometrically():
    theta0 = np.array([0.1, 0.2, 0.3, 0.4])
    est = pc.RecursiveEstimator(4, theta0=theta0, leakage=0.01)
    est.step(1.0, np.ones(4))
    th1 = est.theta
    for _ in range(100):  # no information: only the leakage acts
        est.step(0.0, np.zeros(4))
    # theta - theta0 shrinks by (1 - leakage) per sample, exactly up to rounding
    np.testing.assert_allclose(est.theta - theta0, (th1 - theta0) * 0.99 ** 100, rtol=1e-12)


def test_disabled_estimator_does_not_move_but_reports_the_error():
    y, phi, _ = arx(500)
    est = pc.RecursiveEstimator(4)
    run(est, y[:300], phi[:300])
    th, P = est.theta, est.P
    est.enabled = False
    theta, e = est.step(y[300], phi[300])
    np.testing.assert_array_equal(theta, th)
    np.testing.assert_array_equal(est.P, P)
    assert e == pytest.approx(y[300] - phi[300] @ th, rel=1e-15)
    with pytest.raises(TypeError, match="enabled must be a bool"):
        est.enabled = 1


# -- the excitation monitor --------------------------------------------------------------------------

def test_excitation_is_the_smallest_eigenvalue_of_the_weighted_information():
    y, phi, _ = arx(400, seed=3)
    est = pc.RecursiveEstimator(4, excitation_window=50.0)
    run(est, y, phi)
    rho = math.exp(-1 / 50.0)
    # the weighted sum written out: (1 - rho) sum_k rho^(n-1-k) phi phi^T / (1 + |phi|^2)
    n = len(y)
    R = sum((1 - rho) * rho ** (n - 1 - k) * np.outer(phi[k], phi[k]) / (1 + phi[k] @ phi[k])
            for k in range(2, n))
    assert est.excitation == pytest.approx(np.linalg.eigvalsh(R)[0], rel=1e-9)  # rounding


def test_excitation_vanishes_without_input_and_the_floor_freezes_the_estimator():
    n = 3000
    y, phi, _ = arx(n, u=np.zeros(n), seed=1)
    est = pc.RecursiveEstimator(4, excitation_floor=1e-3, p_max=np.inf)
    run(est, y, phi)
    # u = 0: the b-directions get exactly nothing; the eigen-solver's rounding is
    # eps * |R| (|R| ~ 1 for the normalised regressor)
    assert est.excitation < 1e-12
    # the b-estimates never move (no information reaches them; exactly theta0 = 0) ...
    np.testing.assert_array_equal(est.theta[2:], 0.0)
    # ... and P_bb winds up only during the start grace (the monitor starts at ten times the
    # floor and decays to it over ln(10) windows of 100 samples: P0 lambda^-230 = 1.0e5,
    # measured 1.008e5), then the estimator is frozen; without the floor it reaches 1.2e17
    assert np.max(np.diag(est.P)[2:]) < 1e6


# -- the regulator's engines -----------------------------------------------------------------------

ENGINE_METHODS = [dict(), dict(forgetting="exponential"), dict(forgetting="directional"),
                  dict(estimator="kalman"), dict(estimator="gradient"),
                  dict(excitation_floor=3e-7), dict(leakage=0.05),
                  dict(reset_threshold=3e-6, reset_time=0.1),
                  dict(forgetting="exponential", forgetting_factor=0.995, dead_zone=2e-6,
                       excitation_floor=1e-7, leakage=0.01, reset_threshold=3e-6)]


def _scenario(**kw):
    st = pc.STRSettings.default(P_ACT, **kw)
    return pc.Scenario(P_ACT, t_end=12.0, schedule=StepChange(P_ACT, at=4.0, Cm=0.5, D=0.5),
                       noise_std=1e-6, settings=st, name=str(kw))


#: 1e-12 of each signal's peak, as in test_compiled.py: the same arithmetic in another order
#: (measured 1e-15..2e-14 for every method here)
RTOL = 1e-12


def _assert_same(a, b, keys, where):
    for key in keys:
        x, y = np.asarray(a[key]), np.asarray(b[key])
        assert np.max(np.abs(x - y)) <= RTOL * max(np.max(np.abs(y)), 1e-300), (where, key)


@needs_numba
@pytest.mark.parametrize("kw", ENGINE_METHODS, ids=str)
def test_sampled_engine_compiled_equals_numpy_for_every_method(kw):
    sc = _scenario(**kw)
    a = simulate_batch([sc], "str", backend="numba")[0]
    b = simulate_batch([sc], "str", backend="numpy")[0]
    _assert_same(a, b, ("y", "V", "V_cmd", "theta", "P_trace", "e"), sc.name)


@needs_numba
@pytest.mark.parametrize("kw", ENGINE_METHODS, ids=str)
def test_digital_str_compiled_equals_numpy_for_every_method(kw):
    sc = _scenario(**kw)
    runs = [simulate_digital(sc, controller=pc.DigitalSTR(P_ACT, sc.dt, sc.str_settings,
                                                          backend=b)) for b in ("numba", "numpy")]
    a, b = ({k: getattr(r, k) for k in ("y", "V", "theta", "P_trace", "e")} for r in runs)
    _assert_same(a, b, ("y", "V", "theta", "P_trace", "e"), sc.name)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_a_batch_of_mixed_estimators_equals_single_runs(backend):
    if backend == "numba" and getattr(compiled, "TURNED_OFF", False):
        pytest.skip("run with --without-numba")
    scs = [_scenario(**kw) for kw in ENGINE_METHODS[:6]]
    batch = simulate_batch(scs, "str", backend=backend)
    for sc, b in zip(scs, batch):
        _assert_same(b, simulate_batch([sc], "str", backend=backend)[0], ("y", "theta", "e"),
                     sc.name)


def test_default_settings_take_the_bounded_trace_step():
    st = pc.STRSettings.default(P_ACT)
    est = SampledEstimator(st, 0.01)
    assert est.plain
    rng = np.random.default_rng(0)
    th, P = st.scaled(st.theta0), st.p0 * np.eye(4)
    aux = est.initial_aux()
    for _ in range(50):
        phi, z = rng.standard_normal(4), rng.standard_normal()
        a = est.step(th, P, aux, phi, z)
        b = K.rls_step(th, P, phi, z, 0.01, st.beta, st.p_max, est.lo, est.up, st.normalize)
        # the same operations but P phi (BLAS here, a scalar loop there): a few ulps of the
        # largest entry, 1e-14 of it is 45 ulps
        for x, y in zip(a[:2], b[:2]):
            np.testing.assert_allclose(x, y, rtol=0, atol=1e-14 * np.abs(y).max())
        if compiled.AVAILABLE:  # the compiled run of the same source: bit for bit
            ec = est.constants()[0]
            thn, Pn, rows = np.empty(4), np.empty((4, 4)), est.pack_aux(aux, 1)[0]
            e = compiled._estimate(ec, th, P, phi, z, 0.01, est.lo, est.up, est.beta, est.p_max,
                                   st.normalize, 0.0, rows, thn, Pn, np.empty(4),
                                   np.empty((4, 4)))
            assert e == a[2]
            np.testing.assert_array_equal(thn, a[0])
            np.testing.assert_array_equal(Pn, a[1])
        th, P, aux = a[0], a[1], a[3]


@pytest.mark.parametrize("kw", ENGINE_METHODS[:5], ids=str)
def test_every_method_keeps_the_loop_healthy_after_a_jump(kw):
    sc = pc.Scenario(P_ACT, t_end=40.0, schedule=StepChange(P_ACT, at=10.0, Cm=0.4),
                     settings=pc.STRSettings.default(P_ACT, **kw))
    res = pc.simulate(sc, "str")
    assert res.metrics["theta_within_bounds"] == 1.0 and res.metrics["P_bounded"] == 1.0
    # README's study: 1.5-18% for the five methods after Cm x 0.4 (the gradient worst);
    # 25% separates "follows the jump" from "lost"
    assert res.metrics["rms_err_after_rel"] < 0.25


def test_the_excitation_floor_stops_the_walk_a_dead_zone_only_slows():
    # the README's no-excitation case: constant set point, 1 um of noise (every 50 ms), 10 minutes
    def drift(**kw):
        sc = pc.Scenario(P_ACT, t_end=600.0, noise_dt=0.05, noise_std=1e-6,
                         reference=ConstantReference(1e-4),
                         settings=pc.STRSettings.default(P_ACT, **kw))
        res = pc.simulate(sc, "str")
        i = np.searchsorted(res.time, 60.0)
        track = np.sqrt(np.mean((res.y - res.r)[i:] ** 2))
        return abs(res.theta[0, -1] / res.theta[0, i] - 1), track

    plain, floor, dz = drift(), drift(excitation_floor=3e-7), drift(dead_zone=2e-6)
    # measured a1 drift from 1 to 10 minutes: 27% plain, 0.3% dead zone, below 0.05% with the
    # floor; 10% and 2% separate "walks" from "stays"
    assert plain[0] > 0.1
    assert floor[0] < 0.02 and dz[0] < 0.02
    # the floor keeps the set point as well as plain LS (measured RMS 0.117% and 0.120% of it),
    # the dead zone leaves twice that (0.26%): errors within it are never corrected
    assert floor[1] < 1.2 * plain[1] and dz[1] > 1.5 * floor[1]


def test_a_change_at_a_constant_set_point_excites_the_frozen_estimator():
    # Cm x0.6 at 2 min under a constant set point: the change's own transient lifts the
    # excitation above the floor and the estimator follows
    st = pc.STRSettings.default(P_ACT, excitation_floor=3e-7)
    sc = pc.Scenario(P_ACT, t_end=300.0, noise_dt=0.05, noise_std=1e-6, settings=st,
                     reference=ConstantReference(1e-4), schedule=StepChange(P_ACT, at=120.0, Cm=0.6))
    res, fixed = pc.simulate(sc, "str"), pc.simulate(sc, "fixed")
    late = res.time > 180.0
    err = np.sqrt(np.mean((res.y - res.r)[late] ** 2))
    # measured 0.26% of the set point (the fixed law: 25%; without the floor 0.28%); 1% is the
    # noise-free README bound of the set-point tests
    assert err < 0.01 * 1e-4
    assert np.sqrt(np.mean((fixed.y - fixed.r)[late] ** 2)) > 10 * err


# -- the continuous-time block ---------------------------------------------------------------------

@pytest.mark.parametrize("kw", [dict(forgetting="exponential"), dict(estimator="kalman"),
                                dict(estimator="gradient"), dict(excitation_floor=3e-7),
                                dict(leakage=0.01)], ids=str)
def test_continuous_block_integrates_every_method_like_the_sampled_engine(kw):
    sc = pc.scenarios.paper(t_end=8.0, settings=pc.STRSettings.default(P_ACT, **kw))
    a = pc.simulate(sc, "str", engine="interconnect")
    b = pc.simulate(sc, "str")
    d = np.sqrt(np.mean((b.y - np.interp(b.time, a.time, a.y)) ** 2))
    # ZOH at 10 ms against BDF: measured 0.28-0.33% of the amplitude for every method (0.29% for
    # the default, README); 1% leaves room for the solver's tolerance
    assert d < 0.01 * sc.reference_amplitude


@pytest.mark.parametrize("kw, match", [
    (dict(forgetting="directional"), "forgetting='directional' has no continuous-time form"),
    (dict(reset_threshold=1e-6), r"covariance resetting \(reset_threshold=1e-06 m\) is an event"),
    (dict(forgetting_factor=0.99), "forgetting_factor=0.99 is per sample"),
])
def test_continuous_block_refuses_what_it_cannot_integrate(kw, match):
    with pytest.raises(ValueError, match=match):
        estimator_block(pc.STRSettings.default(P_ACT, **kw))


def test_estimator_block_enable_reset_and_excitation_signals():
    import control as ct

    st = pc.STRSettings.default(P_ACT)
    blk = estimator_block(st, enable_input=True, reset_input=True, excitation_output=True)
    assert blk.input_labels == ["y_f", "V", "enable", "reset"]
    assert blk.output_labels[-1] == "excitation" and blk.nstates == 28
    plain = estimator_block(st)
    assert plain.nstates == 18 and plain.input_labels == ["y_f", "V"]
    T = np.linspace(0.0, 4.0, 401)
    V = 0.3 * np.sin(2.0 * T) + 0.2 * np.sin(0.7 * T)  # two sines: all four directions excited
    y = 1e-4 * np.sin(2.0 * T - 0.5) + 0.5e-4 * np.sin(0.7 * T - 0.2)
    on, off = np.ones_like(T), np.zeros_like(T)
    moving = ct.input_output_response(blk, T, [y, V, on, off])
    frozen = ct.input_output_response(blk, T, [y, V, off, off])
    th0 = st.theta0
    assert np.max(np.abs(moving.outputs[0] / th0[0] - 1)) > 0.05  # it adapts (measured -53%)
    # enable = 0: every derivative of the estimates and P is exactly 0, so theta0 exactly (one
    # rounding of the scaling to SI units)
    np.testing.assert_allclose(frozen.outputs[:4, -1], th0, rtol=1e-15)
    # a reset pulse from 3 s on brings them back: the deviation decays as e^(-200 t), down to
    # the solver's absolute tolerance (solve_ivp's default atol 1e-6 on order-one states;
    # measured 7e-10 relative)
    pulse = (T >= 3.0).astype(float)
    reset = ct.input_output_response(blk, T, [y, V, on, pulse])
    np.testing.assert_allclose(reset.outputs[:4, -1], th0, rtol=1e-6)
    # the excitation: an eigenvalue of a PSD matrix, positive with two sines (measured 5e-7)
    assert np.all(moving.outputs[5] >= 0.0) and moving.outputs[5][-1] > 0.0


# -- DigitalSTR ------------------------------------------------------------------------------------

def test_digital_str_freeze_unfreeze_reset_and_excitation():
    d = pc.DigitalSTR(P_ACT, 0.01)
    th0 = d.theta
    for k in range(300):
        d.step(1e-4 * math.sin(0.02 * k), 1e-4 * math.sin(0.02 * k + 0.3))
    assert d.excitation > 0.0
    d.freeze()
    assert d.enabled is False
    with pytest.warns(DeprecationWarning, match="enabled"):
        assert d.enable is False
    th, P = d.theta, d.P
    for k in range(300, 400):
        d.step(1e-4 * math.sin(0.02 * k), 1e-4 * math.sin(0.02 * k + 0.3))
    np.testing.assert_array_equal(d.theta, th)
    np.testing.assert_array_equal(d.P, P)
    d.unfreeze()
    d.step(2e-4, 1e-4)
    assert not np.array_equal(d.theta, th)
    d.reset()
    np.testing.assert_array_equal(d.theta, th0)
    assert d.excitation == 0.0


def test_digital_str_state_holds_the_reset_counter_and_monitor_when_they_matter():
    from polyctl.regulator.digital import AUX_STATE_NAMES, GATE_STATE_NAMES, STATE_NAMES

    assert pc.DigitalSTR(P_ACT, 0.01).state_names == STATE_NAMES + GATE_STATE_NAMES
    ungated = pc.STRSettings.default(P_ACT, outlier_gate=0.0)
    assert pc.DigitalSTR(P_ACT, 0.01, ungated).state_names == STATE_NAMES
    d = pc.DigitalSTR(P_ACT, 0.01, pc.STRSettings.default(P_ACT, excitation_floor=1e-7))
    assert d.state_names == STATE_NAMES + GATE_STATE_NAMES + AUX_STATE_NAMES
    for k in range(200):
        d.step(1e-6 * k, 1e-5)
    x = d.state
    V1 = d.step(3e-4, 1e-5)
    d.state = x
    assert d.step(3e-4, 1e-5) == V1


# -- settings -----------------------------------------------------------------------------------------

@pytest.mark.parametrize("kw, exc, match", [
    (dict(estimator="lms"), ValueError, r"unknown estimator 'lms'; valid: \['gradient', 'kalman'"),
    (dict(forgetting="none"), ValueError, r"unknown forgetting 'none'"),
    (dict(forgetting_factor=1.5), ValueError, r"forgetting_factor must be in \(0, 1\] \[1 per"),
    (dict(process_noise=-1.0), ValueError, r"process_noise must be >= 0 \[1/s\], got -1.0"),
    (dict(gradient_gain=0.0), ValueError, r"gradient_gain must be > 0 \[1/s\], got 0.0"),
    (dict(reset_threshold=-1e-6), ValueError, r"reset_threshold must be >= 0 \[m\]"),
    (dict(reset_time=0.0), ValueError, r"reset_time must be > 0 \[s\]"),
    (dict(leakage=-0.1), ValueError, r"leakage must be >= 0 \[1/s\]"),
    (dict(excitation_floor=1.0), ValueError, r"excitation_floor must be < 1 \[1\]"),
    (dict(excitation_window=0.0), ValueError, r"excitation_window must be > 0 \[s\]"),
])
def test_settings_name_the_argument_unit_and_value(kw, exc, match):
    with pytest.raises(exc, match=match):
        pc.STRSettings.default(P_ACT, **kw)


def test_a_gradient_step_too_long_for_the_sample_time_is_refused():
    st = pc.STRSettings.default(P_ACT, estimator="gradient", gradient_gain=100.0)
    with pytest.raises(ValueError, match=r"gradient_gain \* dt must be < 2"):
        pc.DigitalSTR(P_ACT, 0.05, st)


@pytest.mark.parametrize("kw, match", [
    (dict(method="lms"), "unknown method 'lms'"),
    (dict(forgetting_factor=0.0), r"forgetting_factor must be > 0"),
    (dict(P0=-1.0), "P0 must be positive"),
    (dict(theta0=[1.0, 2.0]), "theta0 must be a number or 4 numbers"),
    (dict(leakage=1.0), r"leakage must be < 1"),
    (dict(p_max=1.0), r"p_max=1.0 must be >= tr P0"),
])
def test_recursive_estimator_arguments_are_checked(kw, match):
    with pytest.raises((ValueError, TypeError), match=match):
        pc.RecursiveEstimator(4, **kw)


def test_recursive_estimator_takes_any_number_of_parameters():
    rng = np.random.default_rng(7)
    true = rng.standard_normal(7)
    est = pc.RecursiveEstimator(7, forgetting_factor=1.0)
    for _ in range(200):
        phi = rng.standard_normal(7)
        est.step(phi @ true, phi)
    # noise-free regression, P0 = 1e4: the prior's pull is 1/(1e4 * 200 samples) ~ 1e-6 relative
    np.testing.assert_allclose(est.theta, true, rtol=1e-5, atol=1e-5)
    with pytest.raises(ValueError, match="phi must have 7 entries"):
        est.step(1.0, np.ones(6))
