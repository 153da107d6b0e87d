"""Gain design and stability analysis: pole placement on eq. (23), the LQR design of K_jc, and the
closed-loop poles of every controller's linear model."""
