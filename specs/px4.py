"""PX4 parameters the bench shares across layers (values of PX4 v1.14 defaults)."""

from __future__ import annotations

#: MPC_THR_HOVER [-]: the normalized thrust at which the vehicle hovers, i.e. the rates+thrust
#: calibration thrust_normalized = MPC_THR_HOVER * u_z / (m g) used by the controller's outer loop,
#: the sim's emulated rate loop, the PX4 emulator and the plant node's failsafe.
MPC_THR_HOVER = 0.5
