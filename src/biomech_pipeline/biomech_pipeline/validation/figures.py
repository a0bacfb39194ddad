"""The validation's PNG figures; the only module of the package that imports matplotlib.

`write_figures(out, reference, series, truth)` draws the marker agreement histograms
(RGBD - reference, mm, per camera axis) and the cycle plots (paper Figs. 7-9) and returns
the file names written into `out`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from biomech_pipeline.validation.agreement import cycle_profiles, cycles, resample
from biomech_pipeline.validation.metrics import ReferenceComparison, wrapped
from biomech_pipeline.validation.reading import CAMERA_RATE_HZ, QUANTITIES, Series

AGREEMENT_FIGURE = "markers_agreement.png"
CYCLE_FIGURES = {
    "q": "joint_angle_cycles.png",
    "tau": "joint_torque_cycles.png",
    "force": "muscle_force_cycles.png",
}


def _pyplot() -> object:
    """matplotlib's pyplot on the file-only Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def write_figures(
    out: Path, reference: ReferenceComparison | None, series: list[Series], truth: Series | None
) -> list[str]:
    """Every figure there is data for; the names written."""
    written = [agreement_figure(out, reference)] if reference is not None else []
    return written + cycle_figures(out, series, truth)


def agreement_figure(out: Path, reference: ReferenceComparison) -> str:
    """Histograms of RGBD - reference per camera axis with the bias and 95 % limits."""
    plt = _pyplot()
    error = reference.errors_m.reshape(-1, 3) * 1000
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    for k, axis in enumerate("xyz"):
        values = error[:, k][np.isfinite(error[:, k])]
        stats = reference.bland_altman_mm[axis]
        axes[k].hist(values, bins=60, color="0.4")
        for x, style in (
            (stats["bias"], "-"),
            (stats["loa_lower"], "--"),
            (stats["loa_upper"], "--"),
        ):
            axes[k].axvline(x, color="C3", linestyle=style)
        axes[k].set_title(f"camera {axis} ({'depth' if axis == 'z' else 'image plane'})")
        axes[k].set_xlabel("RGBD - reference (mm)")
    fig.suptitle("Markers: RGBD vs reference, bias and 95 % limits of agreement")
    fig.tight_layout()
    fig.savefig(out / AGREEMENT_FIGURE, dpi=110)
    plt.close(fig)
    return AGREEMENT_FIGURE


def cycle_figures(out: Path, series: list[Series], truth: Series | None) -> list[str]:
    """Mean ± SD over the crank cycles of each run (paper Figs. 7-9), on the RGBD run's
    time span at the camera rate; cycles start where the elbow angle (the true one when
    there is a ground truth) crosses its mean upwards. Nothing under 2 cycles."""
    rgbd = series[0]
    if "q" not in rgbd.quantities:
        return []
    t_rgbd, _, dofs = rgbd.quantities["q"]
    grid = np.arange(t_rgbd[0], t_rgbd[-1], 1.0 / CAMERA_RATE_HZ)
    timing = truth if truth is not None and "q" in truth.quantities else rgbd
    t, q, _ = timing.quantities["q"]
    elbow = dofs.index("ulna_RotZ") if "ulna_RotZ" in dofs else 0
    starts = cycles(resample(t, q[:, elbow], grid), CAMERA_RATE_HZ)
    if len(starts) < 3:
        return []
    plt = _pyplot()
    written = []
    curves = series + ([truth] if truth is not None else [])
    for key, filename in CYCLE_FIGURES.items():
        if key not in rgbd.quantities:
            continue
        label, unit, scale = QUANTITIES[key]
        names = rgbd.quantities[key][2]
        columns = min(len(names), 5)
        rows = -(-len(names) // columns)
        fig, axes = plt.subplots(
            rows, columns, figsize=(3 * columns, 2.6 * rows + 0.6), sharex=True, squeeze=False
        )
        phase = np.linspace(0, 100, 101)
        for index, s in enumerate(curves):
            if key not in s.quantities:
                continue
            ts, values, _ = s.quantities[key]
            on_grid = resample(ts, values, grid) * scale
            if key == "q" and s is not rgbd:  # same turn as the RGBD run
                mine = resample(t_rgbd, rgbd.quantities["q"][1], grid) * scale
                on_grid = np.degrees(wrapped(np.radians(on_grid), np.radians(mine), names))
            profiles = cycle_profiles(on_grid, starts)
            mean, sd = np.nanmean(profiles, axis=0), np.nanstd(profiles, axis=0)
            style = {"color": "k", "ls": "--"} if s is truth else {"color": f"C{index}"}
            for k, ax in enumerate(axes.flat[: len(names)]):
                if s is not truth:
                    ax.fill_between(
                        phase,
                        mean[:, k] - sd[:, k],
                        mean[:, k] + sd[:, k],
                        color=style["color"],
                        alpha=0.2,
                    )
                ax.plot(phase, mean[:, k], label=s.name, **style)
                ax.set_title(names[k], fontsize=9)
        for ax in axes.flat[len(names) :]:
            ax.axis("off")
        axes.flat[0].legend(fontsize=7)
        fig.suptitle(f"{label.capitalize()} ({unit}) over {len(starts) - 1} cycles, mean ± SD")
        fig.tight_layout()
        fig.savefig(out / filename, dpi=100)
        plt.close(fig)
        written.append(filename)
    return written
