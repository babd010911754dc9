"""Reconstruction: the estimators that turn a drive's GPS fixes, accelerometer swarm and
optional aiding sensors into a trajectory with its uncertainty.

* the vehicle problem: configuration, node grid, channels and stage data (:mod:`mhe.problem`,
  :mod:`mhe.aiding_channels`, :mod:`mhe.gnss_velocity`, :mod:`mhe.stages`, :mod:`mhe.noise`,
  :mod:`mhe.standstill`, the level-road grade's spread from the fixes :mod:`mhe.road_grade`)
  and its start (:mod:`mhe.initialise`);
* the window NLP and its solvers: multiple shooting with the process noise as decision
  variables (:mod:`mhe.window`), the arrival cost (:mod:`mhe.arrival`; carried to second
  order by the divided-difference filter of :mod:`mhe.second_order`), the compiled stage
  model and the Kalman/RTS passes in C that every estimator's Gauss-Newton step is
  (:mod:`mhe.kalman`, :mod:`mhe.kalman_c`);
* the estimators: the sliding-window MHE (:mod:`mhe.filter`), the full-horizon smoother
  (:mod:`mhe.smoother`), the EKF baseline (:mod:`mhe.ekf`), the posterior Cramer-Rao bound
  (:mod:`mhe.bound`), and the whole reconstruction down its fallback chain to GNSS alone
  (:mod:`mhe.reconstruct`, :mod:`mhe.fallback`, :mod:`mhe.gps_interpolation`);
* the MHE step as generated C (:mod:`mhe.export`).

Imports :mod:`models`, never :mod:`calibration` or :mod:`swarmnav`.
"""
