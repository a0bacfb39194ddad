"""Segment-wise scaling of the default model from a static trial.

Each segment's factor is the mean ratio, measured / generic, of distances
between marker pairs that move with that segment (so the ratio does not
depend on the static pose); the thorax depth comes from a caliper C7 -
manubrium measure when no C7 marker was recorded (RGBD marker set). The
scaled model is the default model regenerated with those factors: its
segment masses stay the published fractions of the subject's body mass
(the mass of the model, about 22 % of the body here, is not set to the body
mass), and its lengths and inertias follow the scaled segments.

Markers of the static trial: `(n_frames, n_markers, 3)` metres in the lab
frame with their names; NaN marks missing samples.
"""

from __future__ import annotations

import warnings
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


class ScalingError(ValueError):
    """A static trial that cannot scale the model (no usable marker pair)."""


@dataclass(frozen=True)
class ScalingResult:
    """Factors, the pairs they came from, and the options of the scaled model."""

    scales: SegmentScales
    pair_ratios: dict[str, dict[tuple[str, str], float]]
    options: ModelOptions

    def build(self) -> BiomechModel:
        """Generate and load the scaled model."""
        return BiomechModel.default(self.options)


def _mean_positions(markers_m: np.ndarray, names: list[str]) -> dict[str, np.ndarray]:
    markers = np.asarray(markers_m, dtype=np.float64)
    if markers.ndim != 3 or markers.shape[1:] != (len(names), 3):
        raise ScalingError(
            f"static trial has shape {markers.shape}; expected (n_frames, {len(names)}, 3)"
        )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN markers: mean is NaN
        mean = np.nanmean(markers, axis=0)
    return {n: mean[i] for i, n in enumerate(names) if not np.isnan(mean[i]).any()}


def scale_default_model(
    static_markers_m: np.ndarray,
    marker_names: list[str],
    options: ModelOptions,
    c7_manubrium_m: float | None = None,
) -> ScalingResult:
    """Scale factors of the default model for a subject (height and mass in `options`)."""
    measured = _mean_positions(static_markers_m, list(marker_names))
    generic_options = replace(options, scales=SegmentScales(), muscles=False)
    generic = BiomechModel.default(generic_options)
    reference = dict(zip(generic.names.markers, generic.markers(np.zeros(generic.nq)), strict=True))

    def ratio(a: str, b: str) -> float:
        return float(
            np.linalg.norm(measured[a] - measured[b]) / np.linalg.norm(reference[a] - reference[b])
        )

    factors: dict[str, float] = {}
    ratios: dict[str, dict[tuple[str, str], float]] = {}
    for segment, pairs in SCALING_PAIRS.items():
        usable = [p for p in pairs if p[0] in measured and p[1] in measured]
        ratios[segment] = {p: ratio(*p) for p in usable}
        factors[segment] = float(np.mean(list(ratios[segment].values()))) if usable else 1.0
    if not any(ratios.values()):
        raise ScalingError(
            "no marker pair of the static trial matches the model; names given:"
            f" {', '.join(marker_names)}"
        )
    # thorax depth: C7 - manubrium, from markers if recorded, else from the caliper.
    # Only the antero-posterior (lab x at q = 0) part of that vector has the depth factor.
    generic_vector = reference[DEPTH_PAIR[0]] - reference[DEPTH_PAIR[1]]
    if DEPTH_PAIR[0] in measured and DEPTH_PAIR[1] in measured:
        depth = float(np.linalg.norm(measured[DEPTH_PAIR[0]] - measured[DEPTH_PAIR[1]]))
    elif c7_manubrium_m is not None:
        depth = float(c7_manubrium_m)
    else:
        depth = float(np.linalg.norm(generic_vector) * factors["thorax"])
    other = float(generic_vector[1] ** 2 + generic_vector[2] ** 2)
    squared = (depth / factors["thorax"]) ** 2 - other
    if squared <= 0:
        raise ScalingError(
            f"C7-manubrium distance {depth:.3f} m is shorter than the thorax's vertical offset"
            " between them; check the caliper value (metres)"
        )
    factors["thorax_depth"] = float(np.sqrt(squared) / abs(generic_vector[0]))
    ratios["thorax_depth"] = {DEPTH_PAIR: factors["thorax_depth"]}
    scales = SegmentScales(**factors)
    return ScalingResult(scales, ratios, replace(options, scales=scales))
