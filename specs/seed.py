"""Seed Table 1: the nominal vehicle (DJI-450 class), the one place its values are written.

The plant's true parameters (``plant/params.py``), the controller's nominal model
(``controller/interface.py: NominalModel``), the rigid-body tuning model and the synthetic
dashboard flight all take their defaults from here.
"""

from __future__ import annotations

#: m^N [kg], seed Table 1.
MASS_KG = 1.80
#: l [m], centre to rotor, seed Table 1.
ARM_LENGTH_M = 0.225
#: (Jxx, Jyy, Jzz) [kg m^2], seed Table 1 (bifilar pendulum, Fig. 4).
INERTIA_KG_M2: tuple[float, float, float] = (0.0232, 0.0249, 0.0342)
#: g [m/s^2], seed Table 1.
GRAVITY_M_S2 = 9.81
