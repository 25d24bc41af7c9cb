"""Fig. 10 of the paper (section 6.3): the stiffness k_e* of the hypothetical object.

k_e* in {1, 3, 5, 10, 20, 30, 100} N/m (the paper's design uses 10), PD^mu SMC with the
observer, k_e = 100 N/m: (a) tip angle against theta_d, (b) contact force against F_d,
(c) control voltage, (d) sliding surface sigma. Writes the PNG (its data as NPZ beside it)
and a JSON of per-scenario metrics from one ``flexjax.simulate_batch``; prints a verdict
per claim. Run ``flexjax fig10 [--out PATH] [--json PATH] [--surface S] [--values X ...]``.

Under our reading (SPEC, "What to expect") the paper's robustness claim for k_e* does not
hold: a soft hypothetical object (k_e* = 1) diverges, k_e* = 3 saturates the amplifier, and
a stiff one (k_e* >= 30) settles on the second equilibrium F = kappa (theta_l - theta_d),
kappa = k_e* l, far below F_d; k_e* = 20 is still creeping up at t_f.
"""

from __future__ import annotations

from .. import sweep as sw
from ..plotting import Panel, sigma_label
from ..style import RAD2DEG
from .figures import SweepFigure, off_scale

NAME = "k_e_star"


def panels(surface: str) -> tuple[Panel, ...]:
    """(a) tip angle, (b) contact force, (c) voltage, (d) sliding surface (also Fig. 12)."""
    return (
        Panel("theta_t", "(a) Tip angle", r"$\theta_t$ [deg]", scale=RAD2DEG, reference="theta_d"),
        Panel("F_e", "(b) Contact force", r"$F_e$ [N]", reference="F_d"),
        Panel("u", "(c) Control voltage", r"$u$ [V]", reference="v_sat"),
        Panel("sigma", "(d) Sliding surface", sigma_label(surface), reference="zero"),
    )


def claims(sweep: sw.Sweep) -> list[dict]:
    """The claims of section 6.3, measured."""
    e_p = [m["e_p_deg"] for m in sweep.metrics]
    bad = [
        sw.value_text(NAME, sweep.values[NAME][i]) + f": {o.note}"
        for i, o in enumerate(sweep.outcomes)
        if off_scale(o)
    ]
    return [
        sw.claim(
            "section 6.3: free-motion tracking is valid for every k_e*",
            max(e_p) - min(e_p) <= 1e-6 and max(e_p) <= 1.0,
            f"e_p = {min(e_p):.4f}-{max(e_p):.4f} deg for all {sweep.size} values (the "
            "impedance filter is idle before contact)",
        ),
        sw.regulation_claim(
            sweep,
            NAME,
            "section 6.3: in contact the force regulates to F_d for every k_e*",
        ),
        sw.claim(
            "section 6.3: the controller is robust to k_e* (no divergence, no saturation)",
            not bad,
            "; ".join(bad) or f"all {sweep.size} runs ok",
        ),
    ]


SPEC = SweepFigure(
    command="fig10",
    name=NAME,
    values=(1.0, 3.0, 5.0, 10.0, 20.0, 30.0, 100.0),
    title="Hypothetical object stiffness",
    held="k_e",
    panels=panels,
    claims=claims,
)
add_arguments, run = SPEC.add_arguments, SPEC.run
