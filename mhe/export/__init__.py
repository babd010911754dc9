"""C export of the MHE step: generate (CasADi code generation + a thin C API), build (make or
cmake and gcc against the CasADi wheel), load (ctypes), with a content hash so that an
unchanged problem is not rebuilt; a vehicle export also gets the program ``mhe_run`` (a drive's
``accel.csv`` and ``gps.csv``, with the aiding channels ``gyro.csv`` and ``odometry.csv`` ->
``trajectory.csv``, the sliding-window logic of
:class:`mhe.filter.SlidingWindow`). See :mod:`mhe.export.functions`, :mod:`mhe.export.generate`,
:mod:`mhe.export.build`, :mod:`mhe.export.load`, :mod:`mhe.export.vehicle`.
"""
