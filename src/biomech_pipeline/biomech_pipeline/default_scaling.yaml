# Scaling configuration of the default model (see biomech_pipeline/scaling.py).
# Copy it to scale another model: name its segments and markers instead.
factors:
  thorax:                          # every direction of the thorax
    pairs: [[xiph, ster], [xiph, clavsc]]
    scales: {thorax: xyz}
  thorax_depth:                    # antero-posterior, on top of thorax
    pairs: [[C7, ster]]            # C7 - manubrium (or a caliper: --c7-manubrium)
    scales: {thorax: x}
  clavicle:
    pairs: [[clavsc, clavac]]
    scales: {clavicle: xyz}
    otherwise: thorax
  scapula:                         # needs the scapula landmarks (not in the RGBD set)
    pairs: [[scap_aa, scap_ts], [scap_ts, scap_ia], [scap_aa, scap_ia]]
    scales: {scapula: xyz}
    otherwise: clavicle
  humerus:                         # segment length only
    pairs: [[delt, epic_l], [arm_l, epic_l]]
    scales: {humerus: y}
    otherwise: scapula
  forearm:                         # forearm and hand length
    pairs: [[larm_l, styl_u]]
    scales: {ulna: y, radius: y}
    otherwise: humerus
mass: {rule: fixed}                # segment masses: fractions of the body mass
place_markers: false               # synthetic trials: markers where the model has them
