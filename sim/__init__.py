"""The simulated deck: the other end of the drivers' wires, driven by one physical model."""
