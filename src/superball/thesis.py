"""Reference numbers of Bruce's thesis (2016) that results are compared with, in one place.

Each constant names its section, figure or table. Distances of Table 6.1 are metres per 60 s trial.
"""

from __future__ import annotations

# ch. 3, landing
HUYGENS_G = 32.0  #: Huygens probe landing on Titan [G] (§3.6, ref. 105)
G_AT_1P5_M_RODS = 21.4  #: peak payload deceleration with 1.5 m rods at 15 m/s [G] (§3.4)
SAFE_G = 25.0  #: the success limit of a landing [G] (§3.5)

# ch. 6, locomotion
#: Table 6.1: mean distance [m] per 60 s trial by condition and column (None: not in the thesis; rolling is ours)
TABLE_6_1 = {
    "normal": {"mdgps_full_6": 25.307, "mdgps_limited_6": 24.141, "mdgps_limited_1": 20.008, "open_loop_mean": 25.076, "stepwise": 10.266, "rolling": None},
    "rocky": {"mdgps_full_6": 6.025, "mdgps_limited_6": 9.568, "mdgps_limited_1": 3.124, "open_loop_mean": 3.069, "stepwise": 1.734, "rolling": None},
    "uphill": {"mdgps_full_6": 18.547, "mdgps_limited_6": 16.107, "mdgps_limited_1": 13.573, "open_loop_mean": 7.721, "stepwise": 8.136, "rolling": None},
    "downhill": {"mdgps_full_6": 32.896, "mdgps_limited_6": 29.970, "mdgps_limited_1": 21.963, "open_loop_mean": 27.661, "stepwise": 11.264, "rolling": None},
    "gravity 10 %": {"mdgps_full_6": 19.505, "mdgps_limited_6": 16.966, "mdgps_limited_1": 13.927, "open_loop_mean": 18.024, "stepwise": 11.044, "rolling": None},
    "gravity 50 %": {"mdgps_full_6": 23.331, "mdgps_limited_6": 21.220, "mdgps_limited_1": 17.766, "open_loop_mean": 19.673, "stepwise": 10.310, "rolling": None},
    "gravity 200 %": {"mdgps_full_6": 27.600, "mdgps_limited_6": 26.715, "mdgps_limited_1": 21.680, "open_loop_mean": 24.865, "stepwise": 9.845, "rolling": None},
    "heavy robot": {"mdgps_full_6": 12.521, "mdgps_limited_6": 14.561, "mdgps_limited_1": 12.972, "open_loop_mean": 1.081, "stepwise": 10.550, "rolling": None},
    "end-cap failure": {"mdgps_full_6": 21.890, "mdgps_limited_6": 22.100, "mdgps_limited_1": None, "open_loop_mean": 10.291, "stepwise": 10.247, "rolling": None},
    "input noise 0 %": {"mdgps_full_6": 26.494, "mdgps_limited_6": 25.828, "mdgps_limited_1": None, "open_loop_mean": None, "stepwise": None, "rolling": None},
    "input noise 20 %": {"mdgps_full_6": 7.725, "mdgps_limited_6": 19.212, "mdgps_limited_1": None, "open_loop_mean": None, "stepwise": None, "rolling": None},
}  # fmt: skip
STEPWISE_M = TABLE_6_1["normal"]["stepwise"]  #: hand-engineered stepwise controller [m per 60 s]
MDGPS_FULL_M = TABLE_6_1["normal"]["mdgps_full_6"]  #: MDGPS, full observation, 6 initial states
MDGPS_LIMITED_M = TABLE_6_1["normal"]["mdgps_limited_6"]  #: MDGPS, limited observation, 6 initial states
COEVOLUTION_M = 32.0  #: best co-evolved gait, distance in 60 s (Fig. 6.10)
HARDWARE_M = (12.0, 9.0, 8.0)  #: SUPERball hardware trials of the learned policy, 100 s each (§6.3.3)
CRATER = {"gen0_success": 0.11, "gen1_success": 0.24, "full_success": 0.09, "half_success": 0.04}  #: §6.3.1

# Figs 3.4-3.6: the set-up of the MuJoCo vs Euler-Lagrange cross-validation
XVAL_ROD_LENGTH = 2.0  #: rod length [m]; at 1.5 m a rod reaches the payload mid-compression (E-L has no collisions)
XVAL_SPEED = 11.4  #: impact speed [m/s] of the NASA E-L drop script of the time (REFERENCE §2)

# ch. 5, state estimation
UKF_ALPHA, UKF_BETA, UKF_KAPPA = 0.0139, 2.0, 0.0  #: the UKF's sigma-point spread, prior and secondary scaling (§5.2)
