"""The `pybullet` driver plugin: the simulated assembly cell."""
