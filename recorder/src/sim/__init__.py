"""The simulated rig: a seeded physics model of the seven-chamber actuator.

See `docs/simulator.md` for the equations and every parameter's source.
"""

from punctures.recorder.sim.params import SimParams
from punctures.recorder.sim.rig import SIMULATOR_VERSION, SimulatedRig

__all__ = ["SIMULATOR_VERSION", "SimParams", "SimulatedRig"]
