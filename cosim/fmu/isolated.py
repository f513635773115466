"""An FMU in a process of its own (``isolate: true``): its crash fails the run, not the host.

:class:`IsolatedFMU` has the interface the federates use of :class:`cosim.fmu.instance.FMUModel` —
the ctypes arrays ``u`` and ``y``, ``step(t, h)``, ``set_inputs(t)``, ``close()``, ``label``
— and forwards it to a child process (``python -m cosim.fmu.isolated``) that owns the real
FMUModel. One round trip per step over two pipes: the request carries ``t``, ``h`` and
``u`` as packed doubles, the answer ``y`` (or the error the child's FMUModel raised, re-raised
here with its message). Doubles travel bit for bit, so an isolated run gives the same
numbers as an in-process one.

The child dies with the parent (``PR_SET_PDEATHSIG`` on Linux, and end-of-file on its
request pipe everywhere), ignores SIGINT (Ctrl-C reaches the whole process group; the
parent stops the run between two grants and closes the child), and extracts the FMU under
a temporary folder the parent owns and removes, also after a crash. When the child dies
during a call the call raises :class:`SimulationError`: ``loop1.plant: the FMU process
died (signal SIGABRT) during doStep at t=2 s (its last words)``.
"""

from __future__ import annotations

import ctypes
import os
import pickle
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any, Sequence

from cosim.errors import CosimError, FMUError, SimulationError

_LEN = struct.Struct("<I")
_STEP, _SET, _PROBE, _QUIT = b"S", b"I", b"P", b"Q"
_OK, _ERR = b"K", b"E"
_ERRORS = {"FMUError": FMUError, "SimulationError": SimulationError}


class IsolatedFMU:
    """:class:`cosim.fmu.instance.FMUModel` (same arguments) run in a child process."""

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
        rollback: bool = False,
        step_size: float | None = None,
        stop_time: float | None = None,
    ) -> None:
        from cosim.fmu.system import read_model as read_fmu

        path = Path(path)
        self.label = label or path.stem
        self.rollback = rollback
        read_fmu(path, where or self.label)  # the pre-run checks here: a bad FMU never gets a process
        self._proc = None
        self._closed = False
        self._tmpdir = tempfile.mkdtemp(prefix="cosim-fmu-")  # the child's TMPDIR: removed by us, crash or not
        self._log = tempfile.TemporaryFile(dir=self._tmpdir)  # the child's stdout and stderr
        try:
            self._start()
            args = dict(path=str(path.resolve()), inputs=list(inputs), outputs=list(outputs),
                        start_values=start_values or {}, label=self.label, where=where,
                        input_scale=input_scale, output_scale=output_scale, rtol=rtol, kind=kind, rollback=rollback,
                        step_size=step_size, stop_time=stop_time)
            self._send_message(args)
            info = self._receive_message("instantiation", None)
            self.fmi_version, self.kind = info["fmi_version"], info["kind"]
            self.input_scale, self.output_scale = info["input_scale"], info["output_scale"]
            self.input_names, self.output_names = info["inputs"], info["outputs"]
            self._nu, self._ny = len(self.input_names), len(self.output_names)
            self.u = (ctypes.c_double * self._nu)()
            self.y = (ctypes.c_double * self._ny)(*info["y"])
        except BaseException:
            self.close()
            raise
        self._request = struct.Struct(f"<cdd{self._nu}d")
        self._answer_size = 1 + 8 * self._ny
        self.step = self._bind_step()

    def _start(self, mode: str = "fmu") -> None:
        to_child_r, to_child_w = os.pipe()
        from_child_r, from_child_w = os.pipe()
        env = dict(os.environ, TMPDIR=self._tmpdir)
        root = str(Path(__file__).resolve().parents[1])  # `cosim` importable whatever the cwd
        env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "cosim.fmu.isolated", str(to_child_r), str(from_child_w), str(os.getpid()), mode],
                pass_fds=(to_child_r, from_child_w), env=env, stdin=subprocess.DEVNULL,
                stdout=self._log, stderr=self._log, close_fds=True)
        except OSError as e:
            for fd in (to_child_r, to_child_w, from_child_r, from_child_w):
                os.close(fd)
            raise FMUError(f"{self.label}: cannot start the FMU process: {e}") from None
        os.close(to_child_r)
        os.close(from_child_w)
        self._w, self._r = to_child_w, from_child_r

    # ------------------------------------------------------------------ the exchange

    def _bind_step(self):
        pack, size, w, r, u, y, ny = self._request.pack, self._answer_size, self._w, self._r, self.u, self.y, self._ny
        write, read, memmove, ok = os.write, os.read, ctypes.memmove, _OK[0]
        slow = self._slow_answer

        def step(t: float, h: float) -> None:
            """Set ``u``, advance from ``t`` by ``h`` in the child, read ``y``."""
            try:
                write(w, pack(_STEP, t, h, *u))
            except OSError:  # the child is gone (EPIPE)
                slow(b"", "doStep", t)
            data = read(r, size)
            if len(data) == size and data[0] == ok:
                memmove(y, data[1:], 8 * ny)
            else:
                slow(data, "doStep", t)

        return step

    def set_inputs(self, t: float) -> None:
        """Write ``u`` to the FMU without stepping (outputs with direct feedthrough follow)."""
        self._call(_SET, t, 0.0, "set inputs")

    def probe_response(self, t: float, T: float, w: float | None, substeps: int = 8) -> tuple[float, float]:
        """:meth:`cosim.fmu.instance.FMUModel.probe_response`, in the child (its saved state stays there)."""
        values = [float(substeps)] + ([w] if self._nu > 1 else [])
        values += [0.0] * (self._nu - len(values))
        try:
            os.write(self._w, self._request.pack(_PROBE, t, T, *values))
        except OSError:
            self._died("the wave port's probe", t)
        return self._receive_message("the wave port's probe", t)

    def _call(self, op: bytes, t: float, h: float, what: str) -> None:
        try:
            os.write(self._w, self._request.pack(op, t, h, *self.u))
        except OSError:
            self._slow_answer(b"", what, t)
        data = os.read(self._r, self._answer_size)
        if len(data) == self._answer_size and data[0] == _OK[0]:
            ctypes.memmove(self.y, data[1:], 8 * self._ny)
        else:
            self._slow_answer(data, what, t)

    def _slow_answer(self, data: bytes, what: str, t: float) -> None:
        """A short read, an error from the child, or its death: complete, raise or report."""
        if data[:1] == _OK:
            data += self._read_exactly(self._answer_size - len(data), what, t)
            ctypes.memmove(self.y, data[1:], 8 * self._ny)
            return
        if data[:1] == _ERR:
            header = data[1:1 + _LEN.size]
            header += self._read_exactly(_LEN.size - len(header), what, t)
            (n,) = _LEN.unpack(header)
            body = data[1 + _LEN.size:]
            body += self._read_exactly(n - len(body), what, t)
            self._raise(pickle.loads(body))
        if data:
            raise SimulationError(f"{self.label}: garbled answer from the FMU process during {what} at t={t:.6g} s")
        self._died(what, t)

    def _read_exactly(self, n: int, what: str, t: float) -> bytes:
        parts = []
        while n > 0:
            chunk = os.read(self._r, n)
            if not chunk:
                self._died(what, t)
            parts.append(chunk)
            n -= len(chunk)
        return b"".join(parts)

    def _send_message(self, obj, what: str = "instantiation") -> None:
        data = pickle.dumps(obj)
        try:
            os.write(self._w, _LEN.pack(len(data)) + data)
        except OSError:
            self._died(what, None)

    def _receive_message(self, what: str, t: float):
        tag = self._read_exactly(1, what, t)
        (n,) = _LEN.unpack(self._read_exactly(_LEN.size, what, t))
        obj = pickle.loads(self._read_exactly(n, what, t))
        if tag == _ERR:
            self._raise(obj)
        return obj

    def _raise(self, error: tuple[str, str]) -> None:
        kind, message = error
        raise _ERRORS.get(kind, SimulationError)(message)

    def _died(self, what: str, t: float) -> None:
        proc = self._proc
        try:
            code = proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            code = proc.wait()
        if code < 0:
            try:
                how = f"signal {signal.Signals(-code).name}"
            except ValueError:
                how = f"signal {-code}"
        else:
            how = f"exit code {code}"
        last = self._last_words()
        when = f" at t={t:.6g} s" if t is not None else ""
        raise SimulationError(f"{self.label}: the FMU process died ({how}) during {what}{when}"
                              + (f" ({last})" if last else ""))

    def _last_words(self) -> str:
        try:
            self._log.seek(0)
            lines = [ln.strip() for ln in self._log.read().decode("utf-8", "replace").splitlines() if ln.strip()]
        except (OSError, ValueError):
            return ""
        return lines[-1][:300] if lines else ""

    # ------------------------------------------------------------------ housekeeping

    def close(self) -> None:
        """Stop the child (asked, then terminated, then killed) and remove its folder."""
        if self._closed:
            return
        self._closed = True
        proc = self._proc
        if proc is not None:
            if proc.poll() is None:
                try:
                    os.write(self._w, self._request.pack(_QUIT, 0.0, 0.0, *self.u) if hasattr(self, "_request")
                             else _QUIT)
                except OSError:
                    pass
            for fd in (self._w, self._r):
                try:
                    os.close(fd)
                except OSError:
                    pass
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        try:
            self._log.close()
        except OSError:
            pass
        shutil.rmtree(self._tmpdir, ignore_errors=True)

    def __enter__(self) -> "IsolatedFMU":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass


def call_isolated(function, label: str, what: str, **kwargs):
    """``function(**kwargs)`` (a module-level function of the FMU layer, whose arguments and
    result pickle) in a child process: a crash of the FMU's native code there raises
    :class:`SimulationError` naming ``label`` and ``what`` (e.g. ``linearization``) here."""
    child = IsolatedFMU.__new__(IsolatedFMU)
    child.label, child._proc, child._closed = label, None, False
    child._tmpdir = tempfile.mkdtemp(prefix="cosim-fmu-")
    child._log = tempfile.TemporaryFile(dir=child._tmpdir)
    try:
        child._start("call")
        child._send_message((function.__module__, function.__name__, kwargs), what)
        return child._receive_message(what, None)
    finally:
        child.close()


# ---------------------------------------------------------------------- the child


def _die_with_parent(parent: int) -> None:
    """SIGKILL this process when the parent goes (Linux); the pipe's EOF covers the rest."""
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:  # the parent died before prctl
        os._exit(1)


def _child(r: int, w: int, parent: int, mode: str = "fmu") -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    _die_with_parent(parent)

    def read_exactly(n: int) -> bytes:
        parts = []
        while n > 0:
            chunk = os.read(r, n)
            if not chunk:  # the parent is gone
                os._exit(0)
            parts.append(chunk)
            n -= len(chunk)
        return b"".join(parts)

    def send(tag: bytes, obj) -> None:
        data = pickle.dumps(obj)
        os.write(w, tag + _LEN.pack(len(data)) + data)

    (n,) = _LEN.unpack(read_exactly(_LEN.size))
    args = pickle.loads(read_exactly(n))
    if mode == "call":  # one function of the FMU layer (a linearization), its result sent back
        import importlib

        module, name, kwargs = args
        try:
            result = getattr(importlib.import_module(module), name)(**kwargs)
        except CosimError as e:
            send(_ERR, (type(e).__name__, str(e)))
            return
        except Exception as e:
            send(_ERR, ("FMUError", f"{kwargs.get('where', name)}: {name} failed: {type(e).__name__}: {e}"))
            return
        send(_OK, result)
        return
    from cosim.fmu.system import open_model

    try:
        model = open_model(**args)
    except CosimError as e:
        send(_ERR, (type(e).__name__, str(e)))
        return
    except Exception as e:  # anything else is still a one-line error at the parent
        send(_ERR, ("FMUError", f"{args['label']}: cannot load the FMU: {type(e).__name__}: {e}"))
        return
    nu, ny = len(args["inputs"]), len(args["outputs"])
    send(_OK, {"fmi_version": model.fmi_version, "kind": model.kind, "input_scale": model.input_scale,
               "output_scale": model.output_scale, "inputs": list(args["inputs"]), "outputs": list(args["outputs"]),
               "y": list(model.y)})
    request = struct.Struct(f"<cdd{nu}d")
    size = request.size
    u, y, step, set_inputs = model.u, model.y, model.step, model.set_inputs
    answer = struct.Struct(f"<c{ny}d").pack
    while True:
        data = os.read(r, size)
        if len(data) < size:
            if not data:  # the parent is gone
                break
            if data[:1] == _QUIT:
                break
            data += read_exactly(size - len(data))
        op, t, h, *values = request.unpack(data)
        if op == _QUIT:
            break
        for i, v in enumerate(values):
            u[i] = v
        try:
            if op == _STEP:
                step(t, h)
            elif op == _PROBE:
                send(_OK, model.probe_response(t, h, values[1] if nu > 1 else None, int(values[0])))
                continue
            else:
                set_inputs(t)
        except CosimError as e:
            send(_ERR, (type(e).__name__, str(e)))
            continue
        except Exception as e:
            send(_ERR, ("SimulationError", f"{args['label']}: {type(e).__name__} at t={t:.6g} s: {e}"))
            continue
        os.write(w, answer(_OK, *y))
    model.close()


if __name__ == "__main__":
    _child(int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), *sys.argv[4:5])
