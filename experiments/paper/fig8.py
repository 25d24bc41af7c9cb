"""Fig. 8 of the paper (section 6.2): the environment stiffness k_e.

k_e in {10, 30, 100, 300, 1000} N/m at v_e = 1 N s/m, PD^mu SMC with the observer:
(a) contact force against F_d, (b) detail of (a) around the collision, (c) control voltage,
(d) detail of (c). Writes the PNG (its plotted data as NPZ beside it) and a JSON of
per-scenario metrics from one ``flexjax.simulate_batch``; prints a verdict per claim of
the paper. Run ``flexjax fig8 [--out PATH] [--json PATH] [--surface S] [--values X ...]``.

Under our reading (SPEC, "What to expect") the softest environment does not regulate: with
k_e = 10 N/m the force F_d needs a motor angle beyond theta_d + F_d/kappa and the loop
settles on the second equilibrium F = kappa (theta_l - theta_d) at about 2 N.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import numpy as np

from .. import sweep as sw
from ..plotting import Panel
from .figures import SweepFigure

DETAIL = (2.95, 3.45)  # s: the collision (contact at 3 s)

PANELS = (
    Panel("F_e", "(a) Contact force", r"$F_e$ [N]", reference="F_d"),
    Panel("F_e", "(b) Detail of (a): collision", r"$F_e$ [N]", xlim=DETAIL, reference="F_d"),
    Panel("u", "(c) Control voltage", r"$u$ [V]"),
    Panel("u", "(d) Detail of (c): collision", r"$u$ [V]", xlim=DETAIL),
)


def collision(series, F_d: float) -> tuple[int, float]:
    """(contact losses after the first touch, overshoot max F_e - F_d clipped at 0, N): how
    much the collision oscillates."""
    F = series["F_e"]
    touching = F > 0
    if not np.any(touching):
        return 0, 0.0
    after = touching[int(np.argmax(touching)) :]
    losses = int(np.count_nonzero(after[:-1] & ~after[1:]))
    return losses, max(float(np.max(F)) - F_d, 0.0)


def _non_increasing(values: Sequence[float], tol: float) -> bool:
    return all(b <= a + tol for a, b in zip(values, values[1:]))


def environment_claims(sweep: sw.Sweep, words: str) -> list[dict]:
    """The claims of section 6.2 for a sweep of k_e or v_e; ``words`` names it."""
    (name,) = sweep.names
    values = sweep.values[name]
    F_d = float(sweep.params.impedance.F_d)
    order = [i for i in np.argsort(values) if sweep.outcomes[i].tag != "diverged"]
    hits = [collision(sweep.series[i], F_d) for i in order]
    losses = [h[0] for h in hits]
    overshoot = [h[1] for h in hits]
    symbol, unit = sw.SWEPT[name][1], sw.PLAIN_UNITS[name]
    table = ", ".join(
        f"{values[i]:g}: {n} / {o:.2f} N" for i, n, o in zip(order, losses, overshoot)
    )
    return [
        sw.regulation_claim(
            sweep,
            name,
            f"section 6.2: the contact force regulates to F_d without steady-state error for "
            f"every {words}",
        ),
        sw.claim(
            f"section 6.2: the response is stable for every {words}",
            all(o.tag != "diverged" for o in sweep.outcomes),
            f"{sum(o.tag == 'diverged' for o in sweep.outcomes)} of {sweep.size} diverged",
        ),
        sw.claim(
            f"section 6.2: the slight collision oscillation of soft environments disappears "
            f"as the {words} grows",
            len(order) >= 2 and _non_increasing(losses, 0) and _non_increasing(overshoot, 0.05),
            f"contact losses after the first touch / force overshoot above F_d per {symbol} "
            f"[{unit}]: {table}",
        ),
        sw.saturation_claim(
            sweep, "section 6.1/6.2: the control voltage never saturates the amplifier"
        ),
    ]


def environment_figure(
    command: str, name: str, values: tuple[float, ...], title: str, held: str
) -> SweepFigure:
    """Figs. 8 and 9: a sweep of k_e or v_e with the panels and the claims of section 6.2."""
    words = f"{title.lower()} {sw.SWEPT[name][1]}"
    claims = functools.partial(environment_claims, words=words)
    return SweepFigure(
        command=command, name=name, values=values, title=title, held=held, panels=PANELS,
        claims=claims,
    )  # fmt: skip


SPEC = environment_figure(
    "fig8", "k_e", (10.0, 30.0, 100.0, 300.0, 1000.0), "Environment stiffness", held="v_e"
)
add_arguments, run = SPEC.add_arguments, SPEC.run
