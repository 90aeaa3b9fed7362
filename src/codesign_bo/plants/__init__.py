"""Plants: the case-study simulators behind the :mod:`codesign_bo.nested.protocols` seam."""
