"""Every FMU of ``../shared/fmus`` as loop 1's plant, once: what ``cosim run`` says.

Each FMU (all of INDEX.tsv, every file of ``more/``) replaces loop 1's plant of
``experiments/single_hop.yaml`` with a plausible input and output (for FMUs that are not
SISO plants: variables picked from ``cosim inspect``), and runs a short ``cosim run``.
One line per FMU: exit code, the tracking error or the last stderr line, and a mark when
stderr is not one ``cosim: error:`` line (exit 2) or empty (exit 0/1) — a leak.

    python benchmarks/corpus.py [--duration 3] [--only SUBSTRING] [--workers 1]
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "fmus"

# path under ../shared/fmus: (input, output); None = leave the field out (no such variable)
CORPUS = {
    "reference/2.0/BouncingBall.fmu": (None, "h"),
    "reference/2.0/Dahlquist.fmu": (None, "x"),
    "reference/2.0/Feedthrough.fmu": ("Float64_continuous_input", "Float64_continuous_output"),
    "reference/2.0/Resource.fmu": (None, "y"),
    "reference/2.0/Stair.fmu": (None, "counter"),
    "reference/2.0/VanDerPol.fmu": (None, "x0"),
    "reference/3.0/BouncingBall.fmu": (None, "h"),
    "reference/3.0/Dahlquist.fmu": (None, "x"),
    "reference/3.0/Feedthrough.fmu": ("Float64_continuous_input", "Float64_continuous_output"),
    "reference/3.0/Resource.fmu": (None, "y"),
    "reference/3.0/Roberts.fmu": (None, "y1"),
    "reference/3.0/Stair.fmu": (None, "counter"),
    "reference/3.0/StateSpace.fmu": ("u", "y"),
    "reference/3.0/VanDerPol.fmu": (None, "x0"),
    "Dymola/2022x/2.0/IO/IO.fmu": ("u_real", "y_real"),
    "Dymola/2022x/2.0/SpringPendulumExtForce1D/SpringPendulumExtForce1D.fmu": ("extForce", "v"),
    "Dymola/2023x/2.0/SpringFrictionPendulumExtForce1D/SpringFrictionPendulumExtForce1D.fmu": ("extForce", "v"),
    "Dymola/2023x/2.0/SpringPendulumExtForce1D/SpringPendulumExtForce1D.fmu": ("extForce", "v"),
    "Dymola/2023x/3.0/IO/IO.fmu": ("u_real", "y_real"),
    "Dymola/2023x/3.0/SpringFrictionPendulumExtForce1D/SpringFrictionPendulumExtForce1D.fmu": ("extForce", "v"),
    "Dymola/2023x/3.0/SpringPendulumExtForce1D/SpringPendulumExtForce1D.fmu": ("extForce", "v"),
    "OpenModelica/1.24.2/2.0/DualMassOscillator.System1/DualMassOscillator.System1.fmu": ("F", "x1"),
    "OpenModelica/1.24.2/2.0/DualMassOscillator.System2/DualMassOscillator.System2.fmu": ("x1", "F"),
    "OpenModelica/1.24.2/2.0/Modelica.Blocks.Continuous.Integrator/Modelica.Blocks.Continuous.Integrator.fmu": ("u", "y"),
    "OpenModelica/1.24.2/2.0/Modelica.Blocks.Math.Add/Modelica.Blocks.Math.Add.fmu": ("u1", "y"),
    "OpenModelica/1.24.2/2.0/Modelica.Blocks.Math.Gain/Modelica.Blocks.Math.Gain.fmu": ("u", "y"),
    "OpenModelica/1.24.2/2.0/Modelica.Blocks.Nonlinear.Limiter/Modelica.Blocks.Nonlinear.Limiter.fmu": ("u", "y"),
    "OpenModelica/1.24.2/2.0/QuarterCarModel.DisplacementForce.Chassis/QuarterCarModel.DisplacementForce.Chassis.fmu": ("F", "z_c"),
    "more/20sim_unknown_cs_Body_Block.fmu": ("servo_left_input", "robot_theta"),
    "more/EDALab_HIFSuite_2017.05_antlia_cs_uart.fmu": ("paddr", "prdata"),  # Integer only
    "more/JModelica.org_1.15_cs_PID_Controller.fmu": ("loadTorque.tau_constant", "inertia1.phi"),
    "more/MapleSim_2023_cs_CoupledClutches.fmu": ("inputs", "outputs[1]"),
    "more/MapleSim_2023_me_CoupledClutches.fmu": ("inputs", "outputs[1]"),
    "more/Simulink_R2024b_cs_StateInitExample.fmu": (None, "Integrator_out1"),
    "more/Test-FMUs_0.0.1_cs_VanDerPol.fmu": (None, "x0"),
    "more/qfmu_0.2.5_cs_SISO.fmu": ("u1", "y1"),
}


def corpus() -> dict[str, tuple[str | None, str | None]]:
    """CORPUS, plus any file of INDEX.tsv or more/ it does not list (tried with no variables)."""
    found = {l.split("\t")[0] for l in (SHARED / "INDEX.tsv").read_text().splitlines()[1:] if l.strip()}
    found |= {f"more/{p.name}" for p in (SHARED / "more").glob("*.fmu")}
    return {**CORPUS, **{p: (None, None) for p in sorted(found - set(CORPUS))}}


def run_one(path: str, io: tuple[str | None, str | None], work: Path, duration: float) -> dict:
    """One short ``cosim run`` with ``path`` as loop 1's plant: exit code, stderr lines, error."""
    base = yaml.safe_load((ROOT / "experiments" / "single_hop.yaml").read_text())
    d = copy.deepcopy(base)
    d["reference"]["period"] = min(d["reference"]["period"], duration / 2)  # a tracking error after one period
    plant = {"fmu": str(SHARED / path), "node": d["loops"][0]["plant"].get("node", "n1")}
    for key, name in zip(("input", "output"), io):
        if name is not None:
            plant[key] = name
    d["loops"][0]["plant"] = plant
    tag = path.replace("/", "_")
    exp = work / f"{tag}.yaml"
    exp.write_text(yaml.safe_dump(d))
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(exp), "--out", str(work / tag),
                        "--duration", str(duration), "--seed", "1", "-q", "--force"],
                       capture_output=True, text=True, env=env, timeout=900)
    lines = [l for l in p.stderr.strip().splitlines() if l and not l.startswith("cosim: warning")]
    err = None
    if p.returncode in (0, 1) and (work / tag / "report.json").exists():
        err = json.loads((work / tag / "report.json").read_text())["loops"][0]["tracking_error"]
    clean = (p.returncode == 2 and len(lines) == 1 and lines[0].startswith("cosim: error: ")) or \
        (p.returncode in (0, 1) and not lines)
    return {"path": path, "rc": p.returncode, "lines": lines, "error": err, "clean": clean}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=3.0)
    ap.add_argument("--only", default="", help="only the FMUs whose path contains this")
    ap.add_argument("--workers", type=int, default=1)
    args = ap.parse_args()
    if not SHARED.is_dir():
        sys.exit(f"{SHARED} not found: the corpus lives beside the project")
    items = [(p, io) for p, io in corpus().items() if args.only in p]
    work = Path(tempfile.mkdtemp(prefix="corpus-"))
    leaks = 0
    with ThreadPoolExecutor(args.workers) as pool:
        for r in pool.map(lambda it: run_one(*it, work, args.duration), items):
            leaks += not r["clean"]
            what = f"err={r['error']:.4f}" if r["error"] is not None else (r["lines"][-1] if r["lines"] else "")
            mark = "" if r["clean"] else f" [LEAK: {len(r['lines'])} stderr lines]"
            print(f"rc={r['rc']} {r['path']}{mark}: {what[:300]}", flush=True)
    print(f"{len(items)} FMUs, {leaks} leaks; runs in {work}")


if __name__ == "__main__":
    main()
