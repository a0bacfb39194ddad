"""Marker tracker: detection, labelling and 2D/3D tracking of the skin markers.

`config` (areas, filters; YAML or the original tool's project JSON),
`detection` (blobs per area), `tracker` (`MarkerTracker`: labels, 2D
prediction and correction, depth, 3D positions).
"""
