"""Blocks II, III and the inner loop of Fig. 3: the estimator, the target impedance, the sliding
surfaces and law with the disturbance observer, scheduled gains and the desired trajectory (51)."""
