"""Identification of a co-simulation FMU from its input/output data (no states named).

Independent truth: the project's LTI FMU stepped with the matrices written here, whose
poles, DC gain −C A⁻¹ B + D and transfer function C (sI − A)⁻¹ B + D are closed forms;
ARX data generated from known coefficients; a 20-sim black box from ``../shared/fmus``
(skipped where it is absent) whose encoder output is quantized to whole counts.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from cosim.errors import FMUError
from cosim.fmu import linearize as lz
from fmus import build_fmu, lti_start_values

ROOT = Path(__file__).resolve().parents[2]
SHARED = ROOT / ".." / "shared" / "fmus"


def test_a_pole_at_z_zero_is_a_one_line_error_not_a_scipy_warning():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(FMUError) as e:
            lz._continuous(np.array([[0.9, 0.0], [0.0, 0.0]]), np.ones((2, 1)), 0.01, "loop1.plant", "p.fmu")
    assert str(e.value).startswith("loop1.plant.linearization: ") and "\n" not in str(e.value)
