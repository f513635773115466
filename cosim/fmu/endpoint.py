"""One end of a loop as the federates see it: a steppable model with named inputs and outputs.

:class:`Endpoint` is what :mod:`cosim.federates.loop` uses, whatever is behind it:
:class:`cosim.fmu.instance.FMUModel` — a co-simulation FMU stepped by its own solver, or a
model-exchange FMU integrated by fmpy's CVode through its events; the built-in models are
FMUModels of the project's LTI FMU — or :class:`cosim.fmu.isolated.IsolatedFMU`, either of
them in a process of its own.

Signals are positional, in the order the endpoint was loaded with: ``u`` holds (input
[, disturbance]), ``y`` holds (output[, states...]) — the states only with wave variables,
where the b block reads C_d x(k) from them.

Timing (what makes a loop causal): :meth:`Endpoint.step` holds ``u`` over [t, t + h] and
leaves in ``y`` the outputs at t + h (for an FMU that reports it, such as the LTI FMU's
``y_avg``, the average over the step); :meth:`Endpoint.set_inputs` applies ``u`` at t
without stepping, so ``y`` then holds y(t) with the new input (direct feedthrough).
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable


@runtime_checkable
class Endpoint(Protocol):
    label: str
    kind: str  # "CS" or "ME": the FMU interface it runs through
    rollback: bool  # its state may be restored to before a step (doStep promises nothing)
    u: Any  # ctypes array of the inputs
    y: Any  # ctypes array of the outputs

    def step(self, t: float, h: float) -> None:
        """Hold ``u`` over [t, t + h]; ``y`` then holds the outputs at t + h."""

    def set_inputs(self, t: float) -> None:
        """Apply ``u`` at t without stepping (``y`` follows through direct feedthrough)."""

    def probe_response(self, t: float, T: float, w: float | None, substeps: int = 8) -> tuple[float, float]:
        """(a, d) of the step-averaged output ȳ = a + d·u over [t, t + T], measured from a
        saved state that is then restored (needs ``rollback``)."""

    def close(self) -> None:
        """Free the FMU (and its process, its extraction folder)."""
