"""Recording: the rig interface, perturbation protocols and the rigs themselves.

`rig.Rig` is what every rig offers the recorder; `sim.SimulatedRig` is the embedded
physics model, the serial rig (Arduino Mega over USB) implements the same interface.
"""
