"""Findings: measured sentences, filled from the results, per Table III column, and the
conclusion (two to three lines for the README)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import flexjax as fj

from .plan import COLUMNS

# mathtext commands in the surfaces' figure labels -> the characters of the report
_GREEK = {r"\lambda": "λ", r"\mu": "μ", r"\alpha": "α", r"\beta": "β", r"\nu": "ν"}


def surface_name(surface: str) -> str:
    """The surface's label in the report ("PD^μ"), from its mathtext label."""
    text = fj.get_surface(surface).tex
    for command, char in _GREEK.items():
        text = text.replace(command, char)
    return text.replace("$", "").replace("{", "").replace("}", "")


def span(values: Sequence[float], digits: int = 2) -> str:
    """The range "low-high" of the finite ``values`` (one number if they agree to ``digits``)."""
    values = [v for v in values if v is not None and math.isfinite(v)]
    if not values:
        return "-"
    low, high = min(values), max(values)
    return f"{low:.{digits}f}" if f"{low:.{digits}f}" == f"{high:.{digits}f}" else (
        f"{low:.{digits}f}-{high:.{digits}f}")  # fmt: skip


def tolerance_text(gamma_c: Mapping) -> str:
    """The tolerances of the Gamma_c searches of the study's ``gamma_c`` part."""
    tols = {m["tolerance_deg"] for m in gamma_c["best_match"].values()}
    return ", ".join(f"{t:g}" for t in sorted(tols))


def operator_spread(data: Mapping, col: str, kind: str = "oustaloup") -> float:
    """Largest |difference| from GL full memory in ``col`` of the operators named ``kind*``."""
    return max(
        (m["diff_vs_gl_full"][col]["max_abs"] for k, m in data["table3"].items()
         if k.startswith(kind)),
        default=float("nan"),
    )  # fmt: skip


class _Facts:
    """What the sentences compare: ours (GL full memory), the paper's, the searches."""

    def __init__(self, data: Mapping):
        self.data = data
        self.meta = data["meta"]
        self.surfaces = self.meta["surfaces"]
        self.ours = data["table3"]["gl_full"]["rows"]
        self.paper = data["paper"]
        self.best = data["gamma_c"]["best_match"]
        self.fitted = [s for s in self.surfaces if self.best[s]["converged"]]
        joint = data["phi"]["joint_match"]
        self.hits = [(s, f) for s in self.surfaces for f in joint[s] if f["converged"]]
        self.misses = [s for s in self.surfaces if s not in {h[0] for h in self.hits}]

    def col(self, key: str, src: Mapping | None = None) -> str:
        return span([(src or self.ours)[s][key] for s in self.surfaces], 3)

    def every(self, names: Sequence[str]) -> str:
        if len(names) == len(self.surfaces) > 1:
            return "every surface"
        return ", ".join(map(surface_name, names))


def _e_p(x: _Facts) -> str:
    data, ours, paper, surfaces = x.data, x.ours, x.paper, x.surfaces
    free = [r["e_p_deg"] for s in surfaces for r in data["gamma_c"]["rows"][s] if r["gamma_c"] == 0]
    text = (
        f"Ours {x.col('e_p_deg')} deg, the paper's {x.col('e_p_deg', paper)} deg; the operator "
        f"moves e_p by at most {operator_spread(data, 'e_p_deg'):.0e} deg, while the Coulomb "
        f"friction the paper never gives sets it (Γ_c = 0 leaves {span(free, 3)} deg). "
    )
    if x.fitted:
        text += (
            f"Γ_c = {span([x.best[s]['gamma_c'] for s in x.fitted], 4)} N·m (SPEC: "
            f"{x.meta['preset']['plant.gamma_c']:g}) reproduces the paper's e_p of "
            f"{x.every(x.fitted)} to {tolerance_text(data['gamma_c'])} deg."
        )
    integral = [s for s in ("pid", "pi_lambda_d_mu") if s in surfaces]
    plain = [s for s in ("pd", "pd_mu") if s in surfaces]
    if integral and plain:

        def above(src):
            return min(src[s]["e_p_deg"] for s in integral) > max(src[s]["e_p_deg"] for s in plain)

        sweep = data["gamma_c"]["rows"]
        at = [
            {s: sweep[s][i] for s in surfaces}
            for i, g in enumerate(data["gamma_c"]["values"])
            if g > 0
        ]
        everywhere = all(above(rows) == above(ours) for rows in at)
        if above(paper) != above(ours):
            text += (
                " Not matched: the ranking; the paper puts the surfaces with an integral term "
                f"{'above' if above(paper) else 'below'} PD and PD^μ, ours "
                f"{'above' if above(ours) else 'below'}"
                + (", at every Γ_c > 0 of the sweep." if everywhere else ".")
            )
    return text


def _e_f(x: _Facts) -> str:
    data, ours, paper, surfaces = x.data, x.ours, x.paper, x.surfaces
    text = f"Ours {x.col('e_f_N')} N, the paper's {x.col('e_f_N', paper)} N"
    if len(surfaces) > 2:
        order = sorted(surfaces, key=lambda s: ours[s]["e_f_N"])
        same = order == sorted(surfaces, key=lambda s: paper[s]["e_f_N"])
        ranked = " < ".join(map(surface_name, order))
        text += (f", in the paper's ranking ({ranked})" if same else
                 f", ranked {ranked} (not the paper's order)")  # fmt: skip
    text += f"; the operator moves e_f by at most {operator_spread(data, 'e_f_N'):.0e} N"
    if "gl_short" in data["table3"]:
        text += f" (GL short memory: {operator_spread(data, 'e_f_N', 'gl_short'):.0e} N)"
    text += ". "
    if not x.fitted:
        return text
    text += (
        "The Γ_c fitted to e_p raises e_f only to "
        f"{span([x.best[s]['metrics']['e_f_N'] for s in x.fitted], 3)} N; a thinner boundary "
        "layer φ trades e_p for e_f"
    )
    if x.hits:
        s, f = x.hits[0]
        text += (
            f", and with Γ_c refitted to e_p it reaches {surface_name(s)}'s e_f (φ = "
            f"{f['phi']:.3f}, Γ_c = {f['gamma_c']:.4f} N·m: e_f {f['metrics']['e_f_N']:.4f} "
            f"vs {paper[s]['e_f_N']:.4f} N)"
        )
    text += ". "
    if x.misses:
        curve = data["phi"]["matched_curve"]
        tops = [
            max((f["metrics"]["e_f_N"] for f in curve[s] if f["converged"]), default=math.nan)
            for s in x.misses
        ]
        text += (
            f"For {', '.join(map(surface_name, x.misses))} it tops out at "
            f"{', '.join(f'{t:.3f}' for t in tops)} N (φ = {min(data['phi']['values']):g}, "
            "the end of the sweep), below the paper's "
            f"{', '.join(format(paper[s]['e_f_N'], '.3f') for s in x.misses)} N: the paper's "
            "spread between surfaces is explained by none of Γ_c, φ and the operator."
        )
    return text


def _rmse(x: _Facts) -> str:
    ours, paper, surfaces = x.ours, x.paper, x.surfaces
    gap_p = sum(paper[s]["e_p_deg"] - ours[s]["e_p_deg"] for s in surfaces)
    gap_f = sum(paper[s]["e_f_N"] - ours[s]["e_f_N"] for s in surfaces)
    text = (
        f"RMSE = e_p + e_f (degrees plus newtons, as the paper adds them), so its gap is theirs: "
        f"ours {x.col('rmse')}, the paper's {x.col('rmse', paper)}, "
        f"{100 * gap_f / max(gap_p + gap_f, 1e-300):.0f} % of the gap from e_f."
    )
    if x.hits:
        s, f = x.hits[0]
        text += (f" With the (Γ_c, φ) pair above {surface_name(s)} gives RMSE "
                 f"{f['metrics']['rmse']:.4f} (paper {paper[s]['rmse']:.4f}).")  # fmt: skip
    return text


# The degree-number readings quoted in the RMSV finding, in this order.
_QUOTED_READINGS = (
    ("plant_nominal_Jv", "J, v in plant and model"),
    ("plant_nominal_v", "v in plant and model"),
    ("plant_Jv", "J, v in the plant only"),
    ("plant_nominal_J", "J in plant and model"),
)


def _rmsv(x: _Facts) -> str:
    data, ours, paper, surfaces = x.data, x.ours, x.paper, x.surfaces
    scalars = x.meta["scalars"]
    deg = data["degree"]
    trace = x.meta["trace_surface"]
    post = deg["post_hoc"][trace]
    ideal = deg["ideal_tracking"]
    ours_sq = post["closed_loop_rad"]["rmsv_sq_by_phase_V2"]
    deg_sq = post["closed_loop_deg_numbers"]["rmsv_sq_by_phase_V2"]
    free_p, transient_p, held_p = list(ours_sq)
    loop_deg_free = math.sqrt(sum(ours_sq.values()) - ours_sq[free_p] + deg_sq[free_p])
    swept = [r["rmsv_V"] for s in surfaces for r in data["gamma_c"]["rows"][s]]
    swept += [r["rmsv_V"] for s in surfaces for r in data["phi"]["rows"][s]]
    torque = scalars["F_d_N"] * scalars["l_m"]
    text = (
        f"Ours {span([ours[s]['rmsv_V'] for s in surfaces])} V, the paper's "
        f"{span([paper[s]['rmsv_V'] for s in surfaces])} V; neither the operator (at most "
        f"{operator_spread(data, 'rmsv_V'):.0e} V) nor Γ_c or φ ({span(swept)} V over both "
        f"sweeps) closes it, since {100 * ours_sq[held_p] / sum(ours_sq.values()):.0f} % of our "
        f"RMSV² ({surface_name(trace)}) is holding F_d l = {torque:.1f} N·m in contact, which no "
        "unit choice changes. "
        f"Read with degree numbers, the J and v terms of (4) add {deg_sq[free_p]:.2f} V² in free "
        f"motion ({ideal['degree_numbers']['rmsv_sq_by_phase_V2'][free_p]:.2f} V² along (51)), "
        f"which brings the ideal-tracking estimate to {ideal['degree_numbers']['rmsv_V']:.2f} V "
        f"(rad: {ideal['rad_numbers']['rmsv_V']:.2f} V) and our loop to {loop_deg_free:.2f} V"
    )
    lo_p, hi_p = (f(paper[s]["rmsv_V"] for s in surfaces) for f in (min, max))
    ends = sorted((loop_deg_free, ideal["degree_numbers"]["rmsv_V"]))
    text += (", either side of the paper's level. " if ends[0] <= lo_p and hi_p <= ends[1]
             else ", near the paper's level. ")  # fmt: skip
    parts = []
    for key, words in _QUOTED_READINGS:
        if key in deg["variants"]:
            r = deg["variants"][key]["rows"][trace]
            parts.append(f"{words} {r['rmsv_V']:.2f} V, {r['note']}")
    press = math.degrees(scalars["F_d_N"] / (scalars["k_e_N_m"] * scalars["l_m"]))
    text += (
        "But no closed loop with degree-number J, v regulates at that level ("
        + "; ".join(parts)
        + f"): the degree-number viscous term costs {deg_sq[transient_p]:.0f} V² while the arm "
        f"presses {press:.1f}° into the wall, a motion the ideal-tracking estimate leaves out."
    )
    return text


def findings(data: Mapping) -> dict[str, str]:
    """Per Table III column, 2-3 sentences: what we match, what not, the measured reason."""
    facts = _Facts(data)
    return {"e_p_deg": _e_p(facts), "e_f_N": _e_f(facts), "rmse": _rmse(facts),
            "rmsv_V": _rmsv(facts)}  # fmt: skip


def conclusion(data: Mapping) -> str:
    """Two to three lines for the README."""
    x = _Facts(data)
    spread = max(operator_spread(data, c) for c, _ in COLUMNS)
    ideal = data["degree"]["ideal_tracking"]["degree_numbers"]["rmsv_V"]
    text = (
        f"The fractional operator is not the cause: Oustaloup/CRONE (the paper's) and "
        f"Grünwald-Letnikov differ by at most {spread:.0e} in any Table III metric. "
    )
    if x.fitted:
        text += (
            f"e_p is set by the Coulomb friction the paper never gives: Γ_c = "
            f"{span([x.best[s]['gamma_c'] for s in x.fitted], 4)} N·m reproduces the paper's e_p"
        )
        text += (
            f" and, with φ = {x.hits[0][1]['phi']:.3f}, {surface_name(x.hits[0][0])}'s e_f too. "
            if x.hits
            else ". "
        )
    text += (
        "The paper's larger e_f of the other surfaces and its RMSV ≈ 2.06 V are reproduced by "
        "no Γ_c, φ or degree-number reading that still regulates; degree numbers in the motor "
        f"equation give the paper's voltage level only open loop ({ideal:.2f} V along (51))."
    )
    return text
