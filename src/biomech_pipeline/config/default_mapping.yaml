# Mapping of a session onto the default model (see biomech_pipeline/mapping.py).
# Copy and edit for your lab: marker labels of your recordings, EMG channel
# names, the force sensor's pose in the lab.
model: default
model_options:
  side: right          # right or left arm
  height_m: 1.75       # stature (m): segment lengths
  mass_kg: 70.0        # body mass (kg): segment inertia
  thorax: fixed        # fixed (10 DoF, thorax at the lab origin) or free (16 DoF)
markers:               # session marker label -> model technical marker
  xiph: xiph
  ster: ster
  clavsc: clavsc
  M1: M1
  M2: M2
  M3: M3
  clavac: clavac
  delt: delt
  arm_l: arm_l
  epic_l: epic_l
  larm_l: larm_l
  styl_r: styl_r
  styl_u: styl_u
emg:                   # EMG channel -> model muscle (the paper's 8 Delsys channels)
  pectoralis_major: PECM2
  biceps_long_head: BIClong
  triceps_long_head: TRIlong
  latissimus_dorsi: LAT
  upper_trapezius: TRP1
  deltoid_anterior: DELT1
  deltoid_medial: DELT2
  deltoid_posterior: DELT3
force_sensor:
  marker: hand_grip    # apply the pedal force at the model's grip point
  sensor_to_lab:       # p_lab = R p_sensor + t (the sensor's pose in the lab)
    - [1, 0, 0, 0]
    - [0, 1, 0, 0]
    - [0, 0, 1, 0]
    - [0, 0, 0, 1]
  measures: hand_on_sensor   # the sensor reports the hand's load on it (or sensor_on_hand)
