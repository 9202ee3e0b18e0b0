"""The column layouts of system identification, by name: every position is derived from a names tuple.

`NAMES`: an estimate's values (`fit.Estimate.values`, bootstrap replicates, `noise`): the lumped
constants C1..C4 [kg m^2, N m/rad], the friction, the pendulum encoder's offset [rad], the arm spring.
`PARAM_COLUMNS`: a parameter row of the compiled shooting kernel (`shooting.simulate_batch`), the same
constants with b = beta C3 in place of the offset (`pem.param_row` builds one from values).
`Z_COLUMNS`: the prediction-error fit's variables (`pem`), C1 as C1 - C2^2/C3 and with the torque scale.
"""

from __future__ import annotations

NAMES = ("C1", "C2", "C3", "C4", "B_theta", "Tf_theta", "B_alpha", "Tf_alpha", "alpha_offset", "K_theta", "T_cable")
#: Positions in NAMES: the lumped constants are NAMES[:N_LUMPED], they and the friction NAMES[:N_CONSTANTS]
#: (what `split.params_from_constants` takes), and NAMES[:N_RIGID] the values of a rig without a spring.
N_LUMPED = NAMES.index("B_theta")
N_CONSTANTS = ALPHA_OFFSET = NAMES.index("alpha_offset")
N_RIGID = ALPHA_OFFSET + 1
B_THETA, K_THETA, T_CABLE = (NAMES.index(k) for k in ("B_theta", "K_theta", "T_cable"))
#: The friction's positions in NAMES (B_theta, Tf_theta, B_alpha, Tf_alpha).
FRICTION = slice(N_LUMPED, N_CONSTANTS)

PARAM_COLUMNS = ("C1", "C2", "C3", "C4", "b", "B_theta", "Tf_theta", "B_alpha", "Tf_alpha", "K_theta", "T_cable")
N_PARAMS = len(PARAM_COLUMNS)

Z_COLUMNS = (*NAMES[:N_RIGID], "torque_scale", "K_theta", "T_cable", "deadband", "delay")
Z_TORQUE_SCALE, Z_SPRING, Z_DEADBAND, Z_DELAY = (
    Z_COLUMNS.index(k) for k in ("torque_scale", "K_theta", "deadband", "delay")
)
