"""Published figures behind the default upper-limb model (right side, metres, kg, N).

Frames follow the ISB recommendations (Wu et al. 2005, J Biomech 38:981):
every segment frame is parallel to the thorax frame in the reference pose,
X anterior, Y superior, Z to the right. Positions below are for a reference
adult of 1.75 m and 70 kg and are scaled with stature by `model_builder`.

Sources
- Segment lengths, masses, centres of mass and radii of gyration of the arm,
  forearm and hand: de Leva P. (1996) Adjustments to Zatsiorsky-Seluyanov's
  segment inertia parameters. J Biomech 29:1223-1230, Table 4 (males).
- Clavicle and scapula masses: Garner B.A., Pandy M.G. (2001) Musculoskeletal
  model of the upper limb based on the Visible Human Male dataset. Comput
  Methods Biomech Biomed Engin 4:93-126 (rounded).
- Maximal isometric forces, optimal fibre lengths and pennation angles of the
  glenohumeral, elbow and forearm muscles: Holzbaur K.R.S., Murray W.M.,
  Delp S.L. (2005) A model of the upper extremity for simulating
  musculoskeletal surgery and analyzing neuromuscular control. Ann Biomed Eng
  33:829-840, Table 2 (rounded).
- Scapulothoracic muscles (trapezius, rhomboids, levator scapulae, serratus
  anterior, pectoralis minor, subclavius): figures of the order reported by
  Garner & Pandy (2001) and used by Wu W. et al. (2016) Subject-specific
  musculoskeletal modeling in the evaluation of shoulder muscle and joint
  function. J Biomech 49:3626-3634 (rounded).
- Landmark positions: typical adult values consistent with the ISB landmark
  definitions; they are generic and meant to be scaled from a static trial.

Attachment points and via points are this project's own simplified geometry
(straight lines between points, no wrapping surfaces). Tendon slack lengths
are not taken from the sources: `model_builder` sets them from this geometry
so that each fibre is at its optimal length in a mid-cycle reference pose.
"""

from __future__ import annotations

from dataclasses import dataclass

REFERENCE_HEIGHT_M = 1.75
REFERENCE_MASS_KG = 70.0

# de Leva (1996), males: length / stature (stature 1.741 m in the source).
UPPER_ARM_LENGTH_RATIO = 0.2817 / 1.741
FOREARM_LENGTH_RATIO = 0.2689 / 1.741
HAND_LENGTH_RATIO = 0.0862 / 1.741  # wrist joint centre to 3rd metacarpal head

# de Leva (1996), males: mass fraction, COM from proximal joint (fraction of
# length), radii of gyration (fraction of length: sagittal, transverse, longitudinal).
SEGMENT_INERTIA = {
    "humerus": (0.0271, 0.5772, (0.285, 0.269, 0.158)),
    "forearm": (0.0162, 0.4574, (0.276, 0.265, 0.121)),
    "hand": (0.0061, 0.7900, (0.628, 0.513, 0.401)),
}
CLAVICLE_MASS_KG = 0.16
SCAPULA_MASS_KG = 0.70
# Upper trunk (de Leva 1996, "UPT"), used only when the thorax is a free segment.
THORAX_MASS_FRACTION = 0.1596

# Joint centres and landmarks in the parent frame of each segment (m, reference adult).
SC_JOINT_IN_THORAX = (0.005, 0.0, 0.025)  # sternoclavicular joint, right of IJ
AC_JOINT_IN_CLAVICLE = (-0.025, 0.025, 0.150)  # acromioclavicular joint
GH_JOINT_IN_SCAPULA = (-0.010, -0.035, 0.010)  # glenohumeral rotation centre
ELBOW_OFFSET_IN_HUMERUS = (0.0, 0.0, 0.0)  # elbow centre on the humerus long axis


@dataclass(frozen=True)
class MarkerSpec:
    """A skin marker: the segment it moves with and its position there (m)."""

    name: str
    segment: str
    position: tuple[float, float, float]
    technical: bool = True


# The 13 markers of the RGBD marker set (names of the original tool), then
# redundant reference markers of an optoelectronic set (non-technical: not
# used by the IK unless listed in a mapping).
RGBD_MARKERS = (
    MarkerSpec("xiph", "thorax", (0.045, -0.175, 0.0)),
    MarkerSpec("ster", "thorax", (0.012, -0.010, 0.0)),
    MarkerSpec("clavsc", "thorax", (0.018, 0.008, 0.032)),
    # acromion cluster: three markers ~4.5 cm apart, spread for a front view
    MarkerSpec("M1", "scapula", (-0.010, 0.030, 0.010)),
    MarkerSpec("M2", "scapula", (-0.015, 0.032, -0.035)),
    MarkerSpec("M3", "scapula", (-0.005, 0.070, -0.012)),
    MarkerSpec("clavac", "clavicle", (-0.020, 0.038, 0.138)),
    MarkerSpec("delt", "humerus", (0.012, -0.110, 0.048)),
    MarkerSpec("arm_l", "humerus", (0.0, -0.160, 0.042)),  # y scaled with arm length
    MarkerSpec("epic_l", "humerus", (0.0, -0.2817, 0.038)),
    MarkerSpec("larm_l", "ulna", (0.012, -0.110, 0.038)),
    MarkerSpec("styl_r", "radius", (0.0, -0.2689, 0.032)),
    MarkerSpec("styl_u", "ulna", (-0.005, -0.2689, -0.026)),
)
REFERENCE_MARKERS = (
    MarkerSpec("C7", "thorax", (-0.125, 0.055, 0.0), technical=False),
    MarkerSpec("T10", "thorax", (-0.150, -0.230, 0.0), technical=False),
    MarkerSpec("epic_m", "humerus", (0.0, -0.2817, -0.045), technical=False),
    MarkerSpec("scap_aa", "scapula", (-0.045, 0.000, 0.000), technical=False),
    MarkerSpec("scap_ts", "scapula", (-0.065, -0.020, -0.105), technical=False),
    MarkerSpec("scap_ia", "scapula", (-0.075, -0.130, -0.085), technical=False),
)
# Distances along a segment's long axis (y) that scale with that segment's
# length rather than with stature: marker name -> segment reference length (m).
LENGTH_SCALED_MARKERS = {
    "arm_l": 0.2817,
    "epic_l": 0.2817,
    "epic_m": 0.2817,
    "larm_l": 0.2689,
    "styl_r": 0.2689,
    "styl_u": 0.2689,
}


@dataclass(frozen=True)
class MuscleSpec:
    """A muscle line: origin, optional via points and insertion, each (segment, xyz).

    max_force_n, optimal_length_m and pennation_rad from the sources above;
    group names the recorded-EMG muscle families.
    """

    name: str
    origin: tuple[str, tuple[float, float, float]]
    insertion: tuple[str, tuple[float, float, float]]
    max_force_n: float
    optimal_length_m: float
    pennation_rad: float
    via: tuple[tuple[str, tuple[float, float, float]], ...] = ()


# Humerus and forearm points use the reference segment lengths (0.2817 m and
# 0.2689 m): y coordinates there are scaled with the segment.
MUSCLES = (
    # --- scapulothoracic and sternoclavicular
    MuscleSpec(
        "TRP1",
        ("thorax", (-0.110, 0.150, -0.010)),
        ("clavicle", (-0.030, 0.030, 0.110)),
        280.0,
        0.110,
        0.0,
    ),  # upper trapezius (recorded)
    MuscleSpec(
        "TRP2",
        ("thorax", (-0.135, 0.040, 0.0)),
        ("scapula", (-0.040, 0.015, -0.020)),
        300.0,
        0.080,
        0.0,
    ),
    MuscleSpec(
        "TRP3",
        ("thorax", (-0.150, -0.060, 0.0)),
        ("scapula", (-0.060, -0.010, -0.090)),
        230.0,
        0.080,
        0.0,
    ),
    MuscleSpec(
        "TRP4",
        ("thorax", (-0.150, -0.190, 0.0)),
        ("scapula", (-0.065, -0.020, -0.100)),
        180.0,
        0.110,
        0.0,
    ),
    MuscleSpec(
        "RMN",
        ("thorax", (-0.140, 0.030, 0.0)),
        ("scapula", (-0.065, -0.025, -0.108)),
        200.0,
        0.080,
        0.0,
    ),
    MuscleSpec(
        "RMJ",
        ("thorax", (-0.150, -0.050, 0.0)),
        ("scapula", (-0.075, -0.110, -0.090)),
        360.0,
        0.100,
        0.0,
    ),
    MuscleSpec(
        "LVS",
        ("thorax", (-0.090, 0.170, 0.030)),
        ("scapula", (-0.060, 0.020, -0.100)),
        170.0,
        0.130,
        0.0,
    ),
    MuscleSpec(
        "SRA1",
        ("thorax", (0.020, -0.080, 0.110)),
        ("scapula", (-0.070, 0.000, -0.105)),
        360.0,
        0.100,
        0.0,
        via=(("thorax", (-0.060, -0.040, 0.120)),),
    ),
    MuscleSpec(
        "SRA2",
        ("thorax", (0.040, -0.160, 0.110)),
        ("scapula", (-0.075, -0.115, -0.088)),
        480.0,
        0.130,
        0.0,
        via=(("thorax", (-0.050, -0.140, 0.120)),),
    ),
    MuscleSpec(
        "PMN",
        ("thorax", (0.060, -0.090, 0.070)),
        ("scapula", (0.030, -0.025, -0.030)),
        300.0,
        0.120,
        0.0,
    ),
    MuscleSpec(
        "SBCL",
        ("thorax", (0.010, -0.015, 0.040)),
        ("clavicle", (0.000, -0.010, 0.080)),
        200.0,
        0.030,
        0.0,
    ),
    # --- glenohumeral
    MuscleSpec(
        "DELT1",
        ("clavicle", (0.005, 0.010, 0.120)),
        ("humerus", (0.010, -0.130, 0.025)),
        1142.6,
        0.098,
        0.38,
        via=(("humerus", (0.045, -0.020, 0.025)),),
    ),  # recorded
    MuscleSpec(
        "DELT2",
        ("scapula", (-0.010, 0.015, 0.020)),
        ("humerus", (0.0, -0.130, 0.032)),
        1142.6,
        0.108,
        0.26,
        via=(("humerus", (0.000, 0.020, 0.045)),),
    ),  # recorded
    MuscleSpec(
        "DELT3",
        ("scapula", (-0.050, 0.005, -0.020)),
        ("humerus", (-0.005, -0.130, 0.025)),
        259.9,
        0.137,
        0.31,
        via=(("humerus", (-0.035, 0.010, 0.030)),),
    ),  # recorded
    MuscleSpec(
        "SUPSP",
        ("scapula", (-0.055, -0.005, -0.070)),
        ("humerus", (0.010, 0.020, 0.020)),
        487.8,
        0.068,
        0.12,
        via=(("scapula", (-0.020, 0.005, -0.010)),),
    ),
    MuscleSpec(
        "INFSP",
        ("scapula", (-0.070, -0.070, -0.070)),
        ("humerus", (-0.020, 0.005, 0.020)),
        1210.8,
        0.076,
        0.33,
        via=(("humerus", (-0.030, -0.005, 0.005)),),
    ),
    MuscleSpec(
        "SUBSC",
        ("scapula", (-0.050, -0.070, -0.060)),
        ("humerus", (0.020, 0.000, -0.010)),
        1377.8,
        0.087,
        0.35,
        via=(("humerus", (0.025, -0.005, -0.015)),),
    ),
    MuscleSpec(
        "TMIN",
        ("scapula", (-0.065, -0.090, -0.050)),
        ("humerus", (-0.020, -0.010, 0.020)),
        354.3,
        0.074,
        0.42,
        via=(("humerus", (-0.030, -0.020, 0.010)),),
    ),
    MuscleSpec(
        "TMAJ",
        ("scapula", (-0.075, -0.120, -0.075)),
        ("humerus", (0.010, -0.050, -0.005)),
        425.4,
        0.162,
        0.28,
        via=(("humerus", (-0.020, -0.045, -0.010)),),
    ),
    MuscleSpec(
        "PECM1",
        ("clavicle", (0.010, 0.000, 0.060)),
        ("humerus", (0.015, -0.050, 0.010)),
        364.4,
        0.144,
        0.30,
        via=(("humerus", (0.035, -0.030, 0.000)),),
    ),
    MuscleSpec(
        "PECM2",
        ("thorax", (0.030, -0.080, 0.015)),
        ("humerus", (0.015, -0.060, 0.010)),
        515.4,
        0.139,
        0.45,
        via=(("thorax", (0.070, -0.060, 0.120)),),
    ),  # recorded
    MuscleSpec(
        "PECM3",
        ("thorax", (0.045, -0.150, 0.030)),
        ("humerus", (0.015, -0.065, 0.010)),
        390.6,
        0.181,
        0.44,
        via=(("thorax", (0.060, -0.100, 0.125)),),
    ),
    MuscleSpec(
        "LAT",
        ("thorax", (-0.150, -0.200, 0.010)),
        ("humerus", (0.005, -0.055, -0.005)),
        1060.0,
        0.254,
        0.35,
        via=(("thorax", (-0.080, -0.120, 0.150)),),
    ),  # recorded
    MuscleSpec(
        "CORB",
        ("scapula", (0.030, -0.030, -0.030)),
        ("humerus", (0.000, -0.140, -0.010)),
        242.5,
        0.093,
        0.0,
    ),
    # --- elbow and forearm
    MuscleSpec(
        "BIClong",
        ("scapula", (-0.005, -0.020, 0.010)),
        ("radius", (0.010, -0.040, 0.005)),
        624.3,
        0.116,
        0.0,
        via=(("humerus", (0.025, 0.015, 0.015)), ("humerus", (0.030, -0.260, 0.005))),
    ),  # recorded
    MuscleSpec(
        "BICshort",
        ("scapula", (0.030, -0.035, -0.030)),
        ("radius", (0.010, -0.040, 0.005)),
        435.6,
        0.132,
        0.0,
        via=(("humerus", (0.030, -0.260, 0.000)),),
    ),
    MuscleSpec(
        "TRIlong",
        ("scapula", (-0.020, -0.060, 0.000)),
        ("ulna", (-0.025, 0.020, 0.0)),
        798.5,
        0.134,
        0.21,
        via=(("humerus", (-0.030, -0.260, 0.0)),),
    ),  # recorded
    MuscleSpec(
        "TRIlat",
        ("humerus", (-0.010, -0.080, 0.010)),
        ("ulna", (-0.025, 0.020, 0.0)),
        624.3,
        0.114,
        0.16,
        via=(("humerus", (-0.030, -0.260, 0.0)),),
    ),
    MuscleSpec(
        "TRImed",
        ("humerus", (-0.010, -0.140, -0.005)),
        ("ulna", (-0.025, 0.020, 0.0)),
        624.3,
        0.114,
        0.16,
        via=(("humerus", (-0.028, -0.262, 0.0)),),
    ),
    MuscleSpec(
        "BRA", ("humerus", (0.010, -0.160, 0.0)), ("ulna", (0.015, -0.030, 0.0)), 987.3, 0.086, 0.0
    ),
    MuscleSpec(
        "BRD",
        ("humerus", (0.010, -0.220, 0.025)),
        ("radius", (0.010, -0.255, 0.025)),
        261.3,
        0.173,
        0.0,
    ),
    MuscleSpec(
        "PT",
        ("humerus", (0.005, -0.270, -0.040)),
        ("radius", (0.005, -0.120, 0.020)),
        566.2,
        0.049,
        0.17,
        via=(("radius", (0.020, -0.110, 0.005)),),
    ),
    MuscleSpec(
        "PQ",
        ("ulna", (0.010, -0.240, -0.020)),
        ("radius", (0.010, -0.240, 0.020)),
        75.5,
        0.028,
        0.17,
        via=(("radius", (0.020, -0.240, 0.0)),),
    ),
    MuscleSpec(
        "SUP",
        ("ulna", (-0.015, -0.030, -0.010)),
        ("radius", (-0.010, -0.050, 0.015)),
        476.0,
        0.033,
        0.0,
        via=(("radius", (-0.020, -0.045, 0.000)),),
    ),
)

# Left out for a 31-muscle variant (as many muscles as the Wu et al. shoulder
# model): subclavius, pectoralis minor and pronator quadratus; every DoF stays
# actuated both ways (pronation by PT, scapula by SRA/TRP/RMN/RMJ/LVS).
EXCLUDED_FOR_31_MUSCLES = ("SBCL", "PMN", "PQ")

# Recorded EMG channels (paper §2.1) and the model muscle each one informs.
RECORDED_MUSCLES = {
    "pectoralis_major": "PECM2",
    "biceps_long_head": "BIClong",
    "triceps_long_head": "TRIlong",
    "latissimus_dorsi": "LAT",
    "upper_trapezius": "TRP1",
    "deltoid_anterior": "DELT1",
    "deltoid_medial": "DELT2",
    "deltoid_posterior": "DELT3",
}
