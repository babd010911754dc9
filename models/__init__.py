"""The physics of swarmnav: frames, gravity, the vehicle model, the swarm and GPS models, and
the simulator of drives and sensors.

Nothing here knows about files or the command line, and nothing here imports
``calibration``, ``mhe`` or ``swarmnav``.

Conventions
-----------
Frames
    ``n``  navigation frame: the local East-North-Up (ENU) tangent plane at the drive's origin,
           fixed to the Earth (it does *not* follow the vehicle). pymap3d converts between
           geodetic coordinates and this frame.
    ``b``  body frame: Forward-Left-Up (FLU), origin ``O_B`` at the centre of the rear axle.
    ``e``  Earth-centred Earth-fixed (ECEF), used only to place points on the ellipsoid.
    ``i``  inertial frame, needed only for the Earth-rotation terms.

Attitude
    Euler angles ZYX ``(yaw, pitch, roll)`` and ``mat_nb = Rz(yaw) @ Ry(pitch) @ Rx(roll)`` as in
    ROS REP 103, so that ``vec_n = mat_nb @ vec_b``. Yaw is 0 when the body x axis points East and
    grows counter-clockwise (towards North). With FLU and this rotation a positive pitch is
    nose-down, so ``u_dot = -v_bx sin(pitch)`` for a vehicle moving along its x axis (the seed's
    eq. (3) writes ``+sin`` with the opposite pitch sign). A positive roll lifts the left side.

Names
    ``vec_x`` is a vector, ``mat_ab`` a rotation matrix taking frame-``b`` coordinates into frame
    ``a``; a trailing frame letter says in which axes a vector is expressed: ``omega_nb_b`` is the
    angular rate of ``b`` relative to ``n`` in body axes, ``gravity_n`` normal gravity in ENU
    axes. The names of states, parameters and file columns, with their index slices, live in
    :mod:`models.names` and nowhere else.

Units
    SI and radians everywhere in the code. Files carry the unit in every column name
    (``roll_deg``, ``wz_rads``, ``fx_ms2``); degrees only for lat/lon/roll/pitch/yaw.

The accelerometer model (the seed's eq. (7) plus gravity, bias and scale)
    Sensor ``i`` at position ``p_i`` (body axes, metres from ``O_B``) with unit sensing axis
    ``beta_i`` measures the specific force along its axis::

        xi_i = s_i * beta_i . (a_O + alpha x p_i + omega x (omega x p_i) - g_b) + b_i + noise

    ``a_O`` is the inertial acceleration of ``O_B`` in body axes, ``omega`` and ``alpha`` the
    body's inertial angular rate and acceleration, ``g_b`` gravitation in body axes. Relative to
    the Earth-fixed ENU frame this becomes (:mod:`models.swarm`)::

        a_O - g_b = mat_bn (a_rel_n + 2 Omega_n x v_n - gamma_n)

    with ``gamma_n`` normal gravity (gravitation plus centrifugal) evaluated where the vehicle is
    and ``Omega_n`` the Earth's rotation in ENU axes. Earth rotation is on by default and can be
    switched off to reproduce the seed's Earth-fixed frame.

Gravity
    Normal gravity (Somigliana with the free-air correction) as a function of position. Its
    direction is the ellipsoid normal at the vehicle's position, expressed in the origin's ENU
    axes: it tilts by about 0.16 mrad per km from the origin's vertical (:mod:`models.gravity`).
"""
