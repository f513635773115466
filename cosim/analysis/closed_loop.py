"""The continuous closed loop of one loop of an experiment, by python-control: what a loop
without sampling, delay or loss would track, and how robust it is.

The plant's linear model is the built-in's matrices or a third-party FMU's linearization
(:mod:`cosim.fmu.linearize`), in deviations from its operating point (x_op, u_op, y_op, f_op):
x' = f_op + A (x − x_op) + B (u − u_op), y = y_op + C (x − x_op). The loop is the one
:mod:`cosim.federates.loop` samples: e = r − y into the controller, its output u into the plant,
the plant starting where the FMU starts (x_start) and the controller at its x0.
:func:`tracking_error` simulates it over the experiment's duration with
``control.forced_response`` and gives the mean |r − y| after ``metrics_from`` — the
number the run reports as ``tracking_error``, so that the two can be compared; a sampled,
networked loop tracks worse, never better, than this (up to the noise it adds).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cosim.errors import ConfigError, CosimError


@dataclass(frozen=True)
class ContinuousLoop:
    plant: object  # cosim.fmu.models.LTI, with its operating point
    controller: object  # cosim.fmu.models.LTI
    x_start: np.ndarray  # the plant's initial state (the FMU's own start)
    where: str


def continuous_loop(experiment, i: int) -> ContinuousLoop:
    """Loop ``i``'s plant and controller models (linearizing a third-party plant)."""
    from cosim.fmu.models import linear_model, resolve_loop

    loop = experiment.loops[i]
    where = f"loops.{i}"
    models, start = {}, None
    for role, ep in zip(("plant", "controller"), resolve_loop(loop, where)):
        if not ep.third_party:
            models[role] = ep.lti
            if role == "plant":
                start = models[role].x0
            continue
        if role == "controller":
            raise ConfigError(f"{where}.controller.fmu: the continuous loop needs a built-in controller model")
        try:
            lin = linear_model(ep)
        except CosimError:
            raise
        except Exception as e:
            raise ConfigError(f"{where}.{role}.fmu: linearization failed ({e})") from None
        models[role] = lin.lti
        start = np.asarray(lin.operating_point.get("x_start", lin.operating_point["x"]), float)
        if start.size != lin.lti.A.shape[0]:
            raise ConfigError(f"{where}.plant: the continuous loop needs the plant's initial state, unknown for "
                              f"{lin.method}: name its states in {where}.plant.states or linearize through model exchange")
    return ContinuousLoop(models["plant"], models["controller"], np.asarray(start, float), where)


def closed_loop(cl: ContinuousLoop):
    """The interconnection (r, f_op, u_op, y_op) → (y, e) as a ``control.StateSpace``:
    states of the plant (deviations x − x_op), then of the controller."""
    import control as ct

    p, c = cl.plant, cl.controller
    n = p.A.shape[0]
    plant = ct.ss(p.A, np.hstack([p.B[:, :1], np.eye(n)]), p.C[:1], np.zeros((1, 1 + n)),
                  inputs=["du"] + [f"f{j}" for j in range(n)], outputs=["dy"], name="plant")
    controller = ct.ss(c.A, c.B[:, :1], c.C[:1], c.D[:1, :1], inputs=["e"], outputs=["u"], name="controller")
    du = ct.summing_junction(inputs=["u", "-u_op"], outputs="du", name="du")
    y = ct.summing_junction(inputs=["dy", "y_op"], outputs="y", name="y")
    e = ct.summing_junction(inputs=["r", "-y"], outputs="e", name="e")
    return ct.interconnect([plant, controller, du, y, e], inplist=["r"] + [f"f{j}" for j in range(n)] + ["u_op", "y_op"],
                           outlist=["y", "e"])


def tracking_error(experiment, i: int, points_per_period: int = 400) -> float:
    """Mean |r − y| over [metrics_from, duration] of loop ``i``'s continuous closed loop
    (``metrics_from``: ``metrics.from``, else the reference period, as the run's report)."""
    import control as ct

    from cosim.federates.signals import loop_reference

    cl = continuous_loop(experiment, i)
    sys = closed_loop(cl)
    if np.max(np.linalg.eigvals(np.asarray(sys.A)).real, initial=-1.0) >= 0:
        # marginal modes the error does not see (a plant zero on the controller's
        # integrator) are harmless; growing ones are not: check the error's realization
        ident = ct.minreal(sys[1, 0], verbose=False)
        if ident.nstates and np.max(np.linalg.eigvals(np.asarray(ident.A)).real) >= 0:
            raise ConfigError(f"{cl.where}: the continuous closed loop is unstable")
    from cosim.fmu.models import resolve_loop

    ref = loop_reference(experiment, resolve_loop(experiment.loops[i], f"loops.{i}")[0])
    if ref.per_sample:
        raise ConfigError("reference.form: the continuous loop needs a time-based reference (form: time)")
    duration, start = experiment.duration, experiment.metrics_from
    dt = experiment.reference.period / points_per_period
    t = np.arange(0.0, duration + dt / 2, dt)
    p = cl.plant
    n = p.A.shape[0]
    x_op = p.x_op if p.x_op is not None else np.zeros(n)
    f_op = p.f_op if p.f_op is not None else np.zeros(n)
    U = np.vstack([ref.offset + ref.amplitude * np.sin(ref.omega * t)] + [np.full_like(t, f) for f in f_op]
                  + [np.full_like(t, p.u_op), np.full_like(t, p.y_op)])
    X0 = np.concatenate([cl.x_start - x_op, np.asarray(cl.controller.x0, float)])
    resp = ct.forced_response(sys, T=t, U=U, X0=X0)
    e = np.asarray(resp.outputs)[1]
    keep = t >= start
    if keep.sum() < 2:  # shorter than the reference's first period: nothing measured (the report's null)
        return math.nan
    # the trapezoid rule on |e|, as the run's mean over its steps
    return float(np.trapezoid(np.abs(e[keep]), t[keep]) / (t[keep][-1] - t[keep][0]))


def margins(experiment, i: int) -> dict[str, float]:
    """Gain margin (dB), phase margin (deg) and their crossover frequencies (rad/s) of loop
    ``i``'s continuous loop L(s) = C(s) P(s) (inf: no crossing), and its closed-loop poles."""
    import control as ct

    from cosim.control.sampled_loop import loop_margins

    cl = continuous_loop(experiment, i)
    p, c = cl.plant, cl.controller
    out = loop_margins(ct.ss(c.A, c.B[:, :1], c.C[:1], c.D[:1, :1]) * ct.ss(p.A, p.B[:, :1], p.C[:1], p.D[:1, :1]))
    out["poles"] = [complex(z) for z in np.linalg.eigvals(np.asarray(closed_loop(cl).A))]
    return out


def check_stable(plant_ep, controller_ep, where: str) -> None:
    """Refuse, before the run, a loop whose continuous closed loop is unstable in the part
    the output sees (the poles and margins in the message), when both models are known."""
    from cosim.control.sampled_loop import LoopError, _SampledLoop

    p, c = plant_ep.lti, controller_ep.lti
    if p is None or c is None or np.any(p.D[:1, :1] != 0):
        return
    key = tuple(m.tobytes() + bytes(str(m.shape), "ascii") for m in (p.A, p.B, p.C, p.Bw, c.A, c.B, c.C, c.D))
    if key in _STABLE:  # generated experiments repeat one plant and controller many times
        return
    try:
        _SampledLoop((p.A, p.B[:, :1], p.C[:1], p.D[:1, :1], p.Bw[:, :1] if p.Bw.shape[1] else None),
                     (c.A, c.B[:, :1], c.C[:1], c.D[:1, :1]))
    except LoopError as e:
        if e.field == "controller.parameters":
            raise ConfigError(f"{where}.{e.field}: {e}") from None
        return
    except ValueError:
        return  # what only the utility needs is checked where it is used
    _STABLE.add(key)


_STABLE: set[tuple] = set()
