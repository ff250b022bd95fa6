"""OpenSim for the tests that compare with it: skipped (with the reason)
where no CPython 3.11 runs them, since OpenSim 4.6 ships a wheel for 3.11
only; elsewhere a missing install is a failure, not a skip. No opensim.log
is written into the working directory, and only warnings and errors print.
"""

import sys

import pytest

if sys.version_info[:2] != (3, 11):
    pytest.skip(
        f"OpenSim 4.6 ships a wheel for CPython 3.11 only; this is {sys.version.split()[0]}",
        allow_module_level=True,
    )

import opensim as osim  # noqa: E402

osim.Logger.removeFileSink()
osim.Logger.setLevelString("warn")
