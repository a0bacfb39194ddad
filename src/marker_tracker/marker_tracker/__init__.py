"""Marker tracker: detection, labelling and 2D/3D tracking of the skin markers.

`config` (areas, filters; YAML or the original tool's project JSON),
`detection` (blobs per area), `tracking_model` (articulated model + EKF in
the camera frame for the 3D correction), `tracker` (`MarkerTracker`: labels,
2D prediction and correction, depth, 3D positions, 3D correction), `track`
(offline tool).
"""
