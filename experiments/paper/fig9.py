"""Fig. 9 of the paper (section 6.2): the environment damping v_e.

v_e in {0.1, 0.3, 1, 3, 10} N s/m at k_e = 100 N/m, PD^mu SMC with the observer: the
panels of Fig. 8 ((a) contact force, (b) its detail at the collision, (c) control voltage,
(d) its detail), the PNG with its data as NPZ, a JSON of per-scenario metrics from one
``flexjax.simulate_batch`` and a verdict per claim of the paper. Run
``flexjax fig9 [--out PATH] [--json PATH] [--surface S] [--values X ...]``.
"""

from __future__ import annotations

from .fig8 import environment_figure

SPEC = environment_figure("fig9", "v_e", (0.1, 0.3, 1.0, 3.0, 10.0), "Environment damping", "k_e")
add_arguments, run = SPEC.add_arguments, SPEC.run
