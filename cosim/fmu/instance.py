"""One co-simulation FMU instance, stepped through fmpy with a lean hot path.

:class:`FMUModel` mirrors fmpy's ``FMU2Slave`` / ``FMU3Slave`` for what a sampled loop needs:
set the inputs, ``doStep(t, h)`` with a communication step that may change every call, read
the outputs. The value references and the ctypes value arrays are allocated once, and the
hot path calls fmpy's bare function pointers (fmpy's high-level ``setReal``/``getReal``
build new ctypes arrays on every call: about twice the cost). Every call's status is
checked; a failure names the FMU, the time and the call.

A model-exchange-only FMU runs behind the same interface: ``step`` integrates it over the
communication step with fmpy's CVode (BDF, restarted at every step, since the held input
jumps there), handling its time, state and step events. What is checked before loading
(the archive, the FMI version and kind, the variables): :mod:`cosim.fmu.description`.
"""

from __future__ import annotations

import ctypes
import locale
import math
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any, Sequence

from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from fmpy.fmi2 import fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, calloc, free
from fmpy.fmi3 import FMU3Slave

from cosim.errors import FMUError, SimulationError
from cosim.fmu.description import (SIGNAL_TYPES, _first_line, _layout, _lookup, _tolerance, array_shape, check_archive,
                                   check_start_value, element, extract_archive, flat_index, read_fmu)

STATUS = ["OK", "Warning", "Discard", "Error", "Fatal", "Pending"]
EVENT_ITERATIONS = 1000  # passes of an event iteration before it counts as not converging


class FMUModel:
    """A co-simulation FMU with named real inputs and outputs.

    ``u`` and ``y`` are the preallocated ctypes arrays of the inputs and outputs, in the
    order given: write ``u[i]``, call :meth:`step`, read ``y[i]``. A name ``v[i]`` (``v[i,j]``)
    that is not a variable of its own selects one element of the FMI 3 array variable ``v``
    (1-based, row-major); the array's other elements keep their values. ``kind`` picks the
    interface (``CS``, ``ME``, ``auto``: co-simulation when there is one); ``step_size`` makes
    each co-simulation ``step(t, h)`` a run of doSteps of that size (a fixed-step FMU).
    """

    def __init__(
        self,
        path: str | Path,
        inputs: Sequence[str],
        outputs: Sequence[str],
        start_values: dict[str, Any] | None = None,
        label: str | None = None,
        where: str = "",
        input_scale: float = 1.0,
        output_scale: float = 1.0,
        rtol: float = 1e-8,
        kind: str = "auto",
        tolerance: float | None = None,
        rollback: bool = False,
        step_size: float | None = None,
        stop_time: float | None = None,
    ) -> None:
        path = Path(path)
        # the run's end (FMI's stopTime): some exporters stop at their DefaultExperiment's
        # stopTime unless told (20-sim: "Exceeded model finish time: 5 > 5")
        self._stop_time = stop_time
        self.step_size = step_size  # co-simulation: each step(t, h) made of doSteps of this size (a fixed-step FMU)
        self.rollback = rollback  # states may be restored to before a step (the wave port's probe)
        self.label = label or path.stem
        where = where or self.label
        md = read_fmu(path, where)
        self.fmi_version = md.fmiVersion
        self.model_description = md
        self._tolerance = tolerance if tolerance is not None else _tolerance(md)  # the FMU's own solver's
        # Co-simulation when the FMU has it; model exchange through CVode otherwise.
        self.kind = kind if kind != "auto" else ("CS" if md.coSimulation is not None else "ME")
        if (md.coSimulation if self.kind == "CS" else md.modelExchange) is None:
            raise FMUError(f"{where}: {path.name} has no {'co-simulation' if self.kind == 'CS' else 'model exchange'} interface")
        variables = {v.name: v for v in md.modelVariables}
        in_el = [element(variables, name, ("input",), where, "input", path.name) for name in inputs]
        out_el = [element(variables, name, ("output", "local"), where, "output", path.name) for name in outputs]
        in_vars, out_vars = [v for v, _ in in_el], [v for v, _ in out_el]
        for var, role in [(v, "input") for v in in_vars] + [(v, "output") for v in out_vars]:
            if var.type not in SIGNAL_TYPES:
                raise FMUError(f"{where}: {path.name}: {role} {var.name!r} is {var.type}, expected a Real (FMI 2) or Float64 (FMI 3) variable")
        start_vars = {}
        for name, value in (start_values or {}).items():
            var = _lookup(variables, name, ("parameter", "input", "local", "output", "calculatedParameter",
                                            "structuralParameter", "independent"), where, "parameter", path.name)
            start_vars[var] = value
        structural = {v.name: x for v, x in start_vars.items() if v.causality == "structuralParameter"}
        for var, value in start_vars.items():
            check_start_value(var, value, f"{where}.parameters.{var.name}", path.name, variables, structural)
        self.in_vars, self.out_vars = in_vars, out_vars
        self.input_names, self.output_names = list(inputs), list(outputs)
        sizes = structural
        self._in_el, self._out_el = [], []
        for names, elements, layout in ((inputs, in_el, self._in_el), (outputs, out_el, self._out_el)):
            for name, (v, index) in zip(names, elements):
                shape = array_shape(v, variables, sizes)
                layout.append((v, flat_index(index, shape, name, where, path.name), math.prod(shape)))

        infos = check_archive(path, where)  # read_fmu checked it too; the file may have changed since
        self._log: list[str] = []
        self._tmpdir = tempfile.mkdtemp(prefix="cosim-fmu-")
        cwd = os.getcwd()
        ctype = locale.setlocale(locale.LC_CTYPE)
        try:  # the folder goes with any failure from here on (close() removes it)
            try:
                extract_archive(path, infos, self._tmpdir)
            except FMUError:
                raise
            except Exception as e:  # a bad CRC, a truncated entry, an unsupported compression, a full disk
                raise FMUError(f"{where}: {path}: cannot be extracted ({_first_line(e)})") from None
            if self.kind == "ME":
                self._init_model_exchange(md, path, where, start_vars, in_vars, out_vars, rtol)
            else:
                self._init_co_simulation(md, path, where, start_vars, in_vars, out_vars)
            self._bind_scaling(input_scale, output_scale)
        except BaseException:
            os.chdir(cwd)  # fmpy leaves the process in binaries/<platform> when the library fails to load
            self.close()
            raise
        finally:
            # Dymola's FMUs call setlocale(LC_ALL, "C") when instantiated; the character
            # type is Python's default file encoding: put it back (numbers stay "C")
            if locale.setlocale(locale.LC_CTYPE) != ctype:
                locale.setlocale(locale.LC_CTYPE, ctype)

    def _init_co_simulation(self, md, path, where, start_vars, in_vars, out_vars) -> None:
        self._load(md, path, where, FMU2Slave, FMU3Slave, md.coSimulation.modelIdentifier)
        self._initialise(md, path, where, start_vars)
        self._arrays(in_vars, out_vars)
        dll, c = self._slave.dll, self._slave.component
        self._c = c
        if self.fmi_version.startswith("2"):
            self._set, self._get, self._do = dll.fmi2SetReal, dll.fmi2GetReal, dll.fmi2DoStep
            # noSetFMUStatePriorToCurrentPoint: promised only when nothing will roll the state back
            self._step_args: tuple = (0 if self.rollback else 1,)
        else:
            self._set, self._get, self._do = dll.fmi3SetFloat64, dll.fmi3GetFloat64, dll.fmi3DoStep
            # eventHandlingNeeded (no event mode: instantiated with eventModeUsed false), terminateSimulation, earlyReturn
            self._flags = [ctypes.c_bool() for _ in range(3)]
            self._last_time = ctypes.c_double()
            self._step_args = (not self.rollback, *[ctypes.byref(f) for f in self._flags], ctypes.byref(self._last_time))
        if self._in_pos is not None:  # the arrays' other elements keep the values the FMU starts with
            self._check(self._get(c, self._in_vr, self._in_nvr, self._in_buf, self._in_nval), "get inputs", 0.0)
            for j, p in enumerate(self._in_pos):
                self.u[j] = self._in_buf[p]
        self._check(self._get(c, self._out_vr, self._out_nvr, self._out_buf, *self._n_values(self._out_nval)), "get outputs", 0.0)
        self._gather_outputs()
        self._raw_step = self._bind_step()
        if self.step_size:
            self._raw_step = self._split(self._raw_step, self.step_size)

    def _load(self, md, path, where, fmi2_class, fmi3_class, identifier: str) -> None:
        """Load the binary and instantiate (FMI 2 with the experiment set up); FMUError naming
        the file if that fails (the extraction folder removed)."""
        try:
            if md.fmiVersion.startswith("2"):
                self._slave = fmi2_class(guid=md.guid, unzipDirectory=self._tmpdir, modelIdentifier=identifier, instanceName=self.label)
                self._instantiate2()
                self._slave.setupExperiment(tolerance=self._tolerance, startTime=0.0, stopTime=self._stop_time)
            else:
                self._slave = fmi3_class(guid=md.guid, unzipDirectory=self._tmpdir, modelIdentifier=identifier, instanceName=self.label)
                self._slave.instantiate(logMessage=self._log_fmi3)
        except Exception as e:
            self._cleanup()
            raise FMUError(f"{where}: cannot load {path.name}: {load_error(e)}{self._last_log()}") from None
        self._loaded = True

    def _initialise(self, md, path, where, start_vars, then=None) -> None:
        """Start values, initialization mode and out of it (then ``then()``); FMUError naming
        the file and the FMU's last log line if any call fails (the instance closed)."""
        try:
            self._apply_start_values(start_vars)
            self._enter_initialization(md)
            self._slave.exitInitializationMode()
            if then is not None:
                then()
        except FMUError as e:
            self.close()
            raise FMUError(f"{where}: {path.name}: {str(e).removeprefix(self.label + ': ')}") from None
        except Exception as e:
            message = f"{where}: {path.name} failed to initialise: {_first_line(e)}{self._last_log()}"  # before close() logs more
            self.close()
            raise FMUError(message) from None

    def _enter_initialization(self, md) -> None:
        """Initialization mode as the standard sets it up: start time 0, the exporter's
        default tolerance where it gives one and the run's stop time where it is known (FMI 3
        takes them here, FMI 2 in setupExperiment)."""
        if md.fmiVersion.startswith("2"):
            self._slave.enterInitializationMode()
        else:
            self._slave.enterInitializationMode(tolerance=self._tolerance, startTime=0.0, stopTime=self._stop_time)

    def _instantiate2(self) -> None:
        # Our own logger, without fmpy's addLoggerProxy: the proxy has one process-wide
        # target, which would dangle once this instance is gone. The logger is
        # variadic in C; its fixed arguments still arrive, the message unformatted.
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(self._log_fmi2)
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self._slave.instantiate(callbacks=self._callbacks)

    def _arrays(self, in_vars, out_vars) -> None:
        """The value references and buffers the FMU calls take. Scalars: ``u``/``y`` are the
        buffers. Array elements: the buffers hold every element of each array variable
        (nValues), ``_in_pos``/``_out_pos`` say where each of ``u``/``y`` sits in them."""
        c_vr = ctypes.c_uint32
        self.u = (ctypes.c_double * len(in_vars))()
        self.y = (ctypes.c_double * len(out_vars))()
        self._nu, self._ny = len(in_vars), len(out_vars)
        self._u_raw, self._y_raw = self.u, self.y  # what the FMU sees (before scaling)
        (in_vr, self._in_nval, self._in_pos), (out_vr, self._out_nval, self._out_pos) = _layout(self._in_el), _layout(self._out_el)
        self._in_vr, self._out_vr = (c_vr * len(in_vr))(*in_vr), (c_vr * len(out_vr))(*out_vr)
        self._in_nvr, self._out_nvr = len(in_vr), len(out_vr)
        self._in_buf = self.u if self._in_pos is None else (ctypes.c_double * self._in_nval)()
        self._out_buf = self.y if self._out_pos is None else (ctypes.c_double * self._out_nval)()

    def _gather_outputs(self) -> None:
        if self._out_pos is not None:
            buf, y = self._out_buf, self._y_raw
            for j, p in enumerate(self._out_pos):
                y[j] = buf[p]

    def _scatter_inputs(self) -> None:
        if self._in_pos is not None:
            buf, u = self._in_buf, self._u_raw
            for j, p in enumerate(self._in_pos):
                buf[p] = u[j]

    def _bind_scaling(self, input_scale: float, output_scale: float) -> None:
        """``u``/``y`` in the loop's units; the FMU sees ``input_scale·u[0]`` and its first
        output is multiplied by ``output_scale`` (the other inputs and outputs as they are)."""
        self.input_scale, self.output_scale = float(input_scale), float(output_scale)
        if self.input_scale == 1.0 and self.output_scale == 1.0:
            self.step = self._raw_step
            return
        raw_u, raw_y, raw_step = self.u, self.y, self._raw_step
        self.u = u = (ctypes.c_double * self._nu)()
        self.y = y = (ctypes.c_double * self._ny)()
        ki, ko, nu, ny = self.input_scale, self.output_scale, self._nu, self._ny

        def step(t: float, h: float) -> None:
            raw_u[0] = ki * u[0]
            for i in range(1, nu):
                raw_u[i] = u[i]
            raw_step(t, h)
            y[0] = ko * raw_y[0]
            for i in range(1, ny):
                y[i] = raw_y[i]

        self.step = step
        for i in range(ny):
            y[i] = raw_y[i]
        y[0] = ko * raw_y[0]

    def _init_model_exchange(self, md, path, where, start_vars, in_vars, out_vars, rtol) -> None:
        from fmpy.fmi2 import FMU2Model
        from fmpy.fmi3 import FMU3Model

        fmi2 = md.fmiVersion.startswith("2")
        self._load(md, path, where, FMU2Model, FMU3Model, md.modelExchange.modelIdentifier)
        fmu = self._slave

        def continuous_time() -> None:
            self._event_iteration(0.0)
            fmu.enterContinuousTimeMode()

        self._initialise(md, path, where, start_vars, continuous_time)
        self._arrays(in_vars, out_vars)
        self._set = fmu.setReal if fmi2 else fmu.setFloat64
        self._get = fmu.getReal if fmi2 else fmu.getFloat64
        if self._in_pos is not None:
            self._in_buf[:] = self._get(list(self._in_vr), self._in_nval)
            for j, p in enumerate(self._in_pos):
                self.u[j] = self._in_buf[p]
        # FMI 3 counts array states element by element; the model description lists arrays once
        self.n_states = md.numberOfContinuousStates if fmi2 else fmu.getNumberOfContinuousStates()
        from fmpy.sundials import CVodeSolver

        class _HeldInput:  # the inputs are held over the step: nothing to apply inside it
            def apply(self, t, **kwargs):
                pass

        self._solver = CVodeSolver(
            nx=self.n_states, nz=md.numberOfEventIndicators, get_x=fmu.getContinuousStates,
            set_x=fmu.setContinuousStates, get_dx=fmu.getDerivatives if fmi2 else fmu.getContinuousStateDerivatives,
            get_z=fmu.getEventIndicators, get_nominals=fmu.getNominalsOfContinuousStates, set_time=fmu.setTime,
            input=_HeldInput(), startTime=0.0, relativeTolerance=rtol, maxNumSteps=100000)
        self._dx = (ctypes.c_double * max(1, self.n_states))()
        self._pushed = list(self._get(list(self._in_vr))) if fmi2 else list(self._get(list(self._in_vr), self._in_nval))
        self._read_outputs(0.0)
        self._raw_step = self._me_step

    def _event_iteration(self, t: float) -> None:
        """Event mode until the discrete states settle; remembers the next time event."""
        fmu = self._slave
        update = fmu.newDiscreteStates if self.fmi_version.startswith("2") else fmu.updateDiscreteStates
        for _ in range(EVENT_ITERATIONS):
            needed, terminate, _, _, defined, next_time = update()
            if terminate:
                raise SimulationError(f"{self.label}: the FMU asked to terminate at t={t:.6g} s{self._last_log()}")
            if not needed:
                break
        else:
            raise SimulationError(f"{self.label}: the event iteration at t={t:.6g} s did not converge: the discrete "
                                  f"states still changed after {EVENT_ITERATIONS} passes{self._last_log()}")
        self._next_event = next_time if defined else math.inf

    def _read_outputs(self, t: float) -> None:
        # Outputs before any other evaluation: OpenModelica's ME FMUs compute outputs lazily,
        # and a getDerivatives call first leaves them stale (FMI allows either order).
        self._pull_outputs()
        if not all(math.isfinite(v) for v in self._y_raw):
            self._not_finite(t, "the step ending at")

    def _pull_outputs(self) -> None:
        """ME: read the outputs into ``_y_raw`` through fmpy's getters (all array elements)."""
        values = self._get(list(self._out_vr)) if self.fmi_version.startswith("2") else self._get(list(self._out_vr), self._out_nval)
        buf = self._out_buf
        for i, v in enumerate(values):
            buf[i] = v
        self._gather_outputs()

    def _push_inputs(self) -> None:
        """ME: write ``_u_raw`` (into its arrays) to the FMU."""
        self._scatter_inputs()
        self._set(list(self._in_vr), list(self._in_buf))

    def _apply_inputs(self, t: float) -> bool:
        """ME, at a communication point t: inputs that changed jump there, so they are set in
        event mode and the event iteration follows (as fmpy's own loop treats an input's
        discontinuity; discrete inputs may only change in event mode). True if they changed."""
        self._scatter_inputs()
        values = list(self._in_buf)
        if values == self._pushed:
            return False
        fmu = self._slave
        fmu.enterEventMode()
        self._set(list(self._in_vr), values)
        self._pushed = values
        self._event_iteration(t)
        fmu.enterContinuousTimeMode()
        return True

    def _me_step(self, t: float, h: float) -> None:
        """Hold ``u`` and integrate from ``t`` to ``t + h`` with CVode, through events."""
        fmu, solver = self._slave, self._solver
        try:
            fmu.setTime(t)
            self._apply_inputs(t)
            solver.reset(t)  # the held input jumps at t
            end, time = t + h, t
            while time < end - 1e-12 * max(1.0, abs(end)):
                target = min(end, self._next_event)
                state_event, _, time = solver.step(time, target)
                fmu.setTime(time)
                step_event = False
                if self.model_description.modelExchange.needsCompletedIntegratorStep:
                    step_event, terminate = fmu.completedIntegratorStep()
                    if terminate:
                        raise SimulationError(f"{self.label}: the FMU asked to terminate at t={time:.6g} s")
                time_event = abs(time - self._next_event) <= 1e-12 * max(1.0, abs(time))
                if state_event or time_event or step_event:
                    fmu.enterEventMode()
                    self._event_iteration(time)
                    fmu.enterContinuousTimeMode()
                    solver.reset(time)
        except SimulationError:
            raise
        except Exception as e:
            raise SimulationError(f"{self.label}: integration over [{t:.6g}, {t + h:.6g}] s failed: "
                                  f"{_first_line(e)}{self._last_log()}") from None
        self._read_outputs(t + h)

    # ------------------------------------------------------------------ hot path

    def _n_values(self, n: int) -> tuple:
        return () if self.fmi_version.startswith("2") else (n,)

    def _bind_step(self):
        """``step(t, h)`` with everything it touches bound as locals (the hot path)."""
        c, set_, do, get = self._c, self._set, self._do, self._get
        in_vr, nu, u, out_vr, ny, y = self._in_vr, self._in_nvr, self._in_buf, self._out_vr, self._out_nvr, self._out_buf
        nu_val, ny_val = self._in_nval, self._out_nval
        fail, isfinite, fmi2, not_finite = self._fail, math.isfinite, self.fmi_version.startswith("2"), self._not_finite
        names = ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal") if fmi2 else ("fmi3SetFloat64", "fmi3DoStep", "fmi3GetFloat64")
        # the variables each call takes, for the message
        names = (f"{names[0]}({', '.join(self.input_names)})", names[1], f"{names[2]}({', '.join(self.output_names)})")
        extra = self._step_args
        terminate, early = (None, None) if fmi2 else (self._flags[1], self._flags[2])
        stopped = self._stopped

        def step(t: float, h: float) -> None:
            """Set ``u``, advance from ``t`` by ``h`` seconds, read ``y``."""
            s = set_(c, in_vr, nu, u) if fmi2 else set_(c, in_vr, nu, u, nu_val)
            if s > 1:
                fail(names[0], s, t)
            s = do(c, t, h, *extra)
            if s > 1 or (not fmi2 and (terminate.value or early.value)):
                stopped(names[1], s, t, h)
            s = get(c, out_vr, ny, y) if fmi2 else get(c, out_vr, ny, y, ny_val)
            if s > 1:
                fail(names[2], s, t + h)
            if not isfinite(sum(y)):
                not_finite(t)

        if self._in_pos is None and self._out_pos is None:
            return step
        scatter, gather, array_step = self._scatter_inputs, self._gather_outputs, step

        def step(t: float, h: float) -> None:  # noqa: F811 — array elements: through the buffers
            scatter()
            array_step(t, h)
            gather()

        return step

    def _split(self, step, h: float):
        """``step(t, T)`` as T/h doSteps of ``h`` (T a whole multiple of h, to the nanosecond)."""
        label = self.label

        def split(t: float, T: float) -> None:
            n = round(T / h)
            if n < 1 or abs(n * h - T) > 1e-9:
                raise SimulationError(f"{label}: a step of {T:.9g} s at t={t:.6g} s is not a multiple of the FMU's fixed step {h:g} s")
            for j in range(n):
                step(t + j * h, h)

        return split

    def _stopped(self, call: str, status: int, t: float, h: float) -> None:
        """doStep did not complete [t, t + h]: the FMU asked to terminate (FMI 3's
        terminateSimulation; FMI 2's Discard with fmi2Terminated), returned early
        (earlyReturn, though not allowed at instantiation), or failed."""
        if self.fmi_version.startswith("2"):
            if status == 2:
                flag = ctypes.c_int()
                if self._slave.dll.fmi2GetBooleanStatus(self._c, 3, ctypes.byref(flag)) == 0 and flag.value:  # fmi2Terminated
                    raise SimulationError(f"{self.label}: the FMU asked to terminate the simulation at t={t:.6g} s "
                                          f"(fmi2DoStep returned Discard, fmi2Terminated){self._last_log()}")
        elif self._flags[1].value:
            raise SimulationError(f"{self.label}: the FMU asked to terminate the simulation at t={t:.6g} s "
                                  f"(fmi3DoStep terminateSimulation){self._last_log()}")
        elif self._flags[2].value:
            raise SimulationError(f"{self.label}: fmi3DoStep returned early at t={self._last_time.value:.6g} s of "
                                  f"[{t:.6g}, {t + h:.6g}] s, though instantiated without earlyReturnAllowed{self._last_log()}")
        self._fail(call, status, t)

    def probe_response(self, t: float, T: float, w: float | None, substeps: int = 8) -> tuple[float, float]:
        """The IPESH response ȳ = a + d·τ of the coming step [t, t + T] measured on the FMU:
        from its saved state, the output averaged over the step (trapezoid over ``substeps``
        sub-steps) with the input τ = 0 and τ = 1 (and ``w`` on the second input), then the
        state restored. Exact for an affine plant up to the trapezoid's O((T/substeps)²).
        Needs ``rollback`` (doStep then promises nothing about restoring states)."""
        if not self.rollback:
            raise FMUError(f"{self.label}: probing the response restores the FMU's state: load it with rollback=True")
        y = self.y
        y_now = y[0]
        state = self.save_state()
        try:
            averages = []
            for tau in (0.0, 1.0):
                self.restore_state(state)
                self.u[0] = tau
                if w is not None:
                    self.u[1] = w
                self.set_inputs(t)
                h, total, prev = T / substeps, 0.0, y[0]
                for j in range(substeps):
                    self.step(t + j * h, h)
                    total += (prev + y[0]) / 2
                    prev = y[0]
                averages.append(total / substeps)
            self.restore_state(state)
        finally:
            self.free_state(state)
        y[0] = y_now  # the buffer as the FMU's restored state gives it
        return averages[0], averages[1] - averages[0]

    # ------------------------------------------------------------------ the model's equations (linearization)

    @property
    def fmu(self):
        """The fmpy instance beneath (``FMU2Slave``/``FMU3Slave``, ``FMU2Model``/``FMU3Model``):
        the FMI calls one to one, for what the loop's interface does not cover."""
        return self._slave

    @property
    def scalar_signals(self) -> bool:
        """Every input and output is a variable of its own (no FMI 3 array elements)."""
        return self._in_pos is None and self._out_pos is None

    def put_inputs(self, values) -> None:
        """Model exchange: write input values in the FMU's units (no scaling) in its current
        mode, without events — to evaluate its equations at a point, not to step it."""
        self._u_raw[:len(values)] = list(values)
        self._push_inputs()

    def raw_outputs(self) -> list[float]:
        """Model exchange: the outputs as the FMU computes them now, in its units."""
        self._pull_outputs()
        return list(self._y_raw)

    def last_log(self) -> str:
        """`` (the FMU's last log message)`` for an error message, or ``""``."""
        return self._last_log()

    def save_state(self):
        """The FMU's whole state (fmi2GetFMUstate / fmi3GetFMUState), for :meth:`restore_state`."""
        s = self._slave
        return s.getFMUstate() if self.fmi_version.startswith("2") else s.getFMUState()

    def restore_state(self, state) -> None:
        s = self._slave
        (s.setFMUstate if self.fmi_version.startswith("2") else s.setFMUState)(state)

    def free_state(self, state) -> None:
        s = self._slave
        (s.freeFMUstate if self.fmi_version.startswith("2") else s.freeFMUState)(state)

    def current_inputs(self) -> list[float]:
        """The FMU's input values now (their start values before any step), into ``u``."""
        fmi2 = self.fmi_version.startswith("2")
        if self.kind == "ME":
            values = self._get(list(self._in_vr)) if fmi2 else self._get(list(self._in_vr), self._in_nval)
            for i, v in enumerate(values):
                self._in_buf[i] = v
        else:
            self._check(self._get(self._c, self._in_vr, self._in_nvr, self._in_buf, *self._n_values(self._in_nval)), "get inputs", 0.0)
        if self._in_pos is not None:
            for j, p in enumerate(self._in_pos):
                self._u_raw[j] = self._in_buf[p]
        return list(self._u_raw)

    def set_inputs(self, t: float) -> None:
        """Write ``u`` to the FMU without stepping (outputs with direct feedthrough follow)."""
        raw_u, raw_y = self._u_raw, self._y_raw
        if raw_u is not self.u:
            raw_u[0] = self.input_scale * self.u[0]
            for i in range(1, self._nu):
                raw_u[i] = self.u[i]
        if self.kind == "ME":
            self._slave.setTime(t)
            self._apply_inputs(t)
            self._pull_outputs()
        else:
            self._scatter_inputs()
            self._check(self._set(self._c, self._in_vr, self._in_nvr, self._in_buf, *self._n_values(self._in_nval)), "set inputs", t)
            self._check(self._get(self._c, self._out_vr, self._out_nvr, self._out_buf, *self._n_values(self._out_nval)), "get outputs", t)
            self._gather_outputs()
        if raw_y is not self.y:
            for i in range(self._ny):
                self.y[i] = raw_y[i]
            self.y[0] = self.output_scale * raw_y[0]

    # ------------------------------------------------------------------ housekeeping

    def _check(self, status: int, call: str, t: float) -> None:
        if status > 1:
            self._fail(call, status, t)

    def _not_finite(self, t: float, after: str = "doStep at") -> None:
        """Raise for the first non-finite output (its name: the order of ``outputs``)."""
        self._gather_outputs()
        i, bad = next(((i, v) for i, v in enumerate(self._y_raw) if not math.isfinite(v)), (0, math.nan))
        what = "NaN" if math.isnan(bad) else f"not finite ({bad})"
        raise SimulationError(f"{self.label}: output {self.output_names[i]!r} is {what} after {after} t={t:.6g} s")

    def _fail(self, call: str, status: int, t: float) -> None:
        name = STATUS[status] if 0 <= status < len(STATUS) else str(status)
        raise SimulationError(f"{self.label}: {call} at t={t:.6g} s returned {name}{self._last_log()}")

    def _apply_start_values(self, start_vars: dict) -> None:
        """Start values before initialisation; FMI 3 structural parameters (array sizes)
        first, in configuration mode, since the other arrays' sizes follow them."""
        s = self._slave
        structural = {v: x for v, x in start_vars.items() if v.causality == "structuralParameter"}
        if structural:
            try:
                s.enterConfigurationMode()
            except Exception as e:
                names = ", ".join(v.name for v in structural)
                raise FMUError(f"{self.label}: structural parameter(s) {names}: the FMU refused configuration mode "
                               f"({_first_line(e)}{self._last_log()}); leave them at their start values") from None
            try:
                self._set_values(structural)
                s.exitConfigurationMode()
            except Exception as e:
                names = ", ".join(v.name for v in structural)
                raise FMUError(f"{self.label}: structural parameter(s) {names}: the FMU refused them in configuration "
                               f"mode ({_first_line(e)}{self._last_log()}); leave them at their start values") from None
        self._set_values({v: x for v, x in start_vars.items() if v not in structural})

    def _set_values(self, start_vars: dict) -> None:
        s = self._slave
        for var, value in start_vars.items():
            vr = [var.valueReference]
            kind = var.type
            try:
                if kind in ("Real", "Float64", "Float32") and isinstance(value, (list, tuple)):
                    import numpy as np  # an FMI 3 array, row-major

                    s.setFloat64(vr, [float(x) for x in np.asarray(value, dtype=float).ravel()]) if kind == "Float64" else \
                        s.setFloat32(vr, [float(x) for x in np.asarray(value, dtype=float).ravel()])
                elif kind in ("Real", "Float64", "Float32"):
                    (s.setReal if self.fmi_version.startswith("2") else getattr(s, "set" + kind))(vr, [float(value)])
                elif kind in ("Integer", "Int32", "Int64", "Int16", "Int8", "UInt32", "UInt64", "UInt16", "UInt8", "Enumeration"):
                    if isinstance(value, bool) or int(value) != value:
                        raise FMUError(f"{self.label}: parameter {var.name!r} is an integer, got {value!r}")
                    if self.fmi_version.startswith("2"):
                        s.setInteger(vr, [int(value)])
                    else:
                        getattr(s, "set" + ("Int32" if kind == "Enumeration" else kind))(vr, [int(value)])
                elif kind == "Boolean":
                    s.setBoolean(vr, [bool(value)])
                elif kind == "String":
                    s.setString(vr, [str(value)])
                else:
                    raise FMUError(f"{self.label}: parameter {var.name!r} has unsupported type {kind}")
            except (TypeError, ValueError):
                raise FMUError(f"{self.label}: parameter {var.name!r} ({kind}) cannot take {value!r}") from None

    def _log_fmi2(self, env, instance, status, category, message) -> None:
        self._log.append(message.decode("utf-8", "replace").replace("%%", "%") if message else "")

    def _log_fmi3(self, env, status, category, message) -> None:
        self._log.append(message.decode("utf-8", "replace") if message else "")

    def _last_log(self) -> str:
        return f" ({self._log[-1]})" if self._log else ""

    def close(self) -> None:
        if getattr(self, "_loaded", False):
            self._loaded = False
            self._solver = None  # frees CVode before the library goes
            try:
                self._slave.terminate()
            except Exception:
                pass
            try:
                self._slave.freeInstance()
            except Exception:
                pass
        self._cleanup()

    def _cleanup(self) -> None:
        shutil.rmtree(self._tmpdir, ignore_errors=True)

    def __enter__(self) -> "FMUModel":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


_LOADABLE: dict[tuple, str | None] = {}  # (path, mtime, size) → None or why its binary does not load


def load_error(e: BaseException) -> str:
    """What the dynamic loader's (or fmpy's binding) error ``e`` means, and what to do."""
    import re

    text = str(e)
    m = re.search(r"([\w.+-]+\.so[\w.]*): cannot open shared object file", text)
    if m:
        return (f"its binary needs the shared library {m.group(1)}, which is not installed on this system: "
                f"install it (the package that provides {m.group(1)}) or re-export the FMU for this platform")
    m = re.search(r"undefined symbol: (\w+)", text)
    if m:
        return (f"its binary does not export {m.group(1)}, a function every FMI {'3' if m.group(1).startswith('fmi3') else '2'} "
                f"binary must provide: the FMU is incomplete; re-export it with a tool that exports all FMI functions")
    return _first_line(e)


def check_loadable(path: Path, where: str) -> None:
    """Load the FMU's binary (without instantiating it) as the run will, so that a missing
    shared library or FMI function is reported before anything runs; FMUError naming
    ``where``.fmu. Cached while the file is unchanged."""
    st = path.stat()
    key = (str(path.resolve()), st.st_mtime_ns, st.st_size)
    if key not in _LOADABLE:
        _LOADABLE[key] = _load_problem(path, where)
    if _LOADABLE[key] is not None:
        raise FMUError(f"{where}.fmu: cannot load {path.name}: {_LOADABLE[key]}")


def _load_problem(path: Path, where: str) -> str | None:
    from fmpy.fmi2 import FMU2Model
    from fmpy.fmi3 import FMU3Model

    md = read_fmu(path, f"{where}.fmu")
    cs = md.coSimulation is not None
    v2 = md.fmiVersion.startswith("2")
    cls = (FMU2Slave if v2 else FMU3Slave) if cs else (FMU2Model if v2 else FMU3Model)
    identifier = (md.coSimulation if cs else md.modelExchange).modelIdentifier
    tmp = tempfile.mkdtemp(prefix="cosim-fmu-")
    cwd = os.getcwd()
    try:
        infos = [i for i in check_archive(path, where) if i.filename.startswith("binaries/")]  # all the loader reads
        try:
            extract_archive(path, infos, tmp)
        except FMUError:
            raise
        except Exception as e:  # a bad CRC, a truncated entry, a full disk: as the run's own extraction says
            raise FMUError(f"{where}.fmu: {path}: cannot be extracted ({_first_line(e)})") from None
        fmu = cls(guid=md.guid, unzipDirectory=tmp, modelIdentifier=identifier)
        fmu.freeLibrary()
        return None
    except FMUError:
        raise
    except Exception as e:
        return load_error(e)
    finally:
        os.chdir(cwd)  # fmpy stays in binaries/<platform> when loading fails
        shutil.rmtree(tmp, ignore_errors=True)
