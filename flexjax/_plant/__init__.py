"""Block I of Fig. 3: the parameters (Tables I, II), the motor, gear, link and wall (eqs. (4)-(10)),
the hybrid stick-slip friction and wall events, and the terms known to vanish."""
