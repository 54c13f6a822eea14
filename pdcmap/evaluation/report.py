"""Reports of :func:`pdcmap.evaluation.protocol.evaluate` and ``discover`` results.

:func:`write_report` turns an output folder (``results.json`` plus the cross-section
PNGs) into ``report.md`` and ``report.html`` with the results table, the paper's claims
checked against the numbers, and figures (matplotlib, Agg backend):

- ``figures/free_space_curves.png``: correct and incorrect free space against frame
  index, one line per strategy (the paper's Fig. 6); for ``discover``, discovered free
  space against frame index;
- ``figures/cross_sections.png``: the cross-sections of every map side by side
  (blue = free, red = occupied, cream = unknown).

:func:`write_real_report` does the same for an ``evaluate-real`` folder: completion tables
on the hidden pixels (range holes and other holes apart, and by depth), the map table
against the reference from the full raw depth, and figures of the error histograms,
reliability curves, RMSE by depth and cross-sections per hide mode.

Every function takes the results as :func:`~pdcmap.evaluation.protocol.evaluate` or
``discover`` return them, or as the mapping that ``results.json`` holds (so that a
folder written earlier can be reported again); they read the results in that JSON form,
tolerating entries an older ``results.json`` lacks.
"""

from __future__ import annotations

import html
import json
import math
from pathlib import Path
from typing import Any, Mapping

import numpy as np
from PIL import Image

from pdcmap.evaluation.fusion import LABELS
from pdcmap.evaluation.results import DiscoverResult, EvaluationResult, RealEvaluationResult
from pdcmap.io_utils import atomic_write_text, write_figure_png

#: What the functions here accept: a result, or the ``results.json`` mapping.
Results = EvaluationResult | DiscoverResult | Mapping[str, Any]

FIGURES_DIR = "figures"

#: Line colours per strategy (and the reference), stable across figures.
COLOURS = {
    "GT": "#444444",
    "R": "#1f77b4",
    "C": "#9467bd",
    "RC-quadratic": "#ff7f0e",
    "RC-maxdepth": "#8c564b",
    "RC": "#d62728",
}


def _label(name: str) -> str:
    return "Reference (GT depth)" if name == "GT" else LABELS.get(name, name)


def _as_json(results: Results) -> Mapping[str, Any]:
    """The ``results.json`` form of ``results``."""
    return results.to_json() if isinstance(results, (EvaluationResult, DiscoverResult)) else results


def _pyplot():
    # pyplot is imported when a figure is drawn, after choosing the Agg backend, so that
    # importing this module leaves the caller's matplotlib backend alone.
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _strategies(results: Mapping[str, Any]) -> list[str]:
    return list(results.get("strategies", {}))


def plot_free_space_curves(results: Results, path: str | Path) -> Path:
    """Correct / incorrect free space against frame (``evaluate``) or discovered free
    space against frame (``discover``), one line per strategy; saved as PNG."""
    results = _as_json(results)
    plt = _pyplot()
    curves = results["curves"]
    frames = np.asarray(curves["frames"]) + 1  # frames integrated so far
    names = _strategies(results)
    evaluated = "reference_free_m3" in curves
    ncols = 2 if evaluated else 1
    fig, axes = plt.subplots(1, ncols, figsize=(6.0 * ncols, 4.2), squeeze=False)
    axes = axes[0]
    if evaluated:
        ax = axes[0]
        ax.plot(frames, curves["reference_free_m3"], color=COLOURS["GT"], ls="--", lw=1.2,
                label="Reference free (p < 3 %)")
        for name in names:
            ax.plot(frames, curves[name]["correct_free_m3"], color=COLOURS.get(name), lw=1.8,
                    label=_label(name))
        ax.set_title("Correct free space")
        ax.set_ylabel("volume (m$^3$)")
        ax = axes[1]
        for name in names:
            ax.plot(frames, curves[name]["incorrect_free_m3"], color=COLOURS.get(name), lw=1.8,
                    label=_label(name))
        # Strategies differ by orders of magnitude here: a symmetric log scale keeps
        # the small ones readable next to RC-maxdepth.
        top = max([max(curves[n]["incorrect_free_m3"] or [0.0]) for n in names] + [0.0])
        if top > 0:
            ax.set_yscale("symlog", linthresh=max(top * 1e-4, 1e-4))
            ax.set_ylim(0, top * 2)
        ax.set_title("Incorrect free space (log scale)")
        ax.set_ylabel("volume (m$^3$)")
    else:
        ax = axes[0]
        for name in names:
            ax.plot(frames, curves[name]["free_m3"], color=COLOURS.get(name), lw=1.8, label=_label(name))
        ax.set_title("Discovered free space")
        ax.set_ylabel("volume (m$^3$)")
    for ax in axes:
        ax.set_xlabel("frames integrated")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    try:
        return write_figure_png(path, fig, dpi=110)
    finally:
        plt.close(fig)


def plot_cross_sections(results: Results, out_dir: str | Path, path: str | Path,
                        labels: Mapping[str, str] | None = None) -> Path | None:
    """The saved cross-sections of every map side by side; None when there are none.

    ``labels`` overrides the panel titles by track name (e.g. the reference's).
    """
    sections = _as_json(results).get("sections")
    if not sections or not sections.get("images"):
        return None
    plt = _pyplot()
    out_dir = Path(out_dir)
    items = list(sections["images"].items())
    ncols = min(len(items), 3)
    nrows = int(math.ceil(len(items) / ncols))
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.6 * ncols, 4.4 * nrows), squeeze=False)
    plane = {"x": ("y", "z"), "y": ("x", "z"), "z": ("x", "y")}[sections["axis"]]
    for k, (name, info) in enumerate(items):
        ax = axes[k // ncols][k % ncols]
        image = np.asarray(Image.open(out_dir / info["file"]).convert("RGB"))
        extent = info.get("extent")
        # Row 0 of a cross-section is its largest in-plane v: imshow's default origin.
        ax.imshow(image, extent=extent if extent and len(extent) == 4 else None,
                  origin="upper", interpolation="nearest")
        ax.set_title((labels or {}).get(name) or _label(name), fontsize=10)
        ax.set_xlabel(f"{plane[0]} (m)")
        ax.set_ylabel(f"{plane[1]} (m)")
    for k in range(len(items), nrows * ncols):
        axes[k // ncols][k % ncols].axis("off")
    fig.suptitle(f"Cross-sections at {sections['axis']} = {sections['value']:.2f} m after frame "
                 f"{sections['frame'] + 1} (blue free, red occupied, cream unknown)", fontsize=10)
    fig.tight_layout()
    try:
        return write_figure_png(path, fig, dpi=110)
    finally:
        plt.close(fig)


def check_claims(results: Results) -> list[dict[str, Any]]:
    """The paper's claims (issue bars) checked against ``evaluate`` results.

    Returns a list of ``{"claim", "value", "passed"}``; claims whose strategies are
    missing are left out.
    """
    s = _as_json(results).get("strategies", {})
    claims: list[dict[str, Any]] = []

    def get(name: str, key: str) -> float | None:
        v = s.get(name, {}).get(key)
        return None if v is None or (isinstance(v, float) and not math.isfinite(v)) else float(v)

    rc_c, r_c = get("RC", "correct_free_m3"), get("R", "correct_free_m3")
    if rc_c is not None and r_c is not None and r_c > 0:
        ratio = rc_c / r_c
        claims.append({"claim": "RC correct free space >= 1.3 x R", "value": f"{ratio:.2f} x",
                       "passed": ratio >= 1.3})
    rc_i = get("RC", "incorrect_free_m3")
    if rc_i is not None and rc_c:
        share = rc_i / rc_c
        claims.append({"claim": "RC incorrect free space <= 5 % of its correct free space",
                       "value": f"{100 * share:.2f} %", "passed": share <= 0.05})
    for other in ("RC-quadratic", "RC-maxdepth"):
        oi = get(other, "incorrect_free_m3")
        if rc_i is not None and oi is not None:
            claims.append({"claim": f"RC incorrect free space < {other}",
                           "value": f"{rc_i:.3f} vs {oi:.3f} m^3",
                           "passed": rc_i < oi or rc_i == oi == 0.0})
    rc_m, r_m = get("RC", "mesh_accuracy_m"), get("R", "mesh_accuracy_m")
    if rc_m is not None and r_m is not None and r_m > 0:
        claims.append({"claim": "RC mesh accuracy within 3 x R", "value": f"{rc_m / r_m:.2f} x",
                       "passed": rc_m <= 3 * r_m})
    return claims


def _fmt(v: Any, digits: int = 3) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, float):
        if not math.isfinite(v):
            return "n/a"
        return f"{v:.{digits}f}"
    return str(v)


def _evaluate_table(results: Mapping[str, Any]) -> tuple[list[str], list[list[str]]]:
    head = ["Strategy", "Correct free (m³)", "Incorrect free (m³)", "Incorrect / correct",
            "Mesh accuracy (m)", "Mesh → reference (m)", "Mesh → scene (m)", "Correct vs R"]
    rows = []
    for name, e in results["strategies"].items():
        share = e.get("incorrect_share")
        rows.append([
            _label(name), _fmt(e.get("correct_free_m3"), 2), _fmt(e.get("incorrect_free_m3"), 3),
            "n/a" if share is None else f"{100 * share:.2f} %", _fmt(e.get("mesh_accuracy_m"), 3),
            _fmt(e.get("mesh_accuracy_eval_to_ref_m"), 3), _fmt(e.get("scene_mesh_accuracy_m"), 3),
            "n/a" if e.get("correct_vs_R") is None else f"{e['correct_vs_R']:.2f} x",
        ])
    return head, rows


def _discover_table(results: Mapping[str, Any]) -> tuple[list[str], list[list[str]]]:
    percents = list(next(iter(results["strategies"].values()))["free_m3_at"])
    head = ["Strategy"] + [f"{p} % (m³)" for p in percents]
    rows = []
    for name, e in results["strategies"].items():
        cells = []
        for p in percents:
            v = e["free_m3_at"][p]
            r = e.get("ratio_vs_R_at", {}).get(p)
            cells.append(_fmt(v, 2) + ("" if name == "R" or r is None else f" ({r:.2f} x R)"))
        rows.append([_label(name)] + cells)
    return head, rows


def _markdown_table(head: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def _html_table(head: list[str], rows: list[list[str]]) -> str:
    out = ["<table>", "<tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in head) + "</tr>"]
    out += ["<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in rows]
    out.append("</table>")
    return "\n".join(out)


_CSS = ("body{font-family:sans-serif;max-width:1100px;margin:2em auto;color:#222}"
        "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;padding:4px 10px;"
        "text-align:right}th{background:#eee}td:first-child,th:first-child{text-align:left}"
        "img{max-width:100%}.pass{color:#1a7f37}.fail{color:#c62828}")


def free_only_rule(fusion: dict[str, Any]) -> str | None:
    """The report's line on the free-space-only rule, from the ``fusion`` settings of
    ``results.json``; None when they do not say.

    The rule is off when the factor is 0 (or less) or infinite; earlier versions of
    ``pdcmap evaluate --free-only-factor 0`` wrote it as the string ``"inf"``.
    """
    if fusion.get("free_only_factor") is None:
        return None
    try:
        factor = float(fusion["free_only_factor"])
    except (TypeError, ValueError):
        return None
    if not (math.isfinite(factor) and factor > 0):
        return "free-space-only rule: off"
    rule = fusion.get("rule")
    carve = ("up to the completed depth (the paper's rule)" if rule == "paper" else
             f"up to {float(fusion.get('free_only_margin_sigmas', 0.0)):g} sigma in front of the completed depth")
    bound = (f", at most {int(fusion.get('free_only_cap', 0))} such updates per voxel (the sensor overriding)"
             if rule == "bounded" else "")
    return (f"free-space-only rule: network sigma > {factor:g} x quadratic sigma, carving {carve}{bound}"
            + (" and stopping in front of surfaces already in the map" if fusion.get("stop_at_known_surfaces")
               else ""))


def write_report(out_dir: str | Path, results: Results | None = None, title: str | None = None) -> dict[str, Path]:
    """Write ``report.md``, ``report.html`` and the figures for an output folder.

    Parameters
    ----------
    out_dir : str or Path
        Folder holding ``results.json`` (from ``evaluate`` or ``discover``) and the
        cross-sections.
    results : EvaluationResult, DiscoverResult or mapping, optional
        The results (read from ``out_dir/results.json`` when None).
    title : str, optional

    Returns
    -------
    dict
        Paths written: ``"markdown"``, ``"html"``, ``"curves"``, ``"sections"`` (if any).
    """
    out_dir = Path(out_dir)
    results = json.loads((out_dir / "results.json").read_text()) if results is None else _as_json(results)
    evaluated = any("correct_free_m3" in e for e in results["strategies"].values())
    fig_dir = out_dir / FIGURES_DIR
    curves = plot_free_space_curves(results, fig_dir / "free_space_curves.png")
    sections = plot_cross_sections(results, out_dir, fig_dir / "cross_sections.png")
    seq = results.get("sequence") or "sequence"
    title = title or (f"pdcmap evaluation: {seq}" if evaluated else f"pdcmap free-space discovery: {seq}")
    head, rows = _evaluate_table(results) if evaluated else _discover_table(results)
    claims = check_claims(results) if evaluated else []
    settings = results.get("settings", {})
    voxel = settings.get("map", {}).get("voxel_size")
    info = [f"Frames: {results['frames']}"]
    if voxel:
        info.append(f"voxel size: {voxel:g} m")
    if settings.get("completion"):
        info.append(f"completion: {settings['completion']}")
    rule = free_only_rule(settings.get("evaluation", {}).get("fusion") or {})
    if rule:
        info.append(rule)
    if results.get("elapsed_s") is not None:
        info.append(f"mapping time: {results['elapsed_s']:.0f} s")
    intro = ("Free space: p < 0.04 % in a strategy's map, p < 3 % in the reference map built from "
             "ground-truth depth; correct = free in both, incorrect = free in the strategy's map but "
             "occupied or unknown in the reference (DESIGN §3.7). Mesh accuracy: mean distance from "
             "points on the reference map's mesh to the strategy's mesh (DESIGN §3.7; it also "
             "penalises missing surfaces); 'mesh → reference' and 'mesh → scene': from points on "
             "the strategy's mesh to the reference mesh and to the true scene mesh (wrong "
             "surfaces only)." if evaluated else
             "Free space (p < 0.04 %) discovered after 25/50/75/100 % of the sequence (Table II of "
             "the paper).")

    md = [f"# {title}", "", "; ".join(info) + ".", "", intro, "", _markdown_table(head, rows), ""]
    if claims:
        md += ["## The paper's claims", ""]
        md += [f"- {'PASS' if c['passed'] else 'FAIL'}: {c['claim']} ({c['value']})" for c in claims]
        md.append("")
    md += ["## Free space over the sequence", "", f"![free space curves]({FIGURES_DIR}/{curves.name})", ""]
    if sections is not None:
        md += ["## Cross-sections", "", f"![cross-sections]({FIGURES_DIR}/{sections.name})", ""]
    md_path = out_dir / "report.md"
    atomic_write_text(md_path, "\n".join(md))

    body = [f"<h1>{html.escape(title)}</h1>", f"<p>{html.escape('; '.join(info))}.</p>",
            f"<p>{html.escape(intro)}</p>", _html_table(head, rows)]
    if claims:
        body.append("<h2>The paper's claims</h2><ul>")
        for c in claims:
            cls = "pass" if c["passed"] else "fail"
            body.append(f"<li><span class='{cls}'>{'PASS' if c['passed'] else 'FAIL'}</span>: "
                        f"{html.escape(c['claim'])} ({html.escape(c['value'])})</li>")
        body.append("</ul>")
    body += ["<h2>Free space over the sequence</h2>",
             f"<img src='{FIGURES_DIR}/{curves.name}' alt='free space curves'>"]
    if sections is not None:
        body += ["<h2>Cross-sections</h2>", f"<img src='{FIGURES_DIR}/{sections.name}' alt='cross-sections'>"]
    page = (f"<!DOCTYPE html>\n<html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
            f"<style>{_CSS}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n")
    html_path = out_dir / "report.html"
    atomic_write_text(html_path, page)
    written = {"markdown": md_path, "html": html_path, "curves": curves}
    if sections is not None:
        written["sections"] = sections
    return written


# ---------------------------------------------------------------------------- evaluate-real

#: Line colours of the completion methods of ``evaluate-real``.
METHOD_COLOURS = {"network": "#d62728", "nearest": "#7f7f7f", "telea": "#2ca02c", "ipbasic": "#ff7f0e"}
METHOD_LABELS = {"network": "network", "nearest": "nearest-valid fill", "telea": "Telea", "ipbasic": "IP-Basic"}
REAL_REFERENCE_LABEL = "Reference (full raw depth)"


def _real_json(results: RealEvaluationResult | Mapping[str, Any]) -> Mapping[str, Any]:
    return results.to_json() if isinstance(results, RealEvaluationResult) else results


def _mode_title(name: str, mode: Mapping[str, Any]) -> str:
    h = mode["hidden"]
    kind = "range holes" if mode["mode"].get("range_holes") else "other holes"
    return f"{name} ({kind}; {100 * h['hidden_share']:.1f} % of the measured pixels hidden)"


def _method_colour(name: str, k: int) -> str:
    return METHOD_COLOURS.get(name, f"C{k % 10}")


def _mode_axes(plt, n: int, width: float = 5.0, height: float = 3.8):
    ncols = min(n, 3)
    nrows = int(math.ceil(n / ncols))
    fig, axes = plt.subplots(nrows, ncols, figsize=(width * ncols, height * nrows), squeeze=False)
    flat = [ax for row in axes for ax in row]
    for ax in flat[n:]:
        ax.axis("off")
    return fig, flat[:n]


def _save(plt, fig, path: str | Path) -> Path:
    fig.tight_layout()
    try:
        return write_figure_png(path, fig, dpi=110)
    finally:
        plt.close(fig)


def plot_error_histograms(results: RealEvaluationResult | Mapping[str, Any], path: str | Path) -> Path | None:
    """Per hide mode, the histogram of the completion errors on the hidden pixels, one
    line per method (share of pixels per bin, log scale); None without completion scores."""
    modes = {n: m for n, m in _real_json(results)["modes"].items() if m["completion"]}
    if not modes:
        return None
    plt = _pyplot()
    fig, axes = _mode_axes(plt, len(modes), width=5.6, height=5.2)
    for ax, (name, mode) in zip(axes, modes.items()):
        for k, (method, c) in enumerate(mode["completion"].items()):
            h = c["histogram"]
            if not h["n"]:
                continue
            edges = np.asarray(h["edges_m"])
            share = np.asarray(h["share"])
            ax.stairs(np.maximum(share, 1e-7), edges, color=_method_colour(method, k), lw=1.5,
                      label=f"{METHOD_LABELS.get(method, method)} (RMSE {_fmt(c['hole_rmse_m'])} m, "
                            f"{100 * (h['below'] + h['above']):.1f} % beyond ±{edges[-1]:g} m)")
        ax.axvline(0.0, color="k", lw=0.8, alpha=0.5)
        ax.set_yscale("log")
        ax.set_ylim(bottom=1e-5)
        ax.set_xlabel("completed − true depth (m)")
        ax.set_ylabel("share of hidden pixels")
        ax.set_title(_mode_title(name, mode), fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=1, frameon=False)
    fig.suptitle("Completion errors on the hidden pixels", fontsize=10)
    return _save(plt, fig, path)


def plot_reliability(results: RealEvaluationResult | Mapping[str, Any], path: str | Path) -> Path | None:
    """Per hide mode, the reliability curves of the methods' sigma on the hidden pixels:
    observed share with |error| <= k sigma against the Gaussian coverage of k."""
    modes = {n: m for n, m in _real_json(results)["modes"].items() if m["completion"]}
    if not modes:
        return None
    plt = _pyplot()
    fig, axes = _mode_axes(plt, len(modes), width=4.4, height=4.2)
    for ax, (name, mode) in zip(axes, modes.items()):
        ax.plot([0, 1], [0, 1], color="k", ls="--", lw=0.8, label="calibrated")
        for k, (method, c) in enumerate(mode["completion"].items()):
            rel = c["reliability"]
            obs = [np.nan if v is None else v for v in rel["observed"]]
            ax.plot(rel["nominal"], obs, marker="o", ms=3, color=_method_colour(method, k),
                    label=METHOD_LABELS.get(method, method))
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1)
        ax.set_aspect("equal")
        ax.set_xlabel("nominal coverage (Gaussian, ±k σ)")
        ax.set_ylabel("observed share within ±k σ")
        ax.set_title(_mode_title(name, mode), fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
    fig.suptitle("Calibration of sigma on the hidden pixels (below the diagonal: sigma too small)", fontsize=10)
    return _save(plt, fig, path)


def plot_rmse_by_depth(results: RealEvaluationResult | Mapping[str, Any], path: str | Path) -> Path | None:
    """Per hide mode, the RMSE on the hidden pixels per bin of their true depth."""
    modes = {n: m for n, m in _real_json(results)["modes"].items() if m["completion"]}
    if not modes:
        return None
    plt = _pyplot()
    fig, axes = _mode_axes(plt, len(modes))
    for ax, (name, mode) in zip(axes, modes.items()):
        labels = None
        for k, (method, c) in enumerate(mode["completion"].items()):
            bins = [b for b in c["by_depth"] if b["n_pixels"] > 0]
            labels = [_bin_label(b["depth_m"]) for b in bins]
            ax.plot(range(len(bins)), [np.nan if b["rmse_m"] is None else b["rmse_m"] for b in bins],
                    marker="o", color=_method_colour(method, k), label=METHOD_LABELS.get(method, method))
        if labels:
            ax.set_xticks(range(len(labels)))
            ax.set_xticklabels(labels, fontsize=8)
        ax.set_xlabel("true depth (m)")
        ax.set_ylabel("RMSE (m)")
        ax.set_ylim(bottom=0)
        ax.set_title(_mode_title(name, mode), fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("Completion RMSE on the hidden pixels by depth", fontsize=10)
    return _save(plt, fig, path)


def _bin_label(edges: list) -> str:
    lo, hi = (float(e) for e in edges)
    return f"≥{lo:g}" if not math.isfinite(hi) else f"{lo:g}–{hi:g}"


def _pct(v: Any) -> str:
    return "n/a" if v is None else f"{100 * v:.1f} %"


def _real_completion_table(modes: Mapping[str, Any]) -> tuple[list[str], list[list[str]]]:
    head = ["Hide mode", "Method", "RMSE (m)", "MAE (m)", "δ < 1.25", "≤ 1σ", "≤ 2σ", "AUSE", "AUSE random",
            "median error (m)", "mean σ (m)", "hidden pixels", "ms / frame"]
    rows = []
    for name, mode in modes.items():
        for method, c in mode["completion"].items():
            rows.append([name, METHOD_LABELS.get(method, method), _fmt(c["hole_rmse_m"]), _fmt(c["hole_mae_m"]),
                         _pct(c["delta_1_25"]), _pct(c["within_1sigma"]), _pct(c["within_2sigma"]),
                         _fmt(c["ause_rmse"]), _fmt(c["ause_rmse_random"]), _fmt(c["median_error_m"]),
                         _fmt(c["mean_sigma_m"]), str(c["n_pixels"]), _fmt(c["ms_per_frame"], 0)])
    return head, rows


def _real_depth_table(name: str, mode: Mapping[str, Any]) -> tuple[list[str], list[list[str]]] | None:
    completion = mode["completion"]
    if not completion:
        return None
    first = next(iter(completion.values()))["by_depth"]
    keep = [k for k, b in enumerate(first) if b["n_pixels"] > 0]
    if not keep:
        return None
    head = ["Method"] + [f"{_bin_label(first[k]['depth_m'])} m" for k in keep]
    rows = [[METHOD_LABELS.get(m, m)] + [f"{_fmt(b[k]['rmse_m'])} ({_pct(b[k]['within_2sigma'])})" for k in keep]
            for m, b in ((m, c["by_depth"]) for m, c in completion.items())]
    rows.append(["hidden pixels"] + [str(first[k]["n_pixels"]) for k in keep])
    return head, rows


def _real_map_table(modes: Mapping[str, Any]) -> tuple[list[str], list[list[str]]]:
    head = ["Hide mode", "Strategy", "Correct free (m³)", "Incorrect free (m³)", "of it occupied (m³)",
            "Incorrect / correct", "Free outside reference (m³)", "Correct vs R", "Mesh accuracy (m)",
            "Mesh → reference (m)"]
    rows = []
    for name, mode in modes.items():
        for strategy, e in (mode.get("strategies") or {}).items():
            share = e.get("incorrect_share")
            rows.append([name, _label(strategy), _fmt(e["correct_free_m3"], 2), _fmt(e["incorrect_free_m3"], 3),
                         _fmt(e["incorrect_occupied_m3"], 3), "n/a" if share is None else f"{100 * share:.2f} %",
                         _fmt(e["free_outside_reference_m3"], 3),
                         "n/a" if e.get("correct_vs_R") is None else f"{e['correct_vs_R']:.2f} x",
                         _fmt(e["mesh_accuracy_m"]), _fmt(e["mesh_accuracy_eval_to_ref_m"])])
        ref = mode.get("reference")
        if ref:
            rows.append([name, REAL_REFERENCE_LABEL, _fmt(ref["free_m3"], 2), "", "", "", "", "", "", ""])
    return head, rows


def write_real_report(out_dir: str | Path, results: RealEvaluationResult | Mapping[str, Any] | None = None,
                      title: str | None = None) -> dict[str, Path]:
    """Write ``report.md``, ``report.html`` and the figures of an ``evaluate-real`` folder.

    Figures (``figures/``): ``error_histograms.png``, ``reliability.png`` and
    ``rmse_by_depth.png`` (per hide mode, one line per completion method), and
    ``cross_sections_<mode>.png`` (reference / strategies) per mapped mode.

    Parameters
    ----------
    out_dir : str or Path
        The folder of :func:`~pdcmap.evaluation.real.evaluate_real`.
    results : RealEvaluationResult or mapping, optional
        Read from ``out_dir/results.json`` when None.
    title : str, optional

    Returns
    -------
    dict
        Paths written: ``"markdown"``, ``"html"`` and one per figure.
    """
    out_dir = Path(out_dir)
    data = json.loads((out_dir / "results.json").read_text()) if results is None else _real_json(results)
    fig_dir = out_dir / FIGURES_DIR
    modes = data["modes"]
    figures: dict[str, Path | None] = {
        "error_histograms": plot_error_histograms(data, fig_dir / "error_histograms.png"),
        "reliability": plot_reliability(data, fig_dir / "reliability.png"),
        "rmse_by_depth": plot_rmse_by_depth(data, fig_dir / "rmse_by_depth.png"),
    }
    for name, mode in modes.items():
        if mode.get("sections") and mode.get("map_dir"):
            figures[f"sections_{name}"] = plot_cross_sections(
                {"sections": mode["sections"]}, out_dir / mode["map_dir"], fig_dir / f"cross_sections_{name}.png",
                labels={"GT": REAL_REFERENCE_LABEL})
    title = title or f"pdcmap real-data evaluation: {data.get('sequence') or 'sequence'}"
    settings = data.get("settings", {})
    real = settings.get("real", {})
    info = [f"Frames: {data['frames']} (completion scored on {len(settings.get('scored_frames', []))}, "
            f"seed {real.get('seed', 0)})"]
    voxel = (settings.get("map") or {}).get("voxel_size")
    if voxel:
        info.append(f"voxel size: {voxel:g} m")
    if settings.get("methods"):
        info.append("methods: " + ", ".join(f"{n} = {d}" for n, d in settings["methods"].items()))
    if settings.get("map_completion"):
        info.append(f"completion of the maps: {settings['map_completion']}")
    fusion = (real.get("evaluation") or {}).get("fusion") or {}
    if fusion.get("free_only_factor") is not None:
        info.append(f"free-space-only rule: sigma > {fusion['free_only_factor']} x quadratic sigma, margin "
                    f"{fusion.get('free_only_margin_sigmas')} sigma, stop at known surfaces "
                    f"{fusion.get('stop_at_known_surfaces')}")
    info.append(f"time: {data.get('elapsed_s', 0):.0f} s")
    definitions = data.get("definitions", {})
    groups = [("Range holes", {n: m for n, m in modes.items() if m["mode"].get("range_holes")}),
              ("Other holes", {n: m for n, m in modes.items() if not m["mode"].get("range_holes")})]
    sections: list[tuple[str, list[tuple[str, Any]]]] = []  # (heading, [(kind, payload)])
    for heading, group in groups:
        group = {n: m for n, m in group.items() if m["completion"]}
        if not group:
            continue
        items: list[tuple[str, Any]] = [("table", _real_completion_table(group))]
        for name, mode in group.items():
            depth = _real_depth_table(name, mode)
            if depth is not None:
                items.append(("text", f"RMSE in m (share within 2σ) by true depth, {name}:"))
                items.append(("table", depth))
        sections.append((f"Completion on the hidden pixels: {heading.lower()}", items))
    mapped = {n: m for n, m in modes.items() if m.get("strategies")}
    if mapped:
        items = [("table", _real_map_table(mapped))]
        for name in mapped:
            fig = figures.get(f"sections_{name}")
            if fig is not None:
                items.append(("figure", (f"cross-sections, {name}", fig)))
        sections.append(("Maps from the hidden frames against the reference from the full raw depth", items))
    plots = [(key, figures[key]) for key in ("error_histograms", "reliability", "rmse_by_depth") if figures[key]]
    if plots:
        sections.append(("Figures", [("figure", (key.replace("_", " "), p)) for key, p in plots]))

    md = [f"# {title}", "", "; ".join(info) + ".", "", "Definitions:", ""]
    md += [f"- **{k}**: {v}" for k, v in definitions.items()]
    md.append("")
    body = [f"<h1>{html.escape(title)}</h1>", f"<p>{html.escape('; '.join(info))}.</p>", "<ul>"]
    body += [f"<li><b>{html.escape(k)}</b>: {html.escape(v)}</li>" for k, v in definitions.items()]
    body.append("</ul>")
    for heading, items in sections:
        md += [f"## {heading}", ""]
        body.append(f"<h2>{html.escape(heading)}</h2>")
        for kind, payload in items:
            if kind == "table":
                md += [_markdown_table(*payload), ""]
                body.append(_html_table(*payload))
            elif kind == "text":
                md += [payload, ""]
                body.append(f"<p>{html.escape(payload)}</p>")
            else:
                alt, fig = payload
                rel = f"{FIGURES_DIR}/{fig.name}"
                md += [f"![{alt}]({rel})", ""]
                body.append(f"<img src='{rel}' alt='{html.escape(alt)}'>")
    md_path = out_dir / "report.md"
    atomic_write_text(md_path, "\n".join(md))
    page = (f"<!DOCTYPE html>\n<html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
            f"<style>{_CSS}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n")
    html_path = out_dir / "report.html"
    atomic_write_text(html_path, page)
    written: dict[str, Path] = {"markdown": md_path, "html": html_path}
    written.update({k: v for k, v in figures.items() if v is not None})
    return written
