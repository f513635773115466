"""Tests for cosim.control.wave against independent truth.

IPESH matrices are computed here with scipy.linalg.expm of a block matrix, not by
the module. The plant is the robot joint x' = u, y = 0.3413 x. The controller is
the passive PI with A=0, B=1, C=32.1, D=8.2.
"""
import numpy as np
import pytest
from scipy.linalg import expm

from cosim.control.wave import (ControllerSide, PlantSide, WaveReceiver, channel_energy, controller_solve,
                        direction_energy, plant_solve, scatter, unscatter)

CP, CC, DC = 0.3413, 32.1, 8.2


def ipesh(A, B, C, D, T):
    """ZOH input + output averaged over the step: (Phi, Gamma, Cd, Dd).

    expm([[A, I, 0], [0, 0, I], [0, 0, 0]] T) = [[e^AT, F1, F2], ...],
    F1 = int_0^T e^As ds and F2 = int_0^T (T-s) e^As ds. Then
    y_avg = (C F1 / T) x + (D + C F2 B / T) u.
    """
    A, B, C, D = (np.atleast_2d(np.asarray(m, float)) for m in (A, B, C, D))
    n = A.shape[0]
    M = np.zeros((3 * n, 3 * n))
    M[:n, :n], M[:n, n:2 * n], M[n:2 * n, 2 * n:] = A, np.eye(n), np.eye(n)
    E = expm(M * T)
    F1, F2 = E[:n, n:2 * n], E[:n, 2 * n:]
    return tuple(float(m.item()) for m in (E[:n, :n], F1 @ B, C @ F1 / T, D + C @ F2 @ B / T))


def models(T):
    return ipesh(0, 1, CP, 0, T), ipesh(0, 1, CC, DC, T)


def test_ipesh_helper_matches_closed_form_for_integrators():
    T = 0.013
    (pP, pG, pC, pD), (cP, cG, cC, cD) = models(T)
    assert (pP, pG, pC) == pytest.approx((1.0, T, CP)) and pD == pytest.approx(CP * T / 2)
    assert (cP, cG, cC) == pytest.approx((1.0, T, CC)) and cD == pytest.approx(DC + CC * T / 2)


# ---------------------------------------------------------------- (a) lossless transform
def test_scatter_is_lossless_and_invertible():
    rng = np.random.default_rng(1)
    f, eff, b = rng.normal(size=1000) * 5, rng.normal(size=1000) * 5, rng.uniform(0.01, 100, 1000)
    for i in range(1000):  # scalar path
        u, v = scatter(f[i], eff[i], b[i])
        assert u * u - v * v == pytest.approx(2 * f[i] * eff[i], rel=1e-12, abs=1e-12)
        assert unscatter(u, v, b[i]) == pytest.approx((f[i], eff[i]), rel=1e-12, abs=1e-12)
    u, v = scatter(f, eff, 3.0)  # array path (MIMO / diagonal)
    np.testing.assert_allclose(u ** 2 - v ** 2, 2 * f * eff, rtol=1e-12, atol=1e-12)


def test_side_blocks_are_lossless_and_solve_their_loops():
    rng = np.random.default_rng(2)
    for _ in range(500):
        b, d, dp = rng.uniform(0.05, 80), rng.uniform(0, 30), rng.uniform(0, 1)
        v_c, r, a, u_p, a_p = rng.normal(size=5) * 3
        e, y_c, u_c = controller_solve(v_c, r, a, d, b)
        assert y_c == pytest.approx(a + d * e, abs=1e-9)            # controller equation holds
        y_hat = r - e                                                 # port flow at controller
        assert (u_c ** 2 - v_c ** 2) / 2 == pytest.approx(y_hat * y_c, abs=1e-9)
        assert (u_c, v_c) == pytest.approx(scatter(y_hat, y_c, b), abs=1e-9)
        tau, y_p, v_p = plant_solve(u_p, a_p, dp, b)
        assert y_p == pytest.approx(a_p + dp * tau, abs=1e-9)
        assert (u_p ** 2 - v_p ** 2) / 2 == pytest.approx(tau * y_p, abs=1e-9)
        assert (u_p, v_p) == pytest.approx(scatter(y_p, tau, b), abs=1e-9)


def test_matched_impedance_makes_controller_side_reflectionless():
    d = 8.5
    outs = [controller_solve(v, 0.3, 1.1, d, d)[2] for v in (-2.0, 0.0, 5.0)]
    assert max(outs) - min(outs) == pytest.approx(0.0, abs=1e-12)   # (b-d)/(b+d) = 0
    b = 2.0
    du = controller_solve(1.0, 0.3, 1.1, d, b)[2] - controller_solve(0.0, 0.3, 1.1, d, b)[2]
    assert du == pytest.approx((b - d) / (b + d))


# ---------------------------------------------------------------- (b) channel energy
def run_channel(mode, rng, n=400, p_drop=0.2, max_delay=8, vary_dt=True):
    """Random integer delays (so packets arrive out of order) and random drops."""
    rx = WaveReceiver(mode)
    w_in = rng.normal(size=n) * rng.uniform(0.1, 5, size=n)
    dt = rng.uniform(0.005, 0.05, size=n) if vary_dt else np.ones(n)
    arrivals = {}
    for j in range(n):
        if rng.random() >= p_drop:
            arrivals.setdefault(j + int(rng.integers(0, max_delay + 1)), []).append(j)
    w_out = np.zeros(n)
    for k in range(n):
        for j in rng.permutation(arrivals.get(k, [])):
            rx.push(w_in[j], seq=int(j), dt=dt[j])
        w_out[k] = rx.pop(dt[k])
    return w_in, w_out, dt, rx


@pytest.mark.parametrize("mode", ["zero", "energy_hold"])
def test_channel_never_outputs_more_energy_than_it_received(mode):
    rng = np.random.default_rng(3)
    for _ in range(200):
        w_in, w_out, dt, rx = run_channel(mode, rng)
        # sum_{k<=N} T_k w_out^2 <= sum_{j<=N} T_j w_in^2 for every prefix N
        assert direction_energy(w_in, w_out, dt).min() >= -1e-9
        assert rx.reservoir >= -1e-9 and rx.e_out <= rx.e_in + 1e-9


def test_zero_fill_uses_each_packet_at_most_once():
    rng = np.random.default_rng(4)
    w_in, w_out, _, _ = run_channel("zero", rng, vary_dt=False)
    used = w_out[w_out != 0.0]
    assert len(set(used.tolist())) == len(used) and set(used.tolist()) <= set(w_in.tolist())


def test_plain_hold_is_not_passive():
    rx = WaveReceiver("hold")
    w_in = np.r_[3.0, np.zeros(9)]
    w_out = np.zeros(10)
    rx.push(3.0, seq=0)
    for k in range(10):  # packets 1..9 lost: hold repeats 3.0 -> energy created
        w_out[k] = rx.pop()
    assert direction_energy(w_in, w_out).min() < 0 and rx.reservoir < 0


def test_receiver_discards_late_and_rescales_for_new_sampling_time():
    rx = WaveReceiver("zero")
    assert rx.push(2.0, seq=5, dt=0.02) and not rx.push(9.0, seq=4) and not rx.push(9.0, seq=5)
    w = rx.pop(dt=0.01)
    assert 0.01 * w * w == pytest.approx(0.02 * 4.0) and rx.pop(0.01) == 0.0


# ---------------------------------------------------------------- closed loop helpers
def wave_loop(b, T, n, r, df=1, db=1, loss=0.0, fill="zero", plant_mode="exact", seed=0, jitter=0):
    """Federate-style loop: each side pops once per step; the network delays/drops packets."""
    rng = np.random.default_rng(seed)
    (pP, pG, pC, pD), (cP, cG, cC, cD) = models(T)
    ctrl, plant = ControllerSide(b, fill), PlantSide(b, fill)
    to_p, to_c = {}, {}
    xp = xc = y_prev = 0.0
    log = np.zeros((n, 6))  # y_avg, r, u_c, u_p, v_p, v_c
    for k in range(n):
        for seq, w in to_c.pop(k, []):
            ctrl.rx.push(w, seq=seq, dt=T)
        e, y_c, u_c = ctrl.step(r[k], cC * xc, cD, dt=T)
        xc = cP * xc + cG * e
        if rng.random() >= loss:
            to_p.setdefault(k + df + int(rng.integers(0, jitter + 1)), []).append((k, u_c))
        for seq, w in to_p.pop(k, []):
            plant.rx.push(w, seq=seq, dt=T)
        a_p, d_p = (pC * xp, pD) if plant_mode == "exact" else (y_prev, 0.0)
        tau, y_port, v_p = plant.step(a_p, d_p, dt=T)
        if rng.random() >= loss:
            to_c.setdefault(k + db + int(rng.integers(0, jitter + 1)), []).append((k, v_p))
        y_prev = pC * xp + pD * tau           # true IPESH average over [t_k, t_k+1)
        xp = pP * xp + pG * tau
        # reconstruct the values actually used (u_p, v_c) from the lossless port relations
        u_p = scatter(y_port, tau, b)[0]
        v_c = scatter(r[k] - e, y_c, b)[1]
        log[k] = y_prev, r[k], u_c, u_p, v_p, v_c
    return log


def sine(T, n, w=0.5):
    return np.sin(w * T * np.arange(n))


# ---------------------------------------------------------------- (c) closed loop with delay + loss
T0 = 0.02
B_MATCH = DC + CC * T0 / 2      # = Dd(T0) = 8.521: controller-side impedance match


@pytest.mark.parametrize("delay", [1, 5, 10])
@pytest.mark.parametrize("b", [2.0, B_MATCH, 20.0])
def test_closed_loop_bounded_and_tracks_with_delay_and_loss(delay, b):
    n = 4000
    r = sine(T0, n)
    for seed in range(3):
        log = wave_loop(b, T0, n, r, df=delay, db=delay, loss=0.1, seed=seed)
        y, err = log[:, 0], log[1000:, 0] - log[1000:, 1]
        assert np.abs(y).max() < 1.6
        assert np.sqrt(np.mean(err ** 2)) < (0.1 if b == B_MATCH else 0.2)
        E = channel_energy(log[:, 2], log[:, 3], log[:, 4], log[:, 5], T0)
        assert E.min() >= -1e-9                      # channel passive along the trajectory


def test_closed_loop_with_jitter_stays_passive_and_energy_hold_beats_zero_fill():
    n = 4000
    r = sine(T0, n)
    rms = {}
    for fill in ("zero", "energy_hold"):
        log = wave_loop(B_MATCH, T0, n, r, df=2, db=2, loss=0.1, fill=fill, jitter=3, seed=7)
        assert channel_energy(log[:, 2], log[:, 3], log[:, 4], log[:, 5], T0).min() >= -1e-9
        assert np.abs(log[:, 0]).max() < 1.6
        rms[fill] = np.sqrt(np.mean((log[1000:, 0] - log[1000:, 1]) ** 2))
    assert rms["energy_hold"] < 0.8 * rms["zero"] and rms["zero"] < 0.3


@pytest.mark.parametrize("b", [1.0, B_MATCH, 50.0])
def test_step_reference_tracked_exactly_in_steady_state(b):
    n = 30000
    log = wave_loop(b, T0, n, np.full(n, 0.7), df=5, db=5)
    assert log[-1, 0] == pytest.approx(0.7, abs=1e-6)   # integral action, no r scaling needed


def test_previous_step_average_shortcut_is_not_passive():
    """Pairing tau(k) with y_avg(k-1) (d_p = 0) puts z^-1 in the plant port: it can diverge."""
    n = 4000
    r = sine(T0, n)
    assert np.abs(wave_loop(50.0, T0, n, r, df=5, db=5, plant_mode="exact")[:, 0]).max() < 1.2
    assert np.abs(wave_loop(50.0, T0, n, r, df=5, db=5, plant_mode="prev")[:, 0]).max() > 1e3


# ------------------------------------------------ (d) zero delay, no loss == direct loop
def direct_loop(T_seq, r, plant_mode):
    xp = xc = y_prev = 0.0
    out = []
    for T, rk in zip(T_seq, r):
        (pP, pG, pC, pD), (cP, cG, cC, cD) = models(T)
        a, d = cC * xc, cD
        a_p, d_p = (pC * xp, pD) if plant_mode == "exact" else (y_prev, 0.0)
        tau = (a + d * (rk - a_p)) / (1 + d * d_p)        # tau = y_c = a + d (r - y_p)
        e = rk - (a_p + d_p * tau)
        out.append((e, tau))
        xc, y_prev, xp = cP * xc + cG * e, pC * xp + pD * tau, pP * xp + pG * tau
    return np.array(out)


def zero_delay_wave_loop(T_seq, r, plant_mode, b):
    """u_p = u_c and v_c = v_p at the same step: solve the (affine) fixed point in v."""
    xp = xc = y_prev = 0.0
    out = []
    for T, rk in zip(T_seq, r):
        (pP, pG, pC, pD), (cP, cG, cC, cD) = models(T)
        a_p, d_p = (pC * xp, pD) if plant_mode == "exact" else (y_prev, 0.0)

        def loop(v):
            e, y_c, u_c = controller_solve(v, rk, cC * xc, cD, b)
            return plant_solve(u_c, a_p, d_p, b)[2]
        f0 = loop(0.0)
        v = f0 / (1.0 - (loop(1.0) - f0))
        e, y_c, u_c = controller_solve(v, rk, cC * xc, cD, b)
        tau, y_p, v_p = plant_solve(u_c, a_p, d_p, b)
        assert v_p == pytest.approx(v, abs=1e-9)
        out.append((e, tau))
        xc, y_prev, xp = cP * xc + cG * e, pC * xp + pD * tau, pP * xp + pG * tau
    return np.array(out)


@pytest.mark.parametrize("plant_mode", ["exact", "prev"])
@pytest.mark.parametrize("b", [0.3, B_MATCH, 40.0])
def test_zero_delay_no_loss_equals_direct_loop(plant_mode, b):
    rng = np.random.default_rng(5)
    n = 600
    T_seq = rng.choice([0.005, 0.01, 0.02, 0.04], size=n)       # sampling-rate adaptation
    r = np.cumsum(rng.normal(size=n)) * 0.05
    np.testing.assert_allclose(zero_delay_wave_loop(T_seq, r, plant_mode, b),
                               direct_loop(T_seq, r, plant_mode), rtol=1e-9, atol=1e-9)
