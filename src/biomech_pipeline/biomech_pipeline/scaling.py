"""Segment-wise scaling of the default model from a static trial.

A segment's factor comes from distances between marker pairs that move with
it; a measured distance is the median over the trial's frames of the
per-frame distance (frames missing either marker left out), so it depends
neither on the pose nor on the frame the markers are expressed in (lab or
camera), and a short dynamic trial works as well as a static one. How a
factor acts decides how it is solved: the clavicle and scapula factors scale
the whole segment (mean ratio measured / generic); the humerus and forearm
factors scale the segment length only (each pair's long-axis component);
the thorax factor T scales every direction and the depth factor D the
antero-posterior one in addition, solved together by least squares from the
thorax pairs and C7 - manubrium (a caliper measure when no C7 marker was
recorded; D = 1 without either). A segment without a usable pair takes its
parent's factor (clavicle <- thorax, scapula <- clavicle, humerus <-
scapula, forearm <- humerus; the thorax 1) and is reported as not measured:
the 13 RGBD markers have no scapula landmark pair. The scaled model is the
default model regenerated with those factors: its segment masses stay the
published fractions of the subject's body mass (the mass of the model,
about 22 % of the body here, is not set to the body mass), and its lengths
and inertias follow the scaled segments.

Markers of the trial: `(n_frames, n_markers, 3)` metres with their names
(default-model names); NaN marks missing samples.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from biomech_pipeline.model import BiomechModel
from biomech_pipeline.model_builder import ModelOptions, SegmentScales

# segment factor -> marker pairs on that segment (names of the default model)
SCALING_PAIRS = {
    "thorax": (("xiph", "ster"), ("xiph", "clavsc")),
    "clavicle": (("clavsc", "clavac"),),
    "scapula": (("scap_aa", "scap_ts"), ("scap_ts", "scap_ia"), ("scap_aa", "scap_ia")),
    "humerus": (("delt", "epic_l"), ("arm_l", "epic_l")),
    "forearm": (("larm_l", "styl_u"),),
}
DEPTH_PAIR = ("C7", "ster")  # manubrium: the sternum marker of the RGBD set
LENGTH_ONLY = ("humerus", "forearm")  # factors of the segment length, not of its width
PARENT = {"clavicle": "thorax", "scapula": "clavicle", "humerus": "scapula", "forearm": "humerus"}


class ScalingError(ValueError):
    """A static trial that cannot scale the model (no usable marker pair)."""


@dataclass(frozen=True)
class ScalingResult:
    """Factors, the pairs they came from, which segments were measured, and the options
    of the scaled model."""

    scales: SegmentScales
    pair_ratios: dict[str, dict[tuple[str, str], float]]
    measured: dict[str, bool]
    options: ModelOptions

    def build(self) -> BiomechModel:
        """Generate and load the scaled model."""
        return BiomechModel.default(self.options)


def pair_distances(
    markers_m: np.ndarray, names: list[str], pairs: list[tuple[str, str]]
) -> dict[tuple[str, str], float]:
    """Median over frames of each pair's distance (m); pairs never seen together left out."""
    markers = np.asarray(markers_m, dtype=np.float64)
    if markers.ndim != 3 or markers.shape[1:] != (len(names), 3):
        raise ScalingError(
            f"static trial has shape {markers.shape}; expected (n_frames, {len(names)}, 3)"
        )
    out = {}
    for a, b in pairs:
        if a in names and b in names:
            d = np.linalg.norm(markers[:, names.index(a)] - markers[:, names.index(b)], axis=1)
            d = d[np.isfinite(d)]
            if d.size:
                out[(a, b)] = float(np.median(d))
    return out


def scale_default_model(
    static_markers_m: np.ndarray,
    marker_names: list[str],
    options: ModelOptions,
    c7_manubrium_m: float | None = None,
) -> ScalingResult:
    """Scale factors of the default model for a subject (height and mass in `options`)."""
    names = list(marker_names)
    wanted = [p for pairs in SCALING_PAIRS.values() for p in pairs] + [DEPTH_PAIR]
    measured = pair_distances(static_markers_m, names, wanted)
    generic = BiomechModel.default(
        replace(options, scales=SegmentScales(), muscles=False, reference_markers=True)
    )  # its markers at q = 0 (lab) and in their segments' frames
    reference = dict(zip(generic.names.markers, generic.markers(np.zeros(generic.nq)), strict=True))
    local = {n: generic.biorbd.marker(i).to_array() for i, n in enumerate(generic.names.markers)}

    def ratio(segment: str, a: str, b: str) -> float:
        if segment in LENGTH_ONLY:  # only the long axis (y of the segment frame) scales
            v = local[a] - local[b]
            return float(
                np.sqrt(max(measured[(a, b)] ** 2 - v[0] ** 2 - v[2] ** 2, 0.0)) / abs(v[1])
            )
        return measured[(a, b)] / float(np.linalg.norm(reference[a] - reference[b]))

    factors: dict[str, float] = {}
    ratios: dict[str, dict[tuple[str, str], float]] = {
        segment: {p: ratio(segment, *p) for p in pairs if p in measured}
        for segment, pairs in SCALING_PAIRS.items()
    }
    if not any(ratios.values()):
        raise ScalingError(
            f"no marker pair of the static trial matches the model; names given: {', '.join(names)}"
        )
    # The thorax factor T scales every direction and the depth factor D the
    # antero-posterior one (lab x at q = 0) in addition, so a thorax pair whose generic
    # vector is v measures d^2 = T^2 D^2 vx^2 + T^2 (vy^2 + vz^2): linear in (T^2, T^2 D^2),
    # solved by least squares over the thorax pairs and C7 - manubrium (from markers if
    # recorded, else the caliper). Without C7 - manubrium, D = 1.
    thorax = {p: measured[p] for p in ratios["thorax"]}
    if DEPTH_PAIR in measured:
        thorax[DEPTH_PAIR] = measured[DEPTH_PAIR]
    elif c7_manubrium_m is not None:
        thorax[DEPTH_PAIR] = float(c7_manubrium_m)
    ratios["thorax_depth"] = {}
    factors["thorax_depth"] = 1.0
    if DEPTH_PAIR in thorax and len(thorax) >= 2:
        vectors = np.array([reference[a] - reference[b] for a, b in thorax])
        design = np.column_stack([vectors[:, 1] ** 2 + vectors[:, 2] ** 2, vectors[:, 0] ** 2])
        (t2, t2d2), *_ = np.linalg.lstsq(design, np.array(list(thorax.values())) ** 2)
        if t2 <= 0 or t2d2 <= 0:
            raise ScalingError(
                f"C7-manubrium distance {thorax[DEPTH_PAIR]:.3f} m does not fit the thorax"
                " markers; check the caliper value (metres)"
            )
        factors["thorax"] = float(np.sqrt(t2))
        factors["thorax_depth"] = float(np.sqrt(t2d2 / t2))
        ratios["thorax_depth"] = {DEPTH_PAIR: factors["thorax_depth"]}
    elif ratios["thorax"]:
        factors["thorax"] = float(np.mean(list(ratios["thorax"].values())))
    else:
        factors["thorax"] = 1.0
    for segment in PARENT:  # parents first
        values = list(ratios[segment].values())
        factors[segment] = float(np.mean(values)) if values else factors[PARENT[segment]]
    scales = SegmentScales(**factors)
    was_measured = {segment: bool(r) for segment, r in ratios.items()}
    return ScalingResult(scales, ratios, was_measured, replace(options, scales=scales))
