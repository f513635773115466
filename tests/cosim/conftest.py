"""Fixtures shared by the FMU tests."""

from __future__ import annotations

import tempfile

import pytest


@pytest.fixture
def temp_root(tmp_path, monkeypatch):
    """A private temp root: every ``cosim-fmu-*`` folder of the test lands (or not) here."""
    root = tmp_path / "tmp"
    root.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(root))
    monkeypatch.setenv("TMPDIR", str(root))
    return root
