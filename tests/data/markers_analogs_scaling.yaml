# Scaling the default model to the real trial (markers_analogs.c3d, see NOTICE.md): the default
# model's factors (biomech_pipeline/default_scaling.yaml) and marker placement on the trial's
# first 30 frames (`--static-frames 0:30`, markers within 2 cm of their mean): the subject
# carries the markers elsewhere than the generic model (M1, the acromion tip, is no cluster
# marker; C7 is fed by T1).
factors:
  thorax: {pairs: [[xiph, ster], [xiph, clavsc]], scales: {thorax: xyz}}
  thorax_depth: {pairs: [[C7, ster]], scales: {thorax: x}}
  clavicle: {pairs: [[clavsc, clavac]], scales: {clavicle: xyz}, otherwise: thorax}
  scapula: {pairs: [[scap_aa, scap_ts], [scap_ts, scap_ia], [scap_aa, scap_ia]],
            scales: {scapula: xyz}, otherwise: clavicle}
  humerus: {pairs: [[delt, epic_l], [arm_l, epic_l]], scales: {humerus: y}, otherwise: scapula}
  forearm: {pairs: [[larm_l, styl_u]], scales: {ulna: y, radius: y}, otherwise: humerus}
mass: {rule: fixed}
place_markers: true
static_pose_deg:  # expected near the anatomical pose; the thorax (free) is not constrained
  clavicle_RotY: 0
  clavicle_RotX: 0
  scapula_RotY: 0
  scapula_RotX: 0
  scapula_RotZ: 0
  humerus_RotZ: 0
  humerus_RotX: 0
  humerus_RotY: 0
  ulna_RotZ: 0
  radius_RotY: 0
