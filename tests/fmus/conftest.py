"""Shared fixtures for the ncs_lti FMU tests: one build per FMI version per
test run (in a temporary cache) and a thin uniform wrapper over fmpy's
FMU2Slave / FMU3Slave."""

from __future__ import annotations

import shutil
import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave, defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from fmpy.fmi3 import FMU3Slave

from fmus import build_fmu, value_references

VR = value_references()


@pytest.fixture(scope="session")
def fmu_cache_root(tmp_path_factory):
    """Root usable as $NCS_COSIM_CACHE; the test run's FMUs live in <root>/fmus."""
    return tmp_path_factory.mktemp("ncs_cosim_cache")


@pytest.fixture(scope="session")
def fmu_paths(fmu_cache_root):
    return {v: build_fmu(v, cache_dir=fmu_cache_root / "fmus") for v in (2, 3)}


@pytest.fixture(scope="session")
def unpacked(fmu_paths):
    dirs = {v: (extract(str(p)), read_model_description(str(p))) for v, p in fmu_paths.items()}
    yield dirs
    for d, _ in dirs.values():
        shutil.rmtree(d, ignore_errors=True)


@pytest.fixture(params=[2, 3], ids=["fmi2", "fmi3"])
def fmi_version(request):
    return request.param


class LtiSlave:
    """One initialized ncs_lti instance; values are addressed by variable name."""

    def __init__(self, version: int, unzipdir: str, md, start: dict | None = None, start_time: float = 0.0,
                 init: bool = True):
        self.version = version
        self.messages: list[tuple[int, str]] = []
        if version == 2:
            self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir, modelIdentifier="ncs_lti")

            def logger(env, name, status, category, message):
                # the FMI 2 message is a printf format; ncs_lti escapes '%' and passes no arguments
                self.messages.append((status, message.decode().replace("%%", "%")))

            # Keep references: ctypes callbacks must outlive the instance.  Do not use
            # fmpy.logging.addLoggerProxy here: it keeps ONE process-wide target, so it
            # would redirect (and, once this object is freed, crash) fmpy's own logger.
            self._logger = fmi2CallbackLoggerTYPE(logger)
            self._callbacks = fmi2CallbackFunctions()
            self._callbacks.logger = self._logger
            self._callbacks.allocateMemory = defaultCallbacks.allocateMemory
            self._callbacks.freeMemory = defaultCallbacks.freeMemory
            self.fmu.instantiate(callbacks=self._callbacks)
            self.fmu.setupExperiment(startTime=start_time)
        else:
            self.fmu = FMU3Slave(guid=md.guid, unzipDirectory=unzipdir, modelIdentifier="ncs_lti")

            def log3(env, status, category, message):
                self.messages.append((status, message.decode()))

            self.fmu.instantiate(logMessage=log3)
        self.start_time = start_time
        self.t = start_time
        self.closed = False
        if start:
            self.set(start)
        if init:
            self.initialize()

    def initialize(self):
        if self.version == 2:
            self.fmu.enterInitializationMode()
        else:
            self.fmu.enterInitializationMode(startTime=self.start_time)
        self.fmu.exitInitializationMode()

    def set(self, values: dict):
        ints = {k: v for k, v in values.items() if isinstance(v, (int, np.integer)) and not isinstance(v, bool)}
        reals = {k: float(v) for k, v in values.items() if k not in ints}
        set_int = self.fmu.setInteger if self.version == 2 else self.fmu.setInt32
        set_real = self.fmu.setReal if self.version == 2 else self.fmu.setFloat64
        if ints:
            set_int([VR[k] for k in ints], [int(v) for v in ints.values()])
        if reals:
            set_real([VR[k] for k in reals], list(reals.values()))

    def get(self, names) -> np.ndarray:
        get_real = self.fmu.getReal if self.version == 2 else self.fmu.getFloat64
        return np.array(get_real([VR[n] for n in names]))

    def get_int(self, names) -> list[int]:
        get_int = self.fmu.getInteger if self.version == 2 else self.fmu.getInt32
        return list(get_int([VR[n] for n in names]))

    def step(self, h: float):
        # the tests restore earlier states: doStep must not promise otherwise (the FMU holds it to that)
        res = self.fmu.doStep(self.t, h, noSetFMUStatePriorToCurrentPoint=False)
        self.t += h
        return res

    def get_state(self):
        return self.fmu.getFMUState()

    def set_state(self, s):
        self.fmu.setFMUState(s)

    def free_state(self, s):
        self.fmu.freeFMUState(s)

    def serialize(self, s) -> bytes:
        return self.fmu.serializeFMUstate(s) if self.version == 2 else self.fmu.serializeFMUState(s)

    def deserialize(self, data: bytes):
        return self.fmu.deSerializeFMUstate(data) if self.version == 2 else self.fmu.deserializeFMUState(data)

    def close(self):
        if not self.closed:
            self.closed = True
            try:
                self.fmu.terminate()
            except Exception:
                pass  # e.g. after an injected error
            self.fmu.freeInstance()


@pytest.fixture
def open_lti(unpacked):
    """Factory: open_lti(version, start_values, **kw) -> LtiSlave, freed at teardown."""
    opened: list[LtiSlave] = []

    def factory(version: int, start: dict | None = None, **kw) -> LtiSlave:
        unzipdir, md = unpacked[version]
        s = LtiSlave(version, unzipdir, md, start, **kw)
        opened.append(s)
        return s

    yield factory
    for s in reversed(opened):
        s.close()
