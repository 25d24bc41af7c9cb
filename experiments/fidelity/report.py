"""The report (Markdown): conclusion, per-column findings, then the tables of each study; and
the output files (JSON, figures, report)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import flexjax as fj

from ..common import RESULTS_DIR
from .analysis import surface_name, tolerance_text
from .plan import COLUMNS
from .plots import write_figures

LABELS = [label for _, label in COLUMNS]


def _f(value, digits: int = 4) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return f"{value:.{digits}f}"


def _volts(value: float, digits: int = 2) -> str:
    """A voltage: fixed point below 1000 V, three significant digits above."""
    if value is None or not math.isfinite(value):
        return "-"
    return f"{value:.{digits}f}" if abs(value) < 1000 else f"{value:.2e}"


def _beside(ours: Mapping, paper: Mapping, key: str) -> str:
    """Our value with the paper's in parentheses."""
    return f"{_f(ours[key])} ({_f(paper[key])})"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    """A markdown table (a "|" inside a cell is escaped), then a blank line."""

    def line(cells):
        return "| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |"

    rule = "|" + "|".join("---" for _ in header) + "|"
    return [line(header), rule] + [line(r) for r in rows] + [""]


def _sweep(header: Sequence[str], values, surfaces, cell) -> list[str]:
    """A table of a sweep: one row per value, one column per surface, ``cell(surface, i)``."""
    rows = [[f"{v:g}"] + [cell(s, i) for s in surfaces] for i, v in enumerate(values)]
    return _table(header, rows)


def _cells(row: Mapping, keys: Sequence[str]) -> str:
    """Metrics to three decimals, "e_p / e_f / ..."."""
    return " / ".join(_f(row[k], 3) for k in keys)


def _band_text(methods: Mapping) -> str:
    for m in methods.values():
        if "band_rad_s" in m:
            return f"{m['band_rad_s'][0]:g} … {m['band_rad_s'][1]:g}"
    return "-"


def _gamma_text(match: Mapping) -> str:
    if match["converged"]:
        return f"{match['gamma_c']:.5f}"
    if not match["bracketed"]:
        return f"not in [{match['bracket'][0]:g}, {match['bracket'][1]:g}]"
    return f"{match['gamma_c']:.5f} (not converged)"


def _section(title: str, text: str) -> list[str]:
    """A study's heading and its opening paragraph."""
    return [f"## {title}", "", text, ""]


def _head(data: Mapping) -> list[str]:
    meta = data["meta"]
    lines = [
        "# Fidelity study: our Table III against the paper's",
        "",
        "Which differences come from the fractional operator, which from the paper's units and "
        "which from values the paper never gives, measured. Reproduce with "
        f"`{meta['command']}` (run from the repository root; it writes `results/fidelity.json`, "
        "`results/fidelity.md`, the figures `results/fidelity_*.png` and, without `--quick`, "
        "this file as `docs/fidelity.md`). Every variant below is a Params replacement or a "
        "post-processing of a run, never a new default: the presets are unchanged.",
        "",
    ]
    if meta["quick"]:
        lines += ["**Reduced study (`--quick`)**: fewer surfaces, operators and sweep points.", ""]
    lines += ["## Conclusion", "", data["conclusion"], "", "## Column by column", ""]
    lines += [f"- **{label}.** {data['findings'].get(col, '')}" for col, label in COLUMNS]
    return lines + [""]


def _operator(data: Mapping) -> list[str]:
    """1. Table III under each operator, the differences from GL full memory, the bands."""
    meta, methods = data["meta"], data["table3"]
    lines = _section(
        "1. The fractional operator",
        "Table III (paper preset) under each operator. PD and PID have no fractional operator "
        "(flexjax builds none for them), so their rows are the same under every method and are "
        "run once. Oustaloup: band "
        f"{_band_text(methods)} rad/s, Tustin at T = {meta['dt_s'] * 1e3:g} ms.",
    )
    rows = []
    for surface in meta["surfaces"]:
        for key in [k for k in methods if surface in methods[k]["rows"]]:
            r = methods[key]["rows"][surface]
            label = methods[key]["label"] if surface in meta["fractional_surfaces"] else (
                "none (no fractional operator)")  # fmt: skip
            rows.append([surface_name(surface), label] + [_f(r[c]) for c, _ in COLUMNS])
        p = data["paper"][surface]
        rows.append([surface_name(surface), "**paper**"] + [f"**{_f(p[c])}**" for c, _ in COLUMNS])
    lines += _table(["surface", "operator", *LABELS], rows)
    rows = [
        [m["label"]] + [f"{m['diff_vs_gl_full'][c]['max_abs']:.1e}" for c, _ in COLUMNS]
        for k, m in methods.items()
        if k != "gl_full"
    ]
    lines += ["Largest |difference| from GL full memory over the fractional surfaces:", ""]
    lines += _table(["operator", *LABELS], rows)
    bands = data["oustaloup_bands"]
    if any(len(rs) > 1 for per in bands.values() for rs in per.values()):
        lines += ["Oustaloup band [ω_b, ω_h] (rad/s), the paper does not give it:", ""]
        rows = [
            [methods[key]["label"], surface_name(surface), f"{r['omega_b']:g} … {r['omega_h']:g}"]
            + [_f(r[c]) for c, _ in COLUMNS] + [r["status"]]
            for key, per in bands.items() for surface, rs in per.items() for r in rs
        ]  # fmt: skip
        lines += _table(["filter", "surface", "band", *LABELS, "status"], rows)
    return lines


def _gamma_c(data: Mapping) -> list[str]:
    """2. The Coulomb friction sweep and the Gamma_c that gives the paper's e_p."""
    preset, g, surfaces = data["meta"]["preset"], data["gamma_c"], data["meta"]["surfaces"]
    lines = _section(
        "2. Coulomb friction Γ_c (not in the paper)",
        f"Variant: the true plant's Γ_c (the preset's {preset['plant.gamma_c']:g} N·m "
        f"is SPEC's choice), φ = {preset['gains.phi']:g}. Cells: e_p [deg] / e_f [N] / "
        "RMSV [V].",
    )
    lines += _sweep(
        ["Γ_c [N·m]"] + [surface_name(s) for s in surfaces], g["values"], surfaces,
        lambda s, i: _cells(g["rows"][s][i], ("e_p_deg", "e_f_N", "rmsv_V")),
    )  # fmt: skip
    lines += [
        "The Γ_c that gives the paper's e_p (Illinois false position, |e_p − paper| ≤ "
        f"{tolerance_text(g)} deg; each value is a run at that Γ_c):",
        "",
    ]
    rows = []
    for surface in surfaces:
        m, p = g["best_match"][surface], data["paper"][surface]
        rows.append(
            [surface_name(surface), _gamma_text(m)]
            + [_beside(m["metrics"], p, c) for c, _ in COLUMNS] + [str(m["iterations"])]
        )  # fmt: skip
    header = ["surface", "Γ_c [N·m]", "e_p (paper)", "e_f (paper)", "RMSE (paper)"]
    return lines + _table([*header, "RMSV (paper)", "iterations"], rows)


def _phi(data: Mapping) -> list[str]:
    """3. The boundary layer sweep, Gamma_c refitted along it, the (Gamma_c, phi) pairs."""
    ph, surfaces = data["phi"], data["meta"]["surfaces"]
    lines = _section(
        "3. Boundary layer φ of sat() (not in the paper)",
        f"Variant: φ of (35), Γ_c = {data['meta']['preset']['plant.gamma_c']:g} N·m. Cells: "
        "e_p [deg] / e_f [N].",
    )
    names = [surface_name(s) for s in surfaces]
    lines += _sweep(
        ["φ", *names], ph["values"], surfaces,
        lambda s, i: _cells(ph["rows"][s][i], ("e_p_deg", "e_f_N")),
    )  # fmt: skip
    lines += [
        "Γ_c refitted to the paper's e_p at each φ (so every cell has the paper's e_p): "
        "Γ_c [N·m] → e_f [N], with the paper's e_f in the header.",
        "",
    ]

    def refitted(f: Mapping) -> str:
        return f"{f['gamma_c']:.4f} → {_f(f['metrics']['e_f_N'], 3)}" if f["converged"] else "-"

    paper_e_f = [f"{n} ({_f(data['paper'][s]['e_f_N'], 3)})" for n, s in zip(names, surfaces)]
    lines += _sweep(
        ["φ", *paper_e_f], ph["values"], surfaces,
        lambda s, i: refitted(ph["matched_curve"][s][i]),
    )  # fmt: skip
    rows = []
    for s in surfaces:
        p = data["paper"][s]
        rows += [
            [surface_name(s), f"{f['phi']:.4g}", _gamma_text(f)]
            + [_beside(f["metrics"], p, c) for c in ("e_p_deg", "e_f_N", "rmsv_V")]
            for f in ph["joint_match"][s]
        ]  # fmt: skip
        if not ph["joint_match"][s]:
            rows.append([surface_name(s), "none in the grid", "-", "-", "-", "-"])
    lines += [
        "A (Γ_c, φ) pair with both the paper's e_p and e_f (where e_f on the refitted "
        "curve crosses the paper's, φ interpolated in log φ, Γ_c refitted there):",
        "",
    ]
    header = ["surface", "φ", "Γ_c [N·m]", "e_p (paper)", "e_f (paper)", "RMSV (paper)"]
    return lines + _table(header, rows)


def _degree(data: Mapping) -> list[str]:
    """4. The degree-number readings of (4), and RMSV^2 by phase."""
    meta, d, surfaces = data["meta"], data["degree"], data["meta"]["surfaces"]
    variants = d["variants"].values()
    lines = _section(
        "4. Degree numbers in the motor equation (hypotheses about the paper's simulation)",
        f"Variants: the J and/or v of (4) multiplied by 180/π = {d['factor']:.4f} (what (4) "
        "gives when the angles are degree numbers and J, v keep their SI values), in the true "
        "plant, in the controller's nominal model, or both. Physically inconsistent; kept out of "
        "the presets. Outcome as in Figs. 8-12 (regulates: steady force within 2 % of F_d).",
    )
    rows = [
        [v["label"]] + [f"{_volts(v['rows'][s]['rmsv_V'])} V, {v['rows'][s]['outcome']}"
                        for s in surfaces]
        for v in variants
    ]  # fmt: skip
    lines += _table(["reading"] + [surface_name(s) for s in surfaces], rows)
    trace = meta["trace_surface"]
    rows = []
    for v in variants:
        r = v["rows"][trace]
        rows.append([v["label"], _f(r["e_p_deg"]), _f(r["e_f_N"]), _volts(r["rmsv_V"], 3),
                     _volts(r["u_max_V"]), _f(r["f_steady_N"], 2), r["note"]])  # fmt: skip
    lines += [f"{surface_name(trace)} in detail:", ""]
    lines += _table(["reading", "e_p", "e_f", "RMSV [V]", "max |u| [V]", "F_steady [N]",
                     "outcome"], rows)  # fmt: skip
    lines += ["What each reading is:", ""]
    lines += [f"- *{v['label']}*: {v['description']}." for v in variants] + [""]
    ideal = d["ideal_tracking"]
    sources = [
        ("ideal tracking of (51), rad numbers", ideal["rad_numbers"]),
        ("ideal tracking of (51), degree numbers", ideal["degree_numbers"]),
    ]
    for s in surfaces:
        post = d["post_hoc"][s]
        sources += [
            (f"{surface_name(s)} closed loop (ours)", post["closed_loop_rad"]),
            (f"{surface_name(s)} closed loop, (4) re-read in degrees",
             post["closed_loop_deg_numbers"]),
        ]  # fmt: skip
    phases = list(ideal["rad_numbers"]["rmsv_sq_by_phase_V2"])
    rows = [
        [label] + [_f(src["rmsv_sq_by_phase_V2"][p], 3) for p in phases] + [_f(src["rmsv_V"], 3)]
        for label, src in sources
    ]
    lines += [
        "RMSV² by phase (V²; the phases add up to RMSV²). *Ideal tracking*: V of (4) along the "
        "desired trajectory (51), Γ_l = F_d l from the wall on, Γ_c sign θ̇_d. *Re-read in "
        "degrees*: our closed-loop u plus (180/π − 1)(J n² θ̈_l + v n² θ̇_l)/(K n) along our own "
        "θ_l(t) (post-processing of the SI run).",
        "",
    ]
    return lines + _table(["voltage", *phases, "RMSV [V]"], rows)


# Each study's section, its figure and the figure's caption, in the report's order.
def _integration(data: Mapping) -> list[str]:
    """0. Table III under the two plant integrations."""
    if "integration" not in data:
        return []
    lines = _section(
        "0. The plant's integration",
        "flexjax's default plant treats Coulomb friction (5) and the wall (10) as a "
        "hybrid system, the stick-slip events located (converged: the answer does not "
        "depend on the plant's step, docs/model.md). Table III under it and under the paper's "
        "integration ((5) inside every RK4 stage, `--integration paper`, as Table III was "
        "first reproduced), GL full memory:",
    )
    keys = ("e_p_deg", "e_f_N", "rmse", "rmsv_V")
    rows = []
    for surface, runs in data["integration"].items():
        for name, row in runs.items():
            label = "hybrid (default)" if name == "hybrid" else "paper integration"
            cells = [_f(row[k]) for k in keys] + [_f(row["f_steady_N"], 3)]
            rows.append([surface_name(surface), label, *cells])
        paper = data["paper"][surface]
        rows.append([surface_name(surface), "**the paper**", *(_f(paper[k]) for k in keys), "-"])
    header = ["surface", "integration", "e_p [deg]", "e_f [N]", "RMSE", "RMSV [V]", "F_ss [N]"]
    return lines + _table(header, rows)


SECTIONS = (
    (_integration, "integration", "Table III under both plant integrations"),
    (_operator, "operator", "Table III under each operator, beside the paper"),
    (_gamma_c, "gamma_c", "Table III against the Coulomb friction"),
    (_phi, "phi", "e_p and e_f against the boundary layer, and the (Gamma_c, phi) plane"),
    (_degree, "degree", "Degree-number readings of the motor equation"),
)


def format_markdown(data: Mapping, *, figures: Sequence[str] = ()) -> str:
    """The report: conclusion, per-column findings, then the tables of each study.

    ``figures``: paths (relative to the report) of the PNGs to embed, each after its study;
    none in the docs copy (the figures are not committed).
    """
    shown = {Path(f).stem.removeprefix("fidelity_"): f for f in figures}
    lines = _head(data)
    for section, name, caption in SECTIONS:
        lines += section(data)
        if name in shown:
            lines += [f"![{caption}]({shown[name]})", ""]
    return "\n".join(lines) + "\n"


def without_traces(data: Mapping) -> dict:
    """The results without the figure-only time series."""
    return {k: v for k, v in data.items() if not k.startswith("_")}


def write_outputs(
    data: Mapping,
    out_dir: str | Path = RESULTS_DIR,
    *,
    docs: str | Path | None = None,
    figures: bool = True,
) -> list[Path]:
    """fidelity.json, the figures and fidelity.md in ``out_dir``; the report again as
    ``docs`` (without the figure links: the figures are not committed)."""
    out_dir = Path(out_dir)
    written = [fj.write_json_atomic(out_dir / "fidelity.json", without_traces(data))]
    pngs = write_figures(data, out_dir) if figures else []
    written += pngs
    report = format_markdown(data, figures=[p.name for p in pngs])
    written.append(fj.write_text_atomic(out_dir / "fidelity.md", report))
    if docs is not None:
        written.append(fj.write_text_atomic(docs, format_markdown(data)))
    return written
