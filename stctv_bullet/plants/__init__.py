"""The plants the closed loop can drive: the paper's model and the PyBullet multibody."""
