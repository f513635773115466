"""Plants exported by real tools as loop 1's plant: the table of docs/science/validation.md.

For each FMU of ``../shared/fmus`` in that table (OpenModelica, Dymola FMI 2 and 3,
the Reference FMUs' StateSpace with stable matrices), in ``experiments/single_hop.yaml``
(adaptive, packet network, wave variables) and ``experiments/single_hop_fixed.yaml``
(fixed T, constant delay): the linear model found, the continuous loop's margins, the run's
tracking error and the continuous closed loop's (python-control) as its bound, and their
ratio. Full-length runs (the tests run 8 s).

    python benchmarks/bench_third_party.py [--duration 180] [--workers 2] [--more] [--auto] [--only NAME]

``--auto``: loop 1's controller is ``{fmu: pi_controller, gains: auto}``, designed for the
plant; the table then gives the designed gains and their margins with the network's delay.
With ``--more --auto`` also the SISO plants of ``../shared/fmus/more`` that are not above
(other tools: qfmu, 20-sim, MapleSim), as ``../shared/tools/dropin.py`` drops them in; a
plant refused gives its one-line reason.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "cosim"))


# the corpus's other plants with a continuous input and output (no equations written out)
MORE = {
    "Dymola 2023x FMI 2 SpringPendulumExtForce1D": ("Dymola/2023x/2.0/SpringPendulumExtForce1D/SpringPendulumExtForce1D.fmu", "extForce", "v"),
    "Dymola 2023x FMI 2 SpringFrictionPendulumExtForce1D": (
        "Dymola/2023x/2.0/SpringFrictionPendulumExtForce1D/SpringFrictionPendulumExtForce1D.fmu", "extForce", "v"),
    "Dymola 2023x FMI 3 SpringFrictionPendulumExtForce1D": (
        "Dymola/2023x/3.0/SpringFrictionPendulumExtForce1D/SpringFrictionPendulumExtForce1D.fmu", "extForce", "v"),
    "OpenModelica QuarterCarModel.DisplacementForce.Chassis": (
        "OpenModelica/1.24.2/2.0/QuarterCarModel.DisplacementForce.Chassis/QuarterCarModel.DisplacementForce.Chassis.fmu", "F", "der_z_c"),
}


# the drop-in plants from tools with no equations here (gains: auto only)
DROP_IN = {
    "qfmu 0.2.5 SISO (CS fixed step, ME)": ("more/qfmu_0.2.5_cs_SISO.fmu", "u1", "y1"),
    "20-sim Body_Block (CS, no state saving)": ("more/20sim_unknown_cs_Body_Block.fmu", "servo_left_input",
                                                "encoder_left_output"),
    "MapleSim 2023 CoupledClutches (CS)": ("more/MapleSim_2023_cs_CoupledClutches.fmu", "inputs", "outputs[4]"),
    "MapleSim 2023 CoupledClutches (ME)": ("more/MapleSim_2023_me_CoupledClutches.fmu", "inputs", "outputs[4]"),
}


def _job(args):
    name, experiment, duration, auto = args
    from test_real_fmus import PLANTS, SHARED, overrides

    from cosim.errors import CosimError

    if name in MORE or name in DROP_IN:
        PLANTS[name] = (*{**MORE, **DROP_IN}[name], {}, None)
    try:
        return _run(name, experiment, duration, auto, PLANTS, SHARED, overrides)
    except CosimError as e:
        return {"name": name, "experiment": experiment, "refused": str(e)}


def _run(name, experiment, duration, auto, PLANTS, SHARED, overrides):

    from cosim.analysis.closed_loop import margins, tracking_error
    from cosim.scenario.loading import load_experiment
    from cosim.fmu.linearize import linearize
    from cosim.run import run_experiment

    path, u, y, params, _ = PLANTS[name]
    exp, _ = load_experiment(ROOT / "experiments" / experiment,
                             overrides(name, duration) + (["loops.0.controller.gains=auto"] if auto else []))
    with tempfile.TemporaryDirectory() as out:
        report = run_experiment(exp, Path(out) / "r", progress=False, plots=False)
    lin = linearize(SHARED / path, u, y, start_values=params, method=exp.loops[0].plant.linearization.method)
    return {"name": name, "experiment": experiment, "method": lin.method + ("" if lin.about == "start" else f", about {lin.about}"), "A": lin.lti.A.tolist(),
            "B": lin.lti.B.ravel().tolist(), "C": lin.lti.C.ravel().tolist(), "x_start": lin.operating_point.get("x_start"),
            "margins": margins(exp, 0), "bound": tracking_error(exp, 0), "error": report["loops"][0]["tracking_error"],
            "status": report["status"], "design": (report.get("models") or {}).get("loop1", {}).get("controller"),
            "interface": (report.get("models") or {}).get("loop1", {}).get("plant", {}).get("interface", "-")}


def _fmt(M) -> str:
    """A matrix or vector with 4 significant digits (linearization rounding shown as 0 / 1)."""
    if isinstance(M, list):
        return "[" + ", ".join(_fmt(x) for x in M) + "]"
    return f"{M:.4g}" if abs(M) > 1e-9 else "0"


def main() -> None:
    from test_real_fmus import PLANTS, SHARED

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=180.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--more", action="store_true", help="also the corpus's other continuous plants")
    ap.add_argument("--auto", action="store_true", help="loop 1's PI designed for each plant (gains: auto)")
    ap.add_argument("--only", default="", help="only the plants whose name contains this")
    args = ap.parse_args()
    if not SHARED.is_dir():
        sys.exit(f"{SHARED} not found: the third-party FMUs live beside the project")
    names = list(PLANTS) + (list(MORE) if args.more else [])
    jobs = [(n, e, args.duration, args.auto) for n in names for e in ("single_hop.yaml", "single_hop_fixed.yaml")]
    if args.more and args.auto:
        jobs += [(n, "single_hop.yaml", args.duration, True) for n in DROP_IN]
    jobs = [j for j in jobs if args.only in j[0]]
    print(f"{args.duration:g} s runs; error = the report's tracking_error (mean |r − y| after the first reference period), "
          f"bound = the continuous closed loop's")
    print("| FMU | experiment | interface | linear model (source) | margins (gain, phase) | gains: auto (Kp, Ki; margins with delay) "
          "| error | bound | ratio |")
    print("|---|---|---|---|---|---|---:|---:|---:|")
    with ProcessPoolExecutor(args.workers) as pool:
        for r in pool.map(_job, jobs):
            if "refused" in r:
                print(f"| {r['name']} | {r['experiment']} | refused: {r['refused']} ||||||", flush=True)
                continue
            m = r["margins"]
            gm = "∞" if m["gain_margin_db"] == float("inf") else f"{m['gain_margin_db']:.3g} dB"
            model = f"A = {_fmt(r['A'])}, B = {_fmt(r['B'])}, C = {_fmt(r['C'])}"
            d = r["design"]
            design = (f"{d['kp']:.4g}, {d['ki']:.4g}; {d['gain_margin_db']:.3g} dB, {d['phase_margin_deg']:.1f}° "
                      f"at {d['crossover']:.3g} rad/s" if d else "hand-set")
            print(f"| {r['name']} | {r['experiment']} | {r['interface']} | {model} ({r['method']}) | {gm}, "
                  f"{m['phase_margin_deg']:.1f}° | {design} | "
                  f"{r['error']:.4f} | {r['bound']:.4f} | {r['error'] / r['bound']:.3f} |", flush=True)


if __name__ == "__main__":
    main()
