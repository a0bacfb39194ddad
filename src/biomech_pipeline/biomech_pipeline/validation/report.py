"""The validation's outputs: metrics.json, report.md, the CSV tables and the console summary,
each figure of this run next to the paper's figure of the same comparison.

`PAPER` is the one table of Ceglia et al.'s figures (mean and SD over trials and
participants), keyed by what the paper compared: its RGBD markers against Vicon
(§3.1), its three methods pairwise (Table 2: RGBD, and Vicon with the minimal and the
redundant marker sets) and its timings (Table 3, §3.4). The paper has no ground truth:
a figure of this run against the truth sits beside the paper's nearest comparison,
named as such.
"""

from __future__ import annotations

import csv
import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from biomech_pipeline.validation.metrics import MethodComparison, Metrics
from rgbd_camera import atomic


@dataclass(frozen=True)
class PaperFigure:
    """One figure of the paper: mean and SD, its unit, where it is printed and, when the
    comparison's name does not say it, what it covers."""

    value: float
    sd: float
    unit: str
    source: str
    covers: str = ""

    def text(self, comparison: str) -> str:
        """e.g. "2.34 deg (RGBD vs minimal)"."""
        return f"{self.value:.2f} {self.unit} ({self.covers or comparison})"


PAPER: dict[str, dict[str, PaperFigure]] = {
    "rgbd vs vicon": {"markers": PaperFigure(3.32, 3.94, "mm", "§3.1, marker trajectories")},
    "rgbd vs minimal": {
        "q": PaperFigure(2.34, 2.79, "deg", "Table 2"),
        "tau": PaperFigure(0.88, 1.86, "N m", "Table 2"),
        "force": PaperFigure(3.55, 13.68, "N", "Table 2"),
    },
    "rgbd vs redundant": {
        "q": PaperFigure(4.50, 2.85, "deg", "Table 2"),
        "tau": PaperFigure(2.26, 2.49, "N m", "Table 2"),
        "force": PaperFigure(10.70, 20.89, "N", "Table 2"),
    },
    "minimal vs redundant": {
        "q": PaperFigure(4.46, 0.84, "deg", "Table 2"),
        "tau": PaperFigure(2.25, 1.56, "N m", "Table 2"),
        "force": PaperFigure(10.60, 17.55, "N", "Table 2"),
    },
    "rgbd system": {
        "tracking": PaperFigure(10.35, 2.41, "ms", "§3.4, Table 3", "2D + 3D tracking"),
        "biomechanics": PaperFigure(4.72, 1.63, "ms", "§3.4, Table 3", "IK + ID + SO"),
        "latency": PaperFigure(73.07, 4.04, "ms", "§3.4", "camera -> muscle forces"),
    },
}
COMPARISON_NAMES = {
    "rgbd vs vicon": "RGBD vs Vicon",
    "rgbd vs minimal": "RGBD vs minimal",
    "rgbd vs redundant": "RGBD vs redundant",
    "minimal vs redundant": "minimal vs redundant",
    "rgbd system": "RGBD system",
}


def paper(comparison: str, key: str, missing: str = "—") -> str:
    """The paper's figure of that comparison and quantity as text, `missing` without one."""
    figure = PAPER.get(comparison, {}).get(key)
    return figure.text(COMPARISON_NAMES[comparison]) if figure else missing


def paper_table() -> dict:
    """PAPER as metrics.json holds it: {comparison: {quantity: {value, sd, unit, source}}}."""
    return {c: {k: asdict(f) for k, f in by_key.items()} for c, by_key in PAPER.items()}


def write_outputs(out: Path, metrics: Metrics, figures: list[str]) -> dict:
    """metrics.json, the CSV tables and report.md into `out`; returns metrics.json's content."""
    content = metrics.as_dict(paper_table())
    atomic.write_text(out / "metrics.json", json.dumps(content, indent=2) + "\n")
    truth, joints = metrics.markers_vs_ground_truth, metrics.joints_vs_ground_truth
    _write_csv(out / "markers.csv", list(truth.rows) if truth else [])
    _write_csv(out / "joints.csv", list(joints.rows) if joints else [])
    _write_csv(out / "timing.csv", [{"stage": k, **v} for k, v in metrics.stage_timing_ms.items()])
    _write_csv(
        out / "scaling_factors.csv",
        [{"method": name, **entry["scales"]} for name, entry in metrics.scaling_factors.items()],
    )
    _write_csv(
        out / "method_comparison.csv",
        [
            {"comparison": pair, **c.as_dict()}
            for pair, by_quantity in metrics.method_comparison.pairs.items()
            for c in by_quantity.values()
        ],
    )
    atomic.write_text(out / "report.md", report(metrics, figures))
    return content


def _write_csv(path: Path, rows: list[dict]) -> None:
    with atomic.open_text(path, newline="") as handle:
        if rows:
            writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)


def _fmt(value: object, unit: str = "") -> str:
    if isinstance(value, float):
        return "n/a" if not np.isfinite(value) else f"{value:.2f}{unit}"
    return f"{value}{unit}"


def report(m: Metrics, figures: list[str]) -> str:
    """report.md: the headline table, markers vs the reference, timing, Tables 1 and 2."""
    f = m.frames
    lines = [
        "# Validation report",
        "",
        "RGBD run (node graph) against the session's reference and ground truth.",
        "",
        f"Frames after labelling: {f.frames_in}; tracked {f.tracked}; biomechanics"
        f" {f.processed}; not tracked {f.frames_in - f.tracked}.",
        "",
        "| quantity | this run | paper (its comparison) |",
        "|---|---|---|",
    ]
    truth, ref, joints = m.markers_vs_ground_truth, m.markers_vs_reference, m.joints_vs_ground_truth
    if truth:
        r = truth.marker_rmse_3d_mm
        lines.append(
            f"| marker 3D RMSE vs ground truth, every detected position (all / image plane"
            f" / depth) | {_fmt(r['all'])} / {_fmt(r['image_plane'])} / {_fmt(r['depth'])} mm"
            f" | {paper('rgbd vs vicon', 'markers')} |"
        )
        lines.append(
            f"| the same without the swapped positions | {_fmt(r['without_swaps'])} mm | — |"
        )
        lines.append(f"| label swaps | {truth.label_swaps} | — |")
        rec = truth.recovery_frames
        lines.append(
            f"| frames to re-find a marker back in view (median / p95 / max;"
            f" episodes, unrecovered) | {_fmt(rec.median)} / {_fmt(rec.p95)} /"
            f" {rec.max} ({rec.episodes}, {rec.unrecovered}) | — |"
        )
    r = ref.rmse_mm
    lines.append(
        f"| marker RMSE vs reference C3D (all / image plane / depth) | {_fmt(r['all'])}"
        f" / {_fmt(r['image_plane'])} / {_fmt(r['depth'])} mm"
        f" | {paper('rgbd vs vicon', 'markers')} |"
    )
    if joints:
        lines.append(
            f"| joint angle RMSD vs ground truth | {_fmt(joints.joint_angle_rmsd_deg)}"
            f" deg | {paper('rgbd vs minimal', 'q')} |"
        )
        lines.append(
            f"| joint torque RMSD vs ground truth |"
            f" {_fmt(joints.joint_torque_rmsd_nm)} N m | {paper('rgbd vs minimal', 'tau')} |"
        )
    for pair, by_quantity in m.method_comparison.pairs.items():
        if not pair.startswith("rgbd vs "):
            continue
        for key, c in by_quantity.items():
            lines.append(
                f"| {c.quantity} RMSD, {pair} run | {_fmt(c.rmsd)} {c.unit} | {paper(pair, key)} |"
            )
    if m.latency_ms:
        lat = m.latency_ms["muscle_forces"]
        lines.append(
            f"| camera -> muscle forces latency (median / p95) | {_fmt(lat['median'])}"
            f" / {_fmt(lat['p95'])} ms | {paper('rgbd system', 'latency')} |"
        )
    lines += [
        "",
        "## Markers vs the reference (camera frame)",
        "",
        f"Registration on {ref.registration_frames} synchronized frames, residual"
        f" {_fmt(ref.registration_residual_mm)} mm; time offset"
        f" {ref.time_offset_s * 1000:.1f} ms.",
        "",
        "| axis | bias mm | SD mm | limits of agreement mm |",
        "|---|---|---|---|",
    ]
    for axis, s in ref.bland_altman_mm.items():
        lines.append(
            f"| {axis} | {_fmt(s['bias'])} | {_fmt(s['sd'])} |"
            f" {_fmt(s['loa_lower'])} .. {_fmt(s['loa_upper'])} |"
        )
    if ref.rmse_by_depth_mm:
        lines += [
            "",
            "RMSE by distance: "
            + ", ".join(f"{k}: {_fmt(v)} mm" for k, v in ref.rmse_by_depth_mm.items()),
        ]
    lines += ["", "## Timing per frame (ms)", "", "| stage | median | p95 |", "|---|---|---|"]
    for name, s in m.stage_timing_ms.items():
        lines.append(f"| {name} | {_fmt(s['median'])} | {_fmt(s['p95'])} |")
    if m.latency_ms:
        lines += [
            "",
            "End-to-end latency from the camera stamp (ms): "
            + ", ".join(
                f"{k} {_fmt(v['median'])} median, {_fmt(v['p95'])} p95"
                for k, v in m.latency_ms.items()
            ),
        ]
    lines += _scaling_lines(m.scaling_factors) + _ik_lines(m.ik_of_runs)
    lines += _comparison_lines(m.method_comparison)
    for figure in figures:
        lines += ["", f"![{figure}]({figure})"]
    lines.append("")
    return "\n".join(lines)


def _ik_lines(table: dict[str, dict]) -> list[str]:
    """What the IK did in each offline run (the node graph's IK: the biomech node's log)."""
    if not table:
        return []
    lines = [
        "",
        "## IK of the offline runs",
        "",
        "| run | marker residual median / p95 mm | restarts | refits | outliers left out |"
        " held DoF-frames | DoF-frames put on a range's bound |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, ik in table.items():
        lines.append(
            f"| {name} | {_fmt(ik['residual_median_mm'])} / {_fmt(ik['residual_p95_mm'])}"
            f" | {ik['restarts']} | {ik['refits']} | {ik['outliers']} |"
            f" {ik['held_frames']} |"
            f" {ik.get('at_bound_frames', 'n/a')} |"
        )
    return lines


def _scaling_lines(table: dict) -> list[str]:
    """Paper Table 1: scale factor per segment and method (* = taken from the parent)."""
    if not table:
        return []
    methods = list(table)
    lines = [
        "",
        "## Scaling factors (paper Table 1)",
        "",
        "| segment | " + " | ".join(methods) + " |",
        "|---" * (len(methods) + 1) + "|",
    ]
    for segment in next(iter(table.values()))["scales"]:
        cells = []
        for name in methods:
            entry = table[name]
            flag = "" if entry["measured"].get(segment, True) else " *"
            cells.append(f"{entry['scales'][segment]:.3f}{flag}")
        lines.append(f"| {segment} | " + " | ".join(cells) + " |")
    lines += ["", "\\* not measured by that marker set: the parent segment's factor."]
    return lines


def _comparison_lines(methods: MethodComparison) -> list[str]:
    """Paper Table 2: RMSD, SD over DoFs / muscles, limits of agreement and bias."""
    if not methods.pairs and not methods.vs_ground_truth:
        return []
    lines = [
        "",
        "## Runs compared (paper Table 2)",
        "",
        "| quantity | comparison | RMSD | SD of DoF RMSDs | LOA lower | LOA upper | bias |",
        "|---|---|---|---|---|---|---|",
    ]
    rows = [(pair, c) for pair, by in methods.pairs.items() for c in by.values()]
    rows += [
        (f"{name} vs ground truth", c)
        for name, by in methods.vs_ground_truth.items()
        for c in by.values()
    ]
    for pair, c in sorted(rows, key=lambda r: r[1].quantity):
        lines.append(
            f"| {c.quantity} ({c.unit}) | {pair} | {_fmt(c.rmsd)} |"
            f" {_fmt(c.rmsd_sd)} | {_fmt(c.loa_lower)} | {_fmt(c.loa_upper)} |"
            f" {_fmt(c.bias)} |"
        )
    return lines


def summary(m: Metrics) -> str:
    """The demo's table: this run next to the paper's figure of the nearest comparison."""
    truth, ref, joints = m.markers_vs_ground_truth, m.markers_vs_reference, m.joints_vs_ground_truth
    t = m.timing_ms
    rows = [("frames tracked / after labelling", f"{m.frames.tracked} / {m.frames.frames_in}", "")]
    if truth:
        r, rec = truth.marker_rmse_3d_mm, truth.recovery_frames
        rows += [
            (
                "marker 3D RMSE vs ground truth",
                _fmt(r["all"], " mm"),
                paper("rgbd vs vicon", "markers"),
            ),
            ("  without the swapped positions", _fmt(r["without_swaps"], " mm"), ""),
            ("  image plane / depth", f"{_fmt(r['image_plane'])} / {_fmt(r['depth'])} mm", ""),
            ("label swaps", str(truth.label_swaps), ""),
            ("frames to re-find a marker (median / max)", f"{_fmt(rec.median)} / {rec.max}", ""),
        ]
    rows.append(
        (
            "marker RMSE vs reference C3D",
            _fmt(ref.rmse_mm["all"], " mm"),
            paper("rgbd vs vicon", "markers"),
        )
    )
    if joints:
        rows += [
            (
                "joint angle RMSD vs ground truth",
                _fmt(joints.joint_angle_rmsd_deg, " deg"),
                paper("rgbd vs minimal", "q"),
            ),
            (
                "joint torque RMSD vs ground truth",
                _fmt(joints.joint_torque_rmsd_nm, " N m"),
                paper("rgbd vs minimal", "tau"),
            ),
        ]
    methods = m.method_comparison
    for name, by_quantity in methods.vs_ground_truth.items():
        if name != "rgbd" and "q" in by_quantity:
            rows.append(
                (
                    f"joint angles: {name} reference run vs truth",
                    _fmt(by_quantity["q"].rmsd, " deg"),
                    "",
                )
            )
    for pair, by_quantity in methods.pairs.items():
        for key, c in by_quantity.items():
            rows.append(
                (f"{c.quantity}: {pair}", _fmt(c.rmsd, f" {c.unit}"), paper(pair, key, missing=""))
            )
    rows.append(
        (
            "2D tracking per frame (median)",
            _fmt(t["tracking_2d"]["median"], " ms"),
            paper("rgbd system", "tracking"),
        )
    )
    ik_id_so = sum(t[k]["median"] for k in ("ik", "id", "so"))
    rows.append(
        (
            "IK + ID + SO per frame (median)",
            _fmt(ik_id_so, " ms"),
            paper("rgbd system", "biomechanics"),
        )
    )
    if m.latency_ms:
        lat = m.latency_ms["muscle_forces"]
        rows.append(
            (
                "camera -> muscle forces (median / p95)",
                f"{_fmt(lat['median'])} / {_fmt(lat['p95'])} ms",
                paper("rgbd system", "latency"),
            )
        )
    width = max(len(r[0]) for r in rows)
    lines = ["", "RGBD upper-limb mocap - demo summary (node graph vs reference and truth)", ""]
    lines += [f"  {'':{width}s}  {'this run':>22s}  paper"]
    lines += [f"  {a:{width}s}  {b:>22s}  {c}" for a, b, c in rows]
    return "\n".join(lines) + "\n"
