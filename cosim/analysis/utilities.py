"""Each loop's utility function U_h from the experiment: the built-in models' matrices or a
third-party plant's linearization (:mod:`cosim.fmu.models`), through
:class:`cosim.control.utility.LoopUtility` (or a loop's own ``utility`` table)."""

from __future__ import annotations

from typing import Any

import numpy as np

from cosim.control.sampled_loop import LoopError
from cosim.control.utility import LoopUtility, TableUtility
from cosim.errors import ConfigError, FMUError, SimulationError


def loop_utility(experiment, i: int, **options: Any):
    """The utility of loop ``i`` of an experiment: :class:`LoopUtility` from the models, or
    :class:`TableUtility` from the loop's ``utility`` table.

    A built-in model gives its matrices; a third-party FMU its linearization around the
    operating point (:mod:`cosim.fmu.linearize`). L = 8 × ``network.packet_size``;
    Q = ``plant.disturbance.psd`` (1 if absent or 0: U does not depend on the scale of Q);
    only the loop's first input and output are used, as in ``cosim/federates/loop.py``. ``options``
    go to :class:`LoopUtility`.
    """
    from cosim.fmu.models import lti_of, resolve_loop

    loop = experiment.loops[i]
    where = f"loops.{i}"
    options.setdefault("packet_bits", 8 * experiment.network.packet_size)
    if loop.utility is not None:
        return TableUtility(loop.utility.periods, loop.utility.values, packet_bits=options["packet_bits"], name=loop.name)
    try:
        eps = resolve_loop(loop, where)
    except FMUError as e:  # a third-party file that cannot be read
        raise ConfigError(f"{e} (the utility function needs an LTI model of this third-party FMU)") from None
    lti = {}
    for role, ep in zip(("plant", "controller"), eps):
        spec = ep.spec
        try:
            lti[role] = lti_of(ep)
        except (ConfigError, SimulationError):  # SimulationError: an isolated FMU's process died
            raise
        except Exception as e:
            raise ConfigError(f"{where}.{role}.fmu: the utility function needs an LTI model of {spec.fmu!r} and "
                              f"its linearization failed ({e}); give {where}.utility: {{periods: [...], values: [...]}}") from None
    p, c = lti["plant"], lti["controller"]
    plant = (p.A, p.B[:, :1], p.C[:1], p.D[:1, :1], p.Bw if p.Bw.shape[1] else None)
    controller = (c.A, c.B[:, :1], c.C[:1], c.D[:1, :1])
    d = loop.plant.disturbance
    Q = d.psd if d is not None and d.psd > 0 else 1.0
    try:
        return LoopUtility(plant, controller, Q, name=loop.name, **options)
    except LoopError as e:
        raise ConfigError(f"{where}.{e.field}: utility function: {e}") from None
    except ValueError as e:
        raise ConfigError(f"{where}: utility function: {e}") from None


def utilities(experiment, **options: Any) -> list[LoopUtility]:
    """The :class:`LoopUtility` of every loop, in the order of ``experiment.loops``."""
    return [loop_utility(experiment, i, **options) for i in range(len(experiment.loops))]


def utility_table(experiment, periods) -> dict[str, list[dict[str, float]]]:
    """{loop: [{period, rate, utility, derivative (dU/dz per bit/s)}]} computed exactly."""
    table = {}
    for u in utilities(experiment):
        exact = [(float(T), u.rate(float(T)), *u.exact(u.rate(float(T)))[:2]) for T in periods]
        table[u.name] = [dict(zip(("period", "rate", "utility", "derivative"), row)) for row in exact]
    return table


def plot_utility(experiment, path, periods=None) -> None:
    """PNG like the paper's Fig. 4: U against the sampling rate 1/T per loop, the concave
    range shaded, ``periods`` (default: each loop's ``sampling.period``) marked."""
    from matplotlib.figure import Figure  # no pyplot: no global backend state

    fig = Figure(figsize=(6.4, 4.2), layout="tight")
    ax = fig.add_subplot()
    for i, u in enumerate(utilities(experiment)):
        z = np.geomspace(u.z_min, u.z_max, 400)
        line, = ax.plot(z / u.packet_bits, u.U(z), label=u.name)
        lo, hi = u.concave_range()
        if i == 0:
            ax.axvspan(lo / u.packet_bits, hi / u.packet_bits, color="0.93", zorder=0, label="U concave")
        marks = periods if periods is not None else [experiment.loops[i].sampling.period]
        marks = [T for T in marks if u.z_min <= u.rate(T) <= u.z_max]
        ax.plot([1 / T for T in marks], [u.U(u.rate(T)) for T in marks], "o", color=line.get_color())
    ax.set(xscale="log", xlabel="sampling rate 1/T [Hz]", ylabel="U",
           title="Utility U(1/T) = RMS continuous / RMS discrete(T), the paper's eq. 13")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.savefig(path, dpi=120)
