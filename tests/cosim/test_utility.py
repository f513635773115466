"""The utility function U(z) = RMS_continuous / RMS_discrete(T) (cosim.control.utility, eq. 13).

Independent truths:
* RMS_discrete: a Monte-Carlo simulation of the sampled-data loop, vectorised over many
  independent realisations: the plant integrated in exact sub-steps with white-noise
  increments, the controller's continuous dynamics in sub-steps with its output averaged
  over the step by the trapezoid rule (exact: x_c is linear over a step with e held) —
  no IPESH formula, no Van Loan, no Lyapunov equation. Its 4σ interval must hold the
  Lyapunov value.
* RMS_continuous of the paper's loop in closed form: with Ap = 0, Bp = 1, e = −Cp x_p,
  eq. 10 gives P12 = 0, P11 = Q/(2 Cp Dc): RMS_y = sqrt(Q Cp / (2 Dc)) (independent of Cc).
* The stability limit of the sampled loop (Jury): det Φ_cl = 1 − Cp Dc T + Cp Cc T²/2 < 1
  and 1 + det + tr = 4 − 2 Cp Dc T > 0, so T_stab = min(2 Dc/Cc, 2/(Cp Dc)) = 2 Dc/Cc.
"""

import math
import time

import numpy as np
import pytest

from cosim.errors import ConfigError
from cosim.scenario.loading import parse_experiment
from cosim.control.sampled_loop import continuous_rms, discrete_rms
from cosim.control.utility import LoopUtility, concavity, utility
from cosim.analysis.utilities import loop_utility, plot_utility, utilities, utility_table

Cp, Cc, Dc = 0.3413, 32.1, 8.2
PLANT = ([[0.0]], [[1.0]], [[Cp]], [[0.0]], [[1.0]])
PI = ([[0.0]], [[1.0]], [[Cc]], [[Dc]])
PERIODS = [0.002, 0.0087, 0.0125, 0.02, 0.05, 0.1]


@pytest.fixture(scope="module")
def paper():
    return LoopUtility(PLANT, PI)


def monte_carlo_rms(a, b, c, bw, kc, dc, T, Q=1.0, N=10000, M=4, burn=4.0, window=4.0, held=False, seed=0):
    """(RMS of y at the sampling instants, its standard error): scalar plant
    x' = a x + b u + bw w, y = c x, PI controller kc/s + dc, e = −y, u the controller's
    output averaged over the step and held; w continuous white noise of PSD Q (or, held,
    a value of variance Q/T held over the step)."""
    rng = np.random.default_rng(seed)
    h = T / M
    ea = math.exp(a * h)
    f1 = (ea - 1) / a if a else h  # ∫0^h e^{as} ds
    mid = math.exp(a * h / 2) * bw * math.sqrt(Q * h)  # noise increment over a sub-step, midpoint rule
    xp, xc = np.zeros(N), np.zeros(N)
    n_burn, n_win = round(burn / T), round(window / T)
    acc = np.zeros(N)
    for k in range(n_burn + n_win):
        y = c * xp
        if k >= n_burn:
            acc += y * y
        e = -y
        # controller x_c' = e, output kc x_c + dc e, averaged over the step (trapezoid per sub-step)
        avg = np.zeros(N)
        for _ in range(M):
            x_next = xc + h * e
            avg += (xc + x_next) / 2
            xc = x_next
        u = kc * avg / M + dc * e
        if held:
            w = rng.standard_normal(N) * math.sqrt(Q / T)
            for _ in range(M):
                xp = ea * xp + f1 * (b * u + bw * w)
        else:
            dw = rng.standard_normal((M, N)) * mid
            for j in range(M):
                xp = ea * xp + f1 * b * u + dw[j]
    ms = acc / n_win  # one independent time average per realisation
    var, se = ms.mean(), ms.std(ddof=1) / math.sqrt(N)
    return math.sqrt(var), se / (2 * math.sqrt(var))


@pytest.mark.parametrize("T", PERIODS)
def test_discrete_rms_against_monte_carlo(T, paper):
    rms, se = monte_carlo_rms(0.0, 1.0, Cp, 1.0, Cc, Dc, T, M=2, seed=int(T * 1e4))
    exact = discrete_rms(PLANT, PI, T)
    assert abs(rms - exact) < 4 * se, (T, rms, se, exact)
    assert paper.rms_discrete(T) == pytest.approx(exact, rel=1e-14)
    u_mc, u = paper.rms_continuous / rms, utility(PLANT, PI, T)
    assert abs(u_mc - u) < 4 * u * se / rms


@pytest.mark.parametrize("T", [0.05, 0.1])
def test_cosimulated_loop_has_the_modelled_rms(T):
    """The loop cosim/federates/loop.py runs (ideal network, no wave variables, r = 0, noise always on)
    has the modelled RMS at the sampling instants: batch means over one long run."""
    from contextlib import ExitStack

    from cosim.run import build, load_models, simulate

    duration = 3000.0
    text = f"""
name: u
duration: {duration}
seed: 3
reference: {{kind: sine, period: 1.0, amplitude: 0.0}}
network: {{kind: ideal}}
trace: {{level: off}}
loops:
  - name: joint
    plant: {{fmu: robot_joint, disturbance: {{psd: 1.0}}}}
    controller: {{fmu: pi_controller}}
    sampling: {{policy: fixed, period: {T}}}
    wave: {{enabled: false}}
"""
    exp, _ = parse_experiment(text)
    with ExitStack() as stack:
        scenario = build(exp, load_models(exp, stack), None)
        simulate(scenario, duration, progress=False)
        rec = scenario.records[0]   # every 4th instant of the 3000 s (bounded record): still 40 × 75 s batches
        y = np.array(rec.y)[np.array(rec.t) >= 5]
    batches = np.array([np.mean(b * b) for b in np.array_split(y, 40)])  # 75 s each ≫ 0.7 s correlation
    rms = math.sqrt(batches.mean())
    se = batches.std(ddof=1) / math.sqrt(len(batches)) / (2 * rms)
    assert abs(rms - discrete_rms(PLANT, PI, T, noise="held")) < 4 * se
    assert abs(rms - continuous_rms(PLANT, PI)) > 4 * se  # not the literal reading's U ≡ 1


@pytest.mark.parametrize("noise", ["continuous", "held"])
def test_plant_with_dynamics_against_monte_carlo(noise):
    # x' = −2 x + u + 0.5 w, y = x; PI 3/s + 1.5: Q_d from Van Loan (continuous) or Γ_w Q Γ_wᵀ/T (held)
    plant, pi = ([[-2.0]], [[1.0]], [[1.0]], [[0.0]], [[0.5]]), ([[0.0]], [[1.0]], [[3.0]], [[1.5]])
    for T in (0.1, 0.4):
        rms, se = monte_carlo_rms(-2.0, 1.0, 1.0, 0.5, 3.0, 1.5, T, Q=2.0, M=20, N=8000, burn=3.0, window=4.0,
                                  held=noise == "held", seed=7)
        exact = discrete_rms(plant, pi, T, Q=2.0, noise=noise)
        assert abs(rms - exact) < 4 * se, (T, noise, rms, se, exact)
    # the two noise models differ for a plant with dynamics...
    assert discrete_rms(plant, pi, 0.4, noise="held") != pytest.approx(discrete_rms(plant, pi, 0.4), rel=1e-3)


def test_noise_models_coincide_for_the_integrator_plant():
    for T in PERIODS:
        assert discrete_rms(PLANT, PI, T, noise="held") == pytest.approx(discrete_rms(PLANT, PI, T), rel=1e-12)


@pytest.mark.parametrize("Q", [1.0, 2.5])
def test_continuous_rms_closed_form(Q):
    assert continuous_rms(PLANT, PI, Q) == pytest.approx(math.sqrt(Q * Cp / (2 * Dc)), rel=1e-13)
    # the state instead of the output: var(x_p) = Q/(2 Cp Dc)
    assert continuous_rms(PLANT, PI, Q, state=0) == pytest.approx(math.sqrt(Q / (2 * Cp * Dc)), rel=1e-13)


def test_utility_does_not_depend_on_the_noise_scale():
    for T in (0.0125, 0.2):
        assert utility(PLANT, PI, T, Q=7.0) == pytest.approx(utility(PLANT, PI, T), rel=1e-12)


def test_domain_and_stability_limit(paper):
    assert paper.T_stab == pytest.approx(2 * Dc / Cc, rel=1e-10)
    assert paper.z_max == pytest.approx(2080 / 1e-3)
    assert paper.z_min == pytest.approx(2080 / (0.95 * 2 * Dc / Cc))
    assert utility(PLANT, PI, 0.52) == 0.0  # unstable: RMS_discrete infinite


def test_increasing_below_one_and_concave(paper):
    z = np.geomspace(paper.z_min, paper.z_max, 400)
    exact = np.array([paper.exact(zi) for zi in z])
    assert np.all(np.diff(exact[:, 0]) > 0) and np.all(exact[:, 0] < 1)
    assert np.all(exact[:, 1] > 0) and np.all(exact[:, 2] < 0)
    c = concavity(paper, n=300)
    assert c.everywhere  # concave on all of T ∈ [1 ms, 0.95 T_stab = 0.485 s]
    assert (c.z_lo, c.z_hi) == pytest.approx((paper.z_min, paper.z_max), rel=1e-12)
    assert (c.T_lo, c.T_hi) == pytest.approx((1e-3, 0.95 * 2 * Dc / Cc), rel=1e-10)
    assert paper.concave_range() == pytest.approx((paper.z_min, paper.z_max), rel=1e-12)


def test_fig4_caption_gains_also_increasing_and_concave():
    u = LoopUtility(PLANT, ([[0.0]], [[1.0]], [[Dc]], [[Cc]]))  # Gc = 8.2/s + 32.1
    # Jury: det Φ_cl < 1 needs T < 2 D/C, 1 + det + tr > 0 needs T < 2/(Cp D): here the second
    assert u.T_stab == pytest.approx(2 / (Cp * Cc), rel=1e-10)
    c = concavity(u, n=200)
    assert c.everywhere
    z = np.geomspace(u.z_min, u.z_max, 100)
    U = np.array([u.exact(zi)[0] for zi in z])
    assert np.all(np.diff(U) > 0) and np.all(U < 1)


def test_exact_derivatives_against_finite_differences(paper):
    for T in (0.002, 0.0125, 0.1, 0.4):
        z = paper.rate(T)
        h = 1e-4 * z
        U0, d1, d2 = paper.exact(z)
        Up, Um = paper.exact(z + h)[0], paper.exact(z - h)[0]
        assert (Up - Um) / (2 * h) == pytest.approx(d1, rel=1e-6)
        assert (paper.exact(z + h)[1] - paper.exact(z - h)[1]) / (2 * h) == pytest.approx(d2, rel=1e-6)


def test_spline_accuracy(paper):
    """The bounds stated in the module docstring: U ≤ 1e-7, U' ≤ 1e-6, U'^{-1} ≤ 1e-6."""
    rng = np.random.default_rng(0)
    z = np.exp(rng.uniform(math.log(paper.z_min), math.log(paper.z_max), 1500))
    z = np.concatenate([z, np.geomspace(paper.z_min, paper.z_min * 1.3, 200)])  # near the stability end
    exact = np.array([paper.exact(zi) for zi in z])
    err_U = np.max(np.abs(paper.U(z) / exact[:, 0] - 1))
    err_dU = np.max(np.abs(paper.dU(z) / exact[:, 1] - 1))
    err_inv = max(abs(paper.dU_inv(k) / zi - 1) for k, zi in zip(exact[:, 1], z))
    assert err_U < 1e-7 and err_dU < 1e-6 and err_inv < 1e-6, (err_U, err_dU, err_inv)
    # the scalar fast path and the vectorised one agree
    for zi in z[:50]:
        assert paper.U(float(zi)) == pytest.approx(paper.U(np.array([zi]))[0], rel=1e-13)
        assert paper.dU(float(zi)) == pytest.approx(paper.dU(np.array([zi]))[0], rel=1e-13)
    assert np.all(paper.d2U(z) < 0)


def test_inverse_of_derivative_round_trip(paper):
    z = np.geomspace(paper.z_min, paper.z_max, 300)
    back = np.array([paper.dU_inv(paper.dU(float(zi))) for zi in z])
    np.testing.assert_allclose(back, z, rtol=1e-6)


def test_inverse_clamps_to_the_concave_range(paper):
    lo, hi = paper.concave_range()
    assert paper.dU_inv(0.0) == hi and paper.dU_inv(-1.0) == hi
    assert paper.dU_inv(1e-30) == hi
    assert paper.dU_inv(1.0) == lo


def test_outside_the_domain(paper):
    lo = paper.z_min
    U0, d0 = paper.U(lo), paper.dU(lo)
    assert paper.U(lo / 2) == pytest.approx(U0 - d0 * lo / 2, rel=1e-12)  # tangent below z_min
    assert paper.dU(lo / 2) == pytest.approx(d0, rel=1e-12)
    z = 2 * paper.z_max  # exact above z_max
    assert paper.U(z) == pytest.approx(utility(PLANT, PI, paper.period(z)), rel=1e-12)


def test_dU_inv_is_fast(paper):
    kappas = [float(paper.dU(z)) for z in np.geomspace(paper.z_min, paper.z_max, 100)]
    t = time.perf_counter()
    for _ in range(100):
        for k in kappas:
            paper.dU_inv(k)
    assert (time.perf_counter() - t) / 1e4 < 20e-6


YAML = """
name: u
duration: 1
network: {{kind: ideal, packet_size: {size}}}
loops:
  - name: joint
    plant: {{fmu: robot_joint, disturbance: {{psd: 1.0}}}}
    controller: {{fmu: pi_controller}}
    sampling: {{policy: fixed, period: 0.0125}}
  - name: other
    plant: {{fmu: lti, parameters: {{A: -1, B: 1, C: 2}}}}
    controller: {{fmu: pi_controller, parameters: {{C: 10, D: 4}}}}
    sampling: {{policy: fixed, period: 0.02}}
"""


def test_rate_and_period_with_260_byte_packets(paper):
    exp, _ = parse_experiment(YAML.format(size=260))
    u = loop_utility(exp, 0)
    assert u.packet_bits == 2080 and paper.packet_bits == 2080
    assert u.rate(0.0125) == pytest.approx(166400.0)
    assert u.period(166400.0) == pytest.approx(0.0125)
    assert u.U(u.rate(0.0125)) == pytest.approx(paper.U(paper.rate(0.0125)), rel=1e-12)
    small = loop_utility(parse_experiment(YAML.format(size=100))[0], 0)
    assert small.rate(0.0125) == pytest.approx(800 / 0.0125)
    # U depends on T, not on the packet size
    assert small.U(small.rate(0.05)) == pytest.approx(u.U(u.rate(0.05)), rel=1e-9)


def test_experiment_factories_table_and_plot(tmp_path):
    exp, _ = parse_experiment(YAML.format(size=260))
    us = utilities(exp)
    assert [u.name for u in us] == ["joint", "other"]
    # the second loop: plant without Bw (the disturbance enters with the input)
    assert us[1].U(us[1].rate(0.02)) == pytest.approx(
        utility(([[-1.0]], [[1.0]], [[2.0]], [[0.0]]), ([[0.0]], [[1.0]], [[10.0]], [[4.0]]), 0.02), rel=1e-9)
    table = utility_table(exp, PERIODS)
    assert set(table) == {"joint", "other"}
    row = table["joint"][2]
    assert row["period"] == 0.0125 and row["rate"] == pytest.approx(166400.0)
    assert row["utility"] == pytest.approx(utility(PLANT, PI, 0.0125), rel=1e-12)
    assert row["derivative"] == pytest.approx(us[0].exact(166400.0)[1], rel=1e-12)
    path = tmp_path / "utility.png"
    plot_utility(exp, path, periods=PERIODS)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_third_party_fmu_is_a_config_error(tmp_path):
    fmu = tmp_path / "x.fmu"
    fmu.write_bytes(b"")
    text = YAML.format(size=260).replace("{fmu: pi_controller}", f"{{fmu: {fmu}, input: e, output: u}}")
    exp, _ = parse_experiment(text)
    with pytest.raises(ConfigError, match=r"loops\.0\.controller\.fmu: .*third-party FMU"):
        loop_utility(exp, 0)


def test_bad_loops_are_rejected():
    with pytest.raises(ValueError, match="strictly proper"):
        LoopUtility(([[0.0]], [[1.0]], [[1.0]], [[1.0]]), PI)
    with pytest.raises(ValueError, match="not asymptotically stable"):
        LoopUtility(PLANT, ([[0.0]], [[1.0]], [[-1.0]], [[-1.0]]))
    with pytest.raises(ValueError, match="unstable already"):
        LoopUtility(PLANT, PI, T_min=0.6, T_max=1.0)


def test_closed_loop_is_ipesh_controller_and_zoh_plant():
    """Φ_cl of the module's loop, assembled by hand from cosim.control.ipesh and a ZOH plant."""
    from cosim.control.ipesh import ipesh
    from cosim.control.passivity import zoh
    from cosim.control.sampled_loop import _SampledLoop

    Ap, Bp, Cp2 = np.array([[-1.0, 2.0], [0.0, -0.5]]), np.array([[0.3], [1.0]]), np.array([[1.0, 0.5]])
    Ac, Bc, Cc2, Dc2 = np.array([[-0.3]]), np.array([[1.0]]), np.array([[2.0]]), np.array([[0.7]])
    loop = _SampledLoop((Ap, Bp, Cp2, np.zeros((1, 1)), Bp), (Ac, Bc, Cc2, Dc2))
    for T in (0.003, 0.05, 0.3):
        p, c = zoh(Ap, Bp, Cp2, np.zeros((1, 1)), T), ipesh(Ac, Bc, Cc2, Dc2, T)
        # e_k = −C_p x_p(k); u_k = C_d x_c(k) + D_d e_k held over the step
        expected = np.block([[p.Phi - p.Gamma @ c.Dd @ Cp2, p.Gamma @ c.Cd], [-c.Gamma @ Cp2, c.Phi]])
        np.testing.assert_allclose(loop.phi(T), expected, rtol=0, atol=1e-13)


def test_cosim_utility_cli_emits_the_table_as_json(tmp_path, capsys, monkeypatch):
    import json
    from pathlib import Path

    from cosim.cli import main

    root = Path(__file__).resolve().parents[2]
    monkeypatch.chdir(tmp_path)  # its plot, utility.png, is written in the working directory
    assert main(["utility", str(root / "experiments" / "single_hop.yaml"), "--periods", "0.0125,0.05", "--json"]) == 0
    table = json.loads(capsys.readouterr().out)
    assert list(table) == ["loop1", "loop2", "loop3"]
    rows = table["loop2"]
    assert [r["period"] for r in rows] == [0.0125, 0.05] and rows[0]["rate"] == 2080 / 0.0125
    assert rows[1]["utility"] < rows[0]["utility"] < 1 and rows[0]["derivative"] < rows[1]["derivative"]


# U(T) and U'(z) of the paper's loop from the implementation before python-control
# (scipy's Lyapunov solvers and a hand-written Padé exponential), `cosim utility --json`.
BEFORE = {0.002: (0.9966431967277447, 3.227846151437269e-09), 0.005: (0.9916074011153106, 2.017689517067962e-08),
          0.0087: (0.9853955958214693, 6.109841811597688e-08), 0.0125: (0.9790147444183338, 1.2615144289245508e-07),
          0.02: (0.9664174209608336, 3.2306968368470513e-07), 0.05: (0.9159776075819024, 2.0225565176878433e-06),
          0.1: (0.8316998362888666, 8.118396073798724e-06)}


def test_the_paper_loop_is_unchanged_through_python_control(paper):
    for T, (U, dU) in BEFORE.items():
        z = paper.rate(T)
        assert paper.U(z) == pytest.approx(U, rel=1e-9) and paper.dU(z) == pytest.approx(dU, rel=1e-9)


def test_an_unobservable_position_does_not_make_a_stable_loop_unstable():
    """The joint as a free mass with its position as a state: x = (θ, ω), θ' = ω,
    ω' = Cp (u + w), y = ω. θ is never seen (a closed-loop pole at 0 the output does not
    show): the loop is the paper's — same transfer functions u → y and w → y — and so is U."""
    mass = ([[0.0, 1.0], [0.0, 0.0]], [[0.0], [Cp]], [[0.0, 1.0]], [[0.0]], [[0.0], [Cp]])
    u = LoopUtility(mass, PI)
    for T in PERIODS:
        z = u.rate(T)
        assert u.exact(z)[0] == pytest.approx(utility(PLANT, PI, T), rel=1e-9)
    assert u.T_stab == pytest.approx(LoopUtility(PLANT, PI).T_stab, rel=1e-9)


def test_a_plant_zero_on_the_integrator_is_reduced_and_an_unstable_loop_is_named():
    """A spring-mass plant with velocity output has a zero at s = 0 that cancels the PI's
    integrator: the closed loop has a pole at 0 the error never shows, and U exists. A
    controller of the wrong sign is refused with the poles and margins in the message."""
    spring = ([[0.0, 1.0], [-10.0, 0.0]], [[0.0], [1.0]], [[0.0, 1.0]], [[0.0]])
    assert 0 < utility(spring, PI, 0.01) < 1
    with pytest.raises(ValueError, match=r"closed-loop poles .*phase margin"):
        LoopUtility(spring, ([[0.0]], [[1.0]], [[-32.1]], [[-8.2]]))


def test_a_repeated_slope_keeps_the_inverse_defined(monkeypatch):
    """U' repeating between grid nodes (U nearly linear, or U' at rounding level) once made
    scipy refuse U'^{-1} ("`x` must be strictly increasing"): the concave run stops there."""
    exact = LoopUtility.exact

    def coarse(self, z):
        U, Uz, Uzz = exact(self, z)
        return U, float(f"{Uz:.2g}"), Uzz  # two significant digits: neighbouring nodes share U'

    monkeypatch.setattr(LoopUtility, "exact", coarse)
    u = LoopUtility(PLANT, PI)
    lo, hi = u.concave_range()
    assert lo < hi and math.isfinite(u.dU_inv(u.dU(0.5 * (lo + hi))))
