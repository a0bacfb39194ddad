"""Musculoskeletal pipeline: model, scaling, smoothing, IK, ID, EMG, static optimization.

Also the offline tools `analyze` (sessions -> joint angles, torques, muscle
forces) and `simulate` (synthetic hand-cycling sessions with ground truth).
"""
