"""Fit of the Duhem hysteresis element from the hysteresis-free and the measured displacement."""

import control as ct
import numpy as np
import pytest

import polyctl as pc
from polyctl.identify.hysteresis import _pieces, _unit_offset
from polyctl.model.hysteresis import Hysteresis
from polyctl.regulator.compensation import HysteresisCompensator

P = pc.ActuatorParams.paper()
AMP = 1e-4  # [m] amplitude of u


def sine_u(dt, periods, amp=AMP):
    """A 0.1 Hz sine of ``periods`` periods sampled at ``dt`` [s]."""
    t = np.arange(0.0, 10.0 * periods, dt)
    return amp * np.sin(2 * np.pi * 0.1 * t)


def noisy(H, u, seed, level=0.01):
    """``H.apply(u)`` with white noise of std ``level`` times the peak of ``|y|``."""
    y = H.apply(u)
    return y + level * np.max(np.abs(y)) * np.random.default_rng(seed).standard_normal(u.size)


def family():
    """(beta, stroke/AMP): the four corners of beta in [0.05, 0.4] x stroke in [0.2, 2] AMP,
    and 10 seeded sets log-uniform inside."""
    sets = [(0.05, 0.2), (0.05, 2.0), (0.4, 0.2), (0.4, 2.0)]
    r = np.random.default_rng(2026)
    for _ in range(10):
        sets.append((float(np.exp(r.uniform(np.log(0.05), np.log(0.4)))),
                     float(np.exp(r.uniform(np.log(0.2), np.log(2.0))))))
    return sets


def test_the_unit_offset_is_the_element():
    t = np.arange(0.0, 30.0, 0.01)
    u = AMP * (np.sin(0.7 * t) + 0.3 * np.sin(2.9 * t))  # many reversals, minor loops
    u[100:120] = u[100]                                   # and a plateau
    H = Hysteresis(1e-5, 5e-5)
    pieces = _pieces(u)
    g, h = _unit_offset(u, pieces, np.array(H.alpha), derivative=True)
    # the same exact steps composed along each monotone piece: equal to rounding (1e-15 of
    # the width per step over a few thousand steps)
    assert np.max(np.abs(u - H.width * g - H.apply(u))) < 1e-12 * H.width
    # dg/dalpha against a central difference (step 1e-6 relative: truncation ~1e-12,
    # rounding ~1e-10 of g's scale)
    da = 1e-6 * H.alpha
    fd = (_unit_offset(u, pieces, np.array(H.alpha + da))
          - _unit_offset(u, pieces, np.array(H.alpha - da))) / (2 * da)
    assert np.max(np.abs(h - fd)) < 1e-6 * np.max(np.abs(h))


def test_noise_free_data_give_the_element_back_exactly():
    H = Hysteresis(1.3e-5, 6e-5)
    u = sine_u(0.01, 3)
    fit = pc.identify.fit_hysteresis(u, H.apply(u))
    assert fit.success, fit.message
    # no noise: the minimum is exact, found to the solver's 1e-12 tolerances
    assert abs(fit.width / H.width - 1) < 1e-8
    assert abs(fit.stroke / H.stroke - 1) < 1e-8
    assert fit.loop_fraction > 1 - 1e-12
    assert isinstance(fit.hysteresis, Hysteresis)
    # a start given and a start from the grid reach the same minimum
    again = pc.identify.fit_hysteresis(u, H.apply(u), initial=(2e-5, 2e-4))
    assert abs(again.width / H.width - 1) < 1e-8


def test_the_family_is_recovered_within_2_percent_from_1_percent_noise():
    # a laser at 1 kHz over 5 periods of a 0.1 Hz sine (50000 samples), noise std 1% of the
    # peak of y
    u = sine_u(0.001, 5)
    errs = []
    for i, (beta, s) in enumerate(family()):
        H = Hysteresis(beta * s * AMP, s * AMP)
        fit = pc.identify.fit_hysteresis(u, noisy(H, u, seed=i))
        assert fit.success, (beta, s, fit.message)
        ew, es = fit.width / H.width - 1, fit.stroke / H.stroke - 1
        errs.append((abs(ew), abs(es)))
        # the target: 2%. The fit's own standard errors over the family are 0.05-1.4% (the
        # largest at the corner beta 0.05, stroke 0.2 AMP, where the width is the noise's std;
        # below 0.6% elsewhere), so 2% is >3 SE but at that corner (1.4 SE)
        assert abs(ew) < 0.02 and abs(es) < 0.02, (beta, s, ew, es)
        # and the standard errors are honest: every error within 4 of them (14 sets: a
        # normal error beyond 4 SE has odds 1e-4 each)
        assert abs(ew) < 4 * fit.rel_std_errors["width"], (beta, s, ew, fit.rel_std_errors)
        assert abs(es) < 4 * fit.rel_std_errors["stroke"], (beta, s, es, fit.rel_std_errors)
    e = np.array(errs)
    # measured: max 0.62% (width), 0.75% (stroke); mean 0.15%, 0.20%
    assert e.max() < 0.01


def test_the_fitted_inverse_cuts_the_hysteresis_error_as_the_true_one():
    # an open-loop record: a voltage sine through the actuator's model gives u
    # (linear_displacement), the element and 1% noise give y, at the loop's 10 ms
    dt = 0.01
    t = np.arange(0.0, 30.0, dt)
    u = pc.identify.linear_displacement(P, t, AMP / P.dc_gain * np.sin(2 * np.pi * 0.1 * t))
    H = Hysteresis.illustrative(AMP)
    fit = pc.identify.fit_hysteresis(u, noisy(H, u, seed=3))
    assert fit.success, fit.message

    def sine(tt):
        return AMP * np.sin(2 * np.pi * 0.1 * np.asarray(tt, float))

    base = pc.Scenario(P, t_end=30.0, reference=sine)
    hy = base.replace(hysteresis=H)

    def make():
        return pc.DigitalSTR(P, dt=dt, adapt=False)

    free = pc.simulate(base, controller=make(), engine="digital")
    late = free.time >= 10.0  # after the first period

    def err(controller):
        res = pc.simulate(hy, controller=controller, engine="digital")
        return float(np.sqrt(np.mean((res.y - free.y)[late] ** 2)))

    plain = err(make())
    true = err(HysteresisCompensator(make(), H))
    fitted = err(HysteresisCompensator(make(), fit.hysteresis))
    # the fitted element is off by 0.3% in width (0.015 um of its 5 um) and 0.1% in stroke
    # (standard errors 0.3%, 0.7%), small against the 0.61 um of hysteresis error the true
    # inverse leaves (the loop's own lag): within 5% of the true reduction (measured 7.63x
    # against 7.67x)
    assert plain / fitted > 0.95 * (plain / true)
    assert plain / true > 5.0  # and the inverse does matter (test_hysteresis: 7.7x)


def test_the_linear_displacement_of_an_lti_model_is_that_of_the_actuator():
    t = np.arange(0.0, 20.0, 0.01)
    V = np.sin(2 * np.pi * 0.1 * t)
    u1 = pc.identify.linear_displacement(P, t, V)
    u2 = pc.identify.linear_displacement(pc.modal_plant(P, n_modes=40), t, V)
    # both exact ZOH samplings of the same 40-mode plant: equal to rounding of the
    # eigen-decomposition (1e-9 relative is far above it)
    assert np.max(np.abs(u1 - u2)) < 1e-9 * np.max(np.abs(u1))
    Gd = ct.c2d(pc.modal_plant(P, n_modes=40), 0.01, "zoh")
    u3 = pc.identify.linear_displacement(Gd, t, V)
    assert np.max(np.abs(u3 - u1)) < 1e-9 * np.max(np.abs(u1))
    with pytest.raises(ValueError, match="t must be uniform"):
        pc.identify.linear_displacement(pc.modal_plant(P, n_modes=4), np.r_[t[:5], 1.0], V[:6])
    with pytest.raises(TypeError, match="model must be an ActuatorParams"):
        pc.identify.linear_displacement("plant", t, V)


# -- honest failure ---------------------------------------------------------------------------
def test_a_monotone_u_is_refused():
    u = np.linspace(0.0, AMP, 500)
    H = Hysteresis(1e-5, 5e-5)
    with pytest.raises(ValueError, match="u has no reversal: it rises"):
        pc.identify.fit_hysteresis(u, H.apply(u))
    with pytest.raises(ValueError, match="u has no reversal: it falls"):
        pc.identify.fit_hysteresis(-u, H.apply(-u))
    with pytest.raises(ValueError, match="u must move"):
        pc.identify.fit_hysteresis(np.full(50, 1e-5), np.full(50, 1e-5))


def test_a_loop_below_the_noise_is_not_resolved():
    u = sine_u(0.001, 5)
    noise = 0.01 * AMP
    for H in (Hysteresis(0.2 * noise, 0.2 * AMP), None):  # a fifth of the noise; none at all
        y = noisy(H, u, seed=7) if H is not None else u + noise * np.random.default_rng(
            7).standard_normal(u.size)
        fit = pc.identify.fit_hysteresis(u, y)
        assert not fit.success
        assert "the loop is not resolved" in fit.message
        assert "not resolved" in repr(fit)
        with pytest.raises(ValueError, match="the loop is not resolved"):
            pc.identify.fit_hysteresis(u, y, bad_fit="raise")
    # twice the noise passes (the loop's height is 4 noise std)
    fit = pc.identify.fit_hysteresis(u, noisy(Hysteresis(2 * noise, 0.2 * AMP), u, seed=7))
    assert fit.success, fit.message


def test_a_stroke_far_beyond_the_range_of_u_determines_only_beta():
    u = sine_u(0.01, 3)
    H = Hysteresis(0.1 * 50 * AMP, 50 * AMP)  # stroke 50x the amplitude of u
    fit = pc.identify.fit_hysteresis(u, noisy(H, u, seed=1))
    assert not fit.success
    assert "determine only beta" in fit.message
    # the stroke's standard error says it (measured 15%), beta's is small (measured 0.2%)
    assert fit.rel_std_errors["stroke"] > 0.1
    assert fit.rel_std_errors["beta"] < 0.01
    assert abs(fit.beta / H.beta - 1) < 3 * fit.rel_std_errors["beta"]


def test_noise_in_u_fails_the_fit_by_name():
    u = sine_u(0.001, 5)
    H = Hysteresis(1e-5, 5e-5)
    y = noisy(H, u, seed=0)
    for level, ok in ((3e-5, True), (1e-4, False), (1e-2, False)):
        un = u + level * AMP * np.random.default_rng(1).standard_normal(u.size)
        fit = pc.identify.fit_hysteresis(un, y)
        # noise of 1e-4 of the amplitude biases the stroke by 9% with a standard error of
        # 0.1% (measured): the jitter check must catch it; 3e-5 biases it by 0.8% (passes)
        assert fit.success is ok, (level, fit.message)
        assert ("u is noisy" in fit.message) is (not ok)
        if ok:
            assert abs(fit.stroke / H.stroke - 1) < 0.02
    # a clean sine and the actuator's own response lose less than 0.1% of their path
    assert pc.identify.hysteresis.jitter_share(u) < 1e-3
    t = np.arange(0.0, 30.0, 0.01)
    assert pc.identify.hysteresis.jitter_share(
        pc.identify.linear_displacement(P, t, np.sin(2 * np.pi * 0.1 * t))) < 1e-3


def test_bad_input_is_refused_naming_the_argument():
    u = sine_u(0.01, 2)
    y = Hysteresis(1e-5, 5e-5).apply(u)
    fit = pc.identify.fit_hysteresis
    with pytest.raises(ValueError, match="y must have the shape of u"):
        fit(u, y[:-1])
    bad = y.copy()
    bad[3] = np.nan
    with pytest.raises(ValueError, match=r"y must be finite \[m\]: y\[3\]"):
        fit(u, bad)
    with pytest.raises(ValueError, match=r"u must be finite \[m\]"):
        fit(np.r_[np.inf, u[1:]], y)
    with pytest.raises(ValueError, match="at least MIN_SAMPLES=10 samples"):
        fit(u[:9], y[:9])
    with pytest.raises(ValueError, match="u must be 1-D"):
        fit(u.reshape(2, -1), y.reshape(2, -1))
    with pytest.raises(ValueError, match="y in mm and u in m"):
        fit(u, 1e3 * y)
    with pytest.raises(ValueError, match="opposite sign conventions"):
        fit(u, -y)
    with pytest.raises(ValueError, match=r"weights must be finite and >= 0 \[1/m\]"):
        fit(u, y, weights=-1.0)
    with pytest.raises(ValueError, match="width/stroke must be below 1/2"):
        fit(u, y, initial=(3e-5, 5e-5))
    with pytest.raises(TypeError, match="initial must be a Hysteresis or a pair"):
        fit(u, y, initial=3.0)
    with pytest.raises(ValueError, match="bad_fit"):
        fit(u, y, bad_fit="ignore")


def test_weights_leave_samples_out_and_plot_draws_the_loop():
    u = sine_u(0.01, 3)
    H = Hysteresis(1e-5, 5e-5)
    y = H.apply(u)
    y[:50] += 5e-6  # a disturbed start
    w = np.ones(u.size)
    w[:50] = 0.0
    fit = pc.identify.fit_hysteresis(u, y, weights=w)
    assert abs(fit.width / H.width - 1) < 1e-8  # the rest is exact: as noise-free
    ax = fit.plot()
    assert [ln.get_label() for ln in ax.get_lines()] == ["measured", "fitted element", "y = u"]
    with pytest.raises(TypeError, match="ax must be matplotlib Axes"):
        fit.plot(ax=3)


def test_absolute_sigma_gives_the_standard_errors_of_the_noise_given():
    u = sine_u(0.01, 3)
    sigma = 1e-6  # [m]
    y = Hysteresis(1e-5, 5e-5).apply(u) + sigma * np.random.default_rng(0).standard_normal(u.size)
    scatter = pc.identify.fit_hysteresis(u, y)
    given = pc.identify.fit_hysteresis(u, y, weights=1 / sigma, absolute_sigma=True)
    assert given.width == scatter.width
    # the two differ by the residual's RMS against sigma: 3000 samples scatter it by
    # 1/sqrt(2 * 3000) = 1.3%; 5% is 4 of that
    for k in ("width", "stroke", "beta"):
        assert given.rel_std_errors[k] == pytest.approx(scatter.rel_std_errors[k], rel=0.05)
    twice = pc.identify.fit_hysteresis(u, y, weights=0.5 / sigma, absolute_sigma=True)
    assert twice.rel_std_errors["width"] == pytest.approx(2 * given.rel_std_errors["width"])
