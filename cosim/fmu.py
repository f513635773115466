"""One co-simulation FMU instance, stepped through fmpy with a lean hot path.

:class:`FMUModel` mirrors fmpy's ``FMU2Slave`` / ``FMU3Slave`` for what a sampled loop needs:
set the inputs, ``doStep(t, h)`` with a communication step that may change every call, read
the outputs. The value references and the ctypes value arrays are allocated once, and the
hot path calls fmpy's bare function pointers (fmpy's high-level ``setReal``/``getReal``
build new ctypes arrays on every call: about twice the cost). Every call's status is
checked; a failure names the FMU, the time and the call.
"""

from __future__ import annotations

import ctypes
import difflib
import math
import shutil
import tempfile
import zipfile
from pathlib import Path
from typing import Any, Sequence

from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from fmpy.fmi2 import fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, calloc, free
from fmpy.fmi3 import FMU3Slave

from .errors import FMUError, SimulationError

STATUS = ["OK", "Warning", "Discard", "Error", "Fatal", "Pending"]


class FMUModel:
    """A co-simulation FMU with named real inputs and outputs.

    ``u`` and ``y`` are the preallocated ctypes arrays of the inputs and outputs, in the
    order given: write ``u[i]``, call :meth:`step`, read ``y[i]``.
    """

    def __init__(
        self,
        path: str | Path,
        inputs: Sequence[str],
        outputs: Sequence[str],
        start_values: dict[str, Any] | None = None,
        label: str | None = None,
        where: str = "",
    ) -> None:
        path = Path(path)
        self.label = label or path.stem
        where = where or self.label
        if not path.is_file():
            raise FMUError(f"{where}: FMU file {str(path)!r} not found")
        try:
            md = read_model_description(str(path), validate=False)
        except (zipfile.BadZipFile, KeyError, OSError, ValueError, Exception) as e:  # fmpy raises many kinds
            raise FMUError(f"{where}: {path}: not a readable FMU ({_first_line(e)})") from None
        if md.coSimulation is None:
            raise FMUError(f"{where}: {path.name} is not a co-simulation FMU (model exchange only)")
        self.fmi_version = md.fmiVersion
        self.model_description = md
        variables = {v.name: v for v in md.modelVariables}
        in_vars = [_lookup(variables, name, ("input",), where, "input", path.name) for name in inputs]
        out_vars = [_lookup(variables, name, ("output", "local"), where, "output", path.name) for name in outputs]
        start_vars = {}
        for name, value in (start_values or {}).items():
            var = _lookup(variables, name, ("parameter", "input"), where, "parameter", path.name)
            start_vars[var] = value

        self._tmpdir = tempfile.mkdtemp(prefix="cosim-fmu-")
        with zipfile.ZipFile(path) as archive:
            archive.extractall(self._tmpdir)
        self._log: list[str] = []
        identifier = md.coSimulation.modelIdentifier
        try:
            if md.fmiVersion.startswith("2"):
                self._slave = FMU2Slave(guid=md.guid, unzipDirectory=self._tmpdir, modelIdentifier=identifier, instanceName=self.label)
                # Our own logger, without fmpy's addLoggerProxy: the proxy has one process-wide
                # target, which would dangle once this instance is gone. The logger is
                # variadic in C; its fixed arguments still arrive, the message unformatted.
                self._callbacks = fmi2CallbackFunctions()
                self._callbacks.logger = fmi2CallbackLoggerTYPE(self._log_fmi2)
                self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
                self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
                self._slave.instantiate(callbacks=self._callbacks)
                self._slave.setupExperiment(startTime=0.0)
            else:
                self._slave = FMU3Slave(guid=md.guid, unzipDirectory=self._tmpdir, modelIdentifier=identifier, instanceName=self.label)
                self._slave.instantiate(logMessage=self._log_fmi3)
        except Exception as e:
            self._cleanup()
            raise FMUError(f"{where}: cannot load {path.name}: {_first_line(e)}{self._last_log()}") from None
        self._loaded = True
        try:
            self._apply_start_values(start_vars)
            self._slave.enterInitializationMode()
            self._slave.exitInitializationMode()
        except Exception as e:
            self.close()
            raise FMUError(f"{where}: {path.name} failed to initialise: {_first_line(e)}{self._last_log()}") from None

        c_vr = ctypes.c_uint32
        self._in_vr = (c_vr * len(in_vars))(*[v.valueReference for v in in_vars])
        self._out_vr = (c_vr * len(out_vars))(*[v.valueReference for v in out_vars])
        self.u = (ctypes.c_double * len(in_vars))()
        self.y = (ctypes.c_double * len(out_vars))()
        self._nu, self._ny = len(in_vars), len(out_vars)
        dll, c = self._slave.dll, self._slave.component
        self._c = c
        if self.fmi_version.startswith("2"):
            self._set, self._get, self._do = dll.fmi2SetReal, dll.fmi2GetReal, dll.fmi2DoStep
            self._step_args: tuple = (1,)  # noSetFMUStatePriorToCurrentPoint
        else:
            self._set, self._get, self._do = dll.fmi3SetFloat64, dll.fmi3GetFloat64, dll.fmi3DoStep
            self._flags = [ctypes.c_bool() for _ in range(3)]
            self._last_time = ctypes.c_double()
            self._step_args = (True, *[ctypes.byref(f) for f in self._flags], ctypes.byref(self._last_time))
        self._check(self._get(c, self._out_vr, self._ny, self.y, *self._n_values(self._ny)), "get outputs", 0.0)
        self.step = self._bind_step()

    # ------------------------------------------------------------------ hot path

    def _n_values(self, n: int) -> tuple:
        return () if self.fmi_version.startswith("2") else (n,)

    def _bind_step(self):
        """``step(t, h)`` with everything it touches bound as locals (the hot path)."""
        c, set_, do, get = self._c, self._set, self._do, self._get
        in_vr, nu, u, out_vr, ny, y = self._in_vr, self._nu, self.u, self._out_vr, self._ny, self.y
        fail, isfinite, fmi2 = self._fail, math.isfinite, self.fmi_version.startswith("2")
        names = ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal") if fmi2 else ("fmi3SetFloat64", "fmi3DoStep", "fmi3GetFloat64")
        extra = self._step_args

        def step(t: float, h: float) -> None:
            """Set ``u``, advance from ``t`` by ``h`` seconds, read ``y``."""
            s = set_(c, in_vr, nu, u) if fmi2 else set_(c, in_vr, nu, u, nu)
            if s > 1:
                fail(names[0], s, t)
            s = do(c, t, h, *extra)
            if s > 1:
                fail(names[1], s, t)
            s = get(c, out_vr, ny, y) if fmi2 else get(c, out_vr, ny, y, ny)
            if s > 1:
                fail(names[2], s, t + h)
            if not isfinite(sum(y)):
                bad = next(v for v in y if not isfinite(v))
                raise SimulationError(f"{self.label}: output is not finite ({bad}) after doStep at t={t:.6g} s")

        return step

    def set_inputs(self, t: float) -> None:
        """Write ``u`` to the FMU without stepping (outputs with direct feedthrough follow)."""
        n = self._n_values(self._nu)
        self._check(self._set(self._c, self._in_vr, self._nu, self.u, *n), "set inputs", t)
        self._check(self._get(self._c, self._out_vr, self._ny, self.y, *self._n_values(self._ny)), "get outputs", t)

    # ------------------------------------------------------------------ housekeeping

    def _check(self, status: int, call: str, t: float) -> None:
        if status > 1:
            self._fail(call, status, t)

    def _fail(self, call: str, status: int, t: float) -> None:
        name = STATUS[status] if 0 <= status < len(STATUS) else str(status)
        raise SimulationError(f"{self.label}: {call} at t={t:.6g} s returned {name}{self._last_log()}")

    def _apply_start_values(self, start_vars: dict) -> None:
        s = self._slave
        for var, value in start_vars.items():
            vr = [var.valueReference]
            kind = var.type
            try:
                if kind in ("Real", "Float64", "Float32"):
                    (s.setReal if self.fmi_version.startswith("2") else s.setFloat64)(vr, [float(value)])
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


def variable_names(path: str | Path, causality: str | None = None) -> list[str]:
    md = read_model_description(str(path), validate=False)
    return [v.name for v in md.modelVariables if causality is None or v.causality == causality]


def _lookup(variables: dict, name: str, causalities: tuple[str, ...], where: str, role: str, fmu: str):
    var = variables.get(name)
    if var is None or var.causality not in causalities:
        candidates = [n for n, v in variables.items() if v.causality in causalities]
        close = difflib.get_close_matches(name, candidates, n=3)
        if var is not None:
            hint = f"it is a {var.causality}"
        elif close:
            hint = "did you mean " + " or ".join(repr(c) for c in close) + "?"
        else:
            shown = ", ".join(candidates[:12]) + (" ..." if len(candidates) > 12 else "")
            hint = f"its {'/'.join(causalities)} variables are: {shown or 'none'}"
        raise FMUError(f"{where}: {fmu} has no {role} variable {name!r} ({hint})")
    return var


def _first_line(e: BaseException) -> str:
    text = str(e).strip() or type(e).__name__
    return text.splitlines()[0]
