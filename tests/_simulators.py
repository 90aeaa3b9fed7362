"""Simulators for the tests of the simulator's optimum (nested loop and campaigns)."""

from __future__ import annotations


class Counting:
    """A simulator that counts its sessions and raises KeyboardInterrupt at session ``stop``
    (a kill part-way through a search)."""

    def __init__(self, plant, stop=None):
        self.plant, self.stop, self.started = plant, stop, 0
        self.plant_space, self.control_space = plant.plant_space, plant.control_space

    def start(self, design):
        self.started += 1
        if self.stop is not None and self.started == self.stop:
            raise KeyboardInterrupt
        return self.plant.start(design)
