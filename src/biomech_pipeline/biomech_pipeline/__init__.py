"""Musculoskeletal pipeline: model, IK, ID, EMG processing, static optimization."""
